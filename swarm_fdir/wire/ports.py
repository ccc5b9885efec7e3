"""The typed seams of a node process: what its shell needs of a core, a bus and a recorder.

A process is a pure core driven by a thin shell (``wire.runtime``, ``wire.shell``,
``sim/node.py``, the in-process harness). The shell talks to three things through these
protocols only, so the runtime imports neither Zenoh nor Rerun:

* :class:`NodeCore` -- the core (``agents.core.AgentCore``, ``ground.core.GroundCore``,
  ``comms.core.CommsCore``, ``sim.core.SimCore``);
* :class:`BusPort` -- the transport as the node loop uses it (``wire.bus.Bus``);
* :class:`RecorderPort` -- the node's recording (``wire.viz.Recorder`` and its subclasses).

Pure: standard library and the wire types only.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Literal, Protocol, runtime_checkable

from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.schema import Message
from swarm_fdir.wire.telemetry import Telemetry

RejectLog = Callable[[str, str, str], None]
"""``log(source, reason, detail)``: how a shell reports a rejected input (``RateLimitedLog``)."""


class Rejects(Protocol):
    """Anything that counts rejected inputs by reason (a core, or a test's counter)."""

    def reject(self, reason: str) -> None:
        """Count one rejected input."""
        ...


@runtime_checkable
class NodeCore(Protocol):
    """What a shell needs of a core.

    A core is a state machine: messages in (:meth:`accept`), messages out (:meth:`step` once
    :meth:`ready`). It never sleeps, reads the clock or publishes. Rejected input is counted in
    :attr:`rejected` by reason; events and telemetry are drained by the shell after every step.
    """

    events: list[RunEvent]
    telemetry: list[Telemetry]

    @property
    def stopped(self) -> bool:
        """The core is done (the run's stop arrived)."""
        ...

    def subscriptions(self) -> list[Topic]:
        """Topics the core reads (``keys.topic_key`` turns them into key expressions)."""
        ...

    def publishes(self) -> list[Topic]:
        """Topics the core writes (the handshake waits for their subscribers)."""
        ...

    def accept(self, msg: Message) -> None:
        """Take one decoded, contract-checked message."""
        ...

    def reject(self, reason: str) -> None:
        """Count a message the shell rejected before the core saw it."""
        ...

    @property
    def rejected(self) -> dict[str, int]:
        """Rejected messages by reason."""
        ...

    def ready(self) -> bool:
        """Whether :meth:`step` can run (every input of the current tick is in)."""
        ...

    def step(self) -> list[tuple[Topic, Message]]:
        """Advance one tick; ``(topic, message)`` pairs to publish."""
        ...

    def summary(self) -> dict:
        """The core's part of ``summary.json``."""
        ...


class BusEvent(Protocol):
    """One item of a bus's inbox (``wire.bus.Event``)."""

    @property
    def kind(self) -> Literal["sample", "alive", "gone"]:
        """A put on a subscribed key, or a watched liveliness token appearing or vanishing."""
        ...

    @property
    def key(self) -> str:
        """The concrete key of the sample or token."""
        ...

    @property
    def payload(self) -> bytes:
        """The sample's bytes (empty for liveliness events)."""
        ...


class BusPort(Protocol):
    """The transport as a node loop uses it (``wire.bus.Bus``)."""

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key``."""
        ...

    def get(self, timeout_s: float | None) -> BusEvent | None:
        """The next inbox item, or None after ``timeout_s``."""
        ...

    def peers(self) -> list[str]:
        """The sessions this one is connected to (empty: its own link is gone)."""
        ...


class RecorderPort(Protocol):
    """A node's recording as the shell feeds it (``wire.viz.Recorder``)."""

    def events(self, events: list[dict]) -> None:
        """Log events (their JSON objects: ``RunEvent.as_dict``)."""
        ...

    def consume(self, telemetry: Sequence[Telemetry]) -> None:
        """Handle a core's telemetry records."""
        ...

    def close(self) -> None:
        """Flush and close the recording."""
        ...


@runtime_checkable
class RefusalAware(Protocol):
    """A core that is told which of its inputs the shell refused (the comms proxy): a refused
    bundle its clock names is its sender's loss for the tick, not a stall."""

    def refused(self, publisher: str, tick: int | None, fingerprint: int, reason: str) -> None:
        """``publisher``'s message for ``tick`` with wire fingerprint ``fingerprint`` was refused."""
        ...


class CoreOutputs:
    """What every core keeps for its shell (:class:`NodeCore`): the inputs it rejected, by
    reason, and the events and telemetry the shell drains after every step."""

    def __init__(self) -> None:
        self.rejected: dict[str, int] = {}
        self.rejected_from: dict[str, dict[str, int]] = {}  # sender -> reason -> count
        self.events: list[RunEvent] = []
        self.telemetry: list[Telemetry] = []

    def reject(self, reason: str) -> None:
        """Count a rejected input."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def reject_from(self, source: str, reason: str) -> None:
        """Count a rejected input whose sender is known (the node its key or its bundle names:
        in plain mode a claim, with ``--secure`` the authenticated publisher), by sender too --
        so a run's summary can tell a faulty agent's own refused messages from an attack's
        (``app.outputs.tampering``)."""
        self.reject(reason)
        counts = self.rejected_from.setdefault(source, {})
        counts[reason] = counts.get(reason, 0) + 1
