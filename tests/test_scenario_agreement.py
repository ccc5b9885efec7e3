"""Nodes started by hand must run the sim's scenario (``scenario.digest``, ``sim.node``).

Each node announces its scenario's per-section digests in a liveliness token; the sim starts
tick 0 only if every node's equal its own, and otherwise stops the run before it starts with
exit code 2 and one line naming the nodes and the sections that differ.
"""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest
import trimesh

from swarm_fdir.scenario import FaultSpec, load_scenario
from swarm_fdir.scenario.digest import differing_sections, mesh_digest, scenario_digests
from swarm_fdir.sim.node import scenario_problem
from swarm_fdir.wire import keys
from tests.e2e_util import SHORT, run_by_hand, run_inprocess, variant


def test_digests_change_only_in_the_section_that_changed(tmp_path) -> None:
    base = scenario_digests(load_scenario(SHORT))
    assert set(base) >= {"seed", "orbit", "target", "sensor", "time", "comms", "fdir", "agents"}
    cases = {
        "sensor": {"sensor.slew_rate_deg_s": 2.0},
        "target": {"target.unseeable_pois": "keep"},
        "time": {"time.duration_s": 200.0},
        "orbit": {"orbit.altitude_km": 600.0},
        "comms": {"comms.drop_probability": 0.1},
        "fdir": {"fdir.persistence": 3},
    }
    for section, overrides in cases.items():
        other = scenario_digests(load_scenario(SHORT, overrides=overrides))
        assert differing_sections(base, other) == [section], section
    assert differing_sections(base, scenario_digests(load_scenario(SHORT, seed=99))) == ["seed"]
    # a resolved value derived from another section differs where it lives (fewer POIs: a
    # lower default global threshold), so a node is compared on what it will really use
    fewer = scenario_digests(load_scenario(SHORT, overrides={"target.n_pois": 150}))
    assert differing_sections(base, fewer) == ["fdir", "target"]
    # the same resolved values are the same scenario: orbits or seconds, 60 or 60.0
    same = load_scenario(SHORT, overrides={"time.duration_s": 300})
    assert scenario_digests(same) == base


def test_the_name_and_the_fault_plan_are_not_compared() -> None:
    s = load_scenario(SHORT)
    fault = FaultSpec(agent=1, type="nav_sensor", start_s=10.0, duration_s=5.0, magnitude=3.0)
    assert scenario_digests(dataclasses.replace(s, name="renamed", faults=(fault,))) == (
        scenario_digests(s)
    )


def test_a_mesh_file_counts_by_its_content_not_its_path(tmp_path) -> None:
    a, b, c = tmp_path / "a.stl", tmp_path / "copy" / "b.stl", tmp_path / "c.stl"
    b.parent.mkdir()
    trimesh.creation.box(extents=(2.0, 2.0, 2.0)).export(a)
    shutil.copy(a, b)
    trimesh.creation.box(extents=(2.0, 2.0, 3.0)).export(c)
    assert mesh_digest(str(a)) == mesh_digest(str(b)) != mesh_digest(str(c))
    assert mesh_digest("builtin:satellite") == "builtin:satellite"
    assert mesh_digest(str(tmp_path / "missing.stl")) == "unreadable"


def test_the_token_key_round_trips_and_is_not_an_alive_token() -> None:
    digests = scenario_digests(load_scenario(SHORT))
    key = keys.scenario_token("run-1", "agent-3", digests)
    assert keys.parse_scenario_token("run-1", key) == ("agent-3", digests)
    assert keys.parse_scenario_token("run-2", key) is None  # another run's
    assert keys.parse_scenario_token("run-1", keys.alive("run-1", "agent-3")) is None
    assert key.startswith(keys.alive("run-1", "agent-3") + "/")  # alive/* matches one chunk only
    with pytest.raises(ValueError, match="key chunk"):
        keys.scenario_token("run-1", "agent-3", {"sensor": "not/hex"})


def test_the_problem_names_each_node_and_section_and_the_fix() -> None:
    mine = {"sensor": "aa", "seed": "bb", "time": "cc"}
    nodes = ["comms", "ground", "agent-0", "agent-1"]
    announced = {
        "comms": [mine],
        "ground": [{**mine, "seed": "00"}],
        "agent-0": [mine, {**mine, "sensor": "11", "time": "22"}],  # any copy that differs
    }
    problem = scenario_problem(mine, announced, nodes)
    assert problem is not None
    assert "ground differs in seed;" in problem
    assert "agent-0 differs in sensor, time;" in problem
    assert "agent-1 announced no scenario digests" in problem
    assert "comms" not in problem.split(":", 1)[1].split(".")[0]
    assert "same scenario" in problem and "--seed and --set" in problem
    assert scenario_problem(mine, {n: [mine] for n in nodes}, nodes) is None


def _hand_started(tmp_path, name: str, sim_scn, agents_scn) -> dict[str, tuple[int, str]]:
    """Every node started by hand, the agents in one process on their own scenario file."""
    return run_by_hand(
        {
            "comms": ["comms", "--scenario", str(sim_scn)],
            "ground": ["ground", "--scenario", str(sim_scn)],
            "agents": ["agent", "--id", "0-4", "--scenario", str(agents_scn)],
            "sim": ["sim", "--scenario", str(sim_scn)],
        },
        ["--run-id", name, "--out", str(tmp_path / name), "--no-viz"],
    )


def test_hand_started_agents_on_another_scenario_stop_the_run_before_tick_0(tmp_path) -> None:
    scn = variant(tmp_path, "base", duration_s=90.0)
    other = variant(tmp_path, "other", duration_s=90.0, slew_rate_deg_s=2.0)
    got = _hand_started(tmp_path, "mismatch", scn, other)
    code, err = got["sim"]
    assert code == 2, got
    assert "agent-0, agent-1, agent-2, agent-3, agent-4 differ in sensor." in err, err
    assert "comms" not in err.split("Start every node")[0], err
    # the others were stopped by the sim (exit 1: an aborted run), not left waiting
    assert {n: c for n, (c, _) in got.items() if n != "sim"} == dict.fromkeys(
        ("comms", "ground", "agents"), 1
    ), got
    assert all("scenario mismatch" in e for n, (_, e) in got.items() if n != "sim")
    parts = tmp_path / "mismatch" / "parts"
    summary = json.loads((parts / "sim.summary.json").read_text())
    assert summary["sim_time_s"] == 0.0 and "scenario mismatch" in summary["aborted"]
    events = [json.loads(line) for line in (parts / "sim.events.jsonl").read_text().splitlines()]
    assert [e["kind"] for e in events] == ["scenario_mismatch"]
    assert "differ in sensor" in events[0]["detail"]


def test_hand_started_nodes_on_copies_of_one_scenario_run(tmp_path) -> None:
    scn = variant(tmp_path, "base", duration_s=90.0)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    copy = elsewhere / "renamed.toml"
    copy.write_text(scn.read_text().replace('name = "short"', 'name = "renamed"'))
    got = _hand_started(tmp_path, "agree", scn, copy)
    assert {n: c for n, (c, _) in got.items()} == dict.fromkeys(got, 0), got
    from swarm_fdir.app.outputs import merge_events

    events, _ = run_inprocess(load_scenario(scn), tmp_path / "single")
    assert merge_events(tmp_path / "agree", 5) == events  # the very run: nothing was refused


def test_node_set_values_round_trip_through_the_command_line() -> None:
    from pathlib import Path

    from swarm_fdir.app.options import scenario_override
    from swarm_fdir.wire.shell import NodeOptions

    values = [1.0, 3, float("inf"), True, "builtin:satellite", 'a "quoted" s', [1, 2.5]]
    overrides = tuple((f"x.k{i}", v) for i, v in enumerate(values))
    opts = NodeOptions(scenario=Path("s.toml"), run_id="r", out=Path("o"), overrides=overrides)
    argv = opts.to_argv("ground")
    got = [scenario_override(argv[i + 1]) for i, a in enumerate(argv) if a == "--set"]
    assert got == list(overrides)


def test_hand_started_nodes_with_the_same_set_run_that_scenario(tmp_path) -> None:
    from swarm_fdir.app.outputs import merge_events

    scn = variant(tmp_path, "base", duration_s=90.0)
    setting = ["--set", "comms.drop_probability=0.3", "--set", "sensor.slew_rate_deg_s=2.0"]
    common = ["--scenario", str(scn), *setting]
    got = run_by_hand(
        {
            "comms": ["comms", *common],
            "ground": ["ground", *common],
            "agents": ["agent", "--id", "0-4", *common],
            "sim": ["sim", *common],
        },
        ["--run-id", "set", "--out", str(tmp_path / "set"), "--no-viz"],
    )
    assert {n: c for n, (c, _) in got.items()} == dict.fromkeys(got, 0), got
    overridden = load_scenario(
        scn, overrides={"comms.drop_probability": 0.3, "sensor.slew_rate_deg_s": 2.0}
    )
    events, _ = run_inprocess(overridden, tmp_path / "single")
    assert merge_events(tmp_path / "set", 5) == events
    assert events != run_inprocess(load_scenario(scn), tmp_path / "plain")[0]  # it mattered


def test_a_bad_set_on_a_node_fails_before_it_joins(tmp_path) -> None:
    from tests.e2e_util import fdir

    common = ["--scenario", str(SHORT), "--run-id", "bad", "--out", str(tmp_path / "o")]
    for setting, needle in (
        ("sensor.no_such_key=1", "sensor.no_such_key"),
        ("comms.drop_probability=2.0", "comms.drop_probability"),
        ("comms.drop_probability", "KEY=VALUE"),
    ):
        proc = fdir("ground", *common, "--set", setting, "--connect", "tcp/127.0.0.1:9", timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert needle in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_the_software_digest_covers_the_code_and_the_numerical_stack(tmp_path) -> None:
    from swarm_fdir.scenario.digest import software_digest, tree_digest

    pkg, shared = tmp_path / "pkg", tmp_path / "shared"
    (pkg / "__pycache__").mkdir(parents=True)
    shared.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    (shared / "b.py").write_text("y = 2\n")
    (pkg / "sub").symlink_to(shared, target_is_directory=True)  # as the layout links packages
    versions = {"numpy": "2.4.6"}
    base = tree_digest(pkg, versions)
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\0")
    (pkg / "notes.txt").write_text("not code")
    assert tree_digest(pkg, versions) == base
    (shared / "b.py").write_text("y = 3\n")  # a file behind the link
    assert tree_digest(pkg, versions) != base
    (shared / "b.py").write_text("y = 2\n")
    assert tree_digest(pkg, versions) == base
    assert tree_digest(pkg, {"numpy": "2.4.7"}) != base
    assert scenario_digests(load_scenario(SHORT))["software"] == software_digest()
