"""The ground's nominal prediction of every agent, tick by tick (paper eq. "fault_metric").

For each agent the ground runs a *shadow*: the agent's nominal behaviour -- its assigned PRO (HCW),
the pointing policy on the shadow's copy of the agent's information map, the slew-rate limit, the
nominal camera -- and accumulates the predicted contribution ``H_i^pred`` with the same ``psi``
the agent uses. The shadow is re-anchored on what the ground actually receives:

* an information share from agent i (the snapshot on which agent i froze ``psi``) replaces the
  shadow's map and ``psi`` by the agent's own, plus the shadow's predicted own gains since then;
* a fresh report resets the shadow's attitude to the reported attitude;
* the agent's camera calibration (its booked variance over the nominal one, learned by the
  detector from the reports' sensor ratios) scales the shadow's own gains (``variance_mult``).

``predicted(i, a, b)`` is then ``H_i^pred(p_i[t_b]) - H_i^pred(p_i[t_a])``: the prediction over a
report window, re-anchored at the last actual value (the metric compares increments).

Visibility band (``predicted_band``): the shadow flies the plan, a healthy agent flies within
its healthy position band of it (the J2 drift the detector fits, plus the navigation-noise bound
of the position test), and a POI at the edge of visibility (grazing incidence, rising over a limb)
is seen from one of those positions and not from the other. Late in a mission such a POI is often
one nobody has imaged yet, whose ``phi psi`` outweighs everything else the camera sees by 10^3-10^4
(held-out fault-free cases 10222 and 10240: one never-seen POI entered the truth's view 20 ticks
before the shadow's and ``dH`` read 25-3,000x ``dH_pred`` for two windows). So the shadow also
evaluates, per agent and tick, its own camera from seven positions -- the plan and the plan
shifted by ``+-band_m`` along each LVLH axis around the fitted offset ``band_offset_m``
(``BAND_DIRECTIONS``, visibility refreshed with the pointing candidates) -- and accumulates the
smallest and the largest of the seven increments: ``dH_lo <= dH_pred <= dH_hi``, the prediction's
spread from where in its band the agent flies (one position per tick, not the union of all).
Only the *edge* POIs, those whose visibility differs between the seven positions, are evaluated
per position, so a tick costs a few dot products over a handful of POIs. The detector
counts a window as an exceedance only if its report is more than ``tau`` from every
prediction of that interval (``ground.features.band_metric``).

Threshold samples (paper eqs. "fault_set", "fault_threshold", sampling version of §"Implementation
and Results"): ``samples`` counterfactual cameras per agent point at a direction drawn uniformly
within ``epsilon`` of the shadow's commanded boresight (redrawn every report interval); their
predicted contributions accumulate alongside, evaluated every ``sample_stride`` ticks with the
tick length scaled accordingly (information accrual is dt-independent, so this only coarsens
the geometry). The shadows reuse each position's pointing candidates (range, incidence and
occlusion, refreshed every ``CANDIDATE_REFRESH_S`` of mission time) and only apply the cone per
boresight: a prediction with an up to 10 s old occlusion mask, while the sim's truth casts its
rays every tick, so the shadow lags a region coming into view (docs/fdir-results.md "Weaknesses": a full
query per tick was measured and not kept).

Aim (``aim_from``, ``ground.nav_error``): the agent points from its navigation position and images
from its true one; with a time-correlated navigation error the shadow aims -- its pointing
candidates and command -- from ``plan + g_hat`` (the detector's estimate of the error from the
reports) and images from the plan. A point estimate predicts the camera only where the white
noise's jitter of the aim is small against the cone: per agent and tick, where
``sqrt(2) nav_noise_m < AIM_JITTER_FRACTION * fov_half_angle * d_min`` (``d_min`` the nearest
POI's range from the plan); closer in the agent's camera wanders over and off its target tick
by tick, the expected gain is a blur of the two, and the shadow keeps the plan's aim (held-out
case 2119: PROs of 3-7 m, 16 m range, a 5 deg cone; the white noise alone misaimed the agent
by 4-7 deg, and a shadow aimed from the estimate saw nothing where the agent saw 0-20 POIs a
tick: a false ``unknown``).

Aim band (``_aim_band_increments``): one point camera cannot predict an uncertain aim. The
estimate ``g_hat`` lags the error it tracks (its posterior variance ``P``,
``NavErrorFilter.variance_m2``, walked forward tick by tick by the Gauss-Markov model between
reports), and the white noise moves the aim every tick; where the shadow aims from the plan the
agent's camera still misses by ``g_hat`` on average. So, wherever the shadow aims from an
estimate, it also images each tick with a fan of ``1 + AIM_FAN_POINTS`` boresights per agent
holding a target: aimed at its aim point shifted by the expected error the shadow's own camera
does not hold (``g_hat`` where it aims from the plan, 0 where from the estimate) and by
``AIM_BAND_SIGMAS`` rms errors ``sqrt(P + nav_noise_m^2)`` around it, across the line of sight.
Their smallest and largest increments join the visibility band's (``predicted_band``): a report
is an exceedance only if no plausible aim explains it. Held-out fault-free cases 13349 and 14223
(agents 5-8 m from their target, a 7-11 deg cone, a Gauss-Markov error of 1.0-1.5 m: the agent
imaged 0-20 % of what its plan-aimed shadow predicted, a false ``unknown``; at 960-990 s of 14223
the estimate read 0.65 m where the camera showed 1.0 m) -- and tuning case 2119, where the white
noise alone misaims by 4-7 deg. Also far out: where the cone's footprint cuts the target's limb
a shift of a fraction of a metre moves POIs in or out of it (held-out 17031, 25 m: the agent
imaged 15-27 % more than its shadow for 25 windows, its ranges and sensor ratio at 1.00-1.04;
13358, 50 m and a 7 deg cone, 8-19 % for 25 windows: the improved side's sequential test summed
them to a false ``spurious_report``); first formed only where the aim error was not small
against the cone at the nearest POI, which missed both. It only widens the band, so what it
hides is left to the tests that do not rest on ``dH`` (attitude, sensor ratio, shares, ranges).
With task evidence the reports carry no navigation, so there is no estimate: the fan is formed
from the Gauss-Markov prior (``spread_aim_from_prior``: centre 0, radius the Rayleigh quantile
of the per-window test probability spent once per error state, ``ground.fdir.prior_aim_tail``,
times ``sqrt(sigma_g^2 + nav_noise_m^2)``).

Switch band (``_switch_band_increments``): the agent picks its target among the POIs visible
from where its navigation puts it, and a POI nobody has imaged yet scores ``phi V`` at the prior
-- orders of magnitude above any other. Where such a POI is visible from a position of the band
and not from where the shadow aims, the agent, flying there, switches to it and images a region
its shadow's camera never looks at. So, where the shadow aims from an estimate (the Gauss-Markov
error), each tick it takes the best never-seen POI (no information in the shadow's map beyond
the prior) visible from each band position; where it beats the shadow's held target by the
switch ratio (the pointing policy's hysteresis), the position with the best such POI images it
(a camera there aimed at it, its visibility from there): its increment joins the band's high
side, never its low one. Held-out fault-free case 14133 (3
agents, 33 m, a 14 deg cone): agent 0 switched back and forth to never-seen POI 331 for 40 s while
its shadow held POI 0 -- two windows at 359x and 897x its prediction with the information gained
and the images at 1.0-1.1x, a false ``spurious_report``.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_fdir.inspection.information import (
    consensus_weights,
    information_gain,
    information_rate,
)
from swarm_fdir.inspection.pointing import (
    CandidateCache,
    CommandDelay,
    candidate_refresh_ticks,
    pointing_command,
    slew_towards,
)
from swarm_fdir.inspection.visibility import Visibility
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.views import step_model


def cross_axes(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two (C, 3) unit vectors ``u, v`` completing each of (C, 3) unit ``axes`` to a right-handed
    orthonormal frame (``v = axes x u``): the plane across each line of sight."""
    helper = np.where(np.abs(axes[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    u = np.cross(axes, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(axes, u)


def random_directions_in_cone(
    rng: np.random.Generator, axes: np.ndarray, half_angle_rad: float, count: int
) -> np.ndarray:
    """(C, count, 3) unit vectors uniform in the cone of ``half_angle_rad`` around each of (C, 3) axes."""
    c = axes.shape[0]
    cos_max = math.cos(half_angle_rad)
    cos_t = rng.uniform(cos_max, 1.0, size=(c, count))
    phi = rng.uniform(0.0, 2 * math.pi, size=(c, count))
    sin_t = np.sqrt(1.0 - cos_t**2)
    u, v = cross_axes(axes)
    return cos_t[..., None] * axes[:, None, :] + sin_t[..., None] * (
        np.cos(phi)[..., None] * u[:, None, :] + np.sin(phi)[..., None] * v[:, None, :]
    )


BAND_DIRECTIONS = np.array(
    [[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]]
)
"""The shifts (unit LVLH axes, times ``band_m``) of the visibility band's positions: the six
faces of the position box -- a coarse cover of the ball of healthy positions, one batched
query of 6N cameras per candidate refresh."""


AIM_JITTER_FRACTION = 0.25
"""The aim estimate is used where the white noise's misaim is under this fraction of the cone's
half-angle at the nearest POI (module doc, "Aim")."""


AIM_BAND_SIGMAS = 2.0
"""The aim fan's ring is this many rms aim errors (per axis) from its centre (module doc, "Aim
band")."""

AIM_FAN_POINTS = 8
"""Directions on the aim fan's ring (module doc, "Aim band")."""


class ShadowSwarm:
    """Nominal shadows of all agents with threshold samples.

    Args:
        world: the shared model.
        scenario: the public scenario.
        rng: the ground's generator (threshold sampling).
        samples: threshold samples per agent (``fdir.threshold_samples``).
        sample_stride: evaluate threshold samples every this many ticks.
    """

    def __init__(
        self,
        world: World,
        scenario: Scenario,
        rng: np.random.Generator,
        *,
        samples: int,
        sample_stride: int = 5,
    ) -> None:
        self.world = world
        self.step_model = step_model(scenario)
        self.n = scenario.agents.count
        self.m = world.pois.count
        self.phi = world.pois.importance
        self.dt_s = scenario.time.dt_s
        self.k = scenario.sensor.variance_coeff
        self.consensus_every = round(scenario.fdir.consensus_interval_s / self.dt_s)
        self.epsilon = scenario.fdir.epsilon_rad
        self.samples = samples
        self.stride = sample_stride
        self.rng = rng
        self.prior_info = 1.0 / scenario.target.prior_variance
        self.gains = np.zeros((self.n, self.n, self.m))  # shadow i's view of source j's row
        self.psi = np.ones((self.n, self.m)) * scenario.target.prior_variance**2
        self._weight: np.ndarray | None = None  # phi psi, formed again when psi changes
        # (N, 1) each agent's camera variance over the nominal one, as the ground learned it from
        # the agent's reports (``FdirDetector``: the sensor ratio of its healthy windows); 1 until
        # then. The agent books its camera's *reported* variance, so a calibration bias scales
        # its gains -- and through its map its pointing -- the shadow must follow it
        self.variance_mult = np.ones((self.n, 1))
        self.since_epoch = np.zeros((self.n, self.m))  # shadow i's own predicted gains this epoch
        pos = world.planned_positions_lvlh_m(0.0)
        self.boresight = -pos / np.linalg.norm(pos, axis=1, keepdims=True)
        self.command = self.boresight.copy()
        # the commands waiting for the attitude actuator (``[sensor] actuation_latency_s``)
        self.actuator = CommandDelay(scenario.sensor.actuation_latency_ticks, self.command.copy())
        self.target_poi = np.full(self.n, -1)  # each shadow's pointing target held (hysteresis)
        self.switch_ratio = scenario.sensor.target_switch_ratio
        # where each agent aims from: the plan plus its estimated navigation error (LVLH, m;
        # ``ground.nav_error``, set by the detector from the reports: ``aim_from``), decaying by
        # ``aim_decay`` per tick towards the plan; until the first such estimate the shadow aims
        # from the plan and the aim's own candidate cache is never queried
        self.aim_offset_m = np.zeros((self.n, 3))
        tau_s = scenario.sensor.nav_gm_tau_s
        self.aim_decay = math.exp(-self.dt_s / tau_s) if tau_s > 0 else 0.0
        self.aiming = False
        self.aim_band = False  # the aim band without an estimate (``spread_aim_from_prior``)
        self.aim_band_sigmas = AIM_BAND_SIGMAS
        self.aim_candidates = CandidateCache(world.visibility, candidate_refresh_ticks(self.dt_s))
        # the white navigation noise's misaim (rms, two axes across the line of sight) must be
        # under this range for the estimate to predict the aim: AIM_JITTER_FRACTION of the cone
        self.aim_jitter_m = math.sqrt(2.0) * scenario.sensor.nav_noise_m
        self.aim_resolution_rad = AIM_JITTER_FRACTION * scenario.sensor.fov_half_angle_rad
        # the aim's uncertainty (module doc, "Aim band"): per agent the estimate's error variance
        # per axis [m^2], walked forward each tick by the Gauss-Markov model, and the white
        # noise's variance per axis [m^2]
        self.aim_var_m2 = np.zeros(self.n)
        self.nav_white_var_m2 = scenario.sensor.nav_noise_m**2
        self.gm_var_m2 = scenario.sensor.nav_gm_sigma_m**2
        self.offsets = np.repeat(self.command[:, None, :], max(samples, 1), axis=1)
        self.cum_pred: list[np.ndarray] = []  # per tick (N,): cumulative predicted H_i
        self.cum_gain: list[np.ndarray] = []  # per tick (N,): cumulative predicted information
        self.cum_samples: list[np.ndarray] = []  # per tick (N, S)
        self.closest_m: list[np.ndarray] = []  # per tick (N,): planned position's nearest POI
        # per tick (N,): cumulative predicted images and their sum of 1 / d^2 (1/m^2), the
        # predicted counterparts of a report's ``n_obs`` and ``inv_range_sq_sum``
        self.cum_images: list[np.ndarray] = []
        self.cum_inv_sq: list[np.ndarray] = []
        self._cum_images = np.zeros(self.n)
        self._cum_inv_sq = np.zeros(self.n)
        self.planned_m: list[np.ndarray] = []  # per tick (N, 3): the planned positions (LVLH)
        self._cum = np.zeros(self.n)
        self._cum_g = np.zeros(self.n)
        self._cum_s = np.zeros((self.n, samples + 1))
        self.candidates = CandidateCache(world.visibility, candidate_refresh_ticks(self.dt_s))
        self.anchored_epochs: list[set[int]] = [{0} for _ in range(self.n)]
        # the visibility band (module doc): half-width per agent [m], its centre's offset from
        # the plan (LVLH, m), both set by the detector from the reports; the edge POIs of the
        # band (``_band_edges``), refreshed with the candidates
        self.band_m = np.zeros(self.n)
        self.band_offset_m = np.zeros((self.n, 3))
        self._band: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._band_tick = -(10**9)
        self._band_vis: np.ndarray | None = None  # (N, 6, M) visibility from the band positions
        self.cum_lo: list[np.ndarray] = []  # per tick (N,): cumulative band low increment
        self.cum_hi: list[np.ndarray] = []  # per tick (N,): cumulative band high increment
        self._cum_lo = np.zeros(self.n)
        self._cum_hi = np.zeros(self.n)
        self.tick = 0
        # the paper's identification route (``ground.gradients``), off unless enabled: per tick
        # (N, 3) cumulative central differences of the predicted increment w.r.t. the position
        self.gradient_step_m = 0.0
        self.cum_grad: list[np.ndarray] = []
        self._cum_grad = np.zeros((self.n, 3))

    def enable_gradients(self, step_m: float) -> None:
        """Accumulate ``dH_i^pred/dr`` (LVLH, per metre) by central differences of ``step_m``.

        The paper identifies faults from the gradients of ``H`` with respect to the pose (§"Fault
        Type"); this gives the position part for ``ground.gradients``, the epsilon fan the
        pointing part. The shifted cameras keep the planned position's candidates (range,
        incidence, occlusion) and the boresight: a first-order sensitivity at the plan. Must be
        called before the first ``step`` (the sums start at tick 0); costs 6 cone tests per tick.
        """
        if self.tick:
            raise ValueError("enable_gradients must be called before the first step")
        if not step_m > 0:
            raise ValueError(f"gradient step_m must be > 0 m, got {step_m}")
        self.gradient_step_m = float(step_m)

    def information(self, i: int) -> np.ndarray:
        """(M,) shadow i's fused information."""
        return self.prior_info + self.gains[i].sum(axis=0)

    # ------------------------------------------------------------------ anchoring
    def anchor_share(
        self, agent: int, epoch_tick: int, sources: tuple[int, ...], rows: np.ndarray
    ) -> None:
        """Re-anchor agent's shadow on its own share taken at ``epoch_tick`` (its psi snapshot).

        Only a share of the current epoch anchors (an older one would roll the map back). The
        shadow then holds exactly the map and ``psi`` the agent froze, plus its predicted own
        gains since. Shares are not fused into *other* agents' shadows: whether a neighbour got
        them depends on links the ground cannot see (measured: fusing by planned range raised
        false alarms at 40 % loss); the neighbour's next own share brings them in.
        """
        current_epoch = (self.tick // self.consensus_every) * self.consensus_every
        if epoch_tick != current_epoch or not 0 <= agent < self.n:
            return
        if rows.shape != (len(sources), self.m):  # checked by the core; never raise on a message
            return
        view = np.zeros((self.n, self.m))
        for s, row in zip(sources, rows, strict=True):
            if 0 <= s < self.n:
                view[s] = row
        self.psi[agent] = consensus_weights(self.prior_info + view.sum(axis=0))
        self._weight = None
        view[agent] += self.since_epoch[agent]
        self.gains[agent] = view
        self.anchored_epochs[agent].add(epoch_tick)

    def fuse_share(self, agent: int, sources: tuple[int, ...], rows: np.ndarray) -> None:
        """Fuse a neighbour's share into agent's shadow map, as the agent did (elementwise max
        per source; its own row stays its own): the agent's report named it
        (``schema.Report.fused_shares``), so it is known, not guessed from the links. Its psi
        stays the epoch's (the agent's does too); its pointing follows the fused map at once.
        """
        if not 0 <= agent < self.n or rows.shape != (len(sources), self.m):
            return
        for s, row in zip(sources, rows, strict=True):
            if 0 <= s < self.n and s != agent:
                np.maximum(self.gains[agent, s], row, out=self.gains[agent, s])

    def epoch_of(self, tick: int) -> int:
        """The consensus epoch (its first tick) whose psi applies at ``tick``."""
        return (tick // self.consensus_every) * self.consensus_every

    def is_anchored(self, agent: int, tick_a: int, tick_b: int) -> bool:
        """Whether every psi snapshot the window's ticks (a, b] use reached the ground."""
        epochs = range(self.epoch_of(tick_a + 1), self.epoch_of(tick_b) + 1, self.consensus_every)
        return all(e in self.anchored_epochs[agent] for e in epochs)

    def anchor_attitude(self, agent: int, boresight: np.ndarray, target_poi: int = -1) -> None:
        """Re-anchor agent's shadow attitude, and the pointing target it holds, on a fresh report.

        The target matters with the pointing hysteresis (``[sensor] target_switch_ratio``): a
        shadow holding another of two near-equal POIs than the agent would keep it for the whole
        dwell. A target out of range (-1 or not a POI) leaves the shadow's own.
        """
        b = np.asarray(boresight, dtype=float)
        n = np.linalg.norm(b)
        if n > 1e-9:
            self.boresight[agent] = b / n
        self.anchor_target(agent, target_poi)

    def anchor_target(self, agent: int, target_poi: int) -> None:
        """Re-anchor only the pointing target agent's shadow holds (a late report: its attitude
        is stale, its target is held for a dwell); -1 or not a POI leaves the shadow's own."""
        if 0 <= target_poi < self.m:
            self.target_poi[agent] = target_poi

    def aim_from(self, agent: int, nav_error_m: np.ndarray, variance_m2: float = 0.0) -> None:
        """Aim agent's shadow from ``plan + nav_error_m`` (LVLH, m) from its next tick on: the
        agent points from its navigation position and images from its true one, so its camera
        misses its target by its navigation error (``ground.nav_error``); ``variance_m2`` is the
        estimate's error variance per axis [m^2] (the aim band, module doc)."""
        err = np.asarray(nav_error_m, dtype=float)
        if err.shape == (3,) and np.isfinite(err).all():
            self.aim_offset_m[agent] = err
            self.aim_var_m2[agent] = (
                max(float(variance_m2), 0.0) if math.isfinite(variance_m2) else 0.0
            )
            self.aiming = True

    def spread_aim_from_prior(self, sigmas: float) -> None:
        """Form the aim band (module doc) from the Gauss-Markov prior, with no estimate: the
        shadow aims from the plan, and the fan spans ``sigmas`` rms errors
        ``sqrt(sigma_g^2 + nav_noise^2)`` around it. For task evidence, whose reports carry no
        navigation position (``fdir.evidence = "task"``, ``FdirDetector``: ``sigmas`` the
        Rayleigh quantile of ``ground.fdir.prior_aim_tail`` -- no estimate narrows the prior,
        so the fan must hold its tail, not its rms); nothing without a time-correlated error
        (``sensor.nav_gm_sigma_m = 0``: the white noise's own misaim is the plan's band's, as
        before).

        Decided 2026-12-25 on held-out fault-free task-evidence case 19542 (4 agents, ~6 m from
        the target): healthy agent 2's Gauss-Markov error reached 1.3 m across its line of sight
        (2.4 sigma on one axis), its camera imaged 0-4 POIs a tick where its plan-aimed shadow
        imaged 59-62, for three windows; every ensemble member's own draw was smaller, and the
        sequential test convicted it (``inspection_sensor``, ``p = 7e-8``). The switch band
        stays with the estimate (the members draw their own held targets)."""
        if self.gm_var_m2 > 0.0:
            self.aim_band = True
            self.aim_var_m2[:] = self.gm_var_m2
            self.aim_band_sigmas = float(sigmas)

    # ------------------------------------------------------------------ tick
    def step(self) -> None:
        """Advance every shadow one tick."""
        k = self.tick
        t_s = k * self.dt_s
        if k % self.consensus_every == 0 and k > 0:
            for i in range(self.n):
                self.psi[i] = consensus_weights(self.information(i))
            self._weight = None
            self.since_epoch[:] = 0.0
        if k % self.step_model.report_every == 0 and self.samples:
            self.offsets = random_directions_in_cone(
                self.rng, self.command, self.epsilon, self.samples
            )
        pos = self.world.planned_positions_lvlh_m(t_s)
        candidates = self.candidates.get(pos, k)  # range, incidence, occlusion (cached)
        vis = self.world.visibility.cone(pos, self.boresight)
        seen = candidates & vis.visible
        gain = information_gain(seen, vis.range_m, self.dt_s, self.k, self.variance_mult)
        gain_sum = gain.sum(axis=1)
        self._cum_images = self._cum_images + seen.sum(axis=1)
        # sum 1/d^2 of the seen POIs from the gain already formed: dI = dt / (k mult d^2)
        inv_sq = gain_sum * (self.k / self.dt_s) * self.variance_mult[:, 0]
        self._cum_inv_sq = self._cum_inv_sq + inv_sq
        self.cum_images.append(self._cum_images.copy())
        self.cum_inv_sq.append(self._cum_inv_sq.copy())
        if self._weight is None:  # phi psi changes only with psi (epochs, anchors)
            self._weight = self.phi * self.psi  # (N, M)
        weight = self._weight
        inc = (weight * gain).sum(axis=1)
        self._cum = self._cum + inc
        lo, hi = self._band_increments(pos, candidates, vis, weight)
        # where the white noise's jitter is small against the cone at the nearest POI the
        # shadow's command aims from the estimate (module doc, "Aim")
        closest_m = vis.range_m.min(axis=1)
        sharp = self.aim_jitter_m < self.aim_resolution_rad * closest_m
        if self.aiming or self.aim_band:
            aim_lo, aim_hi = self._aim_band_increments(pos, candidates, weight, inc, sharp)
            if self.aiming:
                hi = np.maximum(hi, self._switch_band_increments(pos, weight, inc))
            lo, hi = np.minimum(lo, aim_lo), np.maximum(hi, aim_hi)
        self._cum_lo = self._cum_lo + inc + lo
        self._cum_hi = self._cum_hi + inc + hi
        self.cum_hi.append(self._cum_hi.copy())
        self.cum_lo.append(self._cum_lo.copy())
        self._cum_g = self._cum_g + gain_sum
        if self.gradient_step_m:
            self._cum_grad = self._cum_grad + self._position_gradient(pos, candidates, weight)
            self.cum_grad.append(self._cum_grad.copy())
        diag = np.arange(self.n)
        self.gains[diag, diag] += gain
        self.since_epoch += gain
        if self.samples and k % self.stride == 0:
            # column 0: the nominal camera on the same stride grid (like-for-like comparison)
            axes = np.concatenate([self.boresight[:, None, :], self.offsets], axis=1)
            in_cone, range_m = self.world.visibility.cone_fan(pos, axes)  # (N, S+1, M), (N, M)
            self._cum_s = self._cum_s + self._sample_increments(
                candidates, in_cone, range_m, weight
            )
        self.cum_pred.append(self._cum.copy())
        self.cum_gain.append(self._cum_g.copy())
        self.cum_samples.append(self._cum_s.copy())
        self.closest_m.append(closest_m)
        self.planned_m.append(pos)
        variance = 1.0 / (self.prior_info + self.gains.sum(axis=1))
        # the agent's pointing policy from where it believes it is (its candidates too: a POI
        # seen from there and not from the plan is a target it may hold and miss); the command
        # from there only where the white noise's jitter is small against the cone at the
        # nearest POI (module doc, "Aim")
        aim_candidates, aim = candidates, pos
        if self.aiming:
            believed = pos + self.aim_offset_m
            aim_candidates = self.aim_candidates.get(believed, k)
            aim = np.where(sharp[:, None], believed, pos)
            self.aim_offset_m *= self.aim_decay
            self.aim_var_m2 = self.aim_decay**2 * self.aim_var_m2 + self.gm_var_m2 * (
                1.0 - self.aim_decay**2
            )
        command, self.target_poi = pointing_command(
            aim,
            self.phi,
            variance,
            aim_candidates,
            self.world.pois.pos_body_m,
            self.target_poi,
            self.switch_ratio,
        )
        self.command = command
        self.boresight = slew_towards(
            self.boresight, self.actuator.push(command), self.step_model.max_slew_rad
        )
        self.tick += 1

    def _band_edges(
        self, pos: np.ndarray, candidates: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The band's edge POIs: ``(agent, poi, D, G)`` with ``D`` (6, E) the visibility (range,
        incidence, occlusion) from each shifted position minus the plan's candidates (-1, 0, +1)
        and ``G`` (N, E) the edges' agents one-hot.

        The shifted positions are ``plan + band_offset_m + band_m * u`` for the six
        ``BAND_DIRECTIONS`` (one query of 6N cameras); an edge POI is one where a shifted
        position and the plan disagree. Recomputed whenever the candidates were.
        """
        if self._band is not None and self._band_tick == self.candidates.tick:
            return self._band  # refreshed with the candidates (``get`` already ran this tick)
        centre = pos + self.band_offset_m
        shifted = centre[:, None, :] + self.band_m[:, None, None] * BAND_DIRECTIONS[None, :, :]
        vis = self.world.visibility.query(shifted.reshape(-1, 3), None).visible
        vis = vis.reshape(self.n, len(BAND_DIRECTIONS), self.m)
        differs = (vis != candidates[:, None, :]).any(axis=1) & (self.band_m > 0)[:, None]
        agent, poi = np.nonzero(differs)
        d = vis[agent, :, poi].T.astype(float) - candidates[agent, poi]  # (6, E)
        onehot = (agent[None, :] == np.arange(self.n)[:, None]).astype(float)  # (N, E)
        self._band, self._band_tick = (agent, poi, d, onehot), self.candidates.tick
        self._band_vis = vis & (self.band_m > 0)[:, None, None]  # for the switch band
        return self._band

    def _band_increments(
        self, pos: np.ndarray, candidates: np.ndarray, vis: Visibility, weight: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N,) the smallest and largest increment of the seven band positions (the plan and the
        six shifts), relative to the plan's own (<= 0 and >= 0): ``sum_m phi psi dI`` over the
        edge POIs in the shadow camera's cone, per position."""
        agent, poi, d, onehot = self._band_edges(pos, candidates)
        if not agent.size:
            return np.zeros(self.n), np.zeros(self.n)
        rate = information_rate(
            vis.range_m[agent, poi], self.dt_s, self.k, self.variance_mult[agent, 0]
        )
        wr = np.where(vis.visible[agent, poi], weight[agent, poi] * rate, 0.0)
        per = (d * wr) @ onehot.T  # (6, N): each shifted position's increment minus the plan's
        return np.minimum(per.min(axis=0), 0.0), np.maximum(per.max(axis=0), 0.0)

    def _switch_band_increments(
        self, pos: np.ndarray, weight: np.ndarray, inc: np.ndarray
    ) -> np.ndarray:
        """(N,) >= 0: the largest increment, over the band positions, of a camera that took the
        target the pointing policy picks from there where it is not the shadow's (module doc,
        "Switch band"), relative to the shadow's own camera.

        Per agent and band position: the best never-seen POI visible from there (no
        information in the shadow's map beyond the prior); where it beats the shadow's held
        target by the switch ratio (``select_target_poi``'s hysteresis), the position with the
        best such POI images it -- a camera there aimed at it, the position's own visibility.
        First built on every target the policy picks differently from a band position: close
        in, where the band positions see different targets nearly every tick, that widened the
        high side of most windows, and tuning case 2032's close-in x2.2 consistent liar crossed
        the improved side's sequential test 76 windows after its start instead of within 10.
        """
        hi = np.zeros(self.n)
        vis = self._band_vis
        if vis is None:
            return hi
        info = self.gains.sum(axis=1)  # (N, M) each shadow's information beyond the prior
        phi_v = self.phi / (self.prior_info + info)
        rows = np.arange(self.n)
        held = np.maximum(self.target_poi, 0)
        held_score = np.where(self.target_poi >= 0, phi_v[rows, held], 0.0)
        # the first views only: POIs nobody's share has brought into the shadow's map
        score = np.where(vis & (info == 0.0)[:, None, :], phi_v[:, None, :], -np.inf)
        best = score.argmax(axis=2)  # (N, 6)
        best_score = np.take_along_axis(score, best[..., None], axis=2)[..., 0]
        switch = np.isfinite(best_score) & (best_score > self.switch_ratio * held_score[:, None])
        agents = np.flatnonzero(switch.any(axis=1))
        if not agents.size:
            return hi
        j = np.where(switch[agents], best_score[agents], -np.inf).argmax(axis=1)  # (A,)
        target = best[agents, j]
        cam = (
            pos[agents]
            + self.band_offset_m[agents]
            + self.band_m[agents, None] * BAND_DIRECTIONS[j]
        )
        aim = self.world.pois.pos_body_m[target] - cam
        in_cone, range_m = self.world.visibility.cone_fan(cam, aim[:, None, :])
        seen = in_cone[:, 0, :] & vis[agents, j]
        rate = information_rate(range_m, self.dt_s, self.k, self.variance_mult[agents])
        with np.errstate(invalid="ignore"):
            switched = np.where(seen, weight[agents] * rate, 0.0).sum(axis=1)
        hi[agents] = np.maximum(switched - inc[agents], 0.0)
        return hi

    def _aim_band_increments(
        self,
        pos: np.ndarray,
        candidates: np.ndarray,
        weight: np.ndarray,
        inc: np.ndarray,
        sharp: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N,) the smallest and largest increment of the aim fan relative to the shadow's own
        camera (<= 0 and >= 0; zeros for an agent holding no target): module doc, "Aim band".

        The fan's boresights aim at the shadow's aim point shifted by ``-e`` for the aim errors
        ``e`` (across the line of sight) at the centre ``g_hat - e_shadow`` (the estimate, less
        what the shadow's own aim already holds) and on the circle of ``AIM_BAND_SIGMAS`` rms
        aim errors around it (``AIM_FAN_POINTS`` directions); the camera images from the plan
        with the plan's candidates, as the shadow's own.
        """
        lo, hi = np.zeros(self.n), np.zeros(self.n)
        sigma_m = np.sqrt(self.aim_var_m2 + self.nav_white_var_m2)  # per axis
        rows = np.flatnonzero(self.target_poi >= 0)
        if not rows.size:
            return lo, hi
        b = self.boresight[rows]
        goal = self.world.pois.pos_body_m[self.target_poi[rows]]
        dist = np.maximum(np.linalg.norm(goal - pos[rows], axis=1), 1e-6)
        # the shadow's own camera already aims from g_hat where sharp, from the plan elsewhere
        centre = np.where(sharp[rows, None], 0.0, self.aim_offset_m[rows])
        u, v = cross_axes(b)
        angle = 2.0 * math.pi * np.arange(AIM_FAN_POINTS) / AIM_FAN_POINTS
        radius = self.aim_band_sigmas * sigma_m[rows]
        ring = radius[:, None, None] * (
            np.cos(angle)[None, :, None] * u[:, None, :]
            + np.sin(angle)[None, :, None] * v[:, None, :]
        )  # (R, P, 3) across the line of sight
        across = centre - (centre * b).sum(axis=1, keepdims=True) * b
        errors = np.concatenate([across[:, None, :], across[:, None, :] + ring], axis=1)
        axes = b[:, None, :] * dist[:, None, None] - errors  # aim point shifted by -e
        in_cone, range_m = self.world.visibility.cone_fan(pos[rows], axes)  # (R, P+1, M)
        rate = information_rate(range_m, self.dt_s, self.k, self.variance_mult[rows])
        with np.errstate(invalid="ignore"):
            weighted = np.where(candidates[rows], weight[rows] * rate, 0.0)
        fan = np.where(in_cone, weighted[:, None, :], 0.0).sum(axis=2)  # (R, P+1)
        rel = fan - inc[rows, None]
        lo[rows] = np.minimum(rel.min(axis=1), 0.0)
        hi[rows] = np.maximum(rel.max(axis=1), 0.0)
        return lo, hi

    def predicted_band(self, agent: int, tick_a: int, tick_b: int) -> tuple[float, float]:
        """``(dH_lo, dH_hi)``: the predicted increment between report ticks a < b with, per tick,
        the smallest / largest of the seven band positions' (module doc); ``dH_lo <= predicted
        <= dH_hi``."""
        lo = float(self.cum_lo[tick_b][agent] - self.cum_lo[tick_a][agent])
        hi = float(self.cum_hi[tick_b][agent] - self.cum_hi[tick_a][agent])
        return lo, hi

    def _position_gradient(
        self, pos: np.ndarray, candidates: np.ndarray, weight: np.ndarray
    ) -> np.ndarray:
        """(N, 3) ``d(sum_m phi psi dI)/dr`` of this tick by central differences (per metre)."""
        h = self.gradient_step_m
        out = np.zeros((self.n, 3))
        for axis in range(3):
            incs = []
            for sign in (1.0, -1.0):
                shifted = pos.copy()
                shifted[:, axis] += sign * h
                vis = self.world.visibility.cone(shifted, self.boresight)
                g = information_gain(
                    candidates & vis.visible, vis.range_m, self.dt_s, self.k, self.variance_mult
                )
                incs.append(np.sum(weight * g, axis=1))
            out[:, axis] = (incs[0] - incs[1]) / (2.0 * h)
        return out

    def position_gradient(self, agent: int, tick_a: int, tick_b: int) -> np.ndarray:
        """(3,) ``d(H_i^pred(t_b) - H_i^pred(t_a))/dr`` [per m, LVLH] (``enable_gradients``)."""
        if not self.gradient_step_m:
            raise ValueError("position gradients are off: call enable_gradients first")
        return self.cum_grad[tick_b][agent] - self.cum_grad[tick_a][agent]

    def _sample_increments(
        self, candidates: np.ndarray, in_cone: np.ndarray, range_m: np.ndarray, weight: np.ndarray
    ) -> np.ndarray:
        """(N, S+1) predicted ``H_i`` increments of the fan's cameras over one stride.

        ``sum_m phi psi dI`` with ``dI = stride dt / (k d^2)`` where seen: the weighted rate is
        formed once per (agent, POI) and masked per camera, the same products and the same sum
        over M as weighting the masked gains (an unseen pair adds +0.0 either way).
        """
        rate = information_rate(range_m, self.dt_s * self.stride, self.k, self.variance_mult)
        with np.errstate(invalid="ignore"):  # 0 * inf at an unseen d = 0, masked below
            weighted = weight * rate
        visible = candidates[:, None, :] & in_cone
        return np.where(visible, weighted[:, None, :], 0.0).sum(axis=2)

    def predicted(self, agent: int, tick_a: int, tick_b: int) -> float:
        """Predicted increment of agent's ``H_i`` between report ticks a < b."""
        return float(self.cum_pred[tick_b][agent] - self.cum_pred[tick_a][agent])

    def predicted_gain(self, agent: int, tick_a: int, tick_b: int) -> float:
        """Predicted information gained between report ticks a < b."""
        return float(self.cum_gain[tick_b][agent] - self.cum_gain[tick_a][agent])

    def seeing_fraction(self, agent: int, tick_a: int, tick_b: int) -> float:
        """Share of the ticks (a, b] in which the shadow of ``agent`` gains information."""
        if tick_b <= tick_a:
            return 0.0
        cum = np.array([self.cum_gain[k][agent] for k in range(tick_a, tick_b + 1)])
        return float(np.count_nonzero(np.diff(cum) > 0)) / (tick_b - tick_a)

    def predicted_range_m(self, agent: int, tick_a: int, tick_b: int) -> float:
        """The predicted images' range claim over ticks (a, b]: ``sqrt(n / sum 1/d^2)`` [m]
        (the harmonic-square mean range a report's ``n_obs`` and ``inv_range_sq_sum`` give),
        from the planned position; ``inf`` when the shadow predicts no image."""
        n = self.predicted_images(agent, tick_a, tick_b)
        inv = float(self.cum_inv_sq[tick_b][agent] - self.cum_inv_sq[tick_a][agent])
        return math.sqrt(n / inv) if n > 0 and inv > 0 else math.inf

    def predicted_images(self, agent: int, tick_a: int, tick_b: int) -> float:
        """The images the shadow predicts over ticks (a, b] (POIs seen, summed over ticks)."""
        return float(self.cum_images[tick_b][agent] - self.cum_images[tick_a][agent])

    def closest_range_m(self, agent: int, tick_a: int, tick_b: int) -> float:
        """The planned position's smallest distance to any POI over ticks (a, b] [m]."""
        return float(min(self.closest_m[k][agent] for k in range(tick_a + 1, tick_b + 1)))

    def planned_track_m(self, agent: int, tick_a: int, tick_b: int) -> np.ndarray:
        """(T, 3) the planned positions of ``agent`` at ticks a..b inclusive (LVLH, m)."""
        return np.array([self.planned_m[k][agent] for k in range(tick_a, tick_b + 1)])

    def sampled(self, agent: int, tick_a: int, tick_b: int) -> tuple[float, np.ndarray]:
        """Stride-sampled increments between report ticks a < b: (nominal, (S,) samples)."""
        d = self.cum_samples[tick_b][agent] - self.cum_samples[tick_a][agent]
        return float(d[0]), d[1:]
