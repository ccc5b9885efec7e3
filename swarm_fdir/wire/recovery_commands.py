"""The recovery command kinds (``ground.recovery``; docs/protocol.md, ``command``).

Registered in the command registry (``wire.commands``) on import; the agent's handlers are in
``agents/recovery.py``. Each kind carries ``on`` (1 apply, 0 undo: a cleared alarm undoes its
recovery). Pure: standard library only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Self

from swarm_fdir.wire.commands import register_command


def _flag(value: int, kind: str) -> bool:
    if value not in (0, 1):
        raise ValueError(f"{kind}: on must be 0 or 1")
    return bool(value)


@register_command
@dataclass(frozen=True)
class QuarantineSource:
    """Retract ``source``'s rows fused from shares after ``since_t_ns`` and count what it adds
    later at ``weight`` (``on``; ``InformationMap.quarantine``), or fuse them back (``not
    on``). Wire: ``ints = (source, since_t_ns, on)``, ``floats = (weight,)``."""

    KIND: ClassVar[str] = "quarantine_source"
    source: int
    since_t_ns: int
    on: bool
    weight: float = 0.0

    def to_wire(self) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """Three ints, one float."""
        return (self.source, self.since_t_ns, int(self.on)), (self.weight,)

    @classmethod
    def from_wire(cls, ints: tuple[int, ...], floats: tuple[float, ...]) -> Self:
        """Checks: a source id and a time >= 0, ``on`` 0 or 1, a weight in [0, 1]."""
        if len(ints) != 3 or len(floats) != 1 or ints[0] < 0 or ints[1] < 0:
            raise ValueError(
                "quarantine_source: ints = (source >= 0, since_t_ns >= 0, on), floats = (weight,)"
            )
        if not 0.0 <= floats[0] <= 1.0:
            raise ValueError("quarantine_source: weight must be in [0, 1]")
        return cls(
            source=ints[0], since_t_ns=ints[1], on=_flag(ints[2], cls.KIND), weight=floats[0]
        )


@register_command
@dataclass(frozen=True)
class Passivate:
    """Switch the agent's thrusters off (``on``) or back on: the sim applies no impulse to a
    passivated agent (``AgentStep.passivated``). Wire: ``ints = (on,)``."""

    KIND: ClassVar[str] = "passivate"
    on: bool

    def to_wire(self) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """One int."""
        return (int(self.on),), ()

    @classmethod
    def from_wire(cls, ints: tuple[int, ...], floats: tuple[float, ...]) -> Self:
        """Checks: one int, 0 or 1."""
        if len(ints) != 1 or floats:
            raise ValueError("passivate: ints = (on,)")
        return cls(on=_flag(ints[0], cls.KIND))


MAX_NAV_CORRECTION_M = 1e6


@register_command
@dataclass(frozen=True)
class NavCorrection:
    """The ground's estimate of the agent's navigation bias (LVLH, m): the agent subtracts it
    from its navigation position from now on (zeros: no correction). Wire: ``floats = bias``."""

    KIND: ClassVar[str] = "nav_correction"
    bias_lvlh_m: tuple[float, float, float]

    def to_wire(self) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """Three floats."""
        return (), self.bias_lvlh_m

    @classmethod
    def from_wire(cls, ints: tuple[int, ...], floats: tuple[float, ...]) -> Self:
        """Checks: three finite floats within ``MAX_NAV_CORRECTION_M``."""
        if ints or len(floats) != 3:
            raise ValueError("nav_correction: floats = (bx, by, bz) in m")
        if not all(math.isfinite(v) and abs(v) <= MAX_NAV_CORRECTION_M for v in floats):
            raise ValueError("nav_correction: components must be finite, |b| <= 1e6 m")
        return cls(bias_lvlh_m=(floats[0], floats[1], floats[2]))
