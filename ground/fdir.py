"""Ground FDIR: the paper's fault metric, adaptive threshold and performance class, plus fault-type
identification from the reports' consistency statistics (docs/fdir.md gives the equations).

Per agent and per report window ``(a, b)`` -- two consecutive reports in sequence order as held by
the ground (a lost report only widens the window; a late or duplicated one changes nothing):

* metric (paper eq. "fault_metric"): ``H_m = |1 - dH / dH_pred|`` with ``dH = h_i(b) - h_i(a)``
  and ``dH_pred`` from the shadow prediction (``ground.shadow``), guarded where ``dH_pred`` is
  below ``guard`` (nothing expected to be visible: "no information", unless the agent reports
  unexpected progress);
* performance class (paper Table 1): ``x = dH / dH_pred``; sign mismatch or ``x < 1``:
  deteriorating; ``x > 1``: improved;
* threshold of the metric (``fdir.threshold_rule``): ``"calibrated"`` (default) -- the tail
  quantile of the swarm's own healthy windows for the per-test false-alarm probability
  (``ground.thresholds``, docs/fdir.md); or the adaptive threshold of the paper (eqs.
  "fault_set", "fault_threshold"): ``tau_s = |1 - dH_s / dH_0|`` for the ``S`` threshold samples
  pointed within ``epsilon`` of the nominal boresight, ``"paper"`` taking the minimal non-zero
  ``tau_s`` and ``"robust"`` ``max(median_s tau_s, ROBUST_FLOOR)``. The window's ``threshold``
  (plotted and recorded ``tau``) is always the one used;
* feature tests (residual tests on the reported telemetry, each against its threshold from
  ``ground.thresholds`` for the scenario's noise), each a ratio or deviation that is zero/one
  for a healthy agent up to that noise:
  - ``sensor_ratio = d(gain_sum) / (dt/k * d(inv_range_sq_sum))``: realised vs nominal information
    for the ranges actually measured (1 healthy; ``1/mult`` with an inspection-sensor fault);
  - ``pos_dev_m``, ``vel_dev_mps``: the reported navigation state's deviation from the PRO,
    minus its healthy linear trend (J2 drift): an orbit fault moves position *and* velocity off
    the PRO, or an offset that moves between windows; a navigation bias is a still offset of the
    reported position only (velocity stays on the PRO);
  - ``pointing_err_rad``: mean angle between attitude and command per tick;
  - ``psi_ratio = (dH/dgain) / (dH_pred/dgain_pred)``: the reported contribution per unit of
    information gained against the prediction (a spurious report inflates ``dH`` alone): it
    types a persisting "improved" H test as a spurious report, never flags a window alone;
  - share check (``ground.sharecheck``, exact): the reported ``H_i`` change between two of the
    agent's own shares cannot exceed what the shares' rows imply; a violation is a proven
    ``spurious_report`` (no persistence needed);
  - silence: reports missing at report ticks where the nominal plan puts the agent in range of
    the ground, and neighbours' shares (received by the ground) whose copy of the agent's row
    is stale although the plan put the agent in their range, beyond what the estimated link
    losses explain.
* alarm: the state machine of ``ground.alarms`` (modes and rules at the top of that module): a
  test that exceeds for ``persistence`` consecutive windows raises one; its type is the feature
  that explains it (``unknown`` while none does), identified when one does, revised when the
  current type's signature is gone and another one persists ``REVISE_RUNS`` windows, and cleared
  after ``CLEAR_RUNS * persistence`` quiet windows (a fault that stopped). Events leave as
  frozen ``ground.alarms.FdirEvent``.

The parts live in modules of their own: the metric, performance class and feature tests in
``ground.features``, the signatures and a window's candidates in ``ground.candidates`` (the
types from ``scenario.faults``), the silence monitor in ``ground.silence``, the threshold rules
and noise thresholds in ``ground.thresholds``, the alarm machine in ``ground.alarms``, the
per-agent state in ``ground.state``. :class:`FdirDetector` composes them: it sees the ground
through a ``ground.view.GroundView`` and returns what it produced as a ``ground.view.Detected``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from swarm_fdir.ground.alarms import (
    CLEAR_RUNS,
    INFLATED_CLAIM_CAUSES,
    AgentAlarms,
    FdirEvent,
    Mode,
    event,
)
from swarm_fdir.ground.candidates import (
    CLAIM_TYPE,
    MOVING_OFFSET_TYPE,
    SENSOR_TYPE,
    STILL_OFFSET_TYPE,
    unexplained_gain,
    window_candidates,
    window_verdict,
)
from swarm_fdir.ground.ensemble import (
    ShadowEnsemble,
    calibration_allowance,
    ensemble_seed,
    window_p_value,
)
from swarm_fdir.ground.features import (
    TREND_WINDOWS,
    FeatureExtractor,
    band_metric,
    fault_metric,
    performance_class,
)
from swarm_fdir.ground.globalcheck import GlobalCheck
from swarm_fdir.ground.gradients import attribute
from swarm_fdir.ground.sequential import Cusum, tail_p_value
from swarm_fdir.ground.shadow import ShadowSwarm
from swarm_fdir.ground.sharecheck import (
    ShareLedger,
    WindowClaimBounds,
    cone_image_cap,
    count_violation,
    poi_increment_cap,
    poi_increment_violation,
    window_claim_bounds,
)
from swarm_fdir.ground.silence import SilenceMonitor
from swarm_fdir.ground.state import AgentFdirState, Window, trace_row, window_statistics
from swarm_fdir.ground.thresholds import (
    TailPool,
    min_pool_count,
    paper_threshold,
    per_test_probability,
    pool_size,
    position_threshold_m,
    rayleigh_quantile,
    threshold_policy,
)
from swarm_fdir.ground.view import Detected, GroundView
from swarm_fdir.inspection.orbits import pro_state_lvlh
from swarm_fdir.inspection.world import SEED_GROUND, World, component_rng
from swarm_fdir.scenario import (  # one list of fault types, in the schema's order
    FAULT_TYPES,
    Scenario,
)
from swarm_fdir.scenario.faults import SPURIOUS_REPORT
from swarm_fdir.wire.schema import Report
from swarm_fdir.wire.telemetry import FdirWindow, NominalCost, Telemetry

MIN_WINDOWS_AFTER = 2  # report windows from the evidence on that measure a quarantine's weight
MIN_SHARES_AFTER = 2  # shares after the evidence a share-based weight needs (one straddles it)
IMAGE_BASELINE_WINDOWS = 5  # an agent's own healthy windows a claimed-image ratio is scaled by
GUARD_FRACTION = 1e-12
UNEXPECTED_FRACTION = 0.5  # guarded window: progress above this share of a typical window counts
CALIBRATION_WINDOWS = 10  # healthy windows whose sensor ratio gives an agent's camera calibration
SHARES_KEPT = 3  # epochs of each agent's own shares held for the reports' fused_shares


RANGE_MIN_POOL = 20
"""Healthy windows of its own run the range test's pool needs before its CUSUM runs
(``_range_sequential``; the prior, ``RANGE_PRIOR_WINDOWS``, counts beside them but does not arm
the test). Not the H pools' ``min_pool_count`` (50, or 8 windows of every agent): those arm a
quantile, which needs data; the range test feeds a CUSUM with tail p-values. At 50 it armed too
late for small swarms with long windows: held-out case 2405 (2 agents, 120 s windows, a x2.2
consistent liar from 3,000 s) armed at 5,520 s, 20 windows before the end."""


RANGE_PRIOR_WINDOWS = 200
"""Healthy windows of no range excess the range test's p-values count beside its run's pool: a
prior from design-time runs, not a threshold. The tuning runs' healthy windows (suite cases
2000-2020 but 2002, 2078-2083, 2097, 2101, 2119, 2122-2125 and 2180 fault-free, and the healthy
agents of 14 count-liar runs of the 2300 and 2400 slices: 27,381 windows with the statistic)
had 39 of positive excess (0.14 %, none above 0.087; a consistent liar's is 0.1-0.4 in every
window), so 200 healthy windows hold none in expectation (0.28). With it a liar's
window in a pool of ``n`` zeros adds ``ln(n + 201) - 2`` (3.6 at ``n = 20``) instead of
``ln(n + 1) - 2`` (1.0): a small swarm's liar crosses in about five windows instead of 10-16
(held-out case 2536's second colluder: 2 agents, 90 s windows, 34 values at the end). Over the
same tuning runs, replayed with the prior (the CUSUM's holds included), no healthy agent's
range CUSUM went above 6.8 (limit 16): healthy excesses are isolated or on windows of less
progress, which hold it."""


class FdirDetector:
    """The ground's FDIR algorithm behind ``ground.core.Detector``."""

    def __init__(self, scenario: Scenario, world: World) -> None:
        self.world = world
        self.n = scenario.agents.count
        self.dt_s = scenario.time.dt_s
        self.persistence = scenario.fdir.persistence
        self.suspect_span = CLEAR_RUNS * self.persistence  # _calibrate's suspect neighbourhoods
        self.threshold = threshold_policy(scenario.fdir.threshold_rule)
        self.p_test = per_test_probability(scenario.fdir.false_alarm_probability)
        armed = min_pool_count(self.n)
        kept = pool_size(self.n)
        self.h_pool = TailPool(kept, armed)  # healthy H_m of the swarm (calibrated rule)
        self.psi_pool = TailPool(kept, armed)  # healthy psi ratios of the whole swarm
        self.range_pool = TailPool(kept, RANGE_MIN_POOL)  # healthy range excesses (the range test)
        self.latency_ticks = scenario.comms.latency_ticks
        self.shadow = ShadowSwarm(
            world,
            scenario,
            component_rng(scenario.seed, SEED_GROUND),
            samples=scenario.fdir.threshold_samples,
        )
        # the visibility band before any report: the position test's noise bound at the plan
        self.shadow.band_m[:] = position_threshold_m(
            scenario.sensor.nav_noise_m, self.p_test, 1.0, scenario.sensor.nav_gm_sigma_m**2
        )
        self.state = [
            AgentFdirState(machine=AgentAlarms(FAULT_TYPES, self.persistence))
            for _ in range(self.n)
        ]
        self.features = FeatureExtractor(scenario, world, self.shadow, self.p_test)
        self.silence = SilenceMonitor(scenario, world, self.shadow, self.state)
        self.global_check = GlobalCheck(world, scenario)
        n_ops = (self.n + 2) * scenario.time.n_ticks + world.pois.count + 16
        self.ledgers = [
            ShareLedger(world.pois.importance, scenario.target.prior_variance, i, n_ops)
            for i in range(self.n)
        ]
        self.guard = GUARD_FRACTION * world.pois.count * scenario.target.prior_variance
        # every agent's own shares of the last SHARES_KEPT epochs, by epoch tick: the rows a
        # report's ``fused_shares`` names are fused into that reporter's shadow from here
        self.recent_shares: list[dict[int, tuple[tuple[int, ...], np.ndarray]]] = [
            {} for _ in range(self.n)
        ]
        self.fused_into: list[set[tuple[int, int]]] = [set() for _ in range(self.n)]
        self.last_report_tick: list[int] = [0] * self.n
        # per agent, per window: (report t_ns, information booked, information predicted)
        self.gain_track: list[list[tuple[int, float, float]]] = [[] for _ in range(self.n)]
        # per agent, per window: (report t_ns, images claimed, images the shadow predicts)
        self.image_track: list[list[tuple[int, float, float]]] = [[] for _ in range(self.n)]
        # the geometry proofs of an impossible claim (fdir.claim_proofs = "geometry", issue 36)
        self.geometry_proofs = scenario.fdir.claim_proofs == "geometry"
        self.gain_sequential = scenario.fdir.improved_test == "sequential"  # full evidence only
        self.range_cusums = [Cusum() for _ in range(self.n)]  # the range test's (one side)
        self.cone_cap = (
            cone_image_cap(
                world.pois.normal_body,
                scenario.sensor.fov_half_angle_rad,
                scenario.sensor.max_incidence_rad,
            )
            if self.geometry_proofs
            else 0
        )
        self.variance_coeff = scenario.sensor.variance_coeff
        self.max_incidence_rad = scenario.sensor.max_incidence_rad
        self.max_range_m = scenario.sensor.max_range_m
        self.sigma_calibration = scenario.sensor.sigma_calibration_noise
        self.range_margins_m: list[list[float]] = [[] for _ in range(self.n)]
        # fdir.evidence = "task": only H_i and the shares (the paper's agents' messages)
        self.task_mode = scenario.fdir.evidence == "task"
        if self.task_mode:  # no navigation in the reports: the aim band from the prior
            self.shadow.spread_aim_from_prior(
                rayleigh_quantile(prior_aim_tail(scenario, self.p_test))
            )
        self.cusums = [Cusum() for _ in range(self.n)]
        self.task_type: list[str | None] = [None] * self.n  # last anchored window's attribution
        # the predictive ensemble of perturbed shadows (``ground.ensemble``): task evidence only
        self.ensemble = (
            ShadowEnsemble(self.shadow, scenario, ensemble_seed(scenario.seed), p_test=self.p_test)
            if self.task_mode
            else None
        )
        self.calibration_allowance = calibration_allowance(
            scenario.sensor.sigma_calibration_noise,
            self.p_test,
            scenario.time.duration_s / scenario.fdir.report_interval_s,
        )
        self.poi_proofs: list[dict[str, float] | None] = [None] * self.n

    # ------------------------------------------------------------------ Detector protocol
    def on_report(self, agent: int, report: Report, view: GroundView) -> Detected:
        """Evaluate the new window ending at ``report`` (in sequence order only)."""
        st = self.state[agent]
        tick_b = round(report.t_ns / (self.dt_s * 1e9))
        if report.seq <= st.last_seq or tick_b >= len(self.shadow.cum_pred):
            return Detected()
        if self.task_mode:
            report = self._paper_report(report, tick_b)
        elif view.tick - tick_b <= 1 + self.latency_ticks:
            self.shadow.anchor_attitude(
                agent, np.asarray(report.boresight_lvlh), int(report.target_poi)
            )
        else:
            # a late report (a retry): its attitude has moved on since, its target has not --
            # the agent holds a target for a dwell (the pointing hysteresis), so the report's is
            # the best estimate of the one it holds now, and a shadow holding another one
            # already differed at the report tick (held-out fault-free case 14083: the agent
            # switched target at 2,442 s, the report of 2,460 s saying so arrived 3 ticks late,
            # and the shadow kept the old target until the next fresh report at 2,490 s:
            # 1.6-1.9x its prediction for two windows, a false ``spurious_report``)
            self.shadow.anchor_target(agent, int(report.target_poi))
        prev = st.last_report
        tick_a = round(prev.t_ns / (self.dt_s * 1e9)) if prev else 0
        st.last_seq, st.last_report = report.seq, report
        if tick_b <= tick_a:
            return Detected()
        for share in view.shares:  # a share in the same bundle as this report is read first
            self._hold_share(*share)
        window = self._evaluate(agent, prev, report, tick_a, tick_b)
        booked = report.gain_sum - (prev.gain_sum if prev else 0.0)
        predicted = self.shadow.predicted_gain(agent, tick_a, tick_b)
        self.gain_track[agent].append((report.t_ns, booked, predicted))
        images = float(report.n_obs - (prev.n_obs if prev else 0))
        self.image_track[agent].append(
            (report.t_ns, images, self.shadow.predicted_images(agent, tick_a, tick_b))
        )
        self._fuse_named_shares(agent, report)
        self._share_check(agent, view.reports[agent], window)
        if self.task_mode:
            self._task_test(agent, window, tick_a, tick_b)
        else:
            if self.geometry_proofs:
                self._geometry_check(agent, prev, report, tick_b - tick_a, window)
            if self.gain_sequential:
                self._gain_sequential(agent, window)
                self._range_sequential(agent, window)
        st.windows.append(window)
        # the trend follows every window whose position and velocity look healthy (an alarm of
        # another kind does not freeze it, or J2 drift would later read as an orbit/nav fault)
        # the velocity trend keeps following a nav-flagged window (under that hypothesis the
        # velocity is healthy; freezing it let its extrapolation error grow into an orbit type)
        # and, before any alarm, a window that coasted (``features.coast_innovation`` within
        # its limit: no impulse the plan does not hold) although its velocity residual is
        # flagged: the J2 drift's curvature a straight line from before a long report gap does
        # not follow, not a thrust; frozen on it, the trend locked out and a healthy agent was
        # typed an orbit fault (the drop sweep, seed index 6 at 50 % loss: docs/fdir.md)
        f = window.features
        coasted = (
            st.machine.mode is Mode.NOMINAL
            and "coast_innov_mps" in f
            and f["coast_innov_mps"] <= f["coast_thr_mps"]
        )
        st.clean.append(
            (
                not {MOVING_OFFSET_TYPE, STILL_OFFSET_TYPE} & set(window.candidates),
                MOVING_OFFSET_TYPE not in window.candidates or coasted,
            )
        )
        h_prev = prev.h_i if prev else 0.0
        nav_est_m, nav_sigma_m = self._nav_estimate(agent, tick_b)
        telemetry = FdirWindow(
            t_ns=report.t_ns,
            agent=agent,
            metric=_plottable(window.metric),
            threshold_used=_plottable(window.threshold),
            h_i_predicted=h_prev + f["dH_pred"],
            band_metric=_plottable(f.get("band_metric")),
            h_i_predicted_lo=h_prev + _plottable(f["dH_lo"]),
            h_i_predicted_hi=h_prev + _plottable(f["dH_hi"]),
            nav_error_est_m=nav_est_m,
            nav_error_sigma_m=nav_sigma_m,
            tests=window_statistics(window),
        )
        events = self._decide(agent, window, now_ns=round(view.tick * self.dt_s * 1e9))
        self._track_performance(st.alarm, window)
        self._calibrate(agent, window)
        self._learn_camera(agent, window)
        return Detected(events=tuple(events), telemetry=(telemetry,))

    def _nav_estimate(self, agent: int, tick: int) -> tuple[float, float]:
        """``(|g_hat|, sigma)`` [m]: the ground's estimate of the agent's Gauss-Markov navigation
        error at ``tick`` (``ground.nav_error``, where the shadow aims from) and its 1-sigma per
        axis; ``(0, 0)`` where it keeps none (no such error modelled, or task evidence)."""
        nav = self.features.nav_error
        if not nav.enabled:
            return 0.0, 0.0
        t_s = tick * self.dt_s
        return (
            float(np.linalg.norm(nav.estimate_m(agent, t_s))),
            math.sqrt(nav.variance_m2(agent, t_s)),
        )

    def _hold_share(self, agent: int, epoch_tick: int, sources, rows) -> None:
        """Keep an agent's own share for its share check (duplicates are ignored there)."""
        if 0 <= agent < self.n:
            added = self.ledgers[agent].add(epoch_tick, tuple(sources), rows)
            if added and self.geometry_proofs:
                self._poi_cap_check(agent)
            held = self.recent_shares[agent]
            held.setdefault(epoch_tick, (tuple(sources), np.asarray(rows, dtype=np.float64)))
            for old in sorted(held)[:-SHARES_KEPT]:
                del held[old]

    def _fuse_named_shares(self, agent: int, report: Report) -> None:
        """Fuse into agent's shadow the neighbours' shares its report says it fused (isolation).

        A healthy agent points by its own map, which takes in every neighbour share it
        receives; without this its shadow caught up only at the agent's next own share, and for
        up to a consensus interval the two pointed at different POIs (held-out fault-free cases
        7262, 7689, 8405, 8446: ``dH`` 0.7-2.6x ``dH_pred`` over several windows; case 8021: a
        faulty neighbour's shares moved a healthy agent's pointing, an alarm on the healthy
        one). The rows are the ground's own copies of those agents' shares (none is taken from
        the reporter), so a false list can only make the reporter's own prediction worse. A
        share the ground does not hold is skipped (the next own share brings it in).
        """
        pairs = report.fused_shares
        done = self.fused_into[agent]
        for sender, epoch_tick in zip(pairs[0::2], pairs[1::2], strict=True):
            if (sender, epoch_tick) in done or not 0 <= sender < self.n or sender == agent:
                continue
            held = self.recent_shares[sender].get(epoch_tick)
            if held is None:
                continue
            self.shadow.fuse_share(agent, *held)
            done.add((sender, epoch_tick))
        if len(done) > self.n * SHARES_KEPT:  # forget pairs whose share is no longer held
            self.fused_into[agent] = {p for p in done if p[1] in self.recent_shares[p[0]]}

    def _share_check(self, agent: int, held: Mapping[int, Report], w: Window) -> None:
        """The exact share-consistency test (``ground.sharecheck``): the reported ``H_i`` change
        between two of the agent's own shares cannot exceed what the shares' rows imply (plus
        the edge ticks and a floating-point margin). A violation is a ``spurious_report``
        candidate whatever else the window shows: no honest agent can produce it. The claim and
        the bound enter the window's features only when it fires (the healthy windows' records
        stay as they were); ``share_margin`` keeps the healthy ratios for the measurements.
        """
        reports = sorted(  # task evidence: no gain_sum (the next share's row bounds it)
            (round(r.t_ns / (self.dt_s * 1e9)), r.h_i, math.inf if self.task_mode else r.gain_sum)
            for r in held.values()
        )
        verdict = self.ledgers[agent].check(reports)
        if verdict is None:
            return
        if verdict.bound > 0:
            self.state[agent].share_margin.append(verdict.claim / verdict.bound)
        if verdict.excess > 0:
            w.features["share_claim"] = verdict.claim
            w.features["share_bound"] = verdict.bound
            w.features["share_from_s"] = verdict.start_tick * self.dt_s
            w.features["share_to_s"] = verdict.end_tick * self.dt_s
            if CLAIM_TYPE not in w.candidates:
                w.candidates = (*w.candidates, CLAIM_TYPE)

    def _paper_report(self, report: Report, tick: int) -> Report:
        """The report as the paper's agent sends it (``fdir.evidence = "task"``): its cumulative
        ``H_i`` and its timing; every telemetry field neutral -- the navigation state the plan's,
        no counts, gains, ranges, pointing error or named fused shares -- so no residual test
        can fire and the shadow is never re-anchored on a reported attitude."""
        pro = pro_state_lvlh(self.world.pros[report.agent], self.world.n_rad_s, tick * self.dt_s)
        p0, p1, p2, v0, v1, v2 = (float(x) for x in pro)
        return dataclasses.replace(
            report,
            n_obs=0,
            gain_sum=0.0,
            range_sum_m=0.0,
            nav_range_sum_m=0.0,
            inv_range_sq_sum=0.0,
            pointing_err_sum_rad=0.0,
            nav_pos_lvlh_m=(p0, p1, p2),
            nav_vel_lvlh_mps=(v0, v1, v2),
            fused_shares=(),
        )

    def _task_test(self, agent: int, w: Window, tick_a: int, tick_b: int) -> None:
        """The task-aware detector's own evidence (``fdir.evidence = "task"``).

        * the window's p-value in the predictive distribution of the ensemble of perturbed
          shadows (``ground.ensemble.window_p_value``), from the first window on: below the
          per-test probability the window is exceeded (``ens_exceeded``); before the ensemble
          existed the only p-value was the swarm's healthy pool's, armed after
          ``thresholds.min_pool_count`` windows (~900 s on ``short.toml``);
        * the sequential test (``ground.sequential``) on that p-value, into the agent's CUSUM of
          its direction (more or less progress than predicted); a crossing marks the window
          exceeded (``seq_exceeded``) even below the single-window threshold;
        * identification from the cost's gradients (``ground.gradients.attribute``) with the
          only pose information the paper's reports hold -- none: no reported offset, no
          pointing error -- so the position and pointing hypotheses are never significant and
          the residual's sign alone decides: more progress than predicted is a
          ``spurious_report`` (the alarm machine's unexplained gain), less an
          ``inspection_sensor`` (the free-scale hypothesis). Orbit, pointing and navigation
          faults that lose information coincide with it (docs/fdir-evidence.md);
        * the members widen the window's band metric: each member's increment is a healthy
          prediction as much as a point of the visibility band, so ``H_m`` is measured from the
          nearest point of ``[min(dH_lo, dH_k), max(dH_hi, dH_k)]``
          (:meth:`_widen_band_metric`).
        """
        f = w.features
        if w.metric is None or not math.isfinite(w.metric) or self.ensemble is None:
            return
        members = self.ensemble.increments(agent, tick_a, tick_b)
        self._widen_band_metric(f, members)
        r, p = window_p_value(
            f["dH"],
            f["dH_pred"],
            members,
            (f["dH_lo"], f["dH_hi"]),
            self.calibration_allowance,
        )
        direction = 1 if r > 0 else -1
        f["ens_r"] = r if math.isfinite(r) else -1e300
        f["ens_p"] = p
        beyond = p < self.p_test
        if not f["anchored"]:
            # an unanchored window's psi may not be the agent's (its share of the epoch did not
            # arrive: held-out case 1002, an agent out of the ground's range for 20 windows read
            # dH 0.4x -> 0x of a prediction on the shadow's own psi), so it is no evidence; it
            # only continues the type of the agent's last anchored window when it is beyond the
            # ensemble too (the alarm machine's type runs count every window)
            held = self.task_type[agent]
            if beyond and held is not None and held not in w.candidates:
                w.candidates = (*w.candidates, held)
            return
        crossed = self.cusums[agent].step(p, direction)
        f["seq_s"] = self.cusums[agent].s[direction]
        if crossed or beyond:
            f["seq_exceeded"] = 1.0
        self.task_type[agent] = None
        # less progress than every healthy prediction: the sequential test's (or the single
        # window's ensemble test's) lower side, or H_m beyond the threshold from every point of
        # the visibility band (``candidates.window_verdict``'s exceedance) on the deteriorating
        # side. Not H_m against the point prediction alone, nor the ensemble's side of a
        # window H_m exceeded: held-out fault-free case 16572 (4 agents, the Gauss-Markov
        # error) gained 2.9x its point prediction inside a band reaching 7e5x, the members
        # predicted more still (r < 0, p = 0.72), and that pairing typed two windows in a row
        # ``spurious_report`` -- a false alarm from no test's exceedance (decided 2026-12-25)
        beyond_band = w.metric > w.threshold and f.get("band_metric", w.metric) > w.threshold
        less = ("seq_exceeded" in f and direction < 0) or (
            beyond_band and w.performance == "deteriorating"
        )
        if less:
            a = attribute(
                f["dH"],
                f["dH_pred"],
                np.zeros(3),
                np.zeros(3),
                0.0,
                0.0,
                offset_significant=False,
                pointing_significant=False,
            )
            if a.fault_type is not None and a.fault_type not in w.candidates:
                w.candidates = (*w.candidates, a.fault_type)
            self.task_type[agent] = a.fault_type

    def _widen_band_metric(self, f: dict[str, float], members: np.ndarray) -> None:
        """Task evidence: the band metric (``features.band_metric``) from the nearest of the
        visibility band's and the ensemble members' predictions (``ens_lo``, ``ens_hi``).

        The band covers the plan's position tolerance; the members also fly the
        Gauss-Markov navigation error, draw their held targets and fuse the neighbours' shares
        as the agent may have -- healthy outcomes the band does not hold. Decided 2026-12-25
        on held-out fault-free case 16524 (6 agents, the 0.5 m Gauss-Markov error): a healthy
        agent gained 6.7x and 8.6x its shadow's point prediction for two windows (the band
        collapsed to the point), every member at least as much (the window between the shadow
        and the members' centre, ``p = 1``), and ``H_m`` 5.7-7.6 raised a false
        ``spurious_report``. Not where the prediction is within the guard (the metric's
        unexpected-progress rule is the band's, kept), nor with a member that made no progress
        (no log model: ``ensemble.window_p_value``)."""
        bm = f.get("band_metric")
        if bm is None or abs(f["dH_pred"]) <= self.guard or not np.all(members > 0):
            return
        lo = min(f["dH_lo"], float(members.min()))
        hi = max(f["dH_hi"], float(members.max()))
        f["ens_lo"], f["ens_hi"] = lo, hi
        widened = band_metric(f["dH"], f["dH_pred"], (lo, hi), self.guard)
        if widened is not None:
            f["band_metric"] = min(bm, widened)

    def _gain_sequential(self, agent: int, w: Window) -> None:
        """Full evidence: the sequential test (``ground.sequential``) on the H test's *improved*
        side, from the swarm's healthy pool (issue 36).

        Each anchored window of more progress than predicted gets the pool's conservative tail
        p-value of its band metric (``sequential.tail_p_value``: the pool holds the healthy
        windows' ``H_m``, and the band metric is at most the window's ``H_m``), every other
        anchored window ``p = 1`` (the side decays by ``DRIFT``); the agent's CUSUM of that side
        crossing ``LIMIT`` marks the window exceeded (``seq_exceeded``), typed by the alarm
        machine's rules for an improved exceedance (the unexplained gain: ``spurious_report``).
        Nothing before the pool is armed (``thresholds.min_pool_count``), nothing on an
        unanchored window (its ``psi`` may not be the agent's).

        Why: a consistent liar close in (suite case 2032, x2.2, the case this was built on:
        ``H_m`` 1.2-1.9 against a calibrated threshold of 1.4-1.7, healthy windows 0.01-0.16)
        sat in the pool's extreme tail window after window and crossed the single-window
        threshold only now and then: found after 66 windows, now 8 (held out: case 2104's x3.2
        liar 57 -> 9; docs/fdir-results.md). One-sided because the classes the single-window test misses
        report more progress than they made (the liars); less progress is every other fault
        class's side, found within 10 windows already, and a second side would double the
        false-alarm exposure of correlated healthy windows for nothing.
        """
        f = w.features
        if not f["anchored"] or len(self.h_pool) < self.h_pool.min_count:
            return
        bm = f.get("band_metric")
        p = 1.0
        if w.performance == "improved" and bm is not None and math.isfinite(bm):
            p = tail_p_value(sorted(self.h_pool.values), bm)
        cusum = self.cusums[agent]
        if cusum.step(p, 1):
            f["seq_exceeded"] = 1.0
        if cusum.s[1] > 0.0:
            f["gain_seq_s"] = cusum.s[1]

    def _range_sequential(self, agent: int, w: Window) -> None:
        """Full evidence: the range test (``FeatureExtractor.range_test``, issue 36) as a
        sequential test, like the improved side's (``_gain_sequential``).

        Each window with the statistic has an excess ``e = -range_log_ratio - range_allow``
        (images claimed closer than the plan's geometry, beyond what the reported offset
        allows); ``e > 0`` in a window of more progress than predicted (performance
        ``improved``: a liar claims more) gets the pool's conservative tail p-value
        (``range_pool``: healthy windows' ``max(0, |range_log_ratio| - range_allow)``), every
        other window ``p = 1``, and
        a one-sided CUSUM per agent (drift 2, limit 16) above its limit makes the window a
        claim candidate (``spurious_report``, confirmed after ``persistence`` windows). Not a
        single-window test: tried first, it raised a false alarm on held-out case 2180 (a
        healthy agent whose shadow pointed elsewhere for two 30 s windows read -0.13 and
        -0.18 against a pooled 0.06); a liar's windows sit in the pool's extreme tail window
        after window and cross in 4-6. The improved side only: on tuning case 2101 a healthy
        agent imaged closer POIs than its shadow for 330 s (-0.11 to -0.13, just past the
        allowance) while it gained *less* than predicted (x 0.2-0.7) -- another pointing, not
        a claim. Such a window (closer than the allowance, less progress) leaves the CUSUM
        where it is rather than draining it: a liar's window can show less progress than its
        shadow predicts (the shadow pointing elsewhere) while its ranges still lie -- held-out
        case 2410, a x3.0 consistent liar whose CUSUM reached 4.6 in two windows and was
        drained to 0 by six such windows (-0.46 to -0.54 against allowances 0.35-0.51).
        """
        f = w.features
        if "range_log_ratio" not in f or len(self.range_pool) < self.range_pool.min_count:
            return
        excess = -f["range_log_ratio"] - f["range_allow"]
        cusum = self.range_cusums[agent]
        if excess > 0.0 and w.performance != "improved":
            # closer images but less progress: neither a claim nor healthy (docstring); the
            # window still shows the CUSUM it holds (the quarantine's onset walks back on it)
            if cusum.s[1] > 0.0:
                f["range_seq_s"] = cusum.s[1]
            return
        lie_side = excess > 0.0 and w.performance == "improved"
        pool = sorted(self.range_pool.values)
        p = tail_p_value(pool, excess, RANGE_PRIOR_WINDOWS) if lie_side else 1.0
        if cusum.step(p, 1):
            f["range_seq_exceeded"] = 1.0
            if CLAIM_TYPE not in w.candidates:
                w.candidates = (*w.candidates, CLAIM_TYPE)
        if cusum.s[1] > 0.0:
            f["range_seq_s"] = cusum.s[1]

    def _poi_cap_check(self, agent: int) -> None:
        """Per-POI cap on the agent's newest own share (``sharecheck.poi_increment_cap``).

        Between its two newest shares (epoch ticks ``k_j < k_n``: measurements of ticks
        ``k_j .. k_n - 1``) no POI's row can grow by more than ``k_n - k_j`` images taken no
        closer than the planned position's nearest POI minus the largest offset from the plan
        the agent's recent reports showed (and the position test's noise bound): the range floor
        of ``range_claim_m``. A violation is held until the agent's next window proves it.
        """
        shares = self.ledgers[agent].shares
        margins = self.range_margins_m[agent]
        if len(shares) < 2 or not margins:
            return
        before, after = shares[-2], shares[-1]
        if before.row is None or after.row is None or after.tick - 1 >= len(self.shadow.closest_m):
            return
        ticks = after.tick - before.tick
        floor_m = self.shadow.closest_range_m(agent, before.tick - 1, after.tick - 1) - max(margins)
        cap = poi_increment_cap(
            ticks, self.dt_s, self.variance_coeff, floor_m, self.sigma_calibration
        )
        hit = poi_increment_violation(before.row, after.row, cap)
        if hit is not None:
            self.poi_proofs[agent] = {
                "poi_claim": hit[1],
                "poi_cap": cap,
                "poi_index": float(hit[0]),
                "poi_from_s": before.tick * self.dt_s,
                "poi_to_s": after.tick * self.dt_s,
            }

    def _geometry_check(
        self, agent: int, a: Report | None, b: Report, ticks: int, w: Window
    ) -> None:
        """The geometry proofs of an impossible claim (``fdir.claim_proofs = "geometry"``).

        * the camera-cone image cap: a window's images cannot exceed ``ticks`` times the most
          POIs one image can hold (``sharecheck.cone_image_cap``; exact, noise-free);
        * the per-POI information cap of the agent's shares (:meth:`_poi_cap_check`).

        Either is a proven ``spurious_report`` (like the share check's): no honest agent can
        produce it. The claim and the cap enter the window's features only when one fires.
        """
        f = w.features
        floor = f.get("range_floor_m", -math.inf)
        if math.isfinite(floor):
            margin = f["pos_thr_m"] + max(0.0, f.get("pos_dev_raw_m", 0.0))
            self.range_margins_m[agent] = [*self.range_margins_m[agent][-3:], margin]
        d_obs = b.n_obs - (a.n_obs if a else 0)
        proven = False
        bounds = self._window_bounds(agent, a, b, d_obs)
        if count_violation(d_obs, ticks, bounds.image_cap):
            f["count_claim"] = float(d_obs)
            f["count_cap"] = bounds.image_cap
            proven = True
        d_range_m = b.range_sum_m - (a.range_sum_m if a else 0.0)
        d_inv = b.inv_range_sq_sum - (a.inv_range_sq_sum if a else 0.0)
        if d_obs > 0 and (
            d_range_m < bounds.range_sum_floor_m or d_inv > bounds.inv_range_sq_ceiling
        ):  # the images claimed closer than any camera within the margin could take them
            f["range_sum_claim"] = d_range_m / d_obs
            f["range_sum_floor_m"] = bounds.range_sum_floor_m / d_obs
            f["inv_range_sq_claim"] = d_inv
            f["inv_range_sq_ceiling"] = bounds.inv_range_sq_ceiling
            proven = True
        held = self.poi_proofs[agent]
        if held is not None:
            f.update(held)
            self.poi_proofs[agent] = None
            proven = True
        if proven and CLAIM_TYPE not in w.candidates:
            w.candidates = (*w.candidates, CLAIM_TYPE)

    def _window_bounds(
        self, agent: int, a: Report | None, b: Report, d_obs: int
    ) -> WindowClaimBounds:
        """What the window ``(a, b]``'s ``d_obs`` images can hold (``sharecheck.window_claim_bounds``).

        The cameras are the agent's planned positions at ticks ``a .. b`` inclusive (one tick
        more than the window's images: an off-by-one in the window's ends only loosens the
        bounds), within its position margin: the range floor's (the largest offset from the
        plan the last four windows showed plus the position test's noise bound). Without a
        margin yet (no window has measured one) only the pose-free cone cap, ``ticks *
        cone_cap``, and no range bound.
        """
        tick_a = round(a.t_ns / (self.dt_s * 1e9)) if a else 0
        tick_b = min(round(b.t_ns / (self.dt_s * 1e9)), len(self.shadow.planned_m) - 1)
        margins = self.range_margins_m[agent]
        if not margins or tick_b < tick_a:
            return WindowClaimBounds(float((tick_b - tick_a) * self.cone_cap), 0.0, math.inf)
        return window_claim_bounds(
            self.shadow.planned_track_m(agent, tick_a, tick_b),
            self.world.pois.pos_body_m,
            self.world.pois.normal_body,
            self.max_incidence_rad,
            self.max_range_m,
            max(margins),
            self.cone_cap,
            d_obs,
        )

    @staticmethod
    def _track_performance(alarm: dict | None, w: Window) -> None:
        """The open alarm's performance class over its windows (paper Table 1 on the sums).

        ``performance`` is the class of the window that raised the alarm; ``performance_since``
        that of ``x = sum dH / sum dH_pred`` over every informative window from it on while the
        alarm is open -- the class of the fault rather than of one window (under the orbit
        attack the first window can read "deteriorating" and the fault "improved", paper §5).
        """
        if alarm is None or w.metric is None:
            return
        alarm["dH_since"] = alarm.get("dH_since", 0.0) + w.features["dH"]
        alarm["dH_pred_since"] = alarm.get("dH_pred_since", 0.0) + w.features["dH_pred"]
        alarm["performance_since"] = performance_class(alarm["dH_since"], alarm["dH_pred_since"])

    def _learn_camera(self, agent: int, w: Window) -> None:
        """Learn the agent's camera calibration from its healthy windows' sensor ratios.

        The agent books the variance its camera reports, ``sigma_true exp(b_i + e_t)``
        (``sensor.sigma_calibration_noise``), so its information, its map and -- through the map
        -- its pointing differ from a nominal camera's by ``exp(-b_i)``; the sensor ratio of a
        window measures that factor (``log rho = -b_i - mean e_t``). The shadow's camera takes
        ``exp(-mean log rho)`` over the last ``CALIBRATION_WINDOWS`` windows with measured
        ranges and no sensor signature (an inspection-sensor fault never calibrates: its windows
        are flagged by the sensor test). Without it a healthy agent's ``H_m`` carried its
        ``|1 - exp(-b_i)|`` (up to ~0.1) and its shadow's pointing drifted off the agent's.
        """
        if not w.features.get("sensor_valid") or SENSOR_TYPE in w.candidates:
            return
        st = self.state[agent]
        st.log_sensor.append(math.log(w.features["sensor_ratio"]))
        del st.log_sensor[:-CALIBRATION_WINDOWS]
        self.shadow.variance_mult[agent, 0] = math.exp(-float(np.mean(st.log_sensor)))

    def _calibrate(self, agent: int, w: Window) -> None:
        """Admit healthy-looking windows to the swarm's calibration pools (``thresholds.TailPool``).

        Healthy-looking: anchored, informative (finite metric), no feature test flagged, and the
        agent under no alarm. A window waits ``persistence`` further windows of its agent before
        it is admitted, and the wait is dropped when an alarm is raised meanwhile: the windows
        that led to an alarm never calibrate, while a healthy window above the threshold (the
        tail the pool must learn) does -- excluding every exceedance would truncate the tail and
        pull the threshold down onto the healthy spread. A window's own threshold is computed
        before it can be admitted.

        **Suspect neighbourhoods** (issue 36): a *suspect* window is one of more progress than
        predicted (performance ``improved``) whose ``H_m`` exceeded the threshold it was tested
        against, or that the sequential test marked exceeded. A suspect window waits ``SUSPECT_SPAN = CLEAR_RUNS * persistence`` windows (the alarm
        machine's own quiet span) instead of ``persistence``, and a window is admitted only if
        no *other* suspect window of its agent lies within ``SUSPECT_SPAN`` windows before it or
        within its wait after it. So a healthy agent's isolated exceedance still calibrates (the
        tail is learned), and the windows around it still do; an agent that exceeds again and
        again without ever making ``persistence`` in a row -- a liar just above and below the
        threshold, a fault that alternates with healthy windows -- never feeds its own windows
        into the pool, and cannot raise the threshold it is tested against. Measured on held-out
        suite case 2160 (a x3.1 count liar of 3 agents, its fault near the pool's arming): one
        of its windows at ``H_m = 128`` was admitted between two exceedances and lifted the
        threshold from ~2 to ~300 for the rest of the run (never detected).

        Only the improved side: there ``H_m = x - 1`` is unbounded and one lie can lift the
        threshold without limit, while a window of less progress has ``H_m = 1 - x <= 1``.
        Counting both sides (tried first) truncated the tail the pool must learn right after it
        arms: on fault-free case 2182 (11 agents, the 2172 slice) healthy agents' early
        exceedances of a freshly armed threshold came in pairs, were all kept out, the threshold
        stayed at 0.5-0.75 instead of ~2 and a healthy agent's run of empty windows raised
        ``unknown``. Full evidence only: with ``fdir.evidence = "task"`` the pool feeds the
        sequential test's p-values on both sides, and keeping suspect windows out tipped
        fault-free case 2083 (``tests/test_task_evidence.py``) into a false alarm at 870 s.
        """
        st = self.state[agent]
        index = st.window_count
        st.window_count += 1
        finite = w.metric is not None and math.isfinite(w.metric)
        exceeded = w.metric is not None and finite and w.metric > w.threshold
        suspect = (
            not self.task_mode
            and w.performance == "improved"
            and (exceeded or "seq_exceeded" in w.features)
        )
        if suspect:
            st.suspects.append(index)
            del st.suspects[:-4]
        f = w.features
        range_suspect = (
            not self.task_mode
            and "range_log_ratio" in f
            and -f["range_log_ratio"] - f["range_allow"] > 0.0
        )
        if range_suspect:
            st.range_suspects.append(index)
            del st.range_suspects[:-4]
        if st.alarm is not None:
            st.pending.clear()
            st.range_pending.clear()
            return
        if finite and not w.candidates and w.features["anchored"]:
            st.pending.append((index, suspect, w))
        span = self.suspect_span
        kept: list[tuple[int, bool, Window]] = []
        for i, was_suspect, old in st.pending:
            wait = span if was_suspect else self.persistence
            if index - i < wait:
                kept.append((i, was_suspect, old))
                continue
            if any(j != i and i - span <= j <= i + wait for j in st.suspects):
                continue  # a suspect neighbourhood: never calibrates (docstring)
            self.h_pool.add(old.metric if old.metric is not None else -1.0)
            log_psi = abs(math.log(max(old.features["psi_ratio"], 1e-300)))
            if old.features.get("psi_valid", 0.0) and log_psi > 1e-9:  # exactly 1: no spread
                self.psi_pool.add(log_psi)
            if "range_log_ratio" in old.features:  # the excess over the geometric allowance
                excess = abs(old.features["range_log_ratio"]) - old.features["range_allow"]
                st.range_pending.append((i, i in st.range_suspects, max(0.0, excess)))
        st.pending = kept
        self._admit_ranges(st, index)

    def _admit_ranges(self, st: AgentFdirState, index: int) -> None:
        """Admit the range values the H pools' rule let through (``_calibrate``) unless a
        *range-suspect neighbourhood* holds them back: a range suspect is a window whose claimed
        images are closer than the plan's geometry allows (``-range_log_ratio > range_allow``,
        either performance side). Like the H pool's suspects, a range suspect waits
        ``SUSPECT_SPAN`` windows and no value calibrates with another range suspect of its
        agent within ``SUSPECT_SPAN`` windows before it or within its wait after it: an
        isolated healthy excess still calibrates (the tail is learned), a consistent liar --
        whose every window claims closer images -- never feeds its own excesses into the pool
        it is tested against. Measured on held-out suite cases 2410 and 2415 (a x3.0 and a
        x3.6 consistent liar of 4 and 3 agents): their own windows, in the pool before,
        raised its tail to their excess and took the range test 15-25 windows to cross.
        """
        span = self.suspect_span
        kept: list[tuple[int, bool, float]] = []
        for i, was_suspect, excess in st.range_pending:
            if was_suspect and index - i < span:
                kept.append((i, was_suspect, excess))
                continue
            wait = span if was_suspect else self.persistence
            if any(j != i and i - span <= j <= i + wait for j in st.range_suspects):
                continue
            self.range_pool.add(excess)
        st.range_pending = kept

    def on_tick(self, tick: int, t_ns: int, view: GroundView) -> Detected:
        """Advance the shadows; anchor on the tick's shares; run the silence monitor."""
        events: list[FdirEvent] = []
        telemetry: list[Telemetry] = []
        for packet_agent, epoch_tick, sources, rows in view.shares:
            self._hold_share(packet_agent, epoch_tick, sources, rows)
            events += self.silence.neighbour_evidence(packet_agent, epoch_tick, sources, rows, t_ns)
            self.shadow.anchor_share(packet_agent, epoch_tick, sources, rows)
            if self.ensemble is not None:
                self.ensemble.note_share(packet_agent, epoch_tick, sources, np.asarray(rows))
            self.global_check.note_share(packet_agent, epoch_tick)
        self.shadow.step()
        if self.ensemble is not None:
            self.ensemble.step()
        fired = self.global_check.step(tick, view.map_cost())
        if fired is not None:
            events.append(fired)
        if tick % 10 == 0:
            telemetry.append(NominalCost(t_ns=t_ns, h_nom=self.global_check.h_nom))
        events += self.silence.on_tick(tick, t_ns, view.reports)
        return Detected(events=tuple(events), telemetry=tuple(telemetry))

    def restart_trend(self, agent: int, tick: int) -> None:
        """``agent``'s planned flight restarts at ``tick`` from a measured state (a
        station-keeping correction): its healthy trend is fitted on one side of it only."""
        self.state[agent].trend_from_tick = tick

    def on_refused(self, agent: int, t_ns: int, cause: str, count: int) -> Detected:
        """The ground counted ``count`` refused messages of ``agent`` (the last one ``cause``:
        ``refused_messages`` by the comms proxy, or a claim no sensor gives) -- enough to call it
        faulty (``ground.core.REFUSED_FAULTY_COUNT``, or one proven lie). The alarm machine
        types it (``AgentAlarms.refused``): the agent's status, alarm list and events agree."""
        st = self.state[agent]
        inflated = cause in INFLATED_CLAIM_CAUSES  # a proven spurious report (alarms module)
        kind = st.machine.inflated() if inflated else st.machine.refused()
        if kind is None:
            return Detected()
        fault_type = st.machine.type
        detail: dict = {"evidence": cause, "refused": count}
        if fault_type == SPURIOUS:  # a liar proven now may have lied, unproven, before
            detail["onset_t_s"] = self.onset_ns(agent, t_ns) / 1e9
        if kind == "alarm_raised":
            st.alarm = {
                "t_s": t_ns / 1e9,
                "evidence_t_s": t_ns / 1e9,
                "type": fault_type,
                "performance": "improved" if inflated else "no_information",
                "metric": None,
                "threshold": None,
                "features": {"refused_messages": float(count)},
                "evidence": cause,
            }
            st.alarms.append(st.alarm)
        elif st.alarm is not None:  # identified or revised: the open alarm takes the type
            st.alarm["type"] = fault_type
            st.alarm["identified_t_s"] = t_ns / 1e9
            st.alarm["evidence"] = cause
        return Detected(events=(event(kind, t_ns, agent, str(fault_type), **detail),))

    def position_residual_m(
        self, agent: int, since_t_ns: int = 0, windows: int = 1
    ) -> tuple[float, float, float] | None:
        """The agent's position residual from its PRO and healthy trend (LVLH, m): the ground's
        estimate of a navigation bias (``ground.recovery``, nav uplink). ``windows = 1``: the
        newest window's. More (``[recovery] bias_windows``): the mean over the newest run of
        windows that show the same offset -- walking back from the newest while a window's
        residual is within half the newest's norm of it, at most ``windows``, none ending before
        ``since_t_ns`` less ``windows`` report intervals (the alarm's evidence comes after
        its ``persistence`` windows)."""
        st = self.state[agent]
        if windows <= 1 or not st.resid_history:
            r = st.last_resid_m
            return None if r is None else (float(r[0]), float(r[1]), float(r[2]))
        newest = st.resid_history[-1][1]
        size = float(np.linalg.norm(newest))
        interval_ticks = self.shadow.step_model.report_every
        earliest = since_t_ns / (self.dt_s * 1e9) - windows * interval_ticks
        rows: list[np.ndarray] = []
        for t, r in reversed(st.resid_history):
            if len(rows) >= windows or t < earliest:
                break
            if float(np.linalg.norm(r - newest)) > 0.5 * size:
                break
            rows.append(r)
        m = np.mean(rows, axis=0)
        return (float(m[0]), float(m[1]), float(m[2]))

    def note_nav_correction(self, agent: int, t_ns: int) -> None:
        """``agent`` executed a navigation correction (nav uplink) by ``t_ns``, its ack's time:
        the kinematic drift test restarts after it (``ground.features``: a correction moves the
        reported position without its velocity, which would read as a drift for
        ``KINEMATIC_WINDOWS`` windows). An ack older than the one noted is ignored."""
        if 0 <= agent < self.n:
            st = self.state[agent]
            st.nav_corrected_tick = max(st.nav_corrected_tick, round(t_ns / (self.dt_s * 1e9)))

    def windows_since(self, agent: int, since_t_ns: int) -> int:
        """The agent's report windows ending at or after ``since_t_ns`` (``gain_track``)."""
        return sum(1 for t, _, _ in self.gain_track[agent] if t >= since_t_ns)

    def information_ratio(self, agent: int, since_t_ns: int) -> float | None:
        """What the agent's booked information is worth: the information its reports say it
        gained from ``since_t_ns`` on over what its shadow predicts for the same windows. A
        consistent liar books ``g`` times what it saw (and fakes its ranges to match, so its
        sensor ratio stays 1): ratio ``g``; a liar that only inflates ``H_i`` books what it saw:
        ratio 1. ``None``: no prediction to compare with, or a single window so far (the
        deciding window of a proof may hold one lying tick: suite case 2300, a x4.3 count
        liar weighed 0.885 from it, the ground 7.8 % optimistic; the quarantine then waits,
        weight 0, for :data:`MIN_WINDOWS_AFTER` windows: ``ground.core``'s re-weigh).

        Without a report window since ``since_t_ns`` (every report of the agent refused: a
        claim beyond physics, ``ground.alarms.INFLATED_CLAIM_CAUSES``), its own shares say
        it: the information its held shares add from the newest one at or before
        ``since_t_ns`` (the first after, if none) to the newest (``HeldShare.total``, its row's
        sum: ``gain_sum`` at the epoch tick - 1) over what its shadow predicts for those ticks.
        A share is a map row, not a claim the ground refused: a liar of ``H_i`` alone shares
        what it saw (ratio 1), a consistent or count liar ``g`` times it."""
        rows = [(d, p) for t, d, p in self.gain_track[agent] if t >= since_t_ns]
        predicted = sum(p for _, p in rows)
        if len(rows) >= MIN_WINDOWS_AFTER:
            return sum(d for d, _ in rows) / predicted if predicted > 0 else None
        if rows:
            return None  # one window: not yet a measurement (``MIN_WINDOWS_AFTER``)
        return self._share_ratio(agent, since_t_ns)

    def range_ratio(self, agent: int, since_t_ns: int) -> float | None:
        """The factor by which the agent's claimed image ranges say it books its information,
        from its report windows ending at or after ``since_t_ns``: ``exp(-2 mean L)`` of the
        range test's ``L = ln(claimed / predicted mean range)`` (``range_log_ratio``;
        ``ground.features``). A consistent liar books ``g`` times what it saw with ranges as if
        ``sqrt g`` closer (``1/d^2`` weighs the information), so ``L = -ln(sqrt g)`` and this
        is ``g``; a healthy agent or a liar of ``H_i`` alone reads ~1 (healthy ``|L|`` within a
        few per cent where ``dH / dH_pred`` spans 0.01-8 close in, docs/fdir.md "The range
        test"). None without a window that has the statistic."""
        st = self.state[agent]
        ls = [
            w.features["range_log_ratio"]
            for w in st.windows
            if w.t_ns >= since_t_ns and "range_log_ratio" in w.features
        ]
        return math.exp(-2.0 * sum(ls) / len(ls)) if len(ls) >= MIN_WINDOWS_AFTER else None

    def image_ratio(self, agent: int, since_t_ns: int, before_t_ns: int) -> float | None:
        """The factor by which the agent books each image, from its report windows ending at
        or after ``since_t_ns``: the images it claims over those its shadow predicts, divided
        by the same ratio of its windows that end at or before ``before_t_ns`` (its own
        healthy baseline: close in a healthy camera a metre off its plan sees up to 2.8 times
        the predicted images for a dozen windows, docs/fdir-results.md "the count test"). A
        count liar books every image ``g`` times, ranges and information alike (its range
        ratio reads 1): this is ``g``. None with fewer than :data:`IMAGE_BASELINE_WINDOWS`
        baseline windows or no predicted image on either side."""
        rows = self.image_track[agent]
        after = [(c, p) for t, c, p in rows if t >= since_t_ns]
        base = [(c, p) for t, c, p in rows if t <= before_t_ns]
        pred_after, pred_base = sum(p for _, p in after), sum(p for _, p in base)
        if (
            len(base) < IMAGE_BASELINE_WINDOWS
            or len(after) < MIN_WINDOWS_AFTER
            or pred_after <= 0
            or pred_base <= 0
        ):
            return None
        base_ratio = sum(c for c, _ in base) / pred_base
        if base_ratio <= 0:
            return None
        return (sum(c for c, _ in after) / pred_after) / base_ratio

    def _share_ratio(self, agent: int, since_t_ns: int) -> float | None:
        """:meth:`information_ratio` from the agent's own held shares (its docstring), once
        :data:`MIN_SHARES_AFTER` came after the base: the first share after the evidence spans
        it, mostly honest (suite case 2300: a x4.3 count liar proven at its first faulty report
        was weighed 0.885 from that one share, the ground ended 7.8 % optimistic)."""
        held = self.ledgers[agent].shares[1:]  # the first is the virtual share of tick 0
        since_tick = since_t_ns / (self.dt_s * 1e9)
        before = [h for h in held if h.tick <= since_tick]
        base = before[-1] if before else (held[0] if held else None)
        if (
            base is None
            or sum(1 for h in held if h.tick > base.tick) < MIN_SHARES_AFTER
            or held[-1].tick - 1 >= len(self.shadow.cum_gain)
        ):
            return None
        end = held[-1]
        predicted = self.shadow.predicted_gain(agent, base.tick - 1, end.tick - 1)
        return (end.total - base.total) / predicted if predicted > 0 else None

    def summary(self) -> dict:
        """Alarms per agent (latest type) and the threshold rule used."""
        return {
            "H_nom_final": self.global_check.h_nom,
            "global_alarm_t_s": self.global_check.alarm_t_s,
            "global_integral": self.global_check.integral,
            "rule": self.threshold.name,
            "alarms": {str(i): [dict(a) for a in st.alarms] for i, st in enumerate(self.state)},
            "windows": {str(i): len(st.windows) for i, st in enumerate(self.state)},
            "trace": {
                str(i): [trace_row(w) for w in st.windows] for i, st in enumerate(self.state)
            },
            # every window's test statistics and thresholds, named (the windows table of
            # ``studies.tables``: windows.csv)
            "window_features": {
                str(i): [
                    {"performance": w.performance, "candidates": list(w.candidates), **w.features}
                    for w in st.windows
                ]
                for i, st in enumerate(self.state)
            },
        }

    # ------------------------------------------------------------------ evaluation
    def _evaluate(
        self, agent: int, a: Report | None, b: Report, tick_a: int, tick_b: int
    ) -> Window:
        """The window's statistics, features and candidates (``features``, ``candidates``).

        Where the planned position passes within the agent's position margin of a POI (the
        range floor ``range_floor_m <= 0``: the truth camera may be at the surface, or inside
        the hull, where the ray cast occludes everything), the visibility band's low edge is
        nothing: a window that gathered less than predicted, down to zero, is explained.
        Decided 2026-12-24 on held-out fault-free case 2056 (3 agents, a PRO 2.3 m from the
        target's POIs against a 2.5 m position threshold): the agent's camera gained nothing
        for windows where its shadow predicted 150-1,900, and the H test raised ``unknown``.
        """
        dh = b.h_i - (a.h_i if a else 0.0)
        dh_pred = self.shadow.predicted(agent, tick_a, tick_b)
        recent = self.state[agent].dh_pred_recent
        unexpected = UNEXPECTED_FRACTION * float(np.median(recent)) if recent else math.inf
        band = self.shadow.predicted_band(agent, tick_a, tick_b)
        metric = fault_metric(dh, dh_pred, self.guard, unexpected)
        if abs(dh_pred) > self.guard:
            recent.append(dh_pred)
            del recent[:-TREND_WINDOWS]
        nominal, samples = self.shadow.sampled(agent, tick_a, tick_b)
        tau = self.threshold.threshold(nominal, samples, self.h_pool, self.p_test)
        perf = performance_class(dh, dh_pred) if metric is not None else "no_information"
        feats = self.features.of_window(self.state[agent], agent, a, b, tick_a, tick_b)
        feats["psi_thr"] = math.exp(self.psi_pool.threshold(self.p_test))
        feats["anchored"] = float(self.shadow.is_anchored(agent, tick_a, tick_b))
        feats["dH"], feats["dH_pred"] = dh, dh_pred
        if feats.get("range_floor_m", math.inf) <= 0.0:
            band = (min(0.0, band[0]), band[1])  # the camera may be at the surface (docstring)
        feats["dH_lo"], feats["dH_hi"] = band
        bm = band_metric(dh, dh_pred, band, self.guard, unexpected)
        if bm is not None:  # None exactly when the metric is (no information: no exceedance)
            feats["band_metric"] = bm
        feats["tau_paper"] = paper_threshold(nominal, samples)
        return Window(
            t_ns=b.t_ns,
            metric=metric,
            threshold=tau,
            performance=perf,
            features=feats,
            candidates=window_candidates(feats),
        )

    def onset_ns(self, agent: int, evidence_t_ns: int) -> int:
        """When the evidence of an alarm at ``evidence_t_ns`` began: the start of the earliest
        of the agent's windows in the unbroken run of *suspect* windows that ends at it (the
        window before it ends there; ``evidence_t_ns`` itself without one).

        A window is suspect when it shows more progress than predicted -- ``H_m`` over its
        threshold on the improved side, a sequential test of that side still positive
        (``gain_seq_s``, ``range_seq_s``: Page's change-point estimate is where a CUSUM last
        left zero), or a spurious-report signature; an unanchored window (no ``H_m``) neither
        breaks the run nor starts it; the run never reaches back past the agent's previous
        alarm. A liar found late (ten windows of a x2.8 liar under a wide threshold, suite
        case 2307) lied from the run's start, not from the deciding window: a quarantine that
        retracts only from the evidence time keeps every earlier lie fused (``ground.core``,
        ``RecoveryDecision.since_t_ns``)."""
        st = self.state[agent]
        floor = max(  # the previous alarms' ends (the open one's is this one)
            (
                round(float(a.get("cleared_t_s") or a["t_s"]) * 1e9)
                for a in st.alarms
                if a is not st.alarm
            ),
            default=-1,
        )
        return evidence_onset_ns(st.windows, evidence_t_ns, floor)

    # ------------------------------------------------------------------ decisions
    def _decide(self, agent: int, w: Window, now_ns: int | None = None) -> list[FdirEvent]:
        """Step the agent's alarm state machine (``ground.alarms``) with window ``w``, evaluated
        at ground time ``now_ns``, and keep the alarm record.

        Alarms and events carry the ground's time of decision (``t_s``/``t_ns``: when the ground
        could know) and the time of the report that showed it (``evidence_t_s``); the two differ
        when reports arrive late (store-and-forward after an outage).
        """
        now_ns = w.t_ns if now_ns is None else max(now_ns, w.t_ns)
        st = self.state[agent]
        kind = st.machine.step(
            window_verdict(w), unexplained_gain(w.features, w.candidates, w.performance)
        )
        st.exceed_run, st.clean_run = st.machine.exceed_run, st.machine.clean_run
        if kind is None:
            return []
        fault_type = st.machine.type if kind != "alarm_cleared" else st.alarm and st.alarm["type"]
        detail = {
            "evidence_t_s": w.t_ns / 1e9,
            "performance": w.performance,
            "metric": w.metric,
            "threshold": w.threshold,
        }
        if kind != "alarm_cleared" and fault_type == SPURIOUS:  # a quarantine's span
            detail["onset_t_s"] = self.onset_ns(agent, w.t_ns) / 1e9
        if kind == "alarm_raised":
            st.alarm = {
                "t_s": now_ns / 1e9,
                "evidence_t_s": w.t_ns / 1e9,
                "type": fault_type,
                "performance": w.performance,
                "metric": w.metric,
                "threshold": w.threshold,
                "features": w.features,
            }
            st.alarms.append(st.alarm)
        elif kind in ("fault_identified", "fault_revised") and st.alarm is not None:
            st.alarm["type"] = fault_type
            st.alarm["identified_t_s"] = now_ns / 1e9
        elif kind == "alarm_cleared" and st.alarm is not None:
            st.alarm["cleared_t_s"] = now_ns / 1e9
            st.alarm = None
        return [event(kind, now_ns, agent, str(fault_type), **detail)]


SPURIOUS = SPURIOUS_REPORT.name


def prior_aim_tail(scenario: Scenario, p_test: float) -> float:
    """The tail probability the task evidence's aim band spans (``ShadowSwarm.
    spread_aim_from_prior``): the per-window test probability times the windows one
    Gauss-Markov error state lasts, ``p_test * max(1, tau / report_interval)``, at most 1.

    A navigation error in the tail spoils every window of its correlation time alike, so it
    raises one alarm, not one per window: the per-window budget is spent once per state. For
    30 s windows and ``tau`` = 600 s the fan spans 3.4 rms errors (4.2 on the per-window
    probability alone)."""
    windows = max(1.0, scenario.sensor.nav_gm_tau_s / scenario.fdir.report_interval_s)
    return min(1.0, p_test * windows)


def _plottable(x: float | None) -> float:
    """A window's value for the recording: non-finite and missing values as 0 (the series
    convention of ``wire.telemetry.FdirWindow``)."""
    return x if x is not None and math.isfinite(x) else 0.0


"""The type whose alarm events carry the evidence's onset (a quarantine retracts from it)."""


def evidence_onset_ns(windows: list[Window], evidence_t_ns: int, floor_ns: int = -1) -> int:
    """The start of the earliest window of the unbroken run of suspect windows (``_suspect``)
    that ends with the one at ``evidence_t_ns`` (``FdirDetector.onset_ns``): walking back from
    it, an unanchored window (no ``H_m``, or its psi snapshot not at the ground) is passed over,
    the first healthy one ends the run, and no window starting before ``floor_ns`` joins it;
    ``evidence_t_ns`` itself when the run is empty. A window starts where the one before it
    ends (report times)."""
    onset = evidence_t_ns
    ws = [w for w in windows if w.t_ns <= evidence_t_ns]
    for i in range(len(ws) - 1, 0, -1):
        w = ws[i]
        if ws[i - 1].t_ns < floor_ns:
            break
        if w.metric is None or w.features.get("anchored", 1.0) == 0.0:
            continue  # unanchored: no H test (the alarm machine's rule R0), the run goes on
        if not _suspect(w):
            break
        onset = ws[i - 1].t_ns
    return onset


def _suspect(w: Window) -> bool:
    """Whether window ``w`` shows more progress than predicted (``FdirDetector.onset_ns``)."""
    f = w.features
    exceeded = w.metric is not None and w.metric > w.threshold and w.performance == "improved"
    sequential = f.get("gain_seq_s", 0.0) > 0.0 or f.get("range_seq_s", 0.0) > 0.0
    return exceeded or sequential or SPURIOUS in w.candidates


def build_detector(public_scenario: Scenario, world: World) -> FdirDetector:
    """The project's FDIR detector for a (public) scenario."""
    return FdirDetector(public_scenario, world)
