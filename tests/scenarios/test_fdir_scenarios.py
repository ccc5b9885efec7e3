"""FDIR acceptance on the default scenario (in-process harness: same results as the processes).

Each fault type at its nominal magnitude is injected on agent 1 (always within the ground's range
in the default scenario) a third of the way into a 2-orbit run: it must be detected within 5
report intervals of the fault start, identified as the right type, with no alarm on any other
agent. Fault-free runs must raise nothing at several loss rates and with bursts. For the suite's
time the POI count is cut from 1,000 to 400, and runs with a fault end ``AFTER_FAULT_INTERVALS``
report intervals after the fault starts (the fault start is still placed on the full 2-orbit
run; results up to the cut are those of the full run: nothing depends on the end time).
Fault-free runs keep the full 2 orbits. ``bench/fdir_quality.py`` runs the full scenario.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from swarm_fdir.scenario import FAULT_TYPES, NOMINAL_MAGNITUDE, FaultSpec, load_scenario
from tests.e2e_util import run_inprocess

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
N_POIS = 400
FAULTY = 1
AFTER_FAULT_INTERVALS = 15  # detection is required within 5; 10 more to see it stays isolated


def _cut(s, fault_start_s: float, intervals: int = AFTER_FAULT_INTERVALS):
    """``s`` ending ``intervals`` report intervals after ``fault_start_s``."""
    end = min(s.time.duration_s, fault_start_s + intervals * s.fdir.report_interval_s)
    return dataclasses.replace(s, time=dataclasses.replace(s.time, duration_s=end))


def _default(seed: int = 7, **comms):
    s = load_scenario(ROOT / "scenarios" / "default.toml", seed=seed)
    s = dataclasses.replace(s, target=dataclasses.replace(s.target, n_pois=N_POIS))
    if comms:
        s = dataclasses.replace(s, comms=dataclasses.replace(s.comms, **comms))
    return s


def _fault_start(s) -> float:
    interval = s.fdir.report_interval_s
    return round(s.time.duration_s / 3 / interval) * interval


@pytest.mark.parametrize(
    ("fault", "mode"),
    [(f, "scaled") for f in FAULT_TYPES] + [("spurious_report", "consistent")],
)
def test_each_fault_type_is_detected_identified_and_isolated(
    fault: str, mode: str, tmp_path
) -> None:
    s = _default()
    start = _fault_start(s)
    spec = FaultSpec(
        agent=FAULTY,
        type=fault,  # type: ignore[arg-type]
        start_s=start,
        duration_s=math.inf,
        magnitude=NOMINAL_MAGNITUDE[fault],
        mode=mode,  # type: ignore[arg-type]
    )
    events, summary = run_inprocess(_cut(dataclasses.replace(s, faults=(spec,)), start), tmp_path)
    interval = s.fdir.report_interval_s
    faulty = summary["agents"][FAULTY]
    assert faulty["alarms"], f"{fault} not detected"
    first = faulty["alarms"][0]
    assert start <= first["t_s"] <= start + 5 * interval, first
    assert first["type"] == fault, first
    # recovery is on by default: a navigation bias is uplinked and its alarm clears recovered
    assert faulty["status"] == ("recovered" if fault == "nav_sensor" else "faulty")
    others = {a["id"]: a["alarms"] for a in summary["agents"] if a["id"] != FAULTY and a["alarms"]}
    assert not others, others
    raised = [e for e in events if e["kind"] == "alarm_raised"]
    assert raised and all(e["agent"] == FAULTY for e in raised)
    assert any(e["kind"] == "fault_injected" and e["truth"] for e in events)


@pytest.mark.parametrize(
    ("drop", "burst", "seed"),
    [
        (0.0, None, 21),
        (0.2, None, 21),
        (0.4, None, 21),
        (0.4, None, 22),
        (0.0, (0.01, 0.1), 21),
        (0.0, (0.01, 0.1), 23),
    ],
)
def test_no_fault_no_alarm(drop: float, burst, seed: int, tmp_path) -> None:
    comms = {"drop_probability": drop}
    if burst:
        comms |= {"burst_p_enter": burst[0], "burst_p_exit": burst[1]}
    _, summary = run_inprocess(_default(seed=seed, **comms), tmp_path)
    alarms = {a["id"]: a["alarms"] for a in summary["agents"] if a["alarms"]}
    assert not alarms, alarms
    if drop or burst:
        assert summary["comms"]["dropped_random"] + summary["comms"]["dropped_burst"] > 0


@pytest.mark.parametrize(
    ("name", "agent", "performance"),
    [
        # paper §5: under actuator attack I (orbit) the task performance *improves* -- the faulty
        # agent, off its PRO, gains more than its nominal prediction
        ("paper_actuator_attack_1", 4, "improved"),
        ("paper_actuator_attack_2", 3, None),
    ],
)
def test_paper_attacks_detected(name: str, agent: int, performance, tmp_path) -> None:
    s = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    s = dataclasses.replace(s, target=dataclasses.replace(s.target, n_pois=N_POIS))
    (fault,) = s.faults
    _, summary = run_inprocess(_cut(s, fault.start_s, intervals=40), tmp_path)
    alarms = summary["agents"][agent]["alarms"]
    assert alarms and alarms[0]["t_s"] >= fault.start_s
    assert alarms[0]["type"] == fault.type
    assert alarms[0]["performance"] in ("improved", "deteriorating", "no_information")
    if performance is not None:
        assert alarms[0]["performance_since"] == performance, alarms[0]
        assert alarms[0]["dH_since"] > alarms[0]["dH_pred_since"] > 0
    assert not [a for a in summary["agents"] if a["id"] != agent and a["alarms"]]


NEW_CLASSES = [
    ("orbit_actuator", "bias", -1),
    ("pointing_actuator", "stuck", -1),
    ("spurious_report", "counts", -1),
    ("spurious_report", "consistent", FAULTY + 1),  # two colluding liars
]
"""Issue 36's fault classes at their nominal magnitude, with the geometry proofs on."""


@pytest.mark.parametrize(("fault", "mode", "partner"), NEW_CLASSES, ids=lambda v: str(v))
def test_new_fault_classes_are_detected_identified_and_isolated(
    fault: str, mode: str, partner: int, tmp_path
) -> None:
    from swarm_fdir.scenario.faults import FAULT_BY_NAME  # noqa: PLC0415

    s = _default()
    s = dataclasses.replace(s, fdir=dataclasses.replace(s.fdir, claim_proofs="geometry"))
    start = _fault_start(s)
    kind = FAULT_BY_NAME[fault]
    spec = FaultSpec(
        agent=FAULTY,
        type=fault,  # type: ignore[arg-type]
        start_s=start,
        duration_s=math.inf,
        magnitude=kind.mode(mode).nominal_si,
        mode=mode,  # type: ignore[arg-type]
        colluding_with=partner,
    )
    faults = (spec,)
    if partner >= 0:
        faults += (dataclasses.replace(spec, agent=partner, colluding_with=FAULTY),)
    _, summary = run_inprocess(_cut(dataclasses.replace(s, faults=faults), start), tmp_path)
    interval = s.fdir.report_interval_s
    liars = {f.agent for f in faults}
    alarms = summary["agents"][FAULTY]["alarms"]
    assert alarms, f"{fault}/{mode} not detected"
    assert start <= alarms[0]["t_s"] <= start + 10 * interval, alarms[0]
    assert alarms[0]["type"] == fault, alarms[0]
    # the accomplice is out of the ground's range for much of the cut run: typed alike if seen
    # (both colluders typed within 10 windows: the suite's variant, docs/fdir-evidence.md)
    for agent in liars - {FAULTY}:
        assert all(a["type"] == fault for a in summary["agents"][agent]["alarms"])
    others = {
        a["id"]: a["alarms"] for a in summary["agents"] if a["id"] not in liars and a["alarms"]
    }
    assert not others, others


@pytest.mark.parametrize("evidence", ["task"])
def test_no_fault_no_alarm_with_task_evidence(evidence: str, tmp_path) -> None:
    s = _default(seed=21, drop_probability=0.2)
    s = dataclasses.replace(s, fdir=dataclasses.replace(s.fdir, evidence=evidence))
    _, summary = run_inprocess(s, tmp_path)
    alarms = {a["id"]: a["alarms"] for a in summary["agents"] if a["alarms"]}
    assert not alarms, alarms
