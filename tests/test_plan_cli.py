"""``fdir plan SCENARIO`` (swarm_fdir.app.plan): the assignment, the insertion transfers and their
delta-v, printed and written as JSON, without running the simulation."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.app import cli

SHORT = Path(__file__).resolve().parents[1] / "scenarios" / "short.toml"


def _plan(tmp_path: Path, capsys, *extra: str) -> tuple[dict, str]:
    out = tmp_path / "plan.json"
    code = cli.main(["plan", str(SHORT), "--out", str(out), "--candidates", "24", *extra])
    printed = capsys.readouterr().out
    assert code == 0
    return json.loads(out.read_text()), printed


def test_from_the_scenario_pros_staying_costs_nothing_and_is_chosen(tmp_path: Path, capsys) -> None:
    """Today's start (each agent on its scenario PRO): every scenario PRO is a safe candidate
    reached at 0 m/s, and at the default fuel weight no move buys enough information."""
    report, printed = _plan(tmp_path, capsys)
    assert [a["id"] for a in report["agents"]] == [0, 1, 2, 3, 4]
    assert all(a["scenario_pro"] and a["impulses"] == [] for a in report["agents"])
    assert report["delta_v_total_mps"] == 0.0
    assert report["h_planned"] == pytest.approx(report["h_scenario_pros"], rel=1e-12)
    total = sum(a["h_reduction"] for a in report["agents"])
    assert total == pytest.approx(report["h_prior"] - report["h_planned"], rel=1e-9)
    assert report["options"]["horizon_s"] == 300.0  # the run's duration (< 2 orbits)
    # the panel tips (0.02, 7, 1) m are the farthest vertices
    assert report["options"]["keep_out_radius_m"] == pytest.approx(math.hypot(0.02, 7.0, 1.0) + 5.0)
    assert "total delta-v 0.0000 m/s" in printed and printed.count("(scenario)") == 5


def test_from_a_deployment_train_every_agent_is_inserted_safely(tmp_path: Path, capsys) -> None:
    report, printed = _plan(tmp_path, capsys, "--start-offset-m", "60")
    dvs = [a["delta_v_mps"] for a in report["agents"]]
    assert all(dv > 0.0 for dv in dvs)
    assert report["delta_v_total_mps"] == pytest.approx(sum(dvs))
    for a in report["agents"]:  # the listed impulses add up to the agent's delta-v
        assert sum(np.linalg.norm(i["dv_lvlh_mps"]) for i in a["impulses"]) == pytest.approx(
            a["delta_v_mps"], rel=1e-6
        )
        assert all(0.0 <= i["t_s"] <= report["options"]["transfer_s"] for i in a["impulses"])
    assert report["safe_set_violations"] == []
    assert report["h_planned"] < report["h_prior"]
    assert "deployment train" in printed


def test_a_lower_fuel_weight_never_plans_a_worse_information_cost(tmp_path: Path, capsys) -> None:
    heavy, _ = _plan(tmp_path, capsys)
    light, _ = _plan(tmp_path, capsys, "--fuel-weight", "0")
    assert light["h_planned"] <= heavy["h_planned"] + 1e-12
    assert light["cost"] == pytest.approx(light["h_planned"])
    # free fuel buys orbits nearer the target (1/d^2): some agents move, and every move is safe
    assert light["delta_v_total_mps"] > 0.0 and light["safe_set_violations"] == []


def test_bad_planning_options_exit_2_with_one_line(tmp_path: Path, capsys) -> None:
    code = cli.main(["plan", str(SHORT), "--keep-out-m", "400"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("fdir: ")


def test_re_planning_without_a_lost_agent(tmp_path: Path, capsys) -> None:
    """Agent 0 lost: the survivors keep their ids and start on their PROs; the re-plan is never
    worse than leaving them there (the search starts from the better of greedy and staying)."""
    report, printed = _plan(tmp_path, capsys, "--without", "0", "--fuel-weight", "0.2")
    assert [a["id"] for a in report["agents"]] == [1, 2, 3, 4]
    assert report["cost"] <= report["h_scenario_pros"] + 1e-12
    assert report["h_planned"] < report["h_scenario_pros"]
    assert report["safe_set_violations"] == []
    assert "without agent(s) 0" in printed
    assert cli.main(["plan", str(SHORT), "--without", "5"]) == 2


def test_the_time_objective_is_predicted_to_complete_no_later(tmp_path: Path, capsys) -> None:
    """``--objective time``: the assignment predicted to reach the completion level soonest
    (docs/planning.md, "The time objective"); free fuel, so both objectives may move anyone."""
    horizon, _ = _plan(tmp_path, capsys, "--fuel-weight", "0", "--objective", "horizon")
    timed, printed = _plan(tmp_path, capsys, "--fuel-weight", "0", "--objective", "time")
    assert timed["options"]["objective"] == "time"
    t_h = horizon["time_to_complete_planned_s"] or math.inf
    assert timed["time_to_complete_planned_s"] is not None
    assert timed["time_to_complete_planned_s"] <= t_h
    assert timed["time_to_complete_planned_s"] < (
        timed["time_to_complete_scenario_pros_s"] or math.inf
    )
    assert "predicted time to complete" in printed
    total = sum(a["h_reduction"] for a in timed["agents"])  # reported on the whole horizon
    assert total == pytest.approx(timed["h_prior"] - timed["h_planned"], rel=1e-9)
