"""Re-planning the healthy agents after a recovery, and the safety of a passivation (issues 33
and 34; docs/planning.md, "Re-planning after a recovery").

* :func:`replan_flight`: the planning pass again, for the agents still in the plan, from their
  planned states at the re-plan's start tick ``F`` (the ground's flight: what they fly until
  the new plan takes over), with the information the ground already holds as the prior (the new
  plan covers what is left, paper eq. "info_problem_cost" from now on) and the agents left out
  as obstacles (their coasting trajectories). The result is in run time and on ticks, as
  :func:`planning.flight_plan.plan_flight`'s.
* :func:`coast_positions_lvlh_m`: the HCW coast of a state (a passivated agent fires nothing).
* :func:`passivation_violations`: the safe-set violations a passivated agent's coast would
  cause over a horizon, against the target's keep-out and the others' planned trajectories.

Pure: numpy and the planning and inspection models only.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.flight import AgentFlight, Flight
from swarm_fdir.inspection.orbits import Pro, hcw_stm, pro_state_lvlh
from swarm_fdir.inspection.visibility import VisibilityModel
from swarm_fdir.planning.flight_plan import shift_pro
from swarm_fdir.planning.mission import MissionPlan, PlanningOptions, plan_mission
from swarm_fdir.planning.safe_set import SafeSet, Violation, check_trajectories

ON_PRO_ATOL = 1e-6
"""A planned state this close (m, m/s) to its PRO's state is on it: the agent can stay for 0 m/s."""


@dataclass(frozen=True, kw_only=True)
class AgentReplan:
    """One agent's part of a re-plan (run time, ticks)."""

    agent: int
    pro: Pro
    burn_ticks: tuple[int, ...]
    burn_dv_lvlh_mps: tuple[tuple[float, float, float], ...]

    @property
    def delta_v_mps(self) -> float:
        """The re-plan's delta-v for this agent [m/s]."""
        return float(sum(math.sqrt(sum(c * c for c in dv)) for dv in self.burn_dv_lvlh_mps))


@dataclass(frozen=True, kw_only=True)
class Replan:
    """A re-plan from tick ``from_tick`` of ``agents`` (the others are left as they are)."""

    from_tick: int
    agents: tuple[AgentReplan, ...]
    mission: MissionPlan

    @property
    def delta_v_mps(self) -> float:
        """Total delta-v of the re-plan [m/s]."""
        return float(sum(a.delta_v_mps for a in self.agents))


def flight_on_pros(pros: tuple[Pro, ...], n_rad_s: float) -> Flight:
    """The flight of agents that start on their PROs and fire nothing (fixed PROs): what the
    ground's re-plans are grafted on (``inspection.flight.AgentFlight.replanned``)."""
    return Flight(
        n_rad_s=n_rad_s,
        agents=tuple(
            AgentFlight(start_lvlh=tuple(float(v) for v in pro_state_lvlh(p, n_rad_s, 0.0)))
            for p in pros
        ),
    )


def coast_positions_lvlh_m(
    state_lvlh: np.ndarray, t_state_s: float, n_rad_s: float, t_s: np.ndarray
) -> np.ndarray:
    """(T, 3) positions at ``t_s`` of the HCW coast through ``state_lvlh`` at ``t_state_s``
    (Vallado eq. 6-66; times before ``t_state_s`` propagate backwards)."""
    s = np.asarray(state_lvlh, dtype=float)
    return np.stack([(hcw_stm(n_rad_s, float(t) - t_state_s) @ s)[:3] for t in t_s])


def _at(flight: Flight, agent: int, t_s: float, pro: Pro, n_rad_s: float) -> np.ndarray:
    """The agent's planned state at ``t_s``, snapped onto ``pro`` when it is on it."""
    state = flight.state_lvlh(agent, t_s)
    on = pro_state_lvlh(pro, n_rad_s, t_s)
    return on if np.allclose(state, on, rtol=0.0, atol=ON_PRO_ATOL) else state


def replan_flight(
    visibility: VisibilityModel,
    importance: np.ndarray,
    information: np.ndarray,
    variance_coeff: float,
    n_rad_s: float,
    flight: Flight,
    agents: tuple[int, ...],
    current_pros: tuple[Pro, ...],
    options: PlanningOptions,
    *,
    from_tick: int,
    dt_s: float,
    obstacles: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Replan:
    """Re-plan ``agents`` from tick ``from_tick`` (module doc).

    Args:
        visibility, importance, variance_coeff: the sensor and target model.
        information: (M,) what the ground's map holds per POI (the prior of the new plan).
        n_rad_s: chief mean motion [rad/s].
        flight: the ground's planned flight (every agent; run time).
        agents: the agents to re-plan, in id order.
        current_pros: their PROs now (run time; candidates, so staying costs 0 m/s).
        options: the planning parameters (the horizon from ``from_tick``).
        from_tick: the re-plan's start tick ``F`` (its first impulse is at ``F`` at the earliest).
        dt_s: the tick [s].
        obstacles: ``run times (T,) -> (K, T, 3)``: spacecraft left out of the plan.
    """
    t0 = from_tick * dt_s
    phase = n_rad_s * t0
    include = tuple(shift_pro(p, phase) for p in current_pros)  # in plan time tau = t - F
    starts = np.stack(
        [_at(flight, i, t0, p, n_rad_s) for i, p in zip(agents, current_pros, strict=True)]
    )
    # the same state in plan time: HCW is time-invariant, only the PROs' phases move
    plan_obstacles = None if obstacles is None else (lambda tau: obstacles(tau + t0))
    mission = plan_mission(
        visibility,
        importance,
        1.0,
        variance_coeff,
        n_rad_s,
        starts,
        options,
        include=include,
        prior_information=information,
        obstacles=plan_obstacles,
    )
    out = []
    for j, agent in enumerate(agents):
        ticks, dvs = mission.burns(j, lambda tau: from_tick + round(tau / dt_s))
        out.append(
            AgentReplan(
                agent=agent,
                pro=shift_pro(mission.pros[j], -phase),
                burn_ticks=ticks,
                burn_dv_lvlh_mps=dvs,
            )
        )
    return Replan(from_tick=from_tick, agents=tuple(out), mission=mission)


def passivation_violations(
    coast: Callable[[np.ndarray], np.ndarray],
    others: Callable[[np.ndarray], np.ndarray],
    t_s: np.ndarray,
    safe: SafeSet,
) -> list[Violation]:
    """The keep-out and separation violations of a passivated agent's coast over ``t_s``.

    Args:
        coast: ``times -> (T, 3)`` the passivated agent's positions (it fires nothing).
        others: ``times -> (K, T, 3)`` the other agents' planned positions.
        t_s: the check's sample times [s] (the planning horizon from now).
        safe: the safe set (its reach is not checked: leaving the camera's reach is no risk).

    Returns:
        The violations involving the passivated agent (index 0; the others ``1..K``).
    """
    pos = np.concatenate([coast(t_s)[None], others(t_s)], axis=0)
    return [
        v
        for v in check_trajectories(pos, t_s, safe)
        if 0 in v.agents and v.kind in ("keep_out", "separation")
    ]
