"""One helper for every child process the application starts (nodes, routers, the viewer).

:class:`ManagedProcess` starts a command in its own session (so a signal reaches its whole
group and a Ctrl-C on the terminal reaches only the launcher), optionally waits for its
``READY`` line or a listening port, and stops it the one way: SIGTERM to the group, a grace
period, then SIGKILL. Used by the launcher, the campaign, the viewer helper and the tests.

A child also dies with its parent (Linux): it asks the kernel, before it runs its command, for
SIGTERM when the process that started it exits (``prctl(PR_SET_PDEATHSIG)``), so a launcher,
campaign or ``fdir view`` killed by SIGKILL -- whose own stop path never runs -- leaves no
node, router or rerun server behind (seen before: an orphaned ``rerun --serve-web`` spun at
100 % CPU after its ``fdir view`` was killed). A child's own session keeps it out of the
terminal's Ctrl-C; this keeps it from outliving the one that manages it. The kernel ties the
signal to the *thread* that started the child, so a :class:`ManagedProcess` must be started
from a thread that outlives it (every caller waits for or stops its children on the thread
that started them).
"""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO

from swarm_fdir.wire.exitcodes import ExitCode

READY_LINE = "READY"
EOF = None  # what :meth:`ManagedProcess.next_line` returns once the child closed its stdout


class ProcessStartError(RuntimeError):
    """A child did not become ready (the message names it and the tail of its log)."""


class ManagedProcess:
    """A child process in its own session; ready on its ``READY`` line or a port; stopped with
    terminate-then-kill on :meth:`stop` (and on leaving a ``with`` block)."""

    def __init__(
        self,
        name: str,
        cmd: Sequence[str],
        *,
        log: Path | None = None,
        env: Mapping[str, str] | None = None,
        stdout_pipe: bool = False,
        cwd: Path | None = None,
    ) -> None:
        self.name = name
        self.log = log
        self._log_fh: IO[str] | None = None
        stderr: int | IO[str]
        if log is not None:
            log.parent.mkdir(parents=True, exist_ok=True)
            self._log_fh = open(log, "w")  # noqa: SIM115 - closed in stop()
            stderr = self._log_fh
        else:
            stderr = subprocess.DEVNULL
        self.proc = subprocess.Popen(
            list(cmd),
            stdout=subprocess.PIPE if stdout_pipe else stderr,
            stderr=stderr,
            env=dict(env) if env is not None else None,
            cwd=cwd,
            text=True,
            start_new_session=True,
            preexec_fn=_pdeathsig_preexec(os.getpid()),
        )
        self._lines: queue.SimpleQueue[str | None] = queue.SimpleQueue()
        self._eof = False
        if stdout_pipe:  # read continuously: a child never blocks on a full pipe
            threading.Thread(target=self._read, daemon=True, name=f"{name}-stdout").start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        with contextlib.suppress(ValueError, OSError):  # closed by stop()
            for text in self.proc.stdout:
                self._lines.put(text.rstrip("\n"))
        self._lines.put(EOF)

    def next_line(self, timeout_s: float) -> str | None | bool:
        """The next stdout line (``stdout_pipe=True``); ``EOF`` (None) once stdout closed;
        ``False`` if nothing came within ``timeout_s``."""
        if self._eof:
            return EOF
        try:
            line = self._lines.get(timeout=timeout_s)
        except queue.Empty:
            return False
        if line is EOF:
            self._eof = True
        return line

    # ------------------------------------------------------------------ state
    @property
    def pid(self) -> int:
        """The child's pid (also its process group id)."""
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        """Exit code once it ended (negative: killed by that signal), else None."""
        return self.proc.poll()

    def running(self) -> bool:
        """Whether the child is still running."""
        return self.proc.poll() is None

    def stopped_by_signal(self) -> bool:
        """Whether the child is stopped (SIGSTOP, SIGTSTP: state ``T`` in ``/proc``), Linux only."""
        try:
            stat = Path(f"/proc/{self.proc.pid}/stat").read_text()
        except OSError:
            return False
        return stat.rsplit(")", 1)[-1].split()[0] in ("T", "t")

    def exit_reason(self) -> str:
        """``exit code N`` or ``killed by SIGKILL`` (or ``running``)."""
        code = self.returncode
        if code is None:
            return "running"
        if code < 0:
            with contextlib.suppress(ValueError):
                return f"killed by {signal.Signals(-code).name}"
        return f"exit code {code}"

    def log_tail(self, chars: int = 400) -> str:
        """The end of its log (empty without one)."""
        if self.log is None or not self.log.exists():
            return ""
        return self.log.read_text(errors="replace")[-chars:].strip()

    # ------------------------------------------------------------------ readiness
    def wait_ready_line(self, timeout_s: float, line: str = READY_LINE) -> None:
        """Wait for ``line`` on its stdout (``stdout_pipe=True``); :class:`ProcessStartError`
        if it exits or stays silent for ``timeout_s``."""
        assert self.proc.stdout is not None, "wait_ready_line needs stdout_pipe=True"
        deadline = time.monotonic() + timeout_s
        got = False
        while not got and (left := deadline - time.monotonic()) > 0:
            text = self.next_line(left)
            if text is EOF or text is False:
                break
            got = str(text).strip() == line
        if not got:
            self.stop()
            raise ProcessStartError(
                f"{self.name} did not print {line} within {timeout_s:.0f} s "
                f"(exit code {self.returncode}): {self.log_tail()}"
            )

    def wait_port(self, port: int, timeout_s: float, host: str = "127.0.0.1") -> None:
        """Wait until something listens on ``host:port``; :class:`ProcessStartError` otherwise."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.running():
                raise ProcessStartError(
                    f"{self.name} exited with code {self.returncode} while starting: "
                    f"{self.log_tail()}"
                )
            with socket.socket() as s:
                if s.connect_ex((host, port)) == 0:
                    return
            time.sleep(0.1)
        self.stop()
        raise ProcessStartError(f"{self.name} did not listen on {host}:{port} in {timeout_s:.0f} s")

    # ------------------------------------------------------------------ ending
    def signal(self, sig: int) -> None:
        """Send ``sig`` to the child's process group (if it still runs)."""
        if self.running():
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, sig)

    def wait(self, timeout_s: float | None = None) -> int | None:
        """Wait up to ``timeout_s`` for it to end; its exit code, or None if still running."""
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, grace_s: float = 8.0) -> int:
        """SIGTERM to the group, up to ``grace_s`` to exit, then SIGKILL. Returns the exit code."""
        if self.running():
            self.signal(signal.SIGTERM)
            self.signal(signal.SIGCONT)  # a stopped child handles SIGTERM only once continued
            if self.wait(grace_s) is None:
                self.signal(signal.SIGKILL)
                self.proc.wait()
        if self.proc.stdout is not None:
            with contextlib.suppress(OSError, ValueError):
                self.proc.stdout.close()
        if self._log_fh is not None:
            self._log_fh.close()
            self._log_fh = None
        return int(self.proc.returncode)

    def __enter__(self) -> ManagedProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def raise_interrupt(signum, frame) -> None:
    """SIGTERM handler: unwind like Ctrl-C (the launcher's and the campaign's interrupt path)."""
    raise KeyboardInterrupt


PR_SET_PDEATHSIG = 1
"""``prctl(2)`` option: the signal the kernel sends this process when its parent exits (Linux)."""


def _libc():  # noqa: ANN202 - a ctypes library handle, or None off Linux
    """The C library (Linux), loaded once in the parent: the forked child only calls into it."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


_LIBC = _libc()


def _pdeathsig_preexec(parent_pid: int):  # noqa: ANN202 - a callable for Popen, or None
    """``preexec_fn`` for a child that must die with its parent (module doc); None off Linux.

    Runs in the forked child before ``exec``: one ``prctl`` call on the already loaded C
    library (no import, no allocation-heavy work, so no lock another thread could hold), then
    the race check -- if the parent died between the fork and the ``prctl``, the child's
    parent is already someone else and it exits at once instead of running orphaned."""
    libc = _LIBC
    if libc is None:
        return None

    def preexec() -> None:
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent_pid:
            os._exit(ExitCode.INTERRUPTED)

    return preexec


def die_with_parent(parent_pid: int) -> None:
    """Pool-worker initializer: ask the kernel for SIGTERM when the campaign process dies, so a
    campaign killed by any signal (SIGKILL included) leaves no worker finishing its run as an
    orphan (measured before: ``pkill -f 'fdir campaign'`` left both spawn workers running).
    Linux only (``prctl``); elsewhere a no-op, and the interrupt path terminates them."""
    if _LIBC is None:
        return
    with contextlib.suppress(OSError, AttributeError):
        _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent_pid:  # the parent died before the prctl took effect
        os._exit(ExitCode.INTERRUPTED)
