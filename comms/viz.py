"""Rerun recording base shared by every node's ``viz`` module (the only modules importing rerun).

Every process writes its own ``parts/<node>.rrd`` with the run's shared recording id; the launcher
merges them (``rerun rrd merge``). The timeline ``sim_time`` comes from message ``t_ns`` (never the
wall clock), and wall-clock log times are disabled so recordings are reproducible. Per-tick scalar
series are buffered and sent with ``send_columns`` (Rerun's ``log`` costs 30-70 us per call).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import rerun as rr

APP_ID = "swarm-fdir"
TIMELINE = "sim_time"
FLUSH_EVERY = 2000


class Recorder:
    """A per-process recording: buffered scalar series, immediate logs, text events."""

    def __init__(self, path: Path, recording_id: str, node: str) -> None:
        self.node = node
        self.stream = rr.RecordingStream(APP_ID, recording_id=recording_id, send_properties=False)
        self.stream.set_log_time_enabled(False)
        self.stream.set_log_tick_enabled(False)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.stream.save(str(path))
        self._series: dict[str, tuple[list[int], list[float]]] = defaultdict(lambda: ([], []))
        self._pending = 0

    def scalar(self, entity: str, t_ns: int, value: float) -> None:
        """Buffer one sample of a scalar series."""
        times, values = self._series[entity]
        times.append(int(t_ns))
        values.append(float(value))
        self._pending += 1
        if self._pending >= FLUSH_EVERY:
            self.flush_series()

    def flush_series(self) -> None:
        """Send every buffered scalar series with ``send_columns``."""
        for entity, (times, values) in self._series.items():
            if times:
                self.stream.send_columns(
                    entity,
                    indexes=[
                        rr.TimeColumn(TIMELINE, duration=np.asarray(times, dtype=np.int64) * 1e-9)
                    ],
                    columns=rr.Scalars.columns(scalars=np.asarray(values)),
                )
                times.clear()
                values.clear()
        self._pending = 0

    def at(self, t_ns: int) -> None:
        """Set the sim-time cursor for the next ``log`` calls."""
        self.stream.set_time(TIMELINE, duration=int(t_ns) * 1e-9)

    def log(self, entity: str, archetype, *, static: bool = False) -> None:
        """Log an archetype at the current cursor (or statically)."""
        self.stream.log(entity, archetype, static=static)

    def events(self, events: list[dict]) -> None:
        """Log events as text lines under ``events/<node>``."""
        for ev in events:
            self.at(ev["t_ns"])
            details = ", ".join(f"{k}={v}" for k, v in ev.items() if k not in ("t_ns", "kind"))
            level = (
                "WARN"
                if ev["kind"] in ("fault_injected", "process_lost", "alarm_raised")
                else "INFO"
            )
            self.log(f"events/{self.node}", rr.TextLog(f"{ev['kind']}: {details}", level=level))

    def consume(self, telemetry: list[tuple]) -> None:
        """Handle a core's telemetry records (overridden per node)."""

    def close(self) -> None:
        """Flush buffered series and close the file."""
        self.flush_series()
        self.stream.flush()
        self.stream.disconnect()


class CommsRecorder(Recorder):
    """Comms proxy: link ranges and states (``links/<src>-><dst>/up``)."""

    def __init__(self, path: Path, recording_id: str, node: str, radius_m: float) -> None:
        super().__init__(path, recording_id, node)
        self.radius_m = radius_m

    def consume(self, telemetry: list[tuple]) -> None:
        """``("links", t_ns, {(src, dst): range_m})``."""
        for kind, t_ns, ranges in telemetry:
            if kind != "links":
                continue
            for (src, dst), dist in ranges.items():
                if src < dst:  # one series per undirected pair
                    self.scalar(f"links/{src}--{dst}/up", t_ns, float(dist <= self.radius_m))
