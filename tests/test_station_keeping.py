"""Station keeping against the J2 drift (issue 33, part 3; docs/planning.md "Station keeping"):
the pure decision on analytic HCW cases, the restarted flight, and end-to-end runs on the short
scenario (J2 truth) with and without it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.inspection.flight import AgentFlight
from swarm_fdir.inspection.orbits import Pro, hcw_stm, mean_motion_rad_s, pro_state_lvlh
from swarm_fdir.planning.safe_set import SafeSet
from swarm_fdir.planning.station_keeping import (
    StationKeepingOptions,
    default_tolerance_m,
    fit_state_lvlh,
    predicted_deviation_m,
    station_keeping_correction,
)
from swarm_fdir.planning.transfer import propagate_with_impulses
from swarm_fdir.scenario import ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
N_RAD_S = mean_motion_rad_s(500e3)
PERIOD_S = 2 * np.pi / N_RAD_S
PRO = Pro(rho_x_m=40.0, rho_y_m=-5.0, rho_z_m=30.0, alpha_rad=0.3, beta_rad=1.9)
SAFE = SafeSet(keep_out_radius_m=12.0, min_separation_m=10.0, max_range_m=250.0)
OPTS = StationKeepingOptions(
    tolerance_m=1.0, lookahead_s=900.0, tof_s=0.1 * PERIOD_S, n_impulses=3, safe=SAFE
)


# ---------------------------------------------------------------------------- the decision
def test_an_agent_exactly_on_its_pro_needs_nothing() -> None:
    for t in (0.0, 1234.0, 0.7 * PERIOD_S):
        state = pro_state_lvlh(PRO, N_RAD_S, t)
        assert (
            station_keeping_correction(state, t, PRO, N_RAD_S, from_s=t + 30.0, options=OPTS)
            is None
        )
        ahead = t + np.linspace(0.0, 2 * PERIOD_S, 50)
        assert predicted_deviation_m(state, t, PRO, N_RAD_S, ahead).max() < 1e-9


def test_the_default_tolerance_is_half_the_plans_margin() -> None:
    assert default_tolerance_m(2.0) == 1.0
    s = load_scenario(ROOT / "scenarios" / "short.toml")
    assert s.planning.station_keeping_s == 0.0  # off by default
    assert s.planning.tolerance_m == 0.5 * s.planning.margin_m


@pytest.mark.parametrize(
    "offset",
    [
        (2.0, 0.0, 0.0, 0.0, 0.0, 0.0),  # radial: an along-track drift follows
        (0.0, 3.0, 0.0, 0.0, 0.0, 0.0),  # along-track offset
        (0.0, 0.0, -2.5, 0.0, 0.0, 0.0),  # cross-track
        (0.0, 0.0, 0.0, 0.0, 1.5e-3, 0.0),  # along-track velocity: a secular drift
        (0.5, -0.8, 0.4, 4e-4, -3e-4, 2e-4),
    ],
)
def test_an_offset_beyond_the_tolerance_is_corrected_onto_the_same_pro(offset) -> None:
    t = 500.0
    state = pro_state_lvlh(PRO, N_RAD_S, t) + np.array(offset)
    from_s = t + 30.0
    corr = station_keeping_correction(state, t, PRO, N_RAD_S, from_s=from_s, options=OPTS)
    assert corr is not None and corr.deviation_m > OPTS.tolerance_m
    # the HCW propagation of the correction lands on the PRO's state at arrival (phase-matched)
    t_f = from_s + OPTS.tof_s
    start = hcw_stm(N_RAD_S, from_s - t) @ state
    np.testing.assert_allclose(corr.start_lvlh, start, atol=1e-12)
    end = propagate_with_impulses(
        start, N_RAD_S, from_s, corr.impulse_times_s, corr.dv_lvlh_mps, np.array([t_f])
    )[0]
    on = pro_state_lvlh(PRO, N_RAD_S, t_f)
    assert np.linalg.norm(end[:3] - on[:3]) < 1e-3  # metres
    assert np.linalg.norm(end[3:] - on[3:]) < 1e-6  # m/s
    # and stays on it afterwards: the deviation over the next orbit is nil
    later = t_f + np.linspace(0.0, PERIOD_S, 40)
    assert predicted_deviation_m(end, t_f, PRO, N_RAD_S, later).max() < 1e-2
    # never more than the two-impulse closed form between the same states
    assert corr.delta_v_mps <= corr.two_impulse_mps * (1 + 1e-6) + 1e-9
    assert corr.delta_v_mps == pytest.approx(float(np.linalg.norm(corr.dv_lvlh_mps, axis=1).sum()))


def test_an_offset_within_the_tolerance_needs_nothing() -> None:
    t = 200.0
    state = pro_state_lvlh(PRO, N_RAD_S, t) + np.array([0.0, 0.3, 0.2, 0.0, 0.0, 0.0])
    assert station_keeping_correction(state, t, PRO, N_RAD_S, from_s=t + 30, options=OPTS) is None


def test_a_drift_that_leaves_the_tolerance_later_in_the_interval_is_corrected_now() -> None:
    """An along-track velocity error of 1 mm/s: 0.1 m off now, 3.4 m within 1,800 s (HCW),
    but under 0.2 m within the next minute."""
    t = 0.0
    state = pro_state_lvlh(PRO, N_RAD_S, t) + np.array([0.0, 0.1, 0.0, 0.0, 1e-3, 0.0])
    assert predicted_deviation_m(state, t, PRO, N_RAD_S, np.array([t]))[0] < OPTS.tolerance_m
    long = dataclasses.replace(OPTS, lookahead_s=1800.0)
    corr = station_keeping_correction(state, t, PRO, N_RAD_S, from_s=30.0, options=long)
    assert corr is not None and corr.deviation_m > 3.0
    short = dataclasses.replace(OPTS, lookahead_s=60.0)  # not within the next minute: wait
    assert station_keeping_correction(state, t, PRO, N_RAD_S, from_s=30.0, options=short) is None


def test_the_correction_keeps_clear_of_another_agent() -> None:
    """A neighbour parked on the straight path of the correction: the transfer goes round it."""
    t = 0.0
    from_s = 30.0
    opts = dataclasses.replace(OPTS, n_impulses=5)
    state = pro_state_lvlh(PRO, N_RAD_S, t) + np.array([0.0, 6.0, 0.0, 0.0, 0.0, 0.0])
    free = station_keeping_correction(state, t, PRO, N_RAD_S, from_s=from_s, options=opts)
    assert free is not None
    path = from_s + np.linspace(0.0, opts.tof_s, opts.path_samples)
    start = hcw_stm(N_RAD_S, from_s - t) @ state
    traj = propagate_with_impulses(
        start, N_RAD_S, from_s, free.impulse_times_s, free.dv_lvlh_mps, path
    )
    mid = traj[len(path) // 2, :3]
    other = np.broadcast_to(mid, (len(path), 3))[None]  # at rest at the free path's midpoint
    corr = station_keeping_correction(
        state,
        t,
        PRO,
        N_RAD_S,
        from_s=from_s,
        options=opts,
        obstacles_lvlh_m=other,
        obstacle_times_s=path,
    )
    assert corr is not None
    fine = from_s + np.linspace(0.0, opts.tof_s, 301)
    flown = propagate_with_impulses(
        start, N_RAD_S, from_s, corr.impulse_times_s, corr.dv_lvlh_mps, fine
    )
    assert np.linalg.norm(flown[:, :3] - mid, axis=1).min() >= SAFE.min_separation_m - 0.05


def test_the_state_fit_averages_the_navigation_noise() -> None:
    """Ten reports 30 s apart (the short scenario's cadence), noise as the sim's: over 200
    draws the fitted state at the newest report is at least twice as accurate (RMS) as that
    report alone, in position and in velocity; one report is its own state coasted."""
    rng = np.random.default_rng(5)
    truth = pro_state_lvlh(PRO, N_RAD_S, 0.0) + np.array([0.3, -0.2, 0.1, 1e-4, -2e-4, 5e-5])
    t = np.arange(0.0, 300.0, 30.0)
    states = np.stack([hcw_stm(N_RAD_S, ti) @ truth for ti in t])
    sigma, sigma_v = 0.2, 0.2 * N_RAD_S
    err = []
    for _ in range(200):
        pos = states[:, :3] + rng.normal(scale=sigma, size=(len(t), 3))
        vel = states[:, 3:] + rng.normal(scale=sigma_v, size=(len(t), 3))
        fit = fit_state_lvlh(t, pos, vel, 270.0, N_RAD_S, pos_sigma_m=sigma, vel_sigma_mps=sigma_v)
        err.append(fit - states[-1])
    rms = np.sqrt(np.mean(np.square(err), axis=0))
    assert (rms[:3] < 0.5 * sigma).all() and (rms[3:] < 0.5 * sigma_v).all()
    one = fit_state_lvlh(
        t[:1], states[:1, :3], states[:1, 3:], 10.0, N_RAD_S, pos_sigma_m=1, vel_sigma_mps=1
    )
    np.testing.assert_allclose(one, hcw_stm(N_RAD_S, 10.0) @ states[0], atol=1e-9)


def test_the_keeper_takes_a_deviation_only_where_the_navigation_resolves_it() -> None:
    """The ground's keeper fits an agent's deviation from its plan under the reports' error
    (``planning.navfit.significant_deviation``): an agent flying its PRO exactly, reported with
    a 0.5 m Gauss-Markov error, is where its plan says in at least 97 of 100 draws (the fit
    alone puts it off by the error's size, and a detour restarted the ground's flight from
    there); 5 m off its PRO, it is found off, within the error's size."""
    from types import SimpleNamespace

    from swarm_fdir.ground.station_keeping import StationKeeper
    from swarm_fdir.planning.navfit import NavNoise, report_covariance
    from swarm_fdir.planning.replan import flight_on_pros

    flight = flight_on_pros((PRO,), N_RAD_S)
    keeper = StationKeeper(
        flight=flight,
        pros=[PRO],
        versions=[0],
        next_version=[1],
        options=OPTS,
        every_ticks=0,
        lead_ticks=30,
        dt_s=1.0,
        report_interval_ticks=30,
        pos_sigma_m=0.2,
        vel_sigma_mps=0.2 * N_RAD_S,
        obstacles=lambda agents, t: None,
        gm_sigma_m=0.5,
        gm_tau_s=600.0,
    )
    t = np.arange(30.0, 301.0, 30.0)
    cov = report_covariance(t, NavNoise(white_m=0.2, gm_sigma_m=0.5), N_RAD_S)
    rng = np.random.default_rng(11)
    off = np.array([5.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # 5 m radially, coasting from 0 s

    def reports(truth_offset: np.ndarray) -> dict:
        e = rng.multivariate_normal(np.zeros(cov.shape[0]), cov).reshape(len(t), 6)
        out = {}
        for k, (tk, ek) in enumerate(zip(t, e, strict=True)):
            x = flight.state_lvlh(0, float(tk)) + hcw_stm(N_RAD_S, float(tk)) @ truth_offset + ek
            out[k] = SimpleNamespace(
                t_ns=int(tk * 1e9), nav_pos_lvlh_m=tuple(x[:3]), nav_vel_lvlh_mps=tuple(x[3:])
            )
        return out

    on_plan = 0
    for _ in range(100):
        state, t_fit, _n = keeper._fitted(0, 300, reports(np.zeros(6)), 400.0)
        on_plan += int(np.array_equal(state, flight.state_lvlh(0, t_fit)))
    assert on_plan >= 97
    state, t_fit, _n = keeper._fitted(0, 300, reports(off), 400.0)
    truth = flight.state_lvlh(0, t_fit) + hcw_stm(N_RAD_S, t_fit) @ off
    assert (
        np.linalg.norm(state[:3] - truth[:3])
        < 1.5
        < np.linalg.norm(truth[:3] - flight.state_lvlh(0, t_fit)[:3])
    )


def test_a_restarted_flight_keeps_its_past_and_follows_the_new_start() -> None:
    start = tuple(float(v) for v in pro_state_lvlh(PRO, N_RAD_S, 0.0))
    old = AgentFlight(
        start_lvlh=start, burn_times_s=(10.0, 900.0), burn_dv_lvlh_mps=((1e-3, 0, 0), (0, 1e-3, 0))
    )
    s_f = tuple(float(v) for v in old.state_lvlh(N_RAD_S, 500.0) + np.array([1.0, 0, 0, 0, 0, 0]))
    new = old.restarted(500.0, s_f, (500.0, 600.0), ((0.0, 2e-3, 0.0), (0.0, -2e-3, 0.0)))
    for t in (0.0, 10.0, 250.0, 499.0):  # the past: the old flight
        np.testing.assert_allclose(new.state_lvlh(N_RAD_S, t), old.state_lvlh(N_RAD_S, t))
    # at the restart: the new state with the impulse of that time; the old later impulse dropped
    np.testing.assert_allclose(
        new.state_lvlh(N_RAD_S, 500.0), np.array(s_f) + [0, 0, 0, 0, 2e-3, 0]
    )
    assert new.burn_times_s == (500.0, 600.0)
    later = hcw_stm(N_RAD_S, 400.0) @ (
        hcw_stm(N_RAD_S, 100.0) @ (np.array(s_f) + [0, 0, 0, 0, 2e-3, 0]) + [0, 0, 0, 0, -2e-3, 0]
    )
    np.testing.assert_allclose(new.state_lvlh(N_RAD_S, 1000.0), later, atol=1e-12)
    # a re-plan grafted on a restarted flight keeps the restart
    grafted = new.replanned(700.0, (800.0,), ((1e-3, 0.0, 0.0),))
    np.testing.assert_allclose(grafted.state_lvlh(N_RAD_S, 650.0), new.state_lvlh(N_RAD_S, 650.0))
    np.testing.assert_allclose(grafted.state_lvlh(N_RAD_S, 100.0), old.state_lvlh(N_RAD_S, 100.0))


def test_bad_keys_name_the_key(tmp_path) -> None:
    from tests.e2e_util import SHORT

    path = tmp_path / "bad.toml"
    path.write_text(SHORT.read_text() + "\n[planning]\nstation_keeping_s = 1.5\n")
    with pytest.raises(ScenarioError, match="station_keeping_s"):
        load_scenario(path)
    path.write_text(SHORT.read_text() + "\n[planning]\nstation_keeping_orbits = 0.5\n")
    with pytest.raises(ScenarioError, match="station_keeping_orbits"):
        load_scenario(path)


# ---------------------------------------------------------------------------- end to end
def _run(tmp_path, tag: str, *, duration_s: float, **planning):
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.app.outputs import build_summary, merge_events
    from swarm_fdir.wire import keys

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    s = dataclasses.replace(
        s,
        time=dataclasses.replace(s.time, duration_s=duration_s),
        planning=dataclasses.replace(s.planning, **planning),
    )
    cores: dict = {}
    devs: list[tuple[float, list[float]]] = []

    def sample(k: int, n: int) -> None:  # the truth's distance from each agent's PRO in force
        if k % 10:
            return
        sim, ground = cores[keys.SIM], cores[keys.GROUND]
        pros = (
            ground.keeper.pros
            if ground.keeper is not None
            else (ground.plan.pros if ground.plan is not None else ground.world.pros)
        )
        t = sim.truth.t_s
        truth = sim.truth.rel_states_lvlh()
        devs.append(
            (
                t,
                [
                    float(
                        np.linalg.norm(
                            truth[a, :3] - pro_state_lvlh(p, ground.world.n_rad_s, t)[:3]
                        )
                    )
                    for a, p in enumerate(pros)
                ],
            )
        )

    out = tmp_path / tag
    run = InProcessRun(s, prepare=cores.update)
    run.open_outputs(out, None)
    run.advance(progress=sample)
    run.finish()
    summary = build_summary(out, s, "test", wall_time_s=0.0, mode="in_process")
    t = np.array([d[0] for d in devs])
    return merge_events(out, s.agents.count), summary, t, np.array([d[1] for d in devs])


TOL_M = 0.3  # raised J2's effect on a short run: a tighter tolerance than the default 1 m
EXCESS_M = 0.1  # what HCW does not predict: J2 over the look-ahead, the fit's error


def test_station_keeping_holds_the_fixed_pros_against_j2_without_alarms(tmp_path) -> None:
    """short.toml (J2 truth) for 1500 s, tolerance 0.3 m: without station keeping the drift
    off the PROs grows past it; with it (checks every 150 s, 0.05-orbit corrections) it stays
    within the tolerance plus what the HCW prediction misses (J2 over the look-ahead, the state
    fit's error; the corrections' execution error is micrometres), every correction is adopted
    on its ack, no alarm, no safe-set violation, and the fuel is in the mission block."""
    ev_off, _, t, dev_off = _run(tmp_path, "off", duration_s=1500.0)
    ev_on, summary, t_on, dev_on = _run(
        tmp_path,
        "on",
        duration_s=1500.0,
        station_keeping_s=150.0,
        station_keeping_tolerance_m=TOL_M,
        station_keeping_orbits=0.05,
    )
    assert dev_off.max() > TOL_M + EXCESS_M
    assert dev_on.max() <= TOL_M + EXCESS_M
    issued = [e for e in ev_on if e["kind"] == "station_keeping"]
    adopted = [e for e in ev_on if e["kind"] == "station_keeping_adopted"]
    assert issued and len(adopted) == len(issued)
    assert all(e["delta_v_mps"] <= e["two_impulse_mps"] * (1 + 1e-6) + 1e-9 for e in issued)
    assert not [e for e in ev_on if e["kind"] == "alarm_raised"]
    assert not [e for e in ev_off if e["kind"] == "alarm_raised"]
    mission = summary["mission"]
    assert mission["safe_set_violations"] == 0
    sk = mission["station_keeping"]
    assert sk["delta_v_total_mps"] == pytest.approx(sum(sk["delta_v_mps"]))
    assert sk["delta_v_total_mps"] == pytest.approx(sum(e["delta_v_mps"] for e in adopted))
    assert 0 < sk["delta_v_total_mps"] < 0.05
    # every applied impulse is one the ground commanded (fuel accounted in the truth)
    assert mission["delta_v_total_mps"] <= sk["delta_v_total_mps"] * 1.05 + 1e-9


def test_station_keeping_in_an_informative_run_corrects_the_insertion(tmp_path) -> None:
    """Informative PROs from a deployment train (170 s insertions of about 0.5 m/s each, their
    1 % execution error leaves metres of drift): corrections bring every agent back within
    the tolerance of its planned PRO; no alarm, no safe-set violation."""
    events, summary, t, dev = _run(
        tmp_path,
        "inf",
        duration_s=1500.0,
        pros="informative",
        start="deployment",
        transfer_orbits=0.03,
        fuel_weight=3e-4,
        plan_start_s=60.0,
        station_keeping_s=300.0,
    )
    assert not [e for e in events if e["kind"] == "alarm_raised"]
    assert summary["mission"]["safe_set_violations"] == 0
    adopted = {e["agent"] for e in events if e["kind"] == "station_keeping_adopted"}
    assert adopted  # the insertions' execution error needed correcting
    tol = summary["mission"]["station_keeping"]["tolerance_m"]
    assert tol == 1.0  # the default: half of margin_m = 2 m
    assert dev[-1].max() <= tol + 0.2  # back on the PROs at the end


@pytest.mark.slow
def test_processes_equal_in_process_with_station_keeping(tmp_path) -> None:
    """One real multi-process run with corrections flown: the same events and summary. The
    tolerance (0.15 m) is tight so that the J2 drift of 700 s needs corrections; the navigation
    noise is made finer (0.02 m) so that a drift of that size is significant in the reports
    (``planning.navfit.significant_deviation``: at the shipped 0.2 m it is not, and nothing is
    corrected -- station keeping cannot hold a tolerance below the navigation error)."""
    from swarm_fdir.app.outputs import comparable
    from tests.e2e_util import SHORT, run_both_ways

    scn = tmp_path / "keep.toml"
    text = SHORT.read_text().replace("duration_s = 300.0", "duration_s = 700.0")
    text = text.replace("nav_noise_m = 0.2", "nav_noise_m = 0.02")
    scn.write_text(
        text + "\n[planning]\nstation_keeping_s = 120.0\nstation_keeping_tolerance_m = 0.15\n"
    )
    (ev_a, s_a), (ev_b, s_b) = run_both_ways(scn, tmp_path)
    assert sum(e["kind"] == "station_keeping_adopted" for e in ev_a) >= 1
    assert any(e["kind"] == "maneuver_applied" for e in ev_a)
    assert ev_a == ev_b and comparable(s_a) == comparable(s_b)


def test_station_keeping_events_are_lines_in_the_decisions_log() -> None:
    from swarm_fdir.ground.viz import RECOVERY_KINDS, recovery_line

    base = {"t_ns": 300 * 10**9, "agent": 2, "command_id": 7, "version": 3}
    issued = {
        **base,
        "kind": "station_keeping",
        "deviation_m": 1.25,
        "tolerance_m": 1.0,
        "delta_v_mps": 0.0021,
        "from_tick": 330,
    }
    line = recovery_line(issued)
    assert "STATION KEEPING: predicted 1.25 m off its PRO (tolerance 1.00 m), 2.10 mm/s" in line
    assert "STATION KEEPING ADOPTED: plan 3" in recovery_line(
        {**base, "kind": "station_keeping_adopted"}
    )
    assert "REFUSED: command 7" in recovery_line({**base, "kind": "station_keeping_refused"})
    assert {"station_keeping", "station_keeping_adopted"} <= set(RECOVERY_KINDS)
