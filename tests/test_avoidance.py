"""Collision avoidance (``planning.avoidance``): the conflict decision, the detour back onto the
agent's own PRO, the cost cap from the execution error, and the HCW drift gain behind it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.inspection.orbits import Pro, hcw_stm, orbital_period_s, pro_state_lvlh
from swarm_fdir.planning.avoidance import (
    closest_approach,
    detour,
    drift_gain_s,
    execution_drift_m,
)
from swarm_fdir.planning.safe_set import SafeSet
from swarm_fdir.planning.station_keeping import StationKeepingOptions, path_times_s
from swarm_fdir.planning.transfer import propagate_with_impulses

N = 0.00113  # rad/s, ~500 km LEO
PRO = Pro(rho_x_m=20.0, rho_y_m=40.0, rho_z_m=20.0, alpha_rad=0.3, beta_rad=1.1)
SAFE = SafeSet(keep_out_radius_m=5.0, min_separation_m=5.0, max_range_m=1000.0)
OPTIONS = StationKeepingOptions(
    tolerance_m=1.0,
    lookahead_s=600.0,
    tof_s=0.1 * orbital_period_s(N),
    n_impulses=3,
    safe=SAFE,
)
FROM_S = 1000.0


def _own_path(t_s: np.ndarray) -> np.ndarray:
    """The agent's positions on its PRO at ``t_s``."""
    return np.asarray(pro_state_lvlh(PRO, N, t_s)).reshape(len(t_s), 6)[:, :3]


def _crossing_threat(miss_m: float, frac: float = 0.5) -> tuple[np.ndarray, float]:
    """A threat flying a straight line at 5 cm/s that passes ``miss_m`` from the agent's PRO
    position at ``frac`` of the detour's interval: ``(path (J, 3), closest time)``."""
    path = path_times_s(FROM_S, OPTIONS)
    t_c = float(path[0] + frac * (path[-1] - path[0]))
    own_c = _own_path(np.array([t_c]))[0]
    v_own = np.asarray(pro_state_lvlh(PRO, N, t_c))[3:]
    side = np.cross(v_own, own_c)
    side /= np.linalg.norm(side)
    v = np.cross(side, v_own)
    v = 0.05 * v / np.linalg.norm(v)
    return own_c + miss_m * side + np.outer(path - t_c, v), t_c


def _state() -> np.ndarray:
    return np.asarray(pro_state_lvlh(PRO, N, FROM_S), dtype=float)


def _detour(threat: np.ndarray, state: np.ndarray | None = None, **kw: float):  # noqa: ANN202
    """The decision for the agent on its PRO at ``FROM_S`` (or ``state``), trigger 6 m, clear
    7 m unless given."""
    bounds = {"trigger_m": 6.0, "clear_m": 7.0, **kw}
    return detour(
        _state() if state is None else state,
        FROM_S,
        PRO,
        N,
        from_s=FROM_S,
        options=OPTIONS,
        threat_lvlh_m=threat,
        others_lvlh_m=None,
        **bounds,
    )


def test_drift_gain_is_the_free_drift_for_short_times_and_grows_with_time() -> None:
    """``max ||Phi_rv||``: a unit velocity error moves ``t`` metres in ``t`` seconds while
    ``n t << 1`` (free flight), and grows monotonically (the along-track secular term)."""
    assert drift_gain_s(N, 10.0) == pytest.approx(10.0, rel=1e-3)
    gains = [drift_gain_s(N, t) for t in (100.0, 500.0, 1000.0, 3000.0)]
    assert gains == sorted(gains)
    # by a full orbit the along-track drift 3 t dominates: more than 2 t, less than 4 t
    t_orbit = orbital_period_s(N)
    assert 2.0 * t_orbit < drift_gain_s(N, t_orbit) < 4.0 * t_orbit


def test_the_execution_drift_adds_the_impulses_errors_in_quadrature() -> None:
    """``s sqrt(sum |dv_k|^2) gain``: two equal impulses drift sqrt(2) times one; no error, none."""
    one = execution_drift_m(np.array([[0.01, 0.0, 0.0]]), 0.01, N, 480.0)
    assert one == pytest.approx(0.01 * 0.01 * drift_gain_s(N, 480.0))
    two = execution_drift_m(np.array([[0.01, 0.0, 0.0], [0.0, -0.01, 0.0]]), 0.01, N, 480.0)
    assert two == pytest.approx(math.sqrt(2.0) * one)
    assert execution_drift_m(np.array([[0.01, 0.0, 0.0]]), 0.0, N, 480.0) == 0.0


def test_no_conflict_no_detour() -> None:
    """A threat 30 m from the agent's path all along: nothing to do."""
    threat, _ = _crossing_threat(30.0)
    d = _detour(threat)
    assert d.correction is None
    assert d.miss_before_m > 6.0 and d.miss_after_m == d.miss_before_m
    assert d.delta_v_mps == 0.0


def test_a_conflict_gets_a_detour_that_clears_it_and_comes_back_onto_the_pro() -> None:
    """A threat crossing 2 m from the agent's path half-way: the detour keeps it at least
    ``clear_m`` (to the solver's accuracy at the path samples) and arrives on the PRO's
    state, phase-matched, at ``F + tof``."""
    threat, t_c = _crossing_threat(2.0)
    d = _detour(threat)
    assert d.miss_before_m == pytest.approx(2.0, abs=0.2)
    assert d.t_closest_s == pytest.approx(t_c, abs=OPTIONS.tof_s / 30)
    c = d.correction
    assert c is not None
    assert d.miss_after_m >= 7.0 - 0.05
    assert 0.0 < c.delta_v_mps < 0.2
    path = path_times_s(FROM_S, OPTIONS)
    flown = propagate_with_impulses(c.start_lvlh, N, FROM_S, c.impulse_times_s, c.dv_lvlh_mps, path)
    assert closest_approach(flown[:, :3], threat)[0] == pytest.approx(d.miss_after_m)
    arrival = flown[-1]
    on_pro = np.asarray(pro_state_lvlh(PRO, N, path[-1]))
    assert np.linalg.norm(arrival[:3] - on_pro[:3]) < 1e-3
    assert np.linalg.norm(arrival[3:] - on_pro[3:]) < 1e-5
    # and it stays clear of the keep-out on the way
    assert np.linalg.norm(flown[:, :3], axis=1).min() > SAFE.keep_out_radius_m


def test_a_detour_whose_own_error_drifts_more_than_it_buys_is_not_flown() -> None:
    """The same conflict: with the default execution error (1 %) and a correction 10 minutes
    later the detour is flown; with an error that drifts more than the 5 m it buys, not (and
    the decision says what it would have cost and drifted)."""
    threat, _ = _crossing_threat(2.0)
    flown = _detour(threat, execution_sigma=0.01, settle_s=600.0)
    assert flown.correction is not None
    assert 0.0 < flown.drift_m < flown.gain_m == pytest.approx(flown.miss_after_m - 2.0, abs=0.2)
    sloppy = _detour(threat, execution_sigma=0.5, settle_s=600.0)
    assert sloppy.correction is None
    assert sloppy.drift_m > sloppy.gain_m > 0.0
    assert sloppy.delta_v_mps == pytest.approx(flown.delta_v_mps)
    assert sloppy.miss_after_m == sloppy.miss_before_m


def test_the_agents_own_coast_is_what_is_checked() -> None:
    """The decision propagates the given state by HCW (a state off the PRO is where the agent
    goes, not where its plan is): a state that coasts 2 m from the threat conflicts though
    its PRO passes 30 m away."""
    threat, t_c = _crossing_threat(30.0)
    own_c = np.asarray(pro_state_lvlh(PRO, N, t_c))
    # a state at F whose coast passes 2 m from the threat's closest point at t_c
    target = threat[np.argmin(np.abs(path_times_s(FROM_S, OPTIONS) - t_c))] + np.array(
        [0.0, 0.0, 2.0]
    )
    phi = hcw_stm(N, np.array([t_c - FROM_S])).reshape(6, 6)
    # the velocity at F that reaches ``target`` at t_c from the PRO's position at F
    start = _state()
    dv = np.linalg.solve(phi[:3, 3:], target - phi[:3, :3] @ start[:3] - phi[:3, 3:] @ start[3:])
    state = start + np.concatenate([np.zeros(3), dv])
    assert np.linalg.norm(own_c[:3] - target) > 20.0
    d = _detour(threat, state)
    assert d.miss_before_m < 3.0


def test_bad_bounds_are_refused() -> None:
    threat, _ = _crossing_threat(2.0)
    with pytest.raises(ValueError, match="clear_m"):
        _detour(threat, trigger_m=7.0, clear_m=6.0)
    with pytest.raises(ValueError, match="threat_lvlh_m"):
        _detour(threat[:-1])


def _load_gate():  # noqa: ANN202
    """``bench/fdir_gate.py`` as a module (its suite cases' planning overrides)."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("fdir_gate", root / "bench" / "fdir_gate.py")
    assert spec is not None and spec.loader is not None
    gate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gate)
    return gate


def _case_2316_doc(avoid: bool) -> dict:
    """Suite case 2316 (5 agents, assigned PROs, 0.5 m Gauss-Markov navigation error) with its
    orbit-actuator fault on agent 2 from 2,280 s, recovery on, detours on or off."""
    from swarm_fdir.scenario import apply_overrides
    from swarm_fdir.studies import suite
    from tests.e2e_util import GAUSS_MARKOV_NAV

    doc = suite.scenario_doc(suite.case(2316, "orbit_actuator", duration_orbits=1.0))
    doc = apply_overrides(doc, _load_gate().planning_overrides(doc, "assigned"))
    return apply_overrides(doc, {**GAUSS_MARKOV_NAV, "recovery.avoid_collisions": avoid})


def _suite_case_2316(tmp_path, avoid: bool) -> tuple[list[dict], dict]:  # noqa: ANN001
    """:func:`_case_2316_doc` run in-process: ``(events, summary)``."""
    from pathlib import Path

    import swarm_fdir
    from swarm_fdir.scenario import parse_scenario

    s = parse_scenario(_case_2316_doc(avoid), base_dir=Path("."))
    res = swarm_fdir.run(s, out=tmp_path, in_process=True, no_viz=True, force=True)
    return res.events, res.summary


@pytest.mark.slow
@pytest.mark.gate
def test_a_detour_is_the_same_as_processes(tmp_path) -> None:  # noqa: ANN001
    """Case 2316 with its detour as separate processes over Zenoh and in-process: the same
    events (the detour, its execution once, its adoption, the check after it) and summary."""
    from swarm_fdir.app.outputs import comparable
    from swarm_fdir.studies.campaign import to_toml
    from tests.e2e_util import run_both_ways

    scn = tmp_path / "case2316.toml"
    scn.write_text(to_toml(_case_2316_doc(True)))
    (ev_a, s_a), (ev_b, s_b) = run_both_ways(scn, tmp_path)
    assert [e["agent"] for e in ev_a if e["kind"] == "collision_avoidance_adopted"] == [4]
    assert ev_a == ev_b and comparable(s_a) == comparable(s_b)


@pytest.mark.gate  # two whole suite-case runs in-process: the FDIR gate
def test_a_neighbour_in_the_passivated_agents_way_is_detoured_and_trimmed(tmp_path) -> None:  # noqa: ANN001
    """Case 2316: agent 2's faulty thrusters kick it into the keep-out before its alarm
    (2,365 s; the detection's delay, not recovery's), and its coast then crosses healthy agent
    4's path. Without detours the pair's separation is violated at 2,490 s, after the alarm;
    with them agent 4 is sent a detour at the alarm, executes it, comes back, is trimmed by the
    check after it, raises no alarm, and no violation starts after the alarm."""
    events, summary = _suite_case_2316(tmp_path / "off", avoid=False)
    mission = summary["mission"]
    assert mission["safe_set_violations_after_alarm"] >= 1
    assert any(e["kind"] == "safe_set_violation" and e["agents"] == [2, 4] for e in events), (
        "the case no longer shows the conflict this test is about"
    )
    assert not [e for e in events if e["kind"].startswith("collision_avoidance")]

    events, summary = _suite_case_2316(tmp_path / "on", avoid=True)
    mission = summary["mission"]
    (issued,) = [e for e in events if e["kind"] == "collision_avoidance"]
    assert (issued["agent"], issued["threat"]) == (4, 2)
    assert issued["miss_before_m"] < issued["trigger_m"] <= issued["clear_m"]
    assert issued["miss_after_m"] - issued["miss_before_m"] > issued["drift_m"] > 0.0
    executed = [
        e
        for e in events
        if e["kind"] == "command_executed" and e["command_id"] == issued["command_id"]
    ]
    assert [e["agent"] for e in executed] == [4]  # executed once
    (adopted,) = [e for e in events if e["kind"] == "collision_avoidance_adopted"]
    assert adopted["agent"] == 4 and adopted["version"] == issued["version"]
    trims = [e for e in events if e["kind"] == "station_keeping" and e["agent"] == 4]
    assert trims and trims[0]["t_s"] > max(issued["burn_ticks"]) * summary_dt(summary)
    assert mission["safe_set_violations_after_alarm"] == 0
    assert mission["safe_set_violations"] == 1  # the keep-out entry before the alarm
    agent4 = summary["agents"][4]
    assert agent4["alarms"] == [] and agent4["status"] == "nominal"
    block = summary["recovery"]["avoidance"]
    assert block["adopted"][4] == 1 and block["trims"][4] == 1 and block["declined"] == 0


def summary_dt(summary: dict) -> float:
    """The run's tick [s], from its resolved scenario."""
    return float(summary["scenario_resolved"]["time"]["dt_s"])


def test_detours_are_lines_of_the_viewers_decisions_log() -> None:
    """The three collision-avoidance events are in the FDIR decisions log (``ground.viz``),
    and a quarantine retracted from an earlier onset says so there too."""
    from swarm_fdir.ground.viz import RECOVERY_KINDS, recovery_line

    issued = {
        "t_ns": 2_402_500_000_000,
        "kind": "collision_avoidance",
        "agent": 4,
        "threat": 2,
        "miss_before_m": 5.42,
        "miss_after_m": 9.17,
        "trigger_m": 7.92,
        "t_closest_s": 2508.2,
        "delta_v_mps": 0.229,
        "from_tick": 973,
        "version": 1,
    }
    declined = {**issued, "kind": "collision_avoidance_declined", "gain_m": 3.0, "drift_m": 11.7}
    adopted = {**issued, "kind": "collision_avoidance_adopted"}
    for ev in (issued, declined, adopted):
        assert ev["kind"] in RECOVERY_KINDS
    assert recovery_line(issued) == (
        "agent-4 DETOUR around agent-2: closest 5.4 m -> 9.2 m (bound 7.9 m) at 2508 s, "
        "229.0 mm/s from tick 973 | 2402 s"
    )
    assert "NOT FLOWN" in recovery_line(declined) and "11.7 m drift" in recovery_line(declined)
    assert recovery_line(adopted) == "agent-4 DETOUR ADOPTED: plan 1 | 2402 s"
    quarantine = {
        "t_ns": 2_895_000_000_000,
        "kind": "recovery_action",
        "agent": 5,
        "type": "spurious_report",
        "policy": "quarantine",
        "action": "apply",
        "weight": 0.35,
        "evidence_t_s": 2880.0,
        "since_t_s": 2280.0,
    }
    assert "| retracted from 2280 s" in recovery_line(quarantine)
    assert "retracted" not in recovery_line({**quarantine, "since_t_s": 2880.0})


def test_detours_are_in_the_report_and_a_campaign_sweeps_the_switch(tmp_path) -> None:  # noqa: ANN001
    """The run report's facts count the detours; ``recovery.avoid_collisions`` is a campaign
    axis (paired runs on and off, common seeds)."""
    from swarm_fdir.studies.campaign import load_campaign
    from swarm_fdir.studies.run_report import avoidance_fact

    avoidance = {"detours": [0, 1], "adopted": [0, 1], "declined": 2, "delta_v_total_mps": 0.229}
    assert avoidance_fact({"recovery": {"avoidance": avoidance}}).startswith("1 / 2 (")
    assert avoidance_fact({}) is None
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    camp = tmp_path / "detours.toml"
    camp.write_text(
        f'name = "detours"\nbase = "{root / "scenarios" / "short.toml"}"\nseed = 1\nseeds = 1\n'
        'seeding = "common"\n\n[axes]\n"recovery.avoid_collisions" = [true, false]\n'
    )
    c = load_campaign(camp)
    assert sorted(r.scenario["recovery"]["avoid_collisions"] for r in c.runs) == [False, True]
