"""Relative-orbit geometry: HCW dynamics, passive relative orbits (PROs), LVLH <-> ECI.

Frames: LVLH / Hill frame of a circular chief, x radial (outward), y along-track, z cross-track
(orbit normal). State vectors are ``[x, y, z, vx, vy, vz]`` in metres and metres per second.
ECI is the Earth-centred inertial frame (z along the Earth's spin axis, used by the J2 term).

Every function takes ``(6,)`` or ``(..., 6)`` arrays and broadcasts over the leading axes; inputs
are validated (finite numbers, right shape) and bad input raises ``ValueError`` naming the
argument. Formulas follow Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed.,
§6.8 (Clohessy-Wiltshire / Hill equations) and Alfriend et al., *Spacecraft Formation Flying*
(2010), ch. 4-5 (PROs, rotating-frame kinematics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

MU_EARTH_M3_S2 = 3.986004418e14
R_EARTH_M = 6378137.0
J2_EARTH = 1.08262668e-3

FloatArray = NDArray[np.float64]

__all__ = [
    "J2_EARTH",
    "MU_EARTH_M3_S2",
    "R_EARTH_M",
    "Pro",
    "along_track_drift_per_orbit_m",
    "circular_chief_state_eci",
    "default_pros",
    "deputy_state_eci_from_lvlh",
    "drift_free_vy_mps",
    "eci_offset_from_rel_state_lvlh",
    "hcw_propagate",
    "hcw_stm",
    "lvlh_from_eci_matrix",
    "mean_motion_rad_s",
    "orbital_period_s",
    "pro_from_state",
    "pro_positions_lvlh_m",
    "pro_state_lvlh",
    "pro_table",
    "rel_state_lvlh_from_eci",
    "rel_state_lvlh_from_eci_offset",
]


@dataclass(frozen=True, kw_only=True)
class Pro:
    """A drift-free passive relative orbit in the LVLH frame (docs/design.md#dynamics).

    ``x = rho_x sin(n t + alpha)``, ``y = rho_y + 2 rho_x cos(n t + alpha)``,
    ``z = rho_z sin(n t + beta)``.
    """

    rho_x_m: float
    rho_y_m: float
    rho_z_m: float
    alpha_rad: float
    beta_rad: float


# --------------------------------------------------------------------------------------------
# validation helpers


def finite_scalar(value: float, name: str) -> float:
    """``value`` as a finite float; ``ValueError`` naming ``name`` if it is not a real number
    or not finite (the one check of the orbit model and the truth propagator)."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real number, got {value!r}") from exc
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out!r}")
    return out


def _positive_scalar(value: float, name: str) -> float:
    out = finite_scalar(value, name)
    if out <= 0.0:
        raise ValueError(f"{name} must be > 0, got {out!r}")
    return out


def _finite_array(value: ArrayLike, name: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of real numbers") from exc
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite numbers (got NaN or inf)")
    return arr


def _state_array(value: ArrayLike, name: str, *, single: bool = False) -> FloatArray:
    arr = _finite_array(value, name)
    if arr.ndim == 0 or arr.shape[-1] != 6 or (single and arr.shape != (6,)):
        want = "(6,)" if single else "(..., 6)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


# --------------------------------------------------------------------------------------------
# circular orbit basics


def mean_motion_rad_s(altitude_m: float) -> float:
    """Mean motion of a circular orbit around a point-mass Earth.

    ``n = sqrt(mu / (R_earth + h)^3)`` (Kepler's third law); 500 km gives 1.1068e-3 rad/s.

    Args:
        altitude_m: altitude above ``R_EARTH_M`` [m]; the radius ``R_EARTH_M + altitude_m``
            must be > 0.

    Returns:
        Mean motion [rad/s].
    """
    h = finite_scalar(altitude_m, "altitude_m")
    radius_m = R_EARTH_M + h
    if radius_m <= 0.0:
        raise ValueError(
            f"altitude_m must be > -R_EARTH_M ({-R_EARTH_M} m) so that the orbit radius is "
            f"positive, got {h!r}"
        )
    return math.sqrt(MU_EARTH_M3_S2 / radius_m**3)


def orbital_period_s(n_rad_s: float) -> float:
    """Orbital period ``T = 2 pi / n`` [s] for a mean motion ``n_rad_s`` > 0 [rad/s]."""
    n = _positive_scalar(n_rad_s, "n_rad_s")
    return 2.0 * math.pi / n


# --------------------------------------------------------------------------------------------
# Clohessy-Wiltshire (HCW) dynamics


def hcw_stm(n_rad_s: float, dt_s: float | ArrayLike) -> FloatArray:
    """Clohessy-Wiltshire state-transition matrix ``Phi(dt)`` in LVLH.

    ``state(t0 + dt) = Phi(dt) @ state(t0)`` for ``[x, y, z, vx, vy, vz]`` (x radial, y
    along-track, z cross-track); Vallado (2013) eq. 6-66, with ``c = cos(n dt)``,
    ``s = sin(n dt)``.

    Args:
        n_rad_s: chief mean motion [rad/s], > 0.
        dt_s: time step [s], scalar or array of any shape (negative steps propagate backwards).

    Returns:
        ``(6, 6)`` for a scalar ``dt_s``, otherwise ``dt_s.shape + (6, 6)``.
    """
    n = _positive_scalar(n_rad_s, "n_rad_s")
    dt = _finite_array(dt_s, "dt_s")
    nt = n * dt
    c = np.cos(nt)
    s = np.sin(nt)
    phi = np.zeros(dt.shape + (6, 6))
    # radial
    phi[..., 0, 0] = 4.0 - 3.0 * c
    phi[..., 0, 3] = s / n
    phi[..., 0, 4] = 2.0 * (1.0 - c) / n
    # along-track
    phi[..., 1, 0] = 6.0 * (s - nt)
    phi[..., 1, 1] = 1.0
    phi[..., 1, 3] = -2.0 * (1.0 - c) / n
    phi[..., 1, 4] = (4.0 * s - 3.0 * nt) / n
    # cross-track
    phi[..., 2, 2] = c
    phi[..., 2, 5] = s / n
    # radial velocity
    phi[..., 3, 0] = 3.0 * n * s
    phi[..., 3, 3] = c
    phi[..., 3, 4] = 2.0 * s
    # along-track velocity
    phi[..., 4, 0] = -6.0 * n * (1.0 - c)
    phi[..., 4, 3] = -2.0 * s
    phi[..., 4, 4] = 4.0 * c - 3.0
    # cross-track velocity
    phi[..., 5, 2] = -n * s
    phi[..., 5, 5] = c
    return phi


def hcw_propagate(state_lvlh: ArrayLike, n_rad_s: float, dt_s: float | ArrayLike) -> FloatArray:
    """Propagate LVLH relative states with the HCW state-transition matrix (:func:`hcw_stm`).

    Args:
        state_lvlh: ``(..., 6)`` relative state(s) ``[m, m/s]`` in LVLH at ``t0``.
        n_rad_s: chief mean motion [rad/s].
        dt_s: time step(s) [s]; its shape broadcasts against ``state_lvlh.shape[:-1]``
            (e.g. a ``(6,)`` state with a ``(T,)`` array of steps gives ``(T, 6)``).

    Returns:
        ``(..., 6)`` relative states at ``t0 + dt_s``.
    """
    state = _state_array(state_lvlh, "state_lvlh")
    phi = hcw_stm(n_rad_s, dt_s)
    return np.matmul(phi, state[..., None])[..., 0]


# --------------------------------------------------------------------------------------------
# passive relative orbits


def pro_table(pros: tuple[Pro, ...]) -> FloatArray:
    """(N, 5) ``[rho_x, rho_y, rho_z, alpha, beta]`` of N PROs (for :func:`pro_positions_lvlh_m`)."""
    table = np.array(
        [[p.rho_x_m, p.rho_y_m, p.rho_z_m, p.alpha_rad, p.beta_rad] for p in pros], dtype=float
    ).reshape(-1, 5)
    if not np.all(np.isfinite(table)):
        raise ValueError("pros must hold finite numbers")
    return table


def pro_positions_lvlh_m(table: FloatArray, n_rad_s: float, t_s: float) -> FloatArray:
    """(N, 3) LVLH positions at one time ``t_s`` [s] of the N PROs in ``table`` (:func:`pro_table`).

    Row ``i`` equals ``pro_state_lvlh(pros[i], n_rad_s, t_s)[:3]`` bit for bit: the same
    operations in the same order, elementwise (numpy's sin/cos give the same bits on an array as
    on its elements; tested).
    """
    nt = _positive_scalar(n_rad_s, "n_rad_s") * finite_scalar(t_s, "t_s")
    rx = table[:, 0]
    th = nt + table[:, 3]
    out = np.empty((table.shape[0], 3))
    out[:, 0] = rx * np.sin(th)
    out[:, 1] = table[:, 1] + 2.0 * rx * np.cos(th)
    out[:, 2] = table[:, 2] * np.sin(nt + table[:, 4])
    return out


def pro_state_lvlh(pro: Pro, n_rad_s: float, t_s: float | ArrayLike) -> FloatArray:
    """LVLH state of a drift-free PRO (docs/design.md#dynamics), the bounded HCW solution.

    ``x = rx sin(th)``, ``y = ry + 2 rx cos(th)``, ``z = rz sin(ph)``,
    ``vx = n rx cos(th)``, ``vy = -2 n rx sin(th)``, ``vz = n rz cos(ph)``,
    with ``th = n t + alpha`` and ``ph = n t + beta``.

    Args:
        pro: the relative orbit.
        n_rad_s: chief mean motion [rad/s].
        t_s: time(s) since the PRO epoch [s], scalar or array.

    Returns:
        ``(6,)`` for a scalar ``t_s``, otherwise ``t_s.shape + (6,)``.
    """
    n = _positive_scalar(n_rad_s, "n_rad_s")
    t = _finite_array(t_s, "t_s")
    rx = finite_scalar(pro.rho_x_m, "pro.rho_x_m")
    ry = finite_scalar(pro.rho_y_m, "pro.rho_y_m")
    rz = finite_scalar(pro.rho_z_m, "pro.rho_z_m")
    th = n * t + finite_scalar(pro.alpha_rad, "pro.alpha_rad")
    ph = n * t + finite_scalar(pro.beta_rad, "pro.beta_rad")
    sth, cth = np.sin(th), np.cos(th)
    out = np.empty(t.shape + (6,))
    out[..., 0] = rx * sth
    out[..., 1] = ry + 2.0 * rx * cth
    out[..., 2] = rz * np.sin(ph)
    out[..., 3] = n * rx * cth
    out[..., 4] = -2.0 * n * rx * sth
    out[..., 5] = n * rz * np.cos(ph)
    return out


def pro_from_state(state_lvlh: ArrayLike, n_rad_s: float, t_s: float) -> Pro:
    """The PRO through an LVLH state at time ``t_s`` (inverse of :func:`pro_state_lvlh`).

    ``rho_x = hypot(x, vx/n)``, ``alpha = atan2(x, vx/n) - n t``, ``rho_y = y - 2 vx/n``,
    ``rho_z = hypot(z, vz/n)``, ``beta = atan2(z, vz/n) - n t``. The along-track velocity is
    not used: the result is the drift-free PRO through the state's position and its radial
    and cross-track velocities (it equals the state exactly when ``vy = -2 n x``).
    Amplitudes are >= 0 and phases are wrapped to ``[0, 2 pi)``.

    Args:
        state_lvlh: ``(6,)`` LVLH state ``[m, m/s]``.
        n_rad_s: chief mean motion [rad/s].
        t_s: time of the state since the PRO epoch [s].
    """
    x, y, z, vx, _vy, vz = _state_array(state_lvlh, "state_lvlh", single=True)
    n = _positive_scalar(n_rad_s, "n_rad_s")
    nt = n * finite_scalar(t_s, "t_s")
    return Pro(
        rho_x_m=math.hypot(x, vx / n),
        rho_y_m=float(y - 2.0 * vx / n),
        rho_z_m=math.hypot(z, vz / n),
        alpha_rad=_wrap_2pi(math.atan2(x, vx / n) - nt),
        beta_rad=_wrap_2pi(math.atan2(z, vz / n) - nt),
    )


def _wrap_2pi(angle_rad: float) -> float:
    """``angle`` wrapped to ``[0, 2 pi)`` (``%`` alone can return ``2 pi`` for tiny negatives)."""
    out = float(angle_rad) % (2.0 * math.pi)
    return 0.0 if out >= 2.0 * math.pi else out


def drift_free_vy_mps(x_m: float | ArrayLike, n_rad_s: float) -> FloatArray | float:
    """Along-track velocity that cancels the HCW secular drift: ``vy = -2 n x`` [m/s].

    Args:
        x_m: radial offset(s) [m], scalar or array.
        n_rad_s: chief mean motion [rad/s].
    """
    n = _positive_scalar(n_rad_s, "n_rad_s")
    out = -2.0 * n * _finite_array(x_m, "x_m")
    return float(out) if out.ndim == 0 else out


def along_track_drift_per_orbit_m(state_lvlh: ArrayLike, n_rad_s: float) -> FloatArray | float:
    """Secular along-track drift of an HCW relative orbit over one period ``T = 2 pi / n`` [m].

    From the secular terms of :func:`hcw_stm`: ``dy = -(6 n x0 + 3 vy0) T``; zero for a
    drift-free state (``vy0 = -2 n x0``).

    Args:
        state_lvlh: ``(..., 6)`` LVLH state(s) ``[m, m/s]``.
        n_rad_s: chief mean motion [rad/s].

    Returns:
        Drift per orbit [m], a float for a ``(6,)`` state, else shape ``state.shape[:-1]``.
    """
    state = _state_array(state_lvlh, "state_lvlh")
    n = _positive_scalar(n_rad_s, "n_rad_s")
    out = -(6.0 * n * state[..., 0] + 3.0 * state[..., 4]) * (2.0 * math.pi / n)
    return float(out) if out.ndim == 0 else out


def default_pros(
    count: int, *, rho_min_m: float = 30.0, rho_max_m: float = 60.0
) -> tuple[Pro, ...]:
    """A deterministic spread of ``count`` drift-free PROs for scenarios that give none.

    Rule, for agent ``i = 0 .. count-1``, with ``P = min(count, 3)`` planes and ``k = i mod P``:

    - ``alpha_i = 2 pi i / count`` (phases spread evenly over the orbit),
    - ``beta_i = alpha_i + pi/2 + 2 pi k / P`` (the cross-track phase offset picks the plane),
    - ``rho_x_i = rho_z_i`` spaced linearly from ``rho_min_m`` to ``rho_max_m``
      (the midpoint for ``count == 1``),
    - ``rho_y_i = 0`` (centred on the target).

    With ``delta = beta - alpha`` the PRO lies in the plane ``z = (rho_z/rho_x) cos(delta) x +
    (rho_z / (2 rho_x)) sin(delta) y``: offsets ``pi/2, 7pi/6, 11pi/6`` give three planes whose
    normals are spread 120 deg apart around the cross-track axis, so the swarm sees the target
    from above, below and both sides of the orbital plane (the former rule put every agent in
    one plane and left a band of the target unseen). The range to the target stays in
    ``[rho, sqrt(5 + 1) rho]``; agents stay >= 18 m apart for up to 12 agents on 30-60 m
    (tests/test_orbits.py).

    Args:
        count: number of agents, >= 0.
        rho_min_m, rho_max_m: amplitude range [m], ``0 < rho_min_m <= rho_max_m``.
    """
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
        raise ValueError(f"count must be an integer >= 0, got {count!r}")
    lo = _positive_scalar(rho_min_m, "rho_min_m")
    hi = _positive_scalar(rho_max_m, "rho_max_m")
    if hi < lo:
        raise ValueError(f"rho_max_m ({hi}) must be >= rho_min_m ({lo})")
    count = int(count)
    planes = max(min(count, 3), 1)
    pros = []
    for i in range(count):
        rho = 0.5 * (lo + hi) if count == 1 else lo + (hi - lo) * i / (count - 1)
        alpha = 2.0 * math.pi * i / count
        offset = math.pi / 2 + 2.0 * math.pi * (i % planes) / planes
        pros.append(
            Pro(rho_x_m=rho, rho_y_m=0.0, rho_z_m=rho, alpha_rad=alpha, beta_rad=alpha + offset)
        )
    return tuple(pros)


# --------------------------------------------------------------------------------------------
# chief orbit and LVLH <-> ECI


def circular_chief_state_eci(
    altitude_m: float,
    inclination_rad: float,
    raan_rad: float = 0.0,
    arg_lat_rad: float = 0.0,
) -> FloatArray:
    """ECI state of a chief on a circular orbit around a point-mass Earth.

    ``r = R3(raan) R1(i) [r cos u, r sin u, 0]``, ``v = sqrt(mu/r) R3(raan) R1(i) [-sin u, cos u,
    0]`` with ``r = R_EARTH_M + altitude_m`` and argument of latitude ``u`` (Vallado eq. 2-84,
    circular inclined case).

    Returns:
        ``(6,)`` ``[r_eci_m, v_eci_mps]``.
    """
    n = mean_motion_rad_s(altitude_m)
    r = R_EARTH_M + altitude_m
    inc = finite_scalar(inclination_rad, "inclination_rad")
    raan = finite_scalar(raan_rad, "raan_rad")
    u = finite_scalar(arg_lat_rad, "arg_lat_rad")
    cO, sO = math.cos(raan), math.sin(raan)
    ci, si = math.cos(inc), math.sin(inc)
    cu, su = math.cos(u), math.sin(u)
    p_hat = np.array([cO * cu - sO * su * ci, sO * cu + cO * su * ci, su * si])
    q_hat = np.array([-cO * su - sO * cu * ci, -sO * su + cO * cu * ci, cu * si])
    return np.concatenate([r * p_hat, (n * r) * q_hat])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Cross product over the last axis (``np.cross`` is slow for small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    c0 = a1 * b2 - a2 * b1
    out = np.empty(np.shape(c0) + (3,))
    out[..., 0] = c0
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _lvlh_basis(chief: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rows-are-axes LVLH matrix ``(..., 3, 3)`` and frame rate ``|h| / |r|^2`` ``(...)``."""
    if chief.shape == (6,):  # fast path on Python floats for the common single-chief case
        rx, ry, rz, vx, vy, vz = chief.tolist()
        hx, hy, hz = ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx
        r2 = rx * rx + ry * ry + rz * rz
        h_norm = math.sqrt(hx * hx + hy * hy + hz * hz)
        r_norm = math.sqrt(r2)
        ax, ay, az = rx / r_norm, ry / r_norm, rz / r_norm
        cx, cy, cz = hx / h_norm, hy / h_norm, hz / h_norm
        m1 = np.array(
            [[ax, ay, az], [cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax], [cx, cy, cz]]
        )
        return m1, np.asarray(h_norm / r2, dtype=np.float64)
    r = chief[..., :3]
    h = _cross(r, chief[..., 3:])
    r2 = np.sum(r * r, axis=-1)
    h_norm = np.sqrt(np.sum(h * h, axis=-1))
    m = np.empty(np.shape(r2) + (3, 3))
    m[..., 0, :] = r / np.sqrt(r2)[..., None]
    m[..., 2, :] = h / h_norm[..., None]
    m[..., 1, :] = _cross(m[..., 2, :], m[..., 0, :])
    return m, h_norm / r2


def _chief_array(chief_state_eci: ArrayLike) -> FloatArray:
    chief = _state_array(chief_state_eci, "chief_state_eci")
    r_norm = np.linalg.norm(chief[..., :3], axis=-1)
    h_norm = np.linalg.norm(_cross(chief[..., :3], chief[..., 3:]), axis=-1)
    if np.any(r_norm <= 0.0) or np.any(h_norm <= 1e-9 * r_norm * np.linalg.norm(chief[..., 3:])):
        raise ValueError(
            "chief_state_eci must have a non-zero position and a velocity not parallel to it "
            "(the LVLH frame is undefined otherwise)"
        )
    return chief


def lvlh_from_eci_matrix(chief_state_eci: ArrayLike) -> FloatArray:
    """Rotation matrix from ECI to the chief's LVLH frame.

    Rows are the LVLH axes in ECI: ``x = r/|r|``, ``z = h/|h|`` with ``h = r x v``,
    ``y = z x x``; so ``v_lvlh = M @ v_eci``.

    Args:
        chief_state_eci: ``(6,)`` (or ``(..., 6)``) chief ECI state ``[m, m/s]``.

    Returns:
        ``(3, 3)`` (or ``(..., 3, 3)``).
    """
    return _lvlh_basis(_chief_array(chief_state_eci))[0]


def _rel_from_offset(chief: FloatArray, offset: FloatArray) -> FloatArray:
    """``rho = M dr``, ``rho_dot = M dv - omega x rho`` (no validation)."""
    m, w = _lvlh_basis(chief)
    if chief.ndim == 1:
        rho = offset[..., :3] @ m.T
        dv = offset[..., 3:] @ m.T
        out = np.empty(offset.shape)
    else:
        rho = np.einsum("...ij,...j->...i", m, offset[..., :3])
        dv = np.einsum("...ij,...j->...i", m, offset[..., 3:])
        out = np.empty(np.broadcast_shapes(rho.shape, dv.shape)[:-1] + (6,))
    out[..., :3] = rho
    # omega x rho = w (-rho_y, rho_x, 0) with omega = (0, 0, w) in LVLH
    out[..., 3] = dv[..., 0] + w * rho[..., 1]
    out[..., 4] = dv[..., 1] - w * rho[..., 0]
    out[..., 5] = dv[..., 2]
    return out


def _offset_from_rel(chief: FloatArray, rel: FloatArray) -> FloatArray:
    """``dr = M^T rho``, ``dv = M^T (rho_dot + omega x rho)`` (no validation)."""
    m, w = _lvlh_basis(chief)
    rho = rel[..., :3]
    v_in = np.empty(np.broadcast_shapes(rel.shape[:-1], w.shape) + (3,))
    v_in[..., 0] = rel[..., 3] - w * rho[..., 1]
    v_in[..., 1] = rel[..., 4] + w * rho[..., 0]
    v_in[..., 2] = rel[..., 5]
    dr = np.einsum("...ji,...j->...i", m, rho)
    dv = np.einsum("...ji,...j->...i", m, v_in)
    out = np.empty(np.broadcast_shapes(dr.shape, dv.shape)[:-1] + (6,))
    out[..., :3] = dr
    out[..., 3:] = dv
    return out


def rel_state_lvlh_from_eci_offset(chief_state_eci: ArrayLike, offset_eci: ArrayLike) -> FloatArray:
    """LVLH relative state from the deputy's ECI offset ``deputy - chief``.

    ``rho = M dr``, ``rho_dot = M dv - omega x rho`` with ``M`` = :func:`lvlh_from_eci_matrix`
    and ``omega = (0, 0, |h|/|r|^2)`` in LVLH (transport theorem; Alfriend et al. 2010
    eq. 4.6). ``|h|/|r|^2`` is the chief's true-anomaly rate, exact for any Keplerian chief
    orbit (circular or not); a perturbed chief also rotates its LVLH frame about x at
    ``|r| a_h / |h|`` (``a_h``: out-of-plane perturbing acceleration), which is neglected
    (about 1e-6 rad/s for J2 at 500 km, zero at the nodes).

    Args:
        chief_state_eci: ``(6,)`` or ``(..., 6)`` chief ECI state ``[m, m/s]``.
        offset_eci: ``(..., 6)`` deputy minus chief, ECI ``[m, m/s]``.

    Returns:
        ``(..., 6)`` LVLH relative state.
    """
    chief = _chief_array(chief_state_eci)
    offset = _state_array(offset_eci, "offset_eci")
    return _rel_from_offset(chief, offset)


def eci_offset_from_rel_state_lvlh(
    chief_state_eci: ArrayLike, rel_state_lvlh: ArrayLike
) -> FloatArray:
    """Deputy's ECI offset ``deputy - chief`` from its LVLH relative state.

    Inverse of :func:`rel_state_lvlh_from_eci_offset`: ``dr = M^T rho``,
    ``dv = M^T (rho_dot + omega x rho)``. Avoids adding the 7e6 m chief position, so the
    offset keeps full precision.

    Args:
        chief_state_eci: ``(6,)`` or ``(..., 6)`` chief ECI state ``[m, m/s]``.
        rel_state_lvlh: ``(..., 6)`` LVLH relative state ``[m, m/s]``.

    Returns:
        ``(..., 6)`` ECI offset.
    """
    chief = _chief_array(chief_state_eci)
    rel = _state_array(rel_state_lvlh, "rel_state_lvlh")
    return _offset_from_rel(chief, rel)


def rel_state_lvlh_from_eci(chief_state_eci: ArrayLike, deputy_state_eci: ArrayLike) -> FloatArray:
    """LVLH relative state of deputies from ECI states (with the rotating-frame term).

    See :func:`rel_state_lvlh_from_eci_offset` for the formula and frame-rate convention.

    Args:
        chief_state_eci: ``(6,)`` (or ``(..., 6)``) chief ECI state ``[m, m/s]``.
        deputy_state_eci: ``(..., 6)`` deputy ECI state(s) ``[m, m/s]``.

    Returns:
        ``(..., 6)`` LVLH relative state(s) ``[m, m/s]``.
    """
    chief = _chief_array(chief_state_eci)
    deputy = _state_array(deputy_state_eci, "deputy_state_eci")
    return _rel_from_offset(chief, deputy - chief)


def deputy_state_eci_from_lvlh(chief_state_eci: ArrayLike, rel_state_lvlh: ArrayLike) -> FloatArray:
    """ECI state of deputies from LVLH relative states (inverse of
    :func:`rel_state_lvlh_from_eci`).

    ``r_d = r_c + M^T rho``, ``v_d = v_c + M^T (rho_dot + omega x rho)``.

    Args:
        chief_state_eci: ``(6,)`` (or ``(..., 6)``) chief ECI state ``[m, m/s]``.
        rel_state_lvlh: ``(..., 6)`` LVLH relative state(s) ``[m, m/s]``.

    Returns:
        ``(..., 6)`` deputy ECI state(s) ``[m, m/s]``.
    """
    chief = _chief_array(chief_state_eci)
    rel = _state_array(rel_state_lvlh, "rel_state_lvlh")
    return chief + _offset_from_rel(chief, rel)
