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


MAX_PLAN_VERSION = 2**31


@register_command
@dataclass(frozen=True)
class Replan:
    """A re-plan of the agent's flight from tick ``from_tick`` on (issues 33/34; docs/protocol.md,
    ``command``): the agent keeps the impulses of the plan in force (version ``base``) before
    ``from_tick``, drops its later ones and flies ``burn_ticks`` / ``dv_lvlh_mps`` (all at or
    after ``from_tick``) towards ``pro``; the plan becomes version ``version``. Refused when it
    comes too late to be flown from ``from_tick`` or when the agent's plan is not version
    ``base`` (a newer plan came first): so the ground always knows which plan is flown.
    Wire: ``ints = (from_tick, base, version, *burn_ticks)``, ``floats = pro + dv flattened``."""

    KIND: ClassVar[str] = "replan"
    from_tick: int
    base: int
    version: int
    pro: tuple[float, float, float, float, float]
    burn_ticks: tuple[int, ...]
    dv_lvlh_mps: tuple[tuple[float, float, float], ...]

    def to_wire(self) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """``ints``: from_tick, base, version, burn ticks; ``floats``: PRO, 3 per impulse."""
        ints = (self.from_tick, self.base, self.version, *self.burn_ticks)
        return ints, (*self.pro, *(c for dv in self.dv_lvlh_mps for c in dv))

    @classmethod
    def from_wire(cls, ints: tuple[int, ...], floats: tuple[float, ...]) -> Self:
        """Checks: versions in range, ``base < version``, 5 + 3 n finite floats, n increasing
        ticks at or after ``from_tick``."""
        if len(ints) < 3:
            raise ValueError("replan: ints = (from_tick, base, version, *burn_ticks)")
        from_tick, base, version, ticks = ints[0], ints[1], ints[2], tuple(ints[3:])
        if not 0 <= base < version <= MAX_PLAN_VERSION or from_tick < 0:
            raise ValueError("replan: need from_tick >= 0 and 0 <= base < version")
        n = len(ticks)
        if len(floats) != 5 + 3 * n:
            raise ValueError(f"replan: {n} burn ticks need 5 + 3 * {n} floats")
        if any(t < from_tick for t in ticks) or any(
            b <= a for a, b in zip(ticks, ticks[1:], strict=False)
        ):
            raise ValueError("replan: burn ticks must be increasing, at or after from_tick")
        if not all(math.isfinite(v) for v in floats):
            raise ValueError("replan: non-finite argument")
        p = floats[:5]
        dv = tuple((floats[5 + 3 * j], floats[6 + 3 * j], floats[7 + 3 * j]) for j in range(n))
        return cls(
            from_tick=from_tick,
            base=base,
            version=version,
            pro=(p[0], p[1], p[2], p[3], p[4]),
            burn_ticks=ticks,
            dv_lvlh_mps=dv,
        )
