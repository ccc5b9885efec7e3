"""The fault registry: every fault type defined once (docs/scenario.md, "faults"; docs/fdir.md).

Each :class:`FaultKind` says everything the rest of the code needs to know about one type: its
name in the scenario file, the unit and bounds of its magnitude in the file and the conversion to
SI, its nominal value, the truth effect the sim applies (:class:`Effect`), whether an alarm of
that type may ever clear, the detector signature that identifies it (:class:`Signature`), how a
report writes its magnitude, whether it takes a ``mode`` and how a size study scales it
(:class:`Sizing`). The parser, the sim's fault plan, the detector, the alarm machine and the
studies read this table; adding a type means one entry here, its truth effect in
``sim/faults.py`` (for a new :class:`Effect`), its detector signature and its test.

Pure: standard library only.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Final

__all__ = [
    "FAULTS",
    "FAULT_BY_NAME",
    "INSPECTION_SENSOR",
    "INVALID_MESSAGES",
    "NAV_SENSOR",
    "ORBIT_ACTUATOR",
    "POINTING_ACTUATOR",
    "RECOVERY_REASONS",
    "SPURIOUS_REPORT",
    "STUDIED",
    "TRANSMITTER_LOSS",
    "Effect",
    "FaultKind",
    "Recovery",
    "FaultMode",
    "Signature",
    "Sizing",
    "label_of",
    "of_effect",
    "of_signature",
]


class Effect(enum.Enum):
    """The truth channel a fault acts on (the sim's ``FaultPlan`` dispatches on it)."""

    VELOCITY_IMPULSE = "velocity_impulse"  # random velocity impulses (LVLH, m/s)
    POINTING_ERROR = "pointing_error"  # a random tilt of the boresight every tick (rad)
    CAMERA_VARIANCE = "camera_variance"  # the camera's variance multiplied
    NAV_BIAS = "nav_bias"  # a fixed navigation position bias (m, random direction)
    REPORT_GAIN = "report_gain"  # the agent lies about its information (multiplier)
    TX_OFF = "tx_off"  # nothing leaves the agent's radio
    CORRUPT_REPORT = "corrupt_report"  # the agent's reports carry a non-finite H_i


class Signature(enum.Enum):
    """The detector test whose persistence identifies a type (``ground.fdir``, docs/fdir.md)."""

    SENSOR_RATIO = "sensor_ratio"  # realised vs nominal information per measured range
    MOVING_OFFSET = "moving_offset"  # velocity off the PRO, or a position offset that moves
    STILL_OFFSET = "still_offset"  # a still position offset with the velocity on the PRO
    POINTING = "pointing"  # attitude off the command
    INFLATED_CLAIM = "inflated_claim"  # closer ranges / more H than possible (share check, psi)
    SILENCE = "silence"  # reports and shares missing beyond the link losses
    REFUSED = "refused"  # its messages refused: invalid, crowded out, or a claim no sensor gives


class Recovery(enum.Enum):
    """The recovery policy the ground applies once a type is identified (``ground.recovery``;
    docs/fdir.md, "Recovery"). Each entry's reason is in :data:`RECOVERY_REASONS`."""

    QUARANTINE = "quarantine"  # stop fusing the source's rows, retract them since the evidence
    NAV_UPLINK = "nav_uplink"  # send the agent the ground's estimate of its navigation bias
    PASSIVATE = "passivate"  # switch the faulty thrusters off, re-plan the others around it
    RETASK = "retask"  # hand its POIs to the others, weight its data by what it is worth
    REPLAN_AROUND = "replan_around"  # it cannot be commanded: re-plan the others around it


RECOVERY_REASONS: Final[Mapping[Recovery, str]] = MappingProxyType(
    {
        Recovery.QUARANTINE: (
            "a liar's rows are fused into the ground's map and, through the shares, into every "
            "peer's: its claims make H_ground (and the peers' pointing) believe the inspection "
            "is further along than it is; the per-source bookkeeping retracts exactly its rows"
        ),
        Recovery.NAV_UPLINK: (
            "a still position offset is a bias the ground has already estimated (the offset "
            "from the PRO); the agent subtracting it points and plans from its true position"
        ),
        Recovery.PASSIVATE: (
            "random impulses drive the agent off its PRO for good (paper_actuator_attack_1: out "
            "of the ground's range at 4,655 s); thrusters off stop them, and the others cover "
            "its POIs"
        ),
        Recovery.RETASK: (
            "its camera or pointing still yields some information: its POIs go to the others "
            "and its data count for what they are worth, not for what was planned"
        ),
        Recovery.REPLAN_AROUND: (
            "nothing it sends arrives and nothing can be sent to it that it would acknowledge: "
            "only the others can be re-planned"
        ),
    }
)
"""Why each recovery policy fits the types that name it (docs/fdir.md, "Recovery")."""


class Sizing(enum.Enum):
    """How a fraction of the nominal magnitude is formed (``studies.minfault``)."""

    ADDITIVE = "additive"  # fraction * nominal (healthy: 0)
    MULTIPLIER = "multiplier"  # 1 + fraction * (nominal - 1) (healthy: 1)
    DURATION = "duration"  # no magnitude: sized by the outage length


DEFAULT_MODE: Final = "scaled"
"""``faults[].mode`` when the file gives none: every type's original behaviour (the name is the
spurious report's historical default; for the other types it means "as before")."""


@dataclass(frozen=True, kw_only=True)
class FaultMode:
    """One way a type acts (``faults[].mode``), with its own nominal magnitude.

    Attributes:
        name: the mode's value in the file (the first mode of a type is :data:`DEFAULT_MODE`).
        nominal_si: the magnitude used when the file gives none (SI).
        ramps: whether ``faults[].ramp_s`` is allowed (an incipient fault growing from healthy).
        doc: one line for docs/scenario.md and parser messages.
    """

    name: str
    nominal_si: float
    ramps: bool = True
    doc: str


@dataclass(frozen=True, kw_only=True)
class FaultKind:
    """One fault type.

    Attributes:
        name: ``faults[].type`` in the scenario file (and the type the detector reports).
        label: its name in words, for the reports' readers (default: the name, spaced).
        si_unit: the unit of the stored (SI) magnitude (``scenario.MAGNITUDE_UNIT``).
        file_unit: the unit of ``faults[].magnitude`` in the file (parser messages).
        lo, hi, lo_open, hi_open: allowed magnitude range in file units.
        to_si, from_si: file unit -> SI and back (identity except for pointing, in degrees).
        nominal_si: the magnitude used when the file gives none (SI).
        effect: the truth channel the sim applies it on.
        clears: whether an alarm of this type may clear (a lost transmitter never does).
        signature: the detector test that identifies it.
        report_size: the report's magnitude text, a ``str.format`` template of the file-unit
            value (``None``: the type has no magnitude to write).
        sizing: how ``studies.minfault`` scales it.
        recovery: the policy the ground applies once the type is identified (``[recovery]
            enabled``; ``ground.recovery``).
        modes: the type's modes, the default (:data:`DEFAULT_MODE`, nominal ``nominal_si``)
            first; ``takes_mode`` is true where there is more than one.
        studied: whether the studies' random suites and default campaign grids draw it (a type
            added after studies were published is not, so their draws stay the same).
    """

    name: str
    label: str = ""
    si_unit: str
    file_unit: str
    lo: float
    hi: float
    lo_open: bool = False
    hi_open: bool = False
    to_si: Callable[[float], float] = float
    from_si: Callable[[float], float] = float
    nominal_si: float
    effect: Effect
    clears: bool = True
    signature: Signature
    report_size: str | None
    sizing: Sizing
    recovery: Recovery
    modes: tuple[FaultMode, ...] = ()
    studied: bool = True

    def __post_init__(self) -> None:
        if not self.label:
            object.__setattr__(self, "label", self.name.replace("_", " "))
        if not self.modes:
            default = FaultMode(
                name=DEFAULT_MODE,
                nominal_si=self.nominal_si,
                ramps=self.sizing is not Sizing.DURATION,
                doc="as before",
            )
            object.__setattr__(self, "modes", (default,))
        if self.modes[0].name != DEFAULT_MODE or self.modes[0].nominal_si != self.nominal_si:
            raise ValueError(f"{self.name}: the first mode must be {DEFAULT_MODE!r} at nominal")

    @property
    def corrupts_messages(self) -> bool:
        """Whether the fault makes the agent publish messages the wire's validation refuses (a
        non-finite ``H_i``): only ``decode`` finds it, so an in-process run of a scenario with
        such a fault routes every message through its bytes (``app.harness``), as processes do."""
        return self.effect is Effect.CORRUPT_REPORT

    @property
    def takes_mode(self) -> bool:
        """Whether ``faults[].mode`` is allowed (the type has more than one mode)."""
        return len(self.modes) > 1

    @property
    def mode_names(self) -> tuple[str, ...]:
        """The allowed ``faults[].mode`` values, the default first."""
        return tuple(m.name for m in self.modes)

    def mode(self, name: str) -> FaultMode:
        """The mode called ``name`` (``KeyError`` if the type has none such)."""
        for m in self.modes:
            if m.name == name:
                return m
        raise KeyError(name)

    def bounds(self) -> dict[str, Any]:
        """The magnitude range as the parser's ``number`` keywords (file units)."""
        out: dict[str, Any] = {"lo": self.lo, "hi": self.hi}
        if self.lo_open:
            out["lo_open"] = True
        if self.hi_open:
            out["hi_open"] = True
        return out

    def magnitude_text(self, magnitude_si: float) -> str:
        """The magnitude as a report writes it (file units; empty without a magnitude)."""
        if self.report_size is None:
            return ""
        return self.report_size.format(self.from_si(float(magnitude_si)))


ORBIT_ACTUATOR: Final = FaultKind(
    name="orbit_actuator",
    label="orbit actuator fault",
    si_unit="m/s",
    file_unit="m/s, 1-sigma impulse every 60 s",
    lo=0.0,
    hi=100.0,
    nominal_si=0.05,  # m/s, 1-sigma of one random velocity impulse every 60 s
    effect=Effect.VELOCITY_IMPULSE,
    signature=Signature.MOVING_OFFSET,
    report_size=", {:.3g} m/s 1-sigma impulses",
    sizing=Sizing.ADDITIVE,
    recovery=Recovery.PASSIVATE,
    modes=(
        FaultMode(name=DEFAULT_MODE, nominal_si=0.05, doc="random impulses (noise)"),
        FaultMode(
            name="bias",
            nominal_si=0.005,  # m/s per 60 s in a fixed direction: ~8e-5 m/s^2 of thrust bias
            doc="a constant thruster bias: the same impulse, in one fixed LVLH direction, "
            "every 60 s",
        ),
    ),
)
POINTING_ACTUATOR: Final = FaultKind(
    name="pointing_actuator",
    label="pointing actuator fault",
    si_unit="deg in the file, rad inside",
    file_unit="deg, 1-sigma",
    lo=0.0,
    hi=90.0,
    hi_open=True,
    to_si=math.radians,
    from_si=math.degrees,
    nominal_si=math.radians(15.0),  # rad (15 deg in the file), 1-sigma, per tick
    effect=Effect.POINTING_ERROR,
    signature=Signature.POINTING,
    report_size=", {:.3g} deg 1-sigma",
    sizing=Sizing.ADDITIVE,
    recovery=Recovery.RETASK,
    modes=(
        FaultMode(name=DEFAULT_MODE, nominal_si=math.radians(15.0), doc="random tilts"),
        FaultMode(
            name="stuck",
            nominal_si=0.0,  # no magnitude: the camera keeps its attitude at the fault start
            ramps=False,
            doc="a stuck attitude: the camera frozen at its attitude at the fault start",
        ),
    ),
)
INSPECTION_SENSOR: Final = FaultKind(
    name="inspection_sensor",
    label="degraded inspection camera",
    si_unit="variance multiplier",
    file_unit="variance multiplier",
    lo=0.0,
    lo_open=True,
    hi=1e6,
    nominal_si=4.0,  # variance multiplier (a quarter of the information)
    effect=Effect.CAMERA_VARIANCE,
    signature=Signature.SENSOR_RATIO,
    report_size=", x{:.3g}",
    sizing=Sizing.MULTIPLIER,
    recovery=Recovery.RETASK,
)
NAV_SENSOR: Final = FaultKind(
    name="nav_sensor",
    label="navigation bias",
    si_unit="m",
    file_unit="m",
    lo=0.0,
    hi=1e6,
    nominal_si=10.0,  # m, navigation position bias along a fixed random direction
    effect=Effect.NAV_BIAS,
    signature=Signature.STILL_OFFSET,
    report_size=", {:.3g} m bias",
    sizing=Sizing.ADDITIVE,
    recovery=Recovery.NAV_UPLINK,
)
SPURIOUS_REPORT: Final = FaultKind(
    name="spurious_report",
    label="spurious progress reports",
    si_unit="multiplier on H_i increments",
    file_unit="multiplier",
    lo=0.0,
    hi=1e6,
    nominal_si=3.0,  # multiplier on the reported H_i increments
    effect=Effect.REPORT_GAIN,
    signature=Signature.INFLATED_CLAIM,
    report_size=", x{:.3g}",
    sizing=Sizing.MULTIPLIER,
    recovery=Recovery.QUARANTINE,
    modes=(
        FaultMode(name=DEFAULT_MODE, nominal_si=3.0, doc="the reported H_i increments scaled"),
        FaultMode(
            name="consistent",
            nominal_si=3.0,
            doc="the booked information scaled, ranges booked as if closer",
        ),
        FaultMode(
            name="counts",
            nominal_si=3.0,
            doc="each image booked this many times (observation counts, information and range "
            "sums inflated alike)",
        ),
    ),
)
TRANSMITTER_LOSS: Final = FaultKind(
    name="transmitter_loss",
    label="transmitter loss",
    si_unit="none (must be 0)",
    file_unit="no magnitude",
    lo=0.0,
    hi=0.0,
    nominal_si=0.0,  # no magnitude: nothing leaves the agent
    effect=Effect.TX_OFF,
    clears=False,
    signature=Signature.SILENCE,
    report_size=None,
    sizing=Sizing.DURATION,
    recovery=Recovery.REPLAN_AROUND,
)

INVALID_MESSAGES: Final = FaultKind(
    name="invalid_messages",
    si_unit="none (must be 0)",
    file_unit="no magnitude",
    lo=0.0,
    hi=0.0,
    nominal_si=0.0,  # no magnitude: every report carries H_i = NaN while it acts
    effect=Effect.CORRUPT_REPORT,
    clears=False,  # a healthy agent never sends a message its receivers refuse
    signature=Signature.REFUSED,
    report_size=None,
    sizing=Sizing.DURATION,
    recovery=Recovery.QUARANTINE,
    studied=False,
)
"""An agent whose messages are refused (docs/protocol.md, "A refused message is its sender's
loss"): injected as reports with a non-finite ``H_i`` (a corrupted onboard computer), identified
by the count of refusals -- those of the comms proxy (``Mail.lost``) and the ground's physics
bounds on claims (``wire.claims``) -- never by a window statistic, and never cleared."""

FAULTS: Final[tuple[FaultKind, ...]] = (
    ORBIT_ACTUATOR,
    POINTING_ACTUATOR,
    INSPECTION_SENSOR,
    NAV_SENSOR,
    SPURIOUS_REPORT,
    TRANSMITTER_LOSS,
    INVALID_MESSAGES,
)
"""Every fault type in the schema's order (the order the alarm machine breaks ties in)."""

STUDIED: Final[tuple[FaultKind, ...]] = tuple(k for k in FAULTS if k.studied)
"""The types the studies draw (``FaultKind.studied``)."""

FAULT_BY_NAME: Final[Mapping[str, FaultKind]] = MappingProxyType({k.name: k for k in FAULTS})
"""The registry by ``faults[].type``."""

_BY_EFFECT: Final[Mapping[Effect, FaultKind]] = MappingProxyType({k.effect: k for k in FAULTS})
_BY_SIGNATURE: Final[Mapping[Signature, FaultKind]] = MappingProxyType(
    {k.signature: k for k in FAULTS}
)


def label_of(type_name: str) -> str:
    """The human label of fault type ``type_name`` (the name itself if this version does not
    know it: a summary written by another version)."""
    kind = FAULT_BY_NAME.get(type_name)
    return kind.label if kind is not None else type_name


def of_effect(effect: Effect) -> FaultKind:
    """The fault type acting on truth channel ``effect``."""
    return _BY_EFFECT[effect]


def of_signature(signature: Signature) -> FaultKind:
    """The fault type the detector signature ``signature`` identifies."""
    return _BY_SIGNATURE[signature]
