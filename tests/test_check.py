"""``fdir check SCENARIO``: the pre-flight from the pure model agrees with what a run meets."""

from __future__ import annotations

import pytest

from swarm_fdir.app.cli import main
from swarm_fdir.scenario import load_scenario
from swarm_fdir.studies.preflight import (
    expected_wall_s,
    format_preflight,
    preflight,
    run_size,
    sample_times_s,
)
from tests.e2e_util import ROOT, SHORT, run_inprocess
from tests.test_poi_check import buried_mesh


@pytest.fixture(scope="module")
def short_run(tmp_path_factory) -> tuple[list[dict], dict]:
    return run_inprocess(load_scenario(SHORT), tmp_path_factory.mktemp("short"))


def test_the_ground_link_up_fraction_is_the_runs(short_run) -> None:
    """short.toml: agent 3's link to the ground goes down at ~200 s (the run's link_down event)
    and does not come back; the others stay up: the preview says the same without running."""
    events, _ = short_run
    plan = preflight(load_scenario(SHORT))
    down_t = {e["link"]: e["t_s"] for e in events if e["kind"] == "link_down"}
    assert {k for k in down_t if k.endswith("->ground")} == {"agent-3->ground"}
    a3 = plan.agents[3]
    assert a3.ground_link_up == pytest.approx(down_t["agent-3->ground"] / 300.0, abs=0.02)
    # a peer link too: 0-3 goes down at ~112 s and stays down
    assert plan.peer_link_up[(0, 3)] == pytest.approx(down_t["agent-0->agent-3"] / 300.0, abs=0.02)
    assert a3.ground_outages == 1 and a3.ground_max_m > 150.0 > a3.ground_min_m
    assert all(a.ground_link_up == 1.0 for i, a in enumerate(plan.agents) if i != 3)
    assert 0.0 < min(plan.min_separation_m.values()) < max(plan.min_separation_m.values())


def test_the_run_size_counts_the_messages_of_a_lossless_run(short_run) -> None:
    _, summary = short_run
    ticks, reports, epochs, messages = run_size(load_scenario(SHORT))
    assert (ticks, reports, epochs) == (300, 9, 4)
    assert summary["ticks"] == ticks
    assert summary["agents"][0]["reports_sent"] == reports
    assert messages == pytest.approx(summary["comms"]["sent"], rel=0.1)  # retries on top


def test_the_default_scenarios_outages_are_its_comments() -> None:
    """default.toml: agent 2 is out of the ground's range ~33 % of the time, agent 3 ~29 %."""
    plan = preflight(load_scenario(ROOT / "scenarios" / "default.toml"))
    assert plan.agents[2].ground_link_up == pytest.approx(0.67, abs=0.02)
    assert plan.agents[3].ground_link_up == pytest.approx(0.71, abs=0.02)
    assert plan.ticks == 11353 and not plan.warnings
    assert len(sample_times_s(11353.0, 1.0)) == 11354


def test_warnings_name_a_weak_link_and_unseeable_pois(tmp_path, capsys) -> None:
    buried_mesh(tmp_path / "buried.stl")
    text = SHORT.read_text().replace('mesh = "builtin:satellite"', 'mesh = "buried.stl"')
    (tmp_path / "s.toml").write_text(text)
    code = main(["check", str(tmp_path / "s.toml"), "--set", "comms.radius_m=120"])
    out = capsys.readouterr().out
    assert code == 0
    assert "warning: agent 3: its link to the ground is up 0 % of the time" in out
    assert "warning: agent 1" not in out  # 95-105 m: always within 120 m
    assert "POIs can never be seen (left out of H" in out
    lines = format_preflight(preflight(load_scenario(tmp_path / "s.toml")))
    assert lines[-1] == "no warnings" or lines[-1].startswith("warning: ")


def test_a_bad_scenario_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    assert main(["check", str(SHORT), "--set", "agents.count=0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fdir: ") and "agents.count" in err and len(err.splitlines()) == 1


def test_the_expected_wall_time_grows_with_the_pois() -> None:
    # the default run (5 agents, 1,000 POIs) keeps its stated 4.5 ms per tick (README: 45-57 s)
    assert expected_wall_s(11353, 5, 1000) == pytest.approx(11353 * 4.5e-3)
    # 16,000 POIs: the (N, M) arrays' slope, about 0.2 us per agent and POI per tick
    assert expected_wall_s(11353, 5, 16000) == pytest.approx(11353 * (4.5e-3 + 5 * 15000 * 0.2e-6))
    assert (
        expected_wall_s(100, 5, 250) < expected_wall_s(100, 5, 1000) < expected_wall_s(100, 7, 1000)
    )
