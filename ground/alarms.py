"""The alarm modes of one agent as an explicit state machine, and the events that leave the detector.

Modes (``Mode``)::

    NOMINAL --raise--> ALARM_UNKNOWN --identify--> ALARM_TYPED --revise--> ALARM_TYPED
       ^                    |                          |
       +-------clear--------+-----------clear----------+        (transmitter loss never clears)

Inputs per report window (``WindowVerdict``): whether the window is anchored (its psi snapshot
reached the ground), whether ``H_m > tau`` (``exceeded``), the fault types whose signature the
window shows (``candidates``), and whether the position residual is below its threshold.
Counters: ``exceed_run`` (consecutive anchored exceedances), ``type_runs[t]`` (consecutive
windows showing ``t``), ``clean_run`` (consecutive anchored windows with neither).

Rules, evaluated in this order, at most one fires per window:

* R0 counters: an unanchored window neither counts nor resets ``exceed_run`` / ``clean_run``
  (no data for the H test), except that a candidate resets ``clean_run``; an exceedance in the
  other direction than the run's (``improved`` after ``deteriorating`` or back) starts a new
  run of 1: a fault adds or removes information one way, while a healthy agent that saw some
  POIs a tick earlier than its shadow shows ``+x`` in one window and ``-x`` in the next (held-out
  case 5620: 0.29 improved, then 0.15 deteriorating, over a threshold of 0.13 at 5 s ticks);
* R1 raise (NOMINAL): some type confirmed (``type_runs >= persistence``, or proven this window
  by an exact test -- the share check of ``ground.sharecheck`` -- which needs no persistence;
  or, with none, a
  persisting H test on "improved" windows that nothing but the report explains -- a psi ratio
  above its threshold, or no telemetry signature at all (``ground.candidates.unexplained_gain``): a
  spurious report) -> ALARM_TYPED with the first confirmed type in schema order; else
  ``exceed_run >= persistence`` -> ALARM_UNKNOWN;
* R2 identify (ALARM_UNKNOWN): a type confirmed -> ALARM_TYPED;
* R3 revise (ALARM_TYPED, type not transmitter_loss): the current type's signature is absent this
  window and another type is confirmed for ``REVISE_RUNS`` windows -> ALARM_TYPED(new type);
* R4 clear (any ALARM, type not transmitter_loss): ``clean_run >= CLEAR_RUNS * persistence`` and
  the position residual below its threshold -> NOMINAL (the alarm keeps ``cleared_t_s``).

The silence monitor (transmitter loss) drives the same machine through :meth:`AgentAlarms.silent`:
NOMINAL -> ALARM_TYPED(transmitter_loss), ALARM_UNKNOWN -> identified as transmitter loss.
The ground's count of an agent's refused messages drives it through :meth:`AgentAlarms.refused`
(docs/protocol.md, "A refused message is its sender's loss"): NOMINAL -> ALARM_TYPED(invalid
messages), ALARM_UNKNOWN -> identified, ALARM_TYPED of a type that may clear -> revised (a refusal
is a proof, no false-alarm rate to control); neither type ever clears. A refused claim of more
than physics gives (an impossible claim) drives it through :meth:`AgentAlarms.inflated` the same
way to a spurious report, held: never cleared nor revised by the windows.

Events leave the detector as frozen :class:`FdirEvent`; ``as_dict()`` is the JSON line of
``events.jsonl`` (format unchanged; the base of every run event: ``wire.events.RunEvent``).
Pure: standard library, the run-event base and the fault registry (``scenario.faults``) only.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from swarm_fdir.scenario.faults import FAULTS, Signature, of_signature
from swarm_fdir.wire.events import RunEvent

REVISE_RUNS = 4
CLEAR_RUNS = 3
NEVER_CLEARS: frozenset[str] = frozenset(k.name for k in FAULTS if not k.clears)
"""Types whose alarm never clears nor is revised (``scenario.faults``: a lost transmitter)."""
SILENT_TYPE: str = of_signature(Signature.SILENCE).name
"""The type the silence monitor confirms."""
REFUSED_TYPE: str = of_signature(Signature.REFUSED).name
"""The type the count of an agent's refused messages confirms."""
UNEXPLAINED_GAIN_TYPE: str = of_signature(Signature.INFLATED_CLAIM).name
"""The type a persisting, otherwise unexplained "improved" H test confirms."""
INFLATED_CLAIM_CAUSES: frozenset[str] = frozenset({"impossible_claim"})
"""Refusals that prove a spurious report (:meth:`AgentAlarms.inflated`): a report or share that
claims more information, images or closeness than any sensor gives (``wire.schema.
claim_problem``) is the liar's claim taken past physics, not a corrupted message. A negative,
non-finite or falling sum, or a bundle comms refused, stays :data:`REFUSED_TYPE`."""


class Mode(enum.Enum):
    """Alarm mode of one agent."""

    NOMINAL = "nominal"
    ALARM_UNKNOWN = "alarm_unknown"
    ALARM_TYPED = "alarm_typed"


@dataclass(frozen=True, kw_only=True)
class FdirEvent(RunEvent):
    """An event that leaves the detector (alarm raised, identified, revised, cleared; global).

    Attributes:
        kind: ``alarm_raised | fault_identified | fault_revised | alarm_cleared | global_alarm``.
        t_ns: the ground's time of decision [ns].
        agent: the agent (``None`` for the global alarm).
        type: the fault type (``None`` for the global alarm).
        detail: the other JSON fields (evidence time, performance, metric, threshold, ...).
    """

    kind: str
    agent: int | None = None
    type: str | None = None
    detail: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    def as_dict(self) -> dict[str, Any]:
        """The event's JSON object (the ``events.jsonl`` format)."""
        out: dict[str, Any] = {"t_ns": self.t_ns}
        if self.agent is not None:
            out["agent"] = self.agent
        out.update(self.detail)
        out["kind"] = self.kind
        if self.type is not None:
            out["type"] = self.type
        return out


def event(kind: str, t_ns: int, agent: int | None, type_: str | None, **detail: Any) -> FdirEvent:
    """An :class:`FdirEvent` with a read-only ``detail``."""
    return FdirEvent(
        kind=kind, t_ns=t_ns, agent=agent, type=type_, detail=MappingProxyType(dict(detail))
    )


@dataclass(frozen=True)
class WindowVerdict:
    """What one report window says, as the state machine needs it."""

    anchored: bool
    exceeded: bool
    candidates: tuple[str, ...]
    position_ok: bool
    proven: tuple[str, ...] = ()  # types an exact (non-statistical) test proved this window
    direction: int = 0  # +1 "improved" (dH > dH_pred), -1 "deteriorating", 0 unknown


@dataclass
class AgentAlarms:
    """The state machine of one agent (rules R0-R4 in the module doc).

    Args:
        fault_types: every type in schema order (the order ties are broken in).
        persistence: consecutive windows needed to confirm.
    """

    fault_types: tuple[str, ...]
    persistence: int
    mode: Mode = Mode.NOMINAL
    type: str | None = None
    exceed_run: int = 0
    exceed_sign: int = 0  # the direction of the current exceedance run
    clean_run: int = 0
    type_runs: dict[str, int] = field(default_factory=dict)
    held: bool = False  # typed by a proof outside the windows (:meth:`inflated`): the windows
    # neither revise nor clear it

    def confirmed(self) -> list[str]:
        """Types whose signature persisted ``persistence`` windows, in schema order."""
        return [t for t in self.fault_types if self.type_runs.get(t, 0) >= self.persistence]

    def count(self, v: WindowVerdict) -> None:
        """R0: update the counters with a window."""
        exceeded = v.exceeded and v.anchored
        if v.anchored:
            flipped = exceeded and self.exceed_run and v.direction * self.exceed_sign < 0
            self.exceed_run = (1 if flipped else self.exceed_run + 1) if exceeded else 0
            self.exceed_sign = v.direction if exceeded else 0
            self.clean_run = self.clean_run + 1 if not v.candidates and not exceeded else 0
        elif v.candidates:
            self.clean_run = 0
        for t in self.fault_types:
            self.type_runs[t] = self.type_runs.get(t, 0) + 1 if t in v.candidates else 0
            if t in v.proven:  # a proof needs no persistence (no false-alarm rate to control)
                self.type_runs[t] = max(self.type_runs[t], self.persistence)

    def step(self, v: WindowVerdict, unexplained_gain: bool = False) -> str | None:
        """Apply R0-R4 for one window; returns the transition's event kind (or ``None``).

        ``unexplained_gain``: the window is "improved" and nothing but the report explains it
        (``ground.candidates.unexplained_gain``); when the H test has persisted and no signature is
        confirmed, that confirms a spurious report.
        """
        self.count(v)
        confirmed = self.confirmed()
        if (
            not confirmed
            and unexplained_gain
            and v.exceeded
            and v.anchored
            and self.exceed_run >= self.persistence
        ):
            confirmed = [UNEXPLAINED_GAIN_TYPE]
        if self.mode is Mode.NOMINAL:
            if confirmed:
                self.mode, self.type = Mode.ALARM_TYPED, confirmed[0]
                return "alarm_raised"
            if self.exceed_run >= self.persistence:
                self.mode, self.type = Mode.ALARM_UNKNOWN, "unknown"
                return "alarm_raised"
            return None
        if self.mode is Mode.ALARM_UNKNOWN and confirmed:
            self.mode, self.type = Mode.ALARM_TYPED, confirmed[0]
            return "fault_identified"
        if (
            self.mode is Mode.ALARM_TYPED
            and confirmed
            and self.type not in v.candidates
            and self.type_runs.get(confirmed[0], 0) >= REVISE_RUNS
            and self.type not in NEVER_CLEARS
            and not self.held
        ):
            self.type = confirmed[0]
            return "fault_revised"
        if (
            self.type not in NEVER_CLEARS
            and not self.held
            and self.clean_run >= CLEAR_RUNS * self.persistence
            and v.position_ok
        ):
            self.mode, self.type = Mode.NOMINAL, None
            return "alarm_cleared"
        return None

    def silent(self) -> str | None:
        """The silence monitor confirmed a transmitter loss; returns the event kind or ``None``."""
        return self._proven(SILENT_TYPE, revise=False)

    def refused(self) -> str | None:
        """The agent's refused messages reached the ground's count (or one was a proven lie);
        returns the event kind or ``None`` (already typed so, or a lost transmitter)."""
        return self._proven(REFUSED_TYPE, revise=True)

    def inflated(self) -> str | None:
        """A report or share of the agent claimed more than any sensor gives
        (:data:`INFLATED_CLAIM_CAUSES`): a proven spurious report, raised, identified or revised
        like :meth:`refused` and then held -- a proof has no false-alarm rate to control, so
        clean windows after it (the agent's refused reports make none) never clear it. Returns
        the event kind or ``None``."""
        kind = self._proven(UNEXPLAINED_GAIN_TYPE, revise=True)
        if self.type == UNEXPLAINED_GAIN_TYPE:
            self.held = True
        return kind

    def _proven(self, type_: str, *, revise: bool) -> str | None:
        """A type confirmed outside the windows: raise, identify or (``revise``) revise."""
        if self.mode is Mode.NOMINAL:
            self.mode, self.type = Mode.ALARM_TYPED, type_
            return "alarm_raised"
        if self.mode is Mode.ALARM_UNKNOWN:
            self.mode, self.type = Mode.ALARM_TYPED, type_
            return "fault_identified"
        if revise and self.type != type_ and self.type not in NEVER_CLEARS:
            self.type = type_
            return "fault_revised"
        return None
