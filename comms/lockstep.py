"""What a core holds between ticks: a bounded, conflict-reporting buffer (pure, no I/O).

A core needs, for its current tick, one message per input slot (``("sensor",)``, ``("rx",)``, one
``("tx", node)`` per sender, ...). :class:`TickInbox` holds a message only for the tick the core
needs next and the one after (``needed`` and ``needed + 1``; the lockstep makes every legitimate
message fall there, ``docs/protocol.md``), so it holds at most ``2 x slots`` messages, each at
most ``schema.MAX_MESSAGE_BYTES``. Anything older is ``stale``, anything further ahead ``early``;
a second copy of a held message is a ``duplicate`` (a re-send, harmless), a second *different*
message for the same tick and slot a ``conflict``: the first one is kept and the conflict is
reported (counted and an event), never silently resolved.
"""

from __future__ import annotations

from collections.abc import Hashable

from swarm_fdir.comms.schema import Message, Stop, same_message

WINDOW_TICKS = 2  # the needed tick and the next one


class TickInbox:
    """Messages held per ``(tick, slot)`` for the ticks ``needed .. needed + 1``."""

    def __init__(self) -> None:
        self._held: dict[tuple[int, Hashable], Message] = {}

    def offer(self, msg: Message, tick: int, slot: Hashable, needed: int) -> str | None:
        """Hold ``msg`` for ``(tick, slot)``; None if held, else why not: ``stale``, ``early``,
        ``duplicate`` (the same message again) or ``conflict`` (a different one: the first is
        kept; the caller reports it)."""
        if tick < needed:
            return "stale"
        if tick >= needed + WINDOW_TICKS:
            return "early"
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
        """Remove and return the message held for ``(tick, slot)``."""
        return self._held.pop((tick, slot), None)

    def drop_before(self, tick: int) -> None:
        """Forget everything held for ticks before ``tick``."""
        for key in [k for k in self._held if k[0] < tick]:
            del self._held[key]

    def __len__(self) -> int:
        return len(self._held)


def stop_problem(stop: Stop, tick: int, n_ticks: int) -> str | None:
    """Why a ``Stop`` cannot be the sim's for a core at ``tick`` (``bad_stop``), or None.

    The sim stops at its own tick, which is within one of every live core's; ``complete`` only
    after the last tick.
    """
    if not tick - 1 <= stop.tick <= tick + 1:
        return "bad_stop"
    if stop.reason == "complete" and stop.tick != n_ticks:
        return "bad_stop"
    return None


def conflict_event(t_ns: int, node: str, msg: Message, tick: int) -> dict[str, object]:
    """The event reporting a second, different message for a tick and slot already held."""
    return {
        "t_ns": t_ns,
        "kind": "message_conflict",
        "receiver": node,
        "source": msg.src,
        "message": msg.KIND,
        "tick": tick,
    }
