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


def test_the_shadow_aims_from_the_estimated_navigation_position_and_images_from_the_plan() -> None:
    from swarm_fdir.ground.shadow import ShadowSwarm
    from swarm_fdir.inspection.pointing import boresight_towards
    from swarm_fdir.scenario import load_scenario
    from swarm_fdir.wire.worldcache import world_for

    s = load_scenario(
        "scenarios/short.toml",
        overrides={"target.n_pois": 300, "sensor.nav_gm_sigma_m": 0.5},
    )
    world = world_for(s)
    plain = ShadowSwarm(world, s, np.random.default_rng(0), samples=0)
    aimed = ShadowSwarm(world, s, np.random.default_rng(0), samples=0)
    for _ in range(10):
        plain.step()
        aimed.step()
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
