"""The plan the swarm flies: the planning pass moved to the insertion's start tick, its impulses
on ticks, each agent's PRO in run time (docs/planning.md, "Flying the plan").

The ground plans at tick 0 (the orbit assignment phase) but the plan reaches the agents over
the lossy radio, so the insertion starts at ``plan_start_s = T0``, not at 0: the pass runs in plan
time ``tau = t - T0`` from each agent's predicted (HCW) state at ``T0``; its PROs are then shifted
back to run time (both phases by ``-n T0``: ``x = rho_x sin(n t + alpha - n T0)`` is the planned
PRO at ``tau``), and each impulse goes to the tick nearest to ``T0 + tau_k``. The trajectory the
ground predicts (:class:`inspection.flight.Flight`) uses those very ticks. Pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.flight import AgentFlight, Flight
from swarm_fdir.inspection.orbits import Pro, hcw_stm, pro_state_lvlh
from swarm_fdir.planning.mission import MissionPlan, PlanningOptions, TargetModel, plan_mission


def shift_pro(pro: Pro, phase_rad: float) -> Pro:
    """``pro`` with both phases advanced by ``phase_rad``: ``shift_pro(p, n T)`` at ``t`` is ``p`` at
    ``t + T``."""
    return Pro(
        rho_x_m=pro.rho_x_m,
        rho_y_m=pro.rho_y_m,
        rho_z_m=pro.rho_z_m,
        alpha_rad=pro.alpha_rad + phase_rad,
        beta_rad=pro.beta_rad + phase_rad,
    )


def deployment_states(count: int, offset_m: float, min_separation_m: float) -> np.ndarray:
    """(N, 6) a V-bar deployment train at rest behind the target: agent i at
    ``y = -(offset + 2 i d_min)`` (an HCW equilibrium; ``fdir plan --start-offset-m``)."""
    starts = np.zeros((count, 6))
    starts[:, 1] = -(offset_m + 2.0 * min_separation_m * np.arange(count))
    return starts


@dataclass(frozen=True, kw_only=True)
class FlightPlan:
    """What the ground commands and predicts.

    Attributes:
        starts_lvlh: (N, 6) each agent's state at t = 0.
        pros: (N,) each agent's assigned PRO in run time.
        burn_ticks: per agent, the ticks of its impulses (zero impulses left out).
        burn_dv_lvlh_mps: per agent, the impulses (LVLH, m/s).
        mission: the planning pass (in plan time).
        plan_start_s: ``T0``.
    """

    starts_lvlh: np.ndarray
    pros: tuple[Pro, ...]
    burn_ticks: tuple[tuple[int, ...], ...]
    burn_dv_lvlh_mps: tuple[tuple[tuple[float, float, float], ...], ...]
    mission: MissionPlan
    plan_start_s: float

    def flight(self, n_rad_s: float, dt_s: float) -> Flight:
        """The planned trajectories (impulses at their ticks' times)."""
        agents = []
        for i, (ticks, dvs) in enumerate(zip(self.burn_ticks, self.burn_dv_lvlh_mps, strict=True)):
            agents.append(
                AgentFlight(
                    start_lvlh=tuple(float(v) for v in self.starts_lvlh[i]),
                    burn_times_s=tuple(t * dt_s for t in ticks),
                    burn_dv_lvlh_mps=dvs,
                )
            )
        return Flight(n_rad_s=n_rad_s, agents=tuple(agents))

    @property
    def delta_v_mps(self) -> tuple[float, ...]:
        """(N,) each agent's planned delta-v [m/s]."""
        return tuple(
            float(sum(math.sqrt(sum(c * c for c in dv)) for dv in dvs))
            for dvs in self.burn_dv_lvlh_mps
        )


def plan_flight(
    target: TargetModel,
    prior_variance: float,
    starts_lvlh: np.ndarray,
    options: PlanningOptions,
    *,
    plan_start_s: float,
    dt_s: float,
    own_pros: tuple[Pro, ...] = (),
) -> FlightPlan:
    """Plan the informative PROs and the insertions starting at ``plan_start_s`` (module doc).

    ``own_pros``: the scenario's PROs (candidates; with an ``on_pro`` start each agent's own, so
    "everyone stays" is a candidate assignment costing 0 m/s)."""
    t0 = plan_start_s
    n_rad_s = target.n_rad_s
    phase = n_rad_s * t0
    starts = np.asarray(starts_lvlh, dtype=float)
    at_t0 = np.stack([hcw_stm(n_rad_s, t0) @ s for s in starts])
    include = tuple(shift_pro(p, phase) for p in own_pros)
    if own_pros and np.allclose(
        starts, np.stack([pro_state_lvlh(p, n_rad_s, 0.0) for p in own_pros]), atol=1e-9
    ):
        at_t0 = np.stack([pro_state_lvlh(p, n_rad_s, 0.0) for p in include])  # exact: on a PRO
    mission = plan_mission(target, prior_variance, at_t0, options, include=include)
    pros = tuple(shift_pro(p, -phase) for p in mission.pros)
    ticks_all: list[tuple[int, ...]] = []
    dv_all: list[tuple[tuple[float, float, float], ...]] = []
    for i in range(len(starts)):
        ticks, dvs = mission.burns(i, lambda tau: round((t0 + tau) / dt_s))
        ticks_all.append(ticks)
        dv_all.append(dvs)
    return FlightPlan(
        starts_lvlh=starts,
        pros=pros,
        burn_ticks=tuple(ticks_all),
        burn_dv_lvlh_mps=tuple(dv_all),
        mission=mission,
        plan_start_s=t0,
    )
