"""Station keeping against the J2 drift: the decision and the correction (issue 33, part 3;
docs/planning.md, "Station keeping").

The plan is made in HCW (drift-free PROs); the truth has J2, so a healthy agent drifts off its
PRO by metres per orbit. The paper's Problem 1 keeps the trajectories in a safe set (eq.
"info_problem_constraints": keep-out and separation); the plan keeps ``[planning] margin_m``
inside those bounds, so an agent stays safe as long as it stays within that margin of its
planned PRO. This module decides, from an agent's reported (navigation) state, whether it will
leave a tolerance around its PRO before the next check, and plans the correction back:

* :func:`fit_state_lvlh`: the agent's state at one time, the weighted least-squares fit of an
  HCW arc (Vallado eq. 6-66) to its reported positions and velocities (the navigation noise
  averaged over a window of reports);
* :func:`predicted_deviation_m`: the distance from the PRO of the HCW coast of that state over
  the coming interval (the prediction of the deviation: HCW from the reported state vs the PRO);
* :func:`station_keeping_correction`: ``None`` when the predicted deviation stays within the
  tolerance, else the minimum-fuel transfer back onto *the same* PRO, phase-matched (the PRO's
  state at arrival), by ``planning.transfer.min_fuel_transfers`` (SOCP + SCP, the keep-out and
  the separation from the other agents enforced on the path: the paper's §2 "minimum fuel
  trajectory using sequential convex programming").

Pure: numpy and the planning and inspection models only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.orbits import Pro, hcw_stm, pro_state_lvlh
from swarm_fdir.planning.safe_set import SafeSet
from swarm_fdir.planning.transfer import (
    min_fuel_transfers,
    propagate_with_impulses,
    two_impulse_delta_v_mps,
)

DEVIATION_SAMPLES = 61
"""Samples of the predicted deviation over the look-ahead interval."""


def default_tolerance_m(margin_m: float) -> float:
    """The documented default tolerance: half the plan's safe-set margin (``[planning]
    margin_m``). The plan keeps the PROs ``margin_m`` farther from the keep-out sphere and from
    each other than the truth's bounds; two neighbours each off their PRO by ``margin / 2``
    still keep the separation bound, one agent the keep-out with room to spare (paper eq.
    "info_problem_constraints")."""
    return 0.5 * margin_m


@dataclass(frozen=True, kw_only=True)
class StationKeepingOptions:
    """Parameters of the decision and the correction.

    Attributes:
        tolerance_m: a correction is planned when the predicted deviation from the PRO exceeds
            this [m].
        lookahead_s: the interval the deviation is predicted over (until a correction made at
            the next check would have arrived) [s].
        tof_s: the correction's time of flight [s] (clear of ``n tof = k pi``).
        n_impulses: allowed impulse times, evenly spread over the transfer (both ends).
        path_samples: samples of the transfer where the safe set is enforced.
        safe: the safe set the transfer keeps (the truth's bounds: the correction flies inside
            the plan's margin).
    """

    tolerance_m: float
    lookahead_s: float
    tof_s: float
    n_impulses: int = 3
    path_samples: int = 31
    safe: SafeSet


@dataclass(frozen=True, kw_only=True)
class Correction:
    """A station-keeping transfer back onto the PRO (times in the caller's clock).

    Attributes:
        from_s: the transfer's start (its first allowed impulse) [s].
        start_lvlh: (6,) the state it starts from (the fitted state coasted to ``from_s``).
        impulse_times_s: (K,) the impulse times [s].
        dv_lvlh_mps: (K, 3) the impulses [m/s] (zeros where none is needed).
        delta_v_mps: ``sum_k |dv_k|`` [m/s].
        two_impulse_mps: the two-impulse closed form between the same states [m/s] (an upper
            bound: the convex optimum can only choose more impulse times).
        deviation_m: the predicted largest deviation from the PRO that triggered it [m].
        arrival_miss_m: the HCW miss of the PRO's position at arrival [m] (solver accuracy).
        max_slack_m: the SCP's largest slack on the path's constraints [m] (0: every one met).
    """

    from_s: float
    start_lvlh: np.ndarray
    impulse_times_s: np.ndarray
    dv_lvlh_mps: np.ndarray
    delta_v_mps: float
    two_impulse_mps: float
    deviation_m: float
    arrival_miss_m: float
    max_slack_m: float = 0.0


def fit_state_lvlh(
    t_s: np.ndarray,
    pos_lvlh_m: np.ndarray,
    vel_lvlh_mps: np.ndarray,
    t_fit_s: float,
    n_rad_s: float,
    *,
    pos_sigma_m: float,
    vel_sigma_mps: float,
) -> np.ndarray:
    """(6,) the HCW state at ``t_fit_s`` that best explains the reports (weighted least squares).

    Each report ``j`` at ``t_j`` is ``Phi(t_j - t_fit) x`` plus white noise (``pos_sigma_m`` per
    position axis, ``vel_sigma_mps`` per velocity axis); the rows are weighted by ``1 / sigma``.
    One report gives its own state coasted to ``t_fit_s``.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    pos = np.asarray(pos_lvlh_m, dtype=float).reshape(-1, 3)
    vel = np.asarray(vel_lvlh_mps, dtype=float).reshape(-1, 3)
    if not len(t) == len(pos) == len(vel) or not len(t):
        raise ValueError("fit_state_lvlh needs as many (>= 1) times, positions and velocities")
    phi = hcw_stm(n_rad_s, t - t_fit_s).reshape(len(t), 6, 6)
    w = np.array([1.0 / pos_sigma_m] * 3 + [1.0 / vel_sigma_mps] * 3)
    a = (phi * w[None, :, None]).reshape(-1, 6)
    b = (np.concatenate([pos, vel], axis=1) * w[None, :]).reshape(-1)
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    return np.asarray(x, dtype=float)


def predicted_deviation_m(
    state_lvlh: np.ndarray, t_state_s: float, pro: Pro, n_rad_s: float, t_s: np.ndarray
) -> np.ndarray:
    """(T,) distance [m] at ``t_s`` between the HCW coast of ``state_lvlh`` (at ``t_state_s``)
    and the PRO's position: the predicted deviation from the PRO."""
    t = np.asarray(t_s, dtype=float).reshape(-1)
    coast = hcw_stm(n_rad_s, t - t_state_s).reshape(len(t), 6, 6) @ np.asarray(state_lvlh)
    on = np.asarray(pro_state_lvlh(pro, n_rad_s, t)).reshape(len(t), 6)
    return np.asarray(np.linalg.norm(coast[:, :3] - on[:, :3], axis=1))


def station_keeping_correction(
    state_lvlh: np.ndarray,
    t_state_s: float,
    pro: Pro,
    n_rad_s: float,
    *,
    from_s: float,
    options: StationKeepingOptions,
    obstacles_lvlh_m: np.ndarray | None = None,
    obstacle_times_s: np.ndarray | None = None,
) -> Correction | None:
    """The decision (module doc): ``None`` if the predicted deviation from ``pro`` over
    ``[from_s, from_s + lookahead_s]`` stays within ``tolerance_m``, else the minimum-fuel
    transfer from the state coasted to ``from_s`` onto ``pro``'s state at ``from_s + tof_s``.

    Args:
        state_lvlh: (6,) the agent's state at ``t_state_s`` (e.g. :func:`fit_state_lvlh`).
        t_state_s: its time [s].
        pro: the agent's planned PRO (in the same clock).
        n_rad_s: chief mean motion [rad/s].
        from_s: the earliest impulse (the command must reach the agent first) [s].
        options: tolerance, look-ahead, time of flight, the safe set.
        obstacles_lvlh_m: (O, J, 3) the other agents' positions at the transfer's path samples
            (:func:`path_times_s`): the transfer keeps the separation from them.
        obstacle_times_s: (J,) those samples' times (a check that they are the right ones).
    """
    ahead = from_s + np.linspace(0.0, options.lookahead_s, DEVIATION_SAMPLES)
    dev = predicted_deviation_m(state_lvlh, t_state_s, pro, n_rad_s, ahead)
    worst = float(dev.max())
    if worst <= options.tolerance_m:
        return None
    return transfer_onto_pro(
        state_lvlh,
        t_state_s,
        pro,
        n_rad_s,
        from_s=from_s,
        options=options,
        obstacles_lvlh_m=obstacles_lvlh_m,
        obstacle_times_s=obstacle_times_s,
        deviation_m=worst,
    )


def transfer_onto_pro(
    state_lvlh: np.ndarray,
    t_state_s: float,
    pro: Pro,
    n_rad_s: float,
    *,
    from_s: float,
    options: StationKeepingOptions,
    obstacles_lvlh_m: np.ndarray | None = None,
    obstacle_times_s: np.ndarray | None = None,
    deviation_m: float = 0.0,
) -> Correction:
    """The minimum-fuel transfer from the HCW coast of ``state_lvlh`` (at ``t_state_s``),
    taken at ``from_s``, onto ``pro``'s state at ``from_s + tof_s`` (phase-matched), the
    keep-out and the separation from ``obstacles_lvlh_m`` enforced on the path (SOCP + SCP,
    ``planning.transfer.min_fuel_transfers``): the correction of :func:`station_keeping_correction`
    and, from a state on the PRO, a detour that leaves it and comes back (the collision
    avoidance of ``planning.avoidance``). ``deviation_m`` is recorded as given."""
    start = hcw_stm(n_rad_s, from_s - t_state_s) @ np.asarray(state_lvlh, dtype=float)
    t_f = from_s + options.tof_s
    target = np.asarray(pro_state_lvlh(pro, n_rad_s, t_f), dtype=float)
    times = np.linspace(from_s, t_f, options.n_impulses)
    path = path_times_s(from_s, options)
    if obstacle_times_s is not None and not np.allclose(obstacle_times_s, path):
        raise ValueError("obstacles must be sampled at path_times_s(from_s, options)")
    plan = min_fuel_transfers(
        start,
        target,
        n_rad_s,
        t0_s=from_s,
        tf_s=t_f,
        impulse_times_s=times,
        path_times_s=path,
        keep_out_radius_m=options.safe.keep_out_radius_m,
        min_separation_m=options.safe.min_separation_m,
        obstacles_lvlh_m=obstacles_lvlh_m,
    )
    dv = plan.delta_v_lvlh_mps[0]
    arrival = propagate_with_impulses(start, n_rad_s, from_s, times, dv, np.array([t_f]))[0]
    return Correction(
        from_s=from_s,
        start_lvlh=start,
        impulse_times_s=times,
        dv_lvlh_mps=dv,
        delta_v_mps=float(plan.delta_v_mps[0]),
        two_impulse_mps=float(two_impulse_delta_v_mps(start, target, n_rad_s, options.tof_s)),
        deviation_m=deviation_m,
        max_slack_m=float(plan.max_slack_m),
        arrival_miss_m=float(np.linalg.norm(arrival[:3] - target[:3])),
    )


def path_times_s(from_s: float, options: StationKeepingOptions) -> np.ndarray:
    """(J,) the correction's path samples (where the safe set is enforced) [s]."""
    return from_s + np.linspace(0.0, options.tof_s, options.path_samples)


def correction_tof_s(transfer_orbits: float, n_rad_s: float) -> float:
    """The time of flight of ``transfer_orbits`` orbits [s]."""
    return transfer_orbits * 2.0 * math.pi / n_rad_s
