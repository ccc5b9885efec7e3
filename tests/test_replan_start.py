"""Re-plans start from the reported state (issue 34; ``[recovery] replan_start``, docs/fdir.md
"Re-plans"): the start-state fit on an analytic HCW case (an impulse's execution error, a
passivated agent's coast) and, end to end on the short scenario, a re-plan after the insertion's
execution error lands the agent closer to its new PRO in the truth than one from the planned
state."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.inspection.flight import AgentFlight, Flight
from swarm_fdir.inspection.orbits import Pro, hcw_stm, pro_state_lvlh
from swarm_fdir.planning.navfit import NavNoise, report_covariance
from swarm_fdir.planning.replan import START_FIT_REPORTS, reported_start_lvlh
from swarm_fdir.scenario import RecoveryConfig, ScenarioError, load_scenario

ROOT = Path(__file__).resolve().parents[1]
N_RAD_S = 0.0011
PRO = Pro(rho_x_m=50.0, rho_y_m=0.0, rho_z_m=20.0, alpha_rad=0.3, beta_rad=1.0)
DV = (0.02, -0.01, 0.005)  # the planned impulse at 100 s [m/s]


def _planned_and_flown() -> tuple[Flight, Flight]:
    """A plan with one impulse at 100 s, and the truth that fired it 10 % long and 0.5 deg off
    (the execution error), both HCW."""
    start = tuple(float(v) for v in pro_state_lvlh(PRO, N_RAD_S, 0.0))
    flown_dv = (0.02 * 1.1, -0.01 * 1.1 + 0.0002, 0.005 * 1.1)
    plan = AgentFlight(start_lvlh=start, burn_times_s=(100.0,), burn_dv_lvlh_mps=(DV,))
    flown = AgentFlight(start_lvlh=start, burn_times_s=(100.0,), burn_dv_lvlh_mps=(flown_dv,))
    return Flight(n_rad_s=N_RAD_S, agents=(plan,)), Flight(n_rad_s=N_RAD_S, agents=(flown,))


def _reports(truth: Flight, times: np.ndarray, noise_m: float, seed: int = 3) -> list:
    """Navigation states of the truth at ``times``, white noise ``noise_m`` on the position and
    ``noise_m n`` on the velocity (the sim's navigation model)."""
    rng = np.random.default_rng(seed)
    scale = np.array([noise_m] * 3 + [noise_m * N_RAD_S] * 3)
    return [(truth.state_lvlh(0, float(t)) + rng.normal(size=6) * scale, float(t)) for t in times]


def test_the_start_from_reports_carries_the_execution_error_to_the_replan() -> None:
    """Without noise the fitted start is the true state at ``F`` (HCW: exact), where the planned
    state is metres off (the impulse's error, propagated); with the navigation noise, the fit
    over the reports since the impulse is within the noise, and better than one report."""
    plan, truth = _planned_and_flown()
    f_s = 450.0
    true_f = truth.state_lvlh(0, f_s)
    planned_error = np.linalg.norm(plan.state_lvlh(0, f_s)[:3] - true_f[:3])
    assert planned_error > 0.5  # 2-3 mm/s of execution error, 350 s on
    exact = reported_start_lvlh(plan, 0, _reports(truth, np.arange(30.0, 421.0, 30.0), 0.0), f_s)
    np.testing.assert_allclose(exact, true_f, atol=1e-9)
    # the reports before the impulse are not used (its execution error is not in them)
    errs = []
    for seed in range(20):
        reports = _reports(truth, np.arange(30.0, 421.0, 30.0), 0.2, seed)
        fit = reported_start_lvlh(plan, 0, reports, f_s)
        one = reported_start_lvlh(plan, 0, reports[-1:], f_s)
        errs.append((np.linalg.norm(fit[:3] - true_f[:3]), np.linalg.norm(one[:3] - true_f[:3])))
    fit_err, one_err = np.mean(errs, axis=0)
    assert fit_err < 0.2 < planned_error and fit_err < 0.7 * one_err


def _gm_reports(truth: Flight, times: np.ndarray, noise: NavNoise, seed: int) -> list:
    """Navigation states of the truth with the error of ``noise``: white on every row and the
    correlated Gauss-Markov position error (drawn from :func:`report_covariance` itself, which
    is the sim's stationary process sampled at the report times)."""
    rng = np.random.default_rng(seed)
    cov = report_covariance(times, noise, N_RAD_S)
    err = rng.multivariate_normal(np.zeros(cov.shape[0]), cov).reshape(len(times), 6)
    return [(truth.state_lvlh(0, float(t)) + e, float(t)) for t, e in zip(times, err, strict=True)]


def test_a_deviation_within_the_navigation_error_is_not_corrected() -> None:
    """An agent flying its plan exactly (no execution error): with a 0.5 m Gauss-Markov error
    (600 s) the plain fit puts it ~0.5 m off its plan -- the error it would then fly a
    "correction" of -- while the significance test keeps the planned state in all but a few
    of 200 draws (``START_SIGNIFICANCE`` = 1e-3 per re-plan, so a handful at most). A real
    execution error of metres is still taken, and fitted within the error's size."""
    plan, _ = _planned_and_flown()
    noise = NavNoise(white_m=0.2, gm_sigma_m=0.5, gm_tau_s=600.0)
    times = np.arange(150.0, 421.0, 30.0)
    f_s = 450.0
    kept, plain = 0, []
    for seed in range(200):
        reports = _gm_reports(plan, times, noise, seed)
        start = reported_start_lvlh(plan, 0, reports, f_s, noise=noise)
        kept += int(np.array_equal(start, plan.state_lvlh(0, f_s)))
        plain.append(np.linalg.norm(reported_start_lvlh(plan, 0, reports, f_s)[:3] - start[:3]))
    assert kept >= 195 and float(np.median(plain)) > 0.3
    big = (0.03, -0.015 + 0.002, 0.0075)  # the impulse 50 % long and 4 deg off
    flown = Flight(
        n_rad_s=N_RAD_S,
        agents=(dataclasses.replace(plan.agents[0], burn_dv_lvlh_mps=(big,)),),
    )
    true_f = flown.state_lvlh(0, f_s)
    planned_error = float(np.linalg.norm(plan.state_lvlh(0, f_s)[:3] - true_f[:3]))
    errs = []
    for seed in range(20):
        start = reported_start_lvlh(
            plan, 0, _gm_reports(flown, times, noise, seed), f_s, noise=noise
        )
        errs.append(float(np.linalg.norm(start[:3] - true_f[:3])))
    assert planned_error > 2.0 and float(np.median(errs)) < 1.0 < planned_error


def test_a_coasting_agent_is_started_from_where_it_coasted() -> None:
    """A passivated agent fires nothing after it: its planned impulse at 100 s does not happen,
    so the start is its coast (``Phi(F - t) x``), not the plan's deviation."""
    plan, _ = _planned_and_flown()
    x0 = pro_state_lvlh(PRO, N_RAD_S, 0.0)
    coast = Flight(n_rad_s=N_RAD_S, agents=(AgentFlight(start_lvlh=tuple(x0)),))
    reports = _reports(coast, np.arange(30.0, 301.0, 30.0), 0.0)
    start = reported_start_lvlh(plan, 0, reports, 400.0, coasting_since_s=60.0)
    np.testing.assert_allclose(start, hcw_stm(N_RAD_S, 400.0) @ x0, atol=1e-9)
    assert len(reports) == START_FIT_REPORTS  # all of them since the passivation are used


def test_replan_start_key_is_parsed_and_checked(tmp_path) -> None:
    from swarm_fdir.scenario import load_scenario as load

    text = (ROOT / "scenarios" / "short.toml").read_text()
    good = tmp_path / "good.toml"
    good.write_text(text + '\n[recovery]\nenabled = true\nreplan = true\nreplan_start = "plan"\n')
    assert load(good).recovery.replan_start == "plan"
    assert RecoveryConfig().replan_start == "report"
    bad = tmp_path / "bad.toml"
    bad.write_text(text + '\n[recovery]\nreplan_start = "nav"\n')
    with pytest.raises(ScenarioError, match="replan_start"):
        load(bad)


def _landing(tmp_path, start: str) -> dict[int, float]:
    """Informative PROs with a 5 % execution error (insertion 60-230 s), a forced orbit-actuator
    alarm on healthy agent 2 at 240 s: the others are re-planned from 271 s. Per agent that
    took the re-plan: its distance in the truth to its new PRO at the end (480 s)."""
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.wire import keys
    from tests.hooks import forced_false_alarm

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    s = dataclasses.replace(
        s,
        recovery=RecoveryConfig(enabled=True, replan=True, replan_start=start),
        time=dataclasses.replace(s.time, duration_s=480.0),
        planning=dataclasses.replace(
            s.planning,
            pros="informative",
            objective="horizon",  # the objective this case was set up with
            transfer_orbits=0.03,
            fuel_weight=3e-4,
            plan_start_s=60.0,
            dv_magnitude_sigma=0.05,
            dv_direction_sigma_rad=0.05,
        ),
    )
    cores: dict = {}
    hook = forced_false_alarm(2, 240.0, math.inf)

    def prep(c) -> None:
        cores.update(c)
        hook(c)

    run = InProcessRun(s, prepare=prep)
    run.open_outputs(tmp_path / start, None)
    run.advance()
    run.finish()
    ground, sim = cores[keys.GROUND], cores[keys.SIM]
    truth = sim.truth.rel_states_lvlh()
    t_end = (ground.tick - 1) * s.time.dt_s
    m = ground.replanner
    return {
        a: float(
            np.linalg.norm(truth[a, :3] - pro_state_lvlh(m.pros[a], m.flight.n_rad_s, t_end)[:3])
        )
        for a in range(s.agents.count)
        if m.versions[a] > 0
    }


def test_a_replan_from_the_reports_lands_closer_to_its_pro_in_the_truth(tmp_path) -> None:
    """The agent the insertion left farthest off (the planned-state re-plan lands it 9.5 m from
    its new PRO) lands closer when planned from its reports (6.8 m: what is left is the re-plan's
    own 5 % execution error); the agents that stayed on their PROs stay within the navigation
    noise of them (< 0.5 m)."""
    plan = _landing(tmp_path, "plan")
    report = _landing(tmp_path, "report")
    assert set(plan) == set(report) and len(plan) >= 2
    worst = max(plan, key=plan.__getitem__)
    assert plan[worst] > 2.0
    assert report[worst] < 0.85 * plan[worst]
    assert sum(report.values()) < sum(plan.values())
    assert all(d < 0.5 for a, d in report.items() if plan[a] < 0.5)


def test_a_quarantine_replans_the_others_around_the_liar(tmp_path) -> None:
    """With ``[recovery] replan`` a quarantine (a x1.5 consistent liar on agent 1 from 100 s)
    re-plans the others around it: its camera no longer counts for the ground (it keeps flying
    its plan, an obstacle), and the round is judged by the no-worse rule -- sent, with its
    commands listed in the quarantine's action, or recorded as declined."""
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.app.outputs import build_summary, merge_events
    from swarm_fdir.scenario import FaultSpec

    liar = FaultSpec(
        agent=1,
        type="spurious_report",
        start_s=100.0,
        duration_s=math.inf,
        magnitude=1.5,
        mode="consistent",
    )
    s = load_scenario(ROOT / "scenarios" / "short.toml")
    s = dataclasses.replace(
        s,
        faults=(liar,),
        recovery=RecoveryConfig(enabled=True, replan=True),
        time=dataclasses.replace(s.time, duration_s=600.0),
        planning=dataclasses.replace(s.planning, transfer_orbits=0.03, fuel_weight=3e-4),
    )
    out = tmp_path / "liar"
    run = InProcessRun(s)
    run.open_outputs(out, None)
    run.advance()
    run.finish()
    events = merge_events(out, s.agents.count)
    summary = build_summary(out, s, "test", wall_time_s=0.0, mode="in_process")
    # applied, then re-weighed once two windows measure it (the re-plan goes with the apply)
    action, *later = [e for e in events if e["kind"] == "recovery_action"]
    assert (action["agent"], action["policy"], action["action"]) == (1, "quarantine", "apply")
    assert [a["action"] for a in later] in ([], ["reweigh"])
    (round_,) = [e for e in events if e["kind"] in ("replan", "replan_declined")]
    assert (round_["reason"], round_["agent"], round_["agents"]) == ("exclude", 1, [0, 2, 3, 4])
    new = (
        math.inf if round_["new_time_to_complete_s"] < 0 else round_["new_time_to_complete_s"],
        round_["new_h_final"],
    )
    keep = (
        math.inf if round_["keep_time_to_complete_s"] < 0 else round_["keep_time_to_complete_s"],
        round_["keep_h_final"],
    )
    assert (round_["kind"] == "replan") == (new <= keep)
    if round_["kind"] == "replan":
        assert set(round_["command_ids"]) <= set(action["command_ids"])
    assert summary["recovery"]["replan"]["excluded"] == [1]
    assert summary["mission"]["safe_set_violations"] == 0
