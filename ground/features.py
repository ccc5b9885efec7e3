"""The detector's window statistics: the paper's fault metric and performance class, and the
feature tests' residuals on the reported telemetry (docs/fdir.md; the module doc of
``ground.fdir`` lists them).

Pure: numpy and the standard library.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_fdir.ground.nav_error import NavErrorFilter
from swarm_fdir.ground.shadow import ShadowSwarm
from swarm_fdir.ground.state import AgentFdirState
from swarm_fdir.ground.thresholds import (
    MODEL_POS_M,
    chi3_upper,
    coast_innovation_threshold_mps,
    gauss_markov_trend_factor,
    j2_differential_mps,
    pointing_threshold_rad,
    position_threshold_m,
    sensor_log_threshold,
    trend_variance_factor,
    velocity_threshold_mps,
)
from swarm_fdir.inspection.flight import execution_spread
from swarm_fdir.inspection.orbits import hcw_stm
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.views import step_model
from swarm_fdir.wire.schema import Report

TREND_WINDOWS = 10
"""Windows of the healthy linear trend of the state deviation from the PRO (``trend``)."""

RANGE_TEST_IMAGES = 10
"""Fewest images (claimed, and predicted by the shadow) for a window's range test
(``range_log_ratio``): below it one image's range moves the mean by more than the lie."""

KINEMATIC_WINDOWS = 2 * TREND_WINDOWS
"""Windows over which :func:`kinematic_drift` compares the position's change with the integral
of the velocity (``fdir.drift_test = "kinematic"``)."""


def kinematic_drift(
    deviations: list[tuple[int, np.ndarray]],
    dt_s: float,
    nav_noise_m: float,
    n_rad_s: float,
    gm_sigma_m: float = 0.0,
    gm_tau_s: float = math.inf,
) -> tuple[np.ndarray, float]:
    """``(D, var)``: the reported position's change over ``deviations`` minus what the reported
    velocity integrates to, and the per-axis variance of ``D`` for a healthy agent.

    ``deviations`` are ``(tick, (6,) state - plan)`` of consecutive windows. The plan's state
    and the truth's both obey ``dr/dt = v`` (LVLH, rotating frame), so whatever the dynamics
    -- J2 drift off the HCW plan, an orbit fault's velocity error -- the position's deviation
    changes by the integral of the velocity's:

        D = dev_r(t_L) - dev_r(t_0) - sum_k (t_k - t_(k-1)) (dev_v(t_k) + dev_v(t_(k-1))) / 2

    (trapezoid rule over the window ends; its error for a drift varying at the orbit rate is
    below a millimetre at 120 s windows). A navigation error that grows -- an incipient bias,
    which a free linear trend follows as it follows J2 drift -- moves the reported position
    without its velocity: ``D`` is that growth. Healthy, ``D`` is noise only: the white position
    noise at both ends (``2 sigma^2``), the Gauss-Markov part's change over ``T = t_L - t_0``
    (``2 sigma_g^2 (1 - exp(-T / tau))``) and the white velocity noise (``sigma n``, the sim's
    model) through the trapezoid weights ``w_j`` (``sigma_v^2 sum w_j^2``).
    """
    t_s = np.array([t for t, _ in deviations], dtype=float) * dt_s
    dev = np.array([d for _, d in deviations])
    if len(t_s) < 2:
        return np.zeros(3), math.inf
    step = np.diff(t_s)
    integral = np.sum(step[:, None] * (dev[1:, 3:] + dev[:-1, 3:]) / 2.0, axis=0)
    drift = dev[-1, :3] - dev[0, :3] - integral
    weights = np.zeros(len(t_s))
    weights[1:] += step / 2.0
    weights[:-1] += step / 2.0
    span = float(t_s[-1] - t_s[0])
    var = (
        2.0 * nav_noise_m**2
        + 2.0 * gm_sigma_m**2 * (1.0 - math.exp(-span / gm_tau_s))
        + (nav_noise_m * n_rad_s) ** 2 * float(np.sum(weights**2))
    )
    return drift, var


def coast_innovation(
    before: tuple[int, np.ndarray] | None,
    after: tuple[int, np.ndarray],
    dt_s: float,
    n_rad_s: float,
) -> float | None:
    """``|v_dev(b) - [Phi(T) x_dev(a)]_v|`` [m/s]: how far the velocity deviation from the plan
    at the window's end is from where the HCW model carries the one at its start, ``Phi`` the
    HCW transition matrix over ``T = t_b - t_a`` (``inspection.orbits.hcw_stm``); ``None``
    without a window before.

    The plan (a PRO, or the planned flight with its commanded impulses) and the truth obey the
    same relative dynamics up to what HCW leaves out, so the deviation ``x_dev = x - x_plan``
    obeys ``x_dev' = A x_dev + (J2 gradient across the range) + (impulses not in the plan)``:
    for a healthy agent this is navigation noise and a small J2 term however long the window
    (a 600 s report gap as much as 60 s), while an orbit actuator's impulses (or a thruster
    bias) add their delta-v. A smooth J2 drift that a straight-line trend no longer follows
    after a long gap keeps this small: ``FdirDetector`` lets such a *coasting* window feed the
    velocity trend (docs/fdir.md, "The coast test")."""
    if before is None:
        return None
    (tick_a, dev_a), (tick_b, dev_b) = before, after
    span_s = (tick_b - tick_a) * dt_s
    if span_s <= 0:
        return None
    carried = hcw_stm(n_rad_s, span_s) @ np.asarray(dev_a, dtype=float)
    return float(np.linalg.norm(np.asarray(dev_b, dtype=float)[3:] - carried[3:]))


def performance_class(dh: float, dh_pred: float) -> str:
    """Paper Table 1: ``deteriorating`` or ``improved`` (``nominal`` when x == 1)."""
    if np.sign(dh) != np.sign(dh_pred):
        return "deteriorating"
    x = dh / dh_pred
    if x < 1:
        return "deteriorating"
    return "improved" if x > 1 else "nominal"


def fault_metric(
    dh: float, dh_pred: float, guard: float, unexpected: float = math.inf
) -> float | None:
    """``|1 - dH/dH_pred|`` (paper eq. "fault_metric"); None when ``|dH_pred| <= guard``.

    A guarded window with unexpected progress (``dH > max(guard, unexpected)``, ``unexpected``
    being a share of the agent's typical window increment) returns ``inf``: the agent claims
    information the plan says it could not get. ``inf`` exceeds every finite threshold.
    """
    if abs(dh_pred) <= guard:
        return math.inf if dh > max(guard, unexpected) else None
    return abs(1.0 - dh / dh_pred)


def band_metric(
    dh: float,
    dh_pred: float,
    band: tuple[float, float],
    guard: float,
    unexpected: float = math.inf,
) -> float | None:
    """The fault metric against the nearest prediction of the visibility band (``ground.shadow``).

    The paper's ``|1 - dH/dH_ref|`` (eq. "fault_metric") with ``dH_ref`` the point of
    ``[dH_lo, dH_hi]`` nearest to ``dH``: 0 inside the band (what a healthy agent somewhere in its
    position band could have gathered), ``dH/dH_hi - 1`` above it, ``1 - dH/dH_lo`` below it; a
    degenerate band (``lo = hi = dH_pred``: no POI at the edge of visibility) gives the paper's
    metric exactly, and it is never above it. A window exceeds only if this exceeds ``tau``
    (``_decide``): the report is more than ``tau`` from *every* prediction of the band. The
    guard is :func:`fault_metric`'s, with unexpected progress only above ``dH_hi``; below a band
    whose low edge is within the guard a non-negative ``dH`` is explained (0).
    """
    lo, hi = band
    if abs(dh_pred) <= guard:
        return fault_metric(dh, dh_pred, guard, max(unexpected, hi))
    if dh > hi:
        return dh / hi - 1.0
    if dh >= lo:
        return 0.0
    if lo <= guard:
        return 0.0 if dh >= 0 else math.inf
    return 1.0 - dh / lo


class FeatureExtractor:
    """The feature tests' statistics of one report window, against the scenario's noise.

    Args:
        scenario: the (public) scenario: sensor noise, tick, run length.
        world: the PROs and the mean motion.
        shadow: the ground's shadow swarm (predictions; the visibility band it sets).
        p_test: the per-test false-alarm probability (``thresholds.per_test_probability``).
    """

    def __init__(
        self, scenario: Scenario, world: World, shadow: ShadowSwarm, p_test: float
    ) -> None:
        self.world = world
        self.shadow = shadow
        self.p_test = p_test
        self.dt_s = scenario.time.dt_s
        self.step_model = step_model(scenario)
        self.nav_noise_m = scenario.sensor.nav_noise_m
        self.sigma_calibration = scenario.sensor.sigma_calibration_noise
        # time-correlated navigation error (``sensor.nav_gm_sigma_m``; 0: white noise only)
        self.gm_sigma_m = scenario.sensor.nav_gm_sigma_m
        self.gm_tau_ticks = scenario.sensor.nav_gm_tau_s / scenario.time.dt_s
        self.gm_tau_s = scenario.sensor.nav_gm_tau_s
        # where each agent aims from (ground.nav_error): the reports' navigation positions,
        # "full" evidence only (the paper's reports carry none)
        self.nav_error = NavErrorFilter(
            scenario.agents.count,
            self.gm_sigma_m if scenario.fdir.evidence == "full" else 0.0,
            self.gm_tau_s,
            self.nav_noise_m,
        )
        self.kinematic = scenario.fdir.drift_test == "kinematic"
        self.altitude_m = scenario.orbit.altitude_m
        # the camera's calibration bias is one draw per run: its test spends p once per run
        self.windows_per_run = scenario.time.duration_s / scenario.fdir.report_interval_s
        self.dv_sigmas = (
            scenario.planning.dv_magnitude_sigma,
            scenario.planning.dv_direction_sigma_rad,
        )

    def of_window(
        self, st: AgentFdirState, agent: int, a: Report | None, b: Report, tick_a: int, tick_b: int
    ) -> dict[str, float]:
        """The feature tests' statistics and thresholds of window ``(a, b]`` of ``agent``
        (module doc of ``ground.fdir``); records the window's state deviation in ``st`` and
        sets the shadow's visibility band of the agent for the coming windows."""
        # the plan's state: on the PRO, or along the planned flight with its commanded delta-v
        pro = self.world.planned_state_lvlh(agent, tick_b * self.dt_s)
        dev = np.concatenate([np.asarray(b.nav_pos_lvlh_m), np.asarray(b.nav_vel_lvlh_mps)]) - pro
        trend, factor = self.trend(st, tick_b)
        gm_var = self.gauss_markov_variance_m2(st, tick_b)
        resid = dev - trend
        before = st.deviations[-1] if st.deviations else None
        coast = coast_innovation(before, (tick_b, dev), self.dt_s, self.world.n_rad_s)
        st.deviations.append((tick_b, dev))
        ticks = tick_b - tick_a
        pos_thr = position_threshold_m(self.nav_noise_m, self.p_test, factor, gm_var)
        vel_thr = velocity_threshold_mps(self.nav_noise_m, self.world.n_rad_s, self.p_test, factor)
        if self.world.flight is not None:  # a planned maneuver: its execution error is healthy
            spread_m, spread_mps = execution_spread(
                self.world.flight.agents[agent],
                self.world.n_rad_s,
                tick_b * self.dt_s,
                *self.dv_sigmas,
            )
            pos_thr += chi3_upper(self.p_test) * spread_m
            vel_thr += chi3_upper(self.p_test) * spread_mps
        step = (
            float(np.linalg.norm(resid[:3] - st.last_resid_m))
            if st.last_pos_flagged and st.last_resid_m is not None
            else 0.0
        )
        st.last_resid_m = resid[:3].copy()
        st.resid_history.append((tick_b, st.last_resid_m))
        # the shadow's visibility band for the coming windows: the healthy offset from the plan
        # (the fitted trend) and the position test's noise bound around it (ground.shadow)
        self.shadow.band_offset_m[agent] = trend[:3]
        self.shadow.band_m[agent] = pos_thr
        st.last_pos_flagged = float(np.linalg.norm(resid[:3])) > pos_thr
        self._aim(agent, tick_b, dev[:3], clean=not st.last_pos_flagged)
        feats = {
            "pos_dev_m": float(np.linalg.norm(resid[:3])),
            "vel_dev_mps": float(np.linalg.norm(resid[3:])),
            "pos_dev_raw_m": float(np.linalg.norm(dev[:3])),
            "pos_thr_m": pos_thr,
            # nav-bias hypothesis: the residual holds still between two flagged windows
            "pos_step_m": step,
            "pos_step_thr_m": position_threshold_m(
                self.nav_noise_m, self.p_test, 2.0 * factor, 2.0 * gm_var
            ),
            "vel_thr_mps": vel_thr,
            "sensor_log_thr": sensor_log_threshold(
                self.sigma_calibration, ticks, self.p_test, self.windows_per_run
            ),
            "pointing_thr_rad": pointing_threshold_rad(
                self.step_model.attitude_noise_rad, ticks, self.p_test
            ),
        }
        if coast is not None and before is not None:  # the coast test's statistic and limit
            span_s = (tick_b - before[0]) * self.dt_s
            range_m = max(
                float(np.linalg.norm(b.nav_pos_lvlh_m)),
                float(np.linalg.norm(a.nav_pos_lvlh_m)) if a else 0.0,
            )
            feats["coast_innov_mps"] = coast
            feats["coast_thr_mps"] = coast_innovation_threshold_mps(
                self.nav_noise_m,
                self.gm_sigma_m,
                self.world.n_rad_s,
                span_s,
                self.p_test,
                j2_differential_mps(self.world.n_rad_s, self.altitude_m, range_m, span_s),
            )
        if self.kinematic:  # fdir.drift_test = "kinematic": the drift the velocity explains
            # one side of a restart of the planned flight (``trend_from_tick``), and a navigation
            # correction moves the reported position without its velocity: the windows before
            # its executed ack are another navigation solution's
            after_restart = tick_b >= st.trend_from_tick
            since = [
                d
                for d in st.deviations[-(KINEMATIC_WINDOWS + 1) :]
                if (st.trend_from_tick < 0 or (d[0] >= st.trend_from_tick) == after_restart)
                and d[0] > st.nav_corrected_tick
            ]
            drift, var = kinematic_drift(
                since,
                self.dt_s,
                self.nav_noise_m,
                self.world.n_rad_s,
                self.gm_sigma_m,
                self.gm_tau_s,
            )
            feats["kin_drift_m"] = float(np.linalg.norm(drift))
            feats["kin_thr_m"] = math.sqrt(var) * chi3_upper(self.p_test) + MODEL_POS_M
        d_gain = b.gain_sum - (a.gain_sum if a else 0.0)
        d_inv = b.inv_range_sq_sum - (a.inv_range_sq_sum if a else 0.0)
        d_obs = b.n_obs - (a.n_obs if a else 0)
        nominal_gain = self.dt_s / self.step_model.variance_coeff * d_inv
        feats["sensor_ratio"] = d_gain / nominal_gain if nominal_gain > 0 else 1.0
        feats["sensor_valid"] = float(nominal_gain > 0 and d_gain > 0)
        feats["pointing_err_rad"] = (
            b.pointing_err_sum_rad - (a.pointing_err_sum_rad if a else 0.0)
        ) / (tick_b - tick_a)
        # geometry the agent cannot fake: no image is closer than the nearest POI to its camera,
        # whose position is the plan's up to the reported offset from it (and the nav noise)
        dev_a = st.deviations[-2][1][:3] if len(st.deviations) > 1 else np.zeros(3)
        offset_m = max(float(np.linalg.norm(dev[:3])), float(np.linalg.norm(dev_a)))
        feats["range_claim_m"] = (d_obs / d_inv) ** 0.5 if d_inv > 0 and d_obs > 0 else math.inf
        feats["range_floor_m"] = (
            self.shadow.closest_range_m(agent, tick_a, tick_b) - offset_m - pos_thr
        )
        feats.update(self.range_test(agent, tick_a, tick_b, d_obs, offset_m, feats))
        feats["range_resid_m"] = (
            (
                (b.range_sum_m - (a.range_sum_m if a else 0.0))
                - (b.nav_range_sum_m - (a.nav_range_sum_m if a else 0.0))
            )
            / d_obs
            if d_obs > 0
            else 0.0
        )
        dh = b.h_i - (a.h_i if a else 0.0)
        dh_pred = self.shadow.predicted(agent, tick_a, tick_b)
        g_pred = self.shadow.predicted_gain(agent, tick_a, tick_b)
        if d_gain > 0 and g_pred > 0 and dh_pred > 0:
            feats["psi_ratio"] = (dh / d_gain) / (dh_pred / g_pred)
            feats["psi_valid"] = 1.0
        else:
            feats["psi_ratio"], feats["psi_valid"] = 1.0, 0.0
        return feats

    def range_test(
        self,
        agent: int,
        tick_a: int,
        tick_b: int,
        d_obs: int,
        offset_m: float,
        feats: dict[str, float],
    ) -> dict[str, float]:
        """The range test's statistic and allowance of window ``(a, b]`` (issue 36), or nothing.

        ``range_log_ratio = ln(r_claim / r_pred)``: the report's range claim
        ``r_claim = sqrt(n_obs / sum 1/d^2)`` (``range_claim_m``, the window's images) against
        the same mean over the images the shadow predicts from the plan
        (``ShadowSwarm.predicted_range_m``). A healthy camera's images are where the geometry
        puts them, so the ratio is ~1 whatever the agent's information does (close-in suite
        case 2119: within 5 % while ``dH / dH_pred`` ranged over 0.01-8); a consistent liar
        books its images at ``d / sqrt(x)`` (``sim/faults.py``: the one way to inflate its
        information and keep every per-image ratio healthy), ``ln(1 / sqrt(x))`` below: x1.68
        reads -0.26, x2.16 -0.38.

        ``range_allow = ln(r_pred / (r_pred - s))`` is what the geometry alone allows: the
        camera is off its plan by the reported offset (``offset_m``, the larger of the window's
        two reported deviations: J2 drift, metres per orbit) plus one sigma of navigation error
        (white and Gauss-Markov), and a camera ``s`` closer along the line of sight sees every
        POI up to ``s`` closer. The detector (``FdirDetector._range_sequential``) pools healthy
        windows' excess ``max(0, |ln| - allow)`` and runs a CUSUM of the tail p-values of
        ``-range_log_ratio - range_allow``: the allowance carries the range dependence (at
        170 m the default scenario's two orbits of drift read -2 %, within an allowance of
        2.7 %; a pooled threshold of the raw ratio, 1.8 %, raised a false alarm), the pool what
        the geometry does not explain (the shadow's other pointing and visibility edges).

        Left out (no statistic): fewer than ``RANGE_TEST_IMAGES`` claimed or predicted images,
        a predicted mean range within ``s``, or a range floor ``<= 0`` (the camera may be at
        the surface, where the shadow's ray cast occludes what the truth sees).

        Tuned on the 2000, 2078 and 2122 suite slices and the shipped scenarios, and on case
        2180 of the 2172 slice (its false alarm made the test a CUSUM); reported on the 2172
        slice and, held out for the final form, the 2210 slice (docs/fdir-results.md).
        """
        range_pred = self.shadow.predicted_range_m(agent, tick_a, tick_b)
        images_pred = self.shadow.predicted_images(agent, tick_a, tick_b)
        along_m = offset_m + math.hypot(self.nav_noise_m, self.gm_sigma_m)
        if (
            min(d_obs, images_pred) < RANGE_TEST_IMAGES
            or not math.isfinite(range_pred)
            or range_pred <= along_m
            or feats["range_floor_m"] <= 0.0
        ):
            return {}
        return {
            "range_log_ratio": math.log(feats["range_claim_m"] / range_pred),
            "range_allow": math.log(range_pred / (range_pred - along_m)),
        }

    def _aim(self, agent: int, tick_b: int, nav_minus_plan_m: np.ndarray, *, clean: bool) -> None:
        """The shadow's aim for the coming ticks: the navigation error estimated from this
        report (``ground.nav_error``), decayed to the shadow's next tick."""
        if not self.nav_error.enabled:
            return
        self.nav_error.update(agent, tick_b * self.dt_s, nav_minus_plan_m, clean=clean)
        t_s = self.shadow.tick * self.dt_s
        self.shadow.aim_from(
            agent, self.nav_error.estimate_m(agent, t_s), self.nav_error.variance_m2(agent, t_s)
        )

    def trend(self, st: AgentFdirState, tick: int) -> tuple[np.ndarray, float]:
        """(6,) the healthy trend of the state deviation from the PRO, extrapolated to ``tick``,
        and the variance factor of the residual (``thresholds.trend_variance_factor``).

        J2 (and any unmodelled perturbation) makes a healthy agent drift slowly and smoothly off
        its HCW PRO -- metres per orbit, growing about linearly. A straight-line fit over the last
        ``TREND_WINDOWS`` windows not flagged by a position or velocity test follows that drift; a fault shows as a
        residual from it (a navigation bias as a step, an orbit fault as a growing residual with
        a velocity residual).
        """
        history = st.trend_history(tick)
        out, factor = np.zeros(6), 1.0
        for comp, part in ((0, slice(0, 3)), (1, slice(3, 6))):
            hist = [(t, d[part]) for t, d, clean in history if clean[comp]][-TREND_WINDOWS:]
            if len(hist) < 3:
                continue
            t = np.array([h[0] for h in hist], dtype=float)
            d = np.array([h[1] for h in hist])
            slope, intercept = np.polyfit(t, d, 1)
            out[part] = intercept + slope * tick
            factor = max(factor, trend_variance_factor(t, float(tick)))
        return out, factor

    def gauss_markov_variance_m2(self, st: AgentFdirState, tick: int) -> float:
        """Per-axis variance of the position residual's Gauss-Markov part [m^2]: ``sigma_g^2 g``
        (``thresholds.gauss_markov_trend_factor`` over the ticks the position trend is fitted
        on); 0 without time-correlated navigation error (``sensor.nav_gm_sigma_m = 0``)."""
        if self.gm_sigma_m == 0.0:
            return 0.0
        ticks = [t for t, _, clean in st.trend_history(tick) if clean[0]][-TREND_WINDOWS:]
        g = gauss_markov_trend_factor(np.array(ticks, dtype=float), float(tick), self.gm_tau_ticks)
        return self.gm_sigma_m**2 * g
