"""What the detector sees of the ground, and what it hands back (the seam of ``ground.core``).

The ground builds a :class:`GroundView` for every call into its detector -- only what the
detector may read: the ground's tick, the reports held per agent, the information shares of the
current tick and the ground map's cost -- and receives a :class:`Detected`: the events and the
telemetry the detector produced, which the ground records in that order. The detector writes
into no list of the ground's. Pure: standard library only.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from swarm_fdir.ground.alarms import FdirEvent
from swarm_fdir.wire.schema import Report
from swarm_fdir.wire.telemetry import Telemetry

Share = tuple[int, int, tuple[int, ...], Any]
"""An information share as the ground received it: ``(agent, epoch_tick, sources, rows)``."""


@dataclass(frozen=True)
class GroundView:
    """The ground as its detector sees it at one call.

    Attributes:
        tick: the ground's current tick.
        reports: per agent, the reports held (``seq -> Report``).
        shares: the information shares of this tick -- at a report, those received so far in
            the tick (a share in the same bundle is read before the report); at the end of the
            tick, all of them (the ground forgets them after the call).
        map_cost: the ground map's information cost ``H`` now (a query).
    """

    tick: int
    reports: Sequence[Mapping[int, Report]]
    shares: tuple[Share, ...]
    map_cost: Callable[[], float]


@dataclass(frozen=True)
class Detected:
    """What one detector call produced, for the ground to record (events, then telemetry)."""

    events: tuple[FdirEvent, ...] = ()
    telemetry: tuple[Telemetry, ...] = ()
