"""The ground's side of the command channel: queue, send, re-send until acked.

The same automatic repeat request as the agents' reports and shares (docs/protocol.md,
``report``): a command is first sent at the ground's first transmit tick (a tick whose mail
lists the ground: it transmits only then) and re-sent at a later transmit tick once one lockstep
round trip ``2 (1 + latency ticks)`` has passed without its ack, while the ground believes the
agent in range (its newest report's navigation position within ``comms.radius_m`` of the ground
antenna; before any report, in range). It waits while the agent is out of range, as an agent's
store-and-forward waits for the ground. The agent executes each command id once and acks every
copy (``agents/commands.py``), so a re-send after a lost ack changes nothing. Pure.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from swarm_fdir.wire import keys
from swarm_fdir.wire.commands import CommandArgs
from swarm_fdir.wire.events import CommandEvent, RunEvent
from swarm_fdir.wire.lockstep import COMMANDS_PER_BUNDLE
from swarm_fdir.wire.schema import Command, CommandAck, Packet


class CommandQueued(CommandEvent, kind="command_queued"):
    """The ground queued command ``command_id`` for ``agent`` (not yet on the radio)."""


class CommandSent(CommandEvent, kind="command_sent"):
    """The ground transmitted copy ``attempt`` (1: the first) of command ``command_id``."""

    attempt: int


class CommandAcked(CommandEvent, kind="command_acked"):
    """``agent``'s ack of command ``command_id`` reached the ground (``refused``: the agent
    refused it) after ``attempts`` copies; it is not sent again."""

    attempts: int
    refused: bool


@dataclass
class _Pending:
    cmd: Command
    attempts: int = 0
    last_sent_tick: int = -(10**9)


@dataclass
class CommandSender:
    """The ground's outstanding commands (module doc)."""

    resend_ticks: int
    next_id: int = 1
    pending: dict[int, _Pending] = field(default_factory=dict)
    sent: int = 0
    acked: int = 0
    refused: int = 0
    done: dict[int, Command] = field(default_factory=dict)

    def queue(self, agent: int, args: CommandArgs, t_ns: int) -> tuple[int, RunEvent]:
        """Queue ``args`` for ``agent``; returns its command id and the queued event."""
        ints, floats = args.to_wire()
        cid = self.next_id
        self.next_id += 1
        cmd = Command(
            src=keys.GROUND,
            seq=cid,
            t_ns=t_ns,
            agent=agent,
            command_id=cid,
            command=args.KIND,
            ints=ints,
            floats=floats,
        )
        self.pending[cid] = _Pending(cmd)
        return cid, CommandQueued(t_ns=t_ns, agent=agent, command_id=cid, command=args.KIND)

    def transmit(
        self, tick: int, t_ns: int, in_range: Callable[[int], bool]
    ) -> tuple[list[Packet], list[RunEvent]]:
        """The copies due at transmit tick ``tick`` (first sends, and re-sends a round trip on),
        at most ``COMMANDS_PER_BUNDLE`` per agent (oldest first; the rest at a later tick)."""
        packets: list[Packet] = []
        events: list[RunEvent] = []
        per_agent: dict[int, int] = {}
        for cid in sorted(self.pending):
            p = self.pending[cid]
            if tick - p.last_sent_tick < self.resend_ticks or not in_range(p.cmd.agent):
                continue
            if per_agent.get(p.cmd.agent, 0) >= COMMANDS_PER_BUNDLE:  # the agent's rx budget
                continue
            per_agent[p.cmd.agent] = per_agent.get(p.cmd.agent, 0) + 1
            p.attempts += 1
            p.last_sent_tick = tick
            self.sent += 1
            dst = keys.agent_node(p.cmd.agent)
            packets.append(Packet(src=keys.GROUND, dst=dst, payload=p.cmd))
            events.append(
                CommandSent(
                    t_ns=t_ns,
                    agent=p.cmd.agent,
                    command_id=cid,
                    command=p.cmd.command,
                    attempt=p.attempts,
                )
            )
        return packets, events

    def on_ack(self, ack: CommandAck, t_ns: int) -> list[CommandAcked]:
        """Stop re-sending what ``ack`` names (ids of another agent or unknown are ignored)."""
        events: list[CommandAcked] = []
        refused = set(ack.refused)
        for cid in sorted({*ack.command_ids, *refused}):
            p = self.pending.get(cid)
            if p is None or p.cmd.agent != ack.agent:
                continue
            del self.pending[cid]
            self.done[cid] = p.cmd
            self.acked += 1
            self.refused += cid in refused
            events.append(
                CommandAcked(
                    t_ns=t_ns,
                    agent=ack.agent,
                    command_id=cid,
                    command=p.cmd.command,
                    attempts=p.attempts,
                    refused=cid in refused,
                )
            )
        return events

    def summary(self) -> dict:
        """Counters for the ground's summary."""
        return {
            "queued": self.next_id - 1,
            "transmissions": self.sent,
            "acked": self.acked,
            "refused": self.refused,
            "outstanding": len(self.pending),
        }
