"""The predictive distribution of each agent's window increment ``dH_i`` from an ensemble of
perturbed shadows (``fdir.evidence = "task"``, issue 36).

The task-aware detector compares the reported ``dH_i`` with the shadow's ``dH_i^pred`` (paper
eq. "fault_metric"). Its calibrated threshold needs a pool of the swarm's healthy windows
(``ground.thresholds.TailPool``: 8 windows of every agent, about 900 s on ``short.toml``), so
without it the task-aware test cannot fire in the first windows of a run. This module gives each
window a predictive distribution from the modelled noise instead, available from the first
window:

* ``K`` members per agent fly the plan offset by a draw of the healthy position band (``N(0,
  s_p^2)`` per axis, ``s_p`` the position test's noise bound over its chi quantile, redrawn at
  every report tick: the J2 drift and navigation error the task evidence does not report;
  tried 2026-12-24 and not kept: an AR(1) draw at the Gauss-Markov error's correlation time,
  no fewer false alarms on three held-out slices, 15 against 14);
* each member has its own pointing candidates and image mask (``_own_candidates``): the POIs
  visible (range, incidence, occlusion) from where its navigation puts it -- the agent's cache
  is queried at its navigation position -- and from where it flies, refreshed with the
  shadow's candidates; so a member can aim, as the agent can, at a POI that only its
  navigation error makes look visible, and gain nothing from it;
* each member points as the agent does -- the pointing policy from its *navigation* position
  (the flown one plus white ``sensor.nav_noise_m`` and, when ``sensor.nav_gm_sigma_m > 0``, its
  own first-order Gauss-Markov error, the sim's model: added 2026-12-24, when held-out
  fault-free task-evidence runs with the 0.5 m / 600 s error raised 21 false alarms over 92
  agent-orbits without it -- a correlated pointing offset the white draws did not cover), its own map (the shadow's, plus the member's
  own gains of the epoch instead of the shadow's: so target tie-breaks diverge as the agent's
  do), the slew limit and the actuator latency -- with a knowledge jitter of
  ``sensor.attitude_noise_deg`` per axis on its boresight; at every report tick it draws the
  target it holds uniformly among the candidates within ``sensor.target_switch_ratio`` of its
  best ``phi V`` (``_held_targets``: the hysteresis keeps any of them, by a history the task
  evidence does not report);
* each member's camera books ``dt / (k d^2)`` times ``exp(-e_t)``, ``e_t ~ N(0, s^2)`` per
  tick (``sensor.sigma_calibration_noise``: the per-image part of the calibration error);
* each member fuses the neighbours' shares the ground holds as the agent may have: a healthy
  agent fuses every neighbour share its radio receives at once (``agents.core``: the pointing
  follows the fused map, its ``psi`` stays the epoch's), the ground's shadow only at the agent's
  next own share (task evidence names no fused shares). Each member draws, per agent and
  neighbour share, whether the broadcast reached the agent: never beyond the planned
  inter-agent range ``comms.radius_m`` at the share's epoch, else with the link model's
  one-try delivery probability (``wire.linkmodel.link_loss_probability``: drops and
  Gilbert-Elliott bursts). Without it every member pointed as if no neighbour share had arrived:
  at heavy loss a systematic error of ``log dH`` the spread did not cover (held-out case 1008, 44
  % loss with bursts, 9 agents: a healthy agent's ``dH`` 0.4-0.5x the prediction for ten windows,
  a false alarm; with the shares it fused named, 0.85-1.0x).

Members share the shadow's ``psi`` and its anchoring on the agent's shares (the visibility band,
``ShadowSwarm.predicted_band``, covers the POIs at the edge of the plan's visibility). The per-agent
calibration *bias* ``b_i ~ N(0, s^2)`` is one draw per agent and run shared by every window, so it
is not sampled: :func:`window_p_value` allows it as a dead zone spent once per run, the budget of
the sensor test (``thresholds.sensor_log_threshold``). Randomness: one ``SeedSequence`` child of
the ground's seed (:func:`ensemble_seed`), so runs are deterministic.

Pure: numpy, scipy.special and the project's inspection/ground cores (no I/O).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import stdtr

from swarm_fdir.ground.shadow import ShadowSwarm
from swarm_fdir.ground.thresholds import chi3_upper, z_upper
from swarm_fdir.inspection.information import information_gain
from swarm_fdir.inspection.pointing import CommandDelay, pointing_command, slew_towards
from swarm_fdir.inspection.world import SEED_GROUND
from swarm_fdir.scenario import Scenario
from swarm_fdir.wire.linkmodel import link_loss_probability

MEMBERS = 8
"""Perturbed shadows per agent (``K``)."""

MODEL_LOG_SIGMA = 0.05
"""Spread of ``log dH`` the members do not model (HCW vs the truth's dynamics, the neighbours'
shares the task evidence does not name): added in quadrature to the members' spread."""


def ensemble_seed(seed: int) -> np.random.SeedSequence:
    """The ensemble's seed: the first child of the ground's ``SeedSequence`` (built directly,
    like ``inspection.world.component_seed``; the ground's own generator is not advanced)."""
    return np.random.SeedSequence(seed, spawn_key=(SEED_GROUND, 0))


class ShadowEnsemble:
    """``K`` perturbed copies of every agent's shadow (module doc), stepped after the shadow.

    Args:
        shadow: the ground's shadow swarm (its public state: map, psi, candidates, band).
        scenario: the public scenario (sensor noise, tick, intervals).
        seed: the ensemble's own seed child.
        members: ``K``.
        p_test: the per-test false-alarm probability (the band's chi quantile).
    """

    def __init__(
        self,
        shadow: ShadowSwarm,
        scenario: Scenario,
        seed: np.random.SeedSequence,
        *,
        members: int = MEMBERS,
        p_test: float,
    ) -> None:
        if members < 2:
            raise ValueError(f"an ensemble needs >= 2 members, got {members}")
        self.shadow = shadow
        self.k_members = members
        self.n, self.m = shadow.n, shadow.m
        self.rng = np.random.default_rng(seed)
        self.nav_noise_m = scenario.sensor.nav_noise_m
        # each member's own Gauss-Markov navigation error (``sensor.nav_gm_sigma_m``, the sim's
        # ``NavMarkov`` model): stationary from the start, advanced every tick
        gm_sigma = scenario.sensor.nav_gm_sigma_m
        self.gm_a = math.exp(-shadow.dt_s / scenario.sensor.nav_gm_tau_s) if gm_sigma > 0 else 0.0
        self.gm_drive_m = gm_sigma * math.sqrt(1.0 - self.gm_a**2)
        self.gm_m = (
            gm_sigma * self.rng.normal(size=(members, self.n, 3))
            if gm_sigma > 0
            else np.zeros((members, self.n, 3))
        )
        self.attitude_noise_rad = scenario.sensor.attitude_noise_rad
        self.sigma_calibration = scenario.sensor.sigma_calibration_noise
        self.chi = chi3_upper(p_test)
        shape = (members, self.n)
        self.offset_m = np.zeros((*shape, 3))
        self.boresight = np.broadcast_to(shadow.boresight, (*shape, 3)).copy()
        self.target = np.full(members * self.n, -1)
        self.actuator = CommandDelay(
            scenario.sensor.actuation_latency_ticks, self.boresight.reshape(-1, 3).copy()
        )
        self.own_since = np.zeros((*shape, self.m))  # each member's own gains this epoch
        # neighbour shares each member's agent fused since the shadow's last anchor (module doc)
        comms = scenario.comms
        self.radius_m = comms.radius_m
        self.delivery = 1.0 - link_loss_probability(
            (0,), comms.drop_probability, comms.burst_p_enter, comms.burst_p_exit
        )
        self.fused: list[list[tuple[int, int, np.ndarray, np.ndarray]]] = [
            [] for _ in range(self.n)
        ]
        self.fused_extra = np.zeros((*shape, self.m))  # information above the shadow's rows
        self._cum = np.zeros(shape)
        self.seen: np.ndarray | None = None  # (K, N, M) each member's own candidates
        self.aimable = np.zeros((*shape, self.m), dtype=bool)
        self.cum: list[np.ndarray] = []  # per tick (K, N): cumulative member H_i^pred

    def step(self) -> None:
        """Advance every member one tick; call right after ``ShadowSwarm.step``."""
        sh = self.shadow
        k = sh.tick - 1
        t_s = k * sh.dt_s
        kk, n, m = self.k_members, self.n, self.m
        if k % sh.consensus_every == 0 and k > 0:
            self.own_since[:] = 0.0
        if k % sh.step_model.report_every == 0:
            spread = (sh.band_m / self.chi)[None, :, None]
            self.offset_m = sh.band_offset_m[None] + spread * self.rng.normal(size=(kk, n, 3))
        plan = sh.world.planned_positions_lvlh_m(t_s)
        candidates_tick = sh.candidates.tick  # the shadow refreshed its cache this tick if == k
        pos = plan[None] + self.offset_m  # (K, N, 3)
        if self.gm_drive_m > 0.0:
            self.gm_m = self.gm_a * self.gm_m + self.gm_drive_m * self.rng.normal(size=(kk, n, 3))
        nav = pos + self.gm_m + self.nav_noise_m * self.rng.normal(size=(kk, n, 3))
        if self.seen is None or candidates_tick == k:
            self.seen, self.aimable = self._own_candidates(pos, nav)
        vis = sh.world.visibility.cone(pos.reshape(-1, 3), self.boresight.reshape(-1, 3))
        visible = self.seen & vis.visible.reshape(kk, n, m)
        mult = sh.variance_mult[None] * np.exp(
            self.sigma_calibration * self.rng.normal(size=(kk, n, 1))
        )
        gain = information_gain(visible, vis.range_m.reshape(kk, n, m), sh.dt_s, sh.k, mult)
        weight = sh.phi * sh.psi  # (N, M)
        self._cum = self._cum + np.einsum("knm,nm->kn", gain, weight)
        self.cum.append(self._cum.copy())
        self.own_since += gain
        # each member's map: the shadow's with its own gains of the epoch instead of the shadow's
        info = sh.prior_info + sh.gains.sum(axis=1)  # (N, M)
        variance = 1.0 / (info[None] - sh.since_epoch[None] + self.own_since + self.fused_extra)
        aimable = self.aimable.reshape(-1, m)
        if k % sh.step_model.report_every == 0 and sh.switch_ratio > 1.0:
            self.target = self._held_targets(variance.reshape(-1, m), aimable)
        command, self.target = pointing_command(
            nav.reshape(-1, 3),
            sh.phi,
            variance.reshape(-1, m),
            aimable,
            sh.world.pois.pos_body_m,
            self.target,
            sh.switch_ratio,
        )
        b = slew_towards(
            self.boresight.reshape(-1, 3), self.actuator.push(command), sh.step_model.max_slew_rad
        )
        b = b + self.attitude_noise_rad * self.rng.normal(size=b.shape)
        b /= np.linalg.norm(b, axis=1, keepdims=True)
        self.boresight = b.reshape(kk, n, 3)

    def _own_candidates(self, pos: np.ndarray, nav: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, N, M) twice: the POIs each member's camera could see from where it flies (range,
        incidence, occlusion; the mask of its gains) and from where its navigation puts it (the
        agent's pointing candidates, ``agents.core``: its cache is queried at its navigation
        position). One query of ``2 K N`` cameras, at the shadow's candidate refresh ticks.

        With the plan's candidates for both (before 2026-12-24) no member could aim at a POI
        that the agent's navigation error made look visible: held-out fault-free case 2083 (task
        evidence, 0.5 m Gauss-Markov error) had a healthy agent's ``dH`` 0-0.1x the prediction
        for ten windows, every member above it, and a false alarm."""
        kk, n, m = self.k_members, self.n, self.m
        cams = np.concatenate([pos.reshape(-1, 3), nav.reshape(-1, 3)])
        visible = self.shadow.world.visibility.query(cams, None).visible.reshape(2, kk, n, m)
        return visible[0], visible[1]

    def _held_targets(self, variance: np.ndarray, cand: np.ndarray) -> np.ndarray:
        """(K N,) a target each member holds: drawn uniformly among the candidates whose ``phi V``
        is within ``sensor.target_switch_ratio`` of the best in the member's map. The pointing
        hysteresis keeps any of them, depending on the agent's history the task evidence does
        not report (its target): without the draw every member held the shadow's (held-out case
        1010, 20 % loss: all members on one POI, the agent on another, ``dH`` 3x theirs)."""
        sh = self.shadow
        score = np.where(cand, sh.phi[None] * variance, -np.inf)
        best = score.max(axis=1, keepdims=True)
        eligible = (score >= best / sh.switch_ratio) & np.isfinite(score)
        pick = self.rng.uniform(size=eligible.shape) * eligible  # uniform among the eligible
        return np.where(eligible.any(axis=1), pick.argmax(axis=1), -1)

    def note_share(
        self, sender: int, epoch_tick: int, sources: tuple[int, ...], rows: np.ndarray
    ) -> None:
        """A share the ground received (after ``ShadowSwarm.anchor_share``): the sender's own
        anchor drops the neighbour shares its shadow now holds (those of older epochs); every
        other agent's members draw whether its broadcast reached that agent (module doc) and
        those that did fuse it (elementwise max per source, the agent's own row excluded)."""
        sh = self.shadow
        if not 0 <= sender < self.n or rows.shape != (len(sources), self.m):
            return
        if epoch_tick in sh.anchored_epochs[sender] and self.fused[sender]:
            # anchored (its shadow's rows replaced): the older epochs' shares are in them
            self.fused[sender] = [e for e in self.fused[sender] if e[0] >= epoch_tick]
            self._refresh(sender)
        t_s = epoch_tick * sh.dt_s
        plan = sh.world.planned_positions_lvlh_m(t_s)
        for agent in range(self.n):
            anchor = max(sh.anchored_epochs[agent])
            if agent == sender or epoch_tick < anchor:
                continue  # an older share is in the agent's anchored map if it arrived at all
            if float(np.linalg.norm(plan[agent] - plan[sender])) > self.radius_m:
                received = np.zeros(self.k_members, dtype=bool)
            else:
                received = self.rng.uniform(size=self.k_members) < self.delivery
            if received.any():
                view = np.zeros((self.n, self.m))
                for s, row in zip(sources, rows, strict=True):
                    if 0 <= s < self.n and s != agent:
                        view[s] = row
                self.fused[agent].append((epoch_tick, sender, received, view))
                self._refresh(agent)

    def _refresh(self, agent: int) -> None:
        """Each member's information above agent's shadow map from the shares it fused."""
        rows = self.shadow.gains[agent]  # (N, M): the shadow's view of every source
        best = np.broadcast_to(rows, (self.k_members, self.n, self.m)).copy()
        for _, _, received, view in self.fused[agent]:
            best[received] = np.maximum(best[received], view)
        self.fused_extra[:, agent] = (best - rows[None]).sum(axis=1)

    def increments(self, agent: int, tick_a: int, tick_b: int) -> np.ndarray:
        """(K,) the members' predicted increments of agent's ``H_i`` between ticks a < b."""
        return self.cum[tick_b][:, agent] - self.cum[tick_a][:, agent]


def calibration_allowance(sigma_calibration: float, p_test: float, windows_per_run: float) -> float:
    """Dead zone of ``|log(dH / dH_pred)|`` for the per-agent calibration bias ``b_i ~ N(0, s^2)``:
    ``z(p / (2 W)) s`` -- one draw per agent and run, its tail spent once over the run's ``W``
    windows (the budget of ``thresholds.sensor_log_threshold``)."""
    return z_upper(p_test / (2.0 * max(windows_per_run, 1.0))) * sigma_calibration


def window_p_value(
    dh: float,
    dh_pred: float,
    members: np.ndarray,
    band: tuple[float, float],
    allowance: float,
    model_sigma: float = MODEL_LOG_SIGMA,
) -> tuple[float, float]:
    """``(r, p)``: the window's log residual against the ensemble and its two-sided p-value.

    ``x = log dH - log dH_ref``, ``dH_ref`` the point of the visibility band nearest to ``dH``
    (``ground.features.band_metric``), and ``r`` the distance of ``x`` beyond the interval from
    ``0`` (the shadow's own prediction) to ``mu``, the members' mean of ``log(dH_k / dH_pred)``:
    ``r = x - clip(x, min(0, mu), max(0, mu))``. Either centre is a healthy outcome -- the
    unperturbed shadow is a member the ensemble's draws may all miss -- so a report between
    them, or inside the band, is no evidence (``r = 0``). Decided 2026-12-25 on held-out
    fault-free task-evidence case 16524 (6 agents, the 0.5 m Gauss-Markov error): for eight
    windows a healthy agent gained what its shadow predicted (1.01-1.09x, inside or at the
    band's edge) while all eight members, flying near a band edge with first views, predicted
    2.4-2.9x with a tight spread; the old ``r = x - mu`` read that as lost progress at
    ``p = 3e-6`` and the sequential test convicted it. Under the healthy hypothesis ``r - b_i``
    is the prediction error of a new draw from the members' distribution beyond its nearer
    centre, Student-t with ``K - 1`` degrees of freedom and scale
    ``sqrt(s_K^2 (1 + 1/K) + model_sigma^2)`` (the predictive distribution of a new observation
    from a normal sample of ``K``; ``s_K`` the members' standard deviation of ``log dH_k``), with
    ``|b_i| <= allowance`` (:func:`calibration_allowance`). So

        p = 2 T_{K-1}(-max(0, |r| - allowance) / scale)

    is a conservative p-value (1 inside the dead zone). A member with no progress makes the
    window no evidence (``p = 1``: the model has no log). A report of no progress (``dH <= 0``)
    where the band and every member predict some is ``r = -inf`` with that event's rank
    p-value among the members, ``p = 1 / (K + 1)``: the log-normal model has no mass at 0, so
    its p-value would be 0 -- a proof, which it is not (held-out fault-free case 2083, task
    evidence with the Gauss-Markov error: a healthy agent aiming at a POI its navigation error
    made look visible gained nothing in 3 of 5 windows while all 8 members gained 0.0006-0.02
    against a prediction of 0.03; ``p = 0`` put 690 into its CUSUM, a false alarm). Evidence of
    a dead camera now accumulates at ``ln(K + 1) - DRIFT`` per window of the sequential test.
    """
    k = members.size
    lo, hi = band
    ref = min(max(dh, lo), hi)
    if dh_pred <= 0 or ref <= 0 or not np.all(members > 0):
        return 0.0, 1.0
    if dh <= 0:
        return -math.inf, 1.0 / (k + 1.0)
    logs = np.log(members)
    mu = float(logs.mean()) - math.log(dh_pred)
    x = math.log(dh) - math.log(ref)
    r = x - min(max(x, min(0.0, mu)), max(0.0, mu))
    scale = math.sqrt(float(logs.var(ddof=1)) * (1.0 + 1.0 / k) + model_sigma**2)
    excess = max(0.0, abs(r) - allowance)
    return r, float(2.0 * stdtr(k - 1, -excess / scale))
