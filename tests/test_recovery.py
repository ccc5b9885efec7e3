"""Recovery after an identification (``ground.recovery``, ``InformationMap.quarantine``).

Exact retraction: after a quarantine the map equals the map that never fused the source's rows
after the evidence time; a release (the alarm cleared) puts back the map that never quarantined,
less the weight's discount on the quarantine's span (none at weight 1, or 0).
The planner applies a type's registry policy on identification, undoes it on a clear or a
revision. ``[recovery] enabled`` defaults to off, round-trips the codec and leaves the scenario's
dict (and so the digests) unchanged when off.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.ground.alarms import event
from swarm_fdir.ground.recovery import APPLY, RECOVERED, UNDO, RecoveryPlanner, policy_of
from swarm_fdir.inspection.infomap import InformationMap
from swarm_fdir.scenario import (
    FaultSpec,
    RecoveryConfig,
    ScenarioError,
    apply_overrides,
    load_scenario,
    parse_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from swarm_fdir.scenario.faults import FAULTS, RECOVERY_REASONS, Recovery

ROOT = Path(__file__).resolve().parents[1]

M, S, LIAR = 12, 4, 2


def _shares(seed: int = 3, n: int = 8) -> list[tuple[int, tuple[int, ...], np.ndarray]]:
    """``n`` shares ``(t_ns, sources, cumulative rows)``: every source's row grows each share."""
    rng = np.random.default_rng(seed)
    rows = np.zeros((S, M))
    out = []
    for k in range(n):
        rows = rows + rng.exponential(1.0, (S, M)) * (rng.random((S, M)) < 0.5)
        sources = tuple(int(s) for s in rng.permutation(S)[: rng.integers(2, S + 1)])
        out.append(((k + 1) * 10**9, sources, rows[list(sources)].copy()))
    return out


def _map(keep: bool = True) -> InformationMap:
    return InformationMap(np.linspace(0.5, 1.5, M), 1.0, S, keep_history=keep)


def _fused(shares, skip_after_ns: int | None = None) -> InformationMap:
    """A map fed ``shares``; with ``skip_after_ns`` the liar's rows after it are left out."""
    m = _map(keep=False)
    for t, sources, rows in shares:
        keep = [
            i
            for i, s in enumerate(sources)
            if skip_after_ns is None or s != LIAR or t <= skip_after_ns
        ]
        m.fuse(tuple(sources[i] for i in keep), rows[keep], t)
    return m


@pytest.mark.parametrize("evidence_s", [0, 3, 5, 100])
def test_quarantine_retracts_exactly_what_was_fused_after_the_evidence(evidence_s: int) -> None:
    shares = _shares()
    m = _map()
    for t, sources, rows in shares:
        m.fuse(sources, rows, t)
    before = m.gains[LIAR].sum()
    retracted = m.quarantine(LIAR, evidence_s * 10**9)
    ref = _fused(shares, skip_after_ns=evidence_s * 10**9)
    assert np.array_equal(m.gains, ref.gains)  # the rows: bit for bit
    np.testing.assert_allclose(m.information, ref.information, rtol=1e-13)
    assert m.cost() == pytest.approx(ref.cost(), rel=1e-13)
    assert retracted == pytest.approx(before - ref.gains[LIAR].sum())
    if evidence_s == 0:
        assert not m.gains[LIAR].any()  # the map that never fused the liar
        assert retracted > 0
    if evidence_s == 100:
        assert retracted == 0.0


def test_quarantine_holds_back_later_rows_and_release_restores_them() -> None:
    shares = _shares(seed=5, n=10)
    m = _map()
    for t, sources, rows in shares[:4]:
        m.fuse(sources, rows, t)
    m.quarantine(LIAR, 2 * 10**9)
    for t, sources, rows in shares[4:]:
        m.fuse(sources, rows, t)
    assert np.array_equal(m.gains, _fused(shares, skip_after_ns=2 * 10**9).gains)
    m.release(LIAR)  # the alarm cleared: the map that never quarantined
    never = _fused(shares)
    assert np.array_equal(m.gains, never.gains)
    np.testing.assert_allclose(m.information, never.information, rtol=1e-13)
    assert not m.quarantined


@pytest.mark.parametrize("weight", [0.25, 1.0])
def test_a_release_keeps_the_quarantines_discount_on_the_span(weight: float) -> None:
    """A liar quarantined at ``w`` from 2 s, released at 6 s (its alarm cleared), fused on to
    10 s: its row is what it booked by 2 s, ``w`` times what it added from 2 to 6 s, and all
    it added after 6 s -- the lies of the span stay discounted (its rows are cumulative
    maxima: fused back whole, they came back with it); at ``w = 1`` (an honest source, a false
    alarm) the map that never quarantined. A second quarantine keeps the first discount."""
    shares = _shares(seed=9, n=10)
    m = _map()
    for t, sources, rows in shares[:3]:
        m.fuse(sources, rows, t)
    kept = m.row_until(LIAR, 2 * 10**9).copy()
    m.quarantine(LIAR, 2 * 10**9, weight)
    for t, sources, rows in shares[3:6]:
        m.fuse(sources, rows, t)
    at_release = m.quarantined[LIAR].copy()  # the raw row by 6 s
    m.release(LIAR)
    for t, sources, rows in shares[6:]:
        m.fuse(sources, rows, t)
    raw = _fused(shares).gains[LIAR]  # what it booked in all
    want = kept + weight * (at_release - kept) + (raw - at_release)
    np.testing.assert_allclose(m.gains[LIAR], want, rtol=1e-13, atol=1e-13)
    others = [i for i in range(S) if i != LIAR]
    assert np.array_equal(m.gains[others], _fused(shares).gains[others])
    np.testing.assert_allclose(m.information, 1.0 + m.gains.sum(axis=0), rtol=1e-13)
    if weight == 1.0:
        assert np.array_equal(m.gains, _fused(shares).gains)
        return
    assert m.gains[LIAR].sum() < raw.sum()
    discount = (1 - weight) * (at_release - kept)
    m.quarantine(LIAR, 8 * 10**9, 1.0)  # a second alarm, its weight 1: the first discount stays
    np.testing.assert_allclose(m.gains[LIAR], raw - discount, rtol=1e-13, atol=1e-13)
    m.release(LIAR)
    np.testing.assert_allclose(m.gains[LIAR], raw - discount, rtol=1e-13, atol=1e-13)


def test_quarantine_needs_the_history() -> None:
    with pytest.raises(ValueError, match="keep_history"):
        _map(keep=False).quarantine(LIAR, 0)


def test_every_type_names_a_documented_policy() -> None:
    for kind in FAULTS:
        assert isinstance(kind.recovery, Recovery)
        assert len(RECOVERY_REASONS[kind.recovery]) > 40
    assert policy_of("spurious_report") is Recovery.QUARANTINE
    assert policy_of("orbit_actuator") is Recovery.PASSIVATE
    assert policy_of("unknown") is None


def test_planner_applies_on_identification_and_undoes_on_clear_and_revision() -> None:
    p = RecoveryPlanner()
    assert p.on_event(event("alarm_raised", 10, 1, "unknown", evidence_t_s=0.005)) == []
    (d,) = p.on_event(event("fault_identified", 20, 1, "spurious_report", evidence_t_s=0.01))
    assert (d.action, d.policy, d.evidence_t_ns) == (APPLY, Recovery.QUARANTINE, 10_000_000)
    undo, apply = p.on_event(event("fault_revised", 30, 1, "nav_sensor", evidence_t_s=0.02))
    assert (undo.action, undo.policy) == (UNDO, Recovery.QUARANTINE)
    assert (apply.action, apply.policy) == (APPLY, Recovery.NAV_UPLINK)
    (done,) = p.on_event(event("alarm_cleared", 40, 1, "nav_sensor"))
    assert (done.action, done.policy, done.agent) == (RECOVERED, Recovery.NAV_UPLINK, 1)
    p.on_event(event("alarm_raised", 45, 2, "orbit_actuator", evidence_t_s=0.04))
    (undo,) = p.on_event(event("alarm_cleared", 46, 2, "orbit_actuator"))
    assert (undo.action, undo.policy, undo.agent) == (UNDO, Recovery.PASSIVATE, 2)
    assert p.on_event(event("global_alarm", 50, None, None)) == []
    assert not p.active


def test_recovery_key_defaults_on_and_round_trips() -> None:
    """On by default (with the passivation's check, without re-plans) and always written; a
    resolved scenario written before the flip -- no section, or none of ``check_passivation``
    -- reads as it ran: off."""
    s = load_scenario(ROOT / "scenarios" / "short.toml")
    assert s.recovery == RecoveryConfig(enabled=True, check_passivation=True, replan=False)
    d = scenario_to_dict(s)
    assert d["recovery"] == {"enabled": True, "check_passivation": True, "avoid_collisions": True}
    assert scenario_from_dict(d) == s
    off = dataclasses.replace(s, recovery=RecoveryConfig(enabled=False))
    assert scenario_from_dict(scenario_to_dict(off)) == off
    old = {k: v for k, v in d.items() if k != "recovery"}  # as written before 2026-12-24
    assert scenario_from_dict(old).recovery == RecoveryConfig(
        enabled=False, check_passivation=False, avoid_collisions=False
    )
    assert scenario_from_dict({**old, "recovery": {"enabled": True}}).recovery == RecoveryConfig(
        enabled=True, check_passivation=False, avoid_collisions=False
    )
    # written on 2026-12-24 before collision avoidance: it ran without detours
    noon = {**old, "recovery": {"enabled": True, "check_passivation": True}}
    assert scenario_from_dict(noon).recovery == RecoveryConfig(
        enabled=True, check_passivation=True, avoid_collisions=False
    )


def test_recovery_key_parses_and_rejects_a_non_bool() -> None:
    import tomllib

    data = tomllib.loads((ROOT / "scenarios" / "short.toml").read_text())
    on = parse_scenario(
        apply_overrides(data, {"recovery.enabled": True}), base_dir=ROOT / "scenarios"
    )
    assert on.recovery.enabled
    with pytest.raises(ScenarioError, match=r"recovery\.enabled"):
        parse_scenario(apply_overrides(data, {"recovery.enabled": 1}), base_dir=ROOT / "scenarios")
    with pytest.raises(ScenarioError, match=r"recovery\.bogus"):
        parse_scenario(apply_overrides(data, {"recovery.bogus": True}), base_dir=ROOT / "scenarios")


def _liar_run(tmp_path, enabled: bool, drop: float = 0.0):
    """The short run with a consistent x1.5 liar on agent 1 from 60 s: (events, cores)."""
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.app.outputs import merge_events

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    spec = FaultSpec(
        agent=1,
        type="spurious_report",
        start_s=60.0,
        duration_s=math.inf,
        magnitude=1.5,
        mode="consistent",
    )
    s = dataclasses.replace(
        s,
        faults=(spec,),
        recovery=RecoveryConfig(enabled=enabled),
        comms=dataclasses.replace(s.comms, drop_probability=drop),
    )
    cores: dict = {}
    out = tmp_path / f"{enabled}-{drop}"
    run = InProcessRun(s, prepare=cores.update)
    run.open_outputs(out, None)
    run.advance()
    run.finish()
    return merge_events(out, s.agents.count), cores


@pytest.mark.parametrize("drop", [0.0, 0.5])
def test_a_liar_is_quarantined_on_the_ground_and_in_every_peer(tmp_path, drop: float) -> None:
    from swarm_fdir.wire import keys

    events, cores = _liar_run(tmp_path, True, drop)
    # applied, and re-weighed once two windows measure it (weight 0 until then: ground.core)
    apply, *reweighs = [e for e in events if e["kind"] == "recovery_action"]
    assert (apply["agent"], apply["policy"], apply["action"]) == (1, "quarantine", "apply")
    assert [r["action"] for r in reweighs] in ([], ["reweigh"])
    since_ns = round(apply["since_t_s"] * 1e9)  # the evidence's onset (test_quarantine_span)
    assert since_ns <= round(apply["evidence_t_s"] * 1e9)
    ground = cores[keys.GROUND].map
    assert ground.quarantined.keys() == {1}
    # honest H_ground: the liar's rows after the onset count at the weight only
    w = (reweighs or [apply])[-1]["weight"]
    assert 0.0 <= w < 1.0 and ground.quarantine_weight(1) == w
    held, kept = ground.quarantined[1], ground.row_until(1, since_ns)
    np.testing.assert_allclose(ground.gains[1], kept + w * (held - kept), rtol=1e-15)
    ids = {c for a in (apply, *reweighs) for c in a["command_ids"]}
    assert len(ids) == 4 * (1 + len(reweighs))  # one per peer, per action
    executed = [e for e in events if e["kind"] == "command_executed"]
    # delivered and executed exactly once each, whatever the drop rate (re-sends, idempotence)
    assert sorted(e["command_id"] for e in executed) == sorted(ids)
    for peer in (0, 2, 3, 4):
        m = cores[keys.agent_node(peer)].map
        assert m.quarantined.keys() == {1} and m.quarantine_weight(1) == w
        held, kept = m.quarantined[1], m.row_until(1, since_ns)
        np.testing.assert_allclose(m.gains[1], kept + w * (held - kept), rtol=1e-15)
    assert not cores[keys.agent_node(1)].map.quarantined  # nothing commands the liar itself


def test_recovery_off_sends_nothing(tmp_path) -> None:
    events, cores = _liar_run(tmp_path, False)
    assert any(e["kind"] == "alarm_raised" and e["agent"] == 1 for e in events)
    assert not any(e["kind"] in ("recovery_action", "command_queued") for e in events)
    assert all(not c.map.keep_history for c in cores.values() if hasattr(c, "map"))


def _truth_after(tmp_path, faults, passivate: bool, tag: str) -> np.ndarray:
    """Agent 1's true relative state at the end of the short run (cut to 200 s)."""
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.wire import keys

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    s = dataclasses.replace(s, faults=faults, time=dataclasses.replace(s.time, duration_s=200.0))

    def prepare(cores) -> None:
        cores[keys.agent_node(1)].passivated = passivate

    run = InProcessRun(s, prepare=prepare)
    run.open_outputs(tmp_path / tag, None)
    run.advance()
    state = run.sim.truth.rel_states_lvlh()[1].copy()
    run.finish()
    return state


def test_passivation_stops_the_fault_impulses_in_the_truth(tmp_path) -> None:
    kick = FaultSpec(
        agent=1,
        type="orbit_actuator",
        start_s=30.0,
        duration_s=math.inf,
        magnitude=0.05,
        mode="scaled",
    )
    clean = _truth_after(tmp_path, (), False, "clean")
    kicked = _truth_after(tmp_path, (kick,), False, "kicked")
    passive = _truth_after(tmp_path, (kick,), True, "passive")
    assert np.linalg.norm(kicked[:3] - clean[:3]) > 1.0  # impulses moved it off its PRO
    np.testing.assert_array_equal(passive, clean)  # thrusters off: not one impulse applied


def test_a_weighted_quarantine_counts_later_information_at_its_weight() -> None:
    shares = _shares(seed=9, n=10)
    m = _map()
    for t, sources, rows in shares[:6]:
        m.fuse(sources, rows, t)
    m.quarantine(LIAR, 3 * 10**9, weight=0.25)
    for t, sources, rows in shares[6:]:
        m.fuse(sources, rows, t)
    kept = _fused(shares, skip_after_ns=3 * 10**9).gains[LIAR]
    raw = _fused(shares).gains[LIAR]
    np.testing.assert_allclose(m.gains[LIAR], kept + 0.25 * (raw - kept), rtol=1e-15)
    others = [s for s in range(S) if s != LIAR]
    assert np.array_equal(m.gains[others], _fused(shares).gains[others])
    with pytest.raises(ValueError, match="weight"):
        m.quarantine(0, 0, weight=1.5)


def _short_run(
    tmp_path, tag: str, enabled: bool, prepare=None, faults=(), duration_s=300.0, fdir=None
):
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.app.outputs import build_summary, merge_events

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    s = dataclasses.replace(
        s,
        faults=faults,
        recovery=RecoveryConfig(enabled=enabled),
        time=dataclasses.replace(s.time, duration_s=duration_s),
    )
    if fdir:  # [fdir] keys of the run (e.g. drift_test)
        s = dataclasses.replace(s, fdir=dataclasses.replace(s.fdir, **fdir))
    cores: dict = {}

    def prep(c) -> None:
        cores.update(c)
        if prepare is not None:
            prepare(c)

    out = tmp_path / tag
    run = InProcessRun(s, prepare=prep)
    run.open_outputs(out, None)
    run.advance()
    run.finish()
    summary = build_summary(out, s, "test", wall_time_s=0.0, mode="in_process")
    return merge_events(out, s.agents.count), summary, cores


def test_fault_free_runs_are_identical_with_recovery_on_and_off(tmp_path) -> None:
    from swarm_fdir.app.outputs import comparable

    ev_off, s_off, _ = _short_run(tmp_path, "off", False)
    ev_on, s_on, _ = _short_run(tmp_path, "on", True)
    assert ev_on == ev_off  # no alarm, no action, not one message more
    assert s_on["recovery"] == {
        "actions": [],
        "quarantined": [],
        "belief_error": s_on["recovery"]["belief_error"],
    }
    skip = ("recovery", "scenario_resolved")  # the switch itself, and what it did (nothing)

    def strip(s: dict) -> dict:
        return {k: v for k, v in comparable(s).items() if k not in skip}

    assert strip(s_on) == strip(s_off)


def test_a_forced_false_alarm_is_undone_when_it_clears(tmp_path) -> None:
    """Test hook: the ground's detector is made to raise an orbit-actuator alarm on healthy
    agent 2 at its first report after 90 s and to clear it after 180 s: the ground passivates
    it, then switches its thrusters on again, each command executed once."""
    from swarm_fdir.wire import keys
    from tests.hooks import forced_false_alarm

    prepare = forced_false_alarm(2, 90.0, 180.0)
    events, summary, cores = _short_run(tmp_path, "false", True, prepare)
    actions = [(a["action"], a["policy"], a["agent"]) for a in summary["recovery"]["actions"]]
    assert actions == [("apply", "passivate", 2), ("undo", "passivate", 2)]
    executed = [e for e in events if e["kind"] == "command_executed"]
    assert [(e["agent"], e["command"]) for e in executed] == [(2, "passivate"), (2, "passivate")]
    assert not cores[keys.agent_node(2)].passivated  # thrusters on again
    assert all(
        a["delivered"] and a["delivery_delay_s"] >= 0 for a in summary["recovery"]["actions"]
    )


@pytest.mark.slow
@pytest.mark.gate
def test_processes_equal_in_process_with_recovery_on(tmp_path) -> None:
    """One real multi-process run: a consistent liar quarantined by command in every peer
    (re-weighed once two windows measured it), and a liar proven at its first report whose
    quarantine is re-weighed from its shares."""
    from swarm_fdir.app.outputs import comparable
    from tests.e2e_util import SHORT, run_both_ways

    scn = tmp_path / "liar.toml"
    scn.write_text(
        SHORT.read_text()
        + '\n[recovery]\nenabled = true\n\n[[faults]]\nagent = 1\ntype = "spurious_report"\n'
        + 'start_s = 60.0\nmagnitude = 1.5\nmode = "consistent"\n'
        + '\n[[faults]]\nagent = 3\ntype = "spurious_report"\nstart_s = 0.0\nmagnitude = 3.0\n'
    )
    (ev_a, s_a), (ev_b, s_b) = run_both_ways(scn, tmp_path)
    assert any(e["kind"] == "command_executed" for e in ev_a)
    actions = s_a["recovery"]["actions"]
    assert {a["policy"] for a in actions} == {"quarantine"}
    assert sorted(a["agent"] for a in actions if a["action"] == "reweigh") == [1, 3]
    assert ev_a == ev_b and comparable(s_a) == comparable(s_b)


def test_recovery_rows_in_the_viewer_log_and_the_report() -> None:
    from swarm_fdir.ground.viz import recovery_line
    from swarm_fdir.studies.run_report import recovery_table

    action = {
        "t_ns": 121 * 10**9,
        "kind": "recovery_action",
        "agent": 1,
        "type": "spurious_report",
        "policy": "quarantine",
        "action": "apply",
        "executed": True,
        "command_ids": [1, 2],
        "delivery_delay_s": 4.0,
    }
    line = recovery_line(action)
    assert "agent-1 RECOVERY APPLY: quarantine" in line and "commands 1, 2" in line
    weighed = recovery_line({**action, "action": "reweigh", "weight": 0.5})
    assert "RECOVERY REWEIGH: quarantine" in weighed and "later information x0.50" in weighed
    acked = {
        "t_ns": 0,
        "kind": "command_acked",
        "agent": 0,
        "command_id": 2,
        "command": "passivate",
    }
    assert "REFUSED" in recovery_line({**acked, "attempts": 3, "refused": True})
    table = recovery_table({"recovery": {"actions": [action], "belief_error": 0.01}})
    assert "quarantine" in table and "<td>4</td>" in table and "0.01" in table
    assert recovery_table({}) == ""


def test_the_campaign_report_pairs_runs_off_and_on_by_seed_fault_and_drop() -> None:
    from swarm_fdir.studies.campaign import load_campaign
    from swarm_fdir.studies.campaign_report import recovery_lines, recovery_pairs

    c = load_campaign(ROOT / "scenarios" / "campaigns" / "recovery_liars.toml")
    seeds_off = sorted(r.scenario["seed"] for r in c.runs if not r.scenario["recovery"]["enabled"])
    seeds_on = sorted(r.scenario["seed"] for r in c.runs if r.scenario["recovery"]["enabled"])
    assert seeds_off and seeds_off == seeds_on  # common seeds: every on run has its off twin

    def result(seed: int, on: bool, drop: float, h_ground: float, t: float, tg=None) -> dict:
        fault = {"agent": 1, "type": "spurious_report", "start_s": 10.0, "magnitude": 1.5}
        return {
            "status": "ok",
            "seed": seed,
            "recovery_enabled": on,
            "drop_probability": drop,
            "faults": [fault],
            "H_final": 1.0,
            "H_ground_final": h_ground,
            "mission": {"time_to_complete_s": t, "time_to_complete_ground_s": tg},
        }

    results = [
        result(1, False, 0.0, 0.90, 100.0, 160.0),
        result(1, True, 0.0, 0.99, 80.0, 100.0),
        result(2, False, 0.0, 0.80, 120.0, None),  # the ground never complete: not paired
        result(2, True, 0.0, 1.01, 90.0, 120.0),
        result(1, False, 0.5, 0.85, 130.0),  # no twin: not paired
    ]
    pairs = recovery_pairs(results)
    assert list(pairs) == [("spurious_report", 0.0)] and len(pairs["spurious_report", 0.0]) == 2
    (row,) = recovery_lines(results)[2:]
    # errors 10 %, 20 % off (median 15 %), 1 %, 1 % on; optimism the same off, 1 % and 0 on;
    # no fault-free run: no figure against it
    assert row == (
        "| spurious_report | 0 | 2 | 15.00% | 1.00% | 15.00% | 0.50% | - | - | 25 | 60 |"
    )
    # the fault-free twins of seeds 1 and 2 (drop 0): the ground's own fault-free belief
    free = {**result(1, False, 0.0, 1.10, 100.0), "faults": []}
    free2 = {**result(2, False, 0.0, 1.00, 100.0), "faults": []}
    (row,) = recovery_lines([*results, free, free2])[2:]  # a fault-free run off alone: no pair
    assert row == (
        "| spurious_report | 0 | 2 | 15.00% | 1.00% | 15.00% | 0.50% | 19.09% | 5.50% | 25 | 60 |"
    )  # off: |0.90 - 1.10| / 1.10 = 18.2 %, |0.80 - 1.00| = 20 %; on: 10 %, 1 %


_NAV_BIAS = FaultSpec(
    agent=1, type="nav_sensor", start_s=60.0, duration_s=math.inf, magnitude=10.0, mode="scaled"
)
"""A 10 m navigation bias on agent 1 from 60 s (the nav-uplink recovery's tests)."""


def _recovery_kinds(events: list[dict]) -> list[tuple[str, str | None]]:
    """The alarm, recovery and command-execution events in order, with their action/command."""
    return [
        (e["kind"], e.get("action") or e.get("command"))
        for e in events
        if e["kind"] in ("alarm_raised", "alarm_cleared", "recovery_action", "command_executed")
    ]


def test_a_navigation_bias_is_corrected_by_uplink_and_the_alarm_recovers(tmp_path) -> None:
    from swarm_fdir.wire import keys

    events, summary, cores = _short_run(
        tmp_path, "nav", True, faults=(_NAV_BIAS,), duration_s=900.0
    )
    kinds = _recovery_kinds(events)
    assert kinds == [
        ("alarm_raised", None),
        ("recovery_action", "apply"),
        ("command_executed", "nav_correction"),
        ("alarm_cleared", None),  # healthy telemetry again, and it stays quiet to the end
        ("recovery_action", "recovered"),
    ]
    truth = cores[keys.SIM].faults.nav_bias_m(1, 900.0)
    uplinked = np.asarray(cores[keys.agent_node(1)].nav_correction_m)
    assert np.linalg.norm(uplinked - truth) < 0.2 * np.linalg.norm(truth)  # the estimate fits


def test_the_kinematic_drift_test_restarts_at_an_executed_nav_correction(tmp_path) -> None:
    """``fdir.drift_test = "kinematic"`` with the nav uplink: the correction moves the reported
    position without its velocity, which the test reads as a drift for its 20 windows unless it
    restarts at the correction's executed ack. The alarm recovers and nothing fires after."""
    from swarm_fdir.wire import keys

    events, summary, cores = _short_run(
        tmp_path,
        "kin",
        True,
        faults=(_NAV_BIAS,),
        duration_s=900.0,
        fdir={"drift_test": "kinematic"},
    )
    kinds = _recovery_kinds(events)
    assert kinds == [
        ("alarm_raised", None),
        ("recovery_action", "apply"),
        ("command_executed", "nav_correction"),
        ("alarm_cleared", None),  # and no new alarm (nor revision) to the end
        ("recovery_action", "recovered"),
    ]
    executed_s = next(e["t_ns"] / 1e9 for e in events if e["kind"] == "command_executed")
    ground = cores[keys.GROUND].detector
    windows = ground.summary()["window_features"]["1"]
    after = [
        w
        for w, win in zip(windows, ground.state[1].windows, strict=True)
        if win.t_ns / 1e9 > executed_s + 60.0
    ]
    assert after and all(w["kin_drift_m"] <= w["kin_thr_m"] for w in after)


def test_a_larger_weight_reweighs_a_quarantine_and_a_smaller_one_does_not() -> None:
    """``InformationMap.quarantine`` on a source already quarantined: the retraction stays; a
    larger weight re-weighs what it added since (exactly, as if quarantined so at once), a
    smaller or equal one -- a late copy of the first command -- changes nothing."""
    shares = _shares(seed=11, n=10)
    m, direct = _map(), _map()
    for t, sources, rows in shares[:5]:
        m.fuse(sources, rows, t)
        direct.fuse(sources, rows, t)
    m.quarantine(LIAR, 3 * 10**9, weight=0.0)
    direct.quarantine(LIAR, 3 * 10**9, weight=0.5)
    for t, sources, rows in shares[5:]:
        m.fuse(sources, rows, t)
        direct.fuse(sources, rows, t)
    zero = m.gains[LIAR].copy()
    added = -m.quarantine(LIAR, 3 * 10**9, weight=0.5)
    np.testing.assert_allclose(m.gains, direct.gains, rtol=1e-15)
    assert added == pytest.approx(float((m.gains[LIAR] - zero).sum())) and added > 0
    assert m.quarantine(LIAR, 3 * 10**9, weight=0.0) == 0.0  # the late first command
    assert m.quarantine_weight(LIAR) == 0.5
    np.testing.assert_allclose(m.gains, direct.gains, rtol=1e-15)


def test_a_liar_proven_at_its_first_report_is_weighed_by_its_shares(tmp_path) -> None:
    """A x3 liar of ``H_i`` alone from 0 s: its first report claims more than physics gives
    (``H_i`` above ``w^2 gain_sum`` while every ``V`` is the prior), so it is proven a spurious
    report at once and every later report is refused too -- no report window to weigh its
    information by. The quarantine holds its rows back (weight 0) until its own shares show
    what they are worth (its rows are what it saw: ratio ~1), then re-weighs them, on the
    ground and, by command, in every peer: the ground's final H is the fault-free run's."""
    liar = FaultSpec(
        agent=1, type="spurious_report", start_s=0.0, duration_s=math.inf, magnitude=3.0
    )
    events, summary, _ = _short_run(tmp_path, "on", True, faults=(liar,))
    _, free, _ = _short_run(tmp_path, "free", False)
    (alarm,) = summary["agents"][1]["alarms"]
    assert alarm["type"] == "spurious_report" and alarm["evidence"] == "impossible_claim"
    actions = [e for e in events if e.get("kind") == "recovery_action"]
    assert [(a["action"], a["agent"]) for a in actions] == [("apply", 1), ("reweigh", 1)]
    assert actions[0]["weight"] == 0.0 and 0.9 <= actions[1]["weight"] <= 1.0
    executed = [e for e in events if e.get("kind") == "command_executed"]
    for cid in actions[1]["command_ids"]:  # every peer re-weighed, once
        assert sum(e.get("command_id") == cid for e in executed) == 1
    g, g0 = summary["global"]["H_ground_final"], free["global"]["H_ground_final"]
    assert abs(g - g0) / g0 < 0.01, (g, g0)


def test_the_paper_orbit_attack_is_passivated_and_stays_in_reach() -> None:
    """Issue 34's case, by default: in ``paper_actuator_attack_1`` agent 4's orbit actuator
    kicked it out of the ground's range for good (its last report before 4,700 s, 77 reports
    in all). With recovery on by default the ground passivates it at the identification (the
    command executed once, within seconds), and its reports keep arriving to the run's end.
    Read from the stored reference, which ``tests/test_digests.py`` holds to the live run."""
    import gzip
    import json

    ref = ROOT / "tests" / "data" / "reference" / "paper_actuator_attack_1.json.gz"
    data = json.loads(gzip.decompress(ref.read_bytes()))
    events, summary = data["events"], data["summary"]
    (alarm,) = summary["agents"][4]["alarms"]
    (action,) = summary["recovery"]["actions"]
    assert (action["agent"], action["policy"], action["executed"]) == (4, "passivate", True)
    assert action["t_ns"] / 1e9 == alarm["t_s"] and action["delivery_delay_s"] <= 5.0
    executed = [e for e in events if e["kind"] == "command_executed"]
    assert [(e["agent"], e["command"]) for e in executed] == [(4, "passivate")]
    reports = [e["t_s"] for e in events if e["kind"] == "report_received" and e["agent"] == 4]
    assert max(reports) > summary["sim_time_s"] - 2 * 60.0  # in reach to the end
    assert len(reports) > 150
    healthy = [a for a in summary["agents"] if a["id"] != 4]
    assert not any(a["alarms"] for a in healthy)


def test_an_intermittent_bias_that_ends_is_uncorrected_and_its_alarm_clears(tmp_path) -> None:
    """Corrections add up (``GroundCore._nav_uplink``): a nominal navigation bias on agent 1
    from 120 s for 600 s is uplinked and its alarm clears ``recovered``; when it ends, the
    agent's own correction is the error -- a second ``nav_sensor`` alarm -- whose uplink sends
    the correction in force plus the new residual, about zero (sent alone, the residual was
    ``-b``: the agent then off by ``+b`` again and the alarm open to the end)."""
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.app.outputs import build_summary, merge_events
    from swarm_fdir.scenario.faults import FAULT_BY_NAME
    from swarm_fdir.wire import keys

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    bias_m = FAULT_BY_NAME["nav_sensor"].nominal_si
    spec = FaultSpec(agent=1, type="nav_sensor", start_s=120.0, duration_s=600.0, magnitude=bias_m)
    s = dataclasses.replace(s, faults=(spec,), time=dataclasses.replace(s.time, duration_s=1500.0))
    cores: dict = {}
    out = tmp_path / "run"
    run = InProcessRun(s, prepare=cores.update)
    run.open_outputs(out, None)
    run.advance()
    run.finish()
    events = merge_events(out, s.agents.count)
    summary = build_summary(out, s, "test", wall_time_s=0.0, mode="in_process")
    first, second = summary["agents"][1]["alarms"]
    assert first["type"] == second["type"] == "nav_sensor"
    assert first["t_s"] >= 120.0 and first["cleared_t_s"] < 720.0 <= second["t_s"]
    assert second["cleared_t_s"] < 1500.0 and summary["agents"][1]["status"] == "recovered"
    uplinks = [e for e in events if e["kind"] == "recovery_action"]
    assert [(e["action"], e["policy"]) for e in uplinks] == [
        ("apply", "nav_uplink"),
        ("recovered", "nav_uplink"),
        ("apply", "nav_uplink"),
        ("recovered", "nav_uplink"),
    ]
    sent = cores[keys.GROUND].nav_correction_m[1]
    held = cores[keys.agent_node(1)].nav_correction_m
    assert held == pytest.approx(sent)  # the agent holds the ground's last correction
    assert np.linalg.norm(held) < 0.2 * bias_m  # about none: the bias is gone
    assert not any(a["alarms"] for a in summary["agents"] if a["id"] != 1)
