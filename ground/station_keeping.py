"""The ground's station keeping against the J2 drift, flown over the command channel (issue 33,
part 3; docs/planning.md, "Station keeping").

With ``[planning] station_keeping_s > 0`` the ground checks, every that many seconds, each agent
that is flying its PRO undisturbed (no alarm, not left out of the plan, not quarantined, not
silent, no impulse of its plan pending or recent, no command of this kind unacked): it fits the
agent's state to its reports since its last impulse (``planning.station_keeping.fit_state_lvlh``)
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
from swarm_fdir.planning.replan import coast_positions_lvlh_m
from swarm_fdir.planning.station_keeping import (
    Correction,
    StationKeepingOptions,
    fit_state_lvlh,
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


@dataclass
class _Pending:
    agent: int
    args: ReplanArgs
    start_lvlh: tuple[float, ...]
    delta_v_mps: float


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
        obstacles: where the other agents are (the correction keeps clear of them).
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
    pending: dict[int, _Pending] = field(default_factory=dict)
    checks: int = 0
    delta_v_adopted_mps: list[float] = field(default_factory=list)
    corrections: list[int] = field(default_factory=list)
    adopted: list[int] = field(default_factory=list)
    refused: int = 0

    def __post_init__(self) -> None:
        n = len(self.pros)
        self.delta_v_adopted_mps = [0.0] * n
        self.corrections = [0] * n
        self.adopted = [0] * n

    def due(self, tick: int) -> bool:
        """Whether ``tick`` is a check tick."""
        return tick > 0 and tick % self.every_ticks == 0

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
            out += self._check(agent, tick, t_ns, reports[agent], send)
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

    # ------------------------------------------------------------------ internals
    def _check(
        self, agent: int, tick: int, t_ns: int, reports: dict[int, Report], send: Send
    ) -> list[RunEvent]:
        af = self.flight.agents[agent]
        now_s = tick * self.dt_s
        burns = [t for t in af.burn_times_s if t >= af.start_t_s]
        last_burn_s = max(burns, default=af.start_t_s if af.before is not None else -1.0)
        if any(t > now_s - self.dt_s for t in af.burn_times_s):
            return []  # an impulse of its plan is still to come (or has just been fired)
        fit = [
            r
            for r in reports.values()
            if r.t_ns / 1e9 > last_burn_s and r.t_ns / 1e9 > now_s - self.every_ticks * self.dt_s
        ]
        newest_s = max((r.t_ns / 1e9 for r in fit), default=-1.0)
        if len(fit) < MIN_REPORTS or newest_s < now_s - 3 * self.report_interval_ticks * self.dt_s:
            return []  # too few reports since its last impulse, or silent
        self.checks += 1
        t_fit = newest_s
        state = fit_state_lvlh(
            np.array([r.t_ns / 1e9 for r in fit]),
            np.array([r.nav_pos_lvlh_m for r in fit]),
            np.array([r.nav_vel_lvlh_mps for r in fit]),
            t_fit,
            self.flight.n_rad_s,
            pos_sigma_m=self.pos_sigma_m,
            vel_sigma_mps=self.vel_sigma_mps,
        )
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
        )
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
                fit_reports=len(fit),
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
