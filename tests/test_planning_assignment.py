"""Orbit assignment (planning.assignment): lazy greedy is greedy, its measured gap to the exhaustive
optimum on small instances with the project's own visibility model, and the safe set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.inspection.orbits import orbital_period_s, pro_state_lvlh
from swarm_fdir.inspection.world import build_world
from swarm_fdir.planning.assignment import (
    AssignmentProblem,
    exhaustive_assign,
    gain_matrix,
    greedy_assign,
    improve_by_swaps,
)
from swarm_fdir.planning.family import candidate_pros, period_grid_s, pro_positions_grid_m
from swarm_fdir.planning.safe_set import min_pairwise_separation_m
from swarm_fdir.planning.transfer import two_impulse_delta_v_mps
from swarm_fdir.scenario.load import load_scenario
from swarm_fdir.scenario.views import world_spec

SHORT = Path(__file__).resolve().parents[1] / "scenarios" / "short.toml"


@pytest.fixture(scope="module")
def world():
    return build_world(world_spec(load_scenario(SHORT)))


def _problem(world, seed: int, n_agents: int, fuel_weight: float, horizon_s: float = 300.0):
    n = world.n_rad_s
    tof = 0.75 * orbital_period_s(n)
    cands = candidate_pros(10, n, seed=seed, keep_out_radius_m=15.0, reach_m=250.0)
    steps = 20
    grid = (np.arange(steps) + 0.5) * horizon_s / steps
    gains = gain_matrix(
        world.visibility, pro_positions_grid_m(cands, n, grid), horizon_s / steps, 1e-4
    )
    starts = candidate_pros(n_agents, n, seed=100 + seed, keep_out_radius_m=15.0, reach_m=250.0)
    x0 = np.stack([pro_state_lvlh(p, n, 0.0) for p in starts])
    xf = np.stack([pro_state_lvlh(p, n, tof) for p in cands])
    sep = min_pairwise_separation_m(pro_positions_grid_m(cands, n, period_grid_s(n)))
    return AssignmentProblem(
        gains=gains,
        prior_information=np.ones(gains.shape[1]),
        importance=world.pois.importance,
        fuel_mps=two_impulse_delta_v_mps(x0[:, None], xf[None], n, tof),
        fuel_weight=fuel_weight,
        compatible=sep >= 10.0,
    )


def _plain_greedy(problem: AssignmentProblem) -> tuple[int, ...]:
    n, c_count = problem.fuel_mps.shape
    chosen: dict[int, int] = {}
    while len(chosen) < n:
        best = None
        for i in set(range(n)) - set(chosen):
            for c in range(c_count):
                trial = {**chosen, i: c}
                if not problem.feasible(tuple(trial.values())):
                    continue
                gain = problem.h(tuple(chosen.values())) - problem.h(tuple(trial.values()))
                value = gain - problem.fuel_weight * problem.fuel_mps[i, c]
                if best is None or value > best[0] + 1e-15:
                    best = (value, i, c)
        assert best is not None
        chosen[best[1]] = best[2]
    return tuple(chosen[i] for i in range(n))


def test_lazy_greedy_picks_what_plain_greedy_picks_with_fewer_evaluations(world):
    for seed in range(3):
        problem = _problem(world, seed, 3, fuel_weight=20.0)
        lazy = greedy_assign(problem)
        assert lazy.candidates == _plain_greedy(problem)
        assert lazy.evaluations < 3 * 10
        assert sum(lazy.h_reduction) == pytest.approx(problem.h(()) - lazy.h, rel=1e-12)
        assert problem.feasible(lazy.candidates)


def test_measured_gap_to_the_exhaustive_optimum(world):
    """Seeds 0-3, N = 2 and 3, 10 candidates, fuel weight 0, 20 and 200 (H per m/s; H0 = 200):
    the fraction of the optimal improvement ``(J0 - J) / (J0 - J*)`` reached. Measured: greedy
    alone >= 0.92 (mean 0.99), with the swap local search >= 0.97 (docs/planning.md)."""
    greedy, swapped = [], []
    for seed in range(4):
        for n_agents in (2, 3):
            for weight in (0.0, 20.0, 200.0):
                problem = _problem(world, seed, n_agents, weight)
                opt = exhaustive_assign(problem)
                g = greedy_assign(problem)
                s = improve_by_swaps(problem, g)
                j0 = problem.h(())
                assert opt.cost <= s.cost + 1e-12 <= g.cost + 2e-12
                assert problem.feasible(s.candidates) and problem.feasible(opt.candidates)
                greedy.append((j0 - g.cost) / (j0 - opt.cost))
                swapped.append((j0 - s.cost) / (j0 - opt.cost))
    assert min(greedy) >= 0.9 and min(swapped) >= 0.95
    assert np.mean(swapped) >= 0.99


def test_pairs_closer_than_the_separation_are_never_chosen_together(world):
    problem = _problem(world, 0, 3, fuel_weight=0.0)
    free = greedy_assign(
        AssignmentProblem(**{**problem.__dict__, "compatible": np.ones_like(problem.compatible)})
    )
    a, b = free.candidates[:2]
    compatible = problem.compatible.copy()
    compatible[a, b] = compatible[b, a] = False
    constrained = AssignmentProblem(**{**problem.__dict__, "compatible": compatible})
    for solve in (greedy_assign, exhaustive_assign):
        picked = solve(constrained).candidates
        assert not {a, b} <= set(picked)


def test_fuel_weight_keeps_agents_on_their_own_orbits_when_they_are_candidates(world):
    """Each agent starts on a candidate; a heavy fuel weight makes any move cost more than any
    information it buys: the assignment is the start, at zero delta-v."""
    problem = _problem(world, 1, 3, fuel_weight=0.0)
    fuel = problem.fuel_mps.copy()
    fuel[:, :3] = 1.0
    for i in range(3):
        fuel[i, i] = 0.0
    every = np.ones_like(problem.compatible)
    heavy = AssignmentProblem(
        **{**problem.__dict__, "fuel_mps": fuel, "fuel_weight": 1e6, "compatible": every}
    )
    assert greedy_assign(heavy).candidates == (0, 1, 2)
    assert exhaustive_assign(heavy).candidates == (0, 1, 2)


def test_the_coarse_predictor_agrees_with_the_nominal_predictor(world):
    """The assignment's H (15 s grid, camera at the target centre) against the project's nominal
    predictor (1 s ticks, the pointing policy, ``inspection.prediction.NominalSwarm``) on the
    scenario's PROs over the 300 s run: within 10 % (measured 0.424 vs 0.441)."""
    from swarm_fdir.inspection.prediction import NominalSwarm
    from swarm_fdir.planning.mission import PlanningOptions, TargetModel, predicted_h
    from swarm_fdir.planning.safe_set import SafeSet

    scenario = load_scenario(SHORT)
    safe = SafeSet(keep_out_radius_m=12.0, min_separation_m=10.0, max_range_m=250.0)
    options = PlanningOptions(safe=safe, horizon_s=300.0, grid_step_s=15.0)
    target = TargetModel(world.visibility, world.pois.importance, 1e-4, world.n_rad_s)
    coarse = predicted_h(target, 1.0, world.pros, options)
    nominal = NominalSwarm(
        world,
        prior_variance=1.0,
        variance_coeff=1e-4,
        dt_s=1.0,
        slew_rate_rad_s=scenario.sensor.slew_rate_rad_s,
        consensus_every=60,
    )
    for _ in range(300):
        nominal.step()
    assert coarse == pytest.approx(nominal.map.cost(), rel=0.1)
    assert coarse < 0.01 * float(world.pois.importance.sum())  # and both far below the prior
