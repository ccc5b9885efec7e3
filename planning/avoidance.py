"""Collision avoidance: a healthy agent's detour around a faulty neighbour's predicted path
(issue 34, "check collision risk with the neighbours"; docs/fdir.md, "Collision avoidance").

An agent whose orbit actuator is identified as faulty is off its plan: the others' plans keep
the separation from its *planned* PRO (the paper's Problem 1, eq. "info_problem_constraints"),
not from where it is going. Passivated, it coasts; still firing, its coast is the best
prediction there is. The ground predicts that coast from the agent's newest reported state
(``planning.replan.coast_positions_lvlh_m``) and, for each healthy neighbour, decides:

* **conflict**: the neighbour's own coast (the HCW coast of its fitted or planned state) comes
  within ``trigger_m`` of the threat's path over the detour's interval ``[F, F + tof]``
  (``F``: the first impulse a command sent now can fire);
* **detour**: the minimum-fuel transfer from that state at ``F`` back onto *its own PRO*,
  phase-matched at ``F + tof`` (``planning.station_keeping.transfer_onto_pro``: SOCP + SCP),
  keeping ``clear_m`` from the threat and from the other agents and the keep-out on the path;
  kept only if it moves the closest approach away (``miss_after_m > miss_before_m``).

A detour is flown with the execution error (``[planning] dv_magnitude_sigma``,
``dv_direction_sigma_deg``: ``s`` per unit of impulse), so it leaves the agent off its PRO by a
velocity error of 1-sigma ``s sqrt(sum_k |dv_k|^2)`` (independent per impulse), which drifts
by HCW up to ``max_t ||Phi_rv(t)||`` times that (:func:`drift_gain_s`: the spectral norm of the
position-from-velocity block, ~``t`` for ``n t < 1``) until the check after the detour
(``ground.station_keeping.StationKeeper.on_trim``) corrects it -- ``settle_s`` after the
detour's start. **A detour is flown only if that drift (:func:`execution_drift_m`) is smaller
than the separation it buys** (``miss_after - miss_before``): a dearer one would trade a
predicted conflict for one of its own making, and the ground would see a healthy agent off its
plan (suite case 2309: a 1.28 m/s detour decided 39 s before the conflict left the agent 16 m
off its PRO and raised two false alarms on it). A conflict found that late is recorded
(``collision_avoidance_declined``), not flown.

``trigger_m < clear_m`` is a hysteresis: a detour aims past the bound it was triggered by, so
the next report's small change of the prediction does not trigger another. The defaults the
ground uses (``ground.station_keeping.StationKeeper.avoid``): ``trigger = d_min +
tolerance`` and ``clear = d_min + margin`` (``[planning] min_separation_m``, the
station-keeping tolerance, ``margin_m``): the plan keeps ``margin`` from every neighbour, and a
station-kept agent may be ``tolerance`` off its PRO.

Pure: numpy and the planning and inspection models only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.orbits import Pro, hcw_stm
from swarm_fdir.planning.station_keeping import (
    Correction,
    StationKeepingOptions,
    path_times_s,
    transfer_onto_pro,
)
from swarm_fdir.planning.transfer import propagate_with_impulses


@dataclass(frozen=True, kw_only=True)
class Detour:
    """A collision-avoidance decision for one agent against one threat.

    Attributes:
        correction: the transfer back onto the agent's PRO (None: no conflict, or no detour
            that moves the closest approach away).
        miss_before_m: the closest approach of the agent's coast to the threat's path on
            ``[F, F + tof]`` [m].
        t_closest_s: its time [s].
        miss_after_m: the same along the detour (``miss_before_m`` without one) [m].
        delta_v_mps: the detour's cost, flown or not (0: no conflict) [m/s].
        drift_m: the 1-sigma drift its execution error can cause (:func:`execution_drift_m`).
        gain_m: the closest approach it buys, ``miss_after - miss_before`` planned [m].
    """

    correction: Correction | None
    miss_before_m: float
    t_closest_s: float
    miss_after_m: float
    delta_v_mps: float = 0.0
    drift_m: float = 0.0
    gain_m: float = 0.0


DRIFT_SAMPLES = 64
"""Samples of ``[0, T]`` where the HCW drift gain is evaluated."""


def drift_gain_s(n_rad_s: float, settle_s: float) -> float:
    """``max_{0 <= t <= T} ||Phi_rv(t)||_2`` [s]: the largest position error [m] a unit velocity
    error [m/s] can grow to by HCW (Vallado eq. 6-66) within ``T = settle_s``."""
    t = np.linspace(0.0, max(settle_s, 0.0), DRIFT_SAMPLES)
    phi = hcw_stm(n_rad_s, t).reshape(len(t), 6, 6)
    return float(np.linalg.norm(phi[:, :3, 3:], ord=2, axis=(1, 2)).max())


def execution_drift_m(
    dv_lvlh_mps: np.ndarray, execution_sigma: float, n_rad_s: float, settle_s: float
) -> float:
    """The 1-sigma drift [m] the execution error of impulses ``dv_lvlh_mps`` (K, 3) can grow to
    within ``settle_s`` (module doc): ``s sqrt(sum_k |dv_k|^2) drift_gain_s(n, settle_s)``."""
    dv = np.asarray(dv_lvlh_mps, dtype=float).reshape(-1, 3)
    return execution_sigma * float(np.sqrt(np.sum(dv * dv))) * drift_gain_s(n_rad_s, settle_s)


def closest_approach(own_lvlh_m: np.ndarray, threat_lvlh_m: np.ndarray) -> tuple[float, int]:
    """``(distance [m], sample index)`` of the closest approach of two (J, 3) paths."""
    d = np.linalg.norm(np.asarray(own_lvlh_m) - np.asarray(threat_lvlh_m), axis=1)
    j = int(np.argmin(d))
    return float(d[j]), j


def detour(
    state_lvlh: np.ndarray,
    t_state_s: float,
    pro: Pro,
    n_rad_s: float,
    *,
    from_s: float,
    options: StationKeepingOptions,
    threat_lvlh_m: np.ndarray,
    others_lvlh_m: np.ndarray | None,
    trigger_m: float,
    clear_m: float,
    execution_sigma: float = 0.0,
    settle_s: float = 0.0,
) -> Detour:
    """The decision of the module doc for one agent.

    Args:
        state_lvlh: (6,) the agent's state at ``t_state_s`` (fitted or planned) [m, m/s].
        t_state_s: its time [s].
        pro: the agent's PRO (the detour comes back onto it).
        n_rad_s: chief mean motion [rad/s].
        from_s: ``F``, the detour's first impulse [s].
        options: the correction's time of flight, impulses, path samples and safe set
            (``safe.min_separation_m`` is replaced by ``clear_m`` for the detour).
        threat_lvlh_m: (J, 3) the threat's predicted positions at ``path_times_s(from_s,
            options)``.
        others_lvlh_m: (O, J, 3) the other agents' at the same times (kept ``clear_m`` from as
            well), or None.
        trigger_m: a closest approach under this is a conflict [m].
        clear_m: the separation the detour keeps [m] (``>= trigger_m``).
        execution_sigma: the impulses' execution error per unit (``s``; 0: none).
        settle_s: from ``from_s`` until the check after the detour corrects its error [s]
            (:func:`execution_drift_m`).
    """
    if not clear_m >= trigger_m > 0.0:
        raise ValueError(f"need clear_m ({clear_m}) >= trigger_m ({trigger_m}) > 0")
    path = path_times_s(from_s, options)
    threat = np.asarray(threat_lvlh_m, dtype=float)
    if threat.shape != (len(path), 3):
        raise ValueError(f"threat_lvlh_m must be ({len(path)}, 3), got {threat.shape}")
    state = np.asarray(state_lvlh, dtype=float)
    own = (hcw_stm(n_rad_s, path - t_state_s).reshape(len(path), 6, 6) @ state)[:, :3]
    before, j = closest_approach(own, threat)
    if before >= trigger_m:
        return Detour(
            correction=None, miss_before_m=before, t_closest_s=float(path[j]), miss_after_m=before
        )
    obstacles = threat[None]
    if others_lvlh_m is not None and len(others_lvlh_m):
        obstacles = np.concatenate([obstacles, np.asarray(others_lvlh_m, dtype=float)])
    wide = dataclasses.replace(
        options, safe=dataclasses.replace(options.safe, min_separation_m=clear_m)
    )
    corr = transfer_onto_pro(
        state,
        t_state_s,
        pro,
        n_rad_s,
        from_s=from_s,
        options=wide,
        obstacles_lvlh_m=obstacles,
        obstacle_times_s=path,
        deviation_m=before,
    )
    flown = propagate_with_impulses(
        corr.start_lvlh, n_rad_s, from_s, corr.impulse_times_s, corr.dv_lvlh_mps, path
    )[:, :3]
    after, _ = closest_approach(flown, threat)
    drift = execution_drift_m(corr.dv_lvlh_mps, execution_sigma, n_rad_s, settle_s)
    kept = after - before > drift
    return Detour(
        correction=corr if kept else None,
        miss_before_m=before,
        t_closest_s=float(path[j]),
        miss_after_m=after if kept else before,
        delta_v_mps=corr.delta_v_mps,
        drift_m=drift,
        gain_m=after - before,
    )
