"""Orbit assignment: choose N informative PROs (the paper's "orbit assignment phase"; Problem 1,
eq. "info_problem_cost", with the trajectories restricted to PROs; docs/planning.md "Assignment").

Objective of an assignment ``a`` (agent i flies candidate ``a_i``)::

    J(a) = H(a) + lambda * sum_i dv(i, a_i),     H(a) = sum_s phi(s) / (I0(s) + sum_i G[a_i, s])

``G[c, s]`` is the information candidate c gathers on POI s over the horizon, predicted with the
project's sensor and visibility model (``inspection.visibility``, ``inspection.information``) on a
coarse time grid, the camera pointed at the target centre; ``dv(i, c)`` the insertion delta-v
(the two-impulse HCW closed form, ``planning.transfer``). Constraints: each candidate stays in the
safe set on its own (``planning.family``), and every two chosen PROs stay ``min_separation_m`` apart
over a whole period (PROs share the chief's period, so that bounds all time).

``f(S) = H(empty) - H(S)`` is monotone submodular in the chosen set ``S`` (a concave function,
``1/I0 - 1/(I0 + x)``, of a non-negative modular sum, summed over POIs), and each agent taking one
PRO is a partition matroid; the fuel term is modular. Greedy on (agent, candidate) pairs with lazy
evaluation (Minoux's accelerated greedy): a candidate's information gain only shrinks as others
are chosen, and the cheapest insertion among the still-free agents only grows, so a stale
value is an upper bound and a candidate whose fresh value still tops the heap is the best pair.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.information import information_gain, total_cost
from swarm_fdir.inspection.visibility import VisibilityModel

CHUNK_CAMERAS = 4096
"""Camera positions per visibility query (bounds the (C, M) work arrays)."""


def step_gains(
    visibility: VisibilityModel,
    pos_lvlh_m: np.ndarray,
    dt_s: float,
    variance_coeff: float,
) -> np.ndarray:
    """(C, T, M) information each of C trajectories gathers on each POI at each of T samples.

    ``dI = dt / (k d^2)`` where visible (paper eq. "information_gain";
    ``inspection.information.information_gain``), the boresight pointed at the target centre
    (the nominal predictor's initial attitude, ``inspection.prediction.NominalSwarm``).

    Args:
        visibility: the scenario's visibility engine (target-centred LVLH = body frame).
        pos_lvlh_m: (C, T, 3) sampled positions [m].
        dt_s: grid step [s] (each sample stands for ``dt_s`` of observation).
        variance_coeff: ``k`` [1/(m^2 s)].
    """
    pos = np.asarray(pos_lvlh_m, dtype=float)
    c, t = pos.shape[:2]
    flat = pos.reshape(-1, 3)
    out = np.zeros((c * t, visibility.pois.count))
    for a in range(0, flat.shape[0], CHUNK_CAMERAS):
        p = flat[a : a + CHUNK_CAMERAS]
        vis = visibility.query(p, -p)
        out[a : a + len(p)] = information_gain(vis.visible, vis.range_m, dt_s, variance_coeff)
    return out.reshape(c, t, -1)


def gain_matrix(
    visibility: VisibilityModel,
    pos_lvlh_m: np.ndarray,
    dt_s: float,
    variance_coeff: float,
) -> np.ndarray:
    """(C, M) information each of C trajectories gathers on each POI over the sampled horizon:
    ``sum_t dI`` of :func:`step_gains` (same arguments)."""
    return step_gains(visibility, pos_lvlh_m, dt_s, variance_coeff).sum(axis=1)


@dataclass(frozen=True, kw_only=True)
class AssignmentProblem:
    """The data of one assignment.

    Attributes:
        gains: (C, M) information per candidate over the horizon (:func:`gain_matrix`).
        prior_information: (M,) ``I0 = 1/w``.
        importance: (M,) ``phi``.
        fuel_mps: (N, C) insertion delta-v of agent i onto candidate c [m/s].
        fuel_weight: ``lambda`` [H per m/s].
        compatible: (C, C) bool, the two candidates keep the minimum separation.
    """

    gains: np.ndarray
    prior_information: np.ndarray
    importance: np.ndarray
    fuel_mps: np.ndarray
    fuel_weight: float
    compatible: np.ndarray

    @property
    def n_agents(self) -> int:
        """N."""
        return int(self.fuel_mps.shape[0])

    def h(self, chosen: tuple[int, ...]) -> float:
        """``H`` at the horizon with the candidates ``chosen`` flown."""
        info = self.prior_information + self.gains[list(chosen)].sum(axis=0)
        return total_cost(info, self.importance)

    def cost(self, assignment: tuple[int, ...]) -> float:
        """``J(a)`` for ``assignment[i]`` = agent i's candidate."""
        fuel = sum(float(self.fuel_mps[i, c]) for i, c in enumerate(assignment))
        return self.h(assignment) + self.fuel_weight * fuel

    def feasible(self, assignment: tuple[int, ...]) -> bool:
        """Distinct candidates, pairwise compatible."""
        return len(set(assignment)) == len(assignment) and all(
            self.compatible[a, b] for a, b in itertools.combinations(assignment, 2)
        )


@dataclass(frozen=True, kw_only=True)
class Assignment:
    """A solution.

    Attributes:
        candidates: (N,) candidate index of each agent.
        cost: ``J``.
        h: ``H`` at the horizon.
        h_reduction: (N,) the drop of ``H`` each agent's PRO brought when it was chosen (greedy
            order; they add up to ``H(prior) - h``).
        evaluations: objective evaluations spent.
    """

    candidates: tuple[int, ...]
    cost: float
    h: float
    h_reduction: tuple[float, ...]
    evaluations: int


def greedy_assign(problem: AssignmentProblem) -> Assignment:
    """Lazy greedy over (agent, candidate) pairs (module doc).

    Raises:
        ValueError: no feasible assignment was found greedily (too few compatible candidates).
    """
    n, c_count = problem.fuel_mps.shape
    phi, gains = problem.importance, problem.gains
    info = problem.prior_information.copy()
    h_now = total_cost(info, phi)
    free = np.ones(n, dtype=bool)
    chosen: dict[int, int] = {}
    reduction: dict[int, float] = {}
    evaluations = 0

    def value(c: int) -> tuple[float, int]:
        nonlocal evaluations
        evaluations += 1
        gain = h_now - total_cost(info + gains[c], phi)
        fuel = np.where(free, problem.fuel_mps[:, c], np.inf)
        agent = int(np.argmin(fuel))
        return gain - problem.fuel_weight * float(fuel[agent]), agent

    heap = [(-value(c)[0], c) for c in range(c_count)]
    heapq.heapify(heap)
    while len(chosen) < n:
        if not heap:
            raise ValueError(f"only {len(chosen)} of {n} agents got a compatible PRO")
        _, c = heapq.heappop(heap)
        if not all(problem.compatible[c, o] for o in chosen.values()):
            continue  # compatibility only gets stricter: never again
        fresh, agent = value(c)
        if heap and -heap[0][0] > fresh + 1e-15:
            heapq.heappush(heap, (-fresh, c))
            continue
        h_next = total_cost(info + gains[c], phi)
        reduction[agent] = h_now - h_next
        info = info + gains[c]
        h_now = h_next
        chosen[agent] = c
        free[agent] = False
    cands = tuple(chosen[i] for i in range(n))
    return Assignment(
        candidates=cands,
        cost=problem.cost(cands),
        h=problem.h(cands),
        h_reduction=tuple(reduction[i] for i in range(n)),
        evaluations=evaluations,
    )


def exhaustive_assign(problem: AssignmentProblem) -> Assignment:
    """The optimum by enumerating every feasible ordered N-tuple (small instances only)."""
    n, c_count = problem.fuel_mps.shape
    best: tuple[float, tuple[int, ...]] | None = None
    evaluations = 0
    for combo in itertools.combinations(range(c_count), n):
        if not problem.feasible(combo):
            continue
        h = problem.h(combo)
        for perm in itertools.permutations(combo):
            evaluations += 1
            fuel = float(problem.fuel_mps[np.arange(n), list(perm)].sum())
            cost = h + problem.fuel_weight * fuel
            if best is None or cost < best[0]:
                best = (cost, perm)
    if best is None:
        raise ValueError("no feasible assignment")
    cands = best[1]
    reductions = [problem.h(cands[:i]) - problem.h(cands[: i + 1]) for i in range(n)]
    return Assignment(
        candidates=cands,
        cost=best[0],
        h=problem.h(cands),
        h_reduction=tuple(reductions),
        evaluations=evaluations,
    )


def improve_by_swaps(
    problem: AssignmentProblem, start: Assignment, max_passes: int = 20
) -> Assignment:
    """Local search from ``start``: move one agent to an unused compatible candidate, or exchange
    two agents' candidates, whenever it lowers ``J``; until no such move helps (or ``max_passes``).

    Greedy alone leaves a gap where two PROs that together cover the target beat the single best
    one plus its best complement (measured in bench/bench_planning.py); one-move local search
    closes most of it at ``N (C + N)`` evaluations a pass.
    """
    n, c_count = problem.fuel_mps.shape
    current = list(start.candidates)
    best = problem.cost(tuple(current))
    evaluations = start.evaluations
    for _ in range(max_passes):
        improved = False
        for i in range(n):
            others = current[:i] + current[i + 1 :]
            for c in range(c_count):
                if c in current or not all(problem.compatible[c, o] for o in others):
                    continue
                trial = current[:i] + [c] + current[i + 1 :]
                evaluations += 1
                cost = problem.cost(tuple(trial))
                if cost < best - 1e-12:
                    current, best, improved = trial, cost, True
        for i, j in itertools.combinations(range(n), 2):
            trial = list(current)
            trial[i], trial[j] = trial[j], trial[i]
            evaluations += 1
            cost = problem.cost(tuple(trial))
            if cost < best - 1e-12:
                current, best, improved = trial, cost, True
        if not improved:
            break
    cands = tuple(current)
    # marginal reductions in the greedy order of the start, then the rest
    order = sorted(range(n), key=lambda a: -start.h_reduction[a])
    reduction = [0.0] * n
    for k, a in enumerate(order):
        before = tuple(cands[b] for b in order[:k])
        reduction[a] = problem.h(before) - problem.h(before + (cands[a],))
    return Assignment(
        candidates=cands,
        cost=best,
        h=problem.h(cands),
        h_reduction=tuple(reduction),
        evaluations=evaluations,
    )


def completion_step(
    cumulative_gains: np.ndarray,
    prior_information: np.ndarray,
    importance: np.ndarray,
    chosen: tuple[int, ...],
    level: float,
) -> tuple[int | None, float]:
    """``(k, H_end)``: the first grid step ``k`` at whose end the predicted ``H`` of ``chosen`` is at
    or below ``level`` (None: not within the grid), and ``H`` at the grid's end.

    ``H_k = sum_s phi_s / (I0_s + sum_i G[a_i, k, s])`` (paper eq. "info_problem_cost") with
    ``cumulative_gains`` (C, K, M) the information gathered up to the end of each step.
    """
    info = prior_information[None, :] + cumulative_gains[list(chosen)].sum(axis=0)  # (K, M)
    h = (importance[None, :] / info).sum(axis=1)
    hit = np.flatnonzero(h <= level)
    return (int(hit[0]) if len(hit) else None), float(h[-1])


@dataclass(frozen=True, kw_only=True)
class TimedAssignment:
    """A solution of :func:`fastest_assign`.

    Attributes:
        assignment: the chosen candidates, its ``cost``, ``h`` and reductions on the whole
            horizon (``problem``'s gains), as every objective reports them.
        step: the horizon step the assignment was solved at.
        completion_step: the first step at whose end the predicted ``H`` reaches the level
            (None: not within the grid).
        h_end: the predicted ``H`` at the grid's end.
        probes: horizons solved.
    """

    assignment: Assignment
    step: int
    completion_step: int | None
    h_end: float
    probes: int

    def key(self) -> tuple[float, float]:
        """Ordered: predicted completion first (never: infinite), then ``H`` at the grid's end."""
        return (math.inf if self.completion_step is None else self.completion_step, self.h_end)


def fastest_assign(
    cumulative_gains: np.ndarray,
    problem: AssignmentProblem,
    level: float,
    solve: Callable[[AssignmentProblem], Assignment],
) -> TimedAssignment:
    """The assignment predicted to bring ``H`` to ``level`` soonest (``[planning] objective =
    "time"``; docs/planning.md "Assignment").

    The mission metric is a covering time, ``T(a) = min {t : H_t(a) <= level}``; its optimum is
    ``min {t : min_a H_t(a) <= level}``, and ``min_a H_t(a)`` never increases with ``t``
    (information only accumulates, paper eq. "information_gain"). So the horizon is bisected:
    each probe ``k`` is the coverage problem "minimise ``H`` at the end of step ``k``" (the
    submodular objective of the module doc, with ``problem``'s fuel term, solved by ``solve``:
    greedy + swaps), feasible when its ``H_k <= level``. The smallest feasible probe's solution
    is kept -- or, since ``solve`` is approximate, whichever probed solution is predicted to
    complete first on its whole ``H(t)`` curve (a tie, or none completing, on ``H`` at the end).
    When no probe reaches the level within the grid, the last step's solution (minimum final
    ``H``) is among those compared. ``1 + ceil(log2 K)`` probes.

    Args:
        cumulative_gains: (C, K, M) information per candidate up to the end of each step.
        problem: the assignment on the whole horizon (its ``gains`` are replaced per probe; the
            result's costs are taken on it).
        level: the completion level of ``H``.
        solve: one horizon's assignment.
    """
    steps = cumulative_gains.shape[1]
    solved: dict[int, TimedAssignment] = {}

    def probe(k: int) -> TimedAssignment:
        if k not in solved:
            at_k = dataclasses.replace(problem, gains=cumulative_gains[:, k, :])
            a = solve(at_k)
            done, h_end = completion_step(
                cumulative_gains,
                problem.prior_information,
                problem.importance,
                a.candidates,
                level,
            )
            solved[k] = TimedAssignment(
                assignment=a, step=k, completion_step=done, h_end=h_end, probes=0
            )
        return solved[k]

    lo, hi = 0, steps - 1
    if probe(hi).assignment.h <= level:
        while lo < hi:
            mid = (lo + hi) // 2
            if probe(mid).assignment.h <= level:
                hi = mid
            else:
                lo = mid + 1
        probe(lo)
    best = min(solved.values(), key=lambda s: (s.key(), s.step))
    return dataclasses.replace(
        best, assignment=at_horizon(problem, best.assignment), probes=len(solved)
    )


def at_horizon(problem: AssignmentProblem, a: Assignment) -> Assignment:
    """``a`` with its cost, ``H`` and per-agent reductions taken on ``problem`` (e.g. the whole
    horizon, for a solution found at a shorter probe horizon); reductions in agent order, adding
    up to ``H(prior) - h``."""
    cands = a.candidates
    reductions = tuple(problem.h(cands[:i]) - problem.h(cands[: i + 1]) for i in range(len(cands)))
    return dataclasses.replace(
        a, cost=problem.cost(cands), h=problem.h(cands), h_reduction=reductions
    )
