"""Escape burns: a passivated agent's on-board keep-out guard (issue 34, the safe set with
recovery on; ``planning.escape``, ``agents.recovery``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm_fdir.inspection.orbits import hcw_stm, orbital_period_s
from swarm_fdir.planning.escape import (
    Declined,
    Escape,
    KeepOutGuard,
    coast_fit,
    coast_lvlh_m,
    escape_burn,
    predicted_sigma3_m,
)
from swarm_fdir.planning.navfit import NavNoise
from tests.e2e_util import ROOT

N = 2.0 * np.pi / 5600.0
STEP = 5.0
HEADING_IN = np.array([20.0, 5.0, 0.0, -0.15, 0.0, 0.0])  # 20.6 m out, closing at 0.15 m/s


def _fired(state: np.ndarray, dv: np.ndarray, fire_s: float, t_s: np.ndarray) -> np.ndarray:
    """(T, 3) exact HCW positions of ``state`` (at 0) with ``dv`` added at ``fire_s``."""
    at_fire = hcw_stm(N, fire_s) @ state
    at_fire[3:] += dv
    return np.where(
        (t_s >= fire_s)[:, None],
        coast_lvlh_m(at_fire, fire_s, N, t_s),
        coast_lvlh_m(state, 0.0, N, t_s),
    )


def test_an_escape_keeps_the_keep_out_whenever_it_fires_in_its_window() -> None:
    t = np.arange(0.0, 40.0 + 5600.0, 1.0)
    assert np.linalg.norm(coast_lvlh_m(HEADING_IN, 0.0, N, t), axis=1).min() < 8.0  # it enters
    esc = escape_burn(
        HEADING_IN, 0.0, N, fire_s=15.0, last_s=25.0, horizon_s=5600.0, step_s=STEP, clear_m=15.0
    )
    assert isinstance(esc, Escape)
    for fire in (15.0, 20.0, 25.0):  # sampled at 1 s, finer than the program's 5 s
        path = _fired(HEADING_IN, esc.dv_lvlh_mps, fire, t[t <= fire + 5600.0])
        assert np.linalg.norm(path, axis=1).min() >= 15.0 - 0.05
    assert esc.before.distance_m < 8.0 and esc.after_m >= 15.0 - 1e-6


def test_an_escape_is_the_smallest_along_its_direction() -> None:
    """Scaled down by 10 %, the burn no longer keeps the bound: the program found the edge."""
    esc = escape_burn(
        HEADING_IN, 0.0, N, fire_s=15.0, last_s=15.0, horizon_s=5600.0, step_s=STEP, clear_m=15.0
    )
    assert esc is not None
    t = np.arange(15.0, 15.0 + 5600.0, STEP)
    short = _fired(HEADING_IN, 0.9 * esc.dv_lvlh_mps, 15.0, t)
    assert np.linalg.norm(short, axis=1).min() < 15.0
    assert 0.01 < np.linalg.norm(esc.dv_lvlh_mps) < 0.5


def test_no_escape_once_the_coast_is_inside_before_a_burn_can_fire() -> None:
    late = escape_burn(
        HEADING_IN, 0.0, N, fire_s=60.0, last_s=60.0, horizon_s=5600.0, step_s=STEP, clear_m=15.0
    )
    assert late is None


def test_an_escape_keeps_clear_of_a_neighbour_in_its_way() -> None:
    """A neighbour parked where the keep-out-only escape would pass: the escape goes around
    it, and both bounds hold."""
    alone = escape_burn(
        HEADING_IN, 0.0, N, fire_s=15.0, last_s=15.0, horizon_s=5600.0, step_s=STEP, clear_m=15.0
    )
    assert alone is not None
    t = np.arange(15.0, 15.0 + 5600.0, STEP)
    spot = _fired(HEADING_IN, alone.dv_lvlh_mps, 15.0, t)[40]  # 200 s after the burn
    others = np.repeat(spot[None, None], len(t), axis=1)  # (1, T, 3): it stays there
    esc = escape_burn(
        HEADING_IN,
        0.0,
        N,
        fire_s=15.0,
        last_s=15.0,
        horizon_s=5600.0,
        step_s=STEP,
        clear_m=15.0,
        others_lvlh_m=others,
        others_t_s=t,
        separation_m=5.0,
    )
    assert esc is not None and esc.separation_kept
    path = _fired(HEADING_IN, esc.dv_lvlh_mps, 15.0, t)
    assert np.linalg.norm(path - spot, axis=1).min() >= 5.0 - 1e-3
    assert np.linalg.norm(path, axis=1).min() >= 15.0 - 1e-3


def _gm_reports(state: np.ndarray, times: np.ndarray, noise: NavNoise, seed: int) -> list:
    """Navigation states of a coast: white + first-order Gauss-Markov position error."""
    rng = np.random.default_rng(seed)
    gm = rng.normal(scale=noise.gm_sigma_m, size=3)
    out, prev = [], times[0]
    for t in times:
        a = np.exp(-(t - prev) / noise.gm_tau_s)
        gm = a * gm + np.sqrt(1 - a * a) * rng.normal(scale=noise.gm_sigma_m, size=3)
        prev = t
        x = hcw_stm(N, t) @ state
        x[:3] += gm + rng.normal(scale=noise.white_m, size=3)
        x[3:] += rng.normal(scale=noise.white_m * N, size=3)
        out.append((x, float(t)))
    return out


def test_the_coast_fits_predicted_error_is_honest_and_grows_along_track() -> None:
    """Ten states of a coast under 0.5 m Gauss-Markov error: the fitted coast's error stays
    inside its predicted 3-sigma bound (``predicted_sigma3_m``) in >= 95 of 100 draws, 1,000 s
    and a period ahead; the bound is a few metres at 1,000 s and tens of metres a period ahead
    (why the guard looks only as far as it can trust)."""
    noise = NavNoise(white_m=0.2, gm_sigma_m=0.5, gm_tau_s=600.0)
    state = np.array([30.0, -10.0, 5.0, 0.01, -0.06, 0.002])
    times = np.arange(10) * 5.0
    ahead = np.array([1000.0, orbital_period_s(N)])
    truth = coast_lvlh_m(state, 0.0, N, 45.0 + ahead)
    hits = np.zeros(2)
    for seed in range(100):
        fit, cov = coast_fit(_gm_reports(state, times, noise, seed), 45.0, noise, N)
        bound = predicted_sigma3_m(cov, N, ahead)
        err = np.linalg.norm(coast_lvlh_m(fit, 45.0, N, 45.0 + ahead) - truth, axis=1)
        hits += err < bound
    assert (hits >= 95).all()
    assert 2.0 < bound[0] < 6.0 and bound[1] > 20.0


def _guard(**kw) -> KeepOutGuard:
    base = dict(
        n_rad_s=N,
        dt_s=STEP,
        keep_out_m=12.0,
        margin_m=1.5,
        separation_m=10.0,
        noise=NavNoise(white_m=0.2),
        burn_lead_ticks=1,
    )
    return KeepOutGuard(**{**base, **kw})


def _coast_states(state: np.ndarray, ticks: range) -> list[tuple[np.ndarray, int]]:
    return [(hcw_stm(N, k * STEP) @ state, k) for k in ticks]


def test_the_guard_escapes_a_coast_into_the_keep_out_once_and_then_watches_the_new_one() -> None:
    guard = _guard()
    assert guard.observe(HEADING_IN, 0) is None  # not passivated: nothing to guard
    guard.restart(0)
    decision = guard.observe(HEADING_IN, 0)
    assert isinstance(decision, Escape)
    assert decision.fire_s == STEP  # the next tick's step fires it
    assert guard.since_tick == 2 and guard.states == []  # the coast after the burn
    after = hcw_stm(N, STEP) @ HEADING_IN
    after[3:] += decision.dv_lvlh_mps
    for k in range(2, 12):  # the escaped coast: clear, no second burn
        assert guard.observe(hcw_stm(N, (k - 1) * STEP) @ after, k) is None


def test_the_guard_leaves_a_coast_its_own_plan_flies_as_close() -> None:
    """A plan that puts the agent that near (a user's PRO table) is not escaped from; the same
    coast against a plan that keeps it far is."""
    near = _guard(own_plan=lambda t: coast_lvlh_m(HEADING_IN, 0.0, N, t))
    near.restart(0)
    assert all(near.observe(x, k) is None for x, k in _coast_states(HEADING_IN, range(3)))
    far = _guard(own_plan=lambda t: np.tile([60.0, 0.0, 0.0], (len(t), 1)))
    far.restart(0)
    assert isinstance(far.observe(HEADING_IN, 0), Escape)


def test_the_guard_records_an_approach_it_cannot_escape_once() -> None:
    guard = _guard()
    inside = np.array([14.0, 0.0, 0.0, -0.5, 0.0, 0.0])  # near the trigger, closing fast
    guard.restart(0)
    first = guard.observe(inside, 0)
    assert isinstance(first, Declined) and "when a burn can fire" in first.why
    assert guard.observe(hcw_stm(N, STEP) @ inside, 1) is None  # once per approach


def test_a_kick_before_the_passivation_executes_is_escaped_on_board(tmp_path) -> None:
    """The faulty thrusters' last kick lands after the passivation's check and before its
    execution (suite case 21139): it sends the agent through the target's keep-out. With the
    guard the passivated agent fires one escape burn on its own, the truth stays out; without
    it (the same run, the guard removed), the truth goes in."""
    closest_on, events_on, summary_on = _kicked_run(tmp_path / "on", guard=True)
    closest_off, events_off, summary_off = _kicked_run(tmp_path / "off", guard=False)
    keep_out = 12.071096096080154  # the short scenario's safe set (the target's mesh + margin)
    assert closest_off < keep_out - 3.0  # the kick's coast goes well inside
    assert closest_on > keep_out
    escapes = [e for e in events_on if e["kind"] == "escape_burn"]
    assert len(escapes) == 1 and escapes[0]["agent"] == 2
    fired = [
        e
        for e in events_on
        if e["kind"] == "maneuver_applied" and e["agent"] == 2 and e["t_s"] > 90.0
    ]
    assert [round(e["t_s"] / 1.0) for e in fired] == [escapes[0]["fire_tick"]]  # dt = 1 s
    assert not any(e["kind"] == "escape_burn" for e in events_off)
    # summary.json's recovery block carries the burn (the agent's own row), the report a row
    from swarm_fdir.studies.run_report import recovery_table

    (row,) = summary_on["recovery"]["escapes"]
    assert row == {k: v for k, v in escapes[0].items() if k not in ("node", "t_s")}
    assert "escape_burn" not in str(summary_off["recovery"].get("escapes", ""))
    table = recovery_table(summary_on)
    assert "escape burn (on board)" in table and f"at tick {row['fire_tick']}" in table


def _kicked_run(out, guard: bool) -> tuple[float, list[dict], dict]:
    """The short scenario with recovery on, a forced orbit alarm on agent 2 at 90 s and a kick
    at the tick after it towards the target: (agent 2's closest true distance to the target,
    merged events, summary)."""
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.app.outputs import build_summary, merge_events
    from swarm_fdir.scenario import load_scenario
    from swarm_fdir.scenario.model import RecoveryConfig
    from swarm_fdir.scenario.views import safe_set
    from swarm_fdir.wire import keys
    from tests.hooks import forced_false_alarm, kick_before_passivation

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    s = dataclasses.replace(s, recovery=RecoveryConfig(enabled=True))
    alarm = forced_false_alarm(2, 90.0, float("inf"))
    kick = kick_before_passivation(2, 90.0, 60.0)
    closest = [np.inf]

    def prepare(cores: dict) -> None:
        alarm(cores)
        kick(cores)
        if not guard:
            cores[keys.agent_node(2)].guard = None
        sim = cores[keys.SIM]
        assert safe_set(s, sim.world).keep_out_radius_m == pytest.approx(12.071096096080154)
        real = sim._inject

        def inject(t_s: float, t_ns: int) -> None:
            real(t_s, t_ns)
            closest[0] = min(closest[0], float(np.linalg.norm(sim.truth.rel_states_lvlh()[2, :3])))

        sim._inject = inject

    run = InProcessRun(s, prepare=prepare)
    run.open_outputs(out, None)
    run.advance()
    run.finish()
    assert kick.state["kicked"] is not None  # type: ignore[attr-defined]
    summary = build_summary(out, s, "test", wall_time_s=0.0, mode="in_process")
    return closest[0], merge_events(out, s.agents.count), summary


def test_the_guards_decisions_are_lines_in_the_decisions_log() -> None:
    from swarm_fdir.agents.viz import ESCAPE_LINES

    burn = {
        "kind": "escape_burn",
        "agent": 4,
        "approach_m": 0.34,
        "t_approach_s": 3520.0,
        "trigger_m": 13.4,
        "after_m": 20.6,
        "delta_v_mps": 0.132,
        "fire_tick": 674,
        "separation_kept": False,
    }
    line = ESCAPE_LINES["escape_burn"](burn)
    assert line.startswith("agent-4 ESCAPE BURN (on board, passivated): coast 0.3 m")
    assert "-> 20.6 m, 132.0 mm/s at tick 674 | keep-out only" in line
    declined = {
        "kind": "escape_declined",
        "agent": 6,
        "approach_m": 0.5,
        "t_approach_s": 3330.0,
        "trigger_m": 7.7,
        "why": "the coast is 6.1 m from the target when a burn can fire",
    }
    assert ESCAPE_LINES["escape_declined"](declined).endswith("when a burn can fire")


def _case_2402_doc() -> dict:
    """Suite case 2402 (8 agents, assigned PROs, 0.5 m Gauss-Markov navigation error, a 6.8 m
    keep-out) with its orbit-actuator fault on agent 6, recovery on (the default)."""
    from swarm_fdir.scenario import apply_overrides
    from swarm_fdir.studies import suite
    from tests.e2e_util import GAUSS_MARKOV_NAV
    from tests.test_avoidance import _load_gate

    doc = suite.scenario_doc(suite.case(2402, "orbit_actuator", duration_orbits=1.0))
    doc = apply_overrides(doc, _load_gate().planning_overrides(doc, "assigned"))
    return apply_overrides(doc, GAUSS_MARKOV_NAV)


@pytest.mark.slow
@pytest.mark.gate
def test_an_escape_is_the_same_as_processes(tmp_path) -> None:
    """Case 2402 as separate processes over Zenoh and in-process: agent 6, passivated at its
    alarm though its coast heads into the keep-out (the keep-out defers no passivation), fires
    one escape burn on board; the same events and summary both ways, and no violation after
    the alarm."""
    from swarm_fdir.app.outputs import comparable
    from swarm_fdir.studies.campaign import to_toml
    from tests.e2e_util import run_both_ways

    scn = tmp_path / "case2402.toml"
    scn.write_text(to_toml(_case_2402_doc()))
    (ev_a, s_a), (ev_b, s_b) = run_both_ways(scn, tmp_path)
    escapes = [e for e in ev_a if e["kind"] == "escape_burn"]
    assert [e["agent"] for e in escapes] == [6]
    fired = [e for e in ev_a if e["kind"] == "maneuver_applied" and e["agent"] == 6]
    assert [round(e["t_s"] / 5.0) for e in fired] == [escapes[0]["fire_tick"]]  # dt = 5 s
    assert s_a["mission"]["safe_set_violations_after_alarm"] == 0
    assert ev_a == ev_b and comparable(s_a) == comparable(s_b)


def test_a_passivation_sent_into_the_keep_out_says_so_in_the_decisions_log() -> None:
    from swarm_fdir.ground.viz import recovery_line

    check = {
        "t_ns": 3245 * 10**9,
        "agent": 6,
        "kind": "passivation_check",
        "action": "passivate",
        "violation": "",
        "other": -1,
        "t_worst_s": 0.0,
        "worst_m": 3.16,
        "limit_m": 6.82,
    }
    line = recovery_line(check)
    assert "PASSIVATION SENT: its coast comes 3.2 m from the target (keep-out 6.8 m)" in line
    assert "PASSIVATION SAFE" in recovery_line({**check, "worst_m": 21.6})
