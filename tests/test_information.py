"""Information cost: H(0), monotonicity, the decomposition's second-order remainder, dt independence."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_fdir.inspection.information import (
    consensus_weights,
    contribution,
    information_gain,
    initial_information,
    second_order_remainder,
    total_cost,
)

M = 50


def test_initial_cost_is_w_sum_phi() -> None:
    phi = np.linspace(0.5, 2.0, M)
    assert total_cost(initial_information(M, 2.5), phi) == pytest.approx(2.5 * phi.sum(), rel=1e-12)


def test_bad_prior_rejected() -> None:
    for w in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="prior_variance"):
            initial_information(3, w)


observation = st.tuples(
    st.lists(st.booleans(), min_size=M, max_size=M),
    st.floats(min_value=1.0, max_value=300.0),
    st.floats(min_value=1e-3, max_value=10.0),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(observation, min_size=1, max_size=20), st.floats(0.1, 10.0))
def test_cost_never_increases(sequence, w: float) -> None:
    phi = np.ones(M)
    info = initial_information(M, w)
    h_prev = total_cost(info, phi)
    for mask, rng_m, dt in sequence:
        info = info + information_gain(np.array(mask), np.full(M, rng_m), dt, 1e-4)
        h = total_cost(info, phi)
        assert h <= h_prev * (1 + 1e-15)
        h_prev = h


def _agents_gains(rng: np.random.Generator, n_agents: int, scale: float) -> np.ndarray:
    mask = rng.random((n_agents, M)) < 0.4
    rng_m = rng.uniform(20.0, 200.0, size=(n_agents, M))
    return information_gain(mask, rng_m, scale, 1e-4)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 6), st.floats(1e-3, 50.0))
def test_decomposition_equals_second_order_remainder(
    seed: int, n_agents: int, scale: float
) -> None:
    """H(t_e) - sum_i H_i - H(t) equals the analytic remainder to 1e-9 relative."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0.5, 2.0, M)
    info_e = initial_information(M, 1.0) + rng.uniform(0.0, 5.0, M)
    gains = _agents_gains(rng, n_agents, scale)
    psi = consensus_weights(info_e)
    h_i = [contribution(phi, psi, g) for g in gains]
    assert all(v >= 0 for v in h_i)
    lhs = total_cost(info_e, phi) - sum(h_i) - total_cost(info_e + gains.sum(axis=0), phi)
    rem = second_order_remainder(phi, info_e, gains.sum(axis=0))
    assert rem <= 0
    assert lhs == pytest.approx(rem, rel=1e-9, abs=1e-12 * total_cost(info_e, phi))


def test_remainder_vanishes_quadratically_as_observations_shrink() -> None:
    rng = np.random.default_rng(0)
    phi = np.ones(M)
    info_e = initial_information(M, 1.0)
    base = _agents_gains(rng, 3, 1.0).sum(axis=0)
    r1 = second_order_remainder(phi, info_e, base * 1e-2)
    r2 = second_order_remainder(phi, info_e, base * 1e-3)
    assert abs(r2) < abs(r1) / 50  # ~100x smaller for a 10x smaller observation
    # First-order bound: |R| / sum H_i <= max(dI / I_e).
    h_sum = contribution(phi, consensus_weights(info_e), base * 1e-3)
    assert abs(r2) / h_sum <= np.max(base * 1e-3 / info_e)


def test_information_accrual_is_independent_of_dt() -> None:
    """Same total observation time, dt halved: same H within 1e-6 relative."""
    phi = np.ones(M)
    rng = np.random.default_rng(1)
    mask = rng.random(M) < 0.5
    rng_m = rng.uniform(30, 150, M)
    results = []
    for dt, steps in [(1.0, 100), (0.5, 200), (0.25, 400)]:
        info = initial_information(M, 1.0)
        for _ in range(steps):
            info = info + information_gain(mask, rng_m, dt, 1e-4)
        results.append(total_cost(info, phi))
    assert results[1] == pytest.approx(results[0], rel=1e-6)
    assert results[2] == pytest.approx(results[0], rel=1e-6)


def test_sensor_multiplier_scales_information() -> None:
    mask = np.ones(M, dtype=bool)
    g1 = information_gain(mask, np.full(M, 50.0), 1.0, 1e-4)
    g4 = information_gain(mask, np.full(M, 50.0), 1.0, 1e-4, variance_multiplier=4.0)
    assert np.allclose(g4, g1 / 4)
    assert g1[0] == pytest.approx(1.0 / (1e-4 * 2500.0))


def test_information_gain_equals_the_masked_textbook_form_bit_for_bit() -> None:
    """``information_gain`` (rate on the range's shape, one mask) gives the bits of the form it
    replaced (unseen ranges set to 1, divided, masked), with a broadcast range and a multiplier."""
    rng = np.random.default_rng(0)
    range_m = rng.uniform(0.0, 300.0, size=(4, 1, 500))
    range_m[0, 0, :7] = 0.0  # an unseen zero range must stay 0 (no inf, no warning)
    visible = rng.random((4, 6, 500)) < 0.3
    visible[0, :, :7] = False
    for mult in (1.0, 4.0):
        safe = np.where(visible, range_m, 1.0)
        want = np.where(visible, 5.0 / (1e-4 * mult * safe**2), 0.0)
        assert np.array_equal(information_gain(visible, range_m, 5.0, 1e-4, mult), want)
