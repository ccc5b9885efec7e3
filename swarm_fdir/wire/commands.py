"""The registry of ground-to-agent command kinds and their typed arguments (docs/protocol.md,
``command``).

A :class:`~swarm_fdir.wire.schema.Command` carries its arguments as two flat, typed tuples
(``ints``, ``floats``): the wire stays one fixed message shape whatever the kind. Each kind names a
frozen arguments class that packs itself into those tuples (``to_wire``) and unpacks them with
checks (``from_wire``: ``ValueError`` naming what is wrong, so a malformed command is refused,
never crashes the agent). A new kind is one class here and :func:`register_command` (the agent's
handler is registered in ``agents/commands.py``). Pure: standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, Self


class CommandArgs(Protocol):
    """The typed arguments of one command kind."""

    KIND: ClassVar[str]

    def to_wire(self) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """``(ints, floats)`` as the command message carries them."""
        ...

    @classmethod
    def from_wire(cls, ints: tuple[int, ...], floats: tuple[float, ...]) -> Self:
        """The arguments from the message's tuples; ``ValueError`` if they do not fit."""
        ...


COMMAND_KINDS: dict[str, type[CommandArgs]] = {}
"""Every command kind by name (``Command.command``)."""


def register_command(cls: type[CommandArgs]) -> type[CommandArgs]:
    """Add a command kind to the registry (a class decorator); names are unique."""
    if not cls.KIND or cls.KIND in COMMAND_KINDS:
        raise ValueError(f"command kind {cls.KIND!r}: give a new, non-empty KIND")
    COMMAND_KINDS[cls.KIND] = cls
    return cls


def parse_args(kind: str, ints: tuple[int, ...], floats: tuple[float, ...]) -> CommandArgs:
    """The typed arguments of a received command; ``ValueError`` for an unknown kind or bad
    arguments (the agent refuses the command, naming the reason)."""
    cls = COMMAND_KINDS.get(kind)
    if cls is None:
        raise ValueError(f"unknown command kind {kind!r}")
    return cls.from_wire(ints, floats)


@register_command
@dataclass(frozen=True)
class Ping:
    """No action: the agent executes (and acks) it. A link check, and the channel's test."""

    KIND: ClassVar[str] = "ping"

    def to_wire(self) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """No arguments."""
        return (), ()

    @classmethod
    def from_wire(cls, ints: tuple[int, ...], floats: tuple[float, ...]) -> Self:
        """Only empty tuples."""
        if ints or floats:
            raise ValueError("ping takes no arguments")
        return cls()


MAX_IMPULSES = 256


@register_command
@dataclass(frozen=True)
class FlyPlan:
    """The agent's assigned PRO and its impulse schedule (issue 33, docs/planning.md).

    ``pro``: ``(rho_x, rho_y, rho_z, alpha, beta)`` in m and rad (``inspection.orbits.Pro``);
    ``burn_ticks[j]``: the tick of impulse ``j`` (strictly increasing), ``dv_lvlh_mps[j]`` its
    commanded delta-v (LVLH, m/s). Wire: ``ints = burn_ticks``, ``floats = pro + dv flattened``.
    """

    KIND: ClassVar[str] = "fly_plan"
    pro: tuple[float, float, float, float, float]
    burn_ticks: tuple[int, ...]
    dv_lvlh_mps: tuple[tuple[float, float, float], ...]

    def to_wire(self) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """``ints``: burn ticks; ``floats``: the PRO's 5 parameters, then 3 per impulse."""
        return self.burn_ticks, (*self.pro, *(c for dv in self.dv_lvlh_mps for c in dv))

    @classmethod
    def from_wire(cls, ints: tuple[int, ...], floats: tuple[float, ...]) -> Self:
        """Checks: 5 + 3 n finite floats for n increasing non-negative ticks."""
        n = len(ints)
        if n > MAX_IMPULSES or len(floats) != 5 + 3 * n:
            raise ValueError(f"fly_plan: {n} burn ticks need 5 + 3 * {n} floats")
        if any(t < 0 for t in ints) or any(b <= a for a, b in zip(ints, ints[1:], strict=False)):
            raise ValueError("fly_plan: burn ticks must be non-negative and increasing")
        if not all(math.isfinite(v) for v in floats):
            raise ValueError("fly_plan: non-finite argument")
        p = floats[:5]
        dv = tuple((floats[5 + 3 * j], floats[6 + 3 * j], floats[7 + 3 * j]) for j in range(n))
        return cls(pro=(p[0], p[1], p[2], p[3], p[4]), burn_ticks=tuple(ints), dv_lvlh_mps=dv)
