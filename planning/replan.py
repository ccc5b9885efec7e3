"""Re-planning the healthy agents after a recovery, and the safety of a passivation (issues 33
and 34; docs/planning.md, "Re-planning after a recovery").

* :func:`replan_flight`: the planning pass again, for the agents still in the plan, from their
  states at the re-plan's start tick ``F`` -- their planned states (the ground's flight: what
  they fly until the new plan takes over) or, given, where their reports put them
  (:func:`reported_start_lvlh`) -- with the information the ground already holds as the prior (the new
  plan covers what is left, paper eq. "info_problem_cost" from now on) and the agents left out
  as obstacles (their coasting trajectories). The result is in run time and on ticks, as
  :func:`planning.flight_plan.plan_flight`'s.
* :func:`forecast_flight` and :func:`no_worse`: the mission metric a flight is predicted to
  reach (time to complete, else final H) and the rule that adopts a re-plan only if it is
  predicted no worse than keeping the flights in force.
* :func:`coast_positions_lvlh_m`: the HCW coast of a state (a passivated agent fires nothing).
* :func:`passivation_violations`: the safe-set violations a passivated agent's coast would
  cause over a horizon, against the target's keep-out and the others' planned trajectories.
* :func:`mixed_adoption_violations`: the separation violations of a round adopted by some of
  its agents only (every mix of old and new plans).

Pure: numpy and the planning and inspection models only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.flight import AgentFlight, Flight
from swarm_fdir.inspection.orbits import Pro, hcw_stm, pro_state_lvlh
from swarm_fdir.inspection.visibility import VisibilityModel
from swarm_fdir.planning.assignment import gain_matrix
from swarm_fdir.planning.flight_plan import shift_pro
from swarm_fdir.planning.mission import MissionPlan, PlanningOptions, TargetModel, plan_mission
from swarm_fdir.planning.navfit import NavNoise, significant_plan_deviation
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


START_FIT_REPORTS = 10
"""The newest reports a re-plan's start state is fitted to (:func:`reported_start_lvlh`; five
minutes at the shipped 30 s report interval: chosen before any run, not tuned)."""


def reported_start_lvlh(
    flight: Flight,
    agent: int,
    reports: Sequence[tuple[np.ndarray, float]],
    t_start_s: float,
    *,
    coasting_since_s: float | None = None,
    noise: NavNoise | None = None,
) -> np.ndarray:
    """(6,) where ``agent`` will be at ``t_start_s`` by its reports (``(navigation state (6,),
    t_s)``, oldest first), as a re-plan's start state.

    The agent flies its plan's impulses until the re-plan takes over, so in HCW (linear) its
    deviation from the plan ``d = x_reported - x_planned`` evolves freely between the impulses'
    execution errors: ``d(t) = Phi(t - F) d(F)`` (Vallado eq. 6-66). ``d(F)`` is the weighted
    least-squares fit to the reports since the plan's newest impulse (the newest
    :data:`START_FIT_REPORTS` at most; position and velocity rows weighted ``1 : 1/n``, the
    navigation noise's ratio, ``sim`` core: velocity noise ``n`` times the position's), so the
    navigation noise of one report is averaged out; the start is ``x_planned(F) + d(F)``: the
    J2 drift and the execution error so far, which a re-plan from the planned state leaves in
    place. One report: its deviation propagated. ``coasting_since_s``: a passivated agent, which
    fires nothing from then on: its state itself is fitted (``x(t) = Phi(t - F) x(F)``), to the
    reports since its newest impulse before then (it is planned from where it coasted).

    ``noise`` (the reports' navigation error, :class:`NavNoise`): the deviation is then the
    generalised least-squares fit under that error's covariance -- the Gauss-Markov part is
    correlated across reports (``sigma^2 exp(-|t_k - t_l| / tau)``), so it does not average
    out over ten reports as white noise does -- and it is **taken only if significant**: its
    chi-square ``d^T P^-1 d`` (6 degrees of freedom, ``P`` the fit's covariance) above the
    ``1 - planning.navfit.START_SIGNIFICANCE`` quantile; else the planned state is the start. Without the test
    (before 2026-12-25) a re-plan of agents on their PROs flew mm/s "corrections" of the
    navigation error itself: on suite case 2316 (0.5 m Gauss-Markov error) a round whose agents
    all stayed on their PROs (0 m/s from the planned state) flew 3.2 mm/s from the fit, and
    agents 1 and 4 drifted 7.20 m apart 1,800 s later against a bound of 7.42 m (8.90 m from
    the planned state). A coasting agent's state is fitted as before (there is no plan to
    fall back on)."""
    n_rad_s = flight.n_rad_s
    own = flight.agents[agent]
    t_newest = reports[-1][1]
    t_cut = t_newest if coasting_since_s is None else min(t_newest, coasting_since_s)
    t_free = max((t for t in own.burn_times_s if t <= t_cut), default=-math.inf)
    used = [(x, t) for x, t in reports if t >= t_free][-START_FIT_REPORTS:] or [reports[-1]]
    if noise is not None and coasting_since_s is None and max(noise.white_m, noise.gm_sigma_m) > 0:
        deviation = significant_plan_deviation(flight, agent, used, t_start_s, noise)
        return flight.state_lvlh(agent, t_start_s) + deviation
    weight = np.array([1.0, 1.0, 1.0, 1.0 / n_rad_s, 1.0 / n_rad_s, 1.0 / n_rad_s])
    rows, rhs = [], []
    for x, t in used:
        y = np.asarray(x, dtype=float)
        if coasting_since_s is None:
            y = y - flight.state_lvlh(agent, t)
        rows.append(weight[:, None] * hcw_stm(n_rad_s, t - t_start_s))
        rhs.append(weight * y)
    fit = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)[0]
    return fit if coasting_since_s is not None else flight.state_lvlh(agent, t_start_s) + fit


def replan_flight(
    target: TargetModel,
    information: np.ndarray,
    flight: Flight,
    agents: tuple[int, ...],
    current_pros: tuple[Pro, ...],
    options: PlanningOptions,
    *,
    from_tick: int,
    dt_s: float,
    obstacles: Callable[[np.ndarray], np.ndarray] | None = None,
    starts_lvlh: np.ndarray | None = None,
) -> Replan:
    """Re-plan ``agents`` from tick ``from_tick`` (module doc).

    Args:
        target: the sensor and target model and the chief's mean motion.
        information: (M,) what the ground's map holds per POI (the prior of the new plan).
        flight: the ground's planned flight (every agent; run time).
        agents: the agents to re-plan, in id order.
        current_pros: their PROs now (run time; candidates, so staying costs 0 m/s).
        options: the planning parameters (the horizon from ``from_tick``).
        from_tick: the re-plan's start tick ``F`` (its first impulse is at ``F`` at the earliest).
        dt_s: the tick [s].
        obstacles: ``run times (T,) -> (K, T, 3)``: spacecraft left out of the plan.
        starts_lvlh: (K, 6) the agents' states at ``F`` (e.g. :func:`reported_start_lvlh`);
            None: their planned states in ``flight`` (snapped onto their PROs when on them).
    """
    t0 = from_tick * dt_s
    n_rad_s = target.n_rad_s
    phase = n_rad_s * t0
    include = tuple(shift_pro(p, phase) for p in current_pros)  # in plan time tau = t - F
    starts = (
        np.stack(
            [_at(flight, i, t0, p, n_rad_s) for i, p in zip(agents, current_pros, strict=True)]
        )
        if starts_lvlh is None
        else np.asarray(starts_lvlh, dtype=float).reshape(len(agents), 6)
    )
    # the same state in plan time: HCW is time-invariant, only the PROs' phases move
    plan_obstacles = None if obstacles is None else (lambda tau: obstacles(tau + t0))
    mission = plan_mission(
        target,
        1.0,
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


def worse_than_plan(coast: list[Violation], plan: list[Violation]) -> list[Violation]:
    """The coast's violations the plan in force does not already have: a violation of the same
    kind with the same spacecraft that the agent's own plan comes at least as close in
    (``worst_m``) is the geometry's, not the passivation's.

    A user's PRO table need not keep the safe set (two PROs within the separation bound, an
    orbit inside the keep-out): checked against the set alone, every coast near such an orbit
    failed and the passivation was deferred for good, while the fault kept firing. The
    passivation is deferred only when it makes the safe set worse than flying the plan."""
    return [
        v
        for v in coast
        if not any(
            p.kind == v.kind and p.agents == v.agents and p.worst_m <= v.worst_m for p in plan
        )
    ]


def mixed_adoption_violations(
    alternatives: Sequence[np.ndarray],
    t_s: np.ndarray,
    min_separation_m: float,
    movers: frozenset[int],
) -> list[Violation]:
    """The separation violations of any mix of flights the spacecraft may fly (issue 34: a
    re-plan round adopted by some of its agents and not by others).

    A round's commands travel over lossy links: an agent may refuse its plan, or take it late,
    while the others take theirs, so the swarm can fly any mix of old and new plans. Separation
    is pairwise, so checking every pair under every combination of the two spacecraft's own
    alternatives covers every mix of the whole swarm. A pair that the flights in force
    (alternative 0 of both) already bring at least as close is the geometry's, not the round's
    (:func:`worse_than_plan`'s rule), so it is not counted.

    Args:
        alternatives: per spacecraft, (A_k, T, 3) the positions [m, LVLH] of each flight it
            may fly at the T times ``t_s``; alternative 0 is the flight in force.
        t_s: the sample times [s].
        min_separation_m: the separation bound (the planner's: the truth's plus its margin).
        movers: the spacecraft with more than one alternative whose pairs are checked (the
            round's agents); pairs of two others are not the round's business.

    Returns:
        One violation per offending pair and combination (``agents`` the pair's indices).
    """
    safe = SafeSet(keep_out_radius_m=0.0, min_separation_m=min_separation_m, max_range_m=math.inf)
    out: list[Violation] = []
    n = len(alternatives)
    for k in range(n):
        for m in range(k + 1, n):
            if k not in movers and m not in movers:
                continue
            base = _pair_separations(alternatives[k][0], alternatives[m][0], t_s, safe)
            for a in range(alternatives[k].shape[0]):
                for b in range(alternatives[m].shape[0]):
                    if a == 0 and b == 0:
                        continue
                    found = _pair_separations(alternatives[k][a], alternatives[m][b], t_s, safe)
                    out += [
                        dataclasses.replace(v, agents=(k, m)) for v in worse_than_plan(found, base)
                    ]
    return out


def _pair_separations(
    p: np.ndarray, q: np.ndarray, t_s: np.ndarray, safe: SafeSet
) -> list[Violation]:
    """The separation violations of two sampled trajectories (T, 3) (agents ``(0, 1)``)."""
    return [v for v in check_trajectories(np.stack([p, q]), t_s, safe) if v.kind == "separation"]


@dataclass(frozen=True, kw_only=True)
class MissionForecast:
    """What a flight is predicted to reach over a horizon, on the ground's map.

    Attributes:
        time_to_complete_s: the first grid time [s, run time] where the predicted ``H`` is at
            or below the completion level; None: not within the horizon.
        h_final: the predicted ``H`` at the horizon's end.
    """

    time_to_complete_s: float | None
    h_final: float

    def key(self) -> tuple[float, float]:
        """The mission metric, ordered: completion time first (never: infinite), then final H."""
        t = math.inf if self.time_to_complete_s is None else self.time_to_complete_s
        return (t, self.h_final)


def forecast_flight(
    visibility: VisibilityModel,
    importance: np.ndarray,
    information: np.ndarray,
    variance_coeff: float,
    flight: Flight,
    agents: tuple[int, ...],
    t_s: np.ndarray,
    step_s: float,
    completion_h: float,
    others_pos_lvlh_m: np.ndarray | None = None,
) -> MissionForecast:
    """The mission metric ``agents`` flying ``flight`` reach from the ground's ``information``.

    Each grid time ``t_s`` (run time, ``step_s`` apart) stands for ``step_s`` of observation
    by every agent from its planned position (the assignment's predictor,
    ``planning.assignment.gain_matrix``, paper eq. "information_gain"); ``H(t) = sum phi /
    (I + sum dI)`` (paper eq. "info_problem_cost"). Agents not in ``agents`` add nothing,
    except the observers ``others_pos_lvlh_m`` ((T, K, 3) positions at ``t_s``: agents left
    out of the plan whose camera still counts, e.g. a passivated one coasting).
    """
    info = np.asarray(information, dtype=float)
    phi = np.asarray(importance, dtype=float)
    pos = np.stack([[flight.state_lvlh(a, float(t))[:3] for a in agents] for t in t_s])
    pos = pos.reshape(len(t_s), len(agents), 3)
    if others_pos_lvlh_m is not None:
        pos = np.concatenate([pos, np.asarray(others_pos_lvlh_m, dtype=float)], axis=1)
    if pos.shape[1] == 0 or len(t_s) == 0:
        return MissionForecast(time_to_complete_s=None, h_final=float(phi @ (1.0 / info)))
    gains = gain_matrix(visibility, pos, step_s, variance_coeff)  # (T, M): each time, all agents
    h = (phi[None, :] / (info[None, :] + np.cumsum(gains, axis=0))).sum(axis=1)
    hit = np.flatnonzero(h <= completion_h)
    return MissionForecast(
        time_to_complete_s=float(t_s[hit[0]]) if len(hit) else None, h_final=float(h[-1])
    )


def replanned_flight(flight: Flight, plan: Replan, dt_s: float) -> Flight:
    """``flight`` with every agent of ``plan`` flying its part from the plan's start (as the
    ground's flight would once they all acked; ``AgentFlight.replanned``)."""
    agents = list(flight.agents)
    for part in plan.agents:
        agents[part.agent] = agents[part.agent].replanned(
            plan.from_tick * dt_s,
            tuple(t * dt_s for t in part.burn_ticks),
            part.burn_dv_lvlh_mps,
        )
    return Flight(n_rad_s=flight.n_rad_s, agents=tuple(agents))


def no_worse(new: MissionForecast, keep: MissionForecast) -> tuple[bool, str]:
    """``(adopt, reason)``: a re-plan is adopted only if it is predicted no worse than keeping
    the flights in force -- on the time to complete when either completes within the horizon,
    else on the final H (a tie adopts)."""
    if new.key() <= keep.key():
        return True, "no_worse"
    if new.key()[0] == keep.key()[0]:  # the same completion time (or neither): on final H
        return False, "higher_final_h"
    return False, "completes_later" if new.time_to_complete_s is not None else "never_completes"
