"""One observer's onboard software, a sans-I/O state machine (docs/design.md#decomposition).

Each tick ``k`` the core needs its sensor frame (from the spacecraft's own sensors: the sim
publishes it on the agent's own key) and, when the frame says one comes (``rx_due``), its
radio receive bundle (from the comms proxy, which sends one only when it carries packets; no
bundle is no packet). ``step()`` then, in this order:

1. applies received radio packets: information shares are fused (max per source), acks prune the
   store-and-forward outbox;
2. at a consensus epoch (every ``consensus_interval_s``) freezes ``psi = V^2`` from its map;
3. accounts the camera measurement: ``dI = dt / sigma`` per POI seen, added to its map and to its
   contribution ``H_i = sum phi psi dI`` (paper eq. "decomposed_cost");
4. picks the next pointing target: max ``phi V`` among POIs visible from its navigation position,
   holding the current target within ``[sensor] target_switch_ratio`` (pointing hysteresis);
5. every ``report_interval_s`` files a cumulative report; transmits the outbox (the reports
   not yet acked) when it believes the ground is in range (its navigation position within
   ``comms.radius_m`` of the ground antenna) -- at report ticks, on re-entering range
   (store-and-forward) and at the window's retry ticks after a report tick
   (``swarm_fdir.scenario.report_retry_ticks``, from ``fdir.report_retries``: automatic
   repeat request; a lossless link acks before the first retry);
6. at a consensus epoch broadcasts its information map to every agent and the ground -- the
   snapshot taken when ``psi`` was frozen (before this tick's measurement), so a receiver can
   reproduce the sender's ``psi`` exactly; the ground's copy of the latest share is re-sent at
   the epoch's retry ticks (``share_retry_ticks``) while the ground has not acked it.

It returns what to publish: its ``AgentStep`` to the sim (the pointing command and how many
packets it transmitted; also its barrier signal) and, only at a tick with packets, its
``TxBundle`` to the comms proxy on its own ``agent_tx`` key (docs/protocol.md: the comms proxy
takes part only in the ticks that carry radio traffic).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.agents import recovery as _recovery_handlers  # noqa: F401  (registers them)
from swarm_fdir.agents.commands import CommandLog
from swarm_fdir.agents.recovery import build_guard, guard_step
from swarm_fdir.inspection.infomap import ContributionTracker, InformationMap
from swarm_fdir.inspection.pointing import (
    CandidateCache,
    CommandDelay,
    angle_between_one,
    angle_between_rad,
    candidate_refresh_ticks,
    pointing_command,
    slew_one,
    slew_towards,
)
from swarm_fdir.inspection.vectors import as_vec, norm, row_norms
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario, report_retry_ticks, share_retry_ticks
from swarm_fdir.scenario.digest import chain_anchor
from swarm_fdir.wire import keys
from swarm_fdir.wire.claims import claim_limits
from swarm_fdir.wire.commands import FlyPlan
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.lockstep import (
    TickInbox,
    accept_stop,
    agent_rx_budget_bytes,
    hold,
    sensor_budget_bytes,
)
from swarm_fdir.wire.schema import (
    Ack,
    AgentStep,
    Command,
    InfoShare,
    Message,
    Packet,
    Report,
    RxBundle,
    SensorFrame,
    Stop,
    TxBundle,
    digest,
    packet_problem,
    vec3,
)
from swarm_fdir.wire.telemetry import AgentCost, PlannedPro, Telemetry

MAX_OUTBOX = 256
"""Reports kept for store-and-forward; the oldest are dropped beyond this (cumulative values make
the newest one enough to cover a gap, at coarser resolution)."""


@dataclass
class AgentStats:
    """Counters for the summary."""

    reports_filed: int = 0
    report_transmissions: int = 0
    shares_sent: int = 0
    share_retransmissions: int = 0
    shares_fused: int = 0
    acks_received: int = 0
    rejected: dict[str, int] = field(default_factory=dict)


class AgentCore:
    """Onboard software of agent ``agent_id``.

    Args:
        scenario: the public scenario (no fault plan).
        world: the shared model built from it.
        agent_id: this agent's id.
    """

    def __init__(self, scenario: Scenario, world: World, agent_id: int) -> None:
        self.agent_id = agent_id
        self.node = keys.agent_node(agent_id)
        self.world = world
        self.dt_s = scenario.time.dt_s
        self.dt_ns = scenario.time.dt_ns
        self.n_ticks = scenario.time.n_ticks
        self.n_agents = scenario.agents.count
        # the same physics bounds on claims at the ground and every neighbour (``wire.claims``)
        self.limits = claim_limits(scenario, world.pois.count, float(world.pois.importance.max()))
        self.report_every = round(scenario.fdir.report_interval_s / self.dt_s)
        self.consensus_every = round(scenario.fdir.consensus_interval_s / self.dt_s)
        self.retry_offsets = frozenset(report_retry_ticks(scenario))
        self.share_retry_offsets = frozenset(share_retry_ticks(scenario))
        self.unacked_share: InfoShare | None = None  # the latest share, until the ground acks it
        self.share_tick = 0
        self.comms_radius_m = scenario.comms.radius_m
        self._ground_pos = as_vec(world.ground_pos_lvlh_m)
        self.map = InformationMap(
            world.pois.importance,
            scenario.target.prior_variance,
            self.n_agents,
            keep_history=scenario.recovery.enabled,  # a quarantine command retracts from it
        )
        self.tracker = ContributionTracker(world.pois.importance, self.map.information)
        self.reported_h_i = 0.0
        self.n_obs = 0
        self._count_carry = 0.0  # a count liar's booked images not yet whole (sim/faults.py)
        self.gain_sum = 0.0
        self.range_sum_m = 0.0
        self.nav_range_sum_m = 0.0
        self.inv_range_sq_sum = 0.0
        self.pointing_err_sum_rad = 0.0
        self.max_slew_rad = scenario.sensor.slew_rate_rad_s * self.dt_s
        # the command driving the next slew: the one computed actuation_latency_ticks ago (None
        # while the actuator holds the sim's initial command, which the agent does not track)
        self.actuator = CommandDelay(scenario.sensor.actuation_latency_ticks)
        self.last_command: np.ndarray | None = None
        self.last_boresight: tuple[float, float, float] | None = None  # measured, as received
        self.outbox: dict[int, Report] = {}
        self.fused_since_share: list[tuple[int, int]] = []  # (sender, epoch tick), see Report
        self.next_report_seq = 1
        self.share_seq = 0
        self.believed_in_range = False
        self.tick = 0
        self.stopped = False
        self.stats = AgentStats()
        self.passivated = False  # thrusters off (an orbit actuator's recovery command sets it)
        # a passivated agent's escape burn (its keep-out guard, ``agents.recovery``):
        # (the tick it fires at, dv)
        self.escape: tuple[int, tuple[float, float, float]] | None = None
        self.nav_correction_m: tuple[float, float, float] | None = None  # ground's bias estimate
        self.candidates = CandidateCache(world.visibility, candidate_refresh_ticks(self.dt_s))
        self.target_poi = -1  # the pointing target held (hysteresis), -1 before the first
        self.switch_ratio = scenario.sensor.target_switch_ratio
        # ``digest`` of the sensor frame of the last tick stepped (before tick 0: the anchor)
        self.sensor_digest = chain_anchor(scenario)
        self.used_prev_digest = 0  # the ``prev_digest`` of the frame of the last tick stepped
        n_pois, n_ticks = world.pois.count, scenario.time.n_ticks
        rx_budget = agent_rx_budget_bytes(scenario.agents.count, n_pois, n_ticks)
        self._inputs = TickInbox(budgets={"sensor": sensor_budget_bytes(n_pois), "rx": rx_budget})
        self.commands = CommandLog(agent_id)  # ground commands: executed once, every copy acked
        self.command_ack_seq = 0
        self.plan: FlyPlan | None = None  # the ground's plan, once a ``fly_plan`` command came
        self.plan_version = 0  # the plan in force: 0 the first, a ``replan`` command's later
        # the step of tick k drives the actuators at tick k + 1 + L (the sim's slew rule)
        self.burn_lead_ticks = 1 + scenario.sensor.actuation_latency_ticks
        self.guard = build_guard(scenario, world, agent_id)  # None: recovery or its check off
        self.escapes: list[dict] = []  # the guard's decisions (``escape_burn``/``_declined``)
        self.events: list[RunEvent] = []
        self.telemetry: list[Telemetry] = []

    # ------------------------------------------------------------------ inputs
    def subscriptions(self) -> list[Topic]:
        """Logical topics this core consumes."""
        return [Topic("sensor", self.agent_id), Topic("rx", self.node), Topic("control")]

    def _chained(self, frame: SensorFrame) -> str | None:
        """Why ``frame`` cannot be the sim's next sensor frame to this agent, or None: ``early``
        (the sim sends the frame of a tick only after this agent's step of the tick before) or
        ``replayed`` (it does not name the frame this agent answered last: one of another run).
        A frame of the tick just stepped is ``replayed`` too unless it continues the chain as the
        frame used did (then the inbox calls it a ``duplicate`` or a ``conflict``); an older tick
        is left to the inbox (``stale``)."""
        if frame.tick > self.tick:
            return "early"
        if frame.tick == self.tick:
            want = self.sensor_digest
        elif frame.tick == self.tick - 1:
            want = self.used_prev_digest
        else:
            return None
        return None if frame.prev_digest == want else "replayed"

    def publishes(self) -> list[Topic]:
        """Logical topics this core publishes on."""
        return [Topic("agent_tx", self.agent_id), Topic("step", self.agent_id)]

    def accept(self, msg: Message) -> None:
        """Hold one decoded input message for its tick (checked against the scenario first)."""
        if isinstance(msg, Stop):
            accept_stop(self, msg)
            return
        if isinstance(msg, SensorFrame) and msg.agent == self.agent_id and msg.src == keys.SIM:
            slot = "sensor"
        elif isinstance(msg, RxBundle) and msg.dst == self.node and msg.src == keys.COMMS:
            slot = "rx"
        else:
            self.reject("unexpected_message")
            return
        check = (lambda: self._chained(msg)) if isinstance(msg, SensorFrame) else None
        hold(self, self._inputs, msg, (msg.tick, slot, self.tick), self.node, check)

    @property
    def rejected(self) -> dict[str, int]:
        """Rejected inputs by reason."""
        return self.stats.rejected

    def reject(self, reason: str) -> None:
        """Count an input rejected by the shell or by ``accept``."""
        self.stats.rejected[reason] = self.stats.rejected.get(reason, 0) + 1

    def ready(self) -> bool:
        """True when the current tick's sensor frame is here, and its rx bundle if one is due."""
        sensor = self._inputs.get(self.tick, "sensor")
        if not isinstance(sensor, SensorFrame):
            return False
        return not sensor.rx_due or self._inputs.has(self.tick, "rx")

    # ------------------------------------------------------------------ tick
    def step(self) -> list[tuple[Topic, Message]]:
        """Run the current tick (requires ``ready()``); returns ``(topic, message)`` to publish."""
        sensor = self._inputs.pop(self.tick, "sensor")
        rx = self._inputs.pop(self.tick, "rx")
        assert isinstance(sensor, SensorFrame)
        received = sensor  # the frame as the sim sent it: the chain names it, not a corrected copy
        if self.nav_correction_m is not None:  # recovery of a navigation bias (nav_correction)
            (x, y, z), (bx, by, bz) = sensor.nav_pos_lvlh_m, self.nav_correction_m
            sensor = dataclasses.replace(sensor, nav_pos_lvlh_m=(x - bx, y - by, z - bz))
        if rx is not None and not sensor.rx_due:
            self.reject("unexpected_message")  # a bundle the comms proxy did not announce
            rx = None
        self._inputs.drop_before(self.tick + 1)
        k, t_ns = self.tick, sensor.t_ns
        if isinstance(rx, RxBundle):
            self._apply_radio(rx)
        if self.guard is not None and (self.passivated or self.guard.since_tick is not None):
            nav = np.array([*sensor.nav_pos_lvlh_m, *sensor.nav_vel_lvlh_mps])
            escape, events = guard_step(self.guard, self.agent_id, self.passivated, nav, k, t_ns)
            self.escape = escape if escape is not None else self.escape
            self.events += events
            self.escapes += [e.as_dict() for e in events]  # the summary's rows
        epoch = k % self.consensus_every == 0 and k > 0
        if epoch:
            # psi and the shared map are the same snapshot, so the ground can reproduce psi exactly
            self.tracker.new_epoch(self.map.information)
            snapshot = self.map.gains.copy()
            self.fused_since_share = []  # the own share carries them from now on
        self._account_measurement(sensor)
        command, target = self._pointing(sensor)
        self.last_command = self.actuator.push(command)
        packets: list[Packet] = []
        if sensor.tx_enabled:
            packets += self._reports(sensor, target, k, t_ns)
            if epoch:
                packets += self._shares(t_ns, snapshot)
                self.share_tick = k
            elif (
                self.unacked_share is not None
                and self.believed_in_range
                and (k - self.share_tick) in self.share_retry_offsets
            ):
                self.stats.share_retransmissions += 1
                packets.append(Packet(src=self.node, dst=keys.GROUND, payload=self.unacked_share))
        elif k % self.report_every == 0 and k > 0:
            self._file_report(sensor, target, t_ns)  # files, but the transmitter is dead
        if sensor.tx_enabled:
            ack = self.commands.ack(self.node, self.command_ack_seq + 1, t_ns)
            if ack is not None:  # every copy received is acked at once (the ground re-sends)
                self.command_ack_seq += 1
                packets.append(Packet(src=self.node, dst=keys.GROUND, payload=ack))
        self.telemetry.append(
            AgentCost(t_ns=t_ns, h_i=self.tracker.h_i, h_i_reported=self.reported_h_i)
        )
        self.tick += 1
        self.used_prev_digest = received.prev_digest
        self.sensor_digest = digest(received)  # the next frame names it (``_chained``)
        tx = TxBundle(src=self.node, seq=k, t_ns=t_ns, tick=k, packets=tuple(packets))
        out = AgentStep(
            src=self.node,
            seq=k,
            t_ns=t_ns,
            tick=k,
            agent=self.agent_id,
            boresight_cmd_lvlh=vec3(command),
            target_poi=int(target),
            n_packets=len(packets),
            tx_digest=digest(tx) if packets else 0,  # the sim's frame names it to comms
            passivated=self.passivated and not self._escaping(k),
            dv_cmd_lvlh_mps=self._planned_impulse(k),
            sensor_digest=self.sensor_digest,  # the frame it answers (a replay names another)
        )
        if not packets:  # the step says so: the comms proxy waits for no bundle of this tick
            return [(Topic("step", self.agent_id), out)]
        return [(Topic("agent_tx", self.agent_id), tx), (Topic("step", self.agent_id), out)]

    def _apply_radio(self, rx: RxBundle) -> None:
        for packet in sorted(rx.packets, key=lambda p: (p.src, p.payload.KIND, p.payload.seq)):
            payload = packet.payload
            problem = packet_problem(packet, packet.src, self.limits)
            if problem is None and packet.dst not in (self.node, "*"):
                problem = "bad_destination"
            if problem is not None:
                self.reject(problem)  # acks only from the ground, shares only about oneself
                continue
            if isinstance(payload, InfoShare):
                key = (payload.agent, round(payload.t_ns / self.dt_ns))
                if key not in self.fused_since_share:  # the report names it (schema.Report)
                    self.fused_since_share.append(key)
                self.stats.shares_fused += self.map.fuse(
                    tuple(s for s in payload.sources if s != self.agent_id),
                    np.array(
                        [
                            r
                            for s, r in zip(payload.sources, payload.gains, strict=True)
                            if s != self.agent_id
                        ]
                    ).reshape(-1, self.map.gains.shape[1]),
                    payload.t_ns,
                )
            elif isinstance(payload, Command) and payload.agent == self.agent_id:
                before = self.plan
                self.events += self.commands.receive(payload, self, rx.tick, rx.t_ns)
                if self.plan is not None and self.plan is not before:  # for the viewer
                    self.telemetry.append(
                        PlannedPro(t_ns=rx.t_ns, agent=self.agent_id, pro=self.plan.pro)
                    )
            elif isinstance(payload, Ack) and payload.agent == self.agent_id:
                self.stats.acks_received += 1
                for seq in payload.acked:
                    self.outbox.pop(seq, None)
                if self.unacked_share is not None and self.unacked_share.seq in payload.shares:
                    self.unacked_share = None
            else:
                self.reject("unexpected_packet")

    def _escaping(self, k: int) -> bool:
        """Whether this step fires the passivated agent's escape burn (its thrusters on for
        that one tick: ``agents.recovery.guard_step``, ``planning.escape``)."""
        return self.escape is not None and self.escape[0] == k + self.burn_lead_ticks

    def _planned_impulse(self, k: int) -> tuple[float, float, float]:
        """The plan's impulse this step fires (at tick ``k + burn_lead_ticks``), or zero; a
        passivated agent fires only its escape burn."""
        plan = self.plan
        if self.passivated and self._escaping(k):
            assert self.escape is not None
            return self.escape[1]
        if plan is None or self.passivated:  # thrusters off (recovery): no burn is fired
            return (0.0, 0.0, 0.0)
        fire = k + self.burn_lead_ticks
        for tick, dv in zip(plan.burn_ticks, plan.dv_lvlh_mps, strict=True):
            if tick == fire:
                return dv
        return (0.0, 0.0, 0.0)

    def _account_measurement(self, sensor: SensorFrame) -> None:
        n_pois = self.world.pois.count
        idx = sensor.poi_idx
        if idx.size and idx.max() >= n_pois:
            self.reject("poi_index_out_of_range")
            return
        delta = np.zeros(n_pois)
        booked = sensor.booked_gain  # 1 unless the agent is a consistent liar (sim/faults.py)
        counts = sensor.count_gain  # 1 unless the agent inflates its observation counts
        if counts != 1.0:  # each image booked `counts` times: information and sums alike
            booked *= counts
        rate = sensor.dt_s / sensor.sigma if booked == 1.0 else booked * sensor.dt_s / sensor.sigma
        if idx.size < 2 or bool((idx[1:] > idx[:-1]).all()):
            delta[idx] = rate  # distinct indices: 0 + x == x, as add.at
        else:
            np.add.at(delta, idx, rate)
        self.map.add(self.agent_id, delta)
        inc = self.tracker.add(delta)
        self.reported_h_i += sensor.report_gain * inc
        if counts == 1.0:
            self.n_obs += int(idx.size)
        else:
            self._count_carry += counts * idx.size
            whole = math.floor(self._count_carry)
            self.n_obs += whole
            self._count_carry -= whole
        self.gain_sum += float(delta.sum())
        nav = np.asarray(sensor.nav_pos_lvlh_m)
        nav_ranges = row_norms(self.world.pois.pos_body_m[idx] - nav)
        if booked == 1.0:
            self.range_sum_m += float(sensor.range_m.sum())
            self.inv_range_sq_sum += float((1.0 / sensor.range_m**2).sum())
            self.nav_range_sum_m += float(nav_ranges.sum())
        elif counts != 1.0:  # the count liar: each image `counts` times at its own range
            self.range_sum_m += float(sensor.range_m.sum()) * counts
            self.inv_range_sq_sum += float((1.0 / sensor.range_m**2).sum()) * booked
            self.nav_range_sum_m += float(nav_ranges.sum()) * counts
        else:  # the liar books its images as if taken at d / sqrt(booked): dI = booked dt / (k d^2)
            shrink = 1.0 / np.sqrt(booked)
            self.range_sum_m += float(sensor.range_m.sum()) * shrink
            self.inv_range_sq_sum += float((1.0 / sensor.range_m**2).sum()) * booked
            self.nav_range_sum_m += float(nav_ranges.sum()) * shrink
        boresight = sensor.boresight_lvlh
        if self.last_command is not None and self.last_boresight is not None:
            self.pointing_err_sum_rad += self.tracking_error_rad(boresight)
        self.last_boresight = boresight

    def tracking_error_rad(self, boresight: np.ndarray | tuple[float, float, float]) -> float:
        """Angle between the attitude and where a healthy, slew-rate-limited actuator puts it.

        The expected attitude is the previous attitude slewed towards the last command by at most
        ``slew_rate * dt`` (``inspection.pointing.slew_towards``, the model the sim's actuator
        follows; the command is the one computed ``actuation_latency_ticks`` before it,
        ``pointing.CommandDelay``: 0 until the actuator applies one of the agent's own), so a healthy agent reads ~0 even while it slews to a far target; a pointing
        actuator fault shows as its error. (The raw angle to the command, used before, grows to
        tens of degrees during long slews and raised false alarms with many agents.)
        """
        if self.last_boresight is None or self.last_command is None:
            return 0.0
        last, command = as_vec(self.last_boresight), as_vec(self.last_command)
        expected = slew_one(last, command, self.max_slew_rad)  # in floats: 3-vectors
        if expected is None:  # antiparallel: the array version picks the fallback axis
            fallback = slew_towards(np.array(last), np.array(command), self.max_slew_rad)[0]
            return float(angle_between_rad(np.array(as_vec(boresight)), fallback))
        return angle_between_one(as_vec(boresight), expected)

    def _pointing(self, sensor: SensorFrame) -> tuple[np.ndarray, int]:
        pos = np.asarray(sensor.nav_pos_lvlh_m)[None, :]
        candidates = self.candidates.get(pos, sensor.tick)
        command, target = pointing_command(
            pos,
            self.world.pois.importance,
            self.map.variance(),
            candidates,
            self.world.pois.pos_body_m,
            np.array([self.target_poi]),
            self.switch_ratio,
        )
        self.target_poi = int(target[0])
        return command[0], self.target_poi

    def _file_report(self, sensor: SensorFrame, target: int, t_ns: int) -> Report:
        report = Report(
            src=self.node,
            seq=self.next_report_seq,
            t_ns=t_ns,
            agent=self.agent_id,
            # invalid messages (fault injection): what a corrupted onboard computer sends
            h_i=self.reported_h_i if sensor.report_valid else math.nan,
            n_obs=self.n_obs,
            gain_sum=self.gain_sum,
            range_sum_m=self.range_sum_m,
            nav_range_sum_m=self.nav_range_sum_m,
            inv_range_sq_sum=self.inv_range_sq_sum,
            pointing_err_sum_rad=self.pointing_err_sum_rad,
            nav_pos_lvlh_m=sensor.nav_pos_lvlh_m,
            nav_vel_lvlh_mps=sensor.nav_vel_lvlh_mps,
            boresight_lvlh=sensor.boresight_lvlh,
            target_poi=target,
            epoch=self.tracker.epoch,
            fused_shares=tuple(v for pair in self.fused_since_share for v in pair),
        )
        self.next_report_seq += 1
        self.outbox[report.seq] = report
        while len(self.outbox) > MAX_OUTBOX:
            self.outbox.pop(min(self.outbox))
        self.stats.reports_filed += 1
        return report

    def _reports(self, sensor: SensorFrame, target: int, k: int, t_ns: int) -> list[Packet]:
        report_tick = k % self.report_every == 0 and k > 0
        if report_tick:
            self._file_report(sensor, target, t_ns)
        (x, y, z), (gx, gy, gz) = sensor.nav_pos_lvlh_m, self._ground_pos
        in_range = norm((x - gx, y - gy, z - gz)) <= self.comms_radius_m  # = np.linalg.norm
        reentered = in_range and not self.believed_in_range
        self.believed_in_range = in_range
        retry = k > self.report_every and (k % self.report_every) in self.retry_offsets
        if not (in_range and self.outbox and (report_tick or reentered or retry)):
            return []
        self.stats.report_transmissions += len(self.outbox)
        return [
            Packet(src=self.node, dst=keys.GROUND, payload=self.outbox[seq])
            for seq in sorted(self.outbox)
        ]

    def _shares(self, t_ns: int, gains: np.ndarray) -> list[Packet]:
        self.share_seq += 1
        sources = tuple(range(self.n_agents))
        share = InfoShare(
            src=self.node,
            seq=self.share_seq,
            t_ns=t_ns,
            agent=self.agent_id,
            sources=sources,
            gains=gains,
        )
        self.stats.shares_sent += 1
        self.unacked_share = share  # supersedes an older one: the map is cumulative
        return [
            Packet(src=self.node, dst="*", payload=share),
            Packet(src=self.node, dst=keys.GROUND, payload=share),
        ]

    # ------------------------------------------------------------------ outputs
    def summary(self) -> dict:
        """Summary fragment of this agent (merged by the launcher)."""
        return {
            "node": self.node,
            "agent": self.agent_id,
            "ticks": self.tick,
            "h_i": self.tracker.h_i,
            "reported_h_i": self.reported_h_i,
            "reports_sent": self.stats.reports_filed,
            "report_transmissions": self.stats.report_transmissions,
            "shares_sent": self.stats.shares_sent,
            "share_retransmissions": self.stats.share_retransmissions,
            "shares_fused": self.stats.shares_fused,
            "acks_received": self.stats.acks_received,
            "outbox_left": len(self.outbox),
            "rejected": dict(sorted(self.stats.rejected.items())),
            **self._command_summary(),
            **({"escapes": list(self.escapes)} if self.escapes else {}),
        }

    def _command_summary(self) -> dict:
        """The command counters, only for an agent that got commands (a run without any
        keeps the summary it always had)."""
        log = self.commands
        if not log.executed:
            return {}
        return {
            "commands_executed": len(log.executed) - log.refused,
            "command_duplicates": log.duplicates,
            "commands_refused": log.refused,
        }
