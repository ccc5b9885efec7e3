"""One planning pass, composed: candidates, predicted information, insertion fuel, assignment,
safe transfers (docs/planning.md "The planning pass")."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.information import total_cost
from swarm_fdir.inspection.orbits import Pro, orbital_period_s, pro_state_lvlh
from swarm_fdir.inspection.visibility import VisibilityModel
from swarm_fdir.planning.assignment import (
    Assignment,
    AssignmentProblem,
    completion_step,
    fastest_assign,
    greedy_assign,
    improve_by_swaps,
    step_gains,
)
from swarm_fdir.planning.family import (
    candidate_pros,
    period_grid_s,
    pro_positions_grid_m,
)
from swarm_fdir.planning.safe_set import (
    SafeSet,
    Violation,
    check_trajectories,
    min_pairwise_separation_m,
)
from swarm_fdir.planning.transfer import (
    TransferPlan,
    min_fuel_transfers,
    propagate_with_impulses,
    two_impulse_delta_v_mps,
)


@dataclass(frozen=True, kw_only=True)
class PlanningOptions:
    """Parameters of a planning pass (``fdir plan`` gives each a default from the scenario).

    Attributes:
        safe: the safe set.
        horizon_s: the information horizon [s] (the paper predicts 2 orbits).
        grid_step_s: the coarse prediction grid [s].
        fuel_weight: ``lambda`` [H per m/s].
        n_candidates: candidate PROs (the scenario's own PROs among them when safe).
        seed: the candidate generator's seed.
        transfer_orbits: insertion time of flight [orbits] (0.75: clear of the two-impulse
            singularities at whole and half orbits).
        n_impulses: allowed impulse times, evenly spread over the transfer (both ends included).
        path_samples: samples of each transfer where the safe set is enforced.
        predict_from_s: the prediction grid starts here (plan time) instead of 0: a re-plan
            predicts from the end of its insertion, ``[from, from + horizon]``, so a PRO is not
            credited with the part of it an agent in transit never flies.
        objective: ``"horizon"``: minimise ``H`` at the horizon's end (plus fuel); ``"time"``:
            the assignment predicted to reach ``completion_h`` soonest
            (``planning.assignment.fastest_assign``), ``H`` at the end where none does.
        completion_h: the completion level of ``H`` (the ``"time"`` objective).
    """

    safe: SafeSet
    horizon_s: float
    grid_step_s: float = 60.0
    fuel_weight: float = 1.0
    n_candidates: int = 60
    seed: int = 0
    transfer_orbits: float = 0.75
    n_impulses: int = 7
    path_samples: int = 61
    predict_from_s: float = 0.0
    objective: str = "time"
    completion_h: float = 0.0


@dataclass(frozen=True, kw_only=True)
class MissionPlan:
    """The result of :func:`plan_mission`.

    Attributes:
        pros: (N,) each agent's assigned PRO.
        assignment: the chosen candidates and their costs.
        candidates: every candidate PRO.
        h_prior: ``H`` with no observation.
        transfers: the insertion transfers (None: every agent already on its PRO).
        transfer_start_s, transfer_end_s: the insertion window [s].
        violations: the safe-set check of the planned trajectories (insertion, then one period
            on the PROs), sampled 10x finer than the enforced path samples.
    """

    pros: tuple[Pro, ...]
    assignment: Assignment
    candidates: tuple[Pro, ...]
    h_prior: float
    transfers: TransferPlan | None
    transfer_start_s: float
    transfer_end_s: float
    violations: list[Violation]

    @property
    def delta_v_mps(self) -> tuple[float, ...]:
        """(N,) each agent's planned delta-v [m/s]."""
        n = len(self.pros)
        if self.transfers is None:
            return (0.0,) * n
        return tuple(float(v) for v in self.transfers.delta_v_mps)

    def burns(
        self, agent: int, tick_of: Callable[[float], int]
    ) -> tuple[tuple[int, ...], tuple[tuple[float, float, float], ...]]:
        """``(ticks, dv_lvlh_mps)`` agent ``agent``'s (row's) impulses summed per tick, in tick
        order: ``tick_of`` maps a plan time [s] to its run tick; impulses under 1e-9 m/s are
        left out (the one rule of the flight plan and the re-plan)."""
        by_tick: dict[int, np.ndarray] = {}
        if self.transfers is not None:
            for tau, dv in zip(
                self.transfers.impulse_times_s,
                self.transfers.delta_v_lvlh_mps[agent],
                strict=True,
            ):
                if float(np.linalg.norm(dv)) > 1e-9:
                    tick = tick_of(float(tau))
                    by_tick[tick] = by_tick.get(tick, np.zeros(3)) + dv
        ticks = tuple(sorted(by_tick))
        return ticks, tuple(
            (float(by_tick[t][0]), float(by_tick[t][1]), float(by_tick[t][2])) for t in ticks
        )


@dataclass(frozen=True)
class TargetModel:
    """What the planner predicts information with (paper eq. "information_gain"): the target's
    visibility model, each POI's importance ``phi``, the sensor's variance coefficient, and the
    chief's mean motion ``n_rad_s`` [rad/s] that the HCW relative orbits turn at. One value for
    the orbit assignment, the re-plans and the fixed PROs' comparison."""

    visibility: VisibilityModel
    importance: np.ndarray
    variance_coeff: float
    n_rad_s: float


def plan_mission(
    target: TargetModel,
    prior_variance: float,
    starts_lvlh: np.ndarray,
    options: PlanningOptions,
    *,
    include: tuple[Pro, ...] = (),
    prior_information: np.ndarray | None = None,
    obstacles: Callable[[np.ndarray], np.ndarray] | None = None,
) -> MissionPlan:
    """Assign one PRO to each agent and plan the safe minimum-fuel insertions onto them.

    Args:
        target: the sensor and target model and the chief's mean motion.
        prior_variance: the prior variance ``w`` of every POI (information ``1 / w``).
        starts_lvlh: (N, 6) each agent's LVLH state at t = 0.
        options: the planning parameters.
        include: PROs always among the candidates (e.g. the scenario's own PROs).
        prior_information: (M,) the information already held per POI (a re-plan: what the
            ground's map holds; default the prior ``1 / w``), so the plan covers what is left.
        obstacles: ``times (T,) -> (K, T, 3)`` positions of spacecraft not planned (a
            passivated or silent agent coasting): candidates that come within the minimum
            separation of them over one period after the insertion are dropped, the insertions
            keep clear of them, and the check reports violations against them (agents
            ``N..N+K-1``).
    """
    starts = np.atleast_2d(np.asarray(starts_lvlh, dtype=float))
    n_rad_s, safe = target.n_rad_s, options.safe
    chosen = assign_pros(
        target,
        prior_variance,
        starts,
        options,
        include=include,
        prior_information=prior_information,
        obstacles=obstacles,
    )
    cands, best, tof = chosen.candidates, chosen.assignment, chosen.tof_s
    pros = chosen.pros
    targets = chosen.arrivals_lvlh[list(best.candidates)]
    t_path = np.linspace(0.0, tof, options.path_samples)
    extra = obstacles(t_path) if obstacles is not None else None
    transfers = insertion_transfers(starts, pros, targets, n_rad_s, tof, t_path, options, extra)
    pos, t_check = planned_trajectories(
        plan_pros=pros,
        starts=starts,
        transfers=transfers,
        n_rad_s=n_rad_s,
        tof_s=tof,
        samples=10 * options.path_samples,
    )
    n = len(pros)
    if obstacles is not None:
        pos = np.concatenate([pos, obstacles(t_check)], axis=0)
    violations = [
        v
        for v in check_trajectories(pos, t_check, safe)
        if min(v.agents) < n  # the obstacles' own keep-out or pairs are not the plan's
    ]
    return MissionPlan(
        pros=pros,
        assignment=best,
        candidates=cands,
        h_prior=chosen.h_prior,
        transfers=transfers,
        transfer_start_s=0.0,
        transfer_end_s=tof if transfers is not None else 0.0,
        violations=violations,
    )


@dataclass(frozen=True, kw_only=True)
class AssignedPros:
    """The orbit assignment of a planning pass (:func:`assign_pros`).

    Attributes:
        pros: (N,) each agent's assigned PRO.
        assignment: the chosen candidates and their costs.
        candidates: every candidate PRO.
        arrivals_lvlh: (C, 6) each candidate's state at the end of the insertion.
        tof_s: the insertion's time of flight [s].
        h_prior: ``H`` with no observation (or with ``prior_information``).
    """

    pros: tuple[Pro, ...]
    assignment: Assignment
    candidates: tuple[Pro, ...]
    arrivals_lvlh: np.ndarray
    tof_s: float
    h_prior: float


def assign_pros(
    target: TargetModel,
    prior_variance: float,
    starts_lvlh: np.ndarray,
    options: PlanningOptions,
    *,
    include: tuple[Pro, ...] = (),
    prior_information: np.ndarray | None = None,
    obstacles: Callable[[np.ndarray], np.ndarray] | None = None,
) -> AssignedPros:
    """The orbit assignment alone (the first half of :func:`plan_mission`, same arguments):
    safe candidates, their predicted information on the horizon grid, the two-impulse insertion
    fuel from ``starts_lvlh``, then the objective of ``options`` (``horizon``: greedy + swaps
    from the better of greedy and staying; ``time``: ``planning.assignment.fastest_assign``)."""
    starts = np.atleast_2d(np.asarray(starts_lvlh, dtype=float))
    visibility, importance, n_rad_s = target.visibility, target.importance, target.n_rad_s
    variance_coeff = target.variance_coeff
    safe = options.safe
    cands = candidate_pros(
        options.n_candidates,
        n_rad_s,
        seed=options.seed,
        keep_out_radius_m=safe.keep_out_radius_m,
        reach_m=safe.max_range_m,
        include=include,
    )
    tof = options.transfer_orbits * orbital_period_s(n_rad_s)
    if obstacles is not None:
        cands = clear_of_obstacles(cands, obstacles, n_rad_s, tof, safe.min_separation_m)
    step = step_gains_for(visibility, cands, variance_coeff, n_rad_s, options)  # (C, K, M)
    arrivals = np.stack([pro_state_lvlh(p, n_rad_s, tof) for p in cands])  # (C, 6)
    fuel = two_impulse_delta_v_mps(starts[:, None, :], arrivals[None, :, :], n_rad_s, tof)
    sep = min_pairwise_separation_m(pro_positions_grid_m(cands, n_rad_s, period_grid_s(n_rad_s)))
    prior = (
        np.full(len(importance), 1.0 / prior_variance)
        if prior_information is None
        else np.asarray(prior_information, dtype=float)
    )
    problem = AssignmentProblem(
        gains=step.sum(axis=1),
        prior_information=prior,
        importance=np.asarray(importance, dtype=float),
        fuel_mps=fuel,
        fuel_weight=options.fuel_weight,
        compatible=sep >= safe.min_separation_m,
    )

    def solve(p: AssignmentProblem) -> Assignment:
        start = greedy_assign(p)
        stay = staying_assignment(p, cands, starts, n_rad_s)
        if stay is not None and stay.cost < start.cost:
            start = stay
        return improve_by_swaps(p, start)

    if options.objective == "time":
        best = fastest_assign(
            np.cumsum(step, axis=1, out=step), problem, options.completion_h, solve
        ).assignment
    else:
        best = solve(problem)
    return AssignedPros(
        pros=tuple(cands[c] for c in best.candidates),
        assignment=best,
        candidates=cands,
        arrivals_lvlh=arrivals,
        tof_s=tof,
        h_prior=total_cost(prior, problem.importance),
    )


def staying_assignment(
    problem: AssignmentProblem, cands: tuple[Pro, ...], starts: np.ndarray, n_rad_s: float
) -> Assignment | None:
    """The assignment "every agent stays on the PRO it starts on", if each start is on a candidate
    and the assignment is feasible (else None): the plan starts from the better of it and greedy,
    so a re-plan is never worse than not moving."""
    at_start = np.stack([pro_state_lvlh(p, n_rad_s, 0.0) for p in cands])
    picks = []
    for x in starts:
        hit = np.flatnonzero(np.all(np.isclose(at_start, x, rtol=0.0, atol=1e-9), axis=1))
        if hit.size == 0:
            return None
        picks.append(int(hit[0]))
    chosen = tuple(picks)
    if not problem.feasible(chosen):
        return None
    reduction = tuple(
        problem.h(chosen[:i]) - problem.h(chosen[: i + 1]) for i in range(len(chosen))
    )
    return Assignment(
        candidates=chosen,
        cost=problem.cost(chosen),
        h=problem.h(chosen),
        h_reduction=reduction,
        evaluations=0,
    )


def insertion_transfers(
    starts: np.ndarray,
    pros: tuple[Pro, ...],
    targets: np.ndarray,
    n_rad_s: float,
    tof_s: float,
    t_path_s: np.ndarray,
    options: PlanningOptions,
    extra_obstacles_lvlh_m: np.ndarray | None = None,
) -> TransferPlan | None:
    """The safe insertions of the agents not already on their assigned PRO (None: none moves).

    The agents that stay coast on their PROs and are obstacles the movers keep the minimum
    separation from, as are ``extra_obstacles_lvlh_m`` ((K, T, 3) at ``t_path_s``: spacecraft
    not planned); the result lists every agent (zero impulses for those that stay).
    """
    on_pro = np.stack([pro_state_lvlh(p, n_rad_s, 0.0) for p in pros])
    moving = ~np.all(np.isclose(starts, on_pro, rtol=0.0, atol=1e-9), axis=1)
    if not moving.any():
        return None
    staying = [p for p, m in zip(pros, moving, strict=True) if not m]
    obstacles = pro_positions_grid_m(tuple(staying), n_rad_s, t_path_s) if staying else None
    if extra_obstacles_lvlh_m is not None and len(extra_obstacles_lvlh_m):
        extra = np.asarray(extra_obstacles_lvlh_m, dtype=float)
        obstacles = extra if obstacles is None else np.concatenate([obstacles, extra], axis=0)
    times = np.linspace(0.0, tof_s, options.n_impulses)
    plan = min_fuel_transfers(
        starts[moving],
        targets[moving],
        n_rad_s,
        t0_s=0.0,
        tf_s=tof_s,
        impulse_times_s=times,
        path_times_s=t_path_s,
        keep_out_radius_m=options.safe.keep_out_radius_m,
        min_separation_m=options.safe.min_separation_m,
        obstacles_lvlh_m=obstacles,
    )
    dv = np.zeros((len(pros), len(times), 3))
    dv[moving] = plan.delta_v_lvlh_mps
    return TransferPlan(
        impulse_times_s=plan.impulse_times_s,
        delta_v_lvlh_mps=dv,
        delta_v_mps=np.linalg.norm(dv, axis=2).sum(axis=1),
        iterations=plan.iterations,
        max_slack_m=plan.max_slack_m,
        status=plan.status,
    )


def clear_of_obstacles(
    cands: tuple[Pro, ...],
    obstacles: Callable[[np.ndarray], np.ndarray],
    n_rad_s: float,
    tof_s: float,
    min_separation_m: float,
) -> tuple[Pro, ...]:
    """The candidates that keep ``min_separation_m`` from every obstacle over one period after
    the insertion (2 deg steps; at least one candidate is always kept: the farthest)."""
    t = tof_s + period_grid_s(n_rad_s)
    obs = obstacles(t)  # (K, T, 3)
    if not len(obs):
        return cands
    pos = pro_positions_grid_m(cands, n_rad_s, t)  # (C, T, 3)
    gap = np.linalg.norm(pos[:, None, :, :] - obs[None, :, :, :], axis=3).min(axis=(1, 2))
    keep = [c for c, g in zip(cands, gap, strict=True) if g >= min_separation_m]
    return tuple(keep) if keep else (cands[int(np.argmax(gap))],)


def horizon_grid_s(options: PlanningOptions) -> tuple[np.ndarray, float]:
    """``(t (T,), dt)``: the coarse prediction grid, the midpoints of ``ceil(horizon / step)``
    equal steps of the horizon."""
    steps = max(1, math.ceil(options.horizon_s / options.grid_step_s))
    dt = options.horizon_s / steps
    return options.predict_from_s + (np.arange(steps) + 0.5) * dt, dt


def step_gains_for(
    visibility: VisibilityModel,
    pros: tuple[Pro, ...],
    variance_coeff: float,
    n_rad_s: float,
    options: PlanningOptions,
) -> np.ndarray:
    """(C, K, M) the information each PRO gathers in each step of the horizon grid
    (:func:`horizon_grid_s`; ``planning.assignment.step_gains``)."""
    grid, dt = horizon_grid_s(options)
    return step_gains(visibility, pro_positions_grid_m(pros, n_rad_s, grid), dt, variance_coeff)


def predicted_gains(
    visibility: VisibilityModel,
    pros: tuple[Pro, ...],
    variance_coeff: float,
    n_rad_s: float,
    options: PlanningOptions,
) -> np.ndarray:
    """(C, M) the information each PRO gathers over the horizon (``planning.assignment``)."""
    return step_gains_for(visibility, pros, variance_coeff, n_rad_s, options).sum(axis=1)


def predicted_h(
    target: TargetModel, prior_variance: float, pros: tuple[Pro, ...], options: PlanningOptions
) -> float:
    """``H`` at the horizon with ``pros`` flown, by the assignment's predictor (e.g. the
    scenario's fixed PROs, for comparison)."""
    gains = predicted_gains(target.visibility, pros, target.variance_coeff, target.n_rad_s, options)
    return total_cost(
        1.0 / prior_variance + gains.sum(axis=0), np.asarray(target.importance, dtype=float)
    )


def predicted_completion_s(
    target: TargetModel, prior_variance: float, pros: tuple[Pro, ...], options: PlanningOptions
) -> float | None:
    """When ``H`` reaches ``options.completion_h`` with ``pros`` flown, by the assignment's
    predictor: the end of the first grid step at or below it [s, from ``predict_from_s``];
    None if not within the horizon (``planning.assignment.completion_step``)."""
    step = step_gains_for(target.visibility, pros, target.variance_coeff, target.n_rad_s, options)
    phi = np.asarray(target.importance, dtype=float)
    k, _ = completion_step(
        np.cumsum(step, axis=1),
        np.full(len(phi), 1.0 / prior_variance),
        phi,
        tuple(range(len(pros))),
        options.completion_h,
    )
    if k is None:
        return None
    _, dt = horizon_grid_s(options)
    return (k + 1) * dt


def planned_trajectories(
    *,
    plan_pros: tuple[Pro, ...],
    starts: np.ndarray,
    transfers: TransferPlan | None,
    n_rad_s: float,
    tof_s: float,
    samples: int,
) -> tuple[np.ndarray, np.ndarray]:
    """``(pos (N, T, 3), t (T,))`` the planned HCW positions: the insertion (when there is
    one) sampled ``samples`` times, then one period on the PROs."""
    period = period_grid_s(n_rad_s)
    if transfers is None:
        return pro_positions_grid_m(plan_pros, n_rad_s, period), period
    t_ins = np.linspace(0.0, tof_s, samples)
    ins = np.stack(
        [
            propagate_with_impulses(
                starts[i],
                n_rad_s,
                0.0,
                transfers.impulse_times_s,
                transfers.delta_v_lvlh_mps[i],
                t_ins,
            )[:, :3]
            for i in range(starts.shape[0])
        ]
    )
    after = tof_s + period[1:]
    on = pro_positions_grid_m(plan_pros, n_rad_s, after)
    return np.concatenate([ins, on], axis=1), np.concatenate([t_ins, after])
