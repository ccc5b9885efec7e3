"""The ground's station keeping against the J2 drift, flown over the command channel (issue 33,
part 3; docs/planning.md, "Station keeping").

With ``[planning] station_keeping_s > 0`` the ground checks, every that many seconds, each agent
that is flying its PRO undisturbed (no alarm, not left out of the plan, not quarantined, not
silent, no impulse of its plan pending or recent, no command of this kind unacked): it fits the
agent's deviation from its plan to its reports since its last impulse, under the reports'
navigation error and only where significant (``planning.navfit.significant_deviation``)
and asks the pure decision (``station_keeping_correction``) whether the HCW coast of that state
leaves the tolerance around the PRO before a correction made at the next check could arrive.
If so, the minimum-fuel transfer back onto the same PRO (phase-matched), starting at
``F = now + [recovery] replan_lead_s``, is sent as a ``replan`` command
(``wire.recovery_commands.Replan``: same PRO, the plan's next version) over the command channel
(re-sent until acked; the version makes it idempotent).

As for re-plans, the ground's flight (the shadow, the nominal predictor, the feature tests)
takes a correction only when the agent's ack says it executed it
(:meth:`StationKeeper.on_ack`): from ``F`` the agent's planned flight restarts from the fitted
state (``inspection.flight.AgentFlight.restarted``) through the correction's impulses, and the
detector fits the healthy trend of its deviation on that side of ``F`` only
(``Detector.restart_trend``). A refused correction is dropped; the next check decides again.

Pure: the planning and inspection models, the command arguments and the run-event base.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.ground.replan import ReplanManager
from swarm_fdir.inspection.flight import Flight
from swarm_fdir.inspection.orbits import Pro, orbital_period_s
from swarm_fdir.inspection.world import World
from swarm_fdir.planning.avoidance import detour
from swarm_fdir.planning.navfit import NavNoise, significant_plan_deviation
from swarm_fdir.planning.replan import coast_positions_lvlh_m
from swarm_fdir.planning.station_keeping import (
    Correction,
    StationKeepingOptions,
    path_times_s,
    station_keeping_correction,
)
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.views import safe_set
from swarm_fdir.wire.commands import CommandArgs
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.recovery_commands import Replan as ReplanArgs
from swarm_fdir.wire.schema import Report

Send = Callable[[int, CommandArgs], int]
"""Queue a command for an agent; returns its command id (``GroundCore.send_command``)."""
Obstacles = Callable[[list[int], np.ndarray], np.ndarray | None]
"""``(agents, run times (T,)) -> (K, T, 3)`` where those agents are (None: no agent)."""

MIN_REPORTS = 3
"""Reports since the agent's last impulse a state fit needs."""


class StationKeepingIssued(RunEvent, kind="station_keeping"):
    """The ground commanded ``agent`` a correction back onto its PRO (command ``command_id``,
    plan ``version``) from tick ``from_tick``: the predicted deviation ``deviation_m`` left the
    tolerance ``tolerance_m``; ``delta_v_mps`` (the two-impulse closed form:
    ``two_impulse_mps``) in impulses at ``burn_ticks``; ``fit_reports`` reports fitted."""

    agent: int
    command_id: int
    version: int
    from_tick: int
    deviation_m: float
    tolerance_m: float
    delta_v_mps: float
    two_impulse_mps: float
    burn_ticks: tuple[int, ...]
    fit_reports: int


class StationKeepingAdopted(RunEvent, kind="station_keeping_adopted"):
    """``agent`` executed correction ``version`` (command ``command_id``): the ground's flight
    restarts at ``from_tick`` from the state the correction was planned from."""

    agent: int
    command_id: int
    version: int
    from_tick: int
    delta_v_mps: float


class StationKeepingRefused(RunEvent, kind="station_keeping_refused"):
    """``agent`` refused correction ``command_id`` (late, or made on an older plan): dropped,
    the next check decides again."""

    agent: int
    command_id: int


class CollisionAvoidanceIssued(RunEvent, kind="collision_avoidance"):
    """The ground commanded healthy ``agent`` a detour around ``threat`` (an agent whose orbit
    actuator is identified as faulty; ``planning.avoidance``): the agent's coast came within
    ``trigger_m`` of the threat's predicted coast (closest ``miss_before_m`` at
    ``t_closest_s``); the detour (command ``command_id``, plan ``version``, from tick
    ``from_tick``, ``delta_v_mps`` in impulses at ``burn_ticks``) keeps ``miss_after_m`` and
    comes back onto the agent's PRO; ``drift_m``: the 1-sigma drift its execution error can
    cause before the check after it (less than what it buys)."""

    agent: int
    threat: int
    command_id: int
    version: int
    from_tick: int
    miss_before_m: float
    t_closest_s: float
    miss_after_m: float
    trigger_m: float
    clear_m: float
    delta_v_mps: float
    drift_m: float
    burn_ticks: tuple[int, ...]


class CollisionAvoidanceAdopted(RunEvent, kind="collision_avoidance_adopted"):
    """``agent`` executed detour ``version`` (command ``command_id``): the ground's flight
    restarts at ``from_tick`` along it, as for a station-keeping correction."""

    agent: int
    command_id: int
    version: int
    from_tick: int
    delta_v_mps: float


class CollisionAvoidanceDeclined(RunEvent, kind="collision_avoidance_declined"):
    """Healthy ``agent``'s coast comes within ``trigger_m`` of ``threat``'s (closest
    ``miss_before_m`` at ``t_closest_s``), but no detour was flown: the minimum-fuel one
    (``delta_v_mps``) would buy ``gain_m`` of closest approach for a 1-sigma drift of its own
    execution error of ``drift_m`` (``planning.avoidance``: flown only if the gain is the
    larger). Recorded once per pair until a detour is flown."""

    agent: int
    threat: int
    miss_before_m: float
    t_closest_s: float
    trigger_m: float
    delta_v_mps: float
    gain_m: float
    drift_m: float


AVOIDANCE = "avoidance"
STATION_KEEPING = "station_keeping"


@dataclass
class _Pending:
    agent: int
    args: ReplanArgs
    start_lvlh: tuple[float, ...]
    delta_v_mps: float
    purpose: str = STATION_KEEPING


@dataclass
class StationKeeper:
    """The checks, the corrections sent and the ones adopted (module doc).

    Attributes:
        flight: the ground's flight (mutated on adoption: every holder of it follows).
        pros: each agent's PRO in force (run time; the re-planner's list when there is one).
        versions: each agent's plan version in force (shared with the re-planner).
        next_version: each agent's next plan version (shared with the re-planner).
        options: tolerance, look-ahead, time of flight, safe set.
        every_ticks: the check's cadence.
        lead_ticks: ``F - now`` of a correction.
        dt_s: the tick [s].
        report_interval_ticks: reports come this often (an agent silent for 3 is skipped).
        pos_sigma_m, vel_sigma_mps: the reports' navigation noise (the fit's weights).
        gm_sigma_m, gm_tau_s: their Gauss-Markov position error (``[sensor] nav_gm_*``; 0:
            none), which the fit takes as correlated (``planning.navfit``).
        obstacles: where the other agents are (the correction keeps clear of them).
        margin_m: the plan's safe-set margin (``[planning] margin_m``): a collision-avoidance
            detour keeps ``d_min + margin_m`` from the threat (:meth:`avoid`).

    ``every_ticks = 0``: no periodic check (station keeping off); the keeper then only flies
    the collision-avoidance detours of :meth:`avoid` (``[recovery]``, a flown plan).
    """

    flight: Flight
    pros: list[Pro]
    versions: list[int]
    next_version: list[int]
    options: StationKeepingOptions
    every_ticks: int
    lead_ticks: int
    dt_s: float
    report_interval_ticks: int
    pos_sigma_m: float
    vel_sigma_mps: float
    obstacles: Obstacles
    gm_sigma_m: float = 0.0
    gm_tau_s: float = 600.0
    margin_m: float = 0.0
    execution_sigma: float = 0.0
    pending: dict[int, _Pending] = field(default_factory=dict)
    checks: int = 0
    delta_v_adopted_mps: list[float] = field(default_factory=list)
    corrections: list[int] = field(default_factory=list)
    adopted: list[int] = field(default_factory=list)
    refused: int = 0
    detours: list[int] = field(default_factory=list)
    detours_adopted: list[int] = field(default_factory=list)
    detour_delta_v_mps: list[float] = field(default_factory=list)
    trimming: dict[int, int] = field(default_factory=dict)  # agent -> its post-detour check tick
    trims: list[int] = field(default_factory=list)
    declined: set[tuple[int, int]] = field(default_factory=set)  # (agent, threat) recorded
    declines: int = 0

    def __post_init__(self) -> None:
        n = len(self.pros)
        self.delta_v_adopted_mps = [0.0] * n
        self.corrections = [0] * n
        self.adopted = [0] * n
        self.detours = [0] * n
        self.detours_adopted = [0] * n
        self.detour_delta_v_mps = [0.0] * n
        self.trims = [0] * n

    def due(self, tick: int) -> bool:
        """Whether ``tick`` is a check tick (never with ``every_ticks = 0``)."""
        return self.every_ticks > 0 and tick > 0 and tick % self.every_ticks == 0

    @property
    def settle_s(self) -> float:
        """From a detour's start until the check after it can correct its error: the detour's
        time of flight, :data:`MIN_REPORTS` report intervals and the correction's lead
        (``planning.avoidance.execution_drift_m``)."""
        ticks = MIN_REPORTS * self.report_interval_ticks + 1 + self.lead_ticks
        return self.options.tof_s + ticks * self.dt_s

    def busy(self, agent: int) -> bool:
        """Whether a correction or detour of ``agent``'s is sent and not yet acked."""
        return any(p.agent == agent for p in self.pending.values())

    def detouring(self, agent: int) -> bool:
        """Whether a detour of ``agent``'s is sent and not yet acked."""
        return any(p.agent == agent and p.purpose == AVOIDANCE for p in self.pending.values())

    def on_check(
        self,
        tick: int,
        t_ns: int,
        reports: list[dict[int, Report]],
        skip: set[int],
        send: Send,
    ) -> list[RunEvent]:
        """Check every agent not in ``skip`` (module doc); returns the corrections sent."""
        out: list[RunEvent] = []
        busy = {p.agent for p in self.pending.values()}
        for agent in range(len(self.pros)):
            if agent in skip or agent in busy:
                continue
            out += self._check(agent, tick, t_ns, reports[agent], send) or []
        return out

    def on_trim(
        self,
        tick: int,
        t_ns: int,
        reports: list[dict[int, Report]],
        skip: set[int],
        send: Send,
    ) -> list[RunEvent]:
        """The check after a detour (``trimming``): a detour's impulses are flown with the
        execution error (``[planning] dv_magnitude_sigma``, ``dv_direction_sigma_deg``), so the
        agent comes back near its PRO, not on it -- an error of ``1 %`` of a few cm/s drifts
        metres per orbit, which station keeping (off by default) would not catch. Once
        :data:`MIN_REPORTS` reports came after the detour's last impulse, the station-keeping
        check runs on the agent (its tolerance and look-ahead) and sends the correction if
        the predicted deviation leaves the tolerance; then the agent is done (a check that
        cannot decide is retried a report interval later)."""
        out: list[RunEvent] = []
        window_s = 3 * self.report_interval_ticks * self.dt_s
        for agent, due in sorted(self.trimming.items()):
            if due > tick or agent in skip or self.busy(agent):
                continue
            done = self._check(agent, tick, t_ns, reports[agent], send, window_s)
            if done is None:
                self.trimming[agent] = tick + self.report_interval_ticks
                continue
            del self.trimming[agent]
            self.trims[agent] += len(done)
            out += done
        return out

    def on_ack(self, command_id: int, refused: bool, t_ns: int) -> list[RunEvent]:
        """A correction's ack: adopt it (the agent executed it) or drop it."""
        p = self.pending.pop(command_id, None)
        if p is None:
            return []
        a = p.agent
        if refused:
            self.refused += 1
            return [StationKeepingRefused(t_ns=t_ns, agent=a, command_id=command_id)]
        args = p.args
        self.flight.adopt(
            a,
            self.flight.agents[a].restarted(
                args.from_tick * self.dt_s,
                p.start_lvlh,
                tuple(t * self.dt_s for t in args.burn_ticks),
                args.dv_lvlh_mps,
            ),
        )
        self.versions[a] = args.version
        if p.purpose == AVOIDANCE:
            last = max(args.burn_ticks, default=args.from_tick)
            self.trimming[a] = last + MIN_REPORTS * self.report_interval_ticks + 1
            self.detours_adopted[a] += 1
            self.detour_delta_v_mps[a] += p.delta_v_mps
            return [
                CollisionAvoidanceAdopted(
                    t_ns=t_ns,
                    agent=a,
                    command_id=command_id,
                    version=args.version,
                    from_tick=args.from_tick,
                    delta_v_mps=p.delta_v_mps,
                )
            ]
        self.adopted[a] += 1
        self.delta_v_adopted_mps[a] += p.delta_v_mps
        return [
            StationKeepingAdopted(
                t_ns=t_ns,
                agent=a,
                command_id=command_id,
                version=args.version,
                from_tick=args.from_tick,
                delta_v_mps=p.delta_v_mps,
            )
        ]

    def summary(self) -> dict:
        """The station keeping for the summary's ``mission`` block (docs/planning.md)."""
        return {
            "checks": self.checks,
            "corrections": list(self.corrections),
            "adopted": list(self.adopted),
            "refused": self.refused,
            "pending": len(self.pending),
            "tolerance_m": self.options.tolerance_m,
            "delta_v_mps": list(self.delta_v_adopted_mps),
            "delta_v_total_mps": float(sum(self.delta_v_adopted_mps)),
        }

    def avoidance_summary(self) -> dict:
        """The collision-avoidance detours for the summary's ``recovery`` block."""
        return {
            "detours": list(self.detours),
            "adopted": list(self.detours_adopted),
            "trims": list(self.trims),
            "declined": self.declines,
            "delta_v_mps": list(self.detour_delta_v_mps),
            "delta_v_total_mps": float(sum(self.detour_delta_v_mps)),
        }

    def avoid(
        self,
        agent: int,
        threat: int,
        threat_path: Callable[[np.ndarray], np.ndarray],
        tick: int,
        t_ns: int,
        reports: dict[int, Report],
        send: Send,
    ) -> list[RunEvent]:
        """A detour of healthy ``agent`` around ``threat``'s predicted path
        (``planning.avoidance.detour``), sent as a ``replan`` of the same PRO when its coast
        comes within ``d_min + tolerance`` of the threat on ``[F, F + tof]``; the detour keeps
        ``d_min + margin_m``. The agent's state: fitted to its reports since its last impulse
        as for station keeping, its planned state where too few (or none) came. Nothing while
        a correction of its own is unacked or an impulse of its plan is due in the interval
        (the plan's transfer is the detour's start: re-decided after it)."""
        if self.busy(agent):
            return []
        from_tick = tick + self.lead_ticks
        from_s = from_tick * self.dt_s
        path = path_times_s(from_s, self.options)
        af = self.flight.agents[agent]
        if any(tick * self.dt_s - self.dt_s < t <= path[-1] for t in af.burn_times_s):
            return []
        window_s = max(self.every_ticks, 3 * self.report_interval_ticks) * self.dt_s
        fitted = self._fitted(agent, tick, reports, window_s)
        if fitted is None:
            state, t_state = self.flight.state_lvlh(agent, from_s), from_s
        else:
            state, t_state, _ = fitted
        others = [i for i in range(len(self.pros)) if i not in (agent, threat)]
        safe = self.options.safe
        tol = self.options.tolerance_m
        trigger = safe.min_separation_m + tol
        clear = safe.min_separation_m + max(self.margin_m, tol)
        d = detour(
            state,
            t_state,
            self.pros[agent],
            self.flight.n_rad_s,
            from_s=from_s,
            options=self.options,
            threat_lvlh_m=threat_path(path),
            others_lvlh_m=self.obstacles(others, path),
            trigger_m=trigger,
            clear_m=clear,
            execution_sigma=self.execution_sigma,
            settle_s=self.settle_s,
        )
        corr = d.correction
        ticks, dvs = _burns(corr, self.dt_s) if corr is not None else ((), ())
        if corr is None or not ticks:
            if d.miss_before_m >= trigger or (agent, threat) in self.declined:
                return []  # no conflict, or one already recorded as not avoidable
            self.declined.add((agent, threat))
            self.declines += 1
            return [
                CollisionAvoidanceDeclined(
                    t_ns=t_ns,
                    agent=agent,
                    threat=threat,
                    miss_before_m=d.miss_before_m,
                    t_closest_s=d.t_closest_s,
                    trigger_m=trigger,
                    delta_v_mps=d.delta_v_mps,
                    gain_m=d.gain_m,
                    drift_m=d.drift_m,
                )
            ]
        self.declined.discard((agent, threat))
        cid, version = self._send(agent, from_tick, corr, ticks, dvs, send, AVOIDANCE)
        self.detours[agent] += 1
        return [
            CollisionAvoidanceIssued(
                t_ns=t_ns,
                agent=agent,
                threat=threat,
                command_id=cid,
                version=version,
                from_tick=from_tick,
                miss_before_m=d.miss_before_m,
                t_closest_s=d.t_closest_s,
                miss_after_m=d.miss_after_m,
                trigger_m=trigger,
                clear_m=clear,
                delta_v_mps=corr.delta_v_mps,
                drift_m=d.drift_m,
                burn_ticks=ticks,
            )
        ]

    # ------------------------------------------------------------------ internals
    def _send(
        self,
        agent: int,
        from_tick: int,
        corr: Correction,
        ticks: tuple[int, ...],
        dvs: tuple[tuple[float, float, float], ...],
        send: Send,
        purpose: str,
    ) -> tuple[int, int]:
        """Send ``corr`` as a ``replan`` of the agent's PRO in force (its next plan version) and
        hold it until acked (:meth:`on_ack`); returns ``(command id, version)``."""
        pro = self.pros[agent]
        version = self.next_version[agent]
        self.next_version[agent] += 1
        args = ReplanArgs(
            from_tick=from_tick,
            base=self.versions[agent],
            version=version,
            pro=(pro.rho_x_m, pro.rho_y_m, pro.rho_z_m, pro.alpha_rad, pro.beta_rad),
            burn_ticks=ticks,
            dv_lvlh_mps=dvs,
        )
        cid = send(agent, args)
        self.pending[cid] = _Pending(
            agent=agent,
            args=args,
            start_lvlh=tuple(float(v) for v in corr.start_lvlh),
            delta_v_mps=corr.delta_v_mps,
            purpose=purpose,
        )
        return cid, version

    def _fitted(
        self, agent: int, tick: int, reports: dict[int, Report], window_s: float
    ) -> tuple[np.ndarray, float, int] | None:
        """``(state (6,), t_fit_s, reports fitted)``: the agent's HCW state fitted to its
        reports since its last impulse and within the last ``window_s`` (at the newest's
        time), or None when fewer than :data:`MIN_REPORTS` came or the newest is more than
        three report intervals old (silent)."""
        af = self.flight.agents[agent]
        now_s = tick * self.dt_s
        burns = [t for t in af.burn_times_s if t >= af.start_t_s]
        last_burn_s = max(burns, default=af.start_t_s if af.before is not None else -1.0)
        fit = [
            r
            for r in reports.values()
            if r.t_ns / 1e9 > last_burn_s and r.t_ns / 1e9 > now_s - window_s
        ]
        newest_s = max((r.t_ns / 1e9 for r in fit), default=-1.0)
        if len(fit) < MIN_REPORTS or newest_s < now_s - 3 * self.report_interval_ticks * self.dt_s:
            return None
        noise = NavNoise(
            white_m=self.pos_sigma_m,
            vel_white_mps=self.vel_sigma_mps,
            gm_sigma_m=self.gm_sigma_m,
            gm_tau_s=self.gm_tau_s,
        )
        states = [(np.array([*r.nav_pos_lvlh_m, *r.nav_vel_lvlh_mps]), r.t_ns / 1e9) for r in fit]
        deviation = significant_plan_deviation(self.flight, agent, states, newest_s, noise)
        return self.flight.state_lvlh(agent, newest_s) + deviation, newest_s, len(fit)

    def _check(
        self,
        agent: int,
        tick: int,
        t_ns: int,
        reports: dict[int, Report],
        send: Send,
        window_s: float | None = None,
    ) -> list[RunEvent] | None:
        """One agent's check (module doc): the correction sent, ``[]`` if none is needed,
        None if it cannot be decided now (an impulse due, too few reports: ``_fitted`` over
        ``window_s``, default the check interval)."""
        af = self.flight.agents[agent]
        now_s = tick * self.dt_s
        if any(t > now_s - self.dt_s for t in af.burn_times_s):
            return None  # an impulse of its plan is still to come (or has just been fired)
        window = self.every_ticks * self.dt_s if window_s is None else window_s
        fitted = self._fitted(agent, tick, reports, window)
        if fitted is None:
            return None  # too few reports since its last impulse, or silent
        self.checks += 1
        state, t_fit, n_fit = fitted
        from_tick = tick + self.lead_ticks
        from_s = from_tick * self.dt_s
        path = path_times_s(from_s, self.options)
        others = [i for i in range(len(self.pros)) if i != agent]
        corr = station_keeping_correction(
            state,
            t_fit,
            self.pros[agent],
            self.flight.n_rad_s,
            from_s=from_s,
            options=self.options,
            obstacles_lvlh_m=self.obstacles(others, path),
            obstacle_times_s=path,
        )
        if corr is None:
            return []
        ticks, dvs = _burns(corr, self.dt_s)
        if not ticks:
            return []
        cid, version = self._send(agent, from_tick, corr, ticks, dvs, send, STATION_KEEPING)
        self.corrections[agent] += 1
        return [
            StationKeepingIssued(
                t_ns=t_ns,
                agent=agent,
                command_id=cid,
                version=version,
                from_tick=from_tick,
                deviation_m=corr.deviation_m,
                tolerance_m=self.options.tolerance_m,
                delta_v_mps=corr.delta_v_mps,
                two_impulse_mps=corr.two_impulse_mps,
                burn_ticks=ticks,
                fit_reports=n_fit,
            )
        ]


def build_keeper(
    scenario: Scenario, world: World, replanner: ReplanManager | None
) -> StationKeeper:
    """The station keeping of ``[planning]`` bound to the ground's flight (and to the
    re-planner's PROs and plan versions, when there is one: one version sequence per agent).

    Look-ahead: the cadence, the lead and the time of flight (a correction decided at the next
    check arrives that late). The transfer keeps the truth's safe-set bounds (it flies inside
    the plan's margin); the fit's weights are the navigation noise (``sensor.nav_noise_m``,
    times ``n`` for the velocity: the sim's model)."""
    flight = world.flight
    assert flight is not None  # ``GroundCore`` checks it
    p = scenario.planning
    dt = scenario.time.dt_s
    every = round(p.station_keeping_s / dt)
    lead = max(1, round(scenario.recovery.replan_lead_s / dt))
    tof = p.station_keeping_orbits * orbital_period_s(world.n_rad_s)
    options = StationKeepingOptions(
        tolerance_m=p.tolerance_m,
        lookahead_s=(every + lead) * dt + tof,
        tof_s=tof,
        n_impulses=p.station_keeping_impulses,
        safe=safe_set(scenario, world),
    )
    n = scenario.agents.count
    if replanner is not None:
        pros, versions, next_version = replanner.pros, replanner.versions, replanner.next_version
        coast = replanner.coast
    else:
        pros, versions, next_version, coast = list(world.pros), [0] * n, [1] * n, {}

    def obstacles(agents: list[int], t_s: np.ndarray) -> np.ndarray | None:
        rows = []
        for i in agents:
            if i in coast:  # a passivated agent coasts from its newest reported state
                state, t_state = coast[i]
                rows.append(coast_positions_lvlh_m(state, t_state, flight.n_rad_s, t_s))
            else:
                rows.append(np.stack([flight.state_lvlh(i, float(t))[:3] for t in t_s]))
        return np.stack(rows) if rows else None

    sigma = scenario.sensor.nav_noise_m
    return StationKeeper(
        flight=flight,
        pros=pros,
        versions=versions,
        next_version=next_version,
        options=options,
        every_ticks=every,
        lead_ticks=lead,
        dt_s=dt,
        report_interval_ticks=scenario.fdir.report_interval_ticks,
        pos_sigma_m=max(sigma, 1e-3),
        vel_sigma_mps=max(sigma * world.n_rad_s, 1e-6),
        obstacles=obstacles,
        gm_sigma_m=scenario.sensor.nav_gm_sigma_m,
        gm_tau_s=scenario.sensor.nav_gm_tau_s,
        margin_m=p.margin_m,
        execution_sigma=max(p.dv_magnitude_sigma, p.dv_direction_sigma_rad),  # as the detector's
    )


def _burns(
    corr: Correction, dt_s: float
) -> tuple[tuple[int, ...], tuple[tuple[float, float, float], ...]]:
    """The correction's impulses summed per tick, in tick order (under 1e-9 m/s left out: the
    rule of ``planning.mission.MissionPlan.burns``)."""
    by_tick: dict[int, np.ndarray] = {}
    for t, dv in zip(corr.impulse_times_s, corr.dv_lvlh_mps, strict=True):
        if float(np.linalg.norm(dv)) > 1e-9:
            k = round(float(t) / dt_s)
            by_tick[k] = by_tick.get(k, np.zeros(3)) + dv
    ticks = tuple(sorted(by_tick))
    return ticks, tuple(
        (float(by_tick[k][0]), float(by_tick[k][1]), float(by_tick[k][2])) for k in ticks
    )
