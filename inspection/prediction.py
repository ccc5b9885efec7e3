"""The nominal plan simulated in one process: agents on their assigned HCW PROs, the pointing
policy, the nominal sensor (paper §"Implementation and Results": the central agent's "simulation
setup" that gives ``H_nom`` and each ``H_i^pred``).

Nominal assumptions (documented decision): positions are the HCW PRO positions; attitude follows
the pointing command under the slew-rate limit; each agent points using the fused map of the whole
swarm (ideal consensus); the camera has its nominal variance coefficient.
"""

from __future__ import annotations

import numpy as np

from swarm_fdir.inspection.infomap import ContributionTracker, InformationMap
from swarm_fdir.inspection.information import information_gain
from swarm_fdir.inspection.pointing import (
    CandidateCache,
    CommandDelay,
    candidate_refresh_ticks,
    pointing_command,
    slew_towards,
)
from swarm_fdir.inspection.world import World


class NominalSwarm:
    """Step the nominal plan tick by tick.

    Args:
        world: the shared model.
        prior_variance: ``w``.
        variance_coeff: ``k`` (s / m^2 per unit information).
        dt_s: tick length.
        slew_rate_rad_s: attitude slew-rate limit.
        consensus_every: ticks between consensus epochs (``psi`` refresh).
        agents: which agents to simulate (default: all).
        switch_ratio: the pointing hysteresis (``[sensor] target_switch_ratio``).
        actuation_latency_ticks: ticks before a command drives the slew
            (``[sensor] actuation_latency_s``, ``pointing.CommandDelay``).
    """

    def __init__(
        self,
        world: World,
        *,
        prior_variance: float,
        variance_coeff: float,
        dt_s: float,
        slew_rate_rad_s: float,
        consensus_every: int,
        agents: tuple[int, ...] | None = None,
        switch_ratio: float = 1.0,
        actuation_latency_ticks: int = 0,
    ) -> None:
        self.world = world
        self.agents = tuple(range(len(world.pros))) if agents is None else agents
        self.variance_coeff = variance_coeff
        self.dt_s = dt_s
        self.max_slew_rad = slew_rate_rad_s * dt_s
        self.consensus_every = consensus_every
        self.switch_ratio = switch_ratio
        self.target_poi = np.full(len(self.agents), -1)
        self.map = InformationMap(world.pois.importance, prior_variance, len(world.pros))
        self.trackers = [
            ContributionTracker(world.pois.importance, self.map.information) for _ in self.agents
        ]
        pos = self._positions(0.0)
        self.boresight = -pos / np.linalg.norm(pos, axis=1, keepdims=True)
        self.actuator = CommandDelay(actuation_latency_ticks, self.boresight.copy())
        self.candidates = CandidateCache(world.visibility, candidate_refresh_ticks(self.dt_s))
        self.tick = 0

    def _positions(self, t_s: float) -> np.ndarray:
        """(A, 3) planned positions of the simulated agents at ``t_s``."""
        return self.world.planned_positions_lvlh_m(t_s)[list(self.agents)]

    def step(self) -> np.ndarray:
        """Advance one tick; returns (N,) the increments of each agent's ``H_i`` this tick."""
        t_s = self.tick * self.dt_s
        if self.tick % self.consensus_every == 0 and self.tick > 0:
            for tracker in self.trackers:
                tracker.new_epoch(self.map.information)
        pos = self._positions(t_s)
        vis = self.world.visibility.query(pos, self.boresight)
        gains = information_gain(vis.visible, vis.range_m, self.dt_s, self.variance_coeff)
        increments = np.array([tr.add(g) for tr, g in zip(self.trackers, gains, strict=True)])
        for agent, gain in zip(self.agents, gains, strict=True):
            self.map.add(agent, gain)
        candidates = self.candidates.get(pos, self.tick)
        command, self.target_poi = pointing_command(
            pos,
            self.world.pois.importance,
            self.map.variance(),
            candidates,
            self.world.pois.pos_body_m,
            self.target_poi,
            self.switch_ratio,
        )
        self.boresight = slew_towards(
            self.boresight, self.actuator.push(command), self.max_slew_rad
        )
        self.tick += 1
        return increments

    @property
    def h_i(self) -> np.ndarray:
        """(N,) cumulative contributions."""
        return np.array([tr.h_i for tr in self.trackers])
