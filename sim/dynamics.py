"""Truth orbital dynamics of the chief (target) and the deputies (observers).

Three models (docs/design.md#dynamics):

- ``"hcw"``: the Clohessy-Wiltshire state-transition matrix, applied exactly; the chief moves on
  its circular orbit analytically.
- ``"two_body"``: point-mass Earth, integrated numerically.
- ``"j2"``: point-mass Earth plus the zonal J2 term, integrated numerically.

For the numerical models the chief is integrated in ECI together with each deputy's ECI *offset*
from the chief (``dr = r_d - r_c``, ``dv = v_d - v_c``, ``d(dv)/dt = a(r_c + dr) - a(r_c)``), so
metre-level relative motion is not lost in the cancellation of 7e6 m positions. The point-mass
part of the differential acceleration uses Battin's ``f(q)`` form, which has no cancellation.

Integration uses scipy's DOP853 stepper (the method behind ``solve_ivp(method="DOP853")``) with
tight tolerances, stepping on its own adaptive grid and evaluating each step's dense output at
the requested times. The step grid depends only on the initial state and on the times of applied
impulses (where the integration restarts), never on how ``advance_to`` calls are chunked, so the
results are deterministic and independent of the tick size.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import DOP853

# The unchecked LVLH kernels of inspection.orbits are used on the per-tick path (inputs here are
# validated once, in the constructor); the public wrappers add ~10 us of checks per call.
from swarm_fdir.inspection.orbits import (
    J2_EARTH,
    MU_EARTH_M3_S2,
    R_EARTH_M,
    _lvlh_basis,
    _offset_from_rel,
    _rel_from_offset,
    finite_scalar,
    hcw_propagate,
)

FloatArray = NDArray[np.float64]

MODELS = ("hcw", "two_body", "j2")

# Integrator tolerances. The error norm is an RMS over all components, so atol is per component:
# chief position/velocity and deputy offset position/velocity.
_RTOL = 1e-12
_ATOL_CHIEF_POS_M = 1e-6
_ATOL_CHIEF_VEL_MPS = 1e-9
_ATOL_OFFSET_POS_M = 1e-9
_ATOL_OFFSET_VEL_MPS = 1e-12
_CIRCULAR_REL_TOL = 1e-6


def j2_accel_eci_mps2(pos_eci_m: FloatArray) -> FloatArray:
    """Zonal J2 perturbing acceleration in ECI [m/s^2] for positions ``(..., 3)`` [m].

    ``a = -(3/2) J2 mu R^2 / r^5 [x (1 - 5 z^2/r^2), y (1 - 5 z^2/r^2), z (3 - 5 z^2/r^2)]``
    (Vallado 2013 eq. 8-31, ECI z along the spin axis).
    """
    r2 = np.sum(pos_eci_m * pos_eci_m, axis=-1, keepdims=True)
    r = np.sqrt(r2)
    z2_r2 = pos_eci_m[..., 2:3] ** 2 / r2
    k = -1.5 * J2_EARTH * MU_EARTH_M3_S2 * R_EARTH_M**2 / (r2 * r2 * r)
    factor = np.concatenate([1.0 - 5.0 * z2_r2, 1.0 - 5.0 * z2_r2, 3.0 - 5.0 * z2_r2], axis=-1)
    return k * pos_eci_m * factor


def point_mass_accel_difference_mps2(
    pos_chief_eci_m: FloatArray, dpos_eci_m: FloatArray
) -> FloatArray:
    """``a(r_c + dr) - a(r_c)`` for a point-mass Earth without cancellation [m/s^2].

    ``-mu / |r_d|^3 (dr + f(q) r_c)`` with ``q = dr.(2 r_c + dr) / |r_c|^2`` and
    ``f(q) = 1 - (1 + q)^{3/2} = -q (3 + 3 q + q^2) / (1 + (1 + q)^{3/2})`` (Battin 1999,
    §8.4, eq. 8.59-8.60).

    Args:
        pos_chief_eci_m: ``(3,)`` chief position.
        dpos_eci_m: ``(N, 3)`` deputy offsets.

    Returns:
        ``(N, 3)``.
    """
    rc2 = pos_chief_eci_m @ pos_chief_eci_m
    q = (dpos_eci_m @ (2.0 * pos_chief_eci_m) + np.sum(dpos_eci_m * dpos_eci_m, axis=-1)) / rc2
    s = 1.0 + q
    f = -q * (3.0 + 3.0 * q + q * q) / (1.0 + s * np.sqrt(s))
    rd3 = (rc2 * s) ** 1.5
    return -(MU_EARTH_M3_S2 / rd3)[:, None] * (dpos_eci_m + f[:, None] * pos_chief_eci_m)


def _check_state(value: ArrayLike, name: str, shape_desc: str, ndim: int) -> FloatArray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of real numbers") from exc
    if arr.ndim != ndim or arr.shape[-1] != 6:
        raise ValueError(f"{name} must have shape {shape_desc}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite numbers (got NaN or inf)")
    return arr


class TruthPropagator:
    """Truth propagation of a chief and ``N`` deputies.

    Args:
        model: ``"hcw"``, ``"two_body"`` or ``"j2"``.
        chief_state_eci: ``(6,)`` chief ECI state at ``t0_s`` ``[m, m/s]``; for ``"hcw"`` it must be
            a circular orbit (e.g. :func:`inspection.orbits.circular_chief_state_eci`).
        rel_states_lvlh: ``(N, 6)`` deputies' LVLH relative states at ``t0_s`` ``[m, m/s]``
            (converted to ECI with the exact rotating-frame transformation).
        t0_s: initial time [s].

    Raises:
        ValueError: unknown model, bad shapes, non-finite numbers, non-circular chief for ``hcw``.
    """

    def __init__(
        self,
        model: str,
        chief_state_eci: ArrayLike,
        rel_states_lvlh: ArrayLike,
        *,
        t0_s: float = 0.0,
    ) -> None:
        if model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {model!r}")
        chief = _check_state(chief_state_eci, "chief_state_eci", "(6,)", 1)
        rel = _check_state(rel_states_lvlh, "rel_states_lvlh", "(N, 6)", 2)
        t0 = finite_scalar(t0_s, "t0_s")
        r_norm = float(np.linalg.norm(chief[:3]))
        h_norm = float(np.linalg.norm(np.cross(chief[:3], chief[3:])))
        if r_norm <= R_EARTH_M * 0.5 or h_norm <= 0.0:
            raise ValueError(
                "chief_state_eci must be an orbit (|r| well above zero, velocity not radial), "
                f"got |r| = {r_norm} m"
            )

        self._model = model
        self._n_deputies = rel.shape[0]
        self._t_s = t0
        self._cache_t_s: float | None = None
        self._cache_y: FloatArray | None = None

        if model == "hcw":
            v_circ = math.sqrt(MU_EARTH_M3_S2 / r_norm)
            speed = float(np.linalg.norm(chief[3:]))
            radial_speed = float(chief[:3] @ chief[3:]) / r_norm
            if (
                abs(speed - v_circ) > _CIRCULAR_REL_TOL * v_circ
                or abs(radial_speed) > _CIRCULAR_REL_TOL * v_circ
            ):
                raise ValueError(
                    "chief_state_eci must be a circular orbit for model 'hcw' "
                    f"(speed {speed:.6f} m/s vs circular {v_circ:.6f} m/s, "
                    f"radial speed {radial_speed:.3e} m/s)"
                )
            self._n_rad_s = math.sqrt(MU_EARTH_M3_S2 / r_norm**3)
            self._chief0 = chief
            self._chief_t0_s = t0
            self._epoch_s = t0
            self._rel_epoch = rel.copy()
        else:
            offsets = _offset_from_rel(chief, rel)
            y0 = np.concatenate([chief, offsets.ravel()])
            self._atol = np.concatenate(
                [
                    np.full(3, _ATOL_CHIEF_POS_M),
                    np.full(3, _ATOL_CHIEF_VEL_MPS),
                    np.tile(
                        np.r_[np.full(3, _ATOL_OFFSET_POS_M), np.full(3, _ATOL_OFFSET_VEL_MPS)],
                        self._n_deputies,
                    ),
                ]
            )
            self._j2 = model == "j2"
            self._start_solver(t0, y0)

    # ----------------------------------------------------------------------------------------
    # properties

    @property
    def model(self) -> str:
        """The dynamics model name."""
        return self._model

    @property
    def t_s(self) -> float:
        """Current time [s]."""
        return self._t_s

    @property
    def n_deputies(self) -> int:
        """Number of deputies ``N``."""
        return self._n_deputies

    # ----------------------------------------------------------------------------------------
    # numerical integration

    def _rhs(self, _t: float, y: FloatArray) -> FloatArray:
        rc = y[0:3]
        off = y[6:].reshape(-1, 6)
        dr = off[:, :3]
        rc2 = rc @ rc
        ac = -MU_EARTH_M3_S2 / (rc2 * math.sqrt(rc2)) * rc
        da = point_mass_accel_difference_mps2(rc, dr)
        if self._j2:
            aj_c = j2_accel_eci_mps2(rc)
            ac = ac + aj_c
            da = da + (j2_accel_eci_mps2(rc + dr) - aj_c)
        out = np.empty_like(y)
        out[0:3] = y[3:6]
        out[3:6] = ac
        dout = out[6:].reshape(-1, 6)
        dout[:, :3] = off[:, 3:]
        dout[:, 3:] = da
        return out

    def _start_solver(self, t0: float, y0: FloatArray) -> None:
        self._solver = DOP853(self._rhs, t0, y0, t_bound=math.inf, rtol=_RTOL, atol=self._atol)
        self._interp = None  # dense output of the solver's last step, built on demand
        self._cache_t_s = t0
        self._cache_y = y0.copy()

    def _y_now(self) -> FloatArray:
        """Integrator state at the current time (cached)."""
        if self._cache_t_s == self._t_s and self._cache_y is not None:
            return self._cache_y
        solver = self._solver
        if self._t_s == solver.t:
            y = solver.y.copy()
        else:
            if self._interp is None:
                self._interp = solver.dense_output()
            interp = self._interp
            assert interp is not None
            y = interp(self._t_s)
        self._cache_t_s = self._t_s
        self._cache_y = y
        return y

    # ----------------------------------------------------------------------------------------
    # public API

    def advance_to(self, t_s: float) -> None:
        """Advance the truth to time ``t_s`` [s] (``t_s >= self.t_s``; equal is a no-op).

        Raises:
            ValueError: ``t_s`` not finite or earlier than the current time.
            RuntimeError: the integrator failed.
        """
        t = finite_scalar(t_s, "t_s")
        if t < self._t_s:
            raise ValueError(
                f"t_s must not decrease (advance_to is monotone): got {t!r} < current {self._t_s!r}"
            )
        if t == self._t_s:
            return
        if self._model != "hcw":
            solver = self._solver
            while solver.t < t:
                message = solver.step()
                if solver.status == "failed":
                    raise RuntimeError(f"orbit integration failed at t = {solver.t} s: {message}")
                self._interp = None
        self._t_s = t

    def apply_delta_v_lvlh(self, index: int, dv_lvlh_mps: ArrayLike) -> None:
        """Apply an impulsive velocity change to deputy ``index`` at the current time.

        Args:
            index: deputy index, ``0 <= index < N``.
            dv_lvlh_mps: ``(3,)`` velocity change in the chief's LVLH axes [m/s] (the deputy's
                position is unchanged, so this is also its ECI velocity change rotated to LVLH).
        """
        if (
            isinstance(index, bool)
            or not isinstance(index, int | np.integer)
            or not 0 <= index < self._n_deputies
        ):
            raise ValueError(f"index must be an integer in [0, {self._n_deputies}), got {index!r}")
        try:
            dv = np.array(dv_lvlh_mps, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError("dv_lvlh_mps must be an array of real numbers") from exc
        if dv.shape != (3,):
            raise ValueError(f"dv_lvlh_mps must have shape (3,), got {dv.shape}")
        if not np.all(np.isfinite(dv)):
            raise ValueError("dv_lvlh_mps must contain only finite numbers (got NaN or inf)")
        i = int(index)
        if self._model == "hcw":
            rel = self.rel_states_lvlh()
            rel[i, 3:] += dv
            self._epoch_s = self._t_s
            self._rel_epoch = rel
            return
        y = self._y_now().copy()
        m, _ = _lvlh_basis(y[:6])
        y[6 + 6 * i + 3 : 6 + 6 * i + 6] += m.T @ dv
        self._start_solver(self._t_s, y)

    def chief_state_eci(self) -> FloatArray:
        """``(6,)`` chief ECI state at the current time ``[m, m/s]``."""
        if self._model == "hcw":
            dt = self._t_s - self._chief_t0_s
            nt = self._n_rad_s * dt
            c, s = math.cos(nt), math.sin(nt)
            r0, v0 = self._chief0[:3], self._chief0[3:]
            n = self._n_rad_s
            return np.concatenate([r0 * c + v0 * (s / n), -r0 * (n * s) + v0 * c])
        return self._y_now()[:6].copy()

    def rel_states_lvlh(self) -> FloatArray:
        """``(N, 6)`` deputies' LVLH relative states at the current time ``[m, m/s]``."""
        if self._model == "hcw":
            if self._n_deputies == 0:
                return np.zeros((0, 6))
            return hcw_propagate(self._rel_epoch, self._n_rad_s, self._t_s - self._epoch_s)
        y = self._y_now()
        return _rel_from_offset(y[:6], y[6:].reshape(-1, 6))

    def deputy_states_eci(self) -> FloatArray:
        """``(N, 6)`` deputies' ECI states at the current time ``[m, m/s]``."""
        if self._model == "hcw":
            chief = self.chief_state_eci()
            return chief + _offset_from_rel(chief, self.rel_states_lvlh())
        y = self._y_now()
        return y[:6] + y[6:].reshape(-1, 6)
