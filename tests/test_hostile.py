"""Forged, replayed and malformed messages against the cores, through the real shell path.

A copy of the in-process harness (``app/harness.py``) whose router lets an attacker act on every
message: publish forgeries on the same key *before* the real one (the attacker wins every race),
or replace a legitimate node's message by one with extra packets (a node with a valid
certificate that misbehaves). Every delivery goes through ``runtime.accept_sample`` (decode, key
contract, the core, the never-raise guard), as in a process. Outcomes: events and summary equal
to the clean run's (rejection counters aside), or, for what plain mode cannot prevent (a
forgery of the very next tick that arrives first), the documented outcome: a reported conflict.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.agents import node as agent_node
from swarm_fdir.app.outputs import build_summary, comparable_results, merge_events
from swarm_fdir.comms import node as comms_node
from swarm_fdir.ground import node as ground_node
from swarm_fdir.scenario import load_scenario
from swarm_fdir.sim import node as sim_node
from swarm_fdir.wire import keys
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.runtime import PartWriter, accept_sample, flush_core
from swarm_fdir.wire.schema import (
    SCHEMA_VERSION,
    Ack,
    AgentStep,
    Frame,
    InfoShare,
    Mail,
    Message,
    Packet,
    Report,
    RxBundle,
    SensorFrame,
    Stop,
    TickedMessage,
    TxBundle,
    digest,
    encode,
)
from swarm_fdir.wire.worldcache import world_for
from tests.e2e_util import SHORT

RUN = "hostile"

Attack = Callable[[Topic, Message], tuple[list[tuple[Topic, Message | bytes]], Message | None]]


class _Log:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def __call__(self, source: str, reason: str, detail: str) -> None:
        self.lines.append((source, reason))


def attacked_run(scenario, out: Path, attack: Attack | None = None) -> tuple[list[dict], dict]:
    """Run every core in this process; ``attack(topic, msg)`` -> (forgeries delivered first,
    a replacement for ``msg`` or None). (events, summary) like a real run."""
    world = world_for(scenario)
    sim = sim_node.build_core(scenario, world)
    agents = [agent_node.build_core(scenario, i, world) for i in range(scenario.agents.count)]
    comms = comms_node.build_core(scenario)
    ground = ground_node.build_core(scenario, world)
    nodes = [(keys.SIM, sim), (keys.COMMS, comms), *[(a.node, a) for a in agents]]
    nodes.append((keys.GROUND, ground))
    subscribers: dict[tuple, list] = defaultdict(list)
    for name, core in nodes:
        for topic in core.subscriptions():
            subscribers[topic].append((name, core))
    writers = {name: PartWriter(out, name) for name, _ in nodes}
    log = _Log()

    def deliver(topic: Topic, payload: bytes) -> None:
        for _, sub in subscribers.get(topic, []):
            if not sub.stopped:
                accept_sample(sub, keys.topic_key(RUN, topic), payload, log)

    progressed = True
    while progressed and not sim.finished:
        progressed = False
        for name, core in nodes:
            while core.ready() and not core.stopped:
                for topic, msg in core.step():
                    forged, replacement = attack(topic, msg) if attack else ([], None)
                    for f_topic, f_msg in forged:
                        deliver(f_topic, f_msg if isinstance(f_msg, bytes) else encode(f_msg))
                    deliver(topic, encode(replacement or msg))
                flush_core(core, writers[name], None)
                progressed = True
    for name, core in nodes:
        flush_core(core, writers[name], None)
        writers[name].summary(core.summary())
        writers[name].close()
    events = merge_events(out, scenario.agents.count)
    summary = build_summary(out, scenario, "test", wall_time_s=0.0, mode="in_process")
    summary["_log"] = log.lines
    return events, summary


def _strip(summary: dict) -> dict:
    return {k: v for k, v in comparable_results(summary).items() if k != "_log"}


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SHORT)


@pytest.fixture(scope="module")
def clean(scenario, tmp_path_factory):
    return attacked_run(scenario, tmp_path_factory.mktemp("clean"))


def _rejected(summary: dict) -> dict[str, int]:
    total: dict[str, int] = defaultdict(int)
    for counts in summary["rejected"].values():
        for reason, n in counts.items():
            total[reason] += n
    return dict(total)


# ------------------------------------------------------------------------------ the attacks


def future_ticks(topic: Topic, msg: Message):
    """Issue 15 #2: forged copies of every lockstep message, a few ticks ahead, arrive first."""
    if not isinstance(msg, TickedMessage):
        return [], None
    tick = msg.tick
    forged: list = []
    for ahead in (2, 5, 40):
        if isinstance(msg, Frame):  # the truth and every agent's sensors forged consistently
            fake = dataclasses.replace(msg, tick=tick + ahead, pos_lvlh_m=msg.pos_lvlh_m + 1e5)
        elif isinstance(msg, SensorFrame):
            fake = dataclasses.replace(msg, tick=tick + ahead, nav_pos_lvlh_m=(1e4, 0.0, 0.0))
        elif isinstance(msg, TxBundle | RxBundle):
            fake = dataclasses.replace(msg, tick=tick + ahead, packets=())
        elif isinstance(msg, AgentStep):
            fake = dataclasses.replace(msg, tick=tick + ahead, n_packets=0, tx_digest=0)
        else:
            fake = dataclasses.replace(msg, tick=tick + ahead)
        forged.append((topic, fake))
    return forged, None


def forged_stops(topic: Topic, msg: Message):
    """Issue 15 #2: stops with no tick, a wrong tick, or ``complete`` before the end."""
    if not (isinstance(msg, SensorFrame) and msg.agent == 0 and msg.tick in (30, 31, 150)):
        return [], None  # the sim's tick (its frames go out in bursts, docs/protocol.md)
    k = msg.tick
    old_style = {
        "v": SCHEMA_VERSION,
        "kind": "stop",
        "src": "sim",
        "seq": 0,
        "t_ns": 0,
        "reason": "complete",
    }
    import msgpack

    return [
        (Topic("control"), msgpack.packb(old_style)),  # main's stop: no tick
        (Topic("control"), Stop(src=keys.SIM, tick=k + 7, reason="complete")),
        # an abort of a tick none of the cores is near (the ground may be up to a sync period
        # behind the sim, and an abort within its window would be taken by the core: in a real
        # run the shell holds any stop until the sim's token has gone, see the real-run test)
        (Topic("control"), Stop(src=keys.SIM, tick=k - 25, reason="aborted")),
        (Topic("control"), Stop(src=keys.SIM, tick=k, reason="complete")),  # complete, not the end
    ], None


def misbehaving_agent(topic: Topic, msg: Message):
    """Issue 15 #1: agent-1, with a valid identity, transmits a wrong-shape information share, an
    ack (emptying agent-0's outbox on main), a report and a share in another agent's name, and
    shares with out-of-range sources; the real packets go on. Its packets go in its ``TxBundle``
    (only at ticks it transmits) and its step names that bundle's digest: both are rewritten,
    consistently, as the agent itself would publish them."""
    if isinstance(msg, AgentStep) and msg.src == "agent-1" and msg.tick in _REWRITTEN:
        fake = _REWRITTEN.pop(msg.tick)
        return [], dataclasses.replace(msg, n_packets=len(fake.packets), tx_digest=digest(fake))
    if not (isinstance(msg, TxBundle) and msg.src == "agent-1"):
        return [], None
    n_pois = 200
    bad = [
        InfoShare(
            src="agent-1", agent=1, sources=(0, 1), gains=np.ones((2, n_pois + 3)), seq=90
        ),  # wrong column count: main raised ValueError in agents/core.py and ground/shadow.py
        InfoShare(src="agent-1", agent=1, sources=(1, 77), gains=np.ones((2, n_pois)), seq=91),
        InfoShare(src="agent-1", agent=3, sources=(3,), gains=np.ones((1, n_pois)), seq=92),
        Ack(src="agent-1", agent=0, acked=tuple(range(1, 50)), seq=93),
        Report(
            src="agent-1",
            seq=94,
            agent=2,
            h_i=1e6,
            n_obs=1,
            gain_sum=1.0,
            range_sum_m=1.0,
            nav_range_sum_m=1.0,
            inv_range_sq_sum=1.0,
            pointing_err_sum_rad=0.0,
            nav_pos_lvlh_m=(1.0, 0.0, 0.0),
            nav_vel_lvlh_mps=(0.0, 0.0, 0.0),
            boresight_lvlh=(-1.0, 0.0, 0.0),
            target_poi=0,
            epoch=0,
        ),
    ]
    extra = []
    for payload in bad:
        for dst in ("*", keys.GROUND, "agent-0"):
            extra.append(Packet(src="agent-1", dst=dst, payload=payload))
    fake = dataclasses.replace(msg, packets=(*msg.packets, *extra))
    _REWRITTEN[msg.tick] = fake
    return [], fake


_REWRITTEN: dict[int, TxBundle] = {}  # misbehaving_agent: its bundles rewritten, by tick


def next_tick_race(topic: Topic, msg: Message):
    """What plain mode cannot prevent: a forgery of the very next message that arrives first (the
    sim's frame of tick 101, with agent 2 only, to the comms proxy, just before the real one: its
    frames go out in bursts; and agent 2's sensors of tick 101)."""
    if isinstance(msg, Frame) and msg.tick == 101:
        frame = Frame(src=keys.SIM, tick=101, agent_ids=(2,), pos_lvlh_m=np.full((1, 3), 1e3))
        return [(Topic("frame"), frame)], None
    if isinstance(msg, SensorFrame) and msg.tick == 101 and msg.agent == 2:
        fake = SensorFrame(
            src=keys.SIM,
            tick=101,
            agent=2,
            dt_s=1.0,
            nav_pos_lvlh_m=(1e3, 0.0, 0.0),
            nav_vel_lvlh_mps=(0.0, 0.0, 0.0),
            boresight_lvlh=(1.0, 0.0, 0.0),
            poi_idx=np.zeros(0, dtype=np.int64),
            sigma=np.zeros(0),
            range_m=np.zeros(0),
        )
        return [(Topic("sensor", 2), fake)], None
    return [], None


# ------------------------------------------------------------------------------ the tests


@pytest.mark.parametrize(
    ("attack", "reasons"),
    [
        (future_ticks, {"early"}),
        (forged_stops, {"bad_stop", "wrong_shape"}),
        (misbehaving_agent, {"wrong_shape", "agent_out_of_range", "forged_source"}),
    ],
    ids=["future_ticks", "forged_stops", "misbehaving_agent"],
)
def test_attack_leaves_the_results_of_the_clean_run(
    attack, reasons, scenario, clean, tmp_path
) -> None:
    events, summary = attacked_run(scenario, tmp_path, attack)
    clean_events, clean_summary = clean
    assert summary["complete"], summary["reason"]
    assert events == clean_events
    assert _strip(summary) == _strip(clean_summary)
    got = _rejected(summary)
    assert reasons <= set(got), got
    assert "core_error" not in got
    assert _rejected(clean_summary) == {}


def test_a_next_tick_forgery_that_arrives_first_is_a_reported_conflict(
    scenario, clean, tmp_path
) -> None:
    events, summary = attacked_run(scenario, tmp_path, next_tick_race)
    conflicts = [e for e in events if e["kind"] == "message_conflict"]
    common = {"kind": "message_conflict", "source": "sim", "t_ns": 101 * 10**9, "t_s": 101.0}
    assert sorted(conflicts, key=lambda e: e["node"]) == [
        {**common, "message": "frame", "node": "comms", "receiver": "comms", "tick": 101},
    ]
    # the forged sensor frame does not name the frame agent 2 answered at tick 100 (the chain,
    # ``SensorFrame.prev_digest``): refused, and agent 2 steps on the sim's real one
    assert summary["rejected"]["agent-2"] == {"replayed": 1}
    # the comms proxy used the forged frame (agent 2 only, nobody transmitting) for tick 102:
    # the consequence of the reported forgery (no agent transmitted at 101 on this scenario)
    assert summary["rejected"]["comms"] == {"conflict": 1}
    assert summary["complete"]  # the run goes on; the result is flagged, not silently wrong


def test_cores_never_raise_on_a_wrong_shape_share_and_acks_only_from_the_ground(scenario) -> None:
    """Issue 15 #1, at the cores: an rx bundle carrying the bad packets (as a comms proxy on main
    forwarded them) is applied without an exception; the foreign ack prunes nothing."""
    public = scenario.public()
    world = world_for(public)
    agent = agent_node.build_core(public, 0, world)
    ground = ground_node.build_core(public, world)
    agent.outbox = {1: object(), 2: object()}  # type: ignore[dict-item]
    m = world.pois.count
    share = InfoShare(src="agent-1", agent=1, sources=(0, 1), gains=np.ones((2, m + 1)))
    ack = Ack(src="agent-1", agent=0, acked=(1, 2))
    forged_ack = Ack(src="ground", agent=0, acked=(1,))
    to_agent = (
        Packet(src="agent-1", dst="agent-0", payload=share),
        Packet(src="agent-1", dst="agent-0", payload=ack),
        Packet(src="agent-1", dst="agent-0", payload=forged_ack),  # claims ground, sent by 1
    )
    agent._apply_radio(RxBundle(src="comms", tick=0, dst="agent-0", packets=to_agent))
    assert set(agent.outbox) == {1, 2}
    assert agent.rejected == {"wrong_shape": 1, "forged_source": 2}
    to_ground = (Packet(src="agent-1", dst="ground", payload=share),)
    ground.step()  # tick 0: nothing comes
    ground.accept(RxBundle(src="comms", tick=1, dst="ground", packets=to_ground))
    ground.accept(Mail(src="comms", tick=1, dst=("ground",)))
    ground.step()
    assert ground.rejected == {"wrong_shape": 1}


# ------------------------------------------------------------------ a real run, plain mode


def _flood_and_forge(endpoint: str, nodes: set[str], n_ticks: int) -> dict[str, int]:
    """Join a running plain-mode run; forge stops and future ticks from the live tick, flood
    agent-0 with 8 MB sensor frames for future ticks. Returns what was sent, by kind."""
    import time

    from swarm_fdir.wire.bus import open_bus, peer_config
    from swarm_fdir.wire.schema import decode

    sent: dict[str, int] = defaultdict(int)
    with open_bus(peer_config(connect=(endpoint,))) as bus:
        bus.watch_liveliness(keys.alive_all(RUN_MP))
        alive: set[str] = set()
        deadline = time.monotonic() + 90
        while not nodes <= alive and time.monotonic() < deadline:
            ev = bus.get(1.0)
            if ev is not None and ev.kind == "alive":
                alive.add(keys.node_from_alive_key(ev.key))
        bus.subscribe(f"fdir/{RUN_MP}/**")
        seen: dict[str, Message] = {}
        tick = 0
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (len(seen) < 4 or tick < 40):
            ev = bus.get(1.0)
            if ev is None or ev.kind != "sample":
                continue
            msg = decode(ev.payload)
            seen.setdefault(ev.key, msg)
            tick = max(tick, msg.tick if isinstance(msg, TickedMessage) else 0)
        big = 400_000  # 20 bytes per entry: an 8 MB sensor frame
        part = SensorFrame(
            src=keys.SIM,
            tick=0,
            agent=0,
            dt_s=1.0,
            nav_pos_lvlh_m=(1e4, 0.0, 0.0),
            nav_vel_lvlh_mps=(0.0, 0.0, 0.0),
            boresight_lvlh=(1.0, 0.0, 0.0),
            poi_idx=np.zeros(big, dtype=np.int64),
            sigma=np.ones(big),
            range_m=np.ones(big),
        )
        for i in range(20):  # paced: the run moves <= 20 ticks/s, so each stays >= 70 ahead
            k = tick + 150 + i
            bus.put(keys.sensor(RUN_MP, 0), encode(dataclasses.replace(part, tick=k)))
            sent["flood"] += 1
            time.sleep(FLOOD_GAP_S)
        for ev in bus.drain():  # the live tick after the flood, for the forgeries
            if ev.kind == "sample":
                msg = decode(ev.payload)
                tick = max(tick, msg.tick if isinstance(msg, TickedMessage) else 0)
        for reason in ("aborted by an attacker", "complete"):
            for k in (tick, tick + 1):
                bus.put(keys.control(RUN_MP), encode(Stop(src=keys.SIM, tick=k, reason=reason)))
                sent["stop"] += 1
        for key, msg in seen.items():
            for ahead in (150, 200, n_ticks):
                if hasattr(msg, "tick"):
                    bus.put(key, encode(dataclasses.replace(msg, tick=tick + ahead)))
                    sent["future"] += 1
        time.sleep(1.0)
    return dict(sent)


RUN_MP = "hostile-mp"
FLOOD_GAP_S = 0.2
"""Seconds between two flood frames. A burst of 20 lands in the bus's receive queue faster than
a CPU-starved agent reads it: a fresh-clone CI on a loaded machine saw the flooded agent's peak
at +120 MB over its peers (frames queued, not held: the inbox drops each one it decodes). Paced,
the peak measures what the core keeps; a core that held them would still grow by all 20."""


@pytest.mark.slow
def test_forged_stops_future_ticks_and_a_flood_in_a_real_run(scenario, clean, tmp_path) -> None:
    """Issue 15 #2 over Zenoh: a forged stop of the current tick and of the next one (abort and
    complete), forged future ticks of every kind seen, and 20 x 8 MB future sensor frames to one
    agent (main held them all: 179 -> 420 MB). The run completes with the clean results and the
    flooded agent's memory stays near the others' (the flood paced, ``FLOOD_GAP_S``; the
    forgeries' ticks taken from the live tick after it).

    The forgeries are for ticks well ahead (150 and more: the paced run moves ~20 ticks a second
    while they are sent; at 60 ahead a fresh-clone CI on a loaded machine saw the run reach the
    forged rx_bundle's tick before the flood was out -- a reported conflict, not a defect). Measured: a flood for tick + 5 was overtaken by the run, became the
    next tick's message at arrival and won the race: a reported conflict (the documented
    plain-mode limit, ``test_a_next_tick_forgery_that_arrives_first_is_a_reported_conflict``)."""
    import subprocess
    import sys

    from swarm_fdir.sim.node import expected_nodes
    from tests.e2e_util import ROOT, read_run, wait_for_child

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "swarm_fdir", "run", str(SHORT), "--out", str(out), "--quiet"]
    cmd += ["--no-viz", "--run-id", RUN_MP, "--realtime-factor", "20"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        sim = wait_for_child(out, "sim", timeout=60)
        args = Path(f"/proc/{sim}/cmdline").read_bytes().decode().split("\0")
        endpoint = args[args.index("--listen") + 1]
        nodes = set(expected_nodes(scenario.agents.count))
        sent = _flood_and_forge(endpoint, nodes, scenario.time.n_ticks)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-3000:]
    assert sent["stop"] == 4 and sent["flood"] == 20 and sent["future"] > 0
    events, summary = read_run(out)
    clean_events, clean_summary = clean
    assert events == clean_events
    assert _strip(summary) == _strip(clean_summary)
    got = _rejected(summary)
    assert got.get("early", 0) >= 20 and got.get("bad_stop", 0) >= 1, got
    rss = summary["wall_process_max_rss_mb"]
    others = max(v for k, v in rss.items() if k.startswith("agent-") and k != "agent-0")
    print("peak RSS MB:", {k: round(v) for k, v in rss.items()})
    assert rss["agent-0"] < others + 100, rss  # decoded and dropped, not held
