"""The ground's position test under time-correlated navigation error (``sensor.nav_gm_sigma_m``,
issue 36): the residual variance of a Gauss-Markov process after the healthy trend's line fit
(``thresholds.gauss_markov_trend_factor``), and no false alarm at the configured level."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.ground.thresholds import (
    gauss_markov_trend_factor,
    position_threshold_m,
    trend_variance_factor,
)
from swarm_fdir.scenario import FaultSpec, load_scenario
from tests.e2e_util import SHORT


@pytest.mark.parametrize("tau", [3.0, 30.0, 300.0])
def test_gauss_markov_factor_is_the_line_fits_prediction_error_variance(tau: float) -> None:
    rng = np.random.default_rng(5)
    t = np.arange(10.0) * 30.0  # ten report windows of 30 ticks, the next one predicted
    t_all = np.append(t, 300.0)
    cov = np.exp(-np.abs(t_all[:, None] - t_all[None, :]) / tau)
    x = rng.multivariate_normal(np.zeros(11), cov, size=20_000)
    fit = np.polynomial.polynomial.polyfit(t, x[:, :10].T, 1)  # (2, runs)
    resid = x[:, 10] - (fit[0] + fit[1] * 300.0)
    assert np.var(resid) == pytest.approx(gauss_markov_trend_factor(t, 300.0, tau), rel=0.05)


def test_gauss_markov_factor_limits() -> None:
    t = np.arange(10.0)
    assert gauss_markov_trend_factor(t, 10.0, 1e-9) == pytest.approx(trend_variance_factor(t, 10.0))
    assert gauss_markov_trend_factor(t, 10.0, 1e6) < 1e-4  # a still offset: the line absorbs it
    assert gauss_markov_trend_factor(np.arange(2.0), 5.0, 10.0) == 1.0  # no fit, nothing removed
    assert position_threshold_m(0.2, 1e-4, 1.3, 0.0) == position_threshold_m(0.2, 1e-4, 1.3)
    assert position_threshold_m(0.2, 1e-4, 1.3, 1.0) > position_threshold_m(0.2, 1e-4, 1.3)


def _alarms(tmp_path, fault: FaultSpec | None, **overrides: float) -> list[tuple[int, str]]:
    s = load_scenario(SHORT, overrides={"time.duration_s": 300.0, **overrides})
    s = dataclasses.replace(s, faults=(fault,) if fault else ())
    det = run_in_process(s, tmp_path).cores["ground"].detector  # type: ignore[attr-defined]
    return [(i, a["type"]) for i, st in enumerate(det.state) for a in st.alarms]


def test_no_false_alarm_under_gauss_markov_navigation_error_and_a_bias_is_still_seen(
    tmp_path,
) -> None:
    """With the white-noise threshold a 1 m Gauss-Markov error (600 s) raised false nav_sensor
    alarms on 4 of the 5 healthy agents of short.toml within 300 s; a 10 m bias is still seen."""
    gm = {"sensor.nav_gm_sigma_m": 1.0, "sensor.nav_gm_tau_s": 600.0}
    assert _alarms(tmp_path / "a", None, **gm) == []
    bias = FaultSpec(agent=0, type="nav_sensor", start_s=60.0, duration_s=math.inf, magnitude=10.0)
    assert _alarms(tmp_path / "b", bias, **gm) == [(0, "nav_sensor")]
