"""The fault registry (``scenario.faults``): complete, consistent, and covered by every consumer.

A new fault type is one registry entry; these tests fail until the parser, the sim's truth
effects, the detector's signatures, the alarm machine and the studies all handle it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import get_args

import numpy as np
import pytest

from swarm_fdir.ground.alarms import NEVER_CLEARS, AgentAlarms, Mode, WindowVerdict
from swarm_fdir.ground.candidates import window_candidates
from swarm_fdir.scenario import (
    FAULT_TYPES,
    MAGNITUDE_UNIT,
    NOMINAL_MAGNITUDE,
    FaultSpec,
    ScenarioError,
)
from swarm_fdir.scenario.faults import (
    FAULT_BY_NAME,
    FAULTS,
    Effect,
    FaultKind,
    Signature,
    Sizing,
    of_effect,
    of_signature,
)
from swarm_fdir.scenario.model import FaultType
from swarm_fdir.sim.faults import FaultPlan
from swarm_fdir.studies.minfault import magnitude, outage_s
from swarm_fdir.studies.run_report import fault_in_file_units
from tests.test_scenario import parse, with_fault

IDS = [k.name for k in FAULTS]


def test_registry_names_are_the_schema_and_the_static_type() -> None:
    names = tuple(k.name for k in FAULTS)
    assert names == FAULT_TYPES == get_args(FaultType)
    assert len(set(names)) == len(names) and tuple(FAULT_BY_NAME) == names
    assert dict(NOMINAL_MAGNITUDE) == {k.name: k.nominal_si for k in FAULTS}
    assert dict(MAGNITUDE_UNIT) == {k.name: k.si_unit for k in FAULTS}


def test_every_effect_and_signature_names_exactly_one_type() -> None:
    assert sorted(k.effect.value for k in FAULTS) == sorted(e.value for e in Effect)
    assert sorted(k.signature.value for k in FAULTS) == sorted(s.value for s in Signature)
    for k in FAULTS:
        assert of_effect(k.effect) is k and of_signature(k.signature) is k


@pytest.mark.parametrize("kind", FAULTS, ids=IDS)
def test_nominal_magnitude_is_inside_its_bounds_and_converts_back(kind: FaultKind) -> None:
    file_value = kind.from_si(kind.nominal_si)
    lo_ok = file_value > kind.lo if kind.lo_open else file_value >= kind.lo
    hi_ok = file_value < kind.hi if kind.hi_open else file_value <= kind.hi
    assert lo_ok and hi_ok
    assert kind.to_si(file_value) == pytest.approx(kind.nominal_si, rel=1e-15, abs=0.0)
    assert (kind.report_size is None) == (kind.sizing is Sizing.DURATION)


def test_only_the_lost_transmitter_and_refused_messages_never_clear() -> None:
    assert frozenset({"transmitter_loss", "invalid_messages"}) == NEVER_CLEARS
    assert [k.name for k in FAULTS if k.takes_mode] == [
        "orbit_actuator",
        "pointing_actuator",
        "spurious_report",
    ]
    for k in FAULTS:
        assert k.mode_names[0] == "scaled" and k.modes[0].nominal_si == k.nominal_si


# ------------------------------------------------------------------------------ the parser
@pytest.mark.parametrize("kind", FAULTS, ids=IDS)
def test_parser_reads_every_type_in_file_units(kind: FaultKind) -> None:
    (fault,) = parse(with_fault(type=kind.name, magnitude=kind.from_si(kind.nominal_si))).faults
    assert fault.type == kind.name
    assert fault.magnitude == pytest.approx(kind.nominal_si, rel=1e-15, abs=0.0)
    above = kind.hi if kind.hi_open else kind.hi + 1.0
    with pytest.raises(ScenarioError, match=rf"^faults\[0\]\.magnitude = .*{kind.name}"):
        parse(with_fault(type=kind.name, magnitude=above))


@pytest.mark.parametrize("kind", FAULTS, ids=IDS)
def test_parser_allows_a_mode_exactly_where_the_registry_does(kind: FaultKind) -> None:
    mode = kind.mode_names[-1] if kind.takes_mode else "consistent"
    data = with_fault(type=kind.name, mode=mode)
    del data["faults"][0]["magnitude"]
    if kind.takes_mode:
        (fault,) = parse(data).faults
        assert fault.mode == mode and fault.magnitude == kind.modes[-1].nominal_si
        other = next(m for k in FAULTS for m in k.mode_names if m not in kind.mode_names)
        with pytest.raises(ScenarioError, match=r"^faults\[0\]\.mode = "):
            parse(with_fault(type=kind.name, mode=other))
    else:
        with pytest.raises(ScenarioError, match=r"^faults\[0\]\.mode = "):
            parse(data)


# ------------------------------------------------------------------------ the sim's truth
def _plan(kind: FaultKind) -> FaultPlan:
    spec = FaultSpec(
        agent=0,
        type=kind.name,  # type: ignore[arg-type]
        start_s=0.0,
        duration_s=math.inf,
        magnitude=kind.nominal_si,
    )
    return FaultPlan((spec,), np.random.SeedSequence(11), 1.0)


BORESIGHT = np.array([1.0, 0.0, 0.0])

SHOWS: dict[Effect, Callable[[FaultPlan], bool]] = {
    Effect.VELOCITY_IMPULSE: lambda p: p.delta_v_lvlh_mps(0, 0.0) is not None,
    Effect.POINTING_ERROR: lambda p: (
        not np.array_equal(p.pointing_error(0, 0.0, BORESIGHT), BORESIGHT)
    ),
    Effect.CAMERA_VARIANCE: lambda p: p.variance_multiplier(0, 0.0) != 1.0,
    Effect.NAV_BIAS: lambda p: bool(np.any(p.nav_bias_m(0, 0.0))),
    Effect.REPORT_GAIN: lambda p: p.report_gain(0, 0.0) != 1.0,
    Effect.TX_OFF: lambda p: not p.tx_enabled(0, 0.0),
    Effect.CORRUPT_REPORT: lambda p: not p.report_valid(0, 0.0),
}
"""Whether the plan's agent 0 shows an effect channel at t = 0 (one probe per channel)."""


def test_the_sim_has_a_probe_for_every_effect_channel() -> None:
    assert set(SHOWS) == set(Effect)


@pytest.mark.parametrize("kind", FAULTS, ids=IDS)
def test_each_fault_acts_on_its_own_channel_only(kind: FaultKind) -> None:
    shown = {effect for effect, probe in SHOWS.items() if probe(_plan(kind))}
    assert shown == {kind.effect}


# ------------------------------------------------------------------------------ the detector
def _healthy_features() -> dict[str, float]:
    return {
        "sensor_ratio": 1.0,
        "sensor_log_thr": 0.2,
        "pos_step_m": 0.0,
        "pos_step_thr_m": 1.0,
        "vel_dev_mps": 0.0,
        "vel_thr_mps": 0.01,
        "pos_dev_m": 0.0,
        "pos_thr_m": 1.0,
        "pointing_err_rad": 0.0,
        "pointing_thr_rad": 0.01,
        "range_claim_m": 10.0,
        "range_floor_m": 5.0,
    }


SIGNS: dict[Signature, dict[str, float]] = {
    Signature.SENSOR_RATIO: {"sensor_ratio": 0.25},
    Signature.MOVING_OFFSET: {"vel_dev_mps": 1.0},
    Signature.STILL_OFFSET: {"pos_dev_m": 5.0},
    Signature.POINTING: {"pointing_err_rad": 0.3},
    Signature.INFLATED_CLAIM: {"range_claim_m": 1.0},
}
"""Features that show each per-window signature (the silence monitor is tested below)."""


def test_the_detector_names_every_windowed_signature() -> None:
    assert set(SIGNS) == set(Signature) - {Signature.SILENCE, Signature.REFUSED}
    assert window_candidates(_healthy_features()) == ()
    for signature, change in SIGNS.items():
        f = {**_healthy_features(), **change}
        assert window_candidates(f) == (of_signature(signature).name,)


def test_the_silence_monitor_confirms_the_silent_type() -> None:
    machine = AgentAlarms(FAULT_TYPES, 2)
    assert machine.silent() == "alarm_raised"
    assert machine.type == of_signature(Signature.SILENCE).name


def test_refused_messages_type_the_agent_and_never_clear() -> None:
    """The ground's refusal count drives the alarm machine (``AgentAlarms.refused``): it raises
    from nominal, identifies an unknown alarm, revises a type that may clear, and neither a
    clean run of windows nor a later window signature moves it."""
    refused = of_signature(Signature.REFUSED).name
    machine = AgentAlarms(FAULT_TYPES, 2)
    assert machine.refused() == "alarm_raised" and machine.type == refused
    assert machine.refused() is None
    clean = WindowVerdict(anchored=True, exceeded=False, candidates=(), position_ok=True)
    for _ in range(20):
        assert machine.step(clean) is None
    liar = WindowVerdict(
        anchored=True, exceeded=False, candidates=("nav_sensor",), position_ok=True
    )
    for _ in range(10):
        assert machine.step(liar) is None
    assert machine.type == refused
    typed = AgentAlarms(FAULT_TYPES, 2)
    typed.mode, typed.type = Mode.ALARM_TYPED, "nav_sensor"
    assert typed.refused() == "fault_revised" and typed.type == refused
    unknown = AgentAlarms(FAULT_TYPES, 2)
    unknown.mode, unknown.type = Mode.ALARM_UNKNOWN, "unknown"
    assert unknown.refused() == "fault_identified"
    silent = AgentAlarms(FAULT_TYPES, 2)
    silent.silent()
    assert silent.refused() is None and silent.type == of_signature(Signature.SILENCE).name


def test_a_claim_beyond_physics_proves_a_spurious_report_and_holds_it() -> None:
    """``AgentAlarms.inflated`` (an impossible claim, ``wire.schema.claim_problem``): the
    inflated-claim type, raised from nominal, identified from unknown, revised from a type that
    may clear; then held -- a clean run of windows does not clear it (a spurious report's
    window alarm would clear) and another window signature does not revise it."""
    liar = of_signature(Signature.INFLATED_CLAIM).name
    machine = AgentAlarms(FAULT_TYPES, 2)
    assert machine.inflated() == "alarm_raised" and machine.type == liar and machine.held
    assert machine.inflated() is None
    clean = WindowVerdict(anchored=True, exceeded=False, candidates=(), position_ok=True)
    other = WindowVerdict(
        anchored=True, exceeded=False, candidates=("pointing_actuator",), position_ok=True
    )
    for v in (clean,) * 20 + (other,) * 10:
        assert machine.step(v) is None
    assert machine.type == liar and machine.mode is Mode.ALARM_TYPED
    window = AgentAlarms(FAULT_TYPES, 2)  # the same type from the windows clears
    window.mode, window.type = Mode.ALARM_TYPED, liar
    assert [window.step(clean) for _ in range(20)].count("alarm_cleared") == 1
    typed = AgentAlarms(FAULT_TYPES, 2)
    typed.mode, typed.type = Mode.ALARM_TYPED, "nav_sensor"
    assert typed.inflated() == "fault_revised" and typed.type == liar and typed.held
    unknown = AgentAlarms(FAULT_TYPES, 2)
    unknown.mode, unknown.type = Mode.ALARM_UNKNOWN, "unknown"
    assert unknown.inflated() == "fault_identified" and unknown.type == liar
    corrupt = AgentAlarms(FAULT_TYPES, 2)
    corrupt.refused()
    assert corrupt.inflated() is None and not corrupt.held  # invalid messages never move


# ------------------------------------------------------------------------------ the studies
@pytest.mark.parametrize("kind", FAULTS, ids=IDS)
def test_studies_size_and_write_every_type(kind: FaultKind) -> None:
    nominal = kind.nominal_si
    assert magnitude(kind.name, 1.0, nominal) == nominal
    healthy = {Sizing.ADDITIVE: 0.0, Sizing.MULTIPLIER: 1.0, Sizing.DURATION: 0.0}[kind.sizing]
    assert magnitude(kind.name, 0.0, nominal) == healthy
    assert math.isfinite(outage_s(kind.name, 2.0, 60.0)) == (kind.sizing is Sizing.DURATION)
    line = fault_in_file_units(
        {"agent": 1, "type": kind.name, "start_s": 10.0, "magnitude": nominal}
    )
    assert line.startswith(f"agent-1: {kind.name}{kind.magnitude_text(nominal)}, from 10 s")
    assert (kind.magnitude_text(nominal) == "") == (kind.report_size is None)
