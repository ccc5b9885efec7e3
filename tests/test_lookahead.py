"""The lockstep's look-ahead (docs/protocol.md): the sim waits for the comms proxy only at mail
ticks, the frames of the quiet ticks go in bursts, and comms takes an agent's bundle only if the
sim's frame names its digest."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from swarm_fdir.app import harness
from swarm_fdir.comms.node import build_core as build_comms
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.lockstep import GROUND_SYNC_TICKS, ground_sync_tick, mail_tick
from swarm_fdir.wire.schema import Frame, Packet, TxBundle, digest
from tests.e2e_util import make_report

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "scenarios" / "short.toml"


def test_mail_ticks_are_the_sync_ticks_and_the_deliveries() -> None:
    """Traffic sent at j is delivered at j + 1 + latency; tick 0 and the last+1 are never."""
    n = 100
    assert [k for k in range(n + 2) if mail_tick(k, n, set(), 0)] == [16, 32, 48, 64, 80, 96, 99]
    assert not ground_sync_tick(0, n) and ground_sync_tick(GROUND_SYNC_TICKS, n)
    assert mail_tick(6, n, {5}, 0) and not mail_tick(7, n, {5}, 0)
    assert mail_tick(9, n, {5}, 3) and not mail_tick(6, n, {5}, 3)  # latency 3: at 5 + 1 + 3
    assert not mail_tick(n, n, {n - 1}, 0)  # comms runs ticks 0 .. n - 1 only


def _bundle(agent: int, tick: int, h_i: float) -> TxBundle:
    report = make_report(agent, 1, 0.0, h_i)
    packet = Packet(src=report.src, dst=keys.GROUND, payload=report)
    return TxBundle(src=keys.agent_node(agent), seq=tick, tick=tick, packets=(packet,))


def _frame(tick: int, n: int, tx: dict[int, TxBundle], mail_next: bool = False) -> Frame:
    return Frame(
        src=keys.SIM,
        seq=tick,
        tick=tick,
        agent_ids=tuple(range(n)),
        pos_lvlh_m=np.full((n, 3), 50.0),
        tx_agents=tuple(tx),
        tx_digests=tuple(digest(b) for b in tx.values()),
        mail_next=mail_next,
    )


def test_comms_takes_the_copy_the_frame_names_and_frames_only_in_order() -> None:
    scenario = load_scenario(SHORT)
    comms = build_comms(scenario)
    n = scenario.agents.count
    assert comms.ready() and comms.step() == []  # tick 0 delivers nothing, sends nothing
    real, forged = _bundle(1, 0, 1.0), _bundle(1, 0, 1e6)
    comms.accept(forged)  # a forgery first (plain mode), then the real one
    comms.accept(real)
    comms.accept(_frame(2, n, {}))  # two frames ahead of the next one: a forgery
    assert comms.rejected == {"early": 1}
    assert not comms.ready()  # no frame 0 yet
    comms.accept(_frame(0, n, {1: real}, mail_next=True))
    assert comms.ready()
    out = comms.step()
    (mail,) = [m for t, m in out if t == Topic("mail")]  # a mail tick: to the sim
    assert mail.tick == 1
    assert comms.rejected == {"early": 1, "unnamed_copy": 1}  # counted, never used
    assert comms.model.totals()["sent"] == 1
    comms.accept(_frame(1, n, {}))  # a quiet tick: its mail goes to the ground's clock only
    assert [t for t, _ in comms.step()] == [Topic("clock")]


def test_the_sim_waits_for_comms_only_at_mail_ticks(tmp_path) -> None:
    """In-process, the short scenario: every frame reaches comms once, in bursts; the sim gets
    a mail only at mail ticks; the ground gets one mail per tick (both keys)."""
    scenario = load_scenario(SHORT)
    count: Counter = Counter()
    deliver = harness.deliver_record

    def counting(msg, readers) -> None:
        for name, _ in readers:
            count[(msg.KIND, name)] += 1
        deliver(msg, readers)

    harness.deliver_record = counting
    try:
        result = harness.run_in_process(scenario, tmp_path)
    finally:
        harness.deliver_record = deliver
    n = scenario.time.n_ticks
    assert result.ticks == n
    assert count[("frame", keys.COMMS)] == n - 1  # frames 0 .. n - 2: all comms steps on
    assert count[("mail", keys.GROUND)] == n - 1  # its clock: every tick 1 .. n - 1
    to_sim = count[("mail", keys.SIM)]
    syncs = sum(ground_sync_tick(k, n) for k in range(1, n))
    assert syncs <= to_sim < n - 1  # the sync ticks and the ticks with deliveries only
    assert count[("agent_step", keys.COMMS)] == 0  # the steps go to the sim only
