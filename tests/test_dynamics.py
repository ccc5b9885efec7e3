"""Tests for sim.dynamics.TruthPropagator (HCW, two-body, J2 truth) and the reference figures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swarm_fdir.inspection.orbits import (
    J2_EARTH,
    MU_EARTH_M3_S2,
    R_EARTH_M,
    Pro,
    circular_chief_state_eci,
    default_pros,
    eci_offset_from_rel_state_lvlh,
    hcw_propagate,
    mean_motion_rad_s,
    orbital_period_s,
    pro_state_lvlh,
    rel_state_lvlh_from_eci,
)
from swarm_fdir.sim.dynamics import (
    TruthPropagator,
    j2_accel_eci_mps2,
    point_mass_accel_difference_mps2,
)

ALT_M = 500e3
INC_RAD = math.radians(45.0)
N = mean_motion_rad_s(ALT_M)
T = orbital_period_s(N)
# The chief starts at the ascending node (raan = 0, argument of latitude = 0), as in the Basilisk
# reference. The J2-vs-HCW departure depends strongly on this starting latitude (the J2 force at
# t = 0 decides how far the osculating HCW initial state is from a matched mean orbit): from the
# node it is 2.0 m mean / 2.7 m max after 2 orbits, from u0 = 60 deg 4.0 m / 6.1 m.
CHIEF0 = circular_chief_state_eci(ALT_M, INC_RAD)

# The reference formation (Basilisk 2.12 comparison): five drift-free 50 m PROs, phases 2 pi k / 5.
REF_PROS = tuple(
    Pro(rho_x_m=50.0, rho_y_m=0.0, rho_z_m=50.0, alpha_rad=a, beta_rad=a + math.pi / 2)
    for a in 2 * np.pi * np.arange(5) / 5
)
REF_REL0 = np.array([pro_state_lvlh(p, N, 0.0) for p in REF_PROS])


def hcw_prediction(t_s: float) -> np.ndarray:
    return np.array([pro_state_lvlh(p, N, t_s) for p in REF_PROS])


def run_ticks(
    tp: TruthPropagator, t_end_s: float, record_at: list[float]
) -> dict[float, np.ndarray]:
    """Advance in 1 s ticks (as the sim does), recording rel states at the given tick times."""
    out: dict[float, np.ndarray] = {}
    wanted = sorted(record_at)
    for k in range(1, int(math.floor(t_end_s)) + 1):
        tp.advance_to(float(k))
        while wanted and wanted[0] <= k:
            out[wanted.pop(0)] = tp.rel_states_lvlh()
    return out


# ---------------------------------------------------------------------------------------------
# force models


def test_j2_acceleration_is_the_gradient_of_the_j2_potential() -> None:
    def potential(r: np.ndarray) -> float:
        rn = np.linalg.norm(r)
        return -MU_EARTH_M3_S2 * J2_EARTH * R_EARTH_M**2 / (2 * rn**3) * (3 * r[2] ** 2 / rn**2 - 1)

    r = np.array([4.1e6, -3.3e6, 4.2e6])
    h = 1.0
    grad = np.array([(potential(r + h * e) - potential(r - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(j2_accel_eci_mps2(r), grad, rtol=1e-6)
    # at 500 km: outward 3 J2 mu R^2 / r^4 = 2.35e-2 m/s^2 over the pole (the oblate Earth pulls
    # less there), inward half of that over the equator
    r = R_EARTH_M + ALT_M
    k = J2_EARTH * MU_EARTH_M3_S2 * R_EARTH_M**2 / r**4
    np.testing.assert_allclose(j2_accel_eci_mps2(np.array([0.0, 0.0, r])), [0, 0, 3 * k])
    np.testing.assert_allclose(j2_accel_eci_mps2(np.array([0.0, r, 0.0])), [0, -1.5 * k, 0])
    assert 3 * k == pytest.approx(2.35e-2, rel=1e-2)


def test_point_mass_difference_matches_direct_subtraction() -> None:
    rc = CHIEF0[:3]
    dr = np.array([[50.0, -100.0, 30.0], [0.0, 0.0, 0.0], [1e4, 2e4, -3e4]])

    def a(r: np.ndarray) -> np.ndarray:
        return -MU_EARTH_M3_S2 * r / np.linalg.norm(r, axis=-1, keepdims=True) ** 3

    np.testing.assert_allclose(
        point_mass_accel_difference_mps2(rc, dr), a(rc + dr) - a(rc), rtol=1e-7, atol=1e-15
    )


# ---------------------------------------------------------------------------------------------
# input validation


def test_bad_inputs_raise_value_error_naming_the_argument() -> None:
    with pytest.raises(ValueError, match="model"):
        TruthPropagator("kepler", CHIEF0, REF_REL0)
    bad_chief = CHIEF0.copy()
    bad_chief[4] = math.nan
    with pytest.raises(ValueError, match="chief_state_eci"):
        TruthPropagator("j2", bad_chief, REF_REL0)
    with pytest.raises(ValueError, match="chief_state_eci"):
        TruthPropagator("j2", CHIEF0[:5], REF_REL0)
    bad_rel = REF_REL0.copy()
    bad_rel[2, 1] = math.inf
    with pytest.raises(ValueError, match="rel_states_lvlh"):
        TruthPropagator("two_body", CHIEF0, bad_rel)
    with pytest.raises(ValueError, match="rel_states_lvlh"):
        TruthPropagator("two_body", CHIEF0, REF_REL0[0])  # (6,) instead of (N, 6)
    with pytest.raises(ValueError, match="circular"):
        TruthPropagator("hcw", CHIEF0 * np.r_[1, 1, 1, 1.01, 1.01, 1.01], REF_REL0)

    tp = TruthPropagator("j2", CHIEF0, REF_REL0)
    tp.advance_to(10.0)
    tp.advance_to(10.0)  # equal time is a no-op
    with pytest.raises(ValueError, match="t_s"):
        tp.advance_to(9.0)
    with pytest.raises(ValueError, match="t_s"):
        tp.advance_to(math.nan)
    with pytest.raises(ValueError, match="index"):
        tp.apply_delta_v_lvlh(5, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="index"):
        tp.apply_delta_v_lvlh(-1, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="dv_lvlh_mps"):
        tp.apply_delta_v_lvlh(0, [0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match="dv_lvlh_mps"):
        tp.apply_delta_v_lvlh(0, [0.0, 0.0])
    assert tp.t_s == 10.0


# ---------------------------------------------------------------------------------------------
# the hcw model


def test_hcw_model_reproduces_the_pros() -> None:
    pros = default_pros(4)
    rel0 = np.array([pro_state_lvlh(p, N, 0.0) for p in pros])
    tp = TruthPropagator("hcw", CHIEF0, rel0)
    assert tp.model == "hcw" and tp.n_deputies == 4
    for t in np.linspace(0.0, 2 * T, 37)[1:]:
        tp.advance_to(float(t))
        expected = np.array([pro_state_lvlh(p, N, t) for p in pros])
        np.testing.assert_allclose(tp.rel_states_lvlh(), expected, rtol=0, atol=1e-6)
        chief = tp.chief_state_eci()
        assert np.linalg.norm(chief[:3]) == pytest.approx(R_EARTH_M + ALT_M, rel=1e-12)
        np.testing.assert_allclose(
            rel_state_lvlh_from_eci(chief, tp.deputy_states_eci()), expected, atol=1e-6
        )
    # after two periods the chief is back where it started
    tp.advance_to(2 * T)
    np.testing.assert_allclose(tp.chief_state_eci(), CHIEF0, rtol=0, atol=1e-6)


def test_hcw_delta_v_follows_the_stm() -> None:
    tp = TruthPropagator("hcw", CHIEF0, REF_REL0)
    t1, t2 = 1234.0, 4000.0
    tp.advance_to(t1)
    s1 = tp.rel_states_lvlh()
    dv = np.array([0.01, -0.02, 0.005])
    tp.apply_delta_v_lvlh(2, dv)
    kicked = s1.copy()
    kicked[2, 3:] += dv
    np.testing.assert_allclose(tp.rel_states_lvlh(), kicked, atol=1e-12)
    tp.advance_to(t2)
    np.testing.assert_allclose(
        tp.rel_states_lvlh(), hcw_propagate(kicked, N, t2 - t1), rtol=0, atol=1e-9
    )
    # the others are untouched
    np.testing.assert_allclose(tp.rel_states_lvlh()[[0, 1, 3, 4]], hcw_prediction(t2)[[0, 1, 3, 4]])


# ---------------------------------------------------------------------------------------------
# numerical models


@pytest.mark.parametrize("model", ["two_body", "j2"])
def test_delta_v_changes_the_trajectory_as_the_stm_predicts(model: str) -> None:
    """The impulse's effect (difference of kicked and unkicked runs) is the HCW STM response."""
    dv = np.array([0.0, 0.01, 0.0])
    t1, t2 = 500.0, 1100.0
    runs = []
    for kick in (False, True):
        tp = TruthPropagator(model, CHIEF0, REF_REL0)
        tp.advance_to(t1)
        if kick:
            tp.apply_delta_v_lvlh(1, dv)
            assert tp.t_s == t1
        tp.advance_to(t2)
        runs.append(tp.rel_states_lvlh())
    effect = runs[1] - runs[0]
    predicted = hcw_propagate(np.r_[0.0, 0.0, 0.0, dv], N, t2 - t1)
    np.testing.assert_allclose(effect[1], predicted, rtol=0, atol=5e-3 * np.abs(predicted).max())
    # the others only see the integrator restart at t1 (~1e-9 m)
    np.testing.assert_allclose(effect[[0, 2, 3, 4]], 0.0, atol=1e-8)


def test_results_do_not_depend_on_the_tick_pattern() -> None:
    t_end = 3000.0

    def final(ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tp = TruthPropagator("j2", CHIEF0, REF_REL0)
        for t in ticks:
            tp.advance_to(float(t))
            if t == 1000.0:
                tp.apply_delta_v_lvlh(3, [0.002, 0.0, -0.001])
        tp.advance_to(t_end)
        return tp.rel_states_lvlh(), tp.deputy_states_eci()

    rng = np.random.default_rng(7)
    random_ticks = np.sort(np.r_[rng.uniform(0.0, t_end, 40), 1000.0])
    ref_rel, ref_eci = final(np.arange(1.0, t_end + 1.0))
    for ticks in (np.array([1000.0]), random_ticks):
        rel, eci = final(ticks)
        np.testing.assert_allclose(rel, ref_rel, rtol=0, atol=1e-6)
        np.testing.assert_allclose(eci, ref_eci, rtol=0, atol=1e-6)


def test_j2_offset_integration_matches_an_independent_absolute_integration() -> None:
    """Integrating deputy ECI offsets gives the same relative motion as integrating every
    spacecraft's absolute ECI state separately (a check of the offset formulation)."""
    rel0 = REF_REL0[:2]
    t_end = 2 * T
    tp = TruthPropagator("j2", CHIEF0, rel0)
    tp.advance_to(t_end)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        s = y.reshape(-1, 6)
        r = s[:, :3]
        a = -MU_EARTH_M3_S2 * r / np.linalg.norm(r, axis=1, keepdims=True) ** 3
        return np.concatenate([s[:, 3:], a + j2_accel_eci_mps2(r)], axis=1).ravel()

    offsets = eci_offset_from_rel_state_lvlh(CHIEF0, rel0)
    y0 = np.concatenate([CHIEF0, (CHIEF0 + offsets).ravel()])
    sol = solve_ivp(rhs, (0.0, t_end), y0, method="DOP853", rtol=1e-13, atol=1e-9)
    s = sol.y[:, -1].reshape(-1, 6)
    np.testing.assert_allclose(tp.chief_state_eci()[:3], s[0, :3], rtol=0, atol=1e-3)
    np.testing.assert_allclose(
        tp.rel_states_lvlh()[:, :3], rel_state_lvlh_from_eci(s[0], s[1:])[:, :3], atol=1e-5
    )


def test_chief_invariants() -> None:
    """Two-body conserves energy and angular momentum; J2 (axisymmetric) conserves h_z and
    regresses the node at the secular rate -3/2 n J2 (R/p)^2 cos i."""
    tb = TruthPropagator("two_body", CHIEF0, np.zeros((0, 6)))
    j2 = TruthPropagator("j2", CHIEF0, np.zeros((0, 6)))
    tb.advance_to(2 * T)
    j2.advance_to(2 * T)
    c0, c1 = CHIEF0, tb.chief_state_eci()

    def energy(s: np.ndarray) -> float:
        return s[3:] @ s[3:] / 2 - MU_EARTH_M3_S2 / np.linalg.norm(s[:3])

    assert energy(c1) == pytest.approx(energy(c0), rel=1e-11)
    h0 = np.cross(c0[:3], c0[3:])
    np.testing.assert_allclose(
        np.cross(c1[:3], c1[3:]), h0, rtol=0, atol=1e-11 * np.linalg.norm(h0)
    )
    cj = j2.chief_state_eci()
    hz0 = np.cross(c0[:3], c0[3:])[2]
    hj = np.cross(cj[:3], cj[3:])
    assert hj[2] == pytest.approx(hz0, rel=1e-11)
    raan = math.atan2(hj[0], -hj[1])
    a = R_EARTH_M + ALT_M
    secular = -1.5 * N * J2_EARTH * (R_EARTH_M / a) ** 2 * math.cos(INC_RAD) * 2 * T
    assert raan == pytest.approx(secular, rel=0.05)
    assert j2.rel_states_lvlh().shape == (0, 6) and j2.deputy_states_eci().shape == (0, 6)


# ---------------------------------------------------------------------------------------------
# reference figures (docs/design.md#dynamics): J2 truth vs HCW prediction, 50 m PROs, 500 km, 45 deg


def departures(model: str, orbits: list[int]) -> dict[int, np.ndarray]:
    """(5, 3) LVLH position departures truth - HCW PRO after each number of orbits (1 s ticks)."""
    tp = TruthPropagator(model, CHIEF0, REF_REL0)
    times = [k * T for k in orbits]
    got = run_ticks(tp, max(times) + 1.0, [float(math.ceil(t)) for t in times])
    out = {}
    for k, t in zip(orbits, times, strict=True):
        tp_t = float(math.ceil(t))
        out[k] = got[tp_t][:, :3] - hcw_prediction(tp_t)[:, :3]
    return out


def test_j2_departure_from_hcw_matches_the_basilisk_figures() -> None:
    d = departures("j2", [1, 2])
    dist2 = np.linalg.norm(d[2], axis=1)
    dist1 = np.linalg.norm(d[1], axis=1)
    print(f"\nJ2 vs HCW after 2 orbits: mean {dist2.mean():.3f} m, max {dist2.max():.3f} m")
    assert 1.0 <= dist2.mean() <= 3.0
    assert dist2.max() <= 3.5
    # mostly along-track
    rms = np.sqrt(np.mean(d[2] ** 2, axis=0))
    assert rms[1] > rms[0] and rms[1] > rms[2]
    # growing about linearly
    assert 0.4 <= dist1.mean() / dist2.mean() <= 0.6
    np.testing.assert_allclose(dist1 / dist2, 0.5, atol=0.1)


def test_j2_departure_after_ten_orbits() -> None:
    """~15 m after 10 orbits in Basilisk (evaluated with one long advance_to: chunk-independent)."""
    tp = TruthPropagator("j2", CHIEF0, REF_REL0)
    tp.advance_to(10 * T)
    dist = np.linalg.norm(tp.rel_states_lvlh()[:, :3] - hcw_prediction(10 * T)[:, :3], axis=1)
    print(f"\nJ2 vs HCW after 10 orbits: mean {dist.mean():.2f} m, max {dist.max():.2f} m")
    assert 7.0 <= dist.mean() <= 15.0
    assert 10.0 <= dist.max() <= 18.0


def test_two_body_departure_is_the_second_order_drift_of_the_hcw_initial_state() -> None:
    """With point-mass truth the only departure is a slow along-track drift: the HCW drift-free
    condition matches the deputy's semi-major axis to the chief's only to first order, leaving
    da ~ 1.5 y0^2 / a (<= 2.2 mm here), i.e. -3 pi da of along-track drift per orbit."""
    d = departures("two_body", [2])[2]
    dist = np.linalg.norm(d, axis=1)
    print(f"\ntwo-body vs HCW after 2 orbits: mean {dist.mean():.4f} m, max {dist.max():.4f} m")
    assert dist.max() < 0.05
    np.testing.assert_allclose(d[:, [0, 2]], 0.0, atol=1e-5)

    rc, vc = CHIEF0[:3], CHIEF0[3:]
    e_c = vc @ vc / 2 - MU_EARTH_M3_S2 / np.linalg.norm(rc)
    t_2 = float(math.ceil(2 * T))
    for i, off in enumerate(eci_offset_from_rel_state_lvlh(CHIEF0, REF_REL0)):
        dr, dv = off[:3], off[3:]
        r_c, r_d = np.linalg.norm(rc), np.linalg.norm(rc + dr)
        d_energy = (
            vc @ dv
            + dv @ dv / 2
            + MU_EARTH_M3_S2 * (2 * rc @ dr + dr @ dr) / ((r_d + r_c) * r_c * r_d)
        )
        da = MU_EARTH_M3_S2 / 2 * d_energy / (e_c * (e_c + d_energy))
        assert d[i, 1] == pytest.approx(-3 * math.pi * da * t_2 / T, abs=2e-4)
