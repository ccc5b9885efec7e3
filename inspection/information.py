"""Information cost ``H`` and its per-agent decomposition (paper eqs. "information_gain",
"decomposed_cost").

Per POI ``s`` the information ``I(s)`` starts at ``1/w`` (prior variance ``w``); observing it for
``dt`` seconds at range ``d`` adds ``dt / (k d^2)`` (``sigma = k d^2`` is a variance *rate*, so
results converge as dt -> 0; docs/design.md#information-model). Variance ``V = 1/I``; the cost
``H = sum_s phi(s) V(s)`` never increases.

Decomposition: with ``psi(s) = V(s)^2`` frozen at the consensus epoch ``t_e``, agent i's
contribution since ``t_e`` is ``H_i = sum_{s in S_i} phi psi dI_i`` (``dV/dI = -V^2``), so
``H(t_e) - sum_i H_i - H(t) = R`` with the second-order remainder
``R = -sum_s phi dI^2 / (I_e^2 (I_e + dI)) <= 0``, ``dI`` the total gain of POI s since ``t_e``.
Sign convention: ``H_i >= 0`` and grows with progress.
"""

from __future__ import annotations

import numpy as np


def initial_information(n_pois: int, prior_variance: float) -> np.ndarray:
    """(M,) initial information ``I = 1/w`` for every POI."""
    if not (prior_variance > 0 and np.isfinite(prior_variance)):
        raise ValueError(f"prior_variance = {prior_variance!r}: must be finite and > 0")
    return np.full(n_pois, 1.0 / prior_variance, dtype=np.float64)


def information_gain(
    visible: np.ndarray,
    range_m: np.ndarray,
    dt_s: float,
    variance_coeff: float,
    variance_multiplier: float | np.ndarray = 1.0,
) -> np.ndarray:
    """Information added by observing for ``dt_s``: ``dt / (k * mult * d^2)`` where visible.

    Args:
        visible: (..., M) bool visibility.
        range_m: (..., M) camera-POI distance in metres.
        dt_s: observation time in seconds.
        variance_coeff: ``k`` in ``sigma = k d^2`` (variance per second of observation, 1/m^2).
        variance_multiplier: realised-variance multiplier (an inspection-sensor fault: 4 gives a
            quarter of the information), scalar or broadcastable to (..., M).

    Returns:
        (..., M) information increments ``dI >= 0`` (zero where not visible).
    """
    return np.where(
        visible, information_rate(range_m, dt_s, variance_coeff, variance_multiplier), 0.0
    )


def information_rate(
    range_m: np.ndarray,
    dt_s: float,
    variance_coeff: float,
    variance_multiplier: float | np.ndarray = 1.0,
) -> np.ndarray:
    """``dt / (k * mult * d^2)`` for every pair, seen or not (``information_gain`` before the mask).

    Evaluated on ``range_m``'s own shape, so a caller masking it with a larger (broadcast)
    visibility pays the division once per pair; an unmasked ``d = 0`` gives ``inf`` (no warning),
    which every caller masks.
    """
    with np.errstate(divide="ignore"):
        return dt_s / (variance_coeff * variance_multiplier * range_m**2)


def variance(information: np.ndarray) -> np.ndarray:
    """(M,) variance ``V = 1/I``."""
    return 1.0 / information


def total_cost(information: np.ndarray, importance: np.ndarray) -> float:
    """``H = sum_s phi(s) / I(s)`` (paper eq. "information_gain")."""
    return float(np.dot(importance, 1.0 / information))


def consensus_weights(information_epoch: np.ndarray) -> np.ndarray:
    """``psi(s) = V(s)^2 = 1 / I(s)^2`` frozen at the consensus epoch (paper eq. "decomposed_cost")."""
    return 1.0 / information_epoch**2


def contribution(importance: np.ndarray, psi: np.ndarray, delta_information: np.ndarray) -> float:
    """Agent contribution ``H_i = sum_s phi(s) psi(s) dI_i(s)`` (paper eq. "decomposed_cost").

    ``delta_information`` is (M,) or (..., M); sums over the last axis.
    """
    return np.sum(importance * psi * delta_information, axis=-1)


def second_order_remainder(
    importance: np.ndarray, information_epoch: np.ndarray, delta_information_total: np.ndarray
) -> float:
    """``R = H(t_e) - sum_i H_i - H(t) = -sum_s phi dI^2 / (I_e^2 (I_e + dI))`` (<= 0).

    ``delta_information_total`` is the (M,) gain from every agent since the epoch.
    """
    i_e, d_i = information_epoch, delta_information_total
    return float(-np.sum(importance * d_i**2 / (i_e**2 * (i_e + d_i))))
