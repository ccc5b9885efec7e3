"""The thresholds of the calibrated rule: each one exceeded by healthy noise with about the stated
probability (checked by Monte Carlo on the model's own noise), and by a fault."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.ground.thresholds import (
    TailPool,
    chi3_upper,
    per_test_probability,
    pointing_threshold_rad,
    position_threshold_m,
    sensor_log_threshold,
    trend_variance_factor,
    z_upper,
)


def test_quantiles() -> None:
    assert z_upper(0.5) == pytest.approx(0.0, abs=1e-12)
    assert z_upper(1e-3) == pytest.approx(3.0902, rel=1e-4)
    rng = np.random.default_rng(1)
    norms = np.linalg.norm(rng.normal(size=(200_000, 3)), axis=1)
    assert np.mean(norms > chi3_upper(0.01)) == pytest.approx(0.01, rel=0.1)
    assert per_test_probability(6e-3) == pytest.approx(1e-3)


def test_chi3_upper_is_scipy_stats_chi_bit_for_bit() -> None:
    """The lazy form (``scipy.special``) equals ``scipy.stats.chi.isf`` exactly: same results."""
    from scipy.stats import chi

    for p in (*np.logspace(-300, 0, 601), *np.linspace(0.0, 1.0, 101)):
        assert chi3_upper(float(p)) == float(chi.isf(float(p), 3))


def test_trend_factor_is_the_extrapolation_variance() -> None:
    rng = np.random.default_rng(2)
    t = np.arange(10.0)
    resid = []
    for _ in range(4000):
        x = rng.normal(size=11)
        slope, icpt = np.polyfit(t, x[:10], 1)
        resid.append(x[10] - (icpt + slope * 10.0))
    assert np.var(resid) == pytest.approx(trend_variance_factor(t, 10.0), rel=0.08)
    assert trend_variance_factor(np.arange(2.0), 5.0) == 1.0


def test_position_threshold_false_alarm_rate_on_white_noise() -> None:
    rng = np.random.default_rng(3)
    sigma, p = 0.5, 0.01
    thr = position_threshold_m(sigma, p, 1.0) - 0.5  # without the model margin
    rate = np.mean(np.linalg.norm(rng.normal(scale=sigma, size=(100_000, 3)), axis=1) > thr)
    assert rate == pytest.approx(p, rel=0.15)
    assert position_threshold_m(0.2, 1e-4, 1.4) < 5.0  # a 5 m bias (half nominal) is seen


def test_sensor_and_pointing_thresholds_cover_healthy_noise_and_not_faults() -> None:
    rng = np.random.default_rng(4)
    s, t, p = 0.05, 60, 1e-3
    thr = sensor_log_threshold(s, t, p)
    ratios = rng.normal(scale=s, size=20_000) + rng.normal(scale=s / math.sqrt(t), size=20_000)
    assert np.mean(np.abs(ratios) > thr) < 3 * p
    assert math.log(2.0) > thr  # a doubled camera variance (half nominal) is seen
    sa = math.radians(0.01)
    thr_p = pointing_threshold_rad(sa, t, p)
    e = rng.normal(scale=sa, size=(5000, t + 1, 2))
    mean_err = np.linalg.norm(np.diff(e, axis=1), axis=2).mean(axis=1)  # the slew-limited case
    assert np.mean(mean_err > thr_p) < 3 * p
    assert thr_p < math.radians(1.0)


def test_tail_pool_arms_and_bounds_the_healthy_values() -> None:
    pool = TailPool(min_count=50)
    rng = np.random.default_rng(5)
    x = rng.exponential(size=400)
    for v in x[:49]:
        pool.add(float(v))
    assert pool.threshold(1e-3) == math.inf  # not armed yet
    for v in x[49:]:
        pool.add(float(v))
    thr = pool.threshold(1e-3)
    assert thr >= x.max()
    assert thr == pytest.approx(-math.log(1e-3), rel=0.25)  # the exponential's own quantile
    pool.add(math.inf)
    pool.add(-1.0)
    assert len(pool) == 400


def test_pool_arming_spans_the_same_mission_time_for_any_swarm() -> None:
    """A pool arms after ``MIN_POOL`` values or ``MIN_POOL_WINDOWS`` windows of every agent,
    whichever is more: 5 agents keep the 50-value rule, 12 need 8 windows each."""
    from swarm_fdir.ground.thresholds import MIN_POOL, MIN_POOL_WINDOWS, min_pool_count

    assert min_pool_count(5) == MIN_POOL
    assert min_pool_count(12) == 12 * MIN_POOL_WINDOWS > MIN_POOL
    pool = TailPool(min_count=min_pool_count(12))
    for x in np.linspace(0.0, 0.5, min_pool_count(12) - 1):
        pool.add(float(x))
    assert pool.threshold(1e-4) == math.inf  # not armed yet
    pool.add(0.5)
    assert math.isfinite(pool.threshold(1e-4))


def test_pool_keeps_the_same_windows_per_agent_for_any_swarm() -> None:
    """A pool keeps ``POOL_WINDOWS`` windows of every agent (400 values at 5 agents, as
    before): a healthy tail seen early in a 12-agent run is still in the pool 80 windows of
    every agent later, while a 400-value pool has forgotten it and arms on the calm phase."""
    from swarm_fdir.ground.thresholds import POOL_SIZE, POOL_WINDOWS, pool_size

    assert pool_size(5) == POOL_SIZE == 5 * POOL_WINDOWS
    assert pool_size(2) == POOL_SIZE
    n = 12
    big, small = TailPool(pool_size(n)), TailPool(POOL_SIZE)
    rng = np.random.default_rng(6)
    early = 0.3 + 0.05 * rng.random(20)  # the transients of the first phase
    calm = 0.03 * rng.random(POOL_WINDOWS * n - 20)  # then every agent calm for 80 windows
    for x in (*early, *calm):
        big.add(float(x))
        small.add(float(x))
    assert big.threshold(1e-4) >= early.max()  # never below a healthy value it holds
    assert small.threshold(1e-4) < early.min()  # the early tail is gone


def test_sensor_threshold_spends_the_budget_once_per_run_on_the_shared_bias() -> None:
    """The calibration bias is one draw per agent and run: an agent beyond the limit flags
    every window, so the per-agent false-alarm rate must be about ``p`` per run, not per window."""
    rng = np.random.default_rng(5)
    s, t, p, w = 0.05, 30, 1e-3, 100
    assert sensor_log_threshold(s, t, p, 1.0) == sensor_log_threshold(s, t, p)
    thr = sensor_log_threshold(s, t, p, w)
    assert thr == pytest.approx(z_upper(p / (2 * w)) * s * math.sqrt(1 + 1 / t))
    agents = 200_000
    bias = rng.normal(scale=s, size=agents)
    # any of the run's w windows flagged: the bias plus each window's own white part
    worst = np.abs(bias) + 3.0 * s / math.sqrt(t)  # a generous max of w white window draws
    ever = np.mean(worst > thr)
    assert ever < 3 * p  # per agent and run
    per_window_thr = sensor_log_threshold(s, t, p)
    assert np.mean(np.abs(bias) > per_window_thr) > 0.5 * p  # the old limit: ~p of agents
    assert math.log(1.5) > thr  # a 1.5x camera variance is still seen


# --------------------------------------------------------------------------- the link model
def test_link_model_consistent_rejects_a_link_worse_than_its_model() -> None:
    """No miss is always consistent; 2 misses in 200 windows fit a 1 % model, 20 do not."""
    from swarm_fdir.ground.thresholds import link_model_consistent

    assert link_model_consistent(0, 0, 0.0) and link_model_consistent(0, 100, 0.0)
    assert link_model_consistent(2, 200, 0.01)
    assert not link_model_consistent(20, 200, 0.01)
    assert not link_model_consistent(1, 200, 0.0)  # a lossless model, one loss
