"""Unit and property tests for inspection.orbits (HCW, PROs, LVLH <-> ECI)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from swarm_fdir.inspection.orbits import (
    MU_EARTH_M3_S2,
    R_EARTH_M,
    Pro,
    along_track_drift_per_orbit_m,
    circular_chief_state_eci,
    default_pros,
    deputy_state_eci_from_lvlh,
    drift_free_vy_mps,
    eci_offset_from_rel_state_lvlh,
    hcw_propagate,
    hcw_stm,
    lvlh_from_eci_matrix,
    mean_motion_rad_s,
    orbital_period_s,
    pro_from_state,
    pro_positions_lvlh_m,
    pro_state_lvlh,
    pro_table,
    rel_state_lvlh_from_eci,
    rel_state_lvlh_from_eci_offset,
)

N_500KM = mean_motion_rad_s(500e3)
T_500KM = orbital_period_s(N_500KM)

lengths = st.floats(-200.0, 200.0, allow_nan=False)
amplitudes = st.floats(0.0, 200.0, allow_nan=False)
angles = st.floats(-10.0, 10.0, allow_nan=False)
times = st.floats(-3e4, 3e4, allow_nan=False)
pros = st.builds(
    Pro, rho_x_m=amplitudes, rho_y_m=lengths, rho_z_m=amplitudes, alpha_rad=angles, beta_rad=angles
)
rel_states = st.tuples(
    lengths, lengths, lengths, *(st.floats(-0.5, 0.5, allow_nan=False) for _ in range(3))
).map(np.array)


def hcw_rhs(n: float):
    def f(_t: float, s: np.ndarray) -> np.ndarray:
        x, _y, z, vx, vy, vz = s
        return np.array(
            [vx, vy, vz, 3 * n * n * x + 2 * n * vy, -2 * n * vx, -n * n * z]
        )  # HCW equations (Vallado eq. 6-64)

    return f


# ---------------------------------------------------------------------------------------------
# mean motion and period


def test_mean_motion_500km() -> None:
    assert mean_motion_rad_s(500e3) == pytest.approx(1.1068e-3, rel=1e-4)
    assert orbital_period_s(N_500KM) == pytest.approx(5677.0, abs=1.0)
    assert orbital_period_s(N_500KM) == pytest.approx(2 * math.pi / N_500KM)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -R_EARTH_M, -R_EARTH_M - 1.0, "x"])
def test_mean_motion_rejects_bad_altitude(bad: object) -> None:
    with pytest.raises(ValueError, match="altitude_m"):
        mean_motion_rad_s(bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [0.0, -1e-3, math.nan, math.inf])
def test_period_rejects_bad_mean_motion(bad: float) -> None:
    with pytest.raises(ValueError, match="n_rad_s"):
        orbital_period_s(bad)
    with pytest.raises(ValueError, match="n_rad_s"):
        hcw_stm(bad, 1.0)


# ---------------------------------------------------------------------------------------------
# HCW state-transition matrix


def test_stm_identity_and_shapes() -> None:
    np.testing.assert_array_equal(hcw_stm(N_500KM, 0.0), np.eye(6))
    assert hcw_stm(N_500KM, 10.0).shape == (6, 6)
    assert hcw_stm(N_500KM, np.arange(4.0)).shape == (4, 6, 6)
    assert hcw_propagate(np.zeros(6), N_500KM, np.arange(4.0)).shape == (4, 6)
    assert hcw_propagate(np.zeros((3, 6)), N_500KM, 5.0).shape == (3, 6)
    with pytest.raises(ValueError, match="dt_s"):
        hcw_stm(N_500KM, math.nan)
    with pytest.raises(ValueError, match="state_lvlh"):
        hcw_propagate(np.zeros(5), N_500KM, 1.0)
    with pytest.raises(ValueError, match="state_lvlh"):
        hcw_propagate([0, 0, math.nan, 0, 0, 0], N_500KM, 1.0)


@given(a=times, b=times)
def test_stm_composes(a: float, b: float) -> None:
    np.testing.assert_allclose(
        hcw_stm(N_500KM, a) @ hcw_stm(N_500KM, b), hcw_stm(N_500KM, a + b), rtol=1e-9, atol=1e-7
    )


def test_stm_solves_the_hcw_equations() -> None:
    state0 = np.array([12.0, -40.0, 7.0, 0.03, -0.01, 0.02])
    t_eval = np.linspace(0.0, 1.5 * T_500KM, 7)
    sol = solve_ivp(
        hcw_rhs(N_500KM), (0, t_eval[-1]), state0, t_eval=t_eval, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        hcw_propagate(state0, N_500KM, t_eval), sol.y.T, rtol=1e-8, atol=1e-7
    )


# ---------------------------------------------------------------------------------------------
# PROs


@given(pro=pros)
def test_pro_is_periodic_under_hcw(pro: Pro) -> None:
    start = pro_state_lvlh(pro, N_500KM, 0.0)
    end = hcw_stm(N_500KM, T_500KM) @ start
    np.testing.assert_allclose(end[:3], start[:3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(end[3:], start[3:], rtol=0, atol=1e-12)


@given(pro=pros, t0=times, dt=times)
def test_pro_agrees_with_hcw_propagation(pro: Pro, t0: float, dt: float) -> None:
    s0 = pro_state_lvlh(pro, N_500KM, t0)
    s1 = pro_state_lvlh(pro, N_500KM, t0 + dt)
    prop = hcw_propagate(s0, N_500KM, dt)
    scale = max(pro.rho_x_m, abs(pro.rho_y_m), pro.rho_z_m, 1.0)
    np.testing.assert_allclose(prop[:3], s1[:3], rtol=0, atol=1e-9 * scale * 10)
    np.testing.assert_allclose(prop[3:], s1[3:], rtol=0, atol=1e-9 * scale * N_500KM * 10)


@given(pro=pros, t=times)
def test_pro_is_drift_free(pro: Pro, t: float) -> None:
    s = pro_state_lvlh(pro, N_500KM, t)
    assert s[4] == pytest.approx(drift_free_vy_mps(s[0], N_500KM), abs=1e-12)
    assert along_track_drift_per_orbit_m(s, N_500KM) == pytest.approx(0.0, abs=1e-8)


def test_pro_vectorised_over_time() -> None:
    pro = default_pros(3)[1]
    ts = np.array([[0.0, 10.0], [200.0, -5.0]])
    out = pro_state_lvlh(pro, N_500KM, ts)
    assert out.shape == (2, 2, 6)
    np.testing.assert_array_equal(out[1, 0], pro_state_lvlh(pro, N_500KM, 200.0))


@settings(deadline=None)  # no timed tests: the machine may be loaded
@given(pro=pros, t=times)
def test_pro_from_state_round_trip(pro: Pro, t: float) -> None:
    s = pro_state_lvlh(pro, N_500KM, t)
    back = pro_from_state(s, N_500KM, t)
    for tt in (t, t + 1234.5):
        np.testing.assert_allclose(
            pro_state_lvlh(back, N_500KM, tt), pro_state_lvlh(pro, N_500KM, tt), atol=1e-9
        )
    assert back.rho_x_m == pytest.approx(pro.rho_x_m, abs=1e-9)
    assert back.rho_z_m == pytest.approx(pro.rho_z_m, abs=1e-9)
    assert back.rho_y_m == pytest.approx(pro.rho_y_m, abs=1e-9)
    assert 0.0 <= back.alpha_rad < 2 * math.pi and 0.0 <= back.beta_rad < 2 * math.pi
    if pro.rho_x_m > 1e-3:  # phases are defined only for a non-zero amplitude
        d_alpha = (back.alpha_rad - pro.alpha_rad + math.pi) % (2 * math.pi) - math.pi
        assert d_alpha == pytest.approx(0.0, abs=1e-8)


def test_pro_from_state_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="state_lvlh"):
        pro_from_state(np.zeros(5), N_500KM, 0.0)
    with pytest.raises(ValueError, match="state_lvlh"):
        pro_from_state(np.zeros((2, 6)), N_500KM, 0.0)
    with pytest.raises(ValueError, match="t_s"):
        pro_from_state(np.zeros(6), N_500KM, math.nan)


@given(state=rel_states)
def test_non_drift_free_state_drifts_by_the_analytic_amount(state: np.ndarray) -> None:
    after = hcw_propagate(state, N_500KM, T_500KM)
    drift = along_track_drift_per_orbit_m(state, N_500KM)
    assert after[1] - state[1] == pytest.approx(drift, abs=1e-8 * max(1.0, abs(drift)))
    # the radial and cross-track motion stays periodic
    np.testing.assert_allclose(after[[0, 2]], state[[0, 2]], atol=1e-9)


def test_drift_example_and_vectorisation() -> None:
    # 1 mm/s too fast along-track at x = 0: the deputy falls behind by 3 * 1e-3 * T per orbit.
    state = np.array([0.0, 0.0, 0.0, 0.0, 1e-3, 0.0])
    assert along_track_drift_per_orbit_m(state, N_500KM) == pytest.approx(-3e-3 * T_500KM)
    both = along_track_drift_per_orbit_m(np.stack([state, 2 * state]), N_500KM)
    np.testing.assert_allclose(both, [-3e-3 * T_500KM, -6e-3 * T_500KM])
    np.testing.assert_allclose(drift_free_vy_mps(np.array([1.0, -2.0]), 0.5), [-1.0, 2.0])


def test_default_pros_rule() -> None:
    assert default_pros(0) == ()
    (single,) = default_pros(1)
    assert single.rho_x_m == single.rho_z_m == 45.0
    five = default_pros(5)
    assert five == default_pros(5)  # deterministic
    np.testing.assert_allclose([p.alpha_rad for p in five], 2 * np.pi * np.arange(5) / 5)
    offsets = np.pi / 2 + 2 * np.pi * np.array([0, 1, 2, 0, 1]) / 3
    np.testing.assert_allclose([p.beta_rad - p.alpha_rad for p in five], offsets)
    np.testing.assert_allclose([p.rho_x_m for p in five], [30.0, 37.5, 45.0, 52.5, 60.0])
    assert all(p.rho_y_m == 0.0 and p.rho_z_m == p.rho_x_m for p in five)
    # never closer to the target than rho_min, and pairwise separated over a whole orbit
    ts = np.linspace(0.0, T_500KM, 721)
    pos = np.stack([pro_state_lvlh(p, N_500KM, ts)[:, :3] for p in five])
    assert np.linalg.norm(pos, axis=-1).min() >= 30.0 - 1e-9
    for i in range(5):
        for j in range(i):
            assert np.linalg.norm(pos[i] - pos[j], axis=-1).min() > 5.0
    # several planes: the PRO planes' normals are not all parallel
    normals = [np.cross(pos[i][0], pos[i][180]) for i in range(3)]
    normals = [n / np.linalg.norm(n) for n in normals]
    assert abs(np.dot(normals[0], normals[1])) < 0.9 and abs(np.dot(normals[1], normals[2])) < 0.9
    for count in range(2, 13):  # never closer than 18 m for up to 12 agents
        many = default_pros(count)
        p = np.stack([pro_state_lvlh(q, N_500KM, ts)[:, :3] for q in many])
        d = min(np.linalg.norm(p[i] - p[j], axis=-1).min() for i in range(count) for j in range(i))
        assert d > 18.0


@pytest.mark.parametrize("bad", [-1, 2.5, True, "3"])
def test_default_pros_rejects_bad_count(bad: object) -> None:
    with pytest.raises(ValueError, match="count"):
        default_pros(bad)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# chief orbit and LVLH <-> ECI


def test_circular_chief_state() -> None:
    inc = math.radians(45.0)
    s = circular_chief_state_eci(500e3, inc)
    r, v = s[:3], s[3:]
    assert np.linalg.norm(r) == pytest.approx(R_EARTH_M + 500e3, rel=1e-15)
    assert np.linalg.norm(v) == pytest.approx(math.sqrt(MU_EARTH_M3_S2 / (R_EARTH_M + 500e3)))
    assert r @ v == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(r / np.linalg.norm(r), [1.0, 0.0, 0.0], atol=1e-15)
    h = np.cross(r, v)
    assert math.acos(h[2] / np.linalg.norm(h)) == pytest.approx(inc, abs=1e-12)
    s2 = circular_chief_state_eci(500e3, inc, raan_rad=0.3, arg_lat_rad=1.0)
    h2 = np.cross(s2[:3], s2[3:])
    node = np.cross([0.0, 0.0, 1.0], h2)
    assert math.atan2(node[1], node[0]) == pytest.approx(0.3, abs=1e-12)
    assert math.asin(s2[2] / np.linalg.norm(s2[:3])) == pytest.approx(
        math.asin(math.sin(inc) * math.sin(1.0)), abs=1e-12
    )
    with pytest.raises(ValueError, match="inclination_rad"):
        circular_chief_state_eci(500e3, math.nan)


def eccentric_chief(e: float = 0.1, nu: float = 0.7) -> np.ndarray:
    """A Keplerian chief state (perigee 6878 km, true anomaly ``nu``) tilted out of the xy plane."""
    rp = R_EARTH_M + 500e3
    p = rp * (1 + e)
    r = p / (1 + e * math.cos(nu))
    pos_pf = r * np.array([math.cos(nu), math.sin(nu), 0.0])
    vel_pf = math.sqrt(MU_EARTH_M3_S2 / p) * np.array([-math.sin(nu), e + math.cos(nu), 0.0])
    c, s = math.cos(0.8), math.sin(0.8)
    rot = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    return np.concatenate([rot @ pos_pf, rot @ vel_pf])


@pytest.mark.parametrize(
    "chief", [circular_chief_state_eci(500e3, 0.785), eccentric_chief()], ids=["circ", "ecc"]
)
def test_lvlh_matrix_is_a_rotation(chief: np.ndarray) -> None:
    m = lvlh_from_eci_matrix(chief)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(m) == pytest.approx(1.0)
    np.testing.assert_allclose(m[0], chief[:3] / np.linalg.norm(chief[:3]))
    h = np.cross(chief[:3], chief[3:])
    np.testing.assert_allclose(m[2], h / np.linalg.norm(h))
    assert m[1] @ chief[3:] > 0  # along-track points along the velocity


@settings(max_examples=50)
@given(rel=rel_states, u=angles, inc=st.floats(0.01, 3.1), e=st.floats(0.0, 0.3))
def test_lvlh_eci_round_trip(rel: np.ndarray, u: float, inc: float, e: float) -> None:
    chief = eccentric_chief(e, u) if e > 0 else circular_chief_state_eci(500e3, inc, 0.2, u)
    dep = deputy_state_eci_from_lvlh(chief, rel)
    np.testing.assert_allclose(rel_state_lvlh_from_eci(chief, dep), rel, atol=1e-6)
    off = eci_offset_from_rel_state_lvlh(chief, rel)
    np.testing.assert_allclose(rel_state_lvlh_from_eci_offset(chief, off), rel, atol=1e-12)
    np.testing.assert_allclose(dep - chief, off, atol=1e-6)
    # and the other way round, from ECI
    back = deputy_state_eci_from_lvlh(chief, rel_state_lvlh_from_eci(chief, dep))
    np.testing.assert_allclose(back, dep, rtol=0, atol=1e-6)


def test_lvlh_conversions_broadcast() -> None:
    chief = circular_chief_state_eci(500e3, 0.785)
    rels = np.array([pro_state_lvlh(p, N_500KM, 0.0) for p in default_pros(4)])
    deps = deputy_state_eci_from_lvlh(chief, rels)
    assert deps.shape == (4, 6)
    for i in range(4):
        np.testing.assert_array_equal(deps[i], deputy_state_eci_from_lvlh(chief, rels[i]))
    chiefs = np.stack([chief, eccentric_chief()])
    assert lvlh_from_eci_matrix(chiefs).shape == (2, 3, 3)
    both = rel_state_lvlh_from_eci(chiefs, deputy_state_eci_from_lvlh(chiefs, rels[:2]))
    np.testing.assert_allclose(both, rels[:2], atol=1e-6)


def test_rotating_frame_velocity_is_the_derivative_of_lvlh_position() -> None:
    """The transport term: rho_dot from the conversion equals d(rho)/dt of the LVLH position.

    Chief and deputy are propagated as point masses (Keplerian, eccentric chief, e = 0.1) for
    +-1 s; a central difference of the LVLH position must match the converted velocity.
    """
    chief = eccentric_chief(0.1, 0.7)
    rel = np.array([40.0, -80.0, 25.0, 0.05, -0.02, 0.03])
    dep = deputy_state_eci_from_lvlh(chief, rel)

    def two_body(_t: float, y: np.ndarray) -> np.ndarray:
        s = y.reshape(2, 6)
        r = s[:, :3]
        a = -MU_EARTH_M3_S2 * r / np.linalg.norm(r, axis=1, keepdims=True) ** 3
        return np.concatenate([s[:, 3:], a], axis=1).ravel()

    h = 1.0
    y0 = np.concatenate([chief, dep])
    rho = []
    for t_end in (-h, h):
        sol = solve_ivp(two_body, (0, t_end), y0, method="DOP853", rtol=1e-13, atol=1e-10)
        c, d = sol.y[:6, -1], sol.y[6:, -1]
        rho.append(rel_state_lvlh_from_eci(c, d)[:3])
    rho_dot_fd = (rho[1] - rho[0]) / (2 * h)
    np.testing.assert_allclose(rho_dot_fd, rel[3:], atol=1e-7)


def test_conversions_reject_bad_input() -> None:
    chief = circular_chief_state_eci(500e3, 0.785)
    with pytest.raises(ValueError, match="chief_state_eci"):
        lvlh_from_eci_matrix(np.r_[chief[:5], math.nan])
    with pytest.raises(ValueError, match="chief_state_eci"):
        lvlh_from_eci_matrix(np.r_[chief[:3], chief[:3]])  # velocity parallel to position
    with pytest.raises(ValueError, match="deputy_state_eci"):
        rel_state_lvlh_from_eci(chief, np.zeros(4))
    with pytest.raises(ValueError, match="rel_state_lvlh"):
        deputy_state_eci_from_lvlh(chief, [0, 0, math.inf, 0, 0, 0])


def test_vectorised_pro_positions_equal_the_per_pro_states_bit_for_bit() -> None:
    """The one-pass positions of every PRO are the scalar function's, to the last bit (the model's
    results must not change with how many agents a query batches)."""
    pros = tuple(default_pros(7))
    table = pro_table(pros)
    for t_s in np.linspace(0.0, 2 * T_500KM, 997):
        got = pro_positions_lvlh_m(table, N_500KM, float(t_s))
        want = np.array([pro_state_lvlh(p, N_500KM, float(t_s))[:3] for p in pros])
        assert np.array_equal(got, want)
