"""The detector's window statistics: the paper's fault metric and performance class, and the
feature tests' residuals on the reported telemetry (docs/fdir.md; the module doc of
``ground.fdir`` lists them).

Pure: numpy and the standard library.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_fdir.ground.shadow import ShadowSwarm
from swarm_fdir.ground.state import AgentFdirState
from swarm_fdir.ground.thresholds import (
    chi3_upper,
    pointing_threshold_rad,
    position_threshold_m,
    sensor_log_threshold,
    trend_variance_factor,
    velocity_threshold_mps,
)
from swarm_fdir.inspection.flight import execution_spread
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.views import step_model
from swarm_fdir.wire.schema import Report

TREND_WINDOWS = 10
"""Windows of the healthy linear trend of the state deviation from the PRO (``trend``)."""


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
        resid = dev - trend
        st.deviations.append((tick_b, dev))
        ticks = tick_b - tick_a
        pos_thr = position_threshold_m(self.nav_noise_m, self.p_test, factor)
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
        feats = {
            "pos_dev_m": float(np.linalg.norm(resid[:3])),
            "vel_dev_mps": float(np.linalg.norm(resid[3:])),
            "pos_dev_raw_m": float(np.linalg.norm(dev[:3])),
            "pos_thr_m": pos_thr,
            # nav-bias hypothesis: the residual holds still between two flagged windows
            "pos_step_m": step,
            "pos_step_thr_m": position_threshold_m(self.nav_noise_m, self.p_test, 2.0 * factor),
            "vel_thr_mps": vel_thr,
            "sensor_log_thr": sensor_log_threshold(
                self.sigma_calibration, ticks, self.p_test, self.windows_per_run
            ),
            "pointing_thr_rad": pointing_threshold_rad(
                self.step_model.attitude_noise_rad, ticks, self.p_test
            ),
        }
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

    def trend(self, st: AgentFdirState, tick: int) -> tuple[np.ndarray, float]:
        """(6,) the healthy trend of the state deviation from the PRO, extrapolated to ``tick``,
        and the variance factor of the residual (``thresholds.trend_variance_factor``).

        J2 (and any unmodelled perturbation) makes a healthy agent drift slowly and smoothly off
        its HCW PRO -- metres per orbit, growing about linearly. A straight-line fit over the last
        ``TREND_WINDOWS`` windows not flagged by a position or velocity test follows that drift; a fault shows as a
        residual from it (a navigation bias as a step, an orbit fault as a growing residual with
        a velocity residual).
        """
        history = st.trend_history()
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
