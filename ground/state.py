"""The detector's per-agent state and its evaluated report windows (``ground.fdir``).

Pure: numpy and the standard library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.ground.alarms import AgentAlarms
from swarm_fdir.scenario import FAULT_TYPES
from swarm_fdir.wire.schema import Report
from swarm_fdir.wire.telemetry import WindowStatistic, WindowTest


@dataclass
class Window:
    """One evaluated report window of one agent."""

    t_ns: int
    metric: float | None
    threshold: float
    performance: str
    features: dict[str, float]
    candidates: tuple[str, ...]


def _trace_value(x: float | None) -> float | str | None:
    """A window value for JSON: ``None`` stays (no information), ``inf`` becomes ``"inf"``."""
    if x is None:
        return None
    return "inf" if math.isinf(x) and x > 0 else float(x)


def trace_row(w: Window) -> list:
    """``[t_s, H_m, tau, anchored, tau_paper]`` of a window (re-scored offline by campaigns).

    ``t_s`` is the report's (evidence) time; ``H_m`` is ``None`` for a no-information window;
    ``inf`` values are written as the string ``"inf"`` (strict JSON; ``float("inf")`` reads them).
    """
    return [
        w.t_ns / 1e9,
        _trace_value(w.metric),
        _trace_value(w.threshold),
        float(w.features.get("anchored", 1.0)),
        _trace_value(w.features.get("tau_paper", math.inf)),
    ]


def window_statistics(w: Window) -> tuple[WindowStatistic, ...]:
    """Each identification test's statistic and threshold in window ``w`` (the viewer's
    fired-test panel), as ``ground.candidates.window_candidates`` compares them: the sensor test
    on ``|log sensor ratio|``, the psi ratio only where it is valid; a test without a statistic
    in the window (no valid ratio, no image, no share check fired) is left out."""
    f = w.features
    stats: dict[WindowTest, float] = {}
    for test in (WindowTest.POSITION, WindowTest.VELOCITY, WindowTest.POINTING):
        if test.value in f:
            stats[test] = f[test.value]
    if f.get("sensor_valid") and f.get("sensor_ratio", 0.0) > 0:
        stats[WindowTest.SENSOR] = abs(math.log(f["sensor_ratio"]))
    if f.get("psi_valid"):
        stats[WindowTest.PSI] = f["psi_ratio"]
    for test in (WindowTest.RANGE, WindowTest.SHARE):
        if test.value in f:
            stats[test] = f[test.value]
    return tuple(
        WindowStatistic(
            test=test,
            statistic=float(value),
            threshold=float(f.get(test.threshold_key, math.inf)),
        )
        for test, value in stats.items()
        if math.isfinite(value)
    )


@dataclass
class AgentFdirState:
    """Detection state of one agent."""

    last_seq: int = 0
    last_report: Report | None = None
    exceed_run: int = 0  # mirrors of the state machine's counters (read by tests and viz)
    alarm: dict | None = None
    alarms: list[dict] = field(default_factory=list)
    windows: list[Window] = field(default_factory=list)
    deviations: list[tuple[int, np.ndarray]] = field(default_factory=list)
    clean: list[tuple[bool, bool]] = field(default_factory=list)  # (position, velocity)
    silence_misses: list[tuple[int, bool]] = field(default_factory=list)  # (tick, neighbour?)
    last_alive_tick: int = -1  # the newest tick the agent is proven to have transmitted at
    neighbour_trials: int = 0
    neighbour_stale: int = 0
    known_trials: int = 0  # trials whose previous own share the ground holds: stale = lost
    known_stale: int = 0
    own_share_epochs: set[int] = field(default_factory=set)
    row_seen: list[tuple[int, float]] = field(default_factory=list)  # (epoch tick, max total)
    opportunities: int = 0
    misses: int = 0
    open_loss_run: int = 0  # consecutive ground windows lost so far (not yet closed by a report)
    clean_run: int = 0
    dh_pred_recent: list[float] = field(default_factory=list)
    log_sensor: list[float] = field(default_factory=list)  # healthy windows' log sensor ratio
    # windows waiting to calibrate the pools: (window index, suspect, window) (FdirDetector._calibrate)
    pending: list[tuple[int, bool, Window]] = field(default_factory=list)
    window_count: int = 0  # windows evaluated so far (their index in _calibrate)
    suspects: list[int] = field(default_factory=list)  # indices of the newest suspect windows
    # the range test's own (FdirDetector._calibrate): windows claiming closer images than the
    # allowance, and range-pool values waiting on them: (window index, range suspect, excess)
    range_suspects: list[int] = field(default_factory=list)
    range_pending: list[tuple[int, bool, float]] = field(default_factory=list)
    machine: AgentAlarms = field(default_factory=lambda: AgentAlarms(FAULT_TYPES, 2))

    # the planned flight was restarted from a measured state at this tick (a station-keeping
    # correction, ``ground.station_keeping``): the deviations before and after it are from two
    # different references, so a trend is fitted on one side only (-1: never restarted)
    trend_from_tick: int = -1

    def trend_history(
        self, tick: int | None = None
    ) -> list[tuple[int, np.ndarray, tuple[bool, bool]]]:
        """Past windows' (tick, state deviation, (position clean, velocity clean)); with
        ``tick``, only those on its side of the newest restart (``trend_from_tick``)."""
        rows = [(t, d, c) for (t, d), c in zip(self.deviations, self.clean, strict=False)]
        if tick is None or self.trend_from_tick < 0:
            return rows
        after = tick >= self.trend_from_tick
        return [r for r in rows if (r[0] >= self.trend_from_tick) == after]

    # the tick of the agent's newest executed navigation correction (its ack, nav uplink): the
    # kinematic drift test compares only windows after it (-1: none)
    nav_corrected_tick: int = -1
    last_resid_m: np.ndarray | None = None  # position residual of the previous window
    # every window's (tick, position residual): the bias estimate averages the newest ones
    resid_history: list[tuple[int, np.ndarray]] = field(default_factory=list)

    @property
    def silence_run(self) -> int:
        """Missed in-range reports in the current silence run."""
        return sum(1 for _, nb in self.silence_misses if not nb)

    @property
    def neighbour_run(self) -> int:
        """Stale neighbours' shares in the current silence run."""
        return sum(1 for _, nb in self.silence_misses if nb)

    def alive_at(self, tick: int) -> None:
        """Proof that the agent transmitted at ``tick``: the misses before it leave the run
        (it was alive then); later ones stay (a late proof of an old transmission does not
        clear a silence that began after it)."""
        self.last_alive_tick = max(self.last_alive_tick, tick)
        self.silence_misses = [(t, nb) for t, nb in self.silence_misses if t > tick]

    def miss(self, tick: int, neighbour: bool) -> bool:
        """Add a miss dated ``tick`` to the silence run; ``False`` (and nothing added) when the
        agent is already proven alive at or after ``tick`` (``alive_at``): evidence that arrives
        after a later proof of life belongs to a run that proof already ended.

        Added 2026-12-25: held-out fault-free case 13403 (a tiny PRO, agent 0 on a target it
        could not image, its row unchanged for an epoch) convicted live agent 0, heard by the
        ground every window, on five stale neighbour shares of one epoch ``k_e``, all appended
        after its report of a later tick had cleared the run."""
        if tick <= self.last_alive_tick:
            return False
        self.silence_misses.append((tick, neighbour))
        return True

    share_margin: list[float] = field(default_factory=list)  # share check: claim / bound
    last_pos_flagged: bool = False
