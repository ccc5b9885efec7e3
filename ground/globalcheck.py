"""The paper's global check on the fused information state (paper §"Information Gain"):

    integral_0^t (H - H_nom) dt >= dH_threshold * t   ->  global (task-level) alarm.

``H`` is the cost of the ground's fused map: for each agent its latest cumulative row received.
Rows arrive with the consensus shares, so each agent's row has its own vintage (the epoch of the
share it came in); ``H_nom`` is the nominal plan's cost *with the same vintages*: for each agent
the nominal plan's row at the epoch of the row the ground holds. Comparing like with like keeps
the comms lag out of the residual. The nominal plan (``inspection.prediction.NominalSwarm``) is
stepped every ``stride`` ticks with the tick length scaled (information accrual is
dt-independent), and its per-agent rows are kept at every consensus epoch.
"""

from __future__ import annotations

import numpy as np

from swarm_fdir.ground.alarms import FdirEvent, event
from swarm_fdir.inspection.prediction import NominalSwarm
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario

GLOBAL_ALARM = "global_alarm"
"""The kind of the event the check raises (no agent, no type: the swarm's task is late)."""


class GlobalCheck:
    """Integrates ``H - H_nom`` over time and raises once when the paper's inequality holds."""

    def __init__(self, world: World, scenario: Scenario, *, stride: int = 10) -> None:
        self.dt_s = scenario.time.dt_s
        self.stride = stride
        self.consensus_every = round(scenario.fdir.consensus_interval_s / self.dt_s)
        self.threshold = scenario.fdir.global_threshold
        self.nominal = NominalSwarm(
            world,
            prior_variance=scenario.target.prior_variance,
            variance_coeff=scenario.sensor.variance_coeff,
            dt_s=self.dt_s * stride,
            slew_rate_rad_s=scenario.sensor.slew_rate_rad_s,
            consensus_every=max(1, self.consensus_every // stride),
            switch_ratio=scenario.sensor.target_switch_ratio,
            # in the nominal's coarse ticks (its stride), to the nearest
            actuation_latency_ticks=round(scenario.sensor.actuation_latency_ticks / stride),
        )
        self.rows_at_epoch: dict[int, np.ndarray] = {0: self.nominal.map.gains.copy()}
        self.prior_info = 1.0 / scenario.target.prior_variance
        self.phi = world.pois.importance
        self.n = scenario.agents.count
        self.vintage = [0] * self.n
        self.integral = 0.0
        self.h = float(self.phi.sum() * scenario.target.prior_variance)
        self.h_nom = self.h
        self.alarm_t_s: float | None = None
        self._matched_key: tuple | None = None
        self._matched = 0.0

    def note_share(self, agent: int, epoch_tick: int) -> None:
        """The ground fused a share of ``agent`` taken at ``epoch_tick``."""
        self.vintage[agent] = max(self.vintage[agent], epoch_tick)

    def _nominal_matched(self) -> float:
        """``H_nom`` with every agent's row at the vintage the ground holds (cached: it changes
        only when a vintage or the set of epoch snapshots does; rows are never rewritten)."""
        key = (tuple(self.vintage), len(self.rows_at_epoch))
        if key != self._matched_key:
            self._matched_key, self._matched = key, self._nominal_matched_now()
        return self._matched

    def _nominal_matched_now(self) -> float:
        rows = np.zeros_like(self.rows_at_epoch[0])
        for agent, epoch in enumerate(self.vintage):
            known = max((e for e in self.rows_at_epoch if e <= epoch), default=0)
            rows[agent] = self.rows_at_epoch[known][agent]
        return float(np.dot(self.phi, 1.0 / (self.prior_info + rows.sum(axis=0))))

    def step(self, tick: int, h_ground: float) -> FdirEvent | None:
        """Advance to ``tick``; returns the global alarm event the first time it fires."""
        if tick % self.consensus_every == 0:  # the epoch snapshot precedes the epoch tick's step
            self.rows_at_epoch[tick] = self.nominal.map.gains.copy()
        if tick % self.stride == 0:
            self.nominal.step()
        self.h = h_ground
        self.h_nom = self._nominal_matched()
        self.integral += (self.h - self.h_nom) * self.dt_s
        t_s = tick * self.dt_s
        armed = self.alarm_t_s is None and t_s > 2 * self.consensus_every * self.dt_s
        if armed and self.integral >= self.threshold * t_s:
            self.alarm_t_s = t_s
            t_ns = round(t_s * 1e9)
            threshold = self.threshold * t_s
            return event(
                GLOBAL_ALARM, t_ns, None, None, integral=self.integral, threshold=threshold
            )
        return None
