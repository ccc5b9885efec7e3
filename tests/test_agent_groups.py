"""Several agents hosted by one process (``fdir agent --id 0-4``, ``fdir run
--agents-per-process K``): the same run as one agent per process, fewer processes."""

from __future__ import annotations

import json

import pytest

from swarm_fdir.app.launcher import BadInput, agent_processes, check_agents_per_process
from swarm_fdir.app.options import RunOptions
from swarm_fdir.app.outputs import comparable
from swarm_fdir.comms.shell import (
    NodeOptions,
    format_agent_ids,
    hosted_process_name,
    parse_agent_ids,
)
from tests.e2e_util import SHORT, fdir, read_run, run_and_kill


@pytest.mark.parametrize(
    ("text", "ids"),
    [("3", (3,)), ("0,2,5", (0, 2, 5)), ("0-4", (0, 1, 2, 3, 4)), ("4,0-2", (0, 1, 2, 4))],
)
def test_agent_ids_parse_and_format_back(text: str, ids: tuple[int, ...]) -> None:
    assert parse_agent_ids(text) == ids
    assert parse_agent_ids(format_agent_ids(ids)) == ids


@pytest.mark.parametrize("bad", ["", "x", "-1", "3-1", "1,,2", "0-"])
def test_bad_agent_ids_name_the_forms_that_work(bad: str) -> None:
    with pytest.raises(ValueError, match="ids|range"):
        parse_agent_ids(bad)


def test_groups_cover_every_agent_once_with_consecutive_ids() -> None:
    assert agent_processes(5, 1) == [f"agent-{i}" for i in range(5)]
    assert agent_processes(5, 2) == ["agents-0-1", "agents-2-3", "agent-4"]
    assert agent_processes(5, 9) == ["agents-0-4"]
    assert hosted_process_name((0, 2, 3)) == "agents-0_2-3"
    for n in (1, 7, 20):
        for k in (1, 3, 20):
            names = agent_processes(n, k)
            opts = [
                RunOptions(scenario=SHORT, out=SHORT).node("r", "e", m, live_url=None)
                for m in names
            ]
            ids = [i for o in opts for i in o.agent_ids]
            assert ids == list(range(n)) and all(len(o.agent_ids) <= k for o in opts)
            assert all(o.to_argv("agent")[:2] == ["agent", "--id"] for o in opts)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"agents_per_process": 0}, "whole number >= 1"),
        ({"agents_per_process": True}, "whole number >= 1"),
        ({"agents_per_process": 2, "in_process": True}, "--in-process"),
        ({"agents_per_process": 2, "secure": SHORT.parent}, "--secure"),
    ],
)
def test_unusable_agents_per_process_is_refused_before_anything_starts(extra, match) -> None:
    with pytest.raises(BadInput, match=match):
        check_agents_per_process(RunOptions(scenario=SHORT, out=SHORT, **extra))


def test_the_cli_refuses_a_bad_id_list_with_the_forms_that_work(tmp_path) -> None:
    proc = fdir(
        "agent", "--id", "2-0", "--scenario", str(SHORT), "--run-id", "r", "--out", str(tmp_path)
    )
    assert proc.returncode == 2 and "low <= high" in proc.stderr
    proc = fdir(
        "agent", "--id", "3-7", "--scenario", str(SHORT), "--run-id", "r", "--out", str(tmp_path)
    )
    assert proc.returncode == 2 and "agent 5 is not in 0..4" in proc.stderr
    assert NodeOptions(scenario=SHORT, run_id="r", out=tmp_path, agent_ids=(1, 2)).to_argv("agent")[
        :3
    ] == ["agent", "--id", "1-2"]


@pytest.mark.slow
def test_grouped_agents_give_the_in_process_run_with_a_fault_and_drops(tmp_path) -> None:
    """Agents 0-1 and 2-3 in one process each, agent 4 alone, a pointing fault on agent 3 and
    20 % random loss: events and summary equal the in-process run's (which equals the one
    agent per process run: ``test_e2e``), every agent's parts are its own, the group's CPU is
    reported once."""
    text = SHORT.read_text().replace("drop_probability = 0.0", "drop_probability = 0.2")
    text += (
        '\n[[faults]]\nagent = 3\ntype = "pointing_actuator"\nstart_s = 60.0\nmagnitude = 30.0\n'
    )
    scn = tmp_path / "grouped.toml"
    scn.write_text(text)
    grouped, inproc = tmp_path / "grouped", tmp_path / "inproc"
    proc = fdir(
        "run", str(scn), "--out", str(grouped), "--quiet", "--no-viz", "--agents-per-process", "2"
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    proc = fdir("run", str(scn), "--out", str(inproc), "--quiet", "--no-viz", "--in-process")
    assert proc.returncode == 0, proc.stderr[-2000:]
    ev_g, s_g = read_run(grouped)
    ev_i, s_i = read_run(inproc)
    assert ev_g == ev_i and comparable(s_g) == comparable(s_i)
    assert s_g["comms"]["dropped_random"] > 0
    assert [a["status"] for a in s_g["agents"]] == ["nominal"] * 3 + ["faulty", "nominal"]
    assert {a["type"] for a in s_g["agents"][3]["alarms"]} == {"pointing_actuator"}
    for i in range(5):  # each agent's own part summary, the process it ran in named
        part = json.loads((grouped / "parts" / f"agent-{i}.summary.json").read_text())
        assert part["node"] == f"agent-{i}" and part["ticks"] == 300
        group = f"agents-{i // 2 * 2}-{i // 2 * 2 + 1}" if i < 4 else None  # agent 4: alone
        assert part.get("process") == group
    logs = sorted(p.name for p in (grouped / "parts" / "logs").glob("*.log"))
    assert logs == [
        "agent-4.log",
        "agents-0-1.log",
        "agents-2-3.log",
        "comms.log",
        "ground.log",
        "sim.log",
    ]
    assert set(s_g["wall_process_cpu_s"]) == {
        "sim",
        "comms",
        "ground",
        "agent-0",
        "agent-2",
        "agent-4",
    }
    rss = s_g["wall_process_max_rss_mb"]
    assert len(set(rss.values())) > 1, rss  # each process its own peak (VmHWM), not the launcher's


@pytest.mark.slow
def test_a_killed_group_process_loses_its_agents_and_the_run_goes_on(tmp_path) -> None:
    """SIGKILL the process hosting agents 2 and 3: both are reported lost (their liveliness
    tokens go with the process), the run completes with the other three nominal."""
    out = tmp_path / "kill"
    code, err = run_and_kill(out, "agents-2-3", "--no-viz", "--agents-per-process", "2")
    assert code == 0, err[-2000:]
    events, summary = read_run(out)
    lost = {e["node"] for e in events if e["kind"] == "process_lost"}
    assert lost == {"agent-2", "agent-3"}
    assert summary["complete"] and summary["ticks"] == 300
    assert [a["status"] for a in summary["agents"]] == [
        "nominal",
        "nominal",
        "lost",
        "lost",
        "nominal",
    ]
