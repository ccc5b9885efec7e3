"""The ground's estimate of each agent's time-correlated navigation error: where it aims from.

An agent points its camera from its *navigation* position (``AgentCore._pointing``) and images
from its *true* one. With a first-order Gauss-Markov navigation error (``[sensor]
nav_gm_sigma_m``, ``nav_gm_tau_s``: the healthy noise real navigation solutions have) the two
differ by an offset ``g`` that lasts for minutes, and the camera misses the POI it aims at by the
angle ``g`` subtends at the target's range -- a third of a 6 deg cone for 1.5 m at 37 m. The
shadow (``ground.shadow``) flies the plan and, aiming from the plan too, predicted a perfectly
aimed camera: held-out fault-free case 2711 (12 agents, assigned PROs, ``sigma_g`` = 0.5 m) read
``dH`` 0.5-0.8x its prediction for 20 windows and then 1.3-1.8x for 19 (the same target as its
shadow's each tick; the agent's navigation 1.0-1.9 m off the plan, of which 1.1-1.85 m was the
Gauss-Markov error and 0.1-0.5 m the truth's own offset with the white noise), and the improved
side's sequential test raised a false ``spurious_report``. So in ``"full"`` evidence, where each
report carries the navigation position, the shadow aims from ``plan + g_hat``
(``ShadowSwarm.aim_offset_m``) and images from the plan.

Model, per LVLH axis, at the report ticks ``t_k`` (paper: none -- the paper's agents navigate
perfectly; this is the shadow's model of the healthy noise of ``sim.faults.NavMarkov``)::

    g_k = a_k g_{k-1} + q_k,    a_k = exp(-(t_k - t_{k-1}) / tau),  Var q_k = sigma_g^2 (1 - a_k^2)
    y_k = (nav - plan)_k = g_k + w_k,                                Var w_k = sigma_w^2

a scalar Kalman filter (the axes are independent and alike, so one variance serves all three).
The truth's own offset from the plan is folded into ``w``: a station-kept agent flies within
centimetres to decimetres of its plan, and what the filter cannot tell from navigation error it
attributes to it. Two guards keep a fault out of the healthy aim: a window whose position test
flagged (``pos_dev_m > pos_thr_m``: a navigation bias, an orbit fault) updates nothing (the
estimate only decays), and the estimate is held within ``CLIP_SIGMAS`` of ``sigma_g`` per axis (a
Gauss-Markov error beyond it is rarer than 3e-3 per axis: an offset that large is not the healthy
noise). With ``sigma_g = 0`` (white navigation noise only, the default) the filter is off and the
shadow aims from the plan as before: a white error cannot be predicted.

Pure: numpy and the standard library.
"""

from __future__ import annotations

import math

import numpy as np

CLIP_SIGMAS = 3.0
"""The estimate is held within this many ``sigma_g`` per axis (module doc)."""


class NavErrorFilter:
    """Per-agent Kalman estimate of the Gauss-Markov navigation error (module doc).

    Args:
        n_agents: agents.
        sigma_g_m: steady-state 1-sigma of the error per axis [m] (``sensor.nav_gm_sigma_m``).
        tau_s: its correlation time [s] (``sensor.nav_gm_tau_s``).
        sigma_w_m: the white navigation noise per axis [m] (``sensor.nav_noise_m``).
    """

    def __init__(self, n_agents: int, sigma_g_m: float, tau_s: float, sigma_w_m: float) -> None:
        self.sigma_g_m = float(sigma_g_m)
        self.tau_s = float(tau_s)
        self.r_m2 = float(sigma_w_m) ** 2
        self.mean_m = np.zeros((n_agents, 3))
        self.var_m2 = np.full(n_agents, self.sigma_g_m**2)
        self.t_s = np.zeros(n_agents)

    @property
    def enabled(self) -> bool:
        """Whether there is a time-correlated error to estimate (``sigma_g > 0``)."""
        return self.sigma_g_m > 0.0 and math.isfinite(self.tau_s) and self.tau_s > 0.0

    def decay(self, dt_s: float) -> float:
        """``a = exp(-dt / tau)``: the expected fraction of the error left after ``dt_s``."""
        return math.exp(-max(dt_s, 0.0) / self.tau_s) if self.enabled else 0.0

    def _predict(self, agent: int, t_s: float) -> None:
        a = self.decay(t_s - self.t_s[agent])
        self.mean_m[agent] *= a
        self.var_m2[agent] = a * a * self.var_m2[agent] + self.sigma_g_m**2 * (1.0 - a * a)
        self.t_s[agent] = max(t_s, self.t_s[agent])

    def update(self, agent: int, t_s: float, nav_minus_plan_m: np.ndarray, *, clean: bool) -> None:
        """Fold in one report: its navigation position's offset from the plan at ``t_s``
        (``clean``: the window's position test passed; otherwise only the prediction step)."""
        if not self.enabled:
            return
        self._predict(agent, t_s)
        y = np.asarray(nav_minus_plan_m, dtype=float)
        if not clean or y.shape != (3,) or not np.isfinite(y).all():
            return
        p = self.var_m2[agent]
        gain = p / (p + self.r_m2) if p + self.r_m2 > 0.0 else 1.0
        limit = CLIP_SIGMAS * self.sigma_g_m
        self.mean_m[agent] = np.clip(
            self.mean_m[agent] + gain * (y - self.mean_m[agent]), -limit, limit
        )
        self.var_m2[agent] = (1.0 - gain) * p

    def variance_m2(self, agent: int, t_s: float) -> float:
        """The estimate's error variance per axis at ``t_s`` (at or after the last update) [m^2]:
        the last update's posterior carried forward by the model, ``a^2 P + sigma_g^2 (1 - a^2)``
        (the error's own walk since the report: what the shadow's aim cannot know)."""
        if not self.enabled:
            return 0.0
        a = self.decay(t_s - self.t_s[agent])
        return float(a * a * self.var_m2[agent] + self.sigma_g_m**2 * (1.0 - a * a))

    def estimate_m(self, agent: int, t_s: float) -> np.ndarray:
        """(3,) the expected error at ``t_s`` (at or after the last update), LVLH [m]."""
        if not self.enabled:
            return np.zeros(3)
        return self.mean_m[agent] * self.decay(t_s - self.t_s[agent])
