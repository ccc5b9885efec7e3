"""The ground's re-plans after a recovery, flown over the command channel (issues 33 and 34;
docs/fdir.md "Recovery", docs/planning.md "Re-planning after a recovery").

With ``[recovery] replan``, a passivation, re-task or re-plan-around leaves an agent out of the
plan (:meth:`ReplanManager.exclude`; a clear puts it back, :meth:`ReplanManager.include`) and
the agents still in it are re-planned at once (a *round*): ``planning.replan.replan_flight``
from their states at ``F = now + replan_lead`` -- with ``[recovery] replan_start = "report"``
each agent's newest reported navigation state carried to ``F`` (``planning.replan.
reported_start_lvlh``: through the impulses it flies until then; a passivated agent coasting),
else its planned state -- (the information the ground holds as the prior, the agents left out
as obstacles), each agent's part sent as a ``replan`` command
(``wire.recovery_commands.Replan``: its plan version, the version it was made on, ``F``).

The ground's flight (``inspection.flight.Flight``, which the shadow, the nominal prediction and
the feature tests follow) takes an agent's new plan only when the agent's ack says it executed
it (:meth:`ReplanManager.on_ack`): a plan the agent refused or never received is never
followed. The agent takes a re-plan only if it comes before ``F`` (less its actuation lead)
and was made on the plan in force, so the ground always knows what is flown: the plan before
``F``, then the new impulses. A refused plan, or one not acked by ``F`` (late,
:meth:`ReplanManager.on_tick`), is *re-timed*: that agent alone is planned again from a new
``F`` (the others as obstacles), up to ``replan_attempts`` times; a late plan whose ack then
comes is taken (its re-timing is refused by the agent: made on the older plan).

A round (an exclusion or an inclusion, not a re-timing) is sent only if it is predicted no
worse than keeping the plan in force (:func:`build_judge`, ``planning.replan.no_worse``):
both the new plan and the round's agents' current flights are predicted from ``F`` on the
ground's map, by the same predictor over the same horizon, on the mission metric (time to
complete when it is predicted within the horizon, else final H); a losing round is recorded
(``ReplanDeclined``, both forecasts) and nothing is sent.

Pure: the planning and inspection models, the command arguments and the run-event base.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from swarm_fdir.inspection.flight import AgentFlight, Flight
from swarm_fdir.inspection.orbits import Pro, orbital_period_s
from swarm_fdir.inspection.world import World
from swarm_fdir.planning.family import PERIOD_SAMPLES
from swarm_fdir.planning.navfit import NavNoise
from swarm_fdir.planning.replan import (
    MissionForecast,
    Replan,
    coast_positions_lvlh_m,
    forecast_flight,
    mixed_adoption_violations,
    no_worse,
    replan_flight,
    replanned_flight,
    reported_start_lvlh,
)
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.views import completion_h, planning_options, target_model
from swarm_fdir.wire.commands import CommandArgs
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.recovery_commands import Replan as ReplanArgs

Obstacles = Callable[[np.ndarray], np.ndarray]
"""``run times (T,) -> (K, T, 3)`` positions of spacecraft a plan must keep clear of."""


class Planner(Protocol):
    """``(agents, their PROs now, from_tick, obstacles[, starts]) -> Replan``
    (``planning.replan.replan_flight``; ``starts_lvlh`` (K, 6): the agents' states at the
    start, None: their planned states)."""

    def __call__(
        self,
        agents: tuple[int, ...],
        pros: tuple[Pro, ...],
        from_tick: int,
        obstacles: Obstacles | None,
        starts_lvlh: np.ndarray | None = None,
    ) -> Replan: ...


Reported = Callable[[int], list[tuple[np.ndarray, float]]]
"""``agent -> [(navigation state (6,), t_s), ...]``: its newest reports, oldest first (empty:
none yet)."""
Judge = Callable[
    [tuple[int, ...], Replan, Obstacles | None], tuple[MissionForecast, MissionForecast]
]
"""``(agents, re-plan, observers left out) -> (forecast of the re-plan, of the flights in
force)``; the observers (``times -> (K, T, 3)``) count alike in both."""
Send = Callable[[int, CommandArgs], int]
"""Queue a command for an agent; returns its command id (``GroundCore.send_command``)."""

COAST = "coast"  # a passivated agent: it coasts from its newest reported state
FLIES = "flies"  # a re-tasked or silent agent: it keeps flying the plan it has


def build_planner(
    scenario: Scenario, world: World, information: Callable[[], np.ndarray]
) -> Planner:
    """The re-planning pass bound to the scenario (``[planning]``'s parameters, the horizon
    from the re-plan's start to the run's end, at most two orbits) and to the ground's map
    (``information``: what it holds now, the new plan's prior)."""
    options = planning_options(scenario, world)
    target = target_model(scenario, world)
    two_orbits = 2.0 * orbital_period_s(world.n_rad_s)
    dt = scenario.time.dt_s
    end_s = scenario.time.duration_s
    flight = world.flight
    assert flight is not None  # ``GroundCore`` checks it

    def plan(
        agents: tuple[int, ...],
        pros: tuple[Pro, ...],
        from_tick: int,
        obstacles: Obstacles | None,
        starts_lvlh: np.ndarray | None = None,
    ) -> Replan:
        # predicted from the end of the insertion to the run's end (at most two orbits)
        tof = options.transfer_orbits * orbital_period_s(world.n_rad_s)
        horizon = max(min(end_s - from_tick * dt - tof, two_orbits), 20 * dt)
        opts = dataclasses.replace(
            options,
            horizon_s=horizon,
            grid_step_s=min(60.0, horizon / 20),
            predict_from_s=tof,
        )
        return replan_flight(
            target,
            information(),
            flight,
            agents,
            pros,
            opts,
            from_tick=from_tick,
            dt_s=dt,
            obstacles=obstacles,
            starts_lvlh=starts_lvlh,
        )

    return plan


@dataclass(frozen=True, kw_only=True)
class MixCheck:
    """The check that a round is safe however many of its agents adopt it
    (:meth:`ReplanManager._unsafe_mix`, ``planning.replan.mixed_adoption_violations``).

    Attributes:
        separation_m: the separation bound (the planner's: the truth's plus ``margin_m``).
        span_s: from the round's start: the insertion and one period after it [s].
        samples: sample times over the span (the planner's own check's count).
    """

    separation_m: float
    span_s: float
    samples: int


def build_mix_check(scenario: Scenario, world: World) -> MixCheck:
    """The mix check of the scenario's planning pass: the planner's separation bound, over the
    span and at the density of ``planning.mission.plan_mission``'s own check."""
    options = planning_options(scenario, world)
    period = orbital_period_s(world.n_rad_s)
    return MixCheck(
        separation_m=options.safe.min_separation_m,
        span_s=(options.transfer_orbits + 1.0) * period,
        samples=10 * options.path_samples + PERIOD_SAMPLES,
    )


PREDICT_STEP_S = 10.0
"""The forecast grid of :func:`build_judge` [s]."""


def build_judge(scenario: Scenario, world: World, information: Callable[[], np.ndarray]) -> Judge:
    """The forecasts a round is judged on (module doc): from the round's start ``F`` to the
    end of the planner's horizon (the insertion, then at most two orbits; the run's end at
    the latest), ``PREDICT_STEP_S`` apart, against the completion level of the truth's
    mission metric (``completion_fraction`` of ``H0``)."""
    options = planning_options(scenario, world)
    period = orbital_period_s(world.n_rad_s)
    dt = scenario.time.dt_s
    end_s = scenario.time.duration_s
    level_h = completion_h(scenario, world)
    flight = world.flight
    assert flight is not None  # ``GroundCore`` checks it

    def judge(
        agents: tuple[int, ...], plan: Replan, observers: Obstacles | None
    ) -> tuple[MissionForecast, MissionForecast]:
        t0 = plan.from_tick * dt
        t1 = min(end_s, t0 + (options.transfer_orbits + 2.0) * period)
        steps = max(1, math.ceil((t1 - t0) / PREDICT_STEP_S))
        step = max(t1 - t0, dt) / steps
        t = t0 + (np.arange(steps) + 0.5) * step
        info = information()
        others = None if observers is None else np.transpose(observers(t), (1, 0, 2))

        def forecast(f: Flight) -> MissionForecast:
            return forecast_flight(
                world.visibility,
                world.pois.importance,
                info,
                scenario.sensor.variance_coeff,
                f,
                agents,
                t,
                step,
                level_h,
                others,
            )

        return forecast(replanned_flight(flight, plan, dt)), forecast(flight)

    return judge


class ReplanDeclined(RunEvent, kind="replan_declined"):
    """Round ``round`` (``reason`` ``exclude`` / ``include`` of ``agent``) was not sent: the
    re-plan is predicted worse than keeping the flights in force, or its own planned
    trajectories leave the safe set (``why``: ``unsafe: ...``; the flights in force are kept,
    as for a worse plan). ``new_*`` / ``keep_*``: the two forecasts (``time_to_complete_s``
    -1: not within the horizon or not made; ``h_final`` NaN: not made)."""

    round: int
    reason: str
    agent: int
    agents: tuple[int, ...]
    from_tick: int
    executed: bool
    why: str
    new_time_to_complete_s: float
    new_h_final: float
    keep_time_to_complete_s: float
    keep_h_final: float
    delta_v_mps: float


NOT_JUDGED: dict[str, float] = {
    "new_time_to_complete_s": -1.0,
    "new_h_final": math.nan,
    "keep_time_to_complete_s": -1.0,
    "keep_h_final": math.nan,
}
"""A declined round's forecasts when none was made (a re-timing, or no judge)."""


class ReplanIssued(RunEvent, kind="replan"):
    """The ground re-planned ``agents`` from tick ``from_tick`` (``reason``: ``exclude`` /
    ``include`` of ``agent``, or ``refused`` / ``late``: a re-timing of one agent's plan)."""

    round: int
    reason: str
    agent: int
    agents: tuple[int, ...]
    excluded: tuple[int, ...]
    from_tick: int
    delta_v_mps: float
    agent_delta_v_mps: tuple[float, ...]
    command_ids: tuple[int, ...]
    safe_set_violations: int
    new_time_to_complete_s: float = -1.0
    new_h_final: float = -1.0
    keep_time_to_complete_s: float = -1.0
    keep_h_final: float = -1.0


class ReplanAdopted(RunEvent, kind="replan_adopted"):
    """``agent`` executed re-plan ``version`` (command ``command_id``): the ground's flight
    follows it from ``from_tick``."""

    agent: int
    command_id: int
    version: int
    from_tick: int
    delta_v_mps: float


class ReplanFailed(RunEvent, kind="replan_failed"):
    """``agent``'s re-plan (command ``command_id``) was ``refused`` or is ``late`` (no ack by its
    start); ``retimed``: the ground planned that agent again (attempt ``attempt``)."""

    agent: int
    command_id: int
    reason: str
    attempt: int
    retimed: bool


@dataclass
class _Pending:
    agent: int
    args: ReplanArgs
    round: int
    late: bool = False


@dataclass
class ReplanManager:
    """Which agents are in the plan, the plans sent and the ones adopted (module doc).

    Attributes:
        flight: the ground's flight (mutated on adoption: every holder of it follows).
        pros: each agent's PRO in force (run time).
        planner: the planning pass (``planning.replan.replan_flight`` bound to the scenario).
        lead_ticks: ``F - now`` of a new plan.
        dt_s: the tick [s].
        max_attempts: re-timings of one agent's plan per round.
        judge: with it, a round is sent only if predicted no worse (module doc).
        reported: with it, each agent is planned from its newest reported state carried to
            the round's start (``[recovery] replan_start = "report"``); None: from its
            planned state.
        nav_noise: the reports' navigation error (``[sensor]``): a reported start is then
            fitted under it and taken only where its deviation from the plan is significant
            (``planning.replan.reported_start_lvlh``); None: the plain fit, always taken.
        mix: with it, a round (and a re-timing) is sent only if every mix of its agents
            adopting and not adopting it keeps the separation bound (:meth:`_unsafe_mix`);
            a re-timing also keeps clear of the plans other agents have not acked yet.
    """

    flight: Flight
    pros: list[Pro]
    planner: Planner
    lead_ticks: int
    dt_s: float
    max_attempts: int
    judge: Judge | None = None
    reported: Reported | None = None
    nav_noise: NavNoise | None = None
    mix: MixCheck | None = None
    declined: bool = False  # the newest round was predicted worse than keeping the plan
    excluded: dict[int, str] = field(default_factory=dict)
    observing: set[int] = field(default_factory=set)  # left out, but their camera counts
    coast: dict[int, tuple[np.ndarray, float]] = field(default_factory=dict)
    versions: list[int] = field(default_factory=list)
    next_version: list[int] = field(default_factory=list)
    adopted_round: list[int] = field(default_factory=list)
    attempts: dict[int, int] = field(default_factory=dict)
    pending: dict[int, _Pending] = field(default_factory=dict)
    initial: dict[int, int] = field(default_factory=dict)  # first fly_plan: command id -> agent
    round: int = 0
    delta_v_adopted_mps: float = 0.0

    def __post_init__(self) -> None:
        n = len(self.pros)
        self.versions = [0] * n
        self.next_version = [1] * n
        self.adopted_round = [0] * n

    # ------------------------------------------------------------------ decisions
    def exclude(
        self,
        agent: int,
        mode: str,
        tick: int,
        t_ns: int,
        send: Send,
        coast_state: tuple[np.ndarray, float] | None = None,
        observes: bool = False,
    ) -> list[RunEvent]:
        """Leave ``agent`` out of the plan (``COAST``: it coasts from ``coast_state`` =
        ``(state (6,), t_s)``; ``FLIES``: it flies the plan it has) and re-plan the others.
        ``observes``: its observations still count (a passivated agent's camera works and it
        still reports; a silent agent's images never reach the ground, so it does not), so the
        forecasts a round is judged on include them, alike for both."""
        self.excluded[agent] = mode
        if observes:
            self.observing.add(agent)
        if mode == COAST and coast_state is not None:
            self.coast[agent] = coast_state
        return self._round("exclude", agent, tick, t_ns, send)

    def include(self, agent: int, tick: int, t_ns: int, send: Send) -> list[RunEvent]:
        """Put ``agent`` back into the plan (its alarm cleared) and re-plan everyone."""
        if agent not in self.excluded:
            return []
        del self.excluded[agent]
        self.observing.discard(agent)
        out = self._round("include", agent, tick, t_ns, send)  # from where it coasted
        self.coast.pop(agent, None)
        return out

    def track_initial(self, command_id: int, agent: int) -> None:
        """The orbit assignment phase's ``fly_plan`` to ``agent``: if the agent refuses it (it
        came after its first impulse), the ground's flight becomes what the agent flies without
        a plan -- it holds its start state, coasting -- and its insertion is re-timed."""
        self.initial[command_id] = agent

    def planned_agents(self) -> tuple[int, ...]:
        """The agents in the plan (not excluded), in id order."""
        return tuple(i for i in range(len(self.pros)) if i not in self.excluded)

    # ------------------------------------------------------------------ channel
    def on_ack(
        self, command_id: int, refused: bool, tick: int, t_ns: int, send: Send
    ) -> list[RunEvent]:
        """A ``replan`` command's ack: adopt the plan, or re-time it (module doc)."""
        if command_id in self.initial:
            return self._initial_acked(command_id, refused, tick, t_ns, send)
        p = self.pending.pop(command_id, None)
        if p is None:
            return []
        a = p.agent
        if not refused:
            args = p.args
            self.flight.adopt(
                a,
                self.flight.agents[a].replanned(
                    args.from_tick * self.dt_s,
                    tuple(t * self.dt_s for t in args.burn_ticks),
                    args.dv_lvlh_mps,
                ),
            )
            self.versions[a] = args.version
            self.pros[a] = Pro(
                rho_x_m=args.pro[0],
                rho_y_m=args.pro[1],
                rho_z_m=args.pro[2],
                alpha_rad=args.pro[3],
                beta_rad=args.pro[4],
            )
            self.adopted_round[a] = max(self.adopted_round[a], p.round)
            dv = float(sum(np.linalg.norm(v) for v in args.dv_lvlh_mps))
            self.delta_v_adopted_mps += dv
            return [
                ReplanAdopted(
                    t_ns=t_ns,
                    agent=a,
                    command_id=command_id,
                    version=args.version,
                    from_tick=args.from_tick,
                    delta_v_mps=dv,
                )
            ]
        if p.late:
            return []  # already re-timed when it went late (its refusal was expected)
        return self._failed(p, command_id, "refused", tick, t_ns, send)

    def on_tick(self, tick: int, t_ns: int, send: Send) -> list[RunEvent]:
        """Plans whose start has come without an ack are late: re-time them."""
        out: list[RunEvent] = []
        for cid in sorted(self.pending):
            p = self.pending.get(cid)
            if p is None or p.late or tick < p.args.from_tick:
                continue
            p.late = True
            out += self._failed(p, cid, "late", tick, t_ns, send)
        return out

    def summary(self) -> dict:
        """The re-plans for the summary's ``recovery`` block."""
        return {
            "rounds": self.round,
            "excluded": sorted(self.excluded),
            "plan_versions": list(self.versions),
            "pending": len(self.pending),
            "delta_v_adopted_mps": self.delta_v_adopted_mps,
        }

    # ------------------------------------------------------------------ internals
    def _initial_acked(
        self, command_id: int, refused: bool, tick: int, t_ns: int, send: Send
    ) -> list[RunEvent]:
        a = self.initial.pop(command_id)
        if not refused:
            return []  # flown as planned: the ground's flight already is that plan
        start = self.flight.agents[a].start_lvlh
        self.flight.adopt(a, AgentFlight(start_lvlh=start))  # it coasts from its start state
        attempt = self.attempts.get(a, 0) + 1
        retime = a not in self.excluded and attempt <= self.max_attempts
        out: list[RunEvent] = [
            ReplanFailed(
                t_ns=t_ns,
                agent=a,
                command_id=command_id,
                reason="refused",
                attempt=attempt,
                retimed=retime,
            )
        ]
        if retime:
            self.attempts[a] = attempt
            self.adopted_round[a] = -1  # not on any plan of this round: re-time until it is
            out += self._plan((a,), "refused", a, tick, t_ns, send)
        return out

    def _failed(
        self, p: _Pending, cid: int, reason: str, tick: int, t_ns: int, send: Send
    ) -> list[RunEvent]:
        a = p.agent
        newer = any(q.agent == a and not q.late for q in self.pending.values())
        attempt = self.attempts.get(a, 0) + 1
        retime = (
            p.round == self.round
            and self.adopted_round[a] < self.round
            and a not in self.excluded
            and not newer
            and attempt <= self.max_attempts
        )
        out: list[RunEvent] = [
            ReplanFailed(
                t_ns=t_ns, agent=a, command_id=cid, reason=reason, attempt=attempt, retimed=retime
            )
        ]
        if retime:
            self.attempts[a] = attempt
            out += self._plan((a,), reason, a, tick, t_ns, send)
        return out

    def _round(self, reason: str, agent: int, tick: int, t_ns: int, send: Send) -> list[RunEvent]:
        self.round += 1
        self.attempts = {}
        self.declined = False
        return self._plan(self.planned_agents(), reason, agent, tick, t_ns, send)

    def _starts(self, agents: tuple[int, ...], from_tick: int) -> np.ndarray | None:
        """(K, 6) the agents' start states at ``from_tick`` from their newest reports
        (``planning.replan.reported_start_lvlh``; an agent coasting -- passivated, or put back
        after one -- coasts to it; one without a report: its planned state); None without
        ``reported`` (planned states)."""
        if self.reported is None:
            return None
        t0 = from_tick * self.dt_s
        rows = []
        for a in agents:
            reports = self.reported(a)
            coast = self.coast.get(a)
            rows.append(
                reported_start_lvlh(
                    self.flight,
                    a,
                    reports,
                    t0,
                    coasting_since_s=None if coast is None else coast[1],
                    noise=self.nav_noise,
                )
                if reports
                else self.flight.state_lvlh(a, t0)
            )
        return np.stack(rows)

    def _obstacles(self, planned: tuple[int, ...]) -> Obstacles | None:
        """The spacecraft the plan of ``planned`` keeps clear of: the excluded agents (coasting
        or flying their plans) and, for a re-timing, the other planned agents' flights -- with
        ``mix``, each of them also along every plan it has been sent and not acked yet (it may
        still take it: one row per alternative)."""
        others = [i for i in range(len(self.pros)) if i not in planned]
        return self._positions(others, pending=self.mix is not None)

    def _pending_flights(self, agent: int) -> list[AgentFlight]:
        """The flights ``agent`` would fly by each plan sent to it and not acked yet."""
        own = self.flight.agents[agent]
        return [
            own.replanned(
                p.args.from_tick * self.dt_s,
                tuple(t * self.dt_s for t in p.args.burn_ticks),
                p.args.dv_lvlh_mps,
            )
            for _, p in sorted(self.pending.items())
            if p.agent == agent
        ]

    def _positions(self, others: list[int], pending: bool = False) -> Obstacles | None:
        """``times -> (K, T, 3)``: where ``others`` are (coasting, or flying their plans; with
        ``pending`` also along each plan they have not acked yet, a row each)."""
        if not others:
            return None
        flight, coast = self.flight, dict(self.coast)
        extra = {i: self._pending_flights(i) for i in others} if pending else {}

        def positions(t_s: np.ndarray) -> np.ndarray:
            t = np.asarray(t_s, dtype=float)
            return np.concatenate(
                [_alternatives(flight, coast, extra.get(i, []), i, t) for i in others]
            )

        return positions

    def _unsafe_mix(
        self, plan: Replan, starts: np.ndarray | None
    ) -> list[tuple[tuple[int, int], float, float]]:
        """``[((agent, agent), worst separation [m], its time [s]), ...]``: the pairs some mix
        of adoption brings within ``mix.separation_m`` (``planning.replan.
        mixed_adoption_violations``; empty without ``mix``).

        Each agent of ``plan`` may fly, from the round's start ``F``, its new part, the plan
        in force (it refused the new one, or it came late) or a plan it has not acked yet --
        from its start state at ``F`` (``starts``: where its reports put it; None: its planned
        state); every other agent flies its plan in force or one it has not acked, or coasts.
        A pair that the flights in force already bring as close is not counted (a user's PRO
        table need not keep the set)."""
        if self.mix is None or not plan.agents:
            return []
        n = self.flight.n_rad_s
        t0 = plan.from_tick * self.dt_s
        t = t0 + np.linspace(0.0, self.mix.span_s, self.mix.samples)
        row = {part.agent: j for j, part in enumerate(plan.agents)}
        alternatives = []
        for i in range(len(self.pros)):
            if i not in row:
                pending = self._pending_flights(i)
                alternatives.append(_alternatives(self.flight, self.coast, pending, i, t))
                continue
            part = plan.agents[row[i]]
            own = self.flight.agents[i]
            start = own.state_lvlh(n, t0) if starts is None else np.asarray(starts[row[i]], float)
            kept = [
                (tb, dv)
                for tb, dv in zip(own.burn_times_s, own.burn_dv_lvlh_mps, strict=True)
                if tb >= t0
            ]
            at_start = AgentFlight(start_lvlh=tuple(float(v) for v in start), start_t_s=t0)
            flights = [
                dataclasses.replace(
                    at_start,
                    burn_times_s=tuple(tb for tb, _ in kept),
                    burn_dv_lvlh_mps=tuple(dv for _, dv in kept),
                ),
                *self._pending_flights(i),
                dataclasses.replace(
                    at_start,
                    burn_times_s=tuple(tb * self.dt_s for tb in part.burn_ticks),
                    burn_dv_lvlh_mps=part.burn_dv_lvlh_mps,
                ),
            ]
            alternatives.append(np.stack([f.positions_lvlh_m(n, t) for f in flights]))
        found = mixed_adoption_violations(alternatives, t, self.mix.separation_m, frozenset(row))
        worst: dict[tuple[int, int], tuple[float, float]] = {}
        for v in found:
            pair = (v.agents[0], v.agents[1])
            if pair not in worst or v.worst_m < worst[pair][0]:
                worst[pair] = (v.worst_m, v.t_worst_s)
        return [(pair, d, tw) for pair, (d, tw) in sorted(worst.items())]

    def _plan(
        self,
        agents: tuple[int, ...],
        reason: str,
        agent: int,
        tick: int,
        t_ns: int,
        send: Send,
    ) -> list[RunEvent]:
        if not agents:
            return []
        from_tick = tick + self.lead_ticks
        pros, obstacles = tuple(self.pros[i] for i in agents), self._obstacles(agents)
        starts = self._starts(agents, from_tick)
        plan = (
            self.planner(agents, pros, from_tick, obstacles)
            if starts is None
            else self.planner(agents, pros, from_tick, obstacles, starts)
        )
        judged: dict[str, float] = {}
        if self.judge is not None and reason in ("exclude", "include"):
            observers = self._positions(sorted(self.observing - set(agents)))
            new, keep = self.judge(agents, plan, observers)
            adopt, why = no_worse(new, keep)
            judged = {
                "new_time_to_complete_s": _or_never(new.time_to_complete_s),
                "new_h_final": new.h_final,
                "keep_time_to_complete_s": _or_never(keep.time_to_complete_s),
                "keep_h_final": keep.h_final,
            }
            if not adopt:
                self.declined = True
                round_ = self._round_fields(reason, agent, agents, from_tick, plan, t_ns, judged)
                return [ReplanDeclined(**round_, executed=False, why=why)]
        if plan.mission.violations:  # never fly a plan predicted to leave the safe set
            self.declined = True
            judged = {**NOT_JUDGED, **judged}
            round_ = self._round_fields(reason, agent, agents, from_tick, plan, t_ns, judged)
            why = f"unsafe: {len(plan.mission.violations)} safe-set violations predicted"
            return [ReplanDeclined(**round_, executed=False, why=why)]
        mixed = self._unsafe_mix(plan, starts)
        if mixed and self.mix is not None:  # nor one some of its agents taking it would break
            self.declined = True
            judged = {**NOT_JUDGED, **judged}
            round_ = self._round_fields(reason, agent, agents, from_tick, plan, t_ns, judged)
            (a, b), d, _ = min(mixed, key=lambda m: m[1])
            why = (
                f"unsafe_mix: {len(mixed)} pairs within {self.mix.separation_m:.2f} m if only "
                f"some agents adopt it (agents {a} and {b}: {d:.2f} m)"
            )
            return [ReplanDeclined(**round_, executed=False, why=why)]
        cids = []
        for part in plan.agents:
            a = part.agent
            version = self.next_version[a]
            self.next_version[a] += 1
            pro = part.pro
            args = ReplanArgs(
                from_tick=from_tick,
                base=self.versions[a],
                version=version,
                pro=(pro.rho_x_m, pro.rho_y_m, pro.rho_z_m, pro.alpha_rad, pro.beta_rad),
                burn_ticks=part.burn_ticks,
                dv_lvlh_mps=part.burn_dv_lvlh_mps,
            )
            cid = send(a, args)
            self.pending[cid] = _Pending(agent=a, args=args, round=self.round)
            cids.append(cid)
        return [
            ReplanIssued(
                **self._round_fields(reason, agent, agents, from_tick, plan, t_ns, judged),
                excluded=tuple(sorted(self.excluded)),
                agent_delta_v_mps=tuple(p.delta_v_mps for p in plan.agents),
                command_ids=tuple(cids),
                safe_set_violations=len(plan.mission.violations),
            )
        ]

    def _round_fields(
        self,
        reason: str,
        agent: int,
        agents: tuple[int, ...],
        from_tick: int,
        plan: Replan,
        t_ns: int,
        judged: dict[str, float],
    ) -> dict[str, Any]:
        """The fields a sent (``ReplanIssued``) and a declined (``ReplanDeclined``) round share:
        when, which round and why, who, from which tick, the plan's total Δv and the forecasts."""
        return dict(
            t_ns=t_ns,
            round=self.round,
            reason=reason,
            agent=agent,
            agents=agents,
            from_tick=from_tick,
            delta_v_mps=plan.delta_v_mps,
            **judged,
        )


def _alternatives(
    flight: Flight,
    coast: dict[int, tuple[np.ndarray, float]],
    pending: list[AgentFlight],
    agent: int,
    t_s: np.ndarray,
) -> np.ndarray:
    """(A, T, 3) where ``agent`` may be at ``t_s``: coasting from its state in ``coast``, or
    flying its plan in force (first) and each plan in ``pending`` (sent, not acked yet)."""
    n = flight.n_rad_s
    if agent in coast:
        state, t_state = coast[agent]
        return coast_positions_lvlh_m(state, t_state, n, t_s)[None]
    in_force = np.stack([flight.state_lvlh(agent, float(t))[:3] for t in t_s])
    return np.stack([in_force, *(f.positions_lvlh_m(n, t_s) for f in pending)])


def _or_never(t_s: float | None) -> float:
    """A forecast's completion time for an event (-1: not within the horizon)."""
    return -1.0 if t_s is None else t_s
