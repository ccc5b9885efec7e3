"""An agent's side of the command channel: execute each ground command once, ack every copy.

The ground re-sends a command until the agent's :class:`~swarm_fdir.wire.schema.CommandAck`
reaches it (``ground/commands.py``), so the agent sees copies: the first copy of a command id is
parsed (``wire.commands.parse_args``) and executed by its kind's handler, every later copy is
acked again and counted, never executed twice (idempotence by command id). A command whose kind
is unknown or whose arguments do not parse is refused (acked as ``refused``, an event names the
reason). Only the ground may command (``schema.packet_problem`` drops any other sender; with
``--secure`` the router lets only the ground's identity publish on ``ground/tx``).

Handlers: ``COMMAND_HANDLERS[kind](target, args, tick)`` -- the recovery kinds register theirs
with :func:`register_handler`. Pure: no transport.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from swarm_fdir.wire.commands import CommandArgs, FlyPlan, Ping, parse_args
from swarm_fdir.wire.events import CommandEvent, RunEvent
from swarm_fdir.wire.schema import Command, CommandAck

MAX_EXECUTED = 100_000
"""Command ids remembered for idempotence (far above any run's command count)."""


class CommandDelivered(CommandEvent, kind="command_delivered"):
    """A copy of command ``command_id`` reached ``agent`` (``duplicate``: one came before)."""

    duplicate: bool


class CommandExecuted(CommandEvent, kind="command_executed"):
    """``agent`` executed command ``command_id`` (once: later copies are only acked)."""


class CommandRefused(CommandEvent, kind="command_refused"):
    """``agent`` refused command ``command_id`` (unknown kind, bad arguments)."""

    reason: str


class CommandTarget(Protocol):
    """What a handler may act on: the agent core (its plan, its modes)."""

    agent_id: int


Handler = Callable[[CommandTarget, CommandArgs, int], None]
COMMAND_HANDLERS: dict[str, Handler] = {}


def register_handler(kind: str) -> Callable[[Handler], Handler]:
    """Register the agent's handler of command ``kind`` (a decorator)."""

    def add(fn: Handler) -> Handler:
        if kind in COMMAND_HANDLERS:
            raise ValueError(f"command kind {kind!r} has a handler already")
        COMMAND_HANDLERS[kind] = fn
        return fn

    return add


@register_handler(Ping.KIND)
def _ping(target: CommandTarget, args: CommandArgs, tick: int) -> None:
    """Nothing to do: executing is acking."""


@register_handler(FlyPlan.KIND)
def _fly_plan(target: CommandTarget, args: CommandArgs, tick: int) -> None:
    """Take the plan: its impulses are flown at their ticks (``AgentCore.plan``). Refused if
    its first impulse can no longer be fired (the step of tick ``k`` fires at ``k + lead``)."""
    assert isinstance(args, FlyPlan)
    lead = getattr(target, "burn_lead_ticks", 1)
    if args.burn_ticks and args.burn_ticks[0] < tick + lead:
        raise ValueError(
            f"fly_plan arrived at tick {tick}, after its first impulse (tick {args.burn_ticks[0]})"
        )
    target.plan = args  # type: ignore[attr-defined]  # AgentCore holds it


@dataclass
class CommandLog:
    """The commands one agent has executed (by id) and the acks it owes the ground."""

    agent_id: int
    executed: set[int] = field(default_factory=set)
    owed: list[int] = field(default_factory=list)
    refused_owed: list[int] = field(default_factory=list)
    duplicates: int = 0
    refused: int = 0

    def receive(self, cmd: Command, target: CommandTarget, tick: int, t_ns: int) -> list[RunEvent]:
        """Execute ``cmd`` if its id is new, owe its ack in any case; returns the events."""
        duplicate = cmd.command_id in self.executed
        events: list[RunEvent] = [
            CommandDelivered(
                t_ns=t_ns,
                agent=self.agent_id,
                command_id=cmd.command_id,
                command=cmd.command,
                duplicate=duplicate,
            )
        ]
        if duplicate:
            self.duplicates += 1
            self.owed.append(cmd.command_id)
            return events
        try:
            args = parse_args(cmd.command, cmd.ints, cmd.floats)
            handler = COMMAND_HANDLERS.get(cmd.command)
            if handler is None:
                raise ValueError(f"no handler for command kind {cmd.command!r}")
            handler(target, args, tick)  # may refuse (ValueError): e.g. a plan come too late
        except ValueError as exc:
            self.refused += 1
            self.refused_owed.append(cmd.command_id)
            if len(self.executed) < MAX_EXECUTED:
                self.executed.add(cmd.command_id)  # refused once is refused: acked, not retried
            events.append(
                CommandRefused(
                    t_ns=t_ns,
                    agent=self.agent_id,
                    command_id=cmd.command_id,
                    command=cmd.command,
                    reason=str(exc)[:200],
                )
            )
            return events
        if len(self.executed) < MAX_EXECUTED:
            self.executed.add(cmd.command_id)
        self.owed.append(cmd.command_id)
        events.append(
            CommandExecuted(
                t_ns=t_ns, agent=self.agent_id, command_id=cmd.command_id, command=cmd.command
            )
        )
        return events

    def ack(self, src: str, seq: int, t_ns: int) -> CommandAck | None:
        """The ack of every copy received since the last one (None if none is owed)."""
        if not self.owed and not self.refused_owed:
            return None
        ack = CommandAck(
            src=src,
            seq=seq,
            t_ns=t_ns,
            agent=self.agent_id,
            command_ids=tuple(sorted(set(self.owed))),
            refused=tuple(sorted(set(self.refused_owed))),
        )
        self.owed, self.refused_owed = [], []
        return ack
