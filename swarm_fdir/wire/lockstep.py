"""What a core holds between ticks: a bounded, conflict-reporting buffer (pure, no I/O).

A core needs, for its current tick, one message per input slot (``("sensor",)``, ``("rx",)``, one
``("tx", node)`` per sender, ...). :class:`TickInbox` holds a message only for the tick the core
needs next and the one after (``needed`` and ``needed + 1``; the lockstep makes every legitimate
message fall there, ``docs/protocol.md``), so it holds at most ``2 x slots`` messages, each at
most ``schema.MAX_MESSAGE_BYTES``. Anything older is ``stale``, anything further ahead ``early``;
a second copy of a held message is a ``duplicate`` (a re-send, harmless), a second *different*
message for the same tick and slot a ``conflict``: the first one is kept and the conflict is
reported (counted and an event), never silently resolved. The message last taken (``pop``) from a
slot is remembered for one tick more, so a different message for the tick a core has just used
is a ``conflict`` too, not merely ``stale``: a forgery that arrived first *and was used* before
the real message came is reported all the same (an agent needs no radio bundle on most ticks, so
it can step on a forged frame at once).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping
from typing import Protocol

from swarm_fdir.wire.commands import MAX_IMPULSES
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.schema import (
    PACKET_OVERHEAD_BYTES,
    TUPLE_ITEM_BYTES,
    Limits,
    Message,
    Stop,
    TickedMessage,
    held_bytes,
    message_problem,
    same_message,
)

WINDOW_TICKS = 2  # the needed tick and the next one

GROUND_SYNC_TICKS = 16
"""The ground takes part in the lockstep barrier only at ticks where the comms proxy delivers it
something (``ground_due``): a bundle with packets, or -- every this many ticks and at the run's
last tick -- an empty one. Between two such ticks the ground steps on the comms proxy's ``Mail``
alone (its clock) and publishes nothing, off the barrier's critical path; the sync ticks bound how
far it may fall behind (and so the mails it holds: ``GROUND_WINDOW_TICKS``), and the last one
makes the sim's final barrier wait until the ground has stepped every tick (docs/protocol.md)."""

GROUND_WINDOW_TICKS = GROUND_SYNC_TICKS + WINDOW_TICKS
"""The ground's inbox window: it may be up to ``GROUND_SYNC_TICKS`` ticks behind the comms proxy."""


COMMS_WINDOW_TICKS = GROUND_SYNC_TICKS + WINDOW_TICKS
"""The comms proxy's inbox window: it steps the quiet ticks between two mail ticks (at most
``GROUND_SYNC_TICKS`` apart) in one burst, so the agents' and the ground's bundles of those ticks
may come up to that many ticks before it needs them (docs/protocol.md, look-ahead)."""


def ground_sync_tick(tick: int, n_ticks: int) -> bool:
    """Whether the comms proxy sends the ground a bundle at ``tick`` even with no packets.

    Not tick 0: nothing can be delivered then (nothing was sent before it), so the ground steps
    it quiet on its first mail, and the run's first publication of every node answers one of the
    sim's, sent once the sim has seen every node's token (a publication of comms' own at tick 0
    could go out before the ground's subscription had reached it, and be lost)."""
    return tick > 0 and (tick % GROUND_SYNC_TICKS == 0 or tick == n_ticks - 1)


def mail_tick(tick: int, n_ticks: int, sent_ticks: set[int], latency_ticks: int) -> bool:
    """Whether the comms proxy publishes ``Mail(tick)`` and the sim waits for it (look-ahead).

    Radio traffic sent at tick ``j`` is delivered at ``j + 1 + latency_ticks``
    (``wire.linkmodel``), and the only other bundles are the ground's sync ones, so a tick that
    is neither a sync tick nor ``1 + latency_ticks`` after a tick with traffic (``sent_ticks``:
    some agent's ``AgentStep.n_packets`` or the ground's ``TxBundle`` was non-empty) delivers
    nothing to anyone: the sim knows that without asking, and the comms proxy steps that tick
    later, in a burst, with the same inputs. Comms' ticks are ``0 .. n_ticks - 1``; tick 0 sends
    the ground its first sync bundle and no mail.
    """
    if not 1 <= tick < n_ticks:
        return False
    return ground_sync_tick(tick, n_ticks) or (tick - 1 - latency_ticks) in sent_ticks


REPORTS_PER_SENDER = 256
"""The most reports one agent's bundle carries (its store-and-forward outbox,
``agents.core.MAX_OUTBOX``; a test keeps them equal)."""

INBOX_BUDGET_MIN_BYTES = 1 << 20
"""The least byte budget of one inbox slot (``rx_budget_bytes``)."""


def rx_budget_bytes(n_agents: int, n_pois: int) -> int:
    """The byte budget of one receive bundle at the ground (``held_bytes``): twice what every
    agent can honestly send it in one tick -- a full outbox of reports
    (``REPORTS_PER_SENDER``, each ``PACKET_OVERHEAD_BYTES`` as message and as packet), two
    information shares (one row per agent and POI, 8 bytes each, with their overheads) and a
    command ack -- and at least ``INBOX_BUDGET_MIN_BYTES``. A larger bundle is none the comms
    proxy built from honest traffic: refused (``over_budget``), counted and logged, never held.
    With ``GROUND_WINDOW_TICKS`` bundles held, the ground's inbox holds at most that many times
    this (docs/protocol.md, "Memory bound")."""
    report = 2 * PACKET_OVERHEAD_BYTES  # its three vectors (12 tuple items): within the 2x
    per_agent = REPORTS_PER_SENDER * report + 2 * _share_bytes(n_agents, n_pois)
    per_agent += 4 * PACKET_OVERHEAD_BYTES
    return max(INBOX_BUDGET_MIN_BYTES, 2 * (n_agents * per_agent + PACKET_OVERHEAD_BYTES))


def _share_bytes(n_agents: int, n_pois: int) -> int:
    """``held_bytes`` of one information share as packet: a row of 8-byte gains per agent and
    POI, its ``sources`` tuple, its overheads."""
    return 8 * n_agents * n_pois + TUPLE_ITEM_BYTES * n_agents + 2 * PACKET_OVERHEAD_BYTES


COMMANDS_PER_BUNDLE = 16
"""The most commands the ground sends one agent in one transmission
(``ground.commands.CommandSender.transmit``: the others wait for its next transmit tick)."""


def command_bytes(n_ticks: int) -> int:
    """``held_bytes`` of the largest command as packet a run of ``n_ticks`` ticks can carry: a
    ``fly_plan`` or ``replan`` of ``min(MAX_IMPULSES, n_ticks)`` impulses (their burn ticks are
    increasing ticks of the run): ``3 + n`` ints, ``5 + 3 n`` floats (the PRO, the delta-vs)."""
    n = min(MAX_IMPULSES, n_ticks)
    return 2 * PACKET_OVERHEAD_BYTES + TUPLE_ITEM_BYTES * (3 + n + 5 + 3 * n)


def agent_rx_budget_bytes(n_agents: int, n_pois: int, n_ticks: int) -> int:
    """The byte budget of one receive bundle at an agent (``held_bytes``): twice what it can
    honestly receive in one tick -- two information shares from every other agent, the
    ground's ack of a full outbox (``REPORTS_PER_SENDER`` sequence numbers and as many share
    numbers), ``COMMANDS_PER_BUNDLE`` of the largest command (``command_bytes``) -- and at least
    ``INBOX_BUDGET_MIN_BYTES``. A larger bundle is refused (``over_budget``), counted, never
    held: the agent's inbox holds at most ``WINDOW_TICKS`` of them (docs/protocol.md,
    "Memory bound")."""
    shares = 2 * (n_agents - 1) * _share_bytes(n_agents, n_pois)
    ack = 2 * PACKET_OVERHEAD_BYTES + TUPLE_ITEM_BYTES * 2 * REPORTS_PER_SENDER
    commands = COMMANDS_PER_BUNDLE * command_bytes(n_ticks)
    total = shares + ack + commands + PACKET_OVERHEAD_BYTES
    return max(INBOX_BUDGET_MIN_BYTES, 2 * total)


def sensor_budget_bytes(n_pois: int) -> int:
    """The byte budget of one sensor frame at an agent: its three per-POI arrays (8 bytes per
    POI seen, each) for every POI, plus overhead, at least ``INBOX_BUDGET_MIN_BYTES``."""
    return max(INBOX_BUDGET_MIN_BYTES, 2 * (3 * 8 * n_pois + PACKET_OVERHEAD_BYTES))


class TickInbox:
    """Messages held per ``(tick, slot)`` for the ticks ``needed .. needed + window - 1``
    (``window`` = ``WINDOW_TICKS`` unless given: the needed tick and the next one).

    ``budgets``: the byte budget of a slot (``held_bytes``; a slot not named has none beyond
    the schema's ``MAX_MESSAGE_BYTES``): a larger message is refused (``over_budget``), so what
    the inbox holds is at most ``window`` times the sum of the budgets."""

    def __init__(
        self, window: int = WINDOW_TICKS, budgets: Mapping[Hashable, int] | None = None
    ) -> None:
        self.window = window
        self.budgets: Mapping[Hashable, int] = dict(budgets or {})
        self._held: dict[tuple[int, Hashable], Message] = {}
        self._used: dict[tuple[int, Hashable], Message] = {}  # popped, kept for one tick more

    def offer(self, msg: Message, tick: int, slot: Hashable, needed: int) -> str | None:
        """Hold ``msg`` for ``(tick, slot)``; None if held, else why not: ``stale``, ``early``,
        ``over_budget`` (larger than the slot's byte budget), ``duplicate`` (the same message
        again) or ``conflict`` (a different one: the first is kept; the caller reports it)."""
        if tick < needed:
            used = self._used.get((tick, slot)) if tick == needed - 1 else None
            if used is not None:
                return "duplicate" if same_message(used, msg) else "conflict"
            return "stale"
        if tick >= needed + self.window:
            return "early"
        budget = self.budgets.get(slot)
        if budget is not None and held_bytes(msg) > budget:
            return "over_budget"
        key = (tick, slot)
        held = self._held.get(key)
        if held is not None:
            return "duplicate" if same_message(held, msg) else "conflict"
        self._held[key] = msg
        return None

    def get(self, tick: int, slot: Hashable) -> Message | None:
        """The message held for ``(tick, slot)``, or None."""
        return self._held.get((tick, slot))

    def has(self, tick: int, slot: Hashable) -> bool:
        """Whether a message is held for ``(tick, slot)``."""
        return (tick, slot) in self._held

    def slots(self, tick: int) -> list[Hashable]:
        """The slots held for ``tick``."""
        return [slot for (t, slot) in self._held if t == tick]

    def pop(self, tick: int, slot: Hashable) -> Message | None:
        """Remove and return the message held for ``(tick, slot)`` (remembered as used)."""
        msg = self._held.pop((tick, slot), None)
        if msg is not None:
            self._used[(tick, slot)] = msg
        return msg

    def drop_before(self, tick: int) -> None:
        """Forget everything held for ticks before ``tick`` (what was used: before ``tick - 1``)."""
        for key in [k for k in self._held if k[0] < tick]:
            del self._held[key]
        for key in [k for k in self._used if k[0] < tick - 1]:
            del self._used[key]

    def __len__(self) -> int:
        return len(self._held)


def stop_problem(stop: Stop, tick: int, n_ticks: int, behind: int = 0) -> str | None:
    """Why a ``Stop`` cannot be the sim's for a core at ``tick`` (``bad_stop``), or None.

    The sim stops at its own tick, which is within one of every live core's (within ``behind``
    more of the ground's, which may lag the barrier by up to ``GROUND_SYNC_TICKS``); ``complete``
    only after the last tick.
    """
    if not tick - 1 <= stop.tick <= tick + 1 + behind:
        return "bad_stop"
    if stop.reason == "complete" and stop.tick != n_ticks:
        return "bad_stop"
    return None


class Stoppable(Protocol):
    """A core that the sim's ``Stop`` ends: its tick, the run's length, its stop flag."""

    tick: int
    n_ticks: int
    stopped: bool

    def reject(self, reason: str) -> None:
        """Count a rejected input."""


def accept_stop(core: Stoppable, stop: Stop, behind: int = 0) -> None:
    """Stop ``core`` on the sim's ``stop``, or count it rejected (:func:`stop_problem`)."""
    problem = stop_problem(stop, core.tick, core.n_ticks, behind)
    if problem is not None:
        core.reject(problem)
    else:
        core.stopped = True


class MessageConflict(RunEvent, kind="message_conflict"):
    """A second, different message for a tick and slot already held (the first one is kept)."""

    receiver: str  # the node that holds both
    source: str  # the second message's ``src``
    message: str  # its ``KIND``
    tick: int


def conflict_event(t_ns: int, node: str, msg: Message, tick: int) -> MessageConflict:
    """The event reporting a second, different message for a tick and slot already held."""
    return MessageConflict(t_ns=t_ns, receiver=node, source=msg.src, message=msg.KIND, tick=tick)


class Holder(Protocol):
    """A core that holds its inputs in a :class:`TickInbox`: its limits, events, tick length."""

    limits: Limits
    events: list[RunEvent]
    dt_ns: int

    def reject(self, reason: str) -> None:
        """Count a rejected input."""


def hold(
    core: Holder,
    inbox: TickInbox,
    msg: TickedMessage,
    at: tuple[int, Hashable, int],
    node: str,
    check: Callable[[], str | None] | None = None,
) -> None:
    """Hold ``msg`` in ``inbox`` at ``at = (tick, slot, needed)`` (:meth:`TickInbox.offer`)
    unless it breaks the core's limits (``schema.message_problem``) or ``check`` (the core's
    own test, run only on a message within the limits) refuses it; a refusal is counted
    (``core.reject``), a conflict also reported as an event of ``node``."""
    problem = message_problem(msg, core.limits)
    if problem is None and check is not None:
        problem = check()
    if problem is None:
        problem = inbox.offer(msg, *at)
    if problem == "conflict":
        core.events.append(conflict_event(msg.tick * core.dt_ns, node, msg, msg.tick))
    if problem is not None:
        core.reject(problem)
