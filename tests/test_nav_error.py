"""The shadow aims from where the agent believes it is (``ground.nav_error``): a Kalman estimate
of the Gauss-Markov navigation error from the reports, and the shadow's pointing from
``plan + g_hat`` while it images from the plan."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.ground.nav_error import CLIP_SIGMAS, NavErrorFilter


def _gauss_markov(rng, n: int, dt_s: float, sigma: float, tau_s: float) -> np.ndarray:
    """(n, 3) a stationary first-order Gauss-Markov sequence sampled every ``dt_s``."""
    a = math.exp(-dt_s / tau_s)
    g = np.empty((n, 3))
    g[0] = sigma * rng.normal(size=3)
    for k in range(1, n):
        g[k] = a * g[k - 1] + sigma * math.sqrt(1 - a * a) * rng.normal(size=3)
    return g


def test_without_a_correlated_error_there_is_nothing_to_estimate() -> None:
    f = NavErrorFilter(2, 0.0, 600.0, 0.2)
    f.update(0, 30.0, np.array([1.0, -2.0, 0.5]), clean=True)
    assert not f.enabled and (f.estimate_m(0, 30.0) == 0.0).all()


def test_a_noise_free_offset_is_taken_as_is_and_decays_at_the_processes_rate() -> None:
    """With no white noise the gain is 1: the estimate is the observation; afterwards it decays
    as ``exp(-dt / tau)`` (the process's conditional mean)."""
    f = NavErrorFilter(1, 0.5, 600.0, 0.0)
    y = np.array([0.3, -0.4, 0.2])
    f.update(0, 30.0, y, clean=True)
    assert f.estimate_m(0, 30.0) == pytest.approx(y)
    assert f.estimate_m(0, 630.0) == pytest.approx(y * math.exp(-1.0))


def test_the_estimate_beats_both_the_raw_offset_and_the_plan() -> None:
    """On a simulated error (sigma_g 0.5 m, tau 600 s, white 0.2 m, a report every 30 s) the
    filter's error is smaller than the raw report's (white noise averaged) and than the
    plan's (0: the shadow before)."""
    rng = np.random.default_rng(7)
    n, dt, sg, sw = 4000, 30.0, 0.5, 0.2
    g = _gauss_markov(rng, n, dt, sg, 600.0)
    y = g + sw * rng.normal(size=(n, 3))
    f = NavErrorFilter(1, sg, 600.0, sw)
    est = np.empty((n, 3))
    for k in range(n):
        f.update(0, (k + 1) * dt, y[k], clean=True)
        est[k] = f.estimate_m(0, (k + 1) * dt)
    rms = lambda e: float(np.sqrt(np.mean(e[100:] ** 2)))  # noqa: E731
    assert rms(est - g) < 0.9 * rms(y - g)  # the raw offset's error is sigma_w
    assert rms(est - g) < 0.5 * rms(g)  # aiming from the plan: error sigma_g
    # a step ahead (the shadow's next window) it is still far better than the plan
    ahead = est[:-1] * math.exp(-dt / 600.0)
    assert rms(ahead - g[1:]) < 0.5 * rms(g)


def test_a_flagged_window_does_not_move_the_aim_and_a_fault_sized_offset_is_clipped() -> None:
    f = NavErrorFilter(1, 0.5, 600.0, 0.2)
    f.update(0, 30.0, np.array([0.4, 0.0, 0.0]), clean=True)
    before = f.estimate_m(0, 60.0).copy()
    f.update(0, 60.0, np.array([8.0, 8.0, 8.0]), clean=False)  # the position test flagged it
    assert f.estimate_m(0, 60.0) == pytest.approx(before)
    for k in range(3, 40):  # a persistent 8 m offset the position test passed (say)
        f.update(0, 30.0 * k, np.array([8.0, -8.0, 0.0]), clean=True)
    est = f.estimate_m(0, 30.0 * 39)
    assert np.abs(est).max() == pytest.approx(CLIP_SIGMAS * 0.5)


def _two_shadows(overrides: dict | None = None, ticks: int = 10) -> tuple:  # noqa: ANN202
    """``(scenario, world, shadow, shadow)``: two like shadows of ``short.toml`` (300 POIs, the
    0.5 m Gauss-Markov error), stepped ``ticks`` ticks."""
    from swarm_fdir.ground.shadow import ShadowSwarm
    from swarm_fdir.scenario import load_scenario
    from swarm_fdir.wire.worldcache import world_for

    s = load_scenario(
        "scenarios/short.toml",
        overrides={"target.n_pois": 300, "sensor.nav_gm_sigma_m": 0.5, **(overrides or {})},
    )
    world = world_for(s)
    pair = [ShadowSwarm(world, s, np.random.default_rng(0), samples=0) for _ in range(2)]
    for _ in range(ticks):
        for sh in pair:
            sh.step()
    return s, world, pair[0], pair[1]


def test_the_shadow_aims_from_the_estimated_navigation_position_and_images_from_the_plan() -> None:
    from swarm_fdir.inspection.pointing import boresight_towards

    s, world, plain, aimed = _two_shadows()
    offset = np.array([1.5, -1.0, 0.5])
    aimed.aim_from(0, offset)
    k = aimed.tick
    plain.step()
    aimed.step()
    plan = world.planned_positions_lvlh_m(k * s.time.dt_s)
    target = world.pois.pos_body_m[aimed.target_poi[0]]
    expected = boresight_towards((plan[0] + offset)[None], target[None])[0]
    assert aimed.command[0] == pytest.approx(expected)
    assert not np.allclose(aimed.command[0], plain.command[0])
    assert aimed.command[1:] == pytest.approx(plain.command[1:])  # the other agents: the plan
    # the offset decays towards the plan at the process's rate per tick
    assert aimed.aim_offset_m[0] == pytest.approx(offset * aimed.aim_decay)
    assert (aimed.aim_offset_m[1:] == 0.0).all()


@pytest.mark.slow
def test_a_healthy_agent_that_misses_its_target_by_its_navigation_error_raises_nothing() -> None:
    """Held-out fault-free suite case 2842 (3 agents, 5 s ticks, 30 s windows, sigma_g 0.5 m):
    agent 0 held POI 57 -- visible from its navigation position, occluded from where it flew --
    for over 130 s and gained a fifth of the prediction of a shadow that aimed from the plan
    (and switched away from the occluded target at once): ``unknown`` at 1,530 s. Aiming from
    the estimated navigation position, the shadow holds and misses the same target."""
    from tests.e2e_util import suite_detector

    s, det = suite_detector(2842, "none", Path(tempfile.mkdtemp()))
    assert s.sensor.nav_gm_sigma_m > 0 and not s.faults
    assert det.shadow.aiming
    assert [st.alarms for st in det.state] == [[]] * s.agents.count


def test_the_estimates_variance_is_walked_forward_by_the_model_between_reports() -> None:
    """``variance_m2``: the posterior right after an update, ``a^2 P + sigma_g^2 (1 - a^2)``
    afterwards, the stationary ``sigma_g^2`` long after (what the shadow's aim band spans)."""
    f = NavErrorFilter(1, 0.5, 600.0, 0.2)
    assert f.variance_m2(0, 0.0) == pytest.approx(0.25)  # no report yet: the prior
    f.update(0, 30.0, np.array([0.3, -0.4, 0.2]), clean=True)
    p = 0.25 * 0.04 / (0.25 + 0.04)
    assert f.variance_m2(0, 30.0) == pytest.approx(p)
    a = math.exp(-60.0 / 600.0)
    assert f.variance_m2(0, 90.0) == pytest.approx(a * a * p + 0.25 * (1 - a * a))
    assert f.variance_m2(0, 30.0 + 60 * 600.0) == pytest.approx(0.25)
    assert NavErrorFilter(1, 0.0, 600.0, 0.2).variance_m2(0, 10.0) == 0.0


def _aim_band_pair(overrides: dict) -> tuple:  # noqa: ANN202
    """Two shadows of ``short.toml`` (300 POIs) aimed from the same estimate after 10 ticks, one
    with a certain aim (variance 0), one uncertain (variance 4 m^2 per axis)."""
    s, _, sure, unsure = _two_shadows(overrides)
    offset = np.array([0.3, -0.2, 0.1])
    for i in range(s.agents.count):
        sure.aim_from(i, offset, 0.0)
        unsure.aim_from(i, offset, 4.0)
    return s, sure, unsure


def _step_both(first, second, ticks: int) -> tuple[int, int]:  # noqa: ANN001
    """Step two shadows ``ticks`` ticks: the window ``(k0, k1)`` of report ticks it spans."""
    k0 = first.tick
    for _ in range(ticks):
        first.step()
        second.step()
    return k0, first.tick - 1


def test_an_uncertain_aim_widens_the_band_and_leaves_the_prediction() -> None:
    """The aim band (``ShadowSwarm._aim_band_increments``): with an aim error of 2 m rms per axis
    against a 10 deg cone at tens of metres, the fan's boresights image less (and more) than the
    shadow's own camera, so the band widens on both sides; the point prediction is the same
    camera either way."""
    s, sure, unsure = _aim_band_pair({"sensor.nav_noise_m": 0.0})
    k0, k1 = _step_both(sure, unsure, 60)
    for i in range(s.agents.count):
        assert unsure.predicted(i, k0, k1) == sure.predicted(i, k0, k1)
        lo_s, hi_s = sure.predicted_band(i, k0, k1)
        lo_u, hi_u = unsure.predicted_band(i, k0, k1)
        assert lo_u <= lo_s and hi_u >= hi_s
    widened = [
        unsure.predicted_band(i, k0, k1)[0] < 0.9 * sure.predicted_band(i, k0, k1)[0]
        for i in range(s.agents.count)
    ]
    assert sum(widened) >= 1, widened
    # the certain aim: no white noise, no estimate error -> the band of the plan's positions only
    plain_lo = np.array(sure.cum_lo[k1]) - np.array(sure.cum_lo[k0])
    plain_inc = np.array(sure.cum_pred[k1]) - np.array(sure.cum_pred[k0])
    assert (plain_lo <= plain_inc + 1e-12).all()


def test_a_certain_aim_forms_a_fan_that_is_the_shadows_own_camera() -> None:
    """With no white noise, a zero estimate and no estimate error every boresight of the fan is
    the shadow's own: the band's low side is the plain shadow's to rounding (the switch band
    touches only the high side), and the point prediction is the same."""
    s, _, plain, aimed = _two_shadows({"sensor.nav_noise_m": 0.0})
    for i in range(s.agents.count):
        aimed.aim_from(i, np.zeros(3), 0.0)
    k0, k1 = _step_both(plain, aimed, 60)
    for i in range(s.agents.count):
        assert aimed.predicted(i, k0, k1) == plain.predicted(i, k0, k1)
        lo_p, _ = plain.predicted_band(i, k0, k1)
        lo_a, _ = aimed.predicted_band(i, k0, k1)
        assert lo_a == pytest.approx(lo_p, rel=1e-9, abs=1e-15)


def test_task_evidence_spreads_the_aim_from_the_prior_and_never_aims_from_an_estimate() -> None:
    """``spread_aim_from_prior`` (task evidence: no navigation in the reports): the shadow still
    aims from the plan -- the same prediction as a plain shadow -- and its fan spans the
    Gauss-Markov prior's tail: both sides at least as wide, the low side wider than a 2-sigma
    fan's for some agent; no switch band (the high side is the fan's alone); nothing without a
    time-correlated error."""
    from swarm_fdir.ground.thresholds import rayleigh_quantile

    big = {"sensor.nav_noise_m": 0.0, "sensor.nav_gm_sigma_m": 3.0}  # against short's 10 deg
    s, _, plain, spread = _two_shadows(big)
    _, _, _, rms = _two_shadows(big)
    spread.spread_aim_from_prior(rayleigh_quantile(1e-4))
    rms.spread_aim_from_prior(2.0)
    assert spread.aim_band and not spread.aiming and spread.aim_var_m2 == pytest.approx(9.0)
    k0 = plain.tick
    for _ in range(60):
        for sh in (plain, spread, rms):
            sh.step()
    k1 = plain.tick - 1
    wider = 0
    for i in range(s.agents.count):
        assert spread.predicted(i, k0, k1) == plain.predicted(i, k0, k1)
        lo_p, hi_p = plain.predicted_band(i, k0, k1)
        lo_s, hi_s = spread.predicted_band(i, k0, k1)
        assert lo_s <= lo_p * (1 + 1e-12) and hi_s >= hi_p * (1 - 1e-12)
        wider += lo_s < rms.predicted_band(i, k0, k1)[0] - 1e-12
    assert wider >= 1
    assert rayleigh_quantile(1e-4) == pytest.approx(math.sqrt(2 * math.log(1e4)))
    _, _, _, off = _two_shadows({"sensor.nav_gm_sigma_m": 0.0})
    off.spread_aim_from_prior(4.0)
    assert not off.aim_band


def test_a_target_only_a_band_position_sees_widens_the_high_side_only() -> None:
    """The switch band (``ShadowSwarm._switch_band_increments``): with a 5 m position band,
    POIs visible from a band position and not from the plan win the pointing policy there; the
    camera that took them joins the band's high side. An aiming shadow with a certain,
    zero-offset aim and no white noise is otherwise the plain shadow: the same prediction, the
    same low side, a high side at least as high and higher for some agent."""
    s, _, plain, aimed = _two_shadows({"sensor.nav_noise_m": 0.0})
    for i in range(s.agents.count):
        aimed.aim_from(i, np.zeros(3), 0.0)
    for sh in (plain, aimed):
        sh.band_m[:] = 5.0
    k0, k1 = _step_both(plain, aimed, 120)
    widened = 0
    for i in range(s.agents.count):
        assert aimed.predicted(i, k0, k1) == plain.predicted(i, k0, k1)
        lo_p, hi_p = plain.predicted_band(i, k0, k1)
        lo_a, hi_a = aimed.predicted_band(i, k0, k1)
        assert lo_a == pytest.approx(lo_p, rel=1e-12, abs=1e-15)
        assert hi_a >= hi_p * (1 - 1e-12)
        widened += hi_a > 1.01 * hi_p
    assert widened >= 1


@pytest.mark.slow
def test_a_healthy_agent_that_switches_to_a_never_seen_poi_raises_nothing() -> None:
    """Held-out fault-free suite case 14133 (3 agents, 2.5 s ticks, sigma_g 0.5 m): agent 0,
    33 m out, switched back and forth to never-seen POI 331 for 40 s -- visible from where its
    navigation put it, not from where its shadow aimed -- while the shadow held POI 0: two
    windows at 359x and 897x the prediction (information and images at 1.0-1.1x), a false
    ``spurious_report`` at 3,672 s. The switch band admits that view, and the run is quiet."""
    from tests.e2e_util import suite_detector

    s, det = suite_detector(14133, "none", Path(tempfile.mkdtemp()))
    assert s.sensor.nav_gm_sigma_m > 0 and not s.faults
    assert [st.alarms for st in det.state] == [[]] * s.agents.count


@pytest.mark.slow
def test_a_footprint_across_the_targets_limb_raises_nothing() -> None:
    """Held-out fault-free suite case 17031 (9 agents, 5 s ticks, sigma_g 0.5 m): agent 4, 25 m
    out, imaged 15-27 % more than its shadow for 25 windows (its ranges and sensor ratio at
    1.00-1.04: where its cone's footprint cut the target's limb, a fraction of a metre of aim
    moved POIs into it); the improved side's sequential test summed them to a false
    ``spurious_report`` at 4,805 s (and agent 2's at 5,555 s). The aim band, formed wherever the
    shadow aims from an estimate, spans those aims (0.85-1.21x there), and the run is quiet."""
    from tests.e2e_util import suite_detector

    s, det = suite_detector(17031, "none", Path(tempfile.mkdtemp()))
    assert s.sensor.nav_gm_sigma_m > 0 and not s.faults
    assert [st.alarms for st in det.state] == [[]] * s.agents.count


def test_the_ground_publishes_its_navigation_estimate_where_it_keeps_one(tmp_path) -> None:
    """``FdirDetector._nav_estimate`` (the ``FdirWindow`` telemetry the viewer draws): after a
    run with the Gauss-Markov error, each agent's estimate is non-zero and its sigma below the
    prior's (the reports taught it); without that error, nothing is kept."""
    from swarm_fdir.app.harness import run_in_process
    from swarm_fdir.scenario import load_scenario
    from tests.e2e_util import GAUSS_MARKOV_NAV, SHORT

    for gm in (True, False):
        overrides = {"time.duration_s": 300.0, **(GAUSS_MARKOV_NAV if gm else {})}
        s = load_scenario(SHORT, overrides=overrides)
        det = run_in_process(s, tmp_path / str(gm)).cores["ground"].detector  # type: ignore[attr-defined]
        tick = det.shadow.tick
        for agent in range(s.agents.count):
            norm_m, sigma_m = det._nav_estimate(agent, tick)
            if gm:
                assert norm_m > 0.0 and 0.0 < sigma_m < GAUSS_MARKOV_NAV["sensor.nav_gm_sigma_m"]
            else:
                assert (norm_m, sigma_m) == (0.0, 0.0)


def test_the_prior_aim_band_spends_the_window_budget_once_per_error_state() -> None:
    """``prior_aim_tail``: ``p_test`` times the windows one Gauss-Markov state lasts (``tau /
    report_interval``), at least ``p_test`` (windows longer than ``tau``), at most 1."""
    from swarm_fdir.ground.fdir import prior_aim_tail
    from swarm_fdir.ground.thresholds import rayleigh_quantile
    from swarm_fdir.scenario import load_scenario

    def scenario(tau_s: float, report_s: float):  # noqa: ANN202
        return load_scenario(
            "scenarios/short.toml",
            overrides={
                "sensor.nav_gm_sigma_m": 0.5,
                "sensor.nav_gm_tau_s": tau_s,
                "time.duration_s": 1200.0,
                "fdir.report_interval_s": report_s,
                "fdir.consensus_interval_s": 2 * report_s,
            },
        )

    p = 1e-3 / 6
    assert prior_aim_tail(scenario(600.0, 30.0), p) == pytest.approx(20 * p)
    assert prior_aim_tail(scenario(60.0, 120.0), p) == pytest.approx(p)
    assert prior_aim_tail(scenario(1e6, 30.0), p) == 1.0
    assert rayleigh_quantile(20 * p) == pytest.approx(3.38, abs=0.01)
