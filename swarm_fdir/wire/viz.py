"""Rerun recording base shared by every node's ``viz`` module (the only modules importing rerun).

Every process writes its own ``parts/<node>.rrd`` with the run's shared recording id; the launcher
merges them (``rerun rrd merge``). The timeline ``sim_time`` comes from message ``t_ns`` (never the
wall clock), and wall-clock log times are disabled so recordings are reproducible. Per-tick scalar
series and poses are buffered and sent with ``send_columns`` (Rerun's ``log`` costs 30-70 us per
call). With ``live_url`` the same stream also goes to a running viewer over gRPC.

Entity layout (defined once below, as constants and functions; the blueprint in
``sim.viz.build_blueprint`` shows it):

* ``world/...``          3D scene in LVLH, target at the origin: mesh, POIs, planned orbits
  (``world/plan``), agents, trails (sim truth), links in and out of range (comms), flags (ground)
* ``metrics/...``        ``H``, ``H_nom``, ``H_ground`` and their ``log10`` (``metrics/log10_H``),
  each ``H_i`` (truth and onboard values)
* ``fdir/...``           what the ground knows: reports, predictions, metric, threshold, alarms,
  the fired tests (``fdir/fired/agent-<i>``), ``fdir/status`` (who is flagged, as large text)
* ``links/...``          per-link state and message counters, ``links/to_ground``, each agent's
  comms strip (``links/agent/agent-<i>``) (comms proxy)
* ``events/truth``       the sim's events (faults injected: truth, kept apart from FDIR)
* ``events/fdir``        the ground's events; ``events/decisions`` FDIR decisions only;
  ``events/reports/<node>`` routine report lines; ``events/comms``, ``events/agents/<node>``

Numbers in log lines are rounded (:func:`fmt_value`: 4 significant digits, ns times as s).
"""

from __future__ import annotations

import contextlib
import math
import socket
import urllib.parse
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from swarm_fdir.inspection.orbits import Pro
from swarm_fdir.wire.telemetry import Telemetry

APP_ID = "swarm-fdir"
TIMELINE = "sim_time"
FLUSH_EVERY = 2000
CLOSE_TIMEOUT_S = 10.0
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"
WARN_EVENTS = (
    "fault_injected",
    "process_lost",
    "alarm_raised",
    "fault_identified",
    "fault_revised",
)
AGENT_PALETTE = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
        [214, 39, 40],
    ],
    dtype=np.uint8,
)


# ------------------------------------------------------------------------------ entity paths
# The one definition of every entity path: each recorder logs through these and the blueprint
# (``sim.viz.build_blueprint``) shows them. They live here, in the base every recorder imports,
# because sim, agents and ground may not import one another (import-linter independence).
WORLD = "world"
TARGET = "world/target"
POIS = "world/pois"
TRAILS = "world/trails"
LINKS_UP_3D = "world/links/in_range"
LINKS_DOWN_3D = "world/links/out_of_range"
H_TRUTH = "metrics/H"
H_GROUND = "metrics/H_ground"
H_NOM = "metrics/H_nom"
LOG_H = "metrics/log10_H"
"""``log10`` of the costs (Rerun 0.41 plots have no log axis): ``truth``, ``ground``, ``nom``."""
LINKS_UP = "links/up"
LINKS_TO_GROUND = "links/to_ground"
"""Per agent ``i`` a step at ``i + 0.7`` while its link to the ground is up, ``i`` when not."""
PLAN = "world/plan"
LINKS_DELIVERED = "links/delivered"
LINKS_DROPPED = "links/dropped"
EVENTS = "events"
TRUTH_EVENTS = "events/truth"
FDIR_EVENTS = "events/fdir"
DECISIONS = "events/decisions"
"""FDIR decisions only: alarms raised, identified, revised, cleared (ground)."""
REPORT_EVENTS = "events/reports"
"""Routine ``report_received`` lines, kept out of the FDIR log (they would flood it)."""
FDIR_STATUS = "fdir/status"
LEGEND = "legend"


def agent_entity(i: int) -> str:
    """Entity of agent ``i``'s body (its transform is the truth position)."""
    return f"world/agents/agent-{i}"


def flag_entity(i: int) -> str:
    """The red shell the ground draws around a flagged agent."""
    return f"{agent_entity(i)}/flag"


def log_h_entity(which: str) -> str:
    """``log10`` series of one cost: ``truth``, ``ground`` or ``nom``."""
    return f"{LOG_H}/{which}"


def h_i_entity(node: str) -> str:
    """An agent's onboard ``H_i`` (every tick)."""
    return f"metrics/H_i/{node}"


def h_i_reported_entity(node: str) -> str:
    """The ``H_i`` an agent last reported (a step)."""
    return f"metrics/H_i_reported/{node}"


def metric_entity(i: int) -> str:
    """Folder of agent ``i``'s fault metric ``H_m``, threshold ``tau`` and alarm markers."""
    return f"fdir/metric/agent-{i}"


def fired_entity(i: int) -> str:
    """Folder of agent ``i``'s fired tests: per test that an alarm's type rests on,
    ``<test>/statistic`` and ``<test>/threshold`` over the whole run (``ground.viz``)."""
    return f"fdir/fired/agent-{i}"


def comms_strip_entity(i: int) -> str:
    """Folder of agent ``i``'s comms strip: ``sent``, ``delivered``, ``dropped`` messages per
    window over every link to or from the agent (``comms.viz``)."""
    return f"links/agent/agent-{i}"


def report_entity(i: int) -> str:
    """``H_i`` in each report the ground received from agent ``i``."""
    return f"fdir/reports/agent-{i}"


def predicted_entity(i: int) -> str:
    """The ground's prediction of agent ``i``'s reported ``H_i``."""
    return f"fdir/predicted/agent-{i}"


def nav_estimate_entity(i: int) -> str:
    """Folder of the ground's estimate of agent ``i``'s time-correlated navigation error:
    ``norm`` (of the estimate) and ``sigma`` (its 1-sigma per axis) [m] (``ground.viz``)."""
    return f"fdir/nav_estimate/agent-{i}"


def fmt_value(value: object) -> str:
    """A value for a log line: floats to 4 significant digits, times in ns to seconds."""
    if isinstance(value, bool) or not isinstance(value, float | np.floating):
        if isinstance(value, dict):
            return "{" + ", ".join(f"{k}={fmt_value(v)}" for k, v in value.items()) + "}"
        if isinstance(value, list | tuple):
            return "[" + ", ".join(fmt_value(v) for v in value) + "]"
        return str(value)
    v = float(value)
    if v == 0.0 or not np.isfinite(v):
        return f"{v:g}"
    return f"{v:.4g}"


def event_line(ev: dict) -> str:
    """``kind: key=value, ...`` with rounded numbers and ``*_t_ns`` as seconds."""
    parts = []
    for k, v in ev.items():
        if k in ("t_ns", "kind"):
            continue
        if k.endswith("_t_ns") and isinstance(v, int | float):
            parts.append(f"{k[:-3]}_s={v * 1e-9:.1f}")
        else:
            parts.append(f"{k}={fmt_value(v)}")
    return f"{ev['kind']}: {', '.join(parts)}"


class ViewerError(RuntimeError):
    """The viewer could not be found or started (the message says what to do)."""


def check_viewer(url: str, timeout_s: float = 2.0) -> None:
    """Raise ViewerError unless something listens at the gRPC ``url`` (``rerun+http://H:P/...``).

    Checked before a run starts: Rerun's gRPC sink does not fail when nobody listens, it slows
    every log call down and blocks at the end.
    """
    parsed = urllib.parse.urlparse(url)
    if not parsed.scheme.startswith("rerun") or parsed.hostname is None or parsed.port is None:
        raise ViewerError(
            f"--viewer {url}: not a Rerun gRPC URL (e.g. rerun+http://127.0.0.1:9876/proxy)"
        )
    try:
        with socket.create_connection((parsed.hostname, parsed.port), timeout=timeout_s):
            pass
    except OSError:
        raise ViewerError(
            f"--viewer {url}: no viewer listens at {parsed.hostname}:{parsed.port} (start one "
            "with `rerun`, or use --serve-web, or drop --viewer)"
        ) from None


def agent_color(i: int) -> np.ndarray:
    """(3,) uint8 RGB of agent ``i`` (the same in the 3D view and every plot)."""
    return AGENT_PALETTE[i % len(AGENT_PALETTE)]


ROUTINE_EVENTS = ("report_received",)


def event_entity(node: str, kind: str = "") -> str:
    """Text-log entity of a node's events: truth (sim) and FDIR (ground) kept apart."""
    if kind in ROUTINE_EVENTS:
        return f"{REPORT_EVENTS}/{node}"
    if node == "sim":
        return TRUTH_EVENTS
    if node == "ground":
        return FDIR_EVENTS
    if node.startswith("agent-"):
        return f"events/agents/{node}"
    return f"events/{node}"


class Recorder:
    """A per-process recording: buffered scalar series, immediate logs, text events."""

    def __init__(
        self, path: Path, recording_id: str, node: str, live_url: str | None = None
    ) -> None:
        self.node = node
        self.stream = rr.RecordingStream(APP_ID, recording_id=recording_id, send_properties=False)
        self.stream.set_log_time_enabled(False)
        self.stream.set_log_tick_enabled(False)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        if live_url:
            self.stream.set_sinks(rr.FileSink(str(path)), rr.GrpcSink(live_url))
        else:
            self.stream.save(str(path))
        self._series: dict[str, tuple[list[int], list[float]]] = defaultdict(lambda: ([], []))
        self._poses: dict[str, tuple[list[int], list[np.ndarray]]] = defaultdict(lambda: ([], []))
        self._pending = 0

    def scalar(self, entity: str, t_ns: int, value: float) -> None:
        """Buffer one sample of a scalar series."""
        times, values = self._series[entity]
        times.append(int(t_ns))
        values.append(float(value))
        self._pending += 1
        if self._pending >= FLUSH_EVERY:
            self.flush_series()

    def pose(self, entity: str, t_ns: int, matrix: np.ndarray) -> None:
        """Buffer one sample of a transform: ``(3,)`` translation or ``(3, 3)`` rotation matrix."""
        times, values = self._poses[entity]
        times.append(int(t_ns))
        values.append(np.asarray(matrix, dtype=np.float32))
        self._pending += 1
        if self._pending >= FLUSH_EVERY:
            self.flush_series()

    def flush_series(self) -> None:
        """Send every buffered scalar series and pose with ``send_columns``."""
        for entity, (times, values) in self._series.items():
            if times:
                self.stream.send_columns(
                    entity,
                    indexes=[_time_column(times)],
                    columns=rr.Scalars.columns(scalars=np.asarray(values)),
                )
                times.clear()
                values.clear()
        for entity, (times, mats) in self._poses.items():
            if times:
                stacked = np.stack(mats)
                fields = {"translation": stacked} if stacked.ndim == 2 else {"mat3x3": stacked}
                self.stream.send_columns(
                    entity,
                    indexes=[_time_column(times)],
                    columns=rr.Transform3D.columns(**fields),  # type: ignore[arg-type]
                )
                times.clear()
                mats.clear()
        self._pending = 0

    def at(self, t_ns: int) -> None:
        """Set the sim-time cursor for the next ``log`` calls."""
        self.stream.set_time(TIMELINE, duration=int(t_ns) * 1e-9)

    def log(self, entity: str, archetype, *, static: bool = False) -> None:
        """Log an archetype at the current cursor (or statically)."""
        self.stream.log(entity, archetype, static=static)

    def events(self, events: list[dict]) -> None:
        """Log events as text lines (see :func:`event_entity`)."""
        for ev in events:
            self.at(ev["t_ns"])
            routine = ev["kind"] in ROUTINE_EVENTS
            level = "WARN" if ev["kind"] in WARN_EVENTS else "DEBUG" if routine else "INFO"
            self.log(event_entity(self.node, ev["kind"]), rr.TextLog(event_line(ev), level=level))

    def consume(self, telemetry: Sequence[Telemetry]) -> None:
        """Handle a core's telemetry records (overridden per node)."""

    def close(self) -> None:
        """Flush buffered series and close the file (a live viewer gets at most 10 s)."""
        self.flush_series()
        with contextlib.suppress(Exception):  # a live viewer that went away must not lose the file
            self.stream.flush(timeout_sec=CLOSE_TIMEOUT_S)
        self.stream.disconnect()


def _time_column(times: list[int]) -> rr.TimeColumn:
    return rr.TimeColumn(TIMELINE, duration=np.asarray(times, dtype=np.int64) * 1e-9)


def pro_points(pros: tuple[Pro, ...] | list[Pro], samples: int = 120) -> np.ndarray:
    """(P * samples + 1, 3) points on every PRO over one period, and the target (the origin).

    An HCW PRO is periodic, so one period is the whole run's planned trail.
    """
    theta = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    pts = [np.zeros((1, 3))]
    for p in pros:
        th = theta + p.alpha_rad
        ph = theta + p.beta_rad
        pts.append(
            np.column_stack(
                [
                    p.rho_x_m * np.sin(th),
                    p.rho_y_m + 2.0 * p.rho_x_m * np.cos(th),
                    p.rho_z_m * np.sin(ph),
                ]
            )
        )
    return np.concatenate(pts)
