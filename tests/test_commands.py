"""The ground-to-agent command channel (docs/protocol.md, ``command``): delivered through the
lossy comms proxy, re-sent until acked, executed once, only from the ground."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from swarm_fdir.agents.commands import CommandLog
from swarm_fdir.app.harness import run_in_process
from swarm_fdir.app.outputs import merge_events
from swarm_fdir.ground.commands import CommandSender
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.commands import FlyPlan, Ping, parse_args
from swarm_fdir.wire.schema import (
    Command,
    CommandAck,
    Limits,
    Packet,
    SchemaError,
    decode,
    encode,
    packet_problem,
)

ROOT = Path(__file__).resolve().parents[1]


def _short(**comms):
    s = load_scenario(ROOT / "scenarios" / "short.toml")
    return dataclasses.replace(s, comms=dataclasses.replace(s.comms, **comms))


def _cmd(cid: int, src: str = keys.GROUND, command: str = "ping", **kw) -> Command:
    return Command(src=src, seq=cid, agent=1, command_id=cid, command=command, **kw)


def test_command_and_ack_round_trip_the_wire() -> None:
    plan = FlyPlan(
        pro=(30.0, 0.0, 20.0, 0.1, 0.2), burn_ticks=(3, 9), dv_lvlh_mps=((0.1, 0, 0),) * 2
    )
    ints, floats = plan.to_wire()
    cmd = _cmd(7, command="fly_plan", ints=ints, floats=floats)
    back = decode(encode(cmd))
    assert back == cmd
    assert parse_args(back.command, back.ints, back.floats) == plan
    ack = CommandAck(src="agent-1", agent=1, command_ids=(7,))
    assert decode(encode(ack)) == ack
    with pytest.raises(ValueError, match="burn ticks"):
        FlyPlan.from_wire((3, 2), floats[:5] + (0.0,) * 6)


def test_only_the_ground_may_command_and_only_its_agent() -> None:
    limits = Limits(n_agents=3, n_pois=10)
    good = _cmd(1)
    assert (
        packet_problem(Packet(src=keys.GROUND, dst="agent-1", payload=good), keys.GROUND, limits)
        is None
    )
    forged = _cmd(1, src="agent-2")
    assert (
        packet_problem(Packet(src="agent-2", dst="agent-1", payload=forged), "agent-2", limits)
        == "forged_source"
    )
    assert (
        packet_problem(Packet(src=keys.GROUND, dst="agent-2", payload=good), keys.GROUND, limits)
        == "bad_destination"
    )
    ack = CommandAck(src="agent-2", agent=1, command_ids=(1,))
    assert (
        packet_problem(Packet(src="agent-2", dst=keys.GROUND, payload=ack), "agent-2", limits)
        == "forged_source"
    )
    with pytest.raises(SchemaError):
        decode(encode(_cmd(1)).replace(b"ping", b"ping", 1)[:-3])


class _Target:
    agent_id = 1
    plan = None


def test_each_command_id_is_executed_once_and_every_copy_acked() -> None:
    log, target = CommandLog(1), _Target()
    events = log.receive(_cmd(5), target, 3, 0) + log.receive(_cmd(5), target, 9, 0)
    kinds = [e.KIND for e in events]
    assert kinds == ["command_delivered", "command_executed", "command_delivered"]
    assert log.duplicates == 1 and log.executed == {5}
    ack = log.ack("agent-1", 1, 0)
    assert ack is not None and ack.command_ids == (5,) and log.ack("agent-1", 2, 0) is None
    bad = log.receive(_cmd(6, command="self_destruct"), target, 10, 0)
    assert [e.KIND for e in bad] == ["command_delivered", "command_refused"]
    assert log.ack("agent-1", 3, 0).refused == (6,)


def test_the_ground_resends_a_round_trip_apart_and_waits_out_of_range() -> None:
    sender = CommandSender(resend_ticks=4)
    cid, _ = sender.queue(1, Ping(), 0)
    reachable = {1: False}
    assert sender.transmit(16, 0, reachable.get) == ([], [])  # out of range: waits
    reachable[1] = True
    assert len(sender.transmit(17, 0, reachable.get)[0]) == 1
    assert sender.transmit(19, 0, reachable.get)[0] == []  # within the round trip
    packets, events = sender.transmit(21, 0, reachable.get)
    assert len(packets) == 1 and events[0].attempt == 2
    done = sender.on_ack(CommandAck(src="agent-1", agent=1, command_ids=(cid,)), 0)
    assert done[0].attempts == 2 and sender.transmit(40, 0, reachable.get)[0] == []
    assert sender.summary()["outstanding"] == 0


def test_commands_through_half_lost_links_are_delivered_executed_once_and_acked(tmp_path) -> None:
    s = _short(radius_m=math.inf, drop_probability=0.5)
    ids: dict[int, int] = {}

    def prepare(cores) -> None:
        ground = cores[keys.GROUND]
        for agent in range(s.agents.count):
            ids[agent] = ground.send_command(agent, Ping())

    result = run_in_process(s, tmp_path, prepare=prepare)
    events = merge_events(tmp_path, s.agents.count)
    ground = result.cores[keys.GROUND]
    assert ground.commands.summary()["outstanding"] == 0
    assert ground.commands.summary()["transmissions"] > s.agents.count  # some copies were lost
    for agent, cid in ids.items():
        mine = [e for e in events if e.get("command_id") == cid and e.get("agent") == agent]
        executed = [e for e in mine if e["kind"] == "command_executed"]
        assert len(executed) == 1
        assert any(e["kind"] == "command_acked" for e in mine)
        assert sum(e["kind"] == "command_sent" for e in mine) >= 1
        agent_core = result.cores[keys.agent_node(agent)]
        assert agent_core.commands.executed == {cid}
    # at 50 % loss some command or ack copy is lost: a duplicate reaches an agent or a re-send goes out
    assert any(e["kind"] == "command_sent" and e["attempt"] > 1 for e in events)
