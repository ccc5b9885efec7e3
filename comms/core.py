"""The comms proxy as a sans-I/O state machine: the only bridge between transmit and receive.

Tick ``k`` needs the sim's ``Frame(k-1)`` (the live agents' true positions, and who
transmitted), the ``TxBundle(k-1)`` of every agent the frame lists in ``tx_agents`` (an agent
publishes one only at a tick it transmits; the copy whose digest the frame names) and the
ground's ``TxBundle(k-1)`` if the ground got a bundle at ``k-1`` (it publishes none otherwise).
It then steps the link model with the positions at send time ``t_{k-1}``, passes every
transmitted packet through it, and publishes an ``RxBundle(k)`` to each live agent that receives
packets at ``k`` and to the ground when it receives packets or ``k`` is one of its sync ticks
(``lockstep.ground_sync_tick``), then ``Mail(k)`` to the sim and the ground: which nodes got a
bundle (the sim flags the agents in their sensor frames of ``k``; the ground's tick ``k`` steps
on it). The sim waits for the mail only at mail ticks (``lockstep.mail_tick``): at the others
nothing is due to anyone, the sim holds their frames and sends them in a burst before the next
mail tick, and the proxy steps them then -- it takes part only in the ticks with radio traffic
(docs/protocol.md, look-ahead). The proxy runs the run's ticks ``0 .. n_ticks - 1``: nothing is
delivered after the last one.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from swarm_fdir.scenario import Scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.linkmodel import LinkModel, LinkOutcome
from swarm_fdir.wire.lockstep import (
    COMMS_WINDOW_TICKS,
    accept_stop,
    conflict_event,
    ground_sync_tick,
)
from swarm_fdir.wire.ports import CoreOutputs
from swarm_fdir.wire.schema import (
    Command,
    CommandAck,
    Frame,
    Limits,
    Mail,
    Message,
    Packet,
    Roster,
    RxBundle,
    Stop,
    TxBundle,
    digest,
    held_bytes,
    message_problem,
    packet_problem,
    same_message,
)
from swarm_fdir.wire.telemetry import LinkState

COUNTERS_EVERY_TICKS = 10  # per-link counters in the telemetry (for the recording) at ticks
# 0, 10, ... (so a report window's end, a multiple of the interval, has its counts)
MAX_COPIES = 4
"""Different copies of one sender's bundle of one tick held at once (the real one and
forgeries, in plain mode): the frame's digest says which one is used, the others are counted
(``unnamed_copy``) and never used. More are dropped (``too_many_copies``); if the real one is
among them the tick stalls and the sim's barrier timeout ends the run -- a denial of service,
never a forged input used -- unless the real one was among those dropped: the dropped copies'
fingerprints are remembered (``MAX_REFUSED_PER_SLOT``), so a sender that crowds out its own
named bundle loses that tick's packets (``MessageLost``), the lockstep goes on."""

SENDER_BUDGET_MIN_BYTES = 16 * 2**20
"""The least look-ahead memory each sender's held bundles may take (``sender_budget_bytes``)."""


def sender_budget_bytes(n_agents: int, n_pois: int) -> int:
    """Memory one sender's bundles held ahead of their tick may take [bytes] (``held_bytes``):
    ``SENDER_BUDGET_MIN_BYTES``, or four of the largest honest information shares (one row per
    agent and POI, 8 bytes each) if larger. An honest sender publishes one bundle per tick,
    shares only at epoch ticks, so it never comes near; a bundle over the budget is refused
    (``over_budget``) and, if its frame names it, is its sender's loss for the tick. The total
    is this times the senders (agents and the ground): 96 MiB for the shipped scenarios."""
    return max(SENDER_BUDGET_MIN_BYTES, 4 * (8 * n_agents * n_pois + 4096))


MAX_REFUSED_PER_SLOT = 64
"""Fingerprints of refused copies remembered per sender and tick (a message that failed
validation, or one over ``MAX_COPIES``); beyond this many the slot is marked crowded out, and a
named bundle not held is then lost too. Bounded: ``COMMS_WINDOW_TICKS`` x senders x this."""


class LinkUp(RunEvent, kind="link_up"):
    """A directed link came into range (at the send time of the tick stepped)."""

    link: str  # ``"src->dst"``


class LinkDown(RunEvent, kind="link_down"):
    """A directed link went out of range (or an end was lost)."""

    link: str  # ``"src->dst"``


class BundleMissing(RunEvent, kind="bundle_missing"):
    """A forced step went on without a sender's bundle (treated as empty)."""

    node: str


class MessageLost(RunEvent, kind="message_lost"):
    """The bundle a frame names for a sender was refused (it failed validation, or was crowded
    out by the sender's own copies): that sender's loss for the tick, like a drop; the lockstep
    goes on (docs/protocol.md, "a refused message is its sender's loss")."""

    node: str  # the sender
    tick: int  # the tick the bundle was sent at
    cause: str  # the refusal reason (``non_finite``, ``too_many_copies``, ...)


CROWDED = "too_many_copies"
OVER_BUDGET = "over_budget"


class CommsCore(CoreOutputs):
    """Comm-model proxy for a scenario (public part) and the comms component seed."""

    def __init__(
        self,
        scenario: Scenario,
        seed: np.random.SeedSequence,
        ground_pos_lvlh_m: np.ndarray,
        n_pois: int | None = None,
    ) -> None:
        super().__init__()
        self.n_agents = scenario.agents.count
        self.dt_ns = scenario.time.dt_ns
        self.n_ticks = scenario.time.n_ticks
        self.limits = Limits(
            n_agents=self.n_agents, n_pois=scenario.target.n_pois if n_pois is None else n_pois
        )
        self.agent_nodes = tuple(keys.agent_node(i) for i in range(self.n_agents))
        self.nodes = (*self.agent_nodes, keys.GROUND)
        self.model = LinkModel(
            self.nodes,
            radius_m=scenario.comms.radius_m,
            drop_probability=scenario.comms.drop_probability,
            burst_p_enter=scenario.comms.burst_p_enter,
            burst_p_exit=scenario.comms.burst_p_exit,
            latency_ticks=scenario.comms.latency_ticks,
            seed=seed,
        )
        self.ground_pos = np.asarray(ground_pos_lvlh_m, dtype=np.float64)
        self.tick = 0
        self.stopped = False
        self._truth: dict[int, Frame] = {}
        self._roster: dict[int, frozenset[int]] = {}  # agents the sim dropped since a frame
        self._roster_msgs: dict[int, Roster] = {}  # the first roster of each tick (for reports)
        self._tx: dict[int, dict[str, list[tuple[int, TxBundle]]]] = defaultdict(dict)
        self._pending: dict[int, dict[str, list[Packet]]] = defaultdict(lambda: defaultdict(list))
        self._ground_rx: set[int] = set()  # ticks whose bundle the ground got (its tx follows)
        self._newest_frame = -1  # frames come in order: one beyond the next is a forgery
        self._mail_next = False  # Frame(tick - 1).mail_next: this tick's mail goes to the sim
        self._owed: list[Mail] = []  # mails a forged frame made this proxy send to the ground only
        # the inputs the last step used, by (tick, slot), kept one tick more: a different copy
        # that comes after is a reported conflict, not merely stale (``lockstep.TickInbox``)
        self._used: dict[tuple[int, str], Message] = {}
        # fingerprints of refused bundles by (tick, sender) -> cause (``MAX_REFUSED_PER_SLOT``)
        self._refused: dict[tuple[int, str], dict[int, str]] = {}
        self._crowded: set[tuple[int, str]] = set()
        self._lost_now: dict[str, str] = {}  # senders lost at the last step, and why
        self.budget_bytes = sender_budget_bytes(self.n_agents, self.limits.n_pois)
        self._held_bytes: dict[str, int] = defaultdict(int)  # per sender, in ``_tx``
        self.peak_held_bytes = 0  # all senders together (the summary reports it)

    def subscriptions(self) -> list[Topic]:
        """Logical topics this core consumes."""
        return [
            Topic("frame"),
            Topic("roster"),
            *[Topic("agent_tx", i) for i in range(self.n_agents)],
            Topic("ground_tx"),
            Topic("control"),
        ]

    def publishes(self) -> list[Topic]:
        """Logical topics this core publishes on."""
        return [Topic("mail"), Topic("clock"), *[Topic("rx", node) for node in self.nodes]]

    def refused(self, publisher: str, tick: int | None, fingerprint: int, reason: str) -> None:
        """Remember a bundle the shell refused (``reason``) from ``publisher`` for ``tick``:
        if the frame names it, the slot closes as lost from that sender (``MessageLost``)."""
        if tick is None or not (publisher == keys.GROUND or publisher in self.agent_nodes):
            return
        if self._window_ticks(tick):
            self._note_refused(tick, publisher, fingerprint, reason)

    def _window_ticks(self, tick: int) -> bool:
        return self.tick - 1 <= tick < self.tick - 1 + COMMS_WINDOW_TICKS

    def _note_refused(self, tick: int, sender: str, fingerprint: int, reason: str) -> None:
        seen = self._refused.setdefault((tick, sender), {})
        if fingerprint in seen or len(seen) < MAX_REFUSED_PER_SLOT:
            seen.setdefault(fingerprint, reason)
        else:
            self._crowded.add((tick, sender))

    def _lost_cause(self, tick: int, sender: str, want: int) -> str | None:
        """Why ``sender``'s named bundle of ``tick`` will never be held, or None."""
        cause = self._refused.get((tick, sender), {}).get(want)
        if cause is None and (tick, sender) in self._crowded:
            return CROWDED
        return cause

    def accept(self, msg: Message) -> None:
        """Hold one decoded input for its tick (only the needed tick and the next one; a second,
        different message for a held tick is a reported conflict, the first one is kept)."""
        if isinstance(msg, Stop):
            accept_stop(self, msg)
        elif isinstance(msg, Frame) and msg.src == keys.SIM:
            held = self._truth.get(msg.tick)
            problem = message_problem(msg, self.limits) or self._window(msg, held)
            self._owe_mail(msg, problem)
            if problem is None and msg.tick > self._newest_frame + 1:
                problem = "early"  # the sim's frames come in order, one per tick
            if problem is None:
                self._truth[msg.tick] = msg
                self._newest_frame = max(self._newest_frame, msg.tick)
                self._check_rosters(msg)
            else:
                self.reject(problem)
        elif isinstance(msg, Roster) and msg.src == keys.SIM:
            problem = message_problem(msg, self.limits) or self._window(msg, None)
            if problem is None:  # the live set only shrinks: rosters of a tick intersect
                held_ids = self._roster.get(msg.tick, frozenset(msg.agent_ids))
                self._roster[msg.tick] = held_ids & frozenset(msg.agent_ids)
                self._roster_msgs.setdefault(msg.tick, msg)
                for frame in self._truth.values():  # a frame that came first contradicts it
                    self._check_rosters(frame)
            else:
                self.reject(problem)
        elif isinstance(msg, TxBundle) and (msg.src == keys.GROUND or msg.src in self.agent_nodes):
            problem = self._window(msg, None)
            copies = self._tx[msg.tick].setdefault(msg.src, []) if problem is None else []
            fingerprint = digest(msg) if problem is None else 0
            if problem is None and any(d == fingerprint for d, _ in copies):
                problem = "duplicate"
            elif problem is None and len(copies) >= MAX_COPIES:
                problem = CROWDED
                self._note_refused(msg.tick, msg.src, fingerprint, CROWDED)
            size = held_bytes(msg) if problem is None else 0
            if problem is None and self._held_bytes[msg.src] + size > self.budget_bytes:
                problem = OVER_BUDGET
                self._note_refused(msg.tick, msg.src, fingerprint, OVER_BUDGET)
            if problem is not None:
                self.reject_from(msg.src, problem)
                return
            copies.append((fingerprint, msg))  # the frame's digest picks the one used
            self._held_bytes[msg.src] += size
            self.peak_held_bytes = max(self.peak_held_bytes, sum(self._held_bytes.values()))
        else:
            self.reject("unexpected_message")

    def _check_rosters(self, frame: Frame) -> None:
        """Report a roster that a later frame contradicts (a forgery in plain mode).

        The sim's live set only shrinks and its ``Roster(t)`` lists the agents it keeps at ``t``,
        so every later frame's ``agent_ids`` is a subset of it. A roster whose dropped agent a
        later frame still lists was not the sim's: comms may already have stepped a tick
        without that agent's packets (the forgery was used), so it cannot be undone -- it is
        reported (``message_conflict``, ``rejected.conflict``) like any forgery of a receiver's
        next tick, and the agent is waited for again from the frame on (``_live``).
        """
        ids = set(frame.agent_ids)
        for tick in sorted(self._roster_msgs):
            roster = self._roster_msgs[tick]
            if tick < frame.tick and not ids <= self._roster[tick]:
                self.events.append(conflict_event(frame.t_ns, keys.COMMS, roster, tick))
                self.reject("conflict")
                del self._roster_msgs[tick]  # reported once
                self._roster[tick] = self._roster[tick] | ids

    def _window(self, msg: Frame | Roster | TxBundle, held: Message | None) -> str | None:
        """``stale``/``early``/``duplicate``/``conflict`` (reported) for ``msg``, or None."""
        needed = self.tick - 1
        if msg.tick < needed:
            slot = "frame" if isinstance(msg, Frame) else msg.src
            used = self._used.get((msg.tick, slot)) if msg.tick == needed - 1 else None
            if used is None or isinstance(msg, Roster):
                return "stale"
            held = used  # the copy the last step used: a different one is a conflict
        if msg.tick >= needed + COMMS_WINDOW_TICKS:
            return "early"
        if held is None:
            return None
        if same_message(held, msg):
            return "duplicate"
        self.events.append(conflict_event(msg.tick * self.dt_ns, keys.COMMS, msg, msg.tick))
        return "conflict"

    def _owe_mail(self, frame: Frame, problem: str | None) -> None:
        """A different frame for the tick this proxy has just used: the one it used was a
        forgery (the conflict is reported by ``_window``). If the real one says the sim waits for
        the next tick's mail and the forged one did not, that mail went to the ground only; the
        sim would wait for it until its barrier timeout, so it is sent to the sim now (the same
        empty mail: a tick with deliveries is mailed to the sim anyway)."""
        used = self._used.get((frame.tick, "frame"))
        if problem == "conflict" and isinstance(used, Frame) and frame.mail_next > used.mail_next:
            tick = frame.tick + 1
            self._owed.append(Mail(src=keys.COMMS, seq=tick, t_ns=tick * self.dt_ns, tick=tick))

    def _allowed(self, bundle: TxBundle) -> list[Packet]:
        """The packets of a sender's bundle it may send (who may send what about whom)."""
        out = []
        for packet in bundle.packets:
            problem = packet_problem(packet, bundle.src, self.limits)
            if problem is None:
                out.append(packet)
            else:
                self.reject_from(bundle.src, problem)
        return out

    def _live(self) -> set[int]:
        """Agents live as far as comms knows: the previous tick's frame minus any the sim
        dropped since (a later frame, or a roster)."""
        prev = self._truth.get(self.tick - 1)
        live = set(prev.agent_ids) if prev is not None else set(range(self.n_agents))
        for tick, truth in self._truth.items():
            if self.tick - 1 <= tick <= self.tick:  # not the frames of a burst further on
                live &= set(truth.agent_ids)
        for tick, ids in self._roster.items():
            if tick >= self.tick - 1:
                live &= ids
        return live

    def _wanted(self) -> dict[str, int]:
        """Whose bundle of the previous tick this tick waits for, and which copy (its digest):
        the agents the frame lists as transmitters (still live), the ground if it got a bundle
        then -- as the sim saw them (``Frame.tx_digests``, ``Frame.ground_digest``)."""
        frame = self._truth.get(self.tick - 1)
        if frame is None:
            return {}
        live = self._live()
        wanted = {
            keys.agent_node(a): d
            for a, d in sorted(zip(frame.tx_agents, frame.tx_digests, strict=True))
            if a in live
        }
        if self.tick - 1 in self._ground_rx:
            wanted[keys.GROUND] = frame.ground_digest
        return wanted

    def _find(self, tick: int, sender: str, want: int) -> TxBundle | None:
        """The held copy of ``sender``'s bundle of ``tick`` whose digest is ``want``."""
        return _copy(self._tx.get(tick, {}), sender, want)

    def ready(self) -> bool:
        """True when the previous tick's truth and every live sender's bundle are here.

        Tick k runs on ``Frame(k-1)``'s live set (minus agents the sim dropped since: a roster).
        There is no tick ``n_ticks`` (nothing is delivered after the run).
        """
        if self._owed:
            return True
        if self.tick >= self.n_ticks:
            return False
        if self.tick == 0:
            return True
        prev = self.tick - 1
        if prev not in self._truth:
            return False
        return all(
            self._find(prev, s, d) is not None or self._lost_cause(prev, s, d) is not None
            for s, d in self._wanted().items()
        )

    def missing(self) -> list[str]:
        """Senders whose bundle for the previous tick has not arrived (for timeouts)."""
        if self.tick == 0:
            return []
        prev = self.tick - 1
        return [
            s
            for s, d in self._wanted().items()
            if self._find(prev, s, d) is None and self._lost_cause(prev, s, d) is None
        ]

    def step(self, *, force: bool = False) -> list[tuple[Topic, Message]]:
        """Run the current tick; ``force`` proceeds with missing bundles treated as empty."""
        if self._owed:  # first, a mail a forged frame kept from the sim (``_owe_mail``)
            owed, self._owed = self._owed, []
            return [(Topic("mail"), mail) for mail in owed]
        k = self.tick
        t_ns = k * self.dt_ns
        live = self._live()
        if k > 0:
            self._transmit(k, force)
        out: list[tuple[Topic, Message]] = []
        due = self._pending.pop(k, {})
        receivers = (*(keys.agent_node(i) for i in sorted(live)), keys.GROUND)
        mail: list[str] = []
        for node in self.nodes:
            for packet in due.get(node, []):
                self.model.delivered(packet.src, node)
            packets = tuple(due.get(node, []))
            # a node gets a bundle only with packets, the ground at its sync ticks too; the mail
            # says who got one (the sim flags the agents in their frames; the ground steps on it)
            sync = node == keys.GROUND and ground_sync_tick(k, self.n_ticks)
            if node in receivers and (packets or sync):
                rx = RxBundle(src=keys.COMMS, seq=k, t_ns=t_ns, tick=k, dst=node, packets=packets)
                out.append((Topic("rx", node), rx))
                mail.append(node)
                if node == keys.GROUND:
                    self._ground_rx.add(k)
        self._ground_rx = {t for t in self._ground_rx if t >= k - 1}
        if k > 0:  # the sim waits for it at a mail tick; at a quiet one it is the ground's clock
            lost = tuple(sorted(self._lost_now))
            msg = Mail(src=keys.COMMS, seq=k, t_ns=t_ns, tick=k, dst=tuple(sorted(mail)), lost=lost)
            if not self._mail_next and mail:  # deliveries at a tick the frame called quiet: a
                self.reject("unannounced_delivery")  # forged frame; mailed to the sim anyway
            out.append((Topic("mail") if self._mail_next or mail else Topic("clock"), msg))
        self.tick += 1
        return out

    def _transmit(self, k: int, force: bool) -> None:
        prev = k - 1
        wanted = self._wanted()
        held = self._tx.pop(prev, {})
        for sender, copies in held.items():
            self._held_bytes[sender] -= sum(held_bytes(m) for _, m in copies)
        bundles = {s: b for s, d in wanted.items() if (b := _copy(held, s, d)) is not None}
        for sender, copies in held.items():
            for _, other in copies:
                if sender not in wanted:  # the frame says it sent nothing (or it was dropped)
                    self.reject("unannounced")
                elif bundles.get(sender) is not other:  # not the copy the frame names: a
                    self.reject("unnamed_copy")  # forgery, never used (so no event)
        self._lost_now = {}
        for sender, want in wanted.items():
            cause = self._lost_cause(prev, sender, want) if sender not in bundles else None
            if cause is not None:  # refused: the sender's loss for the tick, like a drop
                self._lost_now[sender] = cause
                self.reject_from(sender, "lost_refused")
        self._refused = {key: v for key, v in self._refused.items() if key[0] >= k}
        self._crowded = {key for key in self._crowded if key[0] >= k}
        truth = self._truth.pop(prev)
        for sender, cause in self._lost_now.items():
            self.events.append(MessageLost(t_ns=truth.t_ns, node=sender, tick=prev, cause=cause))
        self._mail_next = truth.mail_next
        self._truth = {t: m for t, m in self._truth.items() if t >= prev}
        self._roster = {t: ids for t, ids in self._roster.items() if t >= prev}
        self._roster_msgs = {t: m for t, m in self._roster_msgs.items() if t >= prev}
        pos = {keys.agent_node(a): truth.pos_lvlh_m[j] for j, a in enumerate(truth.agent_ids)}
        pos[keys.GROUND] = self.ground_pos
        for (src, dst), up in self.model.step(pos):
            change = LinkUp if up else LinkDown
            self.events.append(change(t_ns=truth.t_ns, link=f"{src}->{dst}"))
        self._used = {(prev, "frame"): truth, **{(prev, src): b for src, b in bundles.items()}}
        if force:
            for node in wanted:
                if node not in bundles and node not in self._lost_now:
                    self.events.append(BundleMissing(t_ns=truth.t_ns, node=node))
        deliver_at = k + self.model.latency_ticks
        for sender in self.nodes:
            bundle = bundles.get(sender)
            if bundle is None:
                continue
            for packet in self._allowed(bundle):
                targets = (
                    [n for n in self.agent_nodes if n != sender]
                    if packet.dst == "*"
                    else [packet.dst]
                )
                for dst in targets:
                    if dst not in self.nodes or dst == sender:
                        self.reject("bad_destination")
                        continue
                    command = isinstance(packet.payload, Command | CommandAck)
                    if self.model.transmit(sender, dst, command=command) is LinkOutcome.DELIVERED:
                        self._pending[deliver_at][dst].append(
                            Packet(src=sender, dst=dst, payload=packet.payload)
                        )
        counters = self.model.per_link() if prev % COUNTERS_EVERY_TICKS == 0 else None
        self.telemetry.append(
            LinkState(
                t_ns=truth.t_ns, range_m=self.model.range_m, pos_lvlh_m=pos, counters=counters
            )
        )

    def summary(self) -> dict:
        """Summary fragment: totals and per-link counters."""
        return {
            "node": keys.COMMS,
            "ticks": self.tick,
            "totals": self.model.totals(),
            "per_link": self.model.per_link(),
            "rejected": dict(sorted(self.rejected.items())),
            "rejected_from": {
                k: dict(sorted(v.items())) for k, v in sorted(self.rejected_from.items())
            },
            "peak_held_mb": round(self.peak_held_bytes / 2**20, 1),
        }


def _copy(held: dict[str, list[tuple[int, TxBundle]]], sender: str, want: int) -> TxBundle | None:
    """The copy of ``sender``'s bundle in ``held`` whose digest is ``want``, or None."""
    for fingerprint, bundle in held.get(sender, ()):
        if fingerprint == want:
            return bundle
    return None
