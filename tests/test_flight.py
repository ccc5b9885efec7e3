"""Flying the plan (issue 33; docs/planning.md, "Flying the plan"): the ground's plan reaches the
agents as commands, they fire their impulses, the sim applies them with execution error and
checks the safe set in the truth, the ground's shadow follows the plan, the summary's mission
block reports it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm_fdir.agents.commands import CommandLog
from swarm_fdir.app.harness import run_in_process
from swarm_fdir.app.outputs import build_summary, comparable, merge_events
from swarm_fdir.scenario import PlanningConfig, ScenarioError, load_scenario, parse_scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.commands import FlyPlan
from swarm_fdir.wire.schema import Command
from tests.e2e_util import SHORT, run_both_ways

PLANNING = """
[planning]
pros = "informative"
start = "deployment"
plan_start_s = 40.0
transfer_orbits = 0.04
"""


def _planned(**kw) -> object:
    s = load_scenario(SHORT)
    fields = {"pros": "informative", "start": "deployment", "plan_start_s": 40.0}
    fields["transfer_orbits"] = 0.04
    return dataclasses.replace(s, planning=PlanningConfig(**{**fields, **kw}))


@pytest.fixture(scope="module")
def planned_run(tmp_path_factory):
    s = _planned()
    out = tmp_path_factory.mktemp("planned")
    result = run_in_process(s, out)
    events = merge_events(out, s.agents.count)
    summary = build_summary(out, s, "test", wall_time_s=0.0, mode="in_process")
    return s, result, events, summary


def test_the_plan_is_delivered_and_flown_with_no_violation_and_no_alarm(planned_run) -> None:
    s, result, events, summary = planned_run
    ground = result.cores[keys.GROUND]
    plan = ground.plan
    m = summary["mission"]
    kinds = [e["kind"] for e in events]
    assert kinds.count("command_executed") == s.agents.count
    assert m["commands"]["outstanding"] == 0
    fired = [e for e in events if e["kind"] == "maneuver_applied"]
    assert len(fired) == sum(len(t) for t in plan.burn_ticks) > 0
    for e in fired:  # at the planned tick, with the execution error (small, not zero)
        i = e["agent"]
        assert round(e["t_s"]) in plan.burn_ticks[i]
        cmd, got = np.array(e["dv_cmd_lvlh_mps"]), np.array(e["dv_applied_lvlh_mps"])
        assert 0 < np.linalg.norm(got - cmd) < 0.1 * np.linalg.norm(cmd)
    assert m["safe_set_violations"] == 0 and "safe_set_violation" not in kinds
    assert m["min_separation_m"] >= s.planning.min_separation_m
    assert m["min_target_distance_m"] >= m["keep_out_m"]
    assert m["delta_v_total_mps"] == pytest.approx(sum(plan.delta_v_mps), rel=0.05)
    assert sum(a["delta_v_mps"] for a in m["agents"]) == pytest.approx(m["delta_v_total_mps"])
    assert not any(k.startswith("alarm") for k in kinds)  # a healthy maneuver is no fault
    assert m["h_final_truth"] == summary["global"]["H_final"]
    assert m["belief_error"] == pytest.approx(
        abs(m["h_final_ground"] - m["h_final_truth"]) / m["h_final_truth"]
    )


def test_the_grounds_shadow_follows_the_planned_maneuvers(planned_run) -> None:
    """The ground predicts the flown trajectory (the plan, impulses included) to the J2 and
    execution-error residual, not the start state the agents left."""
    s, result, _, _ = planned_run
    sim, ground = result.cores[keys.SIM], result.cores[keys.GROUND]
    t_end = (s.time.n_ticks - 1) * s.time.dt_s
    truth = sim.truth.rel_states_lvlh()[:, :3]
    planned = ground.world.planned_positions_lvlh_m(t_end)
    start = sim.world.planned_positions_lvlh_m(t_end)  # the plan-unaware model (fixed PROs)
    miss = np.linalg.norm(truth - planned, axis=1)
    assert miss.max() < 5.0
    assert np.linalg.norm(truth - start, axis=1).min() > 10 * miss.max()


def test_a_fixed_pro_run_reports_its_mission_with_no_fuel(tmp_path) -> None:
    s = load_scenario(SHORT)
    s = dataclasses.replace(s, time=dataclasses.replace(s.time, duration_s=60.0))
    run_in_process(s, tmp_path)
    summary = build_summary(tmp_path, s, "test", wall_time_s=0.0, mode="in_process")
    m = summary["mission"]
    assert m["pros"] == "fixed" and m["delta_v_total_mps"] == 0.0
    assert [a["delta_v_mps"] for a in m["agents"]] == [0.0] * s.agents.count
    assert m["h_final_truth"] == summary["global"]["H_final"]
    assert m["min_separation_m"] > 0 and m["commands"] is None


def test_a_plan_that_arrives_after_its_first_impulse_is_refused() -> None:
    class Agent:
        agent_id = 0
        burn_lead_ticks = 1
        plan = None

    args = FlyPlan(pro=(30.0, 0, 20.0, 0, 0), burn_ticks=(10,), dv_lvlh_mps=((0.01, 0, 0),))
    ints, floats = args.to_wire()
    cmd = Command(
        src=keys.GROUND, agent=0, command_id=1, command=args.KIND, ints=ints, floats=floats
    )
    agent = Agent()
    events = CommandLog(0).receive(cmd, agent, 9, 0)  # tick 9 fires at 10: still in time
    assert events[-1].KIND == "command_executed" and agent.plan == args
    late = Agent()
    events = CommandLog(0).receive(cmd, late, 10, 0)
    assert events[-1].KIND == "command_refused" and late.plan is None


def test_planning_keys_are_checked(tmp_path) -> None:
    import tomllib

    data = tomllib.loads(SHORT.read_text() + PLANNING)
    assert parse_scenario(data, base_dir=SHORT.parent).planning.informative
    data["planning"]["pros"] = "best"
    with pytest.raises(ScenarioError, match="planning.pros"):
        parse_scenario(data, base_dir=SHORT.parent)
    data["planning"] = {"pros": "informative", "plan_start_s": 0.5}
    with pytest.raises(ScenarioError, match="planning.plan_start_s"):
        parse_scenario(data, base_dir=SHORT.parent)


@pytest.mark.gate
def test_a_planned_run_as_processes_equals_the_in_process_run(tmp_path) -> None:
    scn = tmp_path / "planned.toml"
    scn.write_text(SHORT.read_text() + PLANNING)
    (ev_a, sum_a), (ev_b, sum_b) = run_both_ways(scn, tmp_path)
    assert any(e["kind"] == "maneuver_applied" for e in ev_a)
    assert ev_a == ev_b
    assert comparable(sum_a) == comparable(sum_b)
