"""Minimum-fuel impulsive transfers in the HCW relative dynamics, with the safe set handled by
sequential convex programming (the paper's §2 "minimum fuel trajectory using sequential convex
programming"; docs/planning.md "Transfers").

Dynamics: between impulses the LVLH state follows the Clohessy-Wiltshire state-transition matrix
``Phi(dt)`` (``inspection.orbits.hcw_stm``); an impulse ``dv_k`` at ``t_k`` adds to the velocity, so
the state at ``t >= t_k`` is affine in the impulses::

    x(t) = Phi(t - t0) x0 + sum_{t_k <= t} Phi(t - t_k) B dv_k,      B = [0; I3].

The transfer problem (one or N agents at once, impulses at given times ``t_k``)::

    min   sum_i sum_k |dv_ik|_2                      (total delta-v: a second-order cone program)
    s.t.  x_i(t_f) = x_i^f                           (terminal state: on the target PRO)
          |p_i(t_j)| >= R_keep_out                   (at every path sample t_j)
          |p_i(t_j) - p_l(t_j)| >= d_min             (every pair)

The two non-convex constraints are replaced at each SCP iteration by the half-spaces tangent at
the previous iterate ``pbar``: ``a.p >= R`` with ``a = pbar/|pbar|`` (and ``e.(p_i - p_l) >= d``
with ``e`` the unit vector between the pair's previous positions). Any point of such a half-space
satisfies the original constraint, and the previous iterate satisfies the new half-space, so once
an iterate is feasible every later one is too and the cost never increases. Infeasibility of the
first linearisation (the start is the unconstrained optimum) is absorbed by slack variables with
an exact-penalty weight; a trust region ``|dv - dvbar|_inf <= r`` bounds each step. The bounds
are enforced at the path samples with the chord margin of :func:`chord_sag_m`, so the path between
samples stays outside too (to the curvature of the path over one sample step).

Solved with cvxpy and the Clarabel interior-point conic solver; the impulses are scaled to mm/s
inside the program (the response matrices are then O(1) at LEO mean motions). cvxpy is
imported by the solve alone (:func:`min_fuel_transfers`): every process imports this module
through the scenario's views, and only the ground and ``fdir plan`` solve (issue 38: the import
took ~0.6 s and ~50 MB of every agent, sim and comms process).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from swarm_fdir.inspection.orbits import hcw_stm

if TYPE_CHECKING:
    import cvxpy as cp

SCALE_MMPS = 1000.0
"""Program units: impulses in mm/s."""

PENALTY_PER_M = 1.0e3
"""Exact-penalty weight [mm/s per m of slack] on the linearised safe-set constraints."""


@dataclass(frozen=True, kw_only=True)
class TransferPlan:
    """The impulses of N agents (one SCP solve).

    Attributes:
        impulse_times_s: (K,) absolute impulse times [s].
        delta_v_lvlh_mps: (N, K, 3) impulses in LVLH [m/s].
        delta_v_mps: (N,) each agent's total ``sum_k |dv_k|`` [m/s].
        iterations: SCP iterations (0: no path constraint was needed or given).
        max_slack_m: the largest slack of the last linearised program [m] (0: feasible).
        status: the solver's status of the last program.
    """

    impulse_times_s: np.ndarray
    delta_v_lvlh_mps: np.ndarray
    delta_v_mps: np.ndarray
    iterations: int
    max_slack_m: float
    status: str

    @property
    def delta_v_total_mps(self) -> float:
        """``sum_i sum_k |dv_ik|`` [m/s]."""
        return float(self.delta_v_mps.sum())


def impulse_response(
    n_rad_s: float, t_eval_s: np.ndarray, impulse_times_s: np.ndarray
) -> np.ndarray:
    """(J, 6, 3K) the state at each ``t_eval_s`` per unit impulse [m/s] at each of the K times
    (``Phi(t_j - t_k) B`` for ``t_k <= t_j``, else 0); impulses stacked ``[dv_0, dv_1, ...]``."""
    t_eval = np.asarray(t_eval_s, dtype=float).reshape(-1)
    t_imp = np.asarray(impulse_times_s, dtype=float).reshape(-1)
    dt = t_eval[:, None] - t_imp[None, :]
    phi = hcw_stm(n_rad_s, np.maximum(dt, 0.0))[..., :, 3:]  # (J, K, 6, 3)
    phi = np.where((dt >= 0.0)[..., None, None], phi, 0.0)
    return phi.transpose(0, 2, 1, 3).reshape(len(t_eval), 6, 3 * len(t_imp))


def coast(state0_lvlh: np.ndarray, n_rad_s: float, t0_s: float, t_eval_s: np.ndarray) -> np.ndarray:
    """(J, 6) the unforced HCW states at ``t_eval_s`` from ``state0_lvlh`` at ``t0_s``."""
    phi = hcw_stm(n_rad_s, np.asarray(t_eval_s, dtype=float).reshape(-1) - t0_s)
    return np.einsum("jab,b->ja", phi, np.asarray(state0_lvlh, dtype=float))


def propagate_with_impulses(
    state0_lvlh: np.ndarray,
    n_rad_s: float,
    t0_s: float,
    impulse_times_s: np.ndarray,
    delta_v_lvlh_mps: np.ndarray,
    t_eval_s: np.ndarray,
) -> np.ndarray:
    """(J, 6) HCW states at ``t_eval_s`` (>= ``t0_s``) of one agent flying the (K, 3) impulses."""
    g = impulse_response(n_rad_s, np.asarray(t_eval_s) - t0_s, np.asarray(impulse_times_s) - t0_s)
    return coast(state0_lvlh, n_rad_s, t0_s, t_eval_s) + g @ np.asarray(delta_v_lvlh_mps).reshape(
        -1
    )


def two_impulse_transfer(
    state0_lvlh: np.ndarray, state_f_lvlh: np.ndarray, n_rad_s: float, tof_s: float
) -> np.ndarray:
    """(2, 3) the closed-form two-impulse HCW transfer (impulses at departure and arrival).

    With ``Phi(tof) = [[Prr, Prv], [Pvr, Pvv]]``: the departure velocity
    ``v0+ = Prv^-1 (rf - Prr r0)``, so ``dv_1 = v0+ - v0`` and ``dv_2 = vf - (Pvr r0 + Pvv v0+)``
    (Vallado 2013, §6.8 "two-impulse rendezvous"). ``Prv`` is singular at ``n tof = k pi`` (the
    cross-track block) and where ``8 (1 - cos) = 3 n tof sin`` (the in-plane block).

    Raises:
        ValueError: ``Prv`` singular (to 1e-9 relative).
    """
    x0 = np.asarray(state0_lvlh, dtype=float)
    xf = np.asarray(state_f_lvlh, dtype=float)
    phi = hcw_stm(n_rad_s, tof_s)
    prr, prv, pvr, pvv = phi[:3, :3], phi[:3, 3:], phi[3:, :3], phi[3:, 3:]
    if abs(np.linalg.det(prv)) < 1e-9 * np.linalg.norm(prv) ** 3:
        raise ValueError(f"two-impulse transfer singular at tof_s = {tof_s}")
    v0p = np.linalg.solve(prv, xf[:3] - prr @ x0[:3])
    vfm = pvr @ x0[:3] + pvv @ v0p
    return np.array([v0p - x0[3:], xf[3:] - vfm])


def two_impulse_delta_v_mps(
    states0_lvlh: np.ndarray, states_f_lvlh: np.ndarray, n_rad_s: float, tof_s: float
) -> np.ndarray:
    """(...,) total two-impulse delta-v [m/s] for (..., 6) departure and arrival states
    (vectorised :func:`two_impulse_transfer`, the assignment's fuel estimate)."""
    x0 = np.asarray(states0_lvlh, dtype=float)
    xf = np.asarray(states_f_lvlh, dtype=float)
    phi = hcw_stm(n_rad_s, tof_s)
    prr, prv, pvr, pvv = phi[:3, :3], phi[:3, 3:], phi[3:, :3], phi[3:, 3:]
    inv = np.linalg.inv(prv)
    v0p = (xf[..., :3] - x0[..., :3] @ prr.T) @ inv.T
    vfm = x0[..., :3] @ pvr.T + v0p @ pvv.T
    return np.linalg.norm(v0p - x0[..., 3:], axis=-1) + np.linalg.norm(xf[..., 3:] - vfm, axis=-1)


def min_fuel_transfers(
    states0_lvlh: np.ndarray,
    states_f_lvlh: np.ndarray,
    n_rad_s: float,
    *,
    t0_s: float,
    tf_s: float,
    impulse_times_s: np.ndarray,
    path_times_s: np.ndarray | None = None,
    keep_out_radius_m: float = 0.0,
    min_separation_m: float = 0.0,
    obstacles_lvlh_m: np.ndarray | None = None,
    max_iterations: int = 20,
    trust_region_mps: float = 0.05,
    tol_mps: float = 1e-7,
) -> TransferPlan:
    """Minimum-fuel impulsive transfers of N agents from ``states0_lvlh`` at ``t0_s`` to
    ``states_f_lvlh`` at ``tf_s``, impulses at ``impulse_times_s`` (in ``[t0_s, tf_s]``), with the
    keep-out sphere and pairwise separation enforced at ``path_times_s`` by SCP (module doc).

    Args:
        states0_lvlh: (N, 6) or (6,) start states [m, m/s].
        states_f_lvlh: (N, 6) or (6,) terminal states [m, m/s] (e.g. each target PRO at ``tf_s``).
        n_rad_s: chief mean motion [rad/s].
        t0_s, tf_s: departure and arrival times [s].
        impulse_times_s: (K,) allowed impulse times [s].
        path_times_s: (J,) times where the safe set is enforced (default: none, a pure SOCP).
        keep_out_radius_m: keep-out radius (0: not enforced).
        min_separation_m: minimum pairwise separation (0: not enforced).
        obstacles_lvlh_m: (O, J, 3) positions at ``path_times_s`` of spacecraft that do not
            manoeuvre (e.g. agents staying on their PROs during a reconfiguration); every
            transferring agent keeps ``min_separation_m`` from each.
        max_iterations: SCP iteration cap.
        trust_region_mps: trust-region half-width on each impulse component [m/s].
        tol_mps: stop when no impulse component moves more than this [m/s].

    Raises:
        ValueError: bad shapes or times; RuntimeError: the solver failed.
    """
    x0 = np.atleast_2d(np.asarray(states0_lvlh, dtype=float))
    xf = np.atleast_2d(np.asarray(states_f_lvlh, dtype=float))
    t_imp = np.asarray(impulse_times_s, dtype=float).reshape(-1)
    if x0.shape != xf.shape or x0.shape[1] != 6:
        raise ValueError(
            f"start and terminal states must both be (N, 6), got {x0.shape}, {xf.shape}"
        )
    if t_imp.size == 0 or t_imp.min() < t0_s or t_imp.max() > tf_s or tf_s <= t0_s:
        raise ValueError("impulse times must lie in [t0_s, tf_s] with tf_s > t0_s")
    n_agents, k = x0.shape[0], t_imp.size
    g_f = impulse_response(n_rad_s, np.array([tf_s - t0_s]), t_imp - t0_s)[0] / SCALE_MMPS
    b_f = np.stack(
        [xf[i] - coast(x0[i], n_rad_s, t0_s, np.array([tf_s]))[0] for i in range(n_agents)]
    )
    obstacles = np.zeros((0, 0, 3)) if obstacles_lvlh_m is None else np.asarray(obstacles_lvlh_m)
    need_path = path_times_s is not None and (
        keep_out_radius_m > 0.0
        or (min_separation_m > 0.0 and (n_agents > 1 or obstacles.shape[0] > 0))
    )
    if need_path:
        t_path = np.asarray(path_times_s, dtype=float).reshape(-1)
        g_p = (
            impulse_response(n_rad_s, t_path - t0_s, t_imp - t0_s)[:, :3, :] / SCALE_MMPS
        )  # (J,3,3K)
        p0 = np.stack(
            [coast(x0[i], n_rad_s, t0_s, t_path)[:, :3] for i in range(n_agents)]
        )  # (N,J,3)
    import cvxpy as cp  # the solve alone needs it (module doc)

    u = [cp.Variable(3 * k) for _ in range(n_agents)]
    cost = sum(cp.sum(cp.norm(cp.reshape(ui, (k, 3), order="C"), 2, axis=1)) for ui in u)
    terminal = [g_f @ u[i] == b_f[i] for i in range(n_agents)]
    prob = cp.Problem(cp.Minimize(cost), terminal)
    _solve(prob)
    u_ref = _values(u)
    iterations, max_slack, status = 0, 0.0, str(prob.status)
    if need_path:
        r_mm = trust_region_mps * SCALE_MMPS
        for iterations in range(1, max_iterations + 1):  # noqa: B007 (the count is reported)
            pos_ref = p0 + np.einsum("jck,nk->njc", g_p, u_ref)  # (N, J, 3)
            cons = list(terminal)
            slacks = []
            for i in range(n_agents):
                cons.append(cp.norm(u[i] - u_ref[i], "inf") <= r_mm)
            if keep_out_radius_m > 0.0:
                for i in range(n_agents):
                    a = unit_rows(pos_ref[i])
                    d = np.einsum("jc,jck->jk", a, g_p)
                    s = cp.Variable(len(a), nonneg=True)
                    slacks.append(s)
                    bound = keep_out_radius_m + chord_sag_m(pos_ref[i], keep_out_radius_m)
                    cons.append(d @ u[i] + np.einsum("jc,jc->j", a, p0[i]) >= bound - s)
            if min_separation_m > 0.0:
                for i in range(n_agents):
                    for l in range(i + 1, n_agents):
                        e = unit_rows(pos_ref[i] - pos_ref[l])
                        d = np.einsum("jc,jck->jk", e, g_p)
                        s = cp.Variable(len(e), nonneg=True)
                        slacks.append(s)
                        const = np.einsum("jc,jc->j", e, p0[i] - p0[l])
                        rel = pos_ref[i] - pos_ref[l]
                        bound = min_separation_m + chord_sag_m(rel, min_separation_m)
                        cons.append(d @ (u[i] - u[l]) + const >= bound - s)
                    for q in obstacles:
                        e = unit_rows(pos_ref[i] - q)
                        s = cp.Variable(len(e), nonneg=True)
                        slacks.append(s)
                        const = np.einsum("jc,jc->j", e, p0[i] - q)
                        bound = min_separation_m + chord_sag_m(pos_ref[i] - q, min_separation_m)
                        d = np.einsum("jc,jck->jk", e, g_p)
                        cons.append(d @ u[i] + const >= bound - s)
            penalty = PENALTY_PER_M * sum(cp.sum(s) for s in slacks)
            prob = cp.Problem(cp.Minimize(cost + penalty), cons)
            _solve(prob)
            u_new = _values(u)
            max_slack = float(np.max(_values(slacks)))  # every slack is (J,)
            status = str(prob.status)
            step = float(np.max(np.abs(u_new - u_ref))) / SCALE_MMPS
            u_ref = u_new
            if step < tol_mps and max_slack < 1e-6:
                break
    dv = u_ref.reshape(n_agents, k, 3) / SCALE_MMPS
    return TransferPlan(
        impulse_times_s=t_imp,
        delta_v_lvlh_mps=dv,
        delta_v_mps=np.linalg.norm(dv, axis=2).sum(axis=1),
        iterations=iterations,
        max_slack_m=max_slack,
        status=status,
    )


def chord_sag_m(path_m: np.ndarray, radius_m: float) -> float:
    """The margin that keeps a sampled path's chords outside a sphere of ``radius_m``.

    Between two samples outside the sphere, a chord of length ``L`` dips at most
    ``L^2 / (8 R)`` inside it (the sagitta, for ``L << R``); the program enforces
    ``R + max L^2 / (8 R)`` at the samples, ``L`` taken from the previous iterate's (J, 3) path
    (for a pair, their relative path).
    """
    steps = np.linalg.norm(np.diff(path_m, axis=0), axis=1)
    return float(steps.max() ** 2 / (8.0 * radius_m)) if steps.size else 0.0


def unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` normalised (a zero row gets the radial axis: any unit vector is valid)."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    out = np.where(norm > 1e-9, v / np.maximum(norm, 1e-300), 0.0)
    out[..., 0] = np.where(norm[..., 0] > 1e-9, out[..., 0], 1.0)
    return out


def _values(variables: list[cp.Variable]) -> np.ndarray:
    """(V, ...) the solved values of cvxpy variables of one shape."""
    values = [v.value for v in variables]
    if any(v is None for v in values):
        raise RuntimeError("transfer program returned no solution")
    return np.stack([np.asarray(v, dtype=float) for v in values])


def _solve(prob: cp.Problem) -> None:
    """Solve with Clarabel; raise on anything but an optimal (or nearly optimal) status."""
    import cvxpy as cp

    prob.solve(solver=cp.CLARABEL)  # type: ignore[no-untyped-call]
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise RuntimeError(f"transfer program {prob.status}")
