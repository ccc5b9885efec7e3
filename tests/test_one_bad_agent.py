"""Issue 35 #1: a named message that is refused (invalid, or crowded out by its sender's own
copies) is that agent's loss for the tick, never the run's.

Through the real shell path of the hostile harness (``tests/test_hostile.py``: every delivery goes
through ``runtime.accept_sample``). Agent 2 turns liar the way its own process would: it sends
reports with ``h_i = NaN`` (and its step names that bundle's digest, as the agent computes it),
or floods its own transmit key with 72 tiny bundles before its real one. Before: comms waited for
the named bundle until the barrier timeout and the run aborted ("comms lost"). Now: the run
completes, comms reports ``message_lost`` naming agent-2 and the cause, the ground gets it as
evidence (``message_refused``) and identifies agent 2 as faulty after ``REFUSED_FAULTY_COUNT``.
"""

from __future__ import annotations

import dataclasses

import pytest

from swarm_fdir.comms.core import MAX_COPIES, MessageLost
from swarm_fdir.ground.core import REFUSED_FAULTY_COUNT, REFUSED_TYPE
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.schema import AgentStep, Message, Packet, Report, TxBundle, digest
from tests.test_hostile import _strip, attacked_run, clean, scenario  # noqa: F401, F811

LIAR = "agent-2"


class NanLiar:
    """Agent 2's reports carry ``h_i = NaN``; its step names the bundle it really sends."""

    def __init__(self) -> None:
        self.rewritten: dict[int, TxBundle] = {}
        self.lied = 0

    def __call__(self, topic: Topic, msg: Message):
        if isinstance(msg, AgentStep) and msg.src == LIAR and msg.tick in self.rewritten:
            fake = self.rewritten.pop(msg.tick)
            return [], dataclasses.replace(msg, tx_digest=digest(fake))
        if not (isinstance(msg, TxBundle) and msg.src == LIAR):
            return [], None
        packets = []
        for p in msg.packets:
            if isinstance(p.payload, Report):
                payload = dataclasses.replace(p.payload, h_i=float("nan"))
                p = Packet(src=p.src, dst=p.dst, payload=payload)
                self.lied += 1
            packets.append(p)
        fake = dataclasses.replace(msg, packets=tuple(packets))
        if fake.packets != msg.packets:
            self.rewritten[msg.tick] = fake
            return [], fake
        return [], None


def _flood(n: int):
    """72 tiny, different bundles on agent 2's own transmit key, delivered before the real one
    (under its own certificate in ``--secure``: nothing else may publish there)."""
    state = {"ticks": 0}

    def attack(topic: Topic, msg: Message):
        if isinstance(msg, TxBundle) and msg.src == LIAR and state["ticks"] < 3:
            state["ticks"] += 1
            junk = [
                (topic, TxBundle(src=LIAR, seq=10_000 + j, t_ns=msg.t_ns, tick=msg.tick))
                for j in range(n)
            ]
            return junk, None
        return [], None

    return attack


def _lost(events: list[dict]) -> list[dict]:
    return [e for e in events if e.get("kind") == MessageLost.KIND]


def test_a_nan_report_is_the_agents_loss_and_evidence_not_a_stall(scenario, tmp_path) -> None:  # noqa: F811
    liar = NanLiar()
    events, summary = attacked_run(scenario, tmp_path, liar)
    assert liar.lied > REFUSED_FAULTY_COUNT
    assert summary["complete"] and not summary["aborted"]
    assert summary["ticks"] == scenario.time.n_ticks
    lost = _lost(events)
    assert lost and {e["node"] for e in lost} == {LIAR}
    assert {e["cause"] for e in lost} == {"non_finite"}
    refused = [e for e in events if e.get("kind") == "message_refused"]
    assert [e["agent"] for e in refused] == [2] * len(lost)
    typed = [e for e in events if e.get("kind") == "fault_identified" and e.get("agent") == 2]
    assert any(e["type"] == REFUSED_TYPE and e["evidence"] == "refused_messages" for e in typed)


@pytest.mark.parametrize("n", [MAX_COPIES - 1, 72])
def test_a_flood_on_its_own_key_costs_only_that_agent(scenario, clean, tmp_path, n) -> None:  # noqa: F811
    events, summary = attacked_run(scenario, tmp_path, _flood(n))
    lost = _lost(events)
    assert summary["complete"] and not summary["aborted"]
    if n < MAX_COPIES:  # within the copies budget: the named bundle is held, nothing changes
        assert not lost
        assert _strip(summary) == _strip(clean[1])
    else:
        assert lost and {e["node"] for e in lost} == {LIAR}
        assert {e["cause"] for e in lost} == {"too_many_copies"}
        assert len(lost) <= 3
