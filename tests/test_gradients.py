"""The paper's gradient identification route (ground.gradients, ShadowSwarm.enable_gradients)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.ground.gradients import (
    attribute,
    mean_cone_angle_rad,
    pointing_slope,
)
from swarm_fdir.ground.shadow import random_directions_in_cone
from swarm_fdir.inspection.information import information_gain


def test_mean_cone_angle_matches_the_fan_it_describes() -> None:
    eps = math.radians(10.0)
    rng = np.random.default_rng(3)
    axes = np.array([[0.0, 0.0, 1.0]])
    dirs = random_directions_in_cone(rng, axes, eps, 200_000)[0]
    angles = np.arccos(np.clip(dirs @ axes[0], -1.0, 1.0))
    assert mean_cone_angle_rad(eps) == pytest.approx(angles.mean(), rel=5e-3)
    assert mean_cone_angle_rad(1e-4) == pytest.approx(2e-4 / 3, rel=1e-6)  # small-angle limit
    with pytest.raises(ValueError, match="half_angle_rad"):
        mean_cone_angle_rad(0.0)


def test_pointing_slope_is_the_fan_loss_per_radian() -> None:
    eps = 0.2
    c = pointing_slope(10.0, np.array([8.0, 9.0, 7.0]), eps)
    assert c == pytest.approx(2.0 / mean_cone_angle_rad(eps))
    assert pointing_slope(10.0, np.array([]), eps) == 0.0


def _attr(dh, dh_pred, grad, offset, perr=0.0, slope=0.0, off=True, point=False):
    return attribute(
        dh,
        dh_pred,
        np.asarray(grad, float),
        np.asarray(offset, float),
        perr,
        slope,
        offset_significant=off,
        pointing_significant=point,
    )


def test_a_residual_that_follows_the_reported_offset_is_an_orbit_fault() -> None:
    # g_r . dr = -0.1 * 5 = -0.5: the agent really is 5 m off (farther) and H followed
    a = _attr(0.5, 1.0, [-0.1, 0.0, 0.0], [5.0, 0.0, 0.0])
    assert a.residual == pytest.approx(-0.5)
    assert a.position == pytest.approx(-0.5)
    assert a.fault_type == "orbit_actuator"


def test_an_offset_h_did_not_follow_is_a_navigation_fault() -> None:
    a = _attr(0.98, 1.0, [-0.1, 0.0, 0.0], [5.0, 0.0, 0.0])
    assert a.fault_type == "nav_sensor"


def test_a_residual_of_the_reported_pointing_error_is_a_pointing_fault() -> None:
    # the fan gains less: c = 30 per rad; 0.01 rad off loses 0.3 of the predicted 1.0
    a = _attr(0.7, 1.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], 0.01, 30.0, off=False, point=True)
    assert a.pointing == pytest.approx(-0.3)
    assert a.fault_type == "pointing_actuator"


def test_residuals_no_pose_explains_take_the_free_scale_hypotheses() -> None:
    # increments of the contribution: 0.5 against 1.0 is less progress, 2.0 more; the sign
    # convention does not matter (the same residuals negated give the same types)
    deficit = _attr(0.5, 1.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], off=False)
    gain = _attr(2.0, 1.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], off=False)
    assert _attr(-0.5, -1.0, [0.0] * 3, [0.0] * 3, off=False).fault_type == "inspection_sensor"
    assert deficit.fault_type == "inspection_sensor"  # less gained than predicted
    assert gain.fault_type == "spurious_report"  # more claimed than predicted
    # an offset that explains a residual of the other sign explains nothing
    wrong_sign = _attr(1.5, 1.0, [-0.1, 0.0, 0.0], [5.0, 0.0, 0.0])
    assert wrong_sign.fault_type == "spurious_report"
    assert _attr(0.0, 0.0, [0.0] * 3, [0.0] * 3).fault_type is None


def test_shadow_position_gradient_matches_a_finite_difference_of_shifted_shadows() -> None:
    """The accumulated central difference equals the one of two shadows flown 2h apart.

    One tick, so both shadows share the boresight: the gradient of the first tick's increment.
    """
    from swarm_fdir.ground.shadow import ShadowSwarm
    from swarm_fdir.scenario import load_scenario
    from swarm_fdir.wire.worldcache import world_for

    s = load_scenario("scenarios/short.toml", overrides={"target.n_pois": 200})
    world = world_for(s)
    h = 2.0
    sh = ShadowSwarm(world, s, np.random.default_rng(0), samples=0)
    sh.enable_gradients(h)
    sh.step()
    sh.step()
    grad = sh.position_gradient(0, 0, 1)  # tick 1's increment
    with pytest.raises(ValueError, match="before the first step"):
        sh.enable_gradients(h)

    def increment(shift: np.ndarray) -> float:
        other = ShadowSwarm(world, s, np.random.default_rng(0), samples=0)
        other.step()
        pos = world.planned_positions_lvlh_m(1 * s.time.dt_s) + shift
        cand = other.candidates.get(world.planned_positions_lvlh_m(1 * s.time.dt_s), 1)
        vis = world.visibility.cone(pos, other.boresight)
        g = information_gain(cand & vis.visible, vis.range_m, s.time.dt_s, s.sensor.variance_coeff)
        return float(np.sum(other.phi * other.psi * g, axis=1)[0])

    for axis in range(3):
        e = np.zeros((s.agents.count, 3))
        e[:, axis] = h
        fd = (increment(e) - increment(-e)) / (2 * h)
        assert grad[axis] == pytest.approx(fd, rel=1e-9, abs=1e-15)
    assert np.any(grad != 0.0)  # the camera sees POIs whose range the shift changes
