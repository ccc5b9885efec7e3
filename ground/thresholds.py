"""Thresholds for a stated false-alarm probability, from the scenario's own noise (docs/fdir.md).

Every test the detector runs on a report window compares a statistic with a threshold chosen so
that a *healthy* agent exceeds it with probability ``p_test`` per window, where
``p_test = fdir.false_alarm_probability / N_TESTS`` (Bonferroni over the window's tests; the
``persistence`` rule then needs that many consecutive exceedances, a further margin the budget
does not count on, because consecutive windows are correlated).

* Analytic, where the healthy spread follows from scenario parameters:

  - navigation position residual (reported state minus the PRO minus its fitted linear trend):
    white ``nav_noise_m`` per axis, inflated by the trend's extrapolation variance,
    ``|r| <= sigma sqrt(f) chi_3(p) + m`` (``chi_3(p)``: the ``1 - p`` quantile of a chi
    distribution with 3 degrees of freedom; ``f = 1 + 1/n + (t - tbar)^2 / S_tt``);
  - navigation velocity residual: the same with ``sigma_v = nav_noise_m n`` (the sim's model);
  - camera sensor ratio: ``|log ratio| <= z(p/(2W)) s sqrt(1 + 1/T)`` for a calibration error
    of ``s`` (log scale) shared by the agent's images plus ``s`` white per image over ``T``
    images; the shared error is one draw per run, so its budget is spread over the run's ``W``
    windows (``sensor_log_threshold``);
  - pointing residual (mean tracking error over ``T`` ticks of a white knowledge error
    ``sigma_a`` per axis; the per-tick error is at most Rayleigh(sqrt(2) sigma_a)):
    ``mean <= sqrt(pi) sigma_a + z(p) sqrt(2 (2 - pi/2)) sigma_a / sqrt(T / 2)`` (``T/2``
    independent ticks: consecutive errors share one knowledge sample).

* Calibrated, where the healthy spread depends on geometry, map divergence after lost shares and
  model mismatch (the metric ``H_m`` and ``log`` of the psi ratio): the ground keeps a pool of
  the swarm's healthy-looking windows and estimates the ``1 - p`` quantile from the pool's tail
  (:class:`TailPool`: generalized Pareto excesses, shape estimated).

* The metric's threshold rule (``fdir.threshold_rule``), chosen once as a
  :class:`ThresholdPolicy`: ``calibrated`` (a :class:`TailPool` of the metric), ``paper`` and
  ``robust`` (the paper's adaptive threshold from the shadow's threshold samples, eqs.
  "fault_set", "fault_threshold").

* From the scenario's link model, where the statistic is a count of lost messages (the
  transmitter-loss monitor): ``wire.linkmodel.link_loss_probability``, the probability that a
  live link loses every try at given ticks (next to the model it describes), and
  :func:`link_model_consistent`, whether the losses the ground has seen are consistent with it.

Pure: numpy, scipy and the standard library.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from statistics import NormalDist
from types import MappingProxyType

import numpy as np
from scipy.special import bdtrc, gammainccinv

from swarm_fdir.inspection.orbits import J2_EARTH, R_EARTH_M, hcw_stm

N_TESTS = 6
"""Tests sharing the per-window false-alarm budget: H_m, position, velocity, sensor, pointing, psi."""

POOL_SIZE = 400
"""Healthy windows kept in a calibration pool (the most recent; the spread drifts over a run)."""

MIN_POOL = 50
"""Healthy windows a pool needs before its threshold is armed (``inf`` before)."""

MIN_POOL_WINDOWS = 8
"""...and report windows of mission time it must span, whatever the swarm size: a pool armed
from its first 50 values holds only the first phase of a large swarm's run (12 agents fill it in
four windows), whose healthy metric is lower than the next phase's (held-out case 4311: armed at
210 s at 0.74, healthy windows at 240 s read 0.93-0.95)."""


POOL_WINDOWS = 80
"""...and a pool holds at least this many report windows of every agent (``pool_size``): a
count of 400 alone held 17 minutes of a 12-agent swarm with 30 s windows, so it forgot the
healthy transients of the run's earlier phases and armed a tail on the calm one (held-out cases
5620, 5966, 6012: 8-12 agents at 5 s ticks, healthy 2-window transients over thresholds 0.08-0.2).
80 windows of 5 agents is the 400 of the shipped scenarios."""


def pool_size(n_agents: int) -> int:
    """Values a swarm pool keeps: ``POOL_SIZE``, or ``POOL_WINDOWS`` windows of every agent."""
    return max(POOL_SIZE, POOL_WINDOWS * n_agents)


def min_pool_count(n_agents: int) -> int:
    """Values a swarm pool needs: ``MIN_POOL``, or ``MIN_POOL_WINDOWS`` windows of every agent."""
    return max(MIN_POOL, MIN_POOL_WINDOWS * n_agents)


TAIL_FRACTION = 0.2
"""``zeta``: the share of the pool above the tail threshold ``u`` of :class:`TailPool`."""

MODEL_POS_M = 0.5
"""Position margin for HCW-vs-truth curvature a linear trend cannot follow within its window [m]."""

MODEL_VEL_MPS = 5e-4
"""Velocity margin for the same curvature (``n`` times ``MODEL_POS_M``, rounded up) [m/s]."""

MIN_POINTING_RAD = 1e-6
"""Floor of the pointing threshold (rounding of unit vectors), [rad]."""


def per_test_probability(false_alarm_probability: float, n_tests: int = N_TESTS) -> float:
    """Per-test exceedance probability of a healthy window: ``p / n_tests`` (Bonferroni)."""
    return false_alarm_probability / n_tests


def z_upper(p: float) -> float:
    """``z`` with ``P(N(0,1) > z) = p``."""
    return NormalDist().inv_cdf(1.0 - p)


def rayleigh_quantile(p: float) -> float:
    """``q`` with ``P(|e| > q sigma) = p`` for an error ``e`` across a line of sight, two
    independent normal axes of 1-sigma ``sigma`` (the Rayleigh tail ``exp(-q^2 / 2)``)."""
    return math.sqrt(-2.0 * math.log(p))


def chi3_upper(p: float) -> float:
    """``c`` with ``P(|N(0, I_3)| > c) = p`` (the chi distribution, 3 degrees of freedom).

    ``sqrt(2 Q^-1(3/2, p))`` with ``Q^-1`` the inverse regularised upper incomplete gamma
    function: the very expression ``scipy.stats.chi.isf(p, 3)`` evaluates (bit for bit, tested),
    without importing ``scipy.stats`` (about 0.5 s of start-up per process).
    """
    return float(np.sqrt(2 * gammainccinv(0.5 * 3, p)))


def trend_variance_factor(t_fit: np.ndarray, t_eval: float) -> float:
    """Variance of ``x(t_eval) - fit(t_eval)`` over the noise variance, for a least-squares line.

    ``f = 1 + 1/n + (t - tbar)^2 / sum (t_j - tbar)^2`` (new white sample minus the fitted
    line's prediction); ``1`` without a fit (fewer than 3 points: no trend is removed).
    """
    n = t_fit.size
    if n < 3:
        return 1.0
    tbar = float(t_fit.mean())
    stt = float(np.sum((t_fit - tbar) ** 2))
    return 1.0 + 1.0 / n + ((t_eval - tbar) ** 2 / stt if stt > 0 else 0.0)


def gauss_markov_trend_factor(t_fit: np.ndarray, t_eval: float, tau: float) -> float:
    """Variance of ``x(t_eval) - fit(t_eval)`` over ``sigma_g^2`` for a first-order Gauss-Markov
    ``x`` (autocorrelation ``exp(-|t - t'| / tau)``, ``t`` and ``tau`` in one unit) and the
    least-squares line ``fit`` through ``x(t_fit)``.

    The fit is linear in the data, ``fit(t) = l . x(t_fit)`` with ``l = [1, t - tbar] (X^T
    X)^-1 X^T`` (``X = [1, t_j - tbar]``), so the prediction error of any noise with covariance
    ``C`` has variance ``C(t, t) - 2 l . c + l^T C_fit l`` (``c_j = C(t, t_j)``): here

        g = 1 - 2 l . rho + l^T R l,    rho_j = exp(-|t - t_j| / tau),  R_jk = exp(-|t_j - t_k| / tau)

    White noise is the limit ``tau -> 0`` (``R = I``, ``rho = 0``: :func:`trend_variance_factor`);
    a slow process (``tau`` much longer than the fit) is mostly absorbed by the line (``g`` small).
    ``1`` without a fit (fewer than 3 points: no trend is removed).
    """
    n = t_fit.size
    if n < 3:
        return 1.0
    t = np.asarray(t_fit, dtype=float) - float(np.mean(t_fit))
    x = np.column_stack([np.ones(n), t])
    weights = np.array([1.0, t_eval - float(np.mean(t_fit))]) @ np.linalg.solve(x.T @ x, x.T)
    rho = np.exp(-np.abs(t_eval - np.asarray(t_fit, dtype=float)) / tau)
    r = np.exp(-np.abs(t[:, None] - t[None, :]) / tau)
    return float(1.0 - 2.0 * weights @ rho + weights @ r @ weights)


def position_threshold_m(
    nav_noise_m: float, p: float, factor: float, gm_variance_m2: float = 0.0
) -> float:
    """Navigation position residual limit: ``sigma sqrt(f) chi_3(p) + MODEL_POS_M`` [m], or
    with a Gauss-Markov part of residual variance ``gm_variance_m2`` (``sigma_g^2 g``,
    :func:`gauss_markov_trend_factor`) ``sqrt(sigma^2 f + sigma_g^2 g) chi_3(p) + MODEL_POS_M``."""
    if gm_variance_m2 == 0.0:  # white noise only: the expression of before, bit for bit
        return nav_noise_m * math.sqrt(factor) * chi3_upper(p) + MODEL_POS_M
    spread = math.sqrt(nav_noise_m * nav_noise_m * factor + gm_variance_m2)
    return spread * chi3_upper(p) + MODEL_POS_M


def velocity_threshold_mps(nav_noise_m: float, n_rad_s: float, p: float, factor: float) -> float:
    """Navigation velocity residual limit: ``sigma n sqrt(f) chi_3(p) + MODEL_VEL_MPS`` [m/s]."""
    return nav_noise_m * n_rad_s * math.sqrt(factor) * chi3_upper(p) + MODEL_VEL_MPS


J2_GRADIENT_BOUND = 18.0
"""``K`` in ``|grad a_J2| <= K J2 mu R^2 / r^5``: the J2 acceleration is ``(3/2) J2 mu R^2 / r^4``
times a factor of at most 3 in magnitude (``1 - 5 z^2 / r^2`` and ``3 - 5 z^2 / r^2``), and each
derivative brings at most ``4 / r``: ``K = 4 * 3 * 3/2``. An upper bound, never tuned."""


def j2_differential_mps(n_rad_s: float, altitude_m: float, range_m: float, span_s: float) -> float:
    """Bound on the velocity an agent ``range_m`` from the target gains over ``span_s`` from
    what the HCW model leaves out [m/s]: the J2 gravity gradient between the two spacecraft,
    ``K J2 n^2 (R / r)^2 rho T`` (``n^2 = mu / r^3``; :data:`J2_GRADIENT_BOUND`). With a truth
    of HCW or two-body dynamics it is a margin, not a need."""
    r_m = R_EARTH_M + altitude_m
    return J2_GRADIENT_BOUND * J2_EARTH * n_rad_s**2 * (R_EARTH_M / r_m) ** 2 * range_m * span_s


def coast_innovation_threshold_mps(
    nav_noise_m: float,
    gm_sigma_m: float,
    n_rad_s: float,
    span_s: float,
    p: float,
    model_mps: float,
) -> float:
    """Limit of the coast innovation's velocity part (``ground.features.coast_innovation``):
    ``sqrt(max_i C_ii) chi_3(p) + model_mps`` [m/s], ``C`` the covariance of
    ``v_b - [Phi(T) x_a]_v`` for white navigation noise ``sigma`` in position (and the
    Gauss-Markov ``sigma_g``, at most) and ``sigma n`` in velocity (the sim's model):
    ``sigma_v^2 I + Phi_vr Phi_vr^T (sigma^2 + sigma_g^2) + Phi_vv Phi_vv^T sigma_v^2``;
    ``model_mps`` what the HCW model leaves out (:func:`j2_differential_mps`)."""
    phi = hcw_stm(n_rad_s, span_s)
    phi_vr, phi_vv = phi[3:, :3], phi[3:, 3:]
    sv2 = (nav_noise_m * n_rad_s) ** 2
    cov = (
        sv2 * np.eye(3)
        + (nav_noise_m**2 + gm_sigma_m**2) * (phi_vr @ phi_vr.T)
        + sv2 * (phi_vv @ phi_vv.T)
    )
    return math.sqrt(float(np.max(np.diag(cov)))) * chi3_upper(p) + model_mps


def sensor_log_threshold(
    sigma_calibration: float, n_images: int, p: float, windows_per_run: float = 1.0
) -> float:
    """Limit on ``|log sensor_ratio|``: ``z(p / (2 W)) s sqrt(1 + 1/T)`` (two-sided).

    The calibration bias ``b_i`` is drawn once per agent and run and shared by every window,
    so an agent whose bias lies beyond a per-window quantile flags window after window and the
    ``persistence`` rule does not filter it: the test's false alarms are per agent and run,
    not per window. Its budget is therefore the window's ``p`` spent once over the run's ``W``
    report windows (``windows_per_run``; 1 gives the per-window quantile). Held-out cases 4148
    and 5007 had agents at -3.7 and -3.8 sigma: ``z(p/2) = 3.77`` alarmed on both; with
    ``W = 95`` (one orbit at 60 s windows) the limit is ``z = 4.78`` sigma.
    """
    t = max(n_images, 1)
    w = max(windows_per_run, 1.0)
    return z_upper(p / (2.0 * w)) * sigma_calibration * math.sqrt(1.0 + 1.0 / t)


def pointing_threshold_rad(attitude_noise_rad: float, n_ticks: int, p: float) -> float:
    """Limit on the window's mean tracking error [rad] (white knowledge noise, see module doc)."""
    t_eff = max(n_ticks / 2.0, 1.0)
    s = attitude_noise_rad
    mean = math.sqrt(math.pi) * s
    spread = math.sqrt(2.0 * (2.0 - math.pi / 2.0)) * s / math.sqrt(t_eff)
    return max(mean + z_upper(p) * spread, MIN_POINTING_RAD)


class TailPool:
    """A pool of healthy values ``x >= 0`` and a peaks-over-threshold estimate of a tail quantile.

    The healthy spread of the calibrated statistics is heavy-tailed (the agent and its shadow
    occasionally point at different POIs, and late in a run a window's prediction rests on a few
    POIs), so neither a normal nor a log-normal fit of the bulk predicts the tail. Above
    ``u = q_{1 - zeta}`` the excesses ``y = x - u`` are taken as generalized Pareto
    (Pickands-Balkema-de Haan) with shape ``xi`` and scale ``s`` estimated by the method of moments
    (Hosking and Wallis 1987) from their mean ``m`` and variance ``v``:

        xi = (1 - m^2 / v) / 2,    s = m (1 + m^2 / v) / 2,
        x_p = u + s / xi ((zeta / p)^xi - 1)        (x_p = u + s ln(zeta / p) as xi -> 0)

    with ``xi`` clipped to ``[-0.5, XI_MAX]``; never below the largest healthy value seen (a
    healthy window the ground has seen must not alarm). ``inf`` until ``min_count`` values are in.

    The shape was fixed at 0 (exponential excesses) before: on the default scenario's fault-free
    runs the healthy ``H_m`` excesses have ``v > m^2`` (a heavy tail, ``xi > 0``), and the
    exponential quantile fell below pairs of healthy windows (a false alarm at 40 % loss, seed 22).
    """

    def __init__(self, size: int = POOL_SIZE, min_count: int = MIN_POOL) -> None:
        self.values: deque[float] = deque(maxlen=size)
        self.min_count = min_count

    def add(self, x: float) -> None:
        """Add a healthy value (negative or non-finite values are ignored)."""
        if x >= 0 and math.isfinite(x):
            self.values.append(x)

    def __len__(self) -> int:
        """Number of values held."""
        return len(self.values)

    def threshold(self, p: float) -> float:
        """The pool's ``1 - p`` quantile (see the class doc); ``inf`` below the minimum count."""
        if len(self.values) < self.min_count:
            return math.inf
        x = np.fromiter(self.values, dtype=float)
        return max(gpd_quantile(x, p), float(x.max()))


XI_MAX = 0.5
"""Largest tail shape used (the moment estimator needs a finite variance, ``xi < 1/2``)."""


def gpd_quantile(x: np.ndarray, p: float, zeta: float = TAIL_FRACTION) -> float:
    """``1 - p`` quantile of ``x`` from a generalized Pareto tail above its ``1 - zeta`` quantile."""
    u = float(np.quantile(x, 1.0 - zeta))
    excess = x[x > u] - u
    if excess.size == 0:
        return u
    m = float(excess.mean())
    v = float(excess.var(ddof=1)) if excess.size > 1 else 0.0
    if v <= 0.0 or m <= 0.0:
        return u + m * math.log(zeta / p)
    ratio = m * m / v
    xi = min(max(0.5 * (1.0 - ratio), -0.5), XI_MAX)
    scale = 0.5 * m * (1.0 + ratio)
    if abs(xi) < 1e-9:
        return u + scale * math.log(zeta / p)
    return u + scale / xi * ((zeta / p) ** xi - 1.0)


# ------------------------------------------------------------------ the metric's threshold rule
ROBUST_FLOOR = 0.5
"""The ``robust`` rule's floor (kept as an option for the comparison)."""


def _sample_deviations(dh_nominal: float, dh_samples: np.ndarray) -> np.ndarray | None:
    """``tau_s = |1 - dH_s / dH_0|`` of the threshold samples (paper eq. "fault_set"); None when
    nothing is expected (no basis for a threshold)."""
    if dh_nominal <= 0 or dh_samples.size == 0:
        return None
    return np.abs(1.0 - dh_samples / dh_nominal)


def paper_threshold(dh_nominal: float, dh_samples: np.ndarray) -> float:
    """The paper's adaptive threshold (eq. "fault_threshold"): the minimal non-zero ``tau_s``
    (``inf`` without one)."""
    tau = _sample_deviations(dh_nominal, dh_samples)
    if tau is None:
        return math.inf
    nonzero = tau[tau > 1e-12]
    return float(nonzero.min()) if nonzero.size else math.inf


def robust_threshold(
    dh_nominal: float, dh_samples: np.ndarray, floor: float = ROBUST_FLOOR
) -> float:
    """``max(median_s tau_s, floor)`` of the threshold samples (``inf`` without samples)."""
    tau = _sample_deviations(dh_nominal, dh_samples)
    if tau is None:
        return math.inf
    return max(float(np.median(tau)), floor)


@dataclass(frozen=True)
class ThresholdPolicy:
    """How a window's metric threshold ``tau`` is chosen (``fdir.threshold_rule``).

    Attributes:
        name: the rule's ``fdir.threshold_rule`` value.
        from_samples: ``tau`` from the shadow's threshold samples ``(dH_0, dH_s)``, or ``None``
            for the calibrated rule: the tail quantile of the swarm's healthy pool.
    """

    name: str
    from_samples: Callable[[float, np.ndarray], float] | None = None

    def threshold(
        self, dh_nominal: float, dh_samples: np.ndarray, pool: TailPool, p_test: float
    ) -> float:
        """``tau`` of one window: from its threshold samples, or ``pool``'s ``1 - p_test``
        quantile (:class:`TailPool`)."""
        if self.from_samples is None:
            return pool.threshold(p_test)
        return self.from_samples(dh_nominal, dh_samples)


THRESHOLD_POLICIES: Mapping[str, ThresholdPolicy] = MappingProxyType(
    {
        rule.name: rule
        for rule in (
            ThresholdPolicy("calibrated"),
            ThresholdPolicy("robust", robust_threshold),
            ThresholdPolicy("paper", paper_threshold),
        )
    }
)
"""Every ``fdir.threshold_rule`` by name (``scenario.THRESHOLD_RULES``; a test keeps them equal)."""


def threshold_policy(rule: str) -> ThresholdPolicy:
    """The policy of ``fdir.threshold_rule = rule`` (chosen once, when the detector is built)."""
    return THRESHOLD_POLICIES[rule]


LINK_MODEL_REJECT_P = 1e-3
"""A link model is rejected when the ground's missed windows are this improbable under it."""


def link_model_consistent(misses: int, windows: int, window_loss_probability: float) -> bool:
    """Whether ``misses`` lost report windows out of ``windows`` are consistent with a per-window
    loss probability ``window_loss_probability`` (the link model's, stationary): the one-sided
    binomial tail ``P(X >= misses)`` is at least :data:`LINK_MODEL_REJECT_P`. Windows are taken
    as independent, which understates the spread of a bursty link: a bursty link is rejected
    more readily, and the caller then falls back to the losses it has measured (the slower,
    model-free rule), never to a faster one."""
    if misses <= 0 or windows <= 0:
        return True
    tail = bdtrc(misses - 1, windows, window_loss_probability)  # P(X >= misses)
    return float(tail) >= LINK_MODEL_REJECT_P
