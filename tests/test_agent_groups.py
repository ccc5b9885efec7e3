"""Several agents hosted by one process (``fdir agent --id 0-4``, ``fdir run
--agents-per-process K``): the same run as one agent per process, fewer processes."""

from __future__ import annotations

import dataclasses
import json

import pytest

from swarm_fdir.app.launcher import BadInput, agent_processes, check_agents_per_process
from swarm_fdir.app.options import RunOptions
from swarm_fdir.app.outputs import comparable
from swarm_fdir.wire import keys
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.keys import parse_ids as parse_agent_ids
from swarm_fdir.wire.runtime import accept_sample, batch_outputs, expand_batch
from swarm_fdir.wire.schema import AgentStep, Batch, Stop, encode
from swarm_fdir.wire.shell import NodeOptions
from tests.e2e_util import SHORT, fdir, read_run, run_and_kill


@pytest.mark.parametrize(
    ("text", "ids"),
    [("3", (3,)), ("0,2,5", (0, 2, 5)), ("0-4", (0, 1, 2, 3, 4)), ("4,0-2", (0, 1, 2, 4))],
)
def test_agent_ids_parse_and_format_back(text: str, ids: tuple[int, ...]) -> None:
    assert parse_agent_ids(text) == ids
    assert parse_agent_ids(keys.format_ids(ids)) == ids


@pytest.mark.parametrize("bad", ["", "x", "-1", "3-1", "1,,2", "0-"])
def test_bad_agent_ids_name_the_forms_that_work(bad: str) -> None:
    with pytest.raises(ValueError, match="ids|range"):
        parse_agent_ids(bad)


def test_groups_cover_every_agent_once_with_consecutive_ids() -> None:
    assert agent_processes(5, 1) == [f"agent-{i}" for i in range(5)]
    assert agent_processes(5, 2) == ["agents-0-1", "agents-2-3", "agent-4"]
    assert agent_processes(5, 9) == ["agents-0-4"]
    assert keys.host_node((0, 2, 3)) == "agents-0_2-3"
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
def _grouped_and_in_process(tmp_path, text: str):
    """Run scenario ``text`` with two agents per process and in-process: ``(the grouped run's
    directory, (its events, summary), (the in-process run's events, summary))``."""
    scn = tmp_path / "scenario.toml"
    scn.write_text(text)
    grouped, inproc = tmp_path / "grouped", tmp_path / "inproc"
    proc = fdir(
        "run", str(scn), "--out", str(grouped), "--quiet", "--no-viz", "--agents-per-process", "2"
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    proc = fdir("run", str(scn), "--out", str(inproc), "--quiet", "--no-viz", "--in-process")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return grouped, read_run(grouped), read_run(inproc)


def test_grouped_agents_give_the_in_process_run_with_a_fault_and_drops(tmp_path) -> None:
    """Agents 0-1 and 2-3 in one process each, agent 4 alone, a pointing fault on agent 3 and
    20 % random loss: events and summary equal the in-process run's (which equals the one
    agent per process run: ``test_e2e``), every agent's parts are its own, the group's CPU is
    reported once."""
    text = SHORT.read_text().replace("drop_probability = 0.0", "drop_probability = 0.2")
    text += (
        '\n[[faults]]\nagent = 3\ntype = "pointing_actuator"\nstart_s = 60.0\nmagnitude = 30.0\n'
    )
    grouped, (ev_g, s_g), (ev_i, s_i) = _grouped_and_in_process(tmp_path, text)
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


# ------------------------------------------------------------------ batches (one message per host)


def _steps(tick: int, agents) -> list[tuple[Topic, AgentStep]]:
    return [
        (
            Topic("step", a),
            AgentStep(
                src=keys.agent_node(a),
                seq=tick,
                t_ns=tick * 10**9,
                tick=tick,
                agent=a,
                boresight_cmd_lvlh=(1.0, 0.0, 0.0),
                target_poi=a,
            ),
        )
        for a in agents
    ]


class _Counter:
    def __init__(self) -> None:
        self.rejected: dict[str, int] = {}

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1


def test_a_batch_carries_exactly_the_samples_of_the_agents_own_keys() -> None:
    """``batch_outputs`` packs the hosted agents' steps of a tick into one batch where the first
    was (others untouched); ``expand_batch`` gives back each agent's own key and the bytes a
    publication on it would have carried."""
    host = keys.host_node((1, 2))
    other = Topic("agent_tx", 1), Stop(src="agent-1", tick=3, reason="x")
    outputs = [other, *_steps(3, (1, 2, 4))]
    packed = batch_outputs(outputs, "step", {1: host, 2: host}, host)
    assert [t for t, _ in packed] == [Topic("agent_tx", 1), Topic("steps", host), Topic("step", 4)]
    batch = packed[1][1]
    assert isinstance(batch, Batch) and batch.agents == (1, 2) and batch.tick == 3
    key = keys.topic_key("r", Topic("steps", host))
    got = expand_batch(_Counter(), "r", key, encode(batch), log=lambda *a: None)
    want = [(keys.topic_key("r", t), encode(m)) for t, m in _steps(3, (1, 2))]
    assert got == want
    assert expand_batch(_Counter(), "r", "fdir/r/agent/1/step", b"x", log=None) == [
        ("fdir/r/agent/1/step", b"x")
    ]


def _forged(host: str, **change) -> bytes:
    batch = batch_outputs(_steps(5, (0, 1)), "step", {0: host, 1: host}, host)[0][1]
    return encode(dataclasses.replace(batch, **change))


@pytest.mark.parametrize(
    ("key_host", "payload", "reason"),
    [
        ("agents-0-1", lambda h: _forged(h, agents=(0, 3)), "forged_source"),  # not its agent
        ("agents-0-1", lambda h: _forged(h, src="agents-2-3"), "forged_source"),  # another host
        ("agents-0-1", lambda h: _forged(h, topic="sensor"), "wrong_kind"),  # frames on steps
        ("agents-0-1", lambda h: _forged(h, agents=(0,)), "wrong_shape"),  # a part too many
        ("agents-0-1", lambda h: b"\x93garbage", "not_msgpack"),
        ("agents-0-1", lambda h: encode(_steps(5, (0,))[0][1]), "wrong_kind"),  # not a batch
    ],
)
def test_a_bad_batch_is_counted_by_reason_and_none_of_its_parts_taken(
    key_host: str, payload, reason: str
) -> None:
    counter = _Counter()
    key = keys.host_steps("r", key_host)
    assert expand_batch(counter, "r", key, payload(key_host), log=lambda *a: None) == []
    assert counter.rejected == {reason: 1}


def test_a_part_is_checked_against_its_agents_key_like_any_sample() -> None:
    """A host may only batch its own agents' steps, and each part must be that agent's: a part
    claiming to come from another agent is rejected by the key contract (``forged_source``)."""
    host = keys.host_node((0, 1))
    steps = _steps(5, (0, 1))
    steps[1] = (Topic("step", 1), dataclasses.replace(steps[1][1], src="agent-0"))  # 0 speaks for 1
    batch = batch_outputs(steps, "step", {0: host, 1: host}, host)[0][1]
    samples = expand_batch(_Counter(), "r", keys.host_steps("r", host), encode(batch), log=None)
    msgs = []

    class Core(_Counter):
        def accept(self, msg) -> None:
            msgs.append(msg)

    core = Core()
    for k, p in samples:
        accept_sample(core, k, p, lambda *a: None)
    assert [m.agent for m in msgs] == [0] and core.rejected == {"forged_source": 1}


def test_host_names_round_trip_and_only_hosts_have_batch_keys() -> None:
    for ids in [(0, 1), (0, 2, 3), tuple(range(20)), (3, 7, 8, 9, 12)]:
        assert keys.host_ids(keys.host_node(ids)) == ids
    huge = "agents-" + "_".join(f"{i * 10**5}-{i * 10**5 + 99_999}" for i in range(10))
    for bad in ["agent-1", "agents-1", "agents-3-1", "agents-x", "agents-0-1;x", "sim", huge]:
        assert keys.host_ids(bad) is None
        assert keys.contract(f"fdir/r/host/{bad}/steps") is None
    assert keys.contract("fdir/r/host/agents-0-4/steps") == ("agents-0-4", "batch")
    assert keys.contract("fdir/r/sim/sensors/agents-0-4") == ("sim", "batch")


@pytest.mark.slow
def test_a_host_started_by_hand_works_whether_the_sim_knows_it_or_not(tmp_path) -> None:
    """Every node started by hand on one router, agents 0-4 in one process: with ``fdir sim
    --agent-host 0-4`` (frames batched) and without it (frames on the agents' own keys, steps
    still batched), the run equals the in-process one."""
    from swarm_fdir.app.outputs import build_summary, merge_events
    from swarm_fdir.scenario import load_scenario
    from tests.e2e_util import run_by_hand, run_inprocess, variant

    scn = variant(tmp_path, "hand", duration_s=120.0, drop_probability=0.2)
    clean_events, clean_summary = run_inprocess(load_scenario(scn), tmp_path / "single")
    for told in (True, False):
        out = tmp_path / f"told_{told}"
        common = ["--scenario", str(scn), "--run-id", "hand", "--out", str(out), "--no-viz"]
        host = ["--agent-host", "0-4"] if told else []
        argvs = {
            "comms": ["comms"],
            "ground": ["ground"],
            "agents": ["agent", "--id", "0-4"],
            "sim": ["sim", *host],
        }
        got = run_by_hand(argvs, common)
        assert {n: c for n, (c, _) in got.items()} == dict.fromkeys(argvs, 0), got
        loaded = load_scenario(scn)
        events = merge_events(out, loaded.agents.count)
        summary = build_summary(out, loaded, "hand", wall_time_s=0.0, mode="processes")
        assert events == clean_events, told
        assert comparable(summary) == comparable(clean_summary), told
        assert summary["comms"]["dropped_random"] > 0


def test_recovery_commands_reach_hosted_agents_as_they_reach_lone_ones(tmp_path) -> None:
    """Recovery is on by default: a consistent liar on agent 1 is quarantined, and the ground's
    ``quarantine_source`` commands go to every peer, two of them hosted with another agent in
    one process: executed once each, and the run equals the in-process one."""
    text = SHORT.read_text().replace("drop_probability = 0.0", "drop_probability = 0.2")
    text += (
        '\n[[faults]]\nagent = 1\ntype = "spurious_report"\nmode = "consistent"\n'
        "start_s = 60.0\nmagnitude = 1.5\n"
    )
    _, (ev_g, s_g), (ev_i, s_i) = _grouped_and_in_process(tmp_path, text)
    assert ev_g == ev_i and comparable(s_g) == comparable(s_i)
    # applied (weight 0) and re-weighed once two windows measure it: two rounds of commands
    apply, reweigh = s_g["recovery"]["actions"]
    assert [a["action"] for a in (apply, reweigh)] == ["apply", "reweigh"]
    for action in (apply, reweigh):
        assert (action["agent"], action["policy"], action["delivered"]) == (1, "quarantine", True)
    executed = sorted(e["agent"] for e in ev_g if e["kind"] == "command_executed")
    assert executed == [0, 0, 2, 2, 3, 3, 4, 4]  # once per peer and round: 0 hosts the liar
