"""The ground agent as a sans-I/O state machine: receives reports and maps, acks, runs a detector.

Tick ``k`` needs the comms proxy's ``Mail(k)`` (its clock: tick 0 needs none and brings nothing)
and, when the mail lists the ground (``GROUND`` in ``dst``), its ``RxBundle(k)``; it publishes its
``TxBundle(k)`` (acks, and the barrier signal the sim and the comms proxy wait for) only at those
ticks. At the other ticks it steps with no packets -- exactly what an empty bundle gave -- off the
lockstep's critical path (``wire.lockstep.GROUND_SYNC_TICKS``, docs/protocol.md); the mails of
the ticks that deliver nothing come in bursts (the look-ahead). Reports are
cumulative with per-agent sequence numbers, so:

* a duplicate (same seq again, e.g. a store-and-forward resend) changes nothing;
* a late report (seq below the newest held) is stored in order and only refines the history;
* a gap (seq jumps) only coarsens the window between the two reports held.

Every report received is acked back to its agent (store-and-forward pruning), and with report
retries every information share too (the agent re-sends an unacked share's ground copy at its
retry ticks). Information shares are fused by elementwise maximum per source; a share whose
sequence number is not above the newest taken from its agent (a re-sent copy, or one overtaken
by a newer share) is acked and counted, never taken twice (the detector's per-share trials
count each share once). The FDIR algorithm sits behind ``Detector``: this detector is
:mod:`swarm_fdir.ground.fdir` (built by ``ground/node.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from swarm_fdir.ground.alarms import INFLATED_CLAIM_CAUSES, FdirEvent
from swarm_fdir.ground.commands import CommandSender
from swarm_fdir.ground.recovery import (
    APPLY,
    REWEIGH,
    UNDO,
    Decision,
    PassivationCheck,
    RecoveryAction,
    RecoveryPlanner,
)
from swarm_fdir.ground.replan import (
    COAST,
    FLIES,
    ReplanManager,
    build_judge,
    build_mix_check,
    build_planner,
)
from swarm_fdir.ground.station_keeping import (
    CollisionAvoidanceAdopted,
    StationKeeper,
    StationKeepingAdopted,
    build_keeper,
)
from swarm_fdir.ground.view import Detected, GroundView
from swarm_fdir.inspection.infomap import InformationMap
from swarm_fdir.inspection.orbits import orbital_period_s
from swarm_fdir.inspection.vectors import as_vec, norm
from swarm_fdir.inspection.world import World
from swarm_fdir.planning.navfit import NavNoise
from swarm_fdir.planning.replan import (
    START_FIT_REPORTS,
    coast_positions_lvlh_m,
    passivation_violations,
    worse_than_plan,
)
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.faults import Recovery
from swarm_fdir.scenario.views import completion_h, safe_set
from swarm_fdir.wire import keys
from swarm_fdir.wire.claims import claim_limits
from swarm_fdir.wire.commands import CommandArgs
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.lockstep import (
    GROUND_SYNC_TICKS,
    GROUND_WINDOW_TICKS,
    TickInbox,
    accept_stop,
    conflict_event,
    rx_budget_bytes,
)
from swarm_fdir.wire.ports import CoreOutputs
from swarm_fdir.wire.recovery_commands import NavCorrection, Passivate, QuarantineSource
from swarm_fdir.wire.schema import (
    Ack,
    CommandAck,
    InfoShare,
    Mail,
    Message,
    Packet,
    Report,
    RxBundle,
    Stop,
    TxBundle,
    message_problem,
    packet_problem,
)
from swarm_fdir.wire.telemetry import GroundCost, ReportPoint


@dataclass
class AgentRecord:
    """Everything the ground holds about one agent (only what came through the comm model)."""

    reports: dict[int, Report] = field(default_factory=dict)
    duplicates: int = 0
    late: int = 0
    gaps: int = 0
    last_rx_tick: int | None = None
    last_share_seq: int = 0  # newest information share taken (older or re-sent copies are not)
    share_duplicates: int = 0
    refused: int = 0  # its messages refused (invalid, crowded out, impossible): evidence
    identified: bool = False  # identified as faulty on that evidence (never cleared)

    @property
    def newest(self) -> Report | None:
        """The report with the highest sequence number."""
        return self.reports[max(self.reports)] if self.reports else None


class ReportReceived(RunEvent, kind="report_received"):
    """A new report from ``agent`` (sequence number ``seq``, sent at ``report_t_ns``)."""

    agent: int
    seq: int
    h_i: float
    report_t_ns: int


class ReportLate(ReportReceived, kind="report_late"):
    """A report older than the newest one held (stored in order: it refines the history)."""


class ReportGap(RunEvent, kind="report_gap"):
    """Reports ``from_seq + 1 .. to_seq - 1`` of ``agent`` are missing (so far)."""

    agent: int
    from_seq: int
    to_seq: int


REFUSED_FAULTY_COUNT = 3
"""An agent whose messages were refused this many times is faulty: a healthy agent never sends
an invalid message (docs/protocol.md, "a refused message is its sender's loss"). Typed by the
detector's alarm machine as the registry's ``Signature.REFUSED`` type, never cleared."""


class MessageRefused(RunEvent, kind="message_refused"):
    """The comms proxy refused ``agent``'s named bundle of ``tick - 1`` (its mail says so)."""

    agent: int
    tick: int
    count: int  # refused so far
    cause: str  # ``refused_messages`` (by comms), ``impossible_claim``, ``decreasing_claim``, ...


CLAIM_PROBLEMS = frozenset({"impossible_claim", "out_of_range"})
"""Refusals of an agent's report or share that are evidence against it (``schema.claim_problem``)."""


def _falls(reports: dict[int, Report], new: Report) -> bool:
    """Whether ``new`` has a cumulative sum (``h_i``, ``n_obs``, ``gain_sum``) below an earlier
    report's or above a later one's (by ``seq``): an honest agent's sums never decrease."""
    before = max((s for s in reports if s < new.seq), default=None)
    after = min((s for s in reports if s > new.seq), default=None)
    earlier = reports[before] if before is not None else None
    later = reports[after] if after is not None else None
    for lo, hi in ((earlier, new), (new, later)):
        if lo is None or hi is None:
            continue
        if hi.n_obs < lo.n_obs or hi.h_i < lo.h_i or hi.gain_sum < lo.gain_sum:
            return True
    return False


class Detector(Protocol):
    """FDIR algorithm interface: called with each new report and once per tick.

    Implementations see the ground through a ``ground.view.GroundView`` and return a
    ``ground.view.Detected``: alarm events (frozen ``ground.alarms.FdirEvent``, written to
    ``events.jsonl`` as their ``as_dict()``) and telemetry, which the ground records.
    """

    def on_report(self, agent: int, report: Report, view: GroundView) -> Detected:
        """A new (not duplicate) report from ``agent``."""
        ...

    def on_tick(self, tick: int, t_ns: int, view: GroundView) -> Detected:
        """End of a ground tick (``view.shares``: every share of the tick)."""
        ...

    def on_refused(self, agent: int, t_ns: int, cause: str, count: int) -> Detected:
        """``agent``'s refused messages (``count``, the last one ``cause``) make it faulty."""
        ...

    def restart_trend(self, agent: int, tick: int) -> None:
        """``agent``'s planned flight restarts at ``tick`` from a measured state (a
        station-keeping correction, ``ground.station_keeping``)."""
        ...

    def summary(self) -> dict:
        """Per-agent alarms and detector state for the summary."""
        ...

    def information_ratio(self, agent: int, since_t_ns: int) -> float | None:
        """What ``agent``'s booked information is worth from ``since_t_ns`` on (reported over
        predicted), or None without evidence: a quarantine's weight is its inverse."""
        ...

    def range_ratio(self, agent: int, since_t_ns: int) -> float | None:
        """The factor ``agent``'s claimed image ranges say it books its information by from
        ``since_t_ns`` on (a consistent liar's ``g``), or None without evidence."""
        ...

    def image_ratio(self, agent: int, since_t_ns: int, before_t_ns: int) -> float | None:
        """The factor ``agent`` books each image by from ``since_t_ns`` on, against its own
        windows up to ``before_t_ns`` (a count liar's ``g``), or None without a baseline."""
        ...

    def windows_since(self, agent: int, since_t_ns: int) -> int:
        """``agent``'s report windows ending at or after ``since_t_ns`` (what a quarantine's
        weight was measured on)."""
        ...

    def note_nav_correction(self, agent: int, t_ns: int) -> None:
        """``agent`` acked a navigation correction (``NavCorrection``) sent at ``t_ns``: it was
        executed by then (the reported position moved without its velocity)."""
        ...

    def position_residual_m(
        self, agent: int, since_t_ns: int = 0, windows: int = 1
    ) -> tuple[float, float, float] | None:
        """``agent``'s position residual from its PRO and healthy trend (LVLH, m), the newest
        window's or the mean of the newest ``windows`` alike (the nav uplink's bias estimate)."""
        ...


@dataclass
class GroundCompletion:
    """When the mission is complete for the ground: the first time from which the ground's
    fused map stays at or below the completion level to the end of the run
    (``time_to_complete_ground_s``; ``None`` while it is above).

    The truth's ``time_to_complete_s`` counts what the cameras took; this counts what has
    reached the ground, the mission's product. Decision (the paper and the issue are silent):
    the level is the truth's (``scenario.views.completion_h``), and a rise above it -- a
    quarantine retracting a liar's rows -- resets the time, so a lie's early "completion" does
    not stand once it is retracted. A transmitter loss costs time here and not in the truth.
    """

    level_h: float
    time_s: float | None = None

    def update(self, t_s: float, h_ground: float) -> None:
        """One tick's fused cost ``H_ground`` (eq. "info_cost" on the ground's map)."""
        if h_ground > self.level_h:
            self.time_s = None
        elif self.time_s is None:
            self.time_s = t_s


REWEIGH_STEP = 0.05
"""The least rise of a quarantine's weight worth re-sending to every peer (``_refine_weights``)."""


class GroundCore(CoreOutputs):
    """Central ground agent."""

    def __init__(self, scenario: Scenario, world: World, *, detector: Detector) -> None:
        super().__init__()
        self.scenario = scenario
        self.world = world
        self.n_agents = scenario.agents.count
        self.ack_shares = scenario.fdir.report_retries > 0  # only an agent that retries needs it
        self.dt_s = scenario.time.dt_s
        self.dt_ns = scenario.time.dt_ns
        self.n_ticks = scenario.time.n_ticks
        # the same physics bounds on claims at the ground and every neighbour (``wire.claims``)
        self.limits = claim_limits(scenario, world.pois.count, float(world.pois.importance.max()))
        self.recovery = RecoveryPlanner() if scenario.recovery.enabled else None
        self.map = InformationMap(
            world.pois.importance,
            scenario.target.prior_variance,
            self.n_agents,
            keep_history=self.recovery is not None,  # a quarantine retracts from the history
        )
        self.completion = GroundCompletion(completion_h(scenario, world))
        self.recovery_actions: list[RecoveryAction] = []
        self.command_acked_t_ns: dict[int, int] = {}
        self.records = [AgentRecord() for _ in range(self.n_agents)]
        self._agent_nodes = frozenset(keys.agent_node(i) for i in range(self.n_agents))
        self.detector: Detector = detector
        self.tick = 0
        self.stopped = False
        self.ack_seq = 0
        # mails and bundles; it may lag the barrier. Bundles within their byte budget only
        rx_budget = rx_budget_bytes(self.n_agents, world.pois.count)
        self._rx = TickInbox(GROUND_WINDOW_TICKS, budgets={"rx": rx_budget})
        self._mail_tick = 0  # the newest mail held (the comms proxy sends none for tick 0)
        self._shares: list[tuple] = []
        # ground -> agent commands, re-sent a lockstep round trip apart until acked
        self.commands = CommandSender(resend_ticks=2 * (1 + scenario.comms.latency_ticks))
        self.plan: object | None = None  # the flight plan (``planning.flight_plan``), if flown
        # ``[recovery] replan``: re-plans after a recovery, over the command channel
        self.replanner: ReplanManager | None = None
        self.check_passivation = self.recovery is not None and scenario.recovery.check_passivation
        # unsafe to passivate yet, by agent: its decision (re-checked at each of its reports)
        self.deferred_passivation: dict[int, Decision] = {}
        # quarantines applied before any evidence of what the source's information is worth
        # (weight 0 for now): re-weighed once there is (``_reweigh``)
        self.provisional_weight: dict[int, Decision] = {}
        # quarantines weighed from evidence: (decision, windows measured, weight) -- re-measured
        # as their windows double, raised when the measurement says (``_refine_weights``)
        self.weighed: dict[int, tuple[Decision, int, float]] = {}
        # the navigation correction each agent was last sent (LVLH, m; absent: none), and the
        # one before each nav uplink in force (what its undo puts back): corrections add up
        self.nav_correction_m: dict[int, tuple[float, float, float]] = {}
        self.nav_before_m: dict[int, tuple[float, float, float]] = {}
        if self.check_passivation:
            self._safe = safe_set(scenario, world)
            self._check_horizon_s = min(
                scenario.time.duration_s, 2.0 * orbital_period_s(world.n_rad_s)
            )
        if self.recovery is not None and scenario.recovery.replan:
            if world.flight is None:
                raise ValueError("recovery.replan needs the ground's world to carry a flight")
            self.replanner = ReplanManager(
                flight=world.flight,
                pros=list(world.pros),
                planner=build_planner(scenario, world, lambda: self.map.information),
                lead_ticks=max(1, round(scenario.recovery.replan_lead_s / self.dt_s)),
                dt_s=self.dt_s,
                max_attempts=scenario.recovery.replan_attempts,
                judge=build_judge(scenario, world, lambda: self.map.information),
                reported=self._reported_states
                if scenario.recovery.replan_start == "report"
                else None,
                nav_noise=NavNoise(
                    white_m=scenario.sensor.nav_noise_m,
                    gm_sigma_m=scenario.sensor.nav_gm_sigma_m,
                    gm_tau_s=scenario.sensor.nav_gm_tau_s,
                ),
                mix=build_mix_check(scenario, world),
            )
        # ``[planning] station_keeping_s``: corrections back onto the PROs, over the channel
        self.keeper: StationKeeper | None = None
        self.alarmed: set[int] = set()  # agents with an open alarm (no correction for them)
        if scenario.planning.station_keeping_s > 0:
            if world.flight is None:
                raise ValueError(
                    "planning.station_keeping_s needs the ground's world to carry a flight"
                )
            self.keeper = build_keeper(scenario, world, self.replanner)
        elif (
            self.recovery is not None
            and scenario.recovery.avoid_collisions
            and world.flight is not None
        ):  # collision-avoidance detours only
            self.keeper = build_keeper(scenario, world, self.replanner)
        # agents whose orbit actuator is identified faulty (a passivation applied, sent or
        # deferred): the healthy ones are kept clear of their predicted coasts (``_avoid``)
        self.threats: dict[int, Decision] = {}
        self.comms_radius_m = scenario.comms.radius_m
        self._ground_pos = as_vec(world.ground_pos_lvlh_m)

    def subscriptions(self) -> list[Topic]:
        """Logical topics this core consumes."""
        return [Topic("rx", keys.GROUND), Topic("mail"), Topic("clock"), Topic("control")]

    def publishes(self) -> list[Topic]:
        """Logical topics this core publishes on."""
        return [Topic("ground_tx")]

    def send_command(self, agent: int, args: CommandArgs) -> int:
        """Queue a command for ``agent`` (sent at the next transmit tick, re-sent until acked:
        ``ground/commands.py``); returns its command id."""
        cid, event = self.commands.queue(agent, args, self.tick * self.dt_ns)
        self.events.append(event)
        return cid

    def believes_in_range(self, agent: int) -> bool:
        """Whether the agent's newest report puts it within the comms radius of the antenna
        (no report yet: in range)."""
        newest = self.records[agent].newest
        if newest is None:
            return True
        (x, y, z), (gx, gy, gz) = newest.nav_pos_lvlh_m, self._ground_pos
        return norm((x - gx, y - gy, z - gz)) <= self.comms_radius_m

    def accept(self, msg: Message) -> None:
        """Hold one decoded input for its tick (a bad stop or a conflict is counted, not raised)."""
        if isinstance(msg, Stop):
            accept_stop(self, msg, behind=GROUND_SYNC_TICKS)
        elif (
            isinstance(msg, RxBundle)
            and msg.dst == keys.GROUND
            or isinstance(msg, Mail)
            and message_problem(msg, self.limits) is None
        ) and msg.src == keys.COMMS:
            slot = "rx" if isinstance(msg, RxBundle) else "mail"
            # the proxy's mails come in order (one publisher, one key): a mail beyond the next
            # one, or a bundle beyond the mail after it, is a forgery (``early``), as two ticks
            # ahead of the barrier is for every other core (docs/protocol.md)
            ahead = msg.tick - self._mail_tick
            problem = "early" if ahead > (1 if slot == "mail" else 2) else None
            problem = problem or self._rx.offer(msg, msg.tick, slot, self.tick)
            if problem is None and slot == "mail":
                self._mail_tick = max(self._mail_tick, msg.tick)
            if problem == "conflict":
                self.events.append(
                    conflict_event(msg.tick * self.dt_ns, keys.GROUND, msg, msg.tick)
                )
            if problem is not None:
                self.reject(problem)
        else:
            self.reject("unexpected_message")

    def _due(self, k: int) -> bool | None:
        """Whether tick ``k`` brings the ground a bundle (None: its mail is not here yet)."""
        if k == 0:
            return False  # nothing is delivered at tick 0 (nothing was sent before) and no mail
        mail = self._rx.get(k, "mail")
        return keys.GROUND in mail.dst if isinstance(mail, Mail) else None

    def ready(self) -> bool:
        """True when this tick's mail is here and, if it lists the ground, its bundle."""
        if self.tick >= self.n_ticks:
            return False
        due = self._due(self.tick)
        return due is not None and (not due or self._rx.has(self.tick, "rx"))

    def step(self) -> list[tuple[Topic, Message]]:
        """Run the current tick; publish the tick's bundle only if one came (module doc)."""
        k = self.tick
        t_ns = k * self.dt_ns
        due = self._due(k)
        rx = self._rx.pop(k, "rx")
        mail = self._rx.pop(k, "mail")
        if isinstance(mail, Mail):
            self._refused(mail, t_ns)
        self._rx.drop_before(k + 1)
        if rx is not None and not due:
            self.reject("unexpected_message")  # a bundle the mail did not announce
            rx = None
        received = rx.packets if isinstance(rx, RxBundle) else ()
        acks: dict[int, list[int]] = {}
        share_acks: dict[int, list[int]] = {}
        for packet in sorted(received, key=lambda p: (p.src, p.payload.KIND, p.payload.seq)):
            self._receive(packet, k, t_ns, acks, share_acks)
        self._record(self.detector.on_tick(k, t_ns, self._view(self.pop_shares())))
        if self.provisional_weight:
            self._reweigh(t_ns)
        if self.weighed and any(isinstance(p.payload, Report) for p in received):
            self._refine_weights(t_ns)  # a new window only comes with a report
        packets = []
        for agent in sorted(set(acks) | set(share_acks)):
            self.ack_seq += 1
            ack = Ack(
                src=keys.GROUND,
                seq=self.ack_seq,
                t_ns=t_ns,
                agent=agent,
                acked=tuple(sorted(acks.get(agent, ()))),
                shares=tuple(sorted(share_acks.get(agent, ()))),
            )
            packets.append(Packet(src=keys.GROUND, dst=keys.agent_node(agent), payload=ack))
        if self.replanner is not None:  # a re-plan not acked by its start is late: re-timed
            self.events += self.replanner.on_tick(k, t_ns, self.send_command)
        if self.keeper is not None and self.keeper.due(k):  # station keeping (its cadence)
            reports = [r.reports for r in self.records]
            self.events += self.keeper.on_check(
                k, t_ns, reports, self._no_keeping(), self.send_command
            )
        if self.keeper is not None and self.keeper.trimming:  # the check after a detour
            reports = [r.reports for r in self.records]
            self.events += self.keeper.on_trim(
                k, t_ns, reports, self._no_keeping(), self.send_command
            )
        if rx is not None and self.commands.pending:  # the ground transmits only at such ticks
            sent, events = self.commands.transmit(k, t_ns, self.believes_in_range)
            packets += sent
            self.events += events
        h_ground = self.map.cost()
        self.completion.update(t_ns / 1e9, h_ground)
        self.telemetry.append(GroundCost(t_ns=t_ns, h_ground=h_ground))
        self.tick += 1
        if rx is None:
            return []  # no bundle, so no acks: the sim and the comms proxy do not wait for one
        tx = TxBundle(src=keys.GROUND, seq=k, t_ns=t_ns, tick=k, packets=tuple(packets))
        return [(Topic("ground_tx"), tx)]  # also the ground's barrier signal to the sim

    def _receive(
        self,
        packet: Packet,
        k: int,
        t_ns: int,
        acks: dict[int, list[int]],
        share_acks: dict[int, list[int]],
    ) -> None:
        payload = packet.payload
        agent = payload.agent
        if not 0 <= agent < self.n_agents or packet.src != keys.agent_node(agent):
            self.reject("forged_source")
            return
        problem = packet_problem(packet, packet.src, self.limits)
        if problem is None and packet.dst != keys.GROUND:
            problem = "bad_destination"
        if problem is not None:
            self.reject(problem)  # checked against the scenario before the shadows see it
            if problem in CLAIM_PROBLEMS:  # a claim no sensor can give: evidence against it
                # (more than physics gives proves a spurious report at once: alarms module)
                self._evidence(agent, t_ns, k, problem, proven=problem in INFLATED_CLAIM_CAUSES)
            return
        if isinstance(payload, InfoShare):
            if self.ack_shares:
                share_acks.setdefault(agent, []).append(payload.seq)
            record = self.records[agent]
            if payload.seq <= record.last_share_seq:  # a re-sent copy (its ack was lost), or
                record.share_duplicates += 1  # older than one we hold: the map is cumulative
                return
            record.last_share_seq = payload.seq
            self.map.fuse(payload.sources, payload.gains, payload.t_ns)
            epoch_tick = round(payload.t_ns / (self.dt_s * 1e9))
            self._shares.append((agent, epoch_tick, payload.sources, payload.gains))
            return
        if isinstance(payload, CommandAck):
            acked = self.commands.on_ack(payload, t_ns)
            self.events += acked
            for e in acked:  # the delivery delays of the recovery actions (summary)
                self.command_acked_t_ns.setdefault(e.command_id, e.t_ns)
                if e.command == NavCorrection.KIND and not e.refused:
                    self.detector.note_nav_correction(agent, payload.t_ns)
                if self.replanner is not None:
                    self.events += self.replanner.on_ack(
                        e.command_id, e.refused, k, t_ns, self.send_command
                    )
                if self.keeper is not None:
                    for done in self.keeper.on_ack(e.command_id, e.refused, t_ns):
                        self.events.append(done)
                        if isinstance(done, StationKeepingAdopted | CollisionAvoidanceAdopted):
                            self.detector.restart_trend(done.agent, done.from_tick)
            return
        if not isinstance(payload, Report):
            self.reject("unexpected_packet")
            return
        acks.setdefault(agent, []).append(payload.seq)
        record = self.records[agent]
        record.last_rx_tick = k
        if payload.seq in record.reports:
            record.duplicates += 1
            return
        if _falls(record.reports, payload):  # a cumulative sum that fell: a proven lie
            self.reject("decreasing_claim")
            self._evidence(agent, t_ns, k, "decreasing_claim", proven=True)
            return
        newest = max(record.reports) if record.reports else 0
        received = ReportReceived
        if payload.seq < newest:
            record.late += 1
            received = ReportLate
        elif payload.seq > newest + 1:
            record.gaps += 1
            self.events.append(
                ReportGap(t_ns=t_ns, agent=agent, from_seq=newest, to_seq=payload.seq)
            )
        record.reports[payload.seq] = payload
        self.events.append(
            received(
                t_ns=t_ns, agent=agent, seq=payload.seq, h_i=payload.h_i, report_t_ns=payload.t_ns
            )
        )
        self.telemetry.append(ReportPoint(t_ns=payload.t_ns, agent=agent, h_i=payload.h_i))
        deferred = agent in self.deferred_passivation  # before this report's own decisions
        self._record(self.detector.on_report(agent, payload, self._view(self._shares)))
        if agent in self.threats:  # its newest state: the neighbours' detours decided again
            self._avoid(agent)
        if deferred:  # checked again with this report (a deferral made now waits for the next)
            self._recheck_passivation(agent)

    def _refused(self, mail: Mail, t_ns: int) -> None:
        """Evidence from the comms proxy: agents whose named bundle it refused (``Mail.lost``)."""
        for node in mail.lost:
            if node not in self._agent_nodes:
                continue  # the ground's own bundle (it is not evidence about an agent)
            self._evidence(keys.agent_id(node), t_ns, mail.tick, "refused_messages")

    def _evidence(self, agent: int, t_ns: int, tick: int, cause: str, proven: bool = False) -> None:
        """One refused message of ``agent`` (``cause``): counted, an event; the agent is faulty
        at the ``REFUSED_FAULTY_COUNT``-th (a healthy agent sends none), or at once when the
        message is a ``proven`` lie (a cumulative sum that fell; a claim beyond physics, typed a
        spurious report: ``alarms.INFLATED_CLAIM_CAUSES``). Never cleared."""
        record = self.records[agent]
        record.refused += 1
        self.events.append(
            MessageRefused(t_ns=t_ns, agent=agent, tick=tick, count=record.refused, cause=cause)
        )
        first = not record.identified
        if first and (proven or record.refused >= REFUSED_FAULTY_COUNT):
            record.identified = True
            self._record(self.detector.on_refused(agent, t_ns, cause, record.refused))

    def _view(self, shares: Sequence[tuple]) -> GroundView:
        """What the detector may read of the ground now (``ground.view``)."""
        return GroundView(
            tick=self.tick,
            reports=tuple(r.reports for r in self.records),
            shares=tuple(shares),
            map_cost=self.map.cost,
        )

    def _record(self, out: Detected) -> None:
        """Record what the detector produced: its events, then its telemetry; with
        ``[recovery] enabled``, the recovery each alarm event calls for right after it."""
        for ev in out.events:
            self.events.append(ev)
            if isinstance(ev, FdirEvent) and ev.agent is not None:
                if ev.kind == "alarm_raised":
                    self.alarmed.add(ev.agent)
                elif ev.kind == "alarm_cleared":
                    self.alarmed.discard(ev.agent)
            if self.recovery is not None and isinstance(ev, FdirEvent):
                for action in self._recover(ev):
                    self.events.append(action)
                    self.recovery_actions.append(action)
        self.telemetry += out.telemetry

    def _recover(self, ev: FdirEvent) -> list[RecoveryAction]:
        """Execute what the recovery planner decides for ``ev`` (``ground.recovery``): a
        quarantine on the ground's own map now and, by command, in every other agent's; a
        passivation or a navigation correction by command to the agent. Re-tasking and
        re-planning around an agent are decided and recorded only (``executed`` false) without
        ``[recovery] replan``; with it, they and a quarantine re-plan the others."""
        assert self.recovery is not None
        out = []
        for d in self.recovery.on_event(ev):
            executed, retracted, cids = self._execute(d)
            weight = self.map.quarantine_weight(d.agent) if d.action == APPLY else None
            out.append(
                _action(
                    d,
                    ev.t_ns,
                    d.action,
                    executed=executed,
                    retracted_information=retracted,
                    command_ids=cids,
                    weight=weight or 0.0,
                )
            )
        return out

    def _execute(self, d: Decision) -> tuple[bool, float, tuple[int, ...]]:
        """Carry out one decision: ``(executed, information retracted, command ids)``."""
        on = d.action == APPLY
        if d.action not in (APPLY, UNDO):
            return True, 0.0, ()  # recovered: the correction stays, nothing to send
        if d.policy is Recovery.QUARANTINE:
            gain = self._lie_factor(d.agent, d.evidence_t_ns, d.since_t_ns) if on else None
            weight = min(1.0, 1.0 / gain) if gain is not None and gain > 0 else 0.0
            retracted = self.map.quarantine(d.agent, d.since_t_ns, weight) if on else 0.0
            if on and gain is None:  # nothing to weigh it by yet: 0 until there is
                self.provisional_weight[d.agent] = d
            elif on:
                self._weighed(d, weight)
            if not on:
                self.provisional_weight.pop(d.agent, None)
                self.weighed.pop(d.agent, None)
                self.map.release(d.agent)
            args = QuarantineSource(source=d.agent, since_t_ns=d.since_t_ns, on=on, weight=weight)
            peers = [i for i in range(self.n_agents) if i != d.agent]
            cids = tuple(self.send_command(i, args) for i in peers)
            # with re-plans: its camera no longer counts for the ground, so the others are
            # re-planned around it (it keeps flying its plan, an obstacle), judged as a re-task's
            return True, retracted, cids + self._replan(d.agent, on, FLIES, False)
        if d.policy is Recovery.PASSIVATE:
            if on:  # its neighbours kept clear of where it is going, before the check
                self.threats[d.agent] = d
                self._avoid(d.agent)
            else:
                self.threats.pop(d.agent, None)
            if not on and d.agent in self.deferred_passivation:  # never passivated: nothing
                del self.deferred_passivation[d.agent]
                return True, 0.0, ()
            if on and self.check_passivation and not self._passivation_safe(d.agent):
                self.deferred_passivation[d.agent] = d  # re-checked at its next report
                return False, 0.0, ()
            return True, 0.0, self._passivate(d.agent, on)
        if d.policy is Recovery.NAV_UPLINK:
            windows = self.scenario.recovery.bias_windows
            estimate = (
                self.detector.position_residual_m(d.agent)
                if windows <= 1
                else self.detector.position_residual_m(d.agent, d.evidence_t_ns, windows)
            )
            if estimate is None:
                return False, 0.0, ()
            bias = self._nav_uplink(d.agent, estimate if on else None)
            return True, 0.0, (self.send_command(d.agent, NavCorrection(bias_lvlh_m=bias)),)
        if self.replanner is not None:  # re-task / re-plan around: the others re-planned
            # unless predicted worse than not. Neither left-out camera counts in the forecasts:
            # a re-tasked agent's data is not trusted, and a silent agent's camera works but
            # what it sees cannot reach the ground (the mission's product is the ground's map,
            # ``time_to_complete_ground_s``; counted, its camera made a re-plan around it look
            # needless). A passivated agent still reports: its camera counts (``_passivate``).
            cids = self._replan(d.agent, on, FLIES, False)
            return not self.replanner.declined, 0.0, cids
        return False, 0.0, ()  # re-task / re-plan around: recorded only without re-plans

    def _nav_uplink(
        self, agent: int, estimate: tuple[float, float, float] | None
    ) -> tuple[float, float, float]:
        """The navigation correction to send: with an ``estimate`` (apply), the one in force
        plus the estimate -- the residual is measured on reports already corrected, so it is
        what is left of the bias; ``None`` (undo), the correction before this uplink.

        An agent replaces its correction with each one it executes (``agents.recovery``), so a
        correction sent as the residual alone was wrong from the second on: an intermittent
        bias that ended left the agent's own correction as its error, the next alarm's uplink
        sent ``-b`` in place of ``b`` (the agent then off by ``+b`` again), and the alarm never
        cleared (``default.toml``, a nominal bias from 3,780 s for 3,000 s: a second
        ``nav_sensor`` alarm at 6,841 s, open at the end). Now that uplink sends ``b - b = 0``."""
        zero = (0.0, 0.0, 0.0)
        now = self.nav_correction_m.get(agent, zero)
        if estimate is None:
            bias = self.nav_before_m.pop(agent, zero)
        else:
            self.nav_before_m[agent] = now
            bias = (now[0] + estimate[0], now[1] + estimate[1], now[2] + estimate[2])
        self.nav_correction_m[agent] = bias
        return bias

    def _lie_factor(self, agent: int, since_t_ns: int, onset_t_ns: int) -> float | None:
        """By how much ``agent`` books its information from ``since_t_ns`` on (a quarantine's
        weight is ``min(1, 1/g)``): the largest of its reported over predicted information
        (``information_ratio``), the factor its claimed ranges say (``range_ratio``) and the
        factor its claimed images say against its own windows before the evidence's onset
        (``image_ratio``: a count liar, whose ranges are honest), or None with none (each
        needs two windows from the evidence on: until then the quarantine waits at weight 0,
        ``_reweigh``). The first rests on the shadow's prediction of what the camera gains,
        which close in can be off several times either way (suite case 2307: a x2.8
        consistent liar's read 1.4 at its alarm, so its quarantine kept half its lies, the
        ground 7 % optimistic); the second on the predicted mean range alone (2.86 there);
        the third on the agent's own healthy windows as its baseline. A liar of ``H_i`` alone
        (honest rows, ranges and counts) reads ~1 on all three: its rows keep their weight."""
        gains = [
            g
            for g in (
                self.detector.information_ratio(agent, since_t_ns),
                self.detector.range_ratio(agent, since_t_ns),
                self.detector.image_ratio(agent, since_t_ns, onset_t_ns),
            )
            if g is not None
        ]
        return max(gains) if gains else None

    def _reweigh(self, t_ns: int) -> None:
        """Quarantines applied with no evidence of the source's worth (an alarm from a refused
        claim: no report window since its evidence time) count its later information at 0
        until the detector can measure it (``information_ratio``: from its own shares when its
        reports are all refused); then at ``min(1, 1/g)`` like any other, on the ground's map
        and, by command, in every peer's (``InformationMap.quarantine`` only ever raises a
        weight, so a late copy of the first command cannot undo it). A ``recovery_action``
        ``reweigh`` records it. Without this a liar of ``H_i`` alone, proven at its first
        report, lost the swarm every honest row it shared (``short.toml``, a x3 liar from 0 s:
        the ground's final H 20.5 against 1.54 without recovery)."""
        for agent, d in sorted(self.provisional_weight.items()):
            gain = self._lie_factor(agent, d.evidence_t_ns, d.since_t_ns)
            if gain is None or gain <= 0.0:
                continue
            del self.provisional_weight[agent]
            weight = min(1.0, 1.0 / gain)
            self._weighed(d, weight)
            self._send_weight(d, t_ns, weight)

    def _send_weight(self, d: Decision, t_ns: int, weight: float) -> None:
        """Raise ``d``'s quarantine to ``weight`` on the ground's map and, by command, in every
        peer's; a ``recovery_action`` ``reweigh`` records it."""
        restored = -self.map.quarantine(d.agent, d.since_t_ns, weight)
        args = QuarantineSource(source=d.agent, since_t_ns=d.since_t_ns, on=True, weight=weight)
        cids = tuple(self.send_command(i, args) for i in range(self.n_agents) if i != d.agent)
        self._log_action(
            _action(
                d,
                t_ns,
                REWEIGH,
                executed=True,
                retracted_information=-restored,
                command_ids=cids,
                weight=weight,
            )
        )

    def _weighed(self, d: Decision, weight: float) -> None:
        """Note a quarantine weighed from ``n`` windows since its evidence (``_refine_weights``)."""
        self.weighed[d.agent] = (d, self.detector.windows_since(d.agent, d.evidence_t_ns), weight)

    def _refine_weights(self, t_ns: int) -> None:
        """Re-measure a quarantine's weight each time the windows since its evidence double
        (2, 4, 8, ... : at most ``log2`` re-measurements a run) and raise it when the new
        measurement, from all of them, says the source is worth more (by ``REWEIGH_STEP`` at
        least): on the ground's map and, by command, in every peer's (``recovery_action``
        ``reweigh``). The first weight comes from two windows, as noisy either way; a map only
        ever raises a weight (a late copy of an earlier command must not undo a later one),
        so a first weight too low -- honest information held back, the ground pessimistic --
        is corrected as the evidence grows, and one too high stays. Measured on suite case
        2415 (3 agents, 90 s windows): a liar of ``H_i`` alone (its rows honest) weighed 0.55
        from its first two windows (their information ratio read 1.8; 0.5 over the 50 windows
        to the end), the ground ended 21 % above its fault-free twin."""
        for agent, (d, measured, weight) in sorted(self.weighed.items()):
            n = self.detector.windows_since(agent, d.evidence_t_ns)
            if n < 2 * max(measured, 1) or agent in self.provisional_weight:
                continue
            gain = self._lie_factor(agent, d.evidence_t_ns, d.since_t_ns)
            new = min(1.0, 1.0 / gain) if gain is not None and gain > 0 else weight
            self.weighed[agent] = (d, n, max(weight, new))
            if new >= weight + REWEIGH_STEP:
                self._send_weight(d, t_ns, new)

    def _log_action(self, action: RecoveryAction) -> None:
        """An action taken outside an alarm event's handling (a re-weigh, a deferred
        passivation sent): an event and a row of the summary's ``recovery`` block."""
        self.events.append(action)
        self.recovery_actions.append(action)

    def _passivate(self, agent: int, on: bool) -> tuple[int, ...]:
        """Send the thrusters' state and re-plan the others around the agent (or with it)."""
        cids = (self.send_command(agent, Passivate(on=on)),)
        return cids + self._replan(agent, on, COAST, True)  # its camera still works

    def _avoid(self, threat: int) -> None:
        """Detours of the healthy agents around ``threat``'s predicted coast (from its newest
        reported state; ``planning.avoidance``, ``StationKeeper.avoid``): each agent not left
        alone by station keeping (``_no_keeping``: no alarm, not identified, quarantined or
        left out of the plan) whose coast comes within ``d_min + tolerance`` of it is sent a
        detour back onto its own PRO. Only where the ground flies a plan (a flight: the safe
        set is the plan's, ``[planning]``)."""
        coast = self._coast_state(threat)
        if self.keeper is None or coast is None or not self.scenario.recovery.avoid_collisions:
            return
        state, t_state = coast
        n = self.world.n_rad_s

        def path(t_s: np.ndarray) -> np.ndarray:
            return coast_positions_lvlh_m(state, t_state, n, t_s)

        skip = self._no_keeping() | set(self.threats)
        t_ns = self.tick * self.dt_ns
        for j in range(self.n_agents):
            if j in skip:
                continue
            self.events += self.keeper.avoid(
                j, threat, path, self.tick, t_ns, self.records[j].reports, self.send_command
            )

    def _coast_state(self, agent: int) -> tuple[np.ndarray, float] | None:
        """``(state (6,), t_s)``: the agent's newest reported navigation state."""
        newest = self.records[agent].newest
        if newest is None:
            return None
        state = np.array([*newest.nav_pos_lvlh_m, *newest.nav_vel_lvlh_mps])
        return state, newest.t_ns / 1e9

    def _reported_states(self, agent: int) -> list[tuple[np.ndarray, float]]:
        """``[(state (6,), t_s), ...]``: the agent's newest reported navigation states, oldest
        first (a re-plan's start, ``planning.replan.reported_start_lvlh``)."""
        reports = self.records[agent].reports
        return [
            (np.array([*r.nav_pos_lvlh_m, *r.nav_vel_lvlh_mps]), r.t_ns / 1e9)
            for r in (reports[s] for s in sorted(reports)[-START_FIT_REPORTS:])
        ]

    def _passivation_safe(self, agent: int) -> bool:
        """Whether the agent, passivated now, coasts clear of the others' planned trajectories
        over the planning horizon (``planning.replan``) -- or comes no closer to any of them
        than its own plan does (``worse_than_plan``: a PRO table that breaks the safe set is
        not the passivation's doing); records the check (``PassivationCheck``). A coast into
        the target's keep-out is not deferred for: the passivated agent's on-board guard
        escapes it (``planning.escape``). No report yet: nothing to check, safe."""
        coast = self._coast_state(agent)
        if coast is None:
            return True
        state, t_state = coast
        t0 = self.tick * self.dt_s
        t = t0 + np.linspace(0.0, self._check_horizon_s, 721)
        others = [i for i in range(self.n_agents) if i != agent]
        n = self.world.n_rad_s

        planned = np.stack([self.world.planned_positions_lvlh_m(float(x)) for x in t], 1)
        violations = worse_than_plan(  # only what the passivation makes worse than the plan
            passivation_violations(
                lambda ts: coast_positions_lvlh_m(state, t_state, n, ts),
                lambda ts: planned[others],
                t,
                self._safe,
            ),
            passivation_violations(
                lambda ts: planned[agent], lambda ts: planned[others], t, self._safe
            ),
        )
        # the keep-out is the passivated agent's own: its on-board guard escapes a coast into
        # it (``planning.escape``, docs/fdir.md "Escape burns"), while a deferral leaves the
        # faulty thrusters kicking (case 2402: deferred, kicked into the keep-out 55 s later)
        violations = [v for v in violations if v.kind != "keep_out"]
        if self.keeper is not None:  # a neighbour's detour is on its way: its conflict
            violations = [  # is the detour's (the flight follows once it is acked)
                v
                for v in violations
                if not (
                    v.kind == "separation"
                    and self.keeper.detouring(others[[a for a in v.agents if a != 0][0] - 1])
                )
            ]
        if violations:
            v = min(violations, key=lambda v: v.t_start_s)
            pair = [a for a in v.agents if a != 0]
            check = PassivationCheck(
                t_ns=self.tick * self.dt_ns,
                agent=agent,
                action="defer",
                violation=v.kind,
                other=others[pair[0] - 1] if pair else -1,
                t_worst_s=v.t_worst_s,
                worst_m=v.worst_m,
                limit_m=v.limit_m,
            )
        else:
            coast_pos = coast_positions_lvlh_m(state, t_state, n, t)
            check = PassivationCheck(
                t_ns=self.tick * self.dt_ns,
                agent=agent,
                action="passivate",
                violation="",
                other=-1,
                t_worst_s=0.0,
                worst_m=float(np.linalg.norm(coast_pos, axis=1).min()),
                limit_m=self._safe.keep_out_radius_m,
            )
        self.events.append(check)
        return not violations

    def _recheck_passivation(self, agent: int) -> None:
        """A deferred passivation, checked again at the agent's new report: sent once safe, and
        recorded then as a second ``apply`` of the same decision, ``executed`` with its
        commands (the first one, at the alarm, is ``executed`` false: deferred)."""
        d = self.deferred_passivation.get(agent)
        if d is None or not self._passivation_safe(agent):
            return
        del self.deferred_passivation[agent]
        cids = self._passivate(agent, True)
        self._log_action(_action(d, self.tick * self.dt_ns, APPLY, executed=True, command_ids=cids))

    def _replan(self, agent: int, exclude: bool, mode: str, observes: bool) -> tuple[int, ...]:
        """With ``[recovery] replan``: leave ``agent`` out of the plan (or put it back) and
        re-plan the others (``ground.replan``); returns the ``replan`` command ids."""
        if self.replanner is None:
            return ()
        before = self.commands.next_id
        t_ns = self.tick * self.dt_ns
        if exclude:
            events = self.replanner.exclude(
                agent,
                mode,
                self.tick,
                t_ns,
                self.send_command,
                coast_state=self._coast_state(agent),
                observes=observes,
            )
        else:
            events = self.replanner.include(agent, self.tick, t_ns, self.send_command)
        self.events += events
        return tuple(range(before, self.commands.next_id))

    def _no_keeping(self) -> set[int]:
        """The agents station keeping leaves alone: an open alarm, identified as faulty, left
        out of the plan (passivated, re-tasked, silent), quarantined, a deferred passivation,
        or a re-plan of theirs unacked."""
        skip = set(self.alarmed) | set(self.map.quarantined) | set(self.deferred_passivation)
        skip |= {i for i, r in enumerate(self.records) if r.identified}
        if self.replanner is not None:
            skip |= set(self.replanner.excluded)
            skip |= {p.agent for p in self.replanner.pending.values()}
        return skip

    def pop_shares(self) -> list[tuple]:
        """Information shares received this tick: ``(agent, epoch_tick, sources, rows)``."""
        shares, self._shares = self._shares, []
        return shares

    def summary(self) -> dict:
        """Summary fragment: per-agent report bookkeeping and the detector's output (and, with
        ``[recovery] enabled``, the recovery actions)."""
        out = self._summary()
        if self.recovery is not None:
            out["recovery"] = {
                "actions": [self._action_row(a) for a in self.recovery_actions],
                "quarantined": sorted(self.map.quarantined),
                **({"replan": self.replanner.summary()} if self.replanner is not None else {}),
            }
        if self.keeper is not None and self.scenario.planning.station_keeping_s > 0:
            out["station_keeping"] = self.keeper.summary()
        if self.keeper is not None and "recovery" in out:
            out["recovery"]["avoidance"] = self.keeper.avoidance_summary()
        return out

    def _action_row(self, a: RecoveryAction) -> dict:
        """A recovery action for the summary, with the delivery delay of its commands (the
        last ack's time minus the decision's; ``None`` while one is unacked)."""
        acked = [self.command_acked_t_ns.get(c) for c in a.command_ids]
        delay = (
            (max(t for t in acked if t is not None) - a.t_ns) / 1e9
            if acked and None not in acked
            else None
        )
        return {**a.as_dict(), "delivered": None not in acked, "delivery_delay_s": delay}

    def _summary(self) -> dict:
        return {
            "node": keys.GROUND,
            "ticks": self.tick,
            "h_ground_final": self.map.cost(),
            "time_to_complete_ground_s": self.completion.time_s,
            "agents": [
                {
                    "agent": i,
                    "reports_received": len(r.reports),
                    "duplicates": r.duplicates,
                    "late": r.late,
                    "gaps": r.gaps,
                    "share_duplicates": r.share_duplicates,
                    **({"refused_messages": r.refused} if r.refused else {}),
                }
                for i, r in enumerate(self.records)
            ],
            "detector": self.detector.summary(),
            "rejected": dict(sorted(self.rejected.items())),
            "rejected_from": {
                k: dict(sorted(v.items())) for k, v in sorted(self.rejected_from.items())
            },
            **({"commands": self.commands.summary()} if self.commands.next_id > 1 else {}),
        }


def _action(d: Decision, t_ns: int, action: str, **fields: object) -> RecoveryAction:
    """The ``recovery_action`` event of decision ``d`` taken at ``t_ns`` (``action``: apply,
    undo, recovered, reweigh; ``fields``: what was done, ``RecoveryAction``'s attributes)."""
    return RecoveryAction(
        t_ns=t_ns,
        agent=d.agent,
        type=d.type,
        policy=d.policy.value,
        action=action,
        evidence_t_s=d.evidence_t_ns / 1e9,
        since_t_s=d.since_t_ns / 1e9,
        **fields,  # type: ignore[arg-type]
    )
