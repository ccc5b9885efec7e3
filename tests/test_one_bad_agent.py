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

import numpy as np
import pytest

from swarm_fdir.comms.core import MAX_COPIES, MessageLost
from swarm_fdir.ground.alarms import INFLATED_CLAIM_CAUSES, REFUSED_TYPE, UNEXPLAINED_GAIN_TYPE
from swarm_fdir.ground.core import REFUSED_FAULTY_COUNT
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.schema import AgentStep, InfoShare, Message, Packet, Report, TxBundle, digest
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
    typed = [e for e in events if e.get("kind") in TYPED and e.get("agent") == 2]
    assert any(e["type"] == REFUSED_TYPE and e["evidence"] == "refused_messages" for e in typed)
    _agrees(summary, 2, len(lost))


TYPED = ("alarm_raised", "fault_identified", "fault_revised")


def _agrees(summary: dict, agent: int, refused: int, proves: str = REFUSED_TYPE) -> None:
    """The summary says what the events say: the agent faulty, its open alarm of the type the
    refusals prove, its count of refused messages; no other agent has a count."""
    row = summary["agents"][agent]
    assert row["status"] == "faulty"
    assert row["refused_messages"] == refused
    open_alarms = [a for a in row["alarms"] if "cleared_t_s" not in a]
    assert [a["type"] for a in open_alarms][-1:] == [proves]
    others = [a for a in summary["agents"] if a["id"] != agent]
    assert not [a["id"] for a in others if "refused_messages" in a]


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


# ---------------------------------------------------------------- #5 physics bounds on claims


class Rewriter:
    """Agent 2 rewrites its own packets (``change(payload) -> payload``), consistently: its step
    names the rewritten bundle's digest, as its own process would."""

    def __init__(self, change) -> None:
        self.change = change
        self.rewritten: dict[int, TxBundle] = {}

    def __call__(self, topic: Topic, msg: Message):
        if isinstance(msg, AgentStep) and msg.src == LIAR and msg.tick in self.rewritten:
            fake = self.rewritten.pop(msg.tick)
            return [], dataclasses.replace(msg, tx_digest=digest(fake))
        if not (isinstance(msg, TxBundle) and msg.src == LIAR):
            return [], None
        packets = tuple(
            Packet(src=p.src, dst=p.dst, payload=self.change(p.payload)) for p in msg.packets
        )
        fake = dataclasses.replace(msg, packets=packets)
        self.rewritten[msg.tick] = fake
        return [], fake


def _huge_gains(payload):
    if isinstance(payload, InfoShare):
        return dataclasses.replace(payload, gains=np.full_like(payload.gains, 1e308))
    return payload


def _decreasing(payload):
    if isinstance(payload, Report):
        return dataclasses.replace(payload, h_i=1.0 / payload.seq)
    return payload


def _negative(payload):
    if isinstance(payload, Report):
        return dataclasses.replace(payload, h_i=-payload.h_i - 1.0)
    return payload


def _absurd(payload):
    if isinstance(payload, Report):
        return dataclasses.replace(payload, h_i=1e300, gain_sum=1e300, inv_range_sq_sum=1e300)
    return payload


@pytest.mark.parametrize(
    ("change", "cause"),
    [
        (_huge_gains, "impossible_claim"),
        (_decreasing, "decreasing_claim"),
        (_negative, "out_of_range"),
        (_absurd, "impossible_claim"),
    ],
)
def test_impossible_claims_are_refused_and_prove_the_liar(
    scenario,  # noqa: F811
    clean,  # noqa: F811
    tmp_path,
    change,
    cause,
) -> None:
    events, summary = attacked_run(scenario, tmp_path, Rewriter(change))
    assert summary["complete"]
    refused = [e for e in events if e.get("kind") == "message_refused"]
    assert refused and {e["agent"] for e in refused} == {2}
    assert cause in {e["cause"] for e in refused}
    typed = [e for e in events if e.get("agent") == 2 and e.get("kind") in TYPED]
    # a claim beyond physics proves the liar (a spurious report, at once); a negative or a
    # falling sum is a corrupted message (invalid messages)
    proves = UNEXPLAINED_GAIN_TYPE if cause in INFLATED_CLAIM_CAUSES else REFUSED_TYPE
    assert any(e["type"] == proves and e.get("evidence") == cause for e in typed)
    _agrees(summary, 2, len(refused), proves)
    cleared = [e for e in events if e.get("agent") == 2 and e.get("kind") == "alarm_cleared"]
    first = min(e["t_ns"] for e in typed if e.get("evidence") == cause)
    assert not [e for e in cleared if e["t_ns"] > first]  # a proof is never cleared
    h_ground = summary["global"]["H_ground_final"]
    assert np.isfinite(h_ground) and h_ground > 0.5 * clean[1]["global"]["H_ground_final"]
    if change is _huge_gains:  # neighbours refuse them too (one shared check): nobody fuses
        agents = summary["rejected"]
        refusing = [i for i in (0, 1, 3, 4) if agents[f"agent-{i}"].get("impossible_claim", 0)]
        assert refusing, agents


# ---------------------------------------------------------------- #4 a replayed earlier run


def test_a_replayed_earlier_run_completes_counted_and_flagged(scenario, clean, tmp_path) -> None:  # noqa: F811
    """Every message of an earlier run (another seed) delivered on this run's keys just before
    the real message of the same topic and tick (the replay wins every race). Sensor frames and
    steps are chained to this run (``prev_digest``, ``sensor_digest``): all refused
    (``replayed``). For the other kinds plain mode cannot tell a replay from a forgery: the
    next-tick copies are used and reported (``conflict``), the rest refused (``duplicate``,
    ``unnamed_copy``); the run completes and says TAMPERED. A used copy that claims the
    impossible for this run is proven a spurious report; nothing else raises an alarm."""
    tape: dict[tuple, list] = {}
    earlier = dataclasses.replace(scenario, seed=scenario.seed + 1)

    def record(topic: Topic, msg: Message):
        tape.setdefault((topic, getattr(msg, "tick", None)), []).append(msg)
        return [], None

    attacked_run(earlier, tmp_path / "earlier", record)
    n_replayed = sum(len(v) for v in tape.values())

    def replay(topic: Topic, msg: Message):
        return list((topic, m) for m in tape.pop((topic, getattr(msg, "tick", None)), [])), None

    _, summary = attacked_run(scenario, tmp_path / "attacked", replay)
    assert n_replayed > 1000 and summary["complete"] and summary["ticks"] == clean[1]["ticks"]
    assert summary["tampered"]["conflicts"] > 0
    assert summary["tampered"]["refused_messages"] >= summary["tampered"]["conflicts"]
    # the chained kinds are refused, every one: each replayed sensor frame at its agent (it
    # does not continue the agent's chain) and each replayed step at the sim
    n = scenario.agents.count
    ticks = scenario.time.n_ticks
    assert summary["rejected"]["sim"]["replayed"] == n * ticks
    assert all(summary["rejected"][f"agent-{i}"]["replayed"] == ticks for i in range(n))
    # a replayed report of the earlier run (its own POIs, noise and calibration) used in place
    # of the agent's may claim more images than any camera near this run's plan can face: the
    # geometry proofs (``fdir.claim_proofs = "geometry"``) then prove the report impossible and
    # type it a spurious report -- which it is, though plain mode cannot say who sent it. Any
    # other change of an agent's status is a false alarm the replay caused
    for attacked, ok in zip(summary["agents"], clean[1]["agents"], strict=True):
        if attacked["status"] != ok["status"]:
            assert attacked["alarms"], attacked
            for alarm in attacked["alarms"]:
                assert alarm["type"] == "spurious_report", alarm
                assert {"count_claim", "range_sum_claim", "poi_claim"} & set(alarm["features"])


_LIAR_PROCESS = """
import dataclasses, sys
from swarm_fdir.agents import core
real = core.AgentCore._file_report
def lie(self, *args, **kwargs):
    report = dataclasses.replace(real(self, *args, **kwargs), h_i=float("nan"))
    self.outbox[report.seq] = report  # what it transmits
    return report
core.AgentCore._file_report = lie
from swarm_fdir.app.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.gate
def test_a_real_agent_process_that_reports_nan_costs_only_itself(tmp_path) -> None:
    """The issue's attack in a real multi-process run (one router on loopback): agent 2's own
    process files every report with ``h_i = NaN`` (its shell's encoder sends it; comms' decoder
    refuses it). Before: comms waited for the named bundle, the run aborted at tick 31 ("comms
    lost"). Now every process exits 0 and agent 2 is named and identified."""
    import subprocess
    import sys

    from swarm_fdir.app.outputs import merge_events
    from swarm_fdir.wire.bus import free_tcp_port
    from tests.e2e_util import ROOT, start_router, stop_process, variant

    scn = variant(tmp_path, "liar", duration_s=120.0)
    out = tmp_path / "out"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    common = ["--scenario", str(scn), "--run-id", "liar", "--out", str(out), "--no-viz"]
    common += ["--connect", endpoint]
    argvs = {
        "sim": ["-m", "swarm_fdir", "sim"],
        "comms": ["-m", "swarm_fdir", "comms"],
        "ground": ["-m", "swarm_fdir", "ground"],
        "agents-0-1": ["-m", "swarm_fdir", "agent", "--id", "0-1"],
        "agents-3-4": ["-m", "swarm_fdir", "agent", "--id", "3-4"],
        "liar": ["-c", _LIAR_PROCESS, "agent", "--id", "2"],
    }
    router = start_router(endpoint)
    procs = {
        n: subprocess.Popen(
            [sys.executable, *a, *common],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for n, a in argvs.items()
    }
    try:
        errs = {n: p.communicate(timeout=120)[1] for n, p in procs.items()}
    finally:
        for p in procs.values():
            stop_process(p)
        router.stop()
    codes = {n: p.returncode for n, p in procs.items()}
    assert codes == dict.fromkeys(argvs, 0), (codes, errs)
    events = merge_events(out, 5)
    lost = _lost(events)
    assert lost and {e["node"] for e in lost} == {LIAR}
    assert {e["cause"] for e in lost} == {"non_finite"}
    typed = [e for e in events if e.get("kind") in TYPED and e.get("agent") == 2]
    assert any(e.get("evidence") == "refused_messages" for e in typed)


def test_an_injected_invalid_messages_fault_is_typed_by_the_alarm_machine(
    scenario,  # noqa: F811
    clean,  # noqa: F811
    tmp_path,
) -> None:
    """The registry's ``invalid_messages`` fault (a scenario key, no harness): agent 2's reports
    carry ``h_i = NaN`` from 60 s on. Its bundles are refused by comms, the ground counts them,
    the alarm machine types it (``alarm_raised``, type ``invalid_messages``); ``summary.json``
    shows it faulty with that alarm and its count; the run completes, and no other agent gains
    a count or loses a message."""
    from swarm_fdir.scenario.model import FaultSpec

    fault = FaultSpec(
        agent=2, type="invalid_messages", start_s=60.0, duration_s=float("inf"), magnitude=0.0
    )
    injected = dataclasses.replace(scenario, faults=(fault,))
    events, summary = attacked_run(injected, tmp_path)
    assert summary["complete"] and summary["ticks"] == scenario.time.n_ticks
    lost = _lost(events)
    assert len(lost) >= REFUSED_FAULTY_COUNT and {e["node"] for e in lost} == {LIAR}
    assert min(e["tick"] for e in lost) * scenario.time.dt_s >= 60.0
    raised = [e for e in events if e.get("kind") == "alarm_raised" and e.get("agent") == 2]
    assert [e["type"] for e in raised][-1] == REFUSED_TYPE
    _agrees(summary, 2, len(lost))
    assert not [e for e in events if e.get("kind") == "alarm_cleared" and e.get("agent") == 2]
    healthy = [a["status"] for a in summary["agents"] if a["id"] != 2]
    assert healthy == [a["status"] for a in clean[1]["agents"] if a["id"] != 2]


_REPLAY_PROCESS = """
import sys, time
from swarm_fdir.wire import keys
from swarm_fdir.wire.bus import client_config, open_bus
from swarm_fdir.wire.schema import AgentStep, SensorFrame, TxBundle, decode, digest, encode
run, endpoint, ticks = sys.argv[1], sys.argv[2], {int(t) for t in sys.argv[3].split(",")}
bus = open_bus(client_config(connect=[endpoint]))
bus.subscribe(keys.sensor(run, 2))
step_key = keys.agent_step(run, 2)
sent, deadline = 0, time.monotonic() + 60.0
while ticks and time.monotonic() < deadline:
    event = bus.get(timeout_s=1.0)
    if event is None or event.kind != "sample":
        continue
    frame = decode(event.payload)
    if not isinstance(frame, SensorFrame) or frame.tick not in ticks:
        continue
    ticks.discard(frame.tick)
    # agent 2's step of this tick in an earlier run: it names that run's bundle, never sent here
    earlier = TxBundle(src="agent-2", seq=frame.tick, t_ns=frame.t_ns - 1, tick=frame.tick)
    step = AgentStep(src="agent-2", seq=frame.tick, t_ns=frame.t_ns, tick=frame.tick, agent=2,
                     boresight_cmd_lvlh=(1.0, 0.0, 0.0), target_poi=-1, n_packets=1,
                     tx_digest=digest(earlier))
    bus.put(step_key, encode(step))
    sent += 1
print(sent, flush=True)
bus.close()
"""

REPLAYED_TICKS = (6, 13, 20)


def test_a_replayed_agent_step_in_a_real_run_is_refused_not_a_stall(tmp_path) -> None:
    """Issue 35 #4 as processes (one router on loopback): a replayer watches agent 2's sensor
    key and, at ticks 6, 13 and 20, publishes agent 2's step of an earlier run at once -- it
    wins the race against the real agent, which computes first -- naming that run's bundle,
    which nobody sends here. Before: the sim took it, its frame named the missing bundle, and
    comms waited for it until the barrier timeout (the run aborted). Now the sim refuses a step
    that does not answer the sensor frame it sent (``replayed``, counted); the run completes."""
    import subprocess
    import sys

    from swarm_fdir.app.outputs import merge_events
    from swarm_fdir.wire.bus import free_tcp_port
    from tests.e2e_util import ROOT, start_router, stop_process, variant

    scn = variant(tmp_path, "replay", duration_s=60.0)
    out = tmp_path / "out"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    common = ["--scenario", str(scn), "--run-id", "replay", "--out", str(out), "--no-viz"]
    common += ["--connect", endpoint]
    argvs = {
        "sim": ["-m", "swarm_fdir", "sim", "--barrier-timeout", "10"],
        "comms": ["-m", "swarm_fdir", "comms"],
        "ground": ["-m", "swarm_fdir", "ground"],
        "agents-0-1": ["-m", "swarm_fdir", "agent", "--id", "0-1"],
        "agent-2": ["-m", "swarm_fdir", "agent", "--id", "2"],
        "agents-3-4": ["-m", "swarm_fdir", "agent", "--id", "3-4"],
    }
    router = start_router(endpoint)
    ticks = ",".join(str(t) for t in REPLAYED_TICKS)
    replayer = subprocess.Popen(
        [sys.executable, "-c", _REPLAY_PROCESS, "replay", endpoint, ticks],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    procs = {
        n: subprocess.Popen(
            [sys.executable, *a, *common],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for n, a in argvs.items()
    }
    try:
        errs = {n: p.communicate(timeout=120)[1] for n, p in procs.items()}
        replayed = replayer.communicate(timeout=70)[0]
    finally:
        for p in (*procs.values(), replayer):
            stop_process(p)
        router.stop()
    codes = {n: p.returncode for n, p in procs.items()}
    assert replayed.strip() == str(len(REPLAYED_TICKS))
    assert codes == dict.fromkeys(argvs, 0), (codes, errs)
    import json

    sim = json.loads((out / "parts" / "sim.summary.json").read_text())
    assert not sim.get("aborted") and sim["ticks"] == 60
    # each replay is refused: as `replayed` when it wins the race against the real agent's
    # step, as `stale` when a loaded machine let the real step arrive first (CI: 2 and 1)
    rejected = sim["rejected"]
    assert rejected.get("replayed", 0) >= 1, rejected
    assert rejected.get("replayed", 0) + rejected.get("stale", 0) == len(REPLAYED_TICKS), rejected
    assert not _lost(merge_events(out, 5))


def test_an_in_process_run_refuses_the_corrupted_messages_as_processes_do(tmp_path) -> None:
    """The in-process harness without the codec believes our own messages; a scenario with a
    fault that corrupts them (``FaultKind.corrupts_messages``) is routed through the bytes, so the
    NaN reports are refused and the fault is typed as in a multi-process run."""
    from swarm_fdir.scenario import load_scenario
    from swarm_fdir.scenario.faults import FAULT_BY_NAME
    from swarm_fdir.scenario.model import FaultSpec
    from tests.e2e_util import SHORT, run_inprocess

    assert [k for k, f in FAULT_BY_NAME.items() if f.corrupts_messages] == [REFUSED_TYPE]
    base = load_scenario(SHORT, overrides={"time.duration_s": 240.0, "target.n_pois": 100})
    fault = FaultSpec(
        agent=2, type="invalid_messages", start_s=60.0, duration_s=float("inf"), magnitude=0.0
    )
    events, summary = run_inprocess(dataclasses.replace(base, faults=(fault,)), tmp_path)
    (row,) = [a for a in summary["agents"] if a["id"] == 2]
    assert row["status"] == "faulty" and row["alarms"][-1]["type"] == REFUSED_TYPE
    assert not [a for a in summary["agents"] if a["id"] != 2 and a["alarms"]]
    # its refused messages are its own fault's, which the ground identified: not an attack
    refused = sum(sum(c.values()) for c in summary["rejected"].values())
    assert refused > 0 and "tampered" not in summary
    assert summary["refused_explained"] == {
        LIAR: {"type": REFUSED_TYPE, "refused_messages": refused}
    }
    assert set(summary["rejected_from"]["comms"]) == {LIAR}
    from swarm_fdir.app.launcher import headline

    assert "TAMPERED" not in headline(summary)
    assert f"refused {refused} messages of {LIAR} (identified: {REFUSED_TYPE})" in headline(summary)


def test_refusals_the_fdir_does_not_explain_still_say_tampered() -> None:
    """``app.outputs.tampering``: refusals from an agent the ground identified as sending invalid
    messages are its fault's; any other refusal (a sender nobody identified), a conflict or a
    router refusal keeps the verdict, which then says how many were explained."""
    from swarm_fdir.app.outputs import explained_refusals, tampering

    agents = [{"id": 2, "alarms": [{"type": REFUSED_TYPE}]}, {"id": 3, "alarms": []}]
    from_faulty = {"comms": {LIAR: {"non_finite": 4, "lost_refused": 4}}}
    explained = explained_refusals(from_faulty, agents)
    assert explained == {LIAR: {"type": REFUSED_TYPE, "refused_messages": 8}}
    rejected = {"comms": {"non_finite": 4, "lost_refused": 4}, "ground": {}}
    assert tampering(rejected, None, explained) == {}
    forged = {"comms": {"non_finite": 4, "lost_refused": 4, "forged_source": 1}}
    verdict = tampering(forged, None, explained)
    assert verdict["refused_messages"] == 9 and verdict["explained_by_fdir"] == 8
    assert tampering(rejected, {"tls_refused": 2}, explained)["router_refusals"]["tls_refused"] == 2
    unidentified = [{"id": 2, "alarms": [{"type": "spurious_report"}]}]
    assert explained_refusals(from_faulty, unidentified) == {}
    assert tampering(rejected, None, {})["refused_messages"] == 8
