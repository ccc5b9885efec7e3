"""The simulator as a sans-I/O state machine: clock master, truth, sensors, fault plan.

Tick ``k`` (time ``t_k = k dt``) needs, for ``k > 0``, the ``AgentStep(k-1)`` of every live
agent, the ground's ``TxBundle(k-1)`` if the ground got a bundle at ``k-1`` (listed in
``Mail(k-1)``; always at tick 0), and -- only at a mail tick (``lockstep.mail_tick``: a ground
sync tick, or one that delivers the radio traffic of ``k - 1 - latency``) -- the comms proxy's
``Mail(k)`` (the barrier, docs/design.md#protocol and ``docs/protocol.md``: each is its sender's
"tick done" signal; the mail says which nodes receive a radio bundle at ``k``; at the other
ticks nobody does, known without asking). Once the agents' and the ground's part of the barrier
of ``k - 1`` is in, the sim closes ``Frame(k-1)`` (truth of ``k - 1``, who transmitted, whether
the sim waits for ``Mail(k)``) and holds it; at a mail tick it first publishes every frame held
(a step of its own: the comms proxy steps the quiet ticks in a burst), then waits. Then:

1. truth: propagate every spacecraft to ``t_k`` (``orbit.dynamics``), apply orbit-actuator
   impulses; attitude follows the command of ``AgentStep(k - 1 - L)`` under the slew-rate limit
   (``L`` = ``sensor.actuation_latency_ticks``, default 0; ``pointing.CommandDelay``), plus the
   pointing-actuator error when that fault acts;
2. sensors: the camera measurement from the true pose (ray-cast visibility, ``sigma = k mult d^2``
   with the inspection-sensor multiplier; the *reported* sigma carries the camera's calibration
   error, ``sensor.sigma_calibration_noise``), the navigation solution (truth + white noise of
   ``nav_noise_m`` + the nav-sensor bias), the measured attitude (truth + white knowledge noise of
   ``sensor.attitude_noise_deg``);
3. publishes each live agent's ``SensorFrame(k)`` on that agent's own key, whose ``rx_due``
   says whether a radio bundle comes for it at ``k``; the positions of the live agents go into
   ``Frame(k)``, closed at the next barrier (above).

With an actuation latency ``L >= 1`` the truth and sensors of tick ``k`` need only the commands
of ``k - 1 - L``, in the sim since ``Frame(k - 1 - L)`` closed: :meth:`prepare` computes tick
``k`` as soon as ``SensorFrame(k - 1)`` is out, while the agents decide tick ``k - 1`` (the sim
and the agents' processes work at the same time; the messages and their order are unchanged).

After the last tick's barrier it publishes ``Stop``. The truth cost ``H`` of every measurement
actually made is tracked here (the recording's ``H``).
"""

from __future__ import annotations

import numpy as np

from swarm_fdir.inspection.orbits import circular_chief_state_eci
from swarm_fdir.inspection.pointing import CommandDelay, slew_towards
from swarm_fdir.inspection.vectors import norm
from swarm_fdir.inspection.visibility import Visibility
from swarm_fdir.inspection.world import SEED_SIM, World, component_seed
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.digest import chain_anchor
from swarm_fdir.scenario.views import completion_h, keep_out_radius_m, start_states_lvlh
from swarm_fdir.sim.dynamics import TruthPropagator
from swarm_fdir.sim.faults import FaultPlan, NavMarkov, SensorKnowledge
from swarm_fdir.sim.maneuvers import ManeuverApplied, MissionTruth, perturbed_impulse
from swarm_fdir.wire import keys
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.lockstep import TickInbox, hold, mail_tick
from swarm_fdir.wire.ports import CoreOutputs
from swarm_fdir.wire.schema import (
    AgentStep,
    Frame,
    Limits,
    Mail,
    Message,
    Roster,
    SensorFrame,
    Stop,
    TxBundle,
    digest,
    replaced,
    vec3,
)
from swarm_fdir.wire.telemetry import ManeuverSample, TruthSample


class ProcessLost(RunEvent, kind="process_lost"):
    """A node's process died or timed out (an agent leaves the barrier; comms or ground abort)."""

    node: str
    reason: str


class RunComplete(RunEvent, kind="run_complete"):
    """The sim ran every tick (``ticks``) and stops the run."""

    ticks: int


class FaultInjected(RunEvent, kind="fault_injected"):
    """A fault of the plan started on ``agent`` (the truth: ``truth`` is always true)."""

    agent: int
    type: str
    magnitude: float
    truth: bool = True


class ScenarioMismatch(RunEvent, kind="scenario_mismatch"):
    """A node loaded another scenario than the sim's (``detail`` names the sections)."""

    detail: str


class SimCore(CoreOutputs):
    """Clock master and truth for a full scenario (with its fault plan)."""

    def __init__(self, scenario: Scenario, world: World) -> None:
        super().__init__()
        self.scenario = scenario
        self.world = world
        self.n_agents = scenario.agents.count
        self.dt_s = scenario.time.dt_s
        self.dt_ns = scenario.time.dt_ns
        self.n_ticks = scenario.time.n_ticks
        self.variance_coeff = scenario.sensor.variance_coeff
        self.nav_noise_m = scenario.sensor.nav_noise_m
        self.max_slew_rad = scenario.sensor.slew_rate_rad_s * self.dt_s
        sim_seed = component_seed(scenario.seed, SEED_SIM)
        nav_seed, fault_seed = sim_seed.spawn(2)
        self.nav_rngs = [np.random.default_rng(s) for s in nav_seed.spawn(self.n_agents)]
        (knowledge_seed,) = sim_seed.spawn(1)  # a third child: the first two streams unchanged
        self.knowledge = SensorKnowledge(
            knowledge_seed,
            self.n_agents,
            attitude_noise_rad=scenario.sensor.attitude_noise_rad,
            sigma_calibration_noise=scenario.sensor.sigma_calibration_noise,
        )
        (exec_seed,) = sim_seed.spawn(1)  # a fourth child: the maneuvers' execution error
        self.exec_rngs = [np.random.default_rng(s) for s in exec_seed.spawn(self.n_agents)]
        self.nav_markov: NavMarkov | None = None
        if scenario.sensor.nav_gm_sigma_m > 0.0:
            (markov_seed,) = sim_seed.spawn(1)  # a fifth child, after the maneuvers' fourth
            self.nav_markov = NavMarkov(
                markov_seed,
                self.n_agents,
                sigma_m=scenario.sensor.nav_gm_sigma_m,
                tau_s=scenario.sensor.nav_gm_tau_s,
                dt_s=self.dt_s,
            )
        self.faults = FaultPlan(scenario.faults, fault_seed, self.dt_s)
        self._fault_seed = fault_seed.entropy, fault_seed.spawn_key  # for replan_faults
        chief = circular_chief_state_eci(scenario.orbit.altitude_m, scenario.orbit.inclination_rad)
        rel0 = start_states_lvlh(scenario, world)  # on the PROs unless a deployment start
        planning = scenario.planning
        self.mission = MissionTruth(
            n_agents=self.n_agents,
            keep_out_m=keep_out_radius_m(scenario, world),
            min_separation_m=planning.min_separation_m,
            completion_h=completion_h(scenario, world),
            # fixed PROs: counts only (their stored events digests predate the events)
            report_events=planning.pros != "fixed",
        )
        self._burns: dict[int, dict[int, tuple[float, float, float]]] = {}  # tick -> agent -> dv
        self._due_burns: dict[int, tuple[float, float, float]] = {}
        self.truth = TruthPropagator(scenario.orbit.dynamics, chief, rel0)
        pos = rel0[:, :3]
        self.boresight_ctrl = -pos / np.linalg.norm(pos, axis=1, keepdims=True)
        self.command = self.boresight_ctrl.copy()
        self.information = np.full(world.pois.count, 1.0 / scenario.target.prior_variance)
        self.live = list(range(self.n_agents))
        self.lost: dict[int, float] = {}
        self.tick = 0
        self.finished = False
        self.aborted: str | None = None
        self.limits = Limits(n_agents=self.n_agents, n_pois=world.pois.count)
        self._inbox = TickInbox()  # ("act", i), ("done",), ("mail",): the barrier's tick, next
        # the digests of the sensor frames sent of the last ticks, by (tick, agent): the next
        # frame names it (``SensorFrame.prev_digest``), a step the one it answers
        self._sensor_digests: dict[tuple[int, int], int] = {}
        self.chain_anchor = chain_anchor(scenario)  # the chain's start (tick 0's prev_digest)
        self.outbox: list[tuple[Topic, Message]] = []  # a roster after a drop (the shell sends)
        self._prepared: tuple | None = None  # tick k computed ahead of the mail (prepare())
        self._ground_due = False  # the ground got a bundle at the previous tick (none at 0)
        self.latency_ticks = scenario.comms.latency_ticks
        self.actuator = CommandDelay(scenario.sensor.actuation_latency_ticks)  # the slew rule
        self._commands: dict[int, dict[int, tuple]] = {}  # tick -> agent -> its step's command
        self._passivating: dict[int, frozenset[int]] = {}  # tick -> agents whose step passivates
        self.passivated: set[int] = set()  # thrusters off: the fault's impulses stop (recovery)
        self._truth_prev: tuple | None = None  # (tick, t_ns, agent ids, positions) of the frame
        self._held_frames: list[Frame] = []  # closed, published at the next mail tick
        self._closed_tick = -1  # the newest tick whose frame is closed
        self._mail_due = False  # the sim waits for Mail(tick) (valid once that frame is closed)
        self._sent_ticks: set[int] = set()  # ticks with radio traffic (recent ones only)

    # ------------------------------------------------------------------ inputs
    def subscriptions(self) -> list[Topic]:
        """Logical topics this core consumes."""
        return [
            *[Topic("step", i) for i in range(self.n_agents)],
            Topic("ground_tx"),
            Topic("mail"),
        ]

    def publishes(self) -> list[Topic]:
        """Logical topics this core produces (the frame, the roster, each agent's sensors; and
        the stop)."""
        return [
            Topic("frame"),
            Topic("roster"),
            *[Topic("sensor", i) for i in range(self.n_agents)],
        ]

    @property
    def stopped(self) -> bool:
        """The run is over (the clock master's own stop)."""
        return self.finished

    def accept(self, msg: Message) -> None:
        """Hold one decoded input for the barrier (only the barrier's tick and the next one)."""
        if isinstance(msg, AgentStep) and (
            msg.src == keys.agent_node(msg.agent) and 0 <= msg.agent < self.n_agents
        ):
            slot: tuple = ("act", msg.agent)
            tick = msg.tick
        elif isinstance(msg, TxBundle) and msg.src == keys.GROUND:
            slot, tick = ("done",), msg.tick  # the ground's bundle is its barrier signal
        elif isinstance(msg, Mail) and msg.src == keys.COMMS:
            if msg.tick > self.tick or (msg.tick == self.tick and not self._waits_for_mail()):
                self.reject("early")  # comms mails tick k only after the sim's frame of k-1
                return
            slot, tick = ("mail",), msg.tick - 1  # Mail(k) belongs to the barrier of tick k-1
        else:
            self.reject("unexpected_message")
            return
        check = (lambda: self._answers(msg)) if isinstance(msg, AgentStep) else None
        hold(self, self._inbox, msg, (tick, slot, self.tick - 1), keys.SIM, check)

    def _answers(self, step: AgentStep) -> str | None:
        """Why ``step`` is not the agent's answer to the sensor frame the sim sent it for its
        tick, or None: ``early`` (no frame of that tick sent yet: no agent can answer it) or
        ``replayed`` (it names another frame: a step of another run, replayed or forged;
        docs/protocol.md, attacker table). A tick older than the frames kept is left to the
        inbox (``stale``)."""
        want = self._sensor_digests.get((step.tick, step.agent))
        if want is None:
            return "early" if step.tick >= self.tick else None
        return None if step.sensor_digest == want else "replayed"

    def _missing_steps(self) -> list[str]:
        """The agents and the ground whose part of the barrier of the previous tick is not in
        (the ground's only at a tick that brought it a bundle)."""
        if self.tick == 0 or self.finished:
            return []
        prev = self.tick - 1
        out = [keys.agent_node(i) for i in self.live if not self._inbox.has(prev, ("act", i))]
        if self._ground_due and not self._inbox.has(prev, ("done",)):
            out.append(keys.GROUND)  # only a tick that brought the ground a bundle waits for it
        return out

    def missing(self) -> list[str]:
        """Nodes the barrier is waiting for (a query: :meth:`close_barrier` is the command).

        The comms proxy is named only once every agent and the ground are in: its ``Mail``
        waits for their bundles, so a stalled agent is never blamed on the comms proxy. The last
        tick (``n_ticks``) needs no mail: nothing is delivered after the run. Whether the mail
        is due is known once the frame is closed: call :meth:`close_barrier` first."""
        if self.tick == 0 or self.finished:
            return []
        out = self._missing_steps()
        if not out and self._mail_due and not self._inbox.has(self.tick - 1, ("mail",)):
            out.append(keys.COMMS)  # only a mail tick waits for the comms proxy
        return out

    def close_barrier(self) -> None:
        """Close ``Frame(k-1)`` (and take its commands) once the agents' and the ground's part
        of its barrier is in (:meth:`_close_frame`; idempotent, a no-op before)."""
        if self._can_close():
            self._close_frame()

    def _can_close(self) -> bool:
        """Whether ``Frame(k-1)`` is still open and its agents' and ground's part is in."""
        return (
            self.tick > 0
            and not self.finished
            and self._closed_tick != self.tick - 1
            and self._truth_prev is not None
            and not self._missing_steps()
        )

    def ready(self) -> bool:
        """True when the barrier of the previous tick is complete, or the frames held must go
        out first (a mail tick: the comms proxy needs them for its mail). A query: a frame that
        can close makes the sim ready (closed, it either goes out or needs no mail), and
        :meth:`step` closes it."""
        if self.finished or self.aborted is not None:
            return False
        return self._can_close() or self._flush_due() or not self.missing()

    def _waits_for_mail(self) -> bool:
        """Whether the barrier of this tick is closed and waits for the comms proxy's mail."""
        return self._closed_tick == self.tick - 1 and self._mail_due

    def _flush_due(self) -> bool:
        """Whether the held frames end with one after which the sim waits for a mail."""
        return bool(self._held_frames) and self._waits_for_mail()

    def _close_frame(self) -> None:
        """Close ``Frame(k-1)`` once the agents' and the ground's part of its barrier is in.

        Idempotent. Who transmitted at ``k - 1`` is in the agents' steps (``n_packets``) and the
        ground's bundle; with the ticks of earlier traffic that gives ``mail_tick(k)``: whether
        ``Mail(k)`` comes (``wire.lockstep``). The frame is held until the next mail tick."""
        k = self.tick
        if k == 0 or self._closed_tick == k - 1 or self._truth_prev is None:
            return
        prev, t_ns, ids, pos = self._truth_prev
        steps = {a: self._inbox.get(prev, ("act", a)) for a in ids if a in self.live}
        sent = {a: st for a, st in steps.items() if isinstance(st, AgentStep) and st.n_packets}
        ground = self._inbox.get(prev, ("done",)) if self._ground_due else None
        self._commands[prev] = {
            a: st.boresight_cmd_lvlh for a, st in steps.items() if isinstance(st, AgentStep)
        }
        self._passivating[prev] = frozenset(
            a for a, st in steps.items() if isinstance(st, AgentStep) and st.passivated
        )
        burns = {
            a: st.dv_cmd_lvlh_mps
            for a, st in steps.items()
            if isinstance(st, AgentStep) and any(st.dv_cmd_lvlh_mps)
        }
        if burns:
            self._burns[prev] = burns
        if sent or (isinstance(ground, TxBundle) and ground.packets):
            self._sent_ticks.add(prev)
        self._sent_ticks = {t for t in self._sent_ticks if t >= prev - self.latency_ticks}
        self._mail_due = mail_tick(k, self.n_ticks, self._sent_ticks, self.latency_ticks)
        self._held_frames.append(
            Frame(
                src=keys.SIM,
                seq=prev,
                t_ns=t_ns,
                tick=prev,
                agent_ids=ids,
                pos_lvlh_m=pos,
                tx_agents=tuple(sent),
                tx_digests=tuple(st.tx_digest for st in sent.values()),
                ground_digest=digest(ground) if isinstance(ground, TxBundle) else 0,
                mail_next=self._mail_due,
            )
        )
        self._closed_tick = prev

    def node_lost(self, node: str, reason: str) -> None:
        """A process died or timed out. A lost agent leaves the barrier; comms/ground abort the run."""
        t_ns = max(self.tick - 1, 0) * self.dt_ns
        agents = {keys.agent_node(i): i for i in range(self.n_agents)}
        if node in agents:  # any other name (a stray token) is not part of the run
            agent = agents[node]
            if agent in self.live:
                self.live.remove(agent)
                self.lost[agent] = t_ns / 1e9
                self.events.append(ProcessLost(t_ns=t_ns, node=node, reason=reason))
                if self.tick > 0:  # the comms proxy waits for its step of tick - 1: no longer
                    prev = self.tick - 1
                    roster = Roster(
                        src=keys.SIM, seq=prev, t_ns=t_ns, tick=prev, agent_ids=tuple(self.live)
                    )
                    self.outbox.append((Topic("roster"), roster))
        elif node in (keys.COMMS, keys.GROUND) and self.aborted is None:
            self.aborted = f"{node} lost ({reason})"
            self.events.append(ProcessLost(t_ns=t_ns, node=node, reason=reason))

    def replan_faults(self, scenario: Scenario) -> None:
        """Take ``scenario``'s fault plan (and the scenario, for the summary) in place of this
        one's, before any fault of either has started: the core is then, bit for bit, the core a
        run of ``scenario`` would hold at this tick (a campaign sharing the fault-free prefix of
        its runs: ``app.harness.InProcessRun.run_forked``).

        Valid when ``scenario`` equals this core's scenario but for ``faults`` (its public part
        is checked), and no fault of either starts before the current tick: until a fault starts
        the plan changes nothing (its draws are its own streams, spawned from the same seed).
        """
        t_s = self.tick * self.dt_s
        if scenario.public() != self.scenario.public():
            raise ValueError("replan_faults: the scenarios differ in more than their faults")
        early = [f for f in (*self.scenario.faults, *scenario.faults) if f.start_s < t_s]
        if early:
            raise ValueError(
                f"replan_faults at t = {t_s} s: a fault started at {early[0].start_s} s"
            )
        entropy, spawn_key = self._fault_seed
        seed = np.random.SeedSequence(entropy, spawn_key=spawn_key)
        self.faults = FaultPlan(scenario.faults, seed, self.dt_s)
        self.scenario = scenario

    # ------------------------------------------------------------------ tick
    def prepare(self) -> bool:
        """Compute the current tick ahead of its barrier's last inputs (True if done now).

        Everything of tick k but the ``rx_due`` flags depends only on the commands of the agents'
        steps of ``k - 1 - L`` (``L`` the actuation latency; the mail changes no truth): the
        process shell calls this as soon as those are in -- with ``L = 0`` once the agents' and
        the ground's part of the barrier of ``k - 1`` is, so the sim computes while the comms
        proxy does; with ``L >= 1`` right after tick ``k - 1`` went out, so it computes while the
        agents do -- and :meth:`step` then only adds the flags. A no-op before that.
        """
        k = self.tick
        if self._prepared is not None or self.finished or self.aborted is not None:
            return False
        self.close_barrier()  # Frame(k-1) and its commands, once its barrier part is in
        applied = self.actuator.source_tick(k)  # whose commands drive the slew to k
        if k >= self.n_ticks or self._closed_tick < applied or self._flush_due():
            return False
        t_s, t_ns = k * self.dt_s, k * self.dt_ns
        if k > 0:
            self._take_commands(applied)
            self.truth.advance_to(t_s)
            self._fire(t_ns)
        self._inject(t_s, t_ns)
        rel = self.truth.rel_states_lvlh()
        pos, vel = rel[:, :3], rel[:, 3:]
        if k > 0:
            self.boresight_ctrl = slew_towards(self.boresight_ctrl, self.command, self.max_slew_rad)
        actual = np.array(
            [
                self.faults.pointing_error(i, t_s, self.boresight_ctrl[i])
                for i in range(self.n_agents)
            ]
        )
        live = np.array(self.live, dtype=int)
        frames: dict[int, SensorFrame] = {}
        if live.size:
            vis = self.world.visibility.query(pos[live], actual[live])
            frames = self._sensor_frames(k, t_s, t_ns, live.tolist(), pos, vel, actual, vis)
        self._prepared = (pos, actual, frames)
        return True

    def step(self) -> list[tuple[Topic, Message]]:
        """Run the current tick (requires ``ready()``): :meth:`prepare` if not done yet, then the
        live agent's sensors with the mail's ``rx_due`` flag. At a mail tick, the frames held
        go out first, as a step of their own (the tick itself then waits for the mail)."""
        self.close_barrier()
        if self._flush_due():
            frames, self._held_frames = self._held_frames, []
            return [(Topic("frame"), frame) for frame in frames]
        k = self.tick
        if k >= self.n_ticks:
            self.finished = True
            self.events.append(RunComplete(t_ns=k * self.dt_ns, ticks=k))
            stop = Stop(src=keys.SIM, seq=k, t_ns=k * self.dt_ns, tick=k, reason="complete")
            return [(Topic("control"), stop)]
        if self._prepared is None:
            self.prepare()
        assert self._prepared is not None
        pos, actual, frames = self._prepared
        self._prepared = None
        t_ns = k * self.dt_ns
        mail = self._inbox.get(k - 1, ("mail",)) if k > 0 and self._mail_due else None
        due = set(mail.dst) if isinstance(mail, Mail) else set()
        self._ground_due = keys.GROUND in due  # the next barrier's ground bundle
        # an agent dropped since prepare() (its process died meanwhile) is left out, as if it
        # had been dropped before: the frame's agent ids are the sim's live set
        live = [a for a in self.live if a in frames]
        self._truth_prev = (k, t_ns, tuple(live), pos[np.array(live, dtype=int)].reshape(-1, 3))
        out: list[tuple[Topic, Message]] = []
        for agent in live:
            # the chain: each frame names the one before it (an agent refuses a frame that
            # does not: a replay of another run), and a step must answer it (``_answers``)
            sensor = replaced(
                frames[agent],
                rx_due=keys.agent_node(agent) in due,
                prev_digest=self._sensor_digests.get((k - 1, agent), self.chain_anchor),
            )
            self._sensor_digests[(k, agent)] = digest(sensor)
            out.append((Topic("sensor", agent), sensor))
        self._sensor_digests = {
            key: d for key, d in self._sensor_digests.items() if key[0] >= k - 2
        }
        h_true = float(np.dot(self.world.pois.importance, 1.0 / self.information))
        self.events += self.mission.check(k * self.dt_s, t_ns, live, pos, h_true)
        self.telemetry.append(
            TruthSample(
                t_ns=t_ns,
                pos_lvlh_m=pos.copy(),
                boresight_lvlh=actual.copy(),
                boresight_cmd_lvlh=self.command.copy(),
                h_true=h_true,
                live=tuple(self.live),
                variance=1.0 / self.information,
            )
        )
        self._inbox.drop_before(k)
        self.tick += 1
        return out

    def _take_commands(self, tick: int) -> None:
        """Apply the live agents' commands of ``AgentStep(tick)`` (none before tick 0: the
        initial command holds); forget those of earlier ticks."""
        commands = self._commands.pop(tick, {})
        self._commands = {t: c for t, c in self._commands.items() if t > tick}
        if tick in self._passivating:  # the thrusters' state follows the step's, like attitude
            stepped = set(commands)
            self.passivated = (self.passivated - stepped) | set(self._passivating.pop(tick))
            self._passivating = {t: p for t, p in self._passivating.items() if t > tick}
        self._due_burns = self._burns.pop(tick, {})
        self._burns = {t: b for t, b in self._burns.items() if t > tick}
        for agent, (x, y, z) in commands.items():
            if agent in self.live:
                length = norm((x, y, z))  # = np.linalg.norm of the (3,) command
                if length > 1e-9:
                    self.command[agent] = (x / length, y / length, z / length)

    def _fire(self, t_ns: int) -> None:
        """Apply the planned impulses the steps just taken command (``sim.maneuvers``)."""
        planning = self.scenario.planning
        for agent, dv_cmd in sorted(self._due_burns.items()):
            if agent not in self.live:
                continue
            dv = perturbed_impulse(
                np.array(dv_cmd),
                self.exec_rngs[agent],
                planning.dv_magnitude_sigma,
                planning.dv_direction_sigma_rad,
            )
            self.truth.apply_delta_v_lvlh(agent, dv)
            self.mission.burned(agent, dv)
            pos = self.truth.rel_states_lvlh()[agent, :3]
            self.telemetry.append(
                ManeuverSample(t_ns=t_ns, agent=agent, pos_lvlh_m=vec3(pos), dv_lvlh_mps=vec3(dv))
            )
            self.events.append(
                ManeuverApplied(
                    t_ns=t_ns, agent=agent, dv_cmd_lvlh_mps=dv_cmd, dv_applied_lvlh_mps=vec3(dv)
                )
            )
        self._due_burns = {}

    def _inject(self, t_s: float, t_ns: int) -> None:
        for fault in self.faults.newly_started(t_s):
            self.events.append(
                FaultInjected(
                    t_ns=t_ns, agent=fault.agent, type=fault.type, magnitude=fault.magnitude
                )
            )
        for agent in range(self.n_agents):
            dv = self.faults.delta_v_lvlh_mps(agent, t_s)
            if dv is not None and agent not in self.passivated:
                self.truth.apply_delta_v_lvlh(agent, dv)

    def _sensor_frames(
        self,
        k: int,
        t_s: float,
        t_ns: int,
        live: list[int],
        pos: np.ndarray,
        vel: np.ndarray,
        actual: np.ndarray,
        vis: Visibility,
    ) -> dict[int, SensorFrame]:
        """The live agents' sensor frames of tick ``k`` (row ``r`` of ``vis`` is ``live[r]``),
        and the truth's information gained from them (paper eq. "info_gain").

        The camera part of all agents at once: the POIs seen, their ranges, the achieved variance
        rate ``sigma = k mult d^2`` and the information ``dt / sigma`` added in agent order
        (``np.add.at`` adds element by element in index order: the same sums, in the same order,
        as one ``information[idx] += ...`` per agent). The random draws stay per agent and in
        the same order within each agent's own generators (navigation noise, attitude knowledge,
        calibration), so the frames are those of one agent at a time, bit for bit (tested:
        ``tests/test_digests.py``).
        """
        rows, poi = np.nonzero(vis.visible)  # row-major: agent by agent, POIs ascending
        rng_m = vis.range_m[rows, poi]
        effects = [self.faults.sensor_effects(agent, t_s) for agent in live]
        scale = np.array([self.variance_coeff * e.variance_mult for e in effects])
        sigma = np.take(scale, rows) * rng_m**2
        np.add.at(self.information, poi, self.dt_s / sigma)
        # each agent's rows: the views np.split would give, by plain slicing
        bounds = [0, *np.searchsorted(rows, np.arange(1, len(live))).tolist(), rows.size]
        n_rad_s = self.world.n_rad_s
        frames: dict[int, SensorFrame] = {}
        for r, (agent, e) in enumerate(zip(live, effects, strict=True)):
            cut = slice(bounds[r], bounds[r + 1])
            idx, rng_a, sigma_a = poi[cut], rng_m[cut], sigma[cut]
            # in floats, the same operations as the (3,) arrays: (pos + noise) + bias, vel + n noise
            n0, n1, n2, n3, n4, n5 = (
                self.nav_rngs[agent].normal(scale=self.nav_noise_m, size=6).tolist()
            )
            (p0, p1, p2), (v0, v1, v2) = pos[agent].tolist(), vel[agent].tolist()
            b0, b1, b2 = e.nav_bias_m
            if self.nav_markov is not None:  # time-correlated error, added to the bias term
                g0, g1, g2 = self.nav_markov.step(agent)
                b0, b1, b2 = b0 + g0, b1 + g1, b2 + g2
            boresight = vec3(self.knowledge.measured_boresight(agent, actual[agent]))
            frames[agent] = SensorFrame(
                src=keys.SIM,
                seq=k,
                t_ns=t_ns,
                tick=k,
                agent=agent,
                dt_s=self.dt_s,
                nav_pos_lvlh_m=((p0 + n0) + b0, (p1 + n1) + b1, (p2 + n2) + b2),
                nav_vel_lvlh_mps=(v0 + n3 * n_rad_s, v1 + n4 * n_rad_s, v2 + n5 * n_rad_s),
                boresight_lvlh=boresight,
                poi_idx=idx,
                sigma=sigma_a * self.knowledge.sigma_factor(agent),
                range_m=rng_a,
                report_gain=e.report_gain,
                booked_gain=e.booked_gain,
                tx_enabled=e.tx_enabled,
                count_gain=e.count_gain,
                report_valid=e.report_valid,
            )
        return frames

    def abort_messages(self) -> list[tuple[Topic, Message]]:
        """The ``Stop`` to publish when the run is aborted."""
        t_ns = self.tick * self.dt_ns
        return [
            (
                Topic("control"),
                Stop(
                    src=keys.SIM,
                    seq=self.tick,
                    t_ns=t_ns,
                    tick=self.tick,
                    reason=self.aborted or "aborted",
                ),
            )
        ]

    def summary(self) -> dict:
        """Summary fragment: truth-side results."""
        t_end = self.n_ticks * self.dt_s
        return {
            "node": keys.SIM,
            "ticks": self.tick if not self.finished else self.n_ticks,
            "sim_time_s": min(self.tick, self.n_ticks) * self.dt_s,
            "H_final": float(np.dot(self.world.pois.importance, 1.0 / self.information)),
            "lost": {str(a): t for a, t in sorted(self.lost.items())},
            "status": {
                str(i): ("lost" if i in self.lost else self.faults.status(i, t_end))
                for i in range(self.n_agents)
            },
            "faults_injected": [
                {
                    "agent": f.agent,
                    "type": f.type,
                    "start_s": f.start_s,
                    "duration_s": f.end_s - f.start_s,
                    "magnitude": f.magnitude,
                }
                for f in self.faults.faults
            ],
            "aborted": self.aborted,
            "rejected": dict(sorted(self.rejected.items())),
            "rejected_from": {
                k: dict(sorted(v.items())) for k, v in sorted(self.rejected_from.items())
            },
            "poi_check": self.world.poi_check.as_dict() if self.world.poi_check else None,
            "mission": self.mission.summary(),
        }
