"""The kinematic drift test (``fdir.drift_test = "kinematic"``, issue 36): an incipient
navigation bias, which the position test's free linear trend absorbs as it absorbs J2 drift,
moves the reported position without the reported velocity."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.ground.features import kinematic_drift
from swarm_fdir.scenario import FaultSpec, load_scenario
from tests.e2e_util import SHORT


def _track(ticks: np.ndarray, pos, vel) -> list[tuple[int, np.ndarray]]:
    return [(int(k), np.concatenate([pos(k), vel(k)])) for k in ticks]


def test_a_drift_the_velocity_explains_is_zero_and_a_ramp_is_its_growth() -> None:
    ticks = np.arange(0, 630, 30)
    n = 1.1e-3  # a drift varying at the orbit rate, with its own velocity
    amp = np.array([3.0, -2.0, 1.0])

    def pos(k):
        return amp * np.sin(n * k)

    def vel(k):
        return amp * n * np.cos(n * k)

    drift, var = kinematic_drift(_track(ticks, pos, vel), 1.0, 0.2, n)
    assert np.linalg.norm(drift) < 1e-3
    assert var == pytest.approx(2 * 0.04 + (0.2 * n) ** 2 * (19 * 30**2 + 2 * 15**2))
    ramp = np.array([0.005, 0.0, 0.0])  # m/s of reported position the velocity does not have
    drift, _ = kinematic_drift(_track(ticks, lambda k: pos(k) + ramp * k, vel), 1.0, 0.2, n)
    assert drift == pytest.approx(ramp * 600.0, abs=1e-3)
    assert kinematic_drift(_track(ticks[:1], pos, vel), 1.0, 0.2, n)[1] == math.inf


def test_the_healthy_variance_holds_on_noisy_tracks() -> None:
    rng = np.random.default_rng(8)
    ticks, sigma, n, tau = np.arange(0, 330, 30), 0.2, 1.1e-3, 600.0
    a = math.exp(-30.0 / tau)
    out = []
    for _ in range(3000):
        gm = rng.normal()
        track = []
        for k in ticks:
            gm = a * gm + math.sqrt(1 - a * a) * rng.normal()
            p = sigma * rng.normal(size=3) + 0.5 * gm
            v = sigma * n * rng.normal(size=3)
            track.append((int(k), np.concatenate([p, v])))
        out.append(kinematic_drift(track, 1.0, sigma, n, 0.5, tau)[0][0])
    expected = kinematic_drift(track, 1.0, sigma, n, 0.5, tau)[1]
    assert np.var(out) == pytest.approx(expected, rel=0.08)


def _nav_alarms(tmp_path, drift_test: str) -> list[tuple[int, float, str]]:
    s = load_scenario(SHORT, overrides={"time.duration_s": 420.0, "fdir.drift_test": drift_test})
    ramp = FaultSpec(
        agent=0, type="nav_sensor", start_s=60.0, duration_s=math.inf, magnitude=10.0, ramp_s=1200
    )
    det = run_in_process(dataclasses.replace(s, faults=(ramp,)), tmp_path).cores["ground"].detector  # type: ignore[attr-defined]
    return [(i, a["t_s"], a["type"]) for i, st in enumerate(det.state) for a in st.alarms]


def test_an_incipient_nav_bias_is_caught_by_the_kinematic_test_only(tmp_path) -> None:
    """10 m over 1200 s from 60 s: the trend follows it (no alarm); the kinematic test raises
    ``nav_sensor`` at 361 s, the bias then 2.5 m; the healthy agents raise nothing."""
    assert _nav_alarms(tmp_path / "a", "trend") == []
    assert _nav_alarms(tmp_path / "b", "kinematic") == [(0, 361.0, "nav_sensor")]
