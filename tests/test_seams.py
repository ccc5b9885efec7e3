"""The typed seams between cores and shells: run events, link outcomes, ticked messages, topics,
and the sim's barrier query (``wire.events``, ``wire.linkmodel``, ``wire.schema``,
``wire.keys``, ``sim.core``)."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.comms.core import LinkDown
from swarm_fdir.ground.alarms import event
from swarm_fdir.ground.core import ReportGap, ReportLate, ReportReceived
from swarm_fdir.scenario import load_scenario
from swarm_fdir.sim.core import FaultInjected
from swarm_fdir.sim.node import build_core as build_sim
from swarm_fdir.wire import keys
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.linkmodel import LinkCounters, LinkModel, LinkOutcome
from swarm_fdir.wire.lockstep import conflict_event
from swarm_fdir.wire.schema import MESSAGE_TYPES, PAYLOAD_KINDS, AgentStep, Stop, TickedMessage
from tests.test_signatures import _functions, _problems

ROOT = Path(__file__).resolve().parents[1]


def test_an_event_writes_the_json_object_the_dict_events_had() -> None:
    """``t_ns``, ``kind``, then the fields in declaration order: the keys, values and order of
    the dicts the cores appended before (so ``events.jsonl`` is unchanged)."""
    got = ReportReceived(t_ns=5, agent=2, seq=7, h_i=0.25, report_t_ns=3).as_dict()
    want = {"t_ns": 5, "kind": "report_received", "agent": 2, "seq": 7, "h_i": 0.25}
    assert list(got.items()) == [*want.items(), ("report_t_ns", 3)]
    assert ReportLate(t_ns=5, agent=2, seq=6, h_i=0.2, report_t_ns=1).as_dict()["kind"] == (
        "report_late"
    )
    assert ReportGap(t_ns=1, agent=0, from_seq=2, to_seq=5).as_dict() == {
        "t_ns": 1,
        "kind": "report_gap",
        "agent": 0,
        "from_seq": 2,
        "to_seq": 5,
    }
    fault = FaultInjected(t_ns=9, agent=1, type="nav_sensor", magnitude=2.0).as_dict()
    assert fault == {
        "t_ns": 9,
        "kind": "fault_injected",
        "agent": 1,
        "type": "nav_sensor",
        "magnitude": 2.0,
        "truth": True,
    }
    stop = Stop(src=keys.SIM, tick=4, reason="x")
    assert conflict_event(40, keys.GROUND, stop, 4).as_dict() == {
        "t_ns": 40,
        "kind": "message_conflict",
        "receiver": keys.GROUND,
        "source": keys.SIM,
        "message": "stop",
        "tick": 4,
    }


def test_events_are_frozen_and_keyword_only_and_the_detectors_share_the_base() -> None:
    down = LinkDown(t_ns=1, link="agent-0->ground")
    with pytest.raises(dataclasses.FrozenInstanceError):
        down.link = "x"  # type: ignore[misc]
    with pytest.raises(TypeError):
        LinkDown(1, "agent-0->ground")  # type: ignore[misc]
    alarm = event("alarm_raised", 7, 3, "nav_sensor", metric=0.5)
    assert isinstance(alarm, RunEvent) and isinstance(down, RunEvent)
    assert alarm.as_dict() == {
        "t_ns": 7,
        "agent": 3,
        "metric": 0.5,
        "kind": "alarm_raised",
        "type": "nav_sensor",
    }


def test_link_counters_are_keyed_by_outcome_and_keep_the_summary_keys() -> None:
    model = LinkModel(
        ("agent-0", "ground"),
        radius_m=10.0,  # the two nodes are 50 m apart: every message is out of range
        drop_probability=0.0,
        burst_p_enter=0.0,
        burst_p_exit=1.0,
        latency_ticks=0,
        seed=np.random.SeedSequence(1),
    )
    model.step({"agent-0": np.array([50.0, 0.0, 0.0]), "ground": np.zeros(3)})
    assert model.transmit("agent-0", "ground") is LinkOutcome.DROPPED_RANGE
    totals = model.totals()
    assert list(totals) == [
        "sent",
        "delivered",
        "dropped_range",
        "dropped_random",
        "dropped_burst",
        "in_flight",
    ]
    assert totals["sent"] == totals["dropped_range"] == 1 and totals["delivered"] == 0
    total = LinkCounters()
    total.add(model.counters[0])
    total.add(model.counters[0])
    assert total.as_dict()["dropped_range"] == 2 and total.outcomes[LinkOutcome.DELIVERED] == 0


def test_every_lockstep_message_has_its_tick_on_the_base_and_no_payload_does() -> None:
    ticked = {kind for kind, cls in MESSAGE_TYPES.items() if issubclass(cls, TickedMessage)}
    assert ticked == set(MESSAGE_TYPES) - {cls.KIND for cls in PAYLOAD_KINDS}
    fields = [f.name for f in dataclasses.fields(AgentStep)]
    assert fields[:4] == ["src", "seq", "t_ns", "tick"]  # the wire order is as before


def test_topics_are_values_mapped_to_keys_by_one_table() -> None:
    assert Topic("step", 3) == Topic("step", 3) and len({Topic("mail"), Topic("mail")}) == 1
    assert keys.topic_key("r", Topic("step", 3)) == keys.agent_step("r", 3)
    assert keys.topic_key("r", Topic("control")) == keys.control("r")
    with pytest.raises(ValueError, match="unknown topic"):
        keys.topic_key("r", Topic("nothing"))  # type: ignore[arg-type]


def test_asking_the_sim_what_its_barrier_misses_changes_nothing() -> None:
    """``missing()`` is a query: only ``close_barrier()`` closes the frame of the previous tick
    once the agents' steps are in (then the comms proxy is waited for only at a mail tick)."""
    scenario = load_scenario(ROOT / "scenarios" / "short.toml", overrides={"target.n_pois": 100})
    sim = build_sim(scenario)
    assert sim.ready()
    sim.step()  # tick 0: the sensor frames; the barrier of tick 0 is open
    agents = [keys.agent_node(i) for i in range(scenario.agents.count)]
    assert sim.missing() == agents
    for i in range(scenario.agents.count):
        sim.accept(
            AgentStep(
                src=keys.agent_node(i),
                seq=0,
                tick=0,
                agent=i,
                boresight_cmd_lvlh=(1.0, 0.0, 0.0),
                target_poi=-1,
                sensor_digest=sim._sensor_digests[(0, i)],  # it answers the frame it was sent
            )
        )
    before = (sim._closed_tick, len(sim._held_frames))
    for _ in range(3):
        sim.missing()
    assert (sim._closed_tick, len(sim._held_frames)) == before
    sim.close_barrier()
    assert sim._closed_tick == 0 and len(sim._held_frames) == before[1] + 1
    sim.close_barrier()  # idempotent
    assert sim._closed_tick == 0 and len(sim._held_frames) == before[1] + 1
    assert sim.missing() == ([keys.COMMS] if sim._mail_due else [])


@pytest.mark.parametrize(
    "source", ["swarm_fdir/wire/runtime.py", "swarm_fdir/wire/ports.py", "swarm_fdir/wire/shell.py"]
)
def test_the_runtime_and_its_seams_take_typed_parameters(source: str) -> None:
    """No untyped ``core``, ``bus`` or ``viz`` and no ``Any`` in the runtime's signatures."""
    tree = ast.parse((ROOT / source).read_text())
    problems = [msg for fn in _functions(tree) for msg in _problems(fn)]
    assert not problems, problems
