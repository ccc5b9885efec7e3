"""Fitting an agent's HCW state, or its deviation from a plan, to its reported navigation
states under the navigation error the scenario states (issue 34; docs/fdir.md "Re-plans from
the reported state", docs/planning.md "Station keeping").

A report's error is white (``[sensor] nav_noise_m`` per position axis, that times ``n`` per
velocity axis: the sim's model) plus, with ``nav_gm_sigma_m > 0``, a first-order Gauss-Markov
position error correlated across reports (``sigma^2 exp(-|t_k - t_l| / tau)``). A weighted
least-squares fit with white weights treats that correlated error as if it averaged out over
the reports; it does not, and the fit's velocity then follows the error's wander: the
generalised least-squares fit under the full covariance (:func:`gls_fit`) weighs the precise
white velocity rows and the correlated position rows for what they are.

Pure: numpy, scipy and the inspection model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.flight import Flight
from swarm_fdir.inspection.orbits import hcw_stm


@dataclass(frozen=True, kw_only=True)
class NavNoise:
    """The navigation error of a report (``[sensor]``): white ``white_m`` per position axis and
    ``vel_white_mps`` per velocity axis (None: ``white_m n``, the sim's model), plus a
    Gauss-Markov position error of steady-state ``gm_sigma_m`` and correlation time
    ``gm_tau_s`` (0: none)."""

    white_m: float
    gm_sigma_m: float = 0.0
    gm_tau_s: float = 600.0
    vel_white_mps: float | None = None


WHITE_FLOOR_M = 1e-6
"""The smallest white navigation error :func:`report_covariance` assumes [m] (a scenario with
the Gauss-Markov error alone still gets a positive definite matrix)."""


def report_covariance(times_s: np.ndarray, noise: NavNoise, n_rad_s: float) -> np.ndarray:
    """(6K, 6K) the covariance of K stacked navigation-state errors (rows ``[pos, vel]`` per
    report, :class:`NavNoise`): white on every row, the Gauss-Markov term between the same
    position axis of two reports ``sigma^2 exp(-|dt| / tau)``."""
    t = np.asarray(times_s, dtype=float).reshape(-1)
    k = t.shape[0]
    w = max(noise.white_m, WHITE_FLOOR_M)  # exact velocities would make the matrix singular
    v = noise.vel_white_mps if noise.vel_white_mps is not None else w * n_rad_s
    v = max(v, WHITE_FLOOR_M * n_rad_s)
    cov = np.diag(np.tile([w**2] * 3 + [v**2] * 3, k))
    if noise.gm_sigma_m > 0.0:
        corr = noise.gm_sigma_m**2 * np.exp(-np.abs(t[:, None] - t[None, :]) / noise.gm_tau_s)
        for axis in range(3):
            idx = 6 * np.arange(k) + axis
            cov[np.ix_(idx, idx)] += corr
    return cov


def gls_fit(phis: np.ndarray, y: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x (6,), information (6, 6))``: the generalised least-squares solution of
    ``y = Phi x + e``, ``e ~ N(0, cov)`` (``x = (Phi^T C^-1 Phi)^-1 Phi^T C^-1 y``), and the
    fit's information ``Phi^T C^-1 Phi`` (the inverse of its covariance).

    Args:
        phis: (6K, 6) the stacked state-transition matrices ``Phi(t_k - t_fit)``.
        y: (6K,) the stacked observations (states, or deviations from a plan).
        cov: (6K, 6K) their error covariance (:func:`report_covariance`).
    """
    from scipy.linalg import cho_factor, cho_solve

    c = cho_factor(cov)
    info = phis.T @ cho_solve(c, phis)
    return np.linalg.solve(info, phis.T @ cho_solve(c, y)), info


START_SIGNIFICANCE = 1e-3
"""The false-correction probability of :func:`significant_deviation`'s test: a fitted deviation
from the plan is taken only where a plan-following agent's navigation error alone would give one
as large at most this often (chosen before any run, as the detector's per-window probabilities
are)."""


def significant_deviation(
    phis: np.ndarray, deviations: np.ndarray, times_s: np.ndarray, noise: NavNoise, n_rad_s: float
) -> np.ndarray:
    """(6,) the deviation from the plan at the start ``d(F)`` fitted to the reports'
    deviations ``y_k = Phi(t_k - F) d(F) + e_k`` by generalised least squares under
    :func:`report_covariance`, or zeros when it is not significant at
    :data:`START_SIGNIFICANCE` (chi-square, 6 degrees of freedom). A re-plan's start
    (``planning.replan.reported_start_lvlh``) and the ground's station keeping and detours
    (``ground.station_keeping``) take an agent's deviation from its plan only through it.

    Args:
        phis: (6K, 6) the stacked ``Phi(t_k - F)``.
        deviations: (6K,) the stacked reported-minus-planned states.
        times_s: (K,) the reports' times [s].
        noise: the navigation error.
        n_rad_s: the mean motion [rad/s].
    """
    from scipy.stats import chi2

    d, info = gls_fit(phis, deviations, report_covariance(times_s, noise, n_rad_s))
    if float(d @ info @ d) <= chi2.ppf(1.0 - START_SIGNIFICANCE, 6):
        return np.zeros(6)
    return d


def significant_plan_deviation(
    flight: Flight,
    agent: int,
    reports: Sequence[tuple[np.ndarray, float]],
    t_fit_s: float,
    noise: NavNoise,
) -> np.ndarray:
    """(6,) ``agent``'s deviation from its planned flight at ``t_fit_s``, from its reported
    navigation states ``[(state (6,), t_s), ...]`` (all after its newest impulse, so the
    deviation evolves freely in HCW: ``d(t_k) = Phi(t_k - t_fit) d``, Vallado eq. 6-66), by
    :func:`significant_deviation` (zeros where not significant). The one fit of a re-plan's
    start and of the ground's station keeping and detours."""
    n = flight.n_rad_s
    t = np.array([tk for _, tk in reports], dtype=float)
    phis = hcw_stm(n, t - t_fit_s).reshape(-1, 6)
    dev = np.concatenate(
        [np.asarray(x, dtype=float) - flight.state_lvlh(agent, tk) for x, tk in reports]
    )
    return significant_deviation(phis, dev, t, noise, n)
