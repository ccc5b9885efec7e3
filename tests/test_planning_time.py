"""The assignment's "time" objective (planning.assignment.fastest_assign): minimum predicted
time to the completion level, exact with an exact solver, and the assigned-PRO runs
(``[planning] pros = "assigned"``) it serves."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.app.outputs import build_summary, merge_events
from swarm_fdir.inspection.orbits import orbital_period_s
from swarm_fdir.inspection.world import build_world
from swarm_fdir.planning.assignment import (
    AssignmentProblem,
    completion_step,
    exhaustive_assign,
    fastest_assign,
    greedy_assign,
    improve_by_swaps,
    step_gains,
)
from swarm_fdir.planning.family import candidate_pros, pro_positions_grid_m
from swarm_fdir.scenario import PlanningConfig, ScenarioError, load_scenario
from swarm_fdir.scenario.codec import scenario_from_dict, scenario_to_dict
from swarm_fdir.scenario.views import world_spec
from swarm_fdir.wire.worldcache import world_for

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "scenarios" / "short.toml"


def _toy(gains_per_step: np.ndarray, n_agents: int) -> tuple[np.ndarray, AssignmentProblem]:
    """(C, K, M) per-step gains -> (cumulative, problem) with unit prior and importance, no fuel."""
    cum = np.cumsum(gains_per_step, axis=1)
    c, _, m = gains_per_step.shape
    return cum, AssignmentProblem(
        gains=cum[:, -1, :],
        prior_information=np.ones(m),
        importance=np.ones(m),
        fuel_mps=np.zeros((n_agents, c)),
        fuel_weight=0.0,
        compatible=np.ones((c, c), dtype=bool),
    )


def test_time_objective_picks_the_early_finisher_that_the_horizon_objective_misses():
    # two POIs, 10 steps. Candidate 0 sees both POIs at once from step 0 (completes early, then
    # nothing); candidate 1 gathers far more but only late. One agent, level H <= 1.0.
    g = np.zeros((2, 10, 2))
    g[0, 0, :] = 3.0  # H after step 0: 2 * 1 / (1 + 3) = 0.5
    g[1, 8:, :] = 50.0  # H at the end: 2 / 101: better at the horizon
    cum, problem = _toy(g, 1)

    def solve(p):
        return improve_by_swaps(p, greedy_assign(p))

    assert solve(problem).candidates == (1,)  # the horizon objective
    timed = fastest_assign(cum, problem, 1.0, solve)
    assert timed.assignment.candidates == (0,)
    assert timed.completion_step == 0
    assert completion_step(cum, problem.prior_information, problem.importance, (1,), 1.0)[0] == 8


def test_fastest_assign_with_an_exact_solver_is_the_minimum_completion_time():
    rng = np.random.default_rng(5)
    for trial in range(20):
        c, k, m, n = 6, 12, 8, 2
        g = rng.exponential(0.05, size=(c, k, m)) * (rng.random((c, k, m)) < 0.3)
        cum, problem = _toy(g, n)
        level = float(rng.uniform(2.0, 6.0))
        curves = [
            completion_step(cum, problem.prior_information, problem.importance, a, level)
            for a in itertools.permutations(range(c), n)
        ]
        brute = min((np.inf if k_ is None else k_, h) for k_, h in curves)
        got = fastest_assign(cum, problem, level, exhaustive_assign)
        assert got.key()[0] == brute[0], trial
        if brute[0] == np.inf:  # nobody completes: the minimum final H
            assert got.h_end == pytest.approx(brute[1])
        assert got.probes <= 2 + int(np.ceil(np.log2(k)))


def test_time_objective_never_predicts_later_than_the_horizon_objective_on_the_real_model():
    world = build_world(world_spec(load_scenario(SHORT)))
    n = world.n_rad_s
    cands = candidate_pros(24, n, seed=3, keep_out_radius_m=15.0, reach_m=250.0)
    t = (np.arange(30) + 0.5) * 20.0
    step = step_gains(world.visibility, pro_positions_grid_m(cands, n, t), 20.0, 1e-4)
    cum = np.cumsum(step, axis=1)
    m = step.shape[2]
    problem = AssignmentProblem(
        gains=cum[:, -1, :],
        prior_information=np.ones(m),
        importance=world.pois.importance,
        fuel_mps=np.zeros((3, len(cands))),
        fuel_weight=0.0,
        compatible=np.ones((len(cands), len(cands)), dtype=bool),
    )

    def solve(p):
        return improve_by_swaps(p, greedy_assign(p))

    horizon = solve(problem)
    h_curve = completion_step(
        cum, problem.prior_information, problem.importance, horizon.candidates, 0.0
    )
    level = float(np.median([h_curve[1], float(np.sum(world.pois.importance))]))  # reachable
    timed = fastest_assign(cum, problem, level, solve)
    k_h = completion_step(
        cum, problem.prior_information, problem.importance, horizon.candidates, level
    )[0]
    assert timed.completion_step is not None
    assert k_h is None or timed.completion_step <= k_h


def _assigned(s, **planning):
    return dataclasses.replace(s, planning=PlanningConfig(pros="assigned", **planning))


def test_assigned_pros_replace_the_scenarios_in_every_world_and_are_deterministic():
    s = load_scenario(SHORT)
    a = _assigned(s, objective="time")
    w1 = world_for(a)
    w2 = world_for(dataclasses.replace(a))  # an equal scenario: the same PROs
    assert w1.pros == w2.pros
    assert w1.pros != world_for(s).pros
    assert len(w1.pros) == s.agents.count
    # the resolved scenario survives the children's JSON round trip
    assert scenario_from_dict(scenario_to_dict(a)) == a


def test_assigned_with_a_deployment_start_is_refused_naming_the_key(tmp_path):
    text = SHORT.read_text() + '\n[planning]\npros = "assigned"\nstart = "deployment"\n'
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=r"planning\.start"):
        load_scenario(path)


def test_an_assigned_swarm_completes_sooner_than_the_fixed_one_and_nobody_thrusts(tmp_path):
    s = load_scenario(SHORT)
    period = orbital_period_s(world_for(s).n_rad_s)
    assert s.time.duration_s < period  # a short run: completion within it is the question
    out = {}
    for name, scen in (("fixed", s), ("assigned", _assigned(s, objective="time"))):
        run_in_process(scen, tmp_path / name)
        summary = build_summary(tmp_path / name, scen, "t", wall_time_s=0.0, mode="in_process")
        events = merge_events(tmp_path / name, s.agents.count)
        assert not [e for e in events if e["kind"] == "alarm_raised"], name  # fault-free
        out[name] = summary["mission"]
    assert out["assigned"]["pros"] == "assigned"
    assert out["assigned"]["delta_v_total_mps"] == 0.0
    assert out["assigned"]["safe_set_violations"] == 0
    t_fixed = out["fixed"]["time_to_complete_s"] or np.inf
    assert out["assigned"]["time_to_complete_s"] is not None
    assert out["assigned"]["time_to_complete_s"] < t_fixed


@pytest.mark.gate
def test_an_assigned_run_as_processes_equals_the_in_process_run(tmp_path) -> None:
    from swarm_fdir.app.outputs import comparable
    from tests.e2e_util import run_both_ways

    scn = tmp_path / "assigned.toml"
    scn.write_text(SHORT.read_text() + '\n[planning]\npros = "assigned"\n')
    (ev_a, sum_a), (ev_b, sum_b) = run_both_ways(scn, tmp_path)
    assert ev_a == ev_b  # every process computed the same PROs
    assert comparable(sum_a) == comparable(sum_b)
    assert sum_a["mission"]["pros"] == "assigned"


def test_a_planned_run_with_no_safe_pro_fails_before_anything_starts(tmp_path) -> None:
    from tests.e2e_util import fdir

    scn = tmp_path / "nosafe.toml"
    scn.write_text(SHORT.read_text() + '\n[planning]\npros = "assigned"\nkeep_out_m = 200.0\n')
    out = tmp_path / "out"
    proc = fdir("run", str(scn), "--out", str(out), "--quiet", "--no-viz", "--in-process")
    assert proc.returncode == 2
    line = proc.stderr.strip().splitlines()[-1]
    assert "[planning]" in line and "keep_out_m" in line and "Traceback" not in proc.stderr
    assert not (out / "events.jsonl").exists()
