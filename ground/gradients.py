"""The paper's own identification route: attribute a window's ``dH - dH_pred`` to the pose.

The paper (§"Fault Type", §"Fault Metric") identifies the fault type from the gradients of the
task cost ``H`` with respect to the agent's pose: an actuator fault changes the pose ``p_i`` and,
through the variance ``k d^2`` and the visible set ``S_i(t)``, the information gained; a sensor
fault changes the variance at the same pose. To first order over a report window (a, b]:

    dH - dH_pred  ~=  (d dH_pred / d r) . dr            (position: orbit actuator)
                    + (d dH_pred / d theta) theta        (pointing: the epsilon fan)
                    + (d dH_pred / d ln mult) d ln mult  (camera variance: = -dH_pred d ln mult)

``d dH_pred / d r`` is the shadow's central difference (``ShadowSwarm.enable_gradients``), the
pointing slope comes from the epsilon fan the threshold samples already fly
(``pointing_slope``), and ``dr`` and ``theta`` are the offsets the agent's reports state (its
navigation position against the plan, its mean pointing error). Each fault hypothesis predicts
the residual ``r = dH - dH_pred`` differently:

* ``orbit_actuator``: the agent *is* where it reports, so ``r ~= g_r . dr``;
* ``nav_sensor``: it reports an offset it does not have, so ``r ~= 0`` although ``g_r . dr`` is not;
* ``pointing_actuator``: ``r ~= -c theta`` (``c`` the fan's loss per radian);
* ``inspection_sensor``: ``r = -dH_pred d ln mult`` for a free ``mult > 1``: less progress
  than predicted (``x = dH/dH_pred < 1``) that no pose offset explains;
* ``spurious_report``: more progress than predicted (``x > 1``) that no pose offset explains.

``attribute`` picks, among the pose hypotheses whose prediction explains ``r`` to within
``TOLERANCE`` (relative), the nearest; when none does, the free-scale one of ``r``'s sign. It uses only the reports and the shadow, like the
residual tests of ``ground.fdir``; ``bench/gradient_ident.py`` measures both on the same alarms
(docs/fdir.md, "The paper's route"). Transmitter loss leaves no ``H`` to attribute (silence).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_fdir.scenario.faults import (
    INSPECTION_SENSOR,
    NAV_SENSOR,
    ORBIT_ACTUATOR,
    POINTING_ACTUATOR,
    SPURIOUS_REPORT,
)


def mean_cone_angle_rad(half_angle_rad: float) -> float:
    """Mean angle from the axis of a direction uniform in solid angle within ``half_angle_rad``.

    ``E[theta] = int_0^e theta sin(theta) dtheta / (1 - cos e) = (sin e - e cos e) / (1 - cos e)``
    (-> ``2e/3`` for small ``e``), the fan's mean offset (``shadow.random_directions_in_cone``).
    """
    e = float(half_angle_rad)
    if not e > 0:
        raise ValueError(f"half_angle_rad must be > 0, got {half_angle_rad}")
    return (math.sin(e) - e * math.cos(e)) / (1.0 - math.cos(e))


def pointing_slope(nominal: float, samples: np.ndarray, epsilon_rad: float) -> float:
    """``c``: the predicted increment lost per radian of pointing offset.

    ``dH`` is the window's increment of the agent's contribution (positive: the reports carry
    the cumulative contribution, ``schema.Report.h_i``), so a fan that gains less has ``c > 0``.

    The finite difference of ``H_i`` over the epsilon fan: ``(dH_0 - mean_s dH_s) / E[theta]``,
    ``dH_0`` the nominal camera and ``dH_s`` the fan's cameras over the same window (stride grid).
    """
    samples = np.asarray(samples, dtype=float)
    if samples.size == 0:
        return 0.0
    return (float(nominal) - float(samples.mean())) / mean_cone_angle_rad(epsilon_rad)


@dataclass(frozen=True)
class Attribution:
    """One window's residual and what each pose direction explains of it."""

    residual: float  # r = dH - dH_pred
    position: float  # g_r . dr: the residual if the reported offset were real
    pointing: float  # -c theta: the residual of the reported pointing error (c from the fan)
    fault_type: str | None  # the nearest hypothesis (None: nothing to attribute)


def attribute(
    dh: float,
    dh_pred: float,
    grad_r: np.ndarray,
    offset_m: np.ndarray,
    pointing_err_rad: float,
    slope: float,
    *,
    offset_significant: bool,
    pointing_significant: bool,
) -> Attribution:
    """Attribute ``r = dH - dH_pred`` of a window to the fault directions (module docstring).

    Args:
        dh, dh_pred: the reported and the predicted increment of ``H_i`` over the window.
        grad_r: (3,) ``d dH_pred / d r`` over the window (per metre, LVLH).
        offset_m: (3,) the reported position's mean offset from the plan over the window [m].
        pointing_err_rad: the reports' mean pointing error over the window.
        slope: ``pointing_slope`` of the window.
        offset_significant, pointing_significant: whether the reported offset / pointing error
            exceed their noise (the residual tests' thresholds): an offset within the navigation
            noise is no hypothesis of its own.

    Returns:
        The attribution; ``fault_type`` is None when ``dh_pred`` is zero (nothing predicted).
    """
    r = float(dh) - float(dh_pred)
    e_pos = float(np.dot(np.asarray(grad_r, dtype=float), np.asarray(offset_m, dtype=float)))
    e_point = -float(slope) * float(pointing_err_rad)
    if dh_pred == 0.0:
        return Attribution(r, e_pos, e_point, None)
    fits: dict[str, float] = {}  # hypothesis -> |r - its predicted residual|
    if offset_significant and _explains(r, e_pos):
        fits[ORBIT_ACTUATOR.name] = abs(r - e_pos)
    if offset_significant and abs(r) < TOLERANCE * abs(e_pos):
        fits[NAV_SENSOR.name] = abs(r)  # H did not follow the offset the reports state
    if pointing_significant and _explains(r, e_point):
        fits[POINTING_ACTUATOR.name] = abs(r - e_point)
    if fits:
        return Attribution(r, e_pos, e_point, min(fits, key=fits.__getitem__))
    # the free-scale hypotheses fit any residual of their sign: no pose offset explains it
    # r of dh_pred's sign is more progress than predicted (x > 1, paper Table 1)
    more = r * dh_pred > 0
    return Attribution(r, e_pos, e_point, SPURIOUS_REPORT.name if more else INSPECTION_SENSOR.name)


TOLERANCE = 0.5  # a hypothesis explains r when it is off by at most half the larger of the two


def _explains(r: float, predicted: float) -> bool:
    """Whether a predicted residual explains ``r`` within ``TOLERANCE`` (relative, same sign)."""
    return abs(r - predicted) <= TOLERANCE * max(abs(r), abs(predicted)) and r * predicted > 0
