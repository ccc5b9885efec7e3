"""The one progress display of ``fdir run`` and ``fdir campaign``.

On a terminal it is a ``tqdm`` bar (rate and ETA from tqdm). In a log (stderr not a TTY, or
``--quiet``) a bar's carriage returns would be noise and tqdm has no "one line per decile" mode,
so it prints one plain line per 10 % of the total instead, with elapsed time and ETA.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from tqdm import tqdm


class Progress:
    """Progress over ``total`` units (ticks, runs), shown as a bar or as decile lines."""

    def __init__(
        self,
        total: int,
        *,
        desc: str,
        unit: str,
        quiet: bool = False,
        stream: TextIO | None = None,
        initial: int = 0,
    ) -> None:
        self.total = max(int(total), 1)
        self.desc, self.unit = desc, unit
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.monotonic()
        self.initial = self.n = int(initial)
        self.last_decile = int(10 * self.n / self.total) if self.n else -1
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.bar = (
            tqdm(
                total=self.total,
                initial=self.n,
                desc=desc,
                unit=unit,
                file=self.stream,
                dynamic_ncols=True,
                leave=True,
            )
            if tty and not quiet
            else None
        )

    def update_to(self, n: int, info: str = "") -> None:
        """Progress is now ``n`` of the total (``info``: a short status, e.g. the sim time)."""
        n = min(int(n), self.total)
        if self.bar is not None:
            self.bar.update(n - self.bar.n)
            if info:
                self.bar.set_postfix_str(info, refresh=False)
        elif int(10 * n / self.total) > self.last_decile:
            self.last_decile = int(10 * n / self.total)
            print(self._line(n, info), file=self.stream, flush=True)
        self.n = n

    def note(self, line: str) -> None:
        """Print a line (above the bar on a terminal)."""
        if self.bar is not None:
            self.bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        """End the bar (a no-op for decile lines)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def _line(self, n: int, info: str) -> str:
        elapsed = time.monotonic() - self.t0
        done = n - self.initial
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - n) / rate if rate > 0 else float("inf")
        text = (
            f"{self.desc}: {n}/{self.total} {self.unit} ({100 * n / self.total:5.1f}%) "
            f"{elapsed:6.0f} s elapsed, {rate:7.1f} {self.unit}/s, ETA {eta:6.0f} s"
        )
        return f"{text} | {info}" if info else text
