"""The ground core's report bookkeeping and the detector's persistence rule (pure, no transport)."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import pytest

from swarm_fdir.ground.core import GroundCore
from swarm_fdir.ground.fdir import FdirDetector, build_detector
from swarm_fdir.ground.state import Window
from swarm_fdir.scenario import load_scenario, parse_scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.schema import Mail, Packet, Report, RxBundle
from swarm_fdir.wire.worldcache import world_for
from tests.e2e_util import make_report

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def setup():
    s = load_scenario(ROOT / "scenarios" / "short.toml").public()
    return s, world_for(s)


def _mail(tick: int, *dst: str) -> Mail:
    return Mail(src=keys.COMMS, seq=tick, t_ns=tick * 10**9, tick=tick, dst=tuple(sorted(dst)))


def _deliver(ground: GroundCore, tick: int, reports: list[Report]):
    """Tick ``tick`` with a bundle for the ground (and its mail listing it, from tick 1)."""
    packets = tuple(Packet(src=r.src, dst=keys.GROUND, payload=r) for r in reports)
    ground.accept(
        RxBundle(
            src=keys.COMMS, seq=tick, t_ns=tick * 10**9, tick=tick, dst=keys.GROUND, packets=packets
        )
    )
    assert not ground.ready() or tick == 0  # the clock is the mail (tick 0 has none)
    if tick:
        ground.accept(_mail(tick, keys.GROUND))
    assert ground.ready()
    return ground.step()


def test_the_ground_steps_on_the_mail_and_publishes_only_when_a_bundle_came(setup) -> None:
    """Protocol: a tick whose mail does not list the ground steps with no packets and publishes
    nothing; a listed tick waits for its bundle and publishes the barrier's ``TxBundle``; a
    bundle the mail did not announce is rejected; the ground may run up to the sync period
    behind (its inbox holds the mails of those ticks)."""
    from swarm_fdir.wire.lockstep import GROUND_SYNC_TICKS, GROUND_WINDOW_TICKS

    s, world = setup
    ground = GroundCore(s, world, detector=build_detector(s, world))
    assert ground.ready() and ground.step() == []  # tick 0 brings nothing: known, no mail
    for k in range(1, GROUND_SYNC_TICKS + 1):  # the ground lags: every mail is held
        ground.accept(_mail(k, "agent-0"))
    assert ground.rejected == {}
    for _ in range(1, 4):
        assert ground.ready() and ground.step() == []
    ground.accept(_mail(ground.tick + GROUND_WINDOW_TICKS, "agent-0"))  # beyond: early
    assert ground.rejected == {"early": 1}
    ground.accept(RxBundle(src=keys.COMMS, seq=4, t_ns=4 * 10**9, tick=4, dst=keys.GROUND))
    assert ground.ready() and ground.step() == []  # not announced by mail 4
    assert ground.rejected == {"early": 1, "unexpected_message": 1}
    while ground.tick < GROUND_SYNC_TICKS + 1:
        ground.step()
    assert not ground.ready()  # the clock stops with the mails
    k = ground.tick
    ground.accept(_mail(k, "agent-1", keys.GROUND))
    assert not ground.ready()  # listed: waits for its bundle
    report = make_report(0, 1, k, 1.0)
    packet = Packet(src=report.src, dst=keys.GROUND, payload=report)
    ground.accept(
        RxBundle(src=keys.COMMS, seq=k, t_ns=k * 10**9, tick=k, dst=keys.GROUND, packets=(packet,))
    )
    assert ground.ready()
    out = ground.step()
    assert [t for t, _ in out] == [Topic("ground_tx")] and out[0][1].tick == k
    assert [p.payload.acked for p in out[0][1].packets] == [(1,)]


def test_duplicates_late_and_gaps(setup) -> None:
    s, world = setup
    ground = GroundCore(s, world, detector=build_detector(s, world))
    assert ground.ready() and ground.step() == []  # tick 0
    for k in range(1, 3):
        _deliver(ground, k, [])
    out = _deliver(
        ground, 3, [make_report(0, 1, 30, 1.0), make_report(0, 3, 90, 3.0)]
    )  # seq 2 lost
    acks = [p.payload for p in out[0][1].packets]
    assert acks and acks[0].acked == (1, 3)
    _deliver(ground, 4, [make_report(0, 3, 90, 3.0), make_report(0, 2, 60, 2.0)])  # duplicate, late
    record = ground.records[0]
    assert sorted(record.reports) == [1, 2, 3]
    assert (record.duplicates, record.late, record.gaps) == (1, 1, 1)
    kinds = [e["kind"] for e in (ev.as_dict() for ev in ground.events) if e.get("agent") == 0]
    assert kinds.count("report_received") == 2 and kinds.count("report_late") == 1
    assert kinds.count("report_gap") == 1


def test_forged_report_rejected(setup) -> None:
    s, world = setup
    ground = GroundCore(s, world, detector=build_detector(s, world))
    forged = dataclasses.replace(make_report(1, 1, 0, 1.0), src=keys.agent_node(2))
    assert ground.ready() and ground.step() == []  # tick 0
    _deliver(ground, 1, [forged])
    assert ground.rejected == {"forged_source": 1} and not ground.records[1].reports


def _window(
    t_s: float, metric: float, candidates=(), anchored=1.0, performance="deteriorating"
) -> Window:
    feats = {"anchored": anchored, "psi_ratio": 1.0, "pos_dev_m": 0.0}
    return Window(
        t_ns=round(t_s * 1e9),
        metric=metric,
        threshold=0.5,
        performance=performance,
        features=feats,
        candidates=tuple(candidates),
    )


def test_persistence_needs_consecutive_windows(setup) -> None:
    s, world = setup
    det = FdirDetector(s, world)
    assert det.persistence == 2
    assert det._decide(0, _window(30, 0.9)) == []
    assert det._decide(0, _window(60, 0.1)) == []  # interrupted
    assert det._decide(0, _window(90, 0.9)) == []
    raised = det._decide(0, _window(120, 0.9))
    assert [e.kind for e in raised] == ["alarm_raised"] and raised[0].type == "unknown"
    ident = det._decide(0, _window(150, 0.9, ["inspection_sensor"]))
    assert ident == []  # one window of evidence is not enough
    ident = det._decide(0, _window(180, 0.9, ["inspection_sensor"]))
    assert [e.kind for e in ident] == ["fault_identified"] and ident[0].type == "inspection_sensor"
    assert det.state[0].alarms[0]["type"] == "inspection_sensor"


def test_a_window_within_tau_of_the_visibility_band_is_no_exceedance(setup) -> None:
    """``H_m`` far above ``tau`` but the report within ``tau`` of ``[dH_lo, dH_hi]`` (a never-seen
    POI at the edge of visibility; ``band_metric``): no alarm however long it lasts; beyond it,
    the window counts as before."""
    s, world = setup
    det = FdirDetector(s, world)
    for t in range(30, 300, 30):
        w = _window(t, 25.0)  # threshold 0.5
        w.features.update({"band_metric": 0.3, "dH": 9.1, "dH_lo": 0.003, "dH_hi": 7.0})
        assert det._decide(3, w) == []
    assert det.state[3].exceed_run == 0
    for t in (300, 330):
        w = _window(t, 25.0)
        w.features.update({"band_metric": 0.6, "dH": 11.2, "dH_lo": 0.003, "dH_hi": 7.0})
        events = det._decide(3, w)
    assert [e.kind for e in events] == ["alarm_raised"]


def test_unanchored_windows_are_no_data(setup) -> None:
    s, world = setup
    det = FdirDetector(s, world)
    det._decide(1, _window(30, 0.9))
    det._decide(1, _window(60, 5.0, anchored=0.0))  # psi unknown: neither counts nor resets
    raised = det._decide(1, _window(90, 0.9))
    assert [e.kind for e in raised] == ["alarm_raised"]


def test_alarm_clears_after_quiet_windows(setup) -> None:
    s, world = setup
    det = FdirDetector(s, world)
    for t in (30, 60):
        det._decide(2, _window(t, 0.1, ["pointing_actuator"]))
    assert det.state[2].alarm is not None
    events = []
    for i in range(6):
        events += det._decide(2, _window(90 + 30 * i, 0.05))
    assert [e.kind for e in events] == ["alarm_cleared"]
    assert det.state[2].alarm is None and det.state[2].alarms[0]["cleared_t_s"] == pytest.approx(
        240.0
    )


def _ground_inputs(scenario, tmp_path: Path) -> list:
    """Every message the ground core accepted during an in-process run of ``scenario``."""
    from swarm_fdir.app import harness
    from swarm_fdir.wire import keys

    got: list = []

    def record(cores) -> None:
        ground = cores[keys.GROUND]
        accept = ground.accept

        def recording(msg) -> None:
            got.append(msg)
            accept(msg)

        ground.accept = recording

    harness.run_in_process(scenario, tmp_path, prepare=record)
    return got


def _feed(scenario, inputs) -> GroundCore:
    from swarm_fdir.ground.node import build_core

    ground = build_core(scenario)
    for msg in inputs:
        ground.accept(msg)
        while ground.ready() and not ground.stopped:
            ground.step()
    return ground


def test_replayed_duplicated_and_reordered_reports_change_nothing(tmp_path) -> None:
    """Replays of old reports (old seq), duplicates and reordering within a bundle: same FDIR."""
    data = tomllib.loads((ROOT / "scenarios" / "short.toml").read_text())
    data["faults"] = [{"agent": 1, "type": "pointing_actuator", "start_s": 60.0, "magnitude": 30.0}]
    scenario = parse_scenario(data, base_dir=ROOT / "scenarios")
    inputs = _ground_inputs(scenario, tmp_path)
    clean = _feed(scenario, inputs)
    assert clean.detector.summary()["alarms"]["1"]  # the fault is found: there is something to keep
    seen: list[Packet] = []
    attacked = []
    for msg in inputs:
        if isinstance(msg, RxBundle):
            replays = tuple(p for p in seen if isinstance(p.payload, Report))[-8:]
            seen += msg.packets
            packets = (*msg.packets, *replays, *msg.packets)[::-1]  # dup, replay, reverse order
            msg = dataclasses.replace(msg, packets=packets)
            attacked.append(msg)
            attacked.append(msg)  # the whole bundle again: rejected as a duplicate or stale
        else:
            attacked.append(msg)
    hit = _feed(scenario, attacked)
    assert hit.events == clean.events
    assert hit.detector.summary() == clean.detector.summary()
    assert sum(r.duplicates for r in hit.records) > sum(r.duplicates for r in clean.records)
    assert hit.rejected.get("duplicate", 0) + hit.rejected.get("stale", 0) > 0


def test_an_improved_h_test_that_no_telemetry_explains_is_a_spuriousmake_report(setup) -> None:
    """A persisting "improved" exceedance with every telemetry test nominal (the consistent
    liar: its psi ratio stays 1) is typed ``spurious_report`` at the same window an ``unknown``
    alarm would be raised; a deteriorating one stays ``unknown``; an improved one that a
    telemetry test explains is typed by that test, not as a liar."""
    s, world = setup
    times = (30, 60, 90)
    liar = FdirDetector(s, world)
    events = [liar._decide(0, _window(t, 0.9, performance="improved")) for t in times]
    assert [[e.kind for e in ev] for ev in events] == [[], ["alarm_raised"], []]
    assert events[1][0].type == "spurious_report"
    worse = FdirDetector(s, world)
    events = [worse._decide(0, _window(t, 0.9)) for t in times]
    assert [[e.kind for e in ev] for ev in events] == [[], ["alarm_raised"], []]
    assert events[1][0].type == "unknown"
    orbit = FdirDetector(s, world)
    windows = [_window(t, 0.9, ["orbit_actuator"], performance="improved") for t in times]
    events = [orbit._decide(0, w) for w in windows]
    assert events[1][0].kind == "alarm_raised" and events[1][0].type == "orbit_actuator"
    assert orbit.state[0].alarms[0]["type"] == "orbit_actuator"


def test_the_silence_test_uses_the_link_model_until_the_losses_reject_it(setup) -> None:
    """``SilenceMonitor.link_model_run_probability``: the run's tries under the scenario's (bursty) link
    model while the other agents' missed windows fit it; ``None`` (the measured rule) once
    they are far more than the model allows."""
    from swarm_fdir.scenario import scenario_from_dict, scenario_to_dict
    from swarm_fdir.wire.linkmodel import link_loss_probability

    s, world = setup
    doc = scenario_to_dict(s)
    doc["comms"].update(drop_probability=0.2, burst_p_enter=0.005, burst_p_exit=0.21)
    doc["fdir"]["report_retries"] = 2
    bursty = scenario_from_dict(doc)
    det = FdirDetector(bursty, world)
    monitor = det.silence
    every = monitor.step_model.report_every
    assert monitor.try_offsets[0] == 0 and len(monitor.try_offsets) == 3
    st = det.state[0]
    st.silence_misses = [(10 * every, False), (11 * every, False)]
    st.misses = st.open_loss_run = 2
    for other in det.state:
        other.opportunities = 100
    p_run = monitor.link_model_run_probability(0)
    tries = [k + o for k in (10 * every, 11 * every) for o in monitor.try_offsets]
    assert p_run == pytest.approx(link_loss_probability(tries, 0.2, 0.005, 0.21))
    assert p_run > 1e-4  # one burst: no transmitter loss
    for other in det.state[1:]:
        other.misses = 30  # 30 % of windows lost: far worse than the model's ~2 %
    assert monitor.link_model_run_probability(0) is None


def test_the_detector_reads_a_view_and_returns_what_it_produced(setup) -> None:
    """The detector sees the ground through a ``GroundView`` and hands its telemetry back in
    a ``Detected`` (the nominal cost every 10th tick), writing into nothing of the ground's;
    the ground records it in the order it came, before its own cost of the tick."""
    from swarm_fdir.ground.view import Detected, GroundView
    from swarm_fdir.wire.telemetry import NominalCost

    s, world = setup
    det = build_detector(s, world)
    costs: list[int] = []
    reports: tuple[dict, ...] = tuple({} for _ in range(s.agents.count))

    def view(tick: int) -> GroundView:
        return GroundView(
            tick=tick, reports=reports, shares=(), map_cost=lambda: costs.append(tick) or 1.0
        )

    first = det.on_tick(0, 0, view(0))
    assert isinstance(first, Detected) and first.events == ()
    assert [type(t) for t in first.telemetry] == [NominalCost]
    assert det.on_tick(1, 10**9, view(1)).telemetry == ()
    assert costs == [0, 1]  # the map cost is a query, asked once per tick
    ground = GroundCore(s, world, detector=build_detector(s, world))
    assert ground.ready() and ground.step() == []
    assert [type(t).__name__ for t in ground.telemetry] == ["NominalCost", "GroundCost"]
