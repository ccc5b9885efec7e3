"""The demo that shows the job (``make demo-fault``) and the headline of a run with faults."""

from __future__ import annotations

import re

from swarm_fdir.app.launcher import (
    RECOVERY_LINES,
    belief_line,
    fault_lines,
    headline,
    recovery_lines,
)
from swarm_fdir.scenario import load_scenario, parse_scenario
from tests.e2e_util import ROOT, SHORT, run_inprocess


def test_the_fault_demo_is_a_fault_under_lossy_comms() -> None:
    s = load_scenario(ROOT / "scenarios" / "demo_fault.toml")
    assert len(s.faults) == 1 and s.comms.drop_probability > 0 and s.comms.burst_p_enter > 0
    make = (ROOT / "Makefile").read_text()
    assert re.search(r"(?m)^demo-fault: .*\n\t.*fdir run scenarios/demo_fault\.toml", make)
    assert "make demo-fault" in (ROOT / "README.md").read_text()


def test_the_headline_says_what_was_injected_found_when_and_lost(tmp_path) -> None:
    import tomllib

    data = tomllib.loads(SHORT.read_text())
    data["faults"] = [{"agent": 1, "type": "pointing_actuator", "start_s": 60.0, "magnitude": 30.0}]
    data["comms"] |= {"drop_probability": 0.2}
    data["time"] |= {"duration_s": 150.0}
    s = parse_scenario(data, base_dir=ROOT / "scenarios")
    _, summary = run_inprocess(s, tmp_path / "r")
    lines = headline(summary).splitlines()
    assert lines[0].startswith("fdir: 150 ticks")
    fault = lines[1]
    assert fault.startswith("fdir: fault: pointing_actuator on agent 1 from 60 s -> found as ")
    found_t = float(re.search(r"at (\d+) s \((\d+) s after onset\)", fault).group(1))
    alarm = summary["agents"][1]["alarms"][0]
    assert found_t == round(alarm["t_s"]) and alarm["t_s"] >= 60.0
    c = summary["comms"]
    lost = c["dropped_range"] + c["dropped_random"] + c["dropped_burst"]
    assert c["dropped_random"] > 0
    assert lines[-2] == (
        f"fdir: messages lost: {lost} of {c['sent']} ({c['dropped_range']} out of range, "
        f"{c['dropped_random']} at random, {c['dropped_burst']} in bursts)"
    )
    # recovery is on by default; a re-task flies only with re-plans, and the line says so
    assert lines[-1] == (
        f"fdir: recovery: apply retask of agent 1 (pointing_actuator) at {found_t:.0f} s"
        " (recorded only: re-plans are off, recovery.replan)"
    )


def test_a_missed_fault_and_a_false_alarm_are_said() -> None:
    summary = {
        "faults_injected": [{"agent": 0, "type": "inspection_sensor", "start_s": 100.0}],
        "agents": [
            {"id": 0, "alarms": [{"t_s": 50.0, "type": "spurious"}]},  # before the onset
            {"id": 1, "alarms": [{"t_s": 120.0, "type": "pointing_actuator"}]},
        ],
        "comms": {"sent": 10, "dropped_range": 1},
    }
    assert fault_lines(summary) == [
        "fault: inspection_sensor on agent 0 from 100 s -> NOT found",
        "false alarms on agents 1",
        "messages lost: 1 of 10 (1 out of range, 0 at random, 0 in bursts)",
    ]
    assert fault_lines({"agents": []}) == []  # no fault: the one-line headline


def test_the_recovery_demo_is_a_liar_with_recovery_on() -> None:
    s = load_scenario(ROOT / "scenarios" / "demo_recovery.toml")
    (fault,) = s.faults
    assert fault.type == "spurious_report" and fault.mode == "consistent"
    assert s.recovery.enabled and s.comms.drop_probability > 0
    make = (ROOT / "Makefile").read_text()
    assert re.search(r"(?m)^demo-recovery: .*\n\t.*fdir run scenarios/demo_recovery\.toml", make)
    assert "make demo-recovery" in (ROOT / "README.md").read_text()


def test_the_headline_says_what_the_recovery_did() -> None:
    action = {"action": "apply", "policy": "quarantine", "agent": 1, "type": "spurious_report"}
    action |= {"t_ns": 2_101_000_000_000, "command_ids": [1, 2], "delivered": True}
    action |= {"delivery_delay_s": 4.0, "executed": True}
    late = action | {"action": "undo", "t_ns": 3_000_000_000_000, "delivered": False}
    recorded = {"action": "apply", "policy": "re-task", "agent": 2, "type": "pointing_actuator"}
    recorded |= {"t_ns": 4_000_000_000_000, "command_ids": [], "executed": False}
    summary = {
        "recovery": {"actions": [action, late, recorded]},
        "mission": {"h_final_truth": 0.0715, "h_final_ground": 0.0746, "belief_error": 0.043},
    }
    assert recovery_lines(summary) == [
        "recovery: apply quarantine of agent 1 (spurious_report) at 2101 s, commands delivered"
        " in 4 s",
        "recovery: undo quarantine of agent 1 (spurious_report) at 3000 s, commands NOT delivered",
        "recovery: apply re-task of agent 2 (pointing_actuator) at 4000 s (recorded, not executed)",
    ]
    onset = action | {"evidence_t_s": 2100.0, "since_t_s": 1980.0}  # a liar found late
    assert recovery_lines({"recovery": {"actions": [onset]}})[0] == (
        "recovery: apply quarantine of agent 1 (spurious_report) at 2101 s, retracted from"
        " 1980 s, commands delivered in 4 s"
    )
    many = {"recovery": {"actions": [action] * (RECOVERY_LINES + 2)}}
    assert recovery_lines(many)[-1] == "recovery: 2 more actions (events.jsonl)"
    quiet = {"recovery": {"actions": []}, "faults_injected": [{"agent": 0}]}
    assert recovery_lines(quiet) == ["recovery: enabled, no action"]
    assert recovery_lines({"recovery": {"actions": []}, "agents": [{"alarms": []}]}) == []
    assert recovery_lines({"agents": []}) == []  # recovery off: nothing added
    assert headline(summary).splitlines()[1:] == [f"fdir: {x}" for x in recovery_lines(summary)]


def test_the_headline_says_which_way_the_grounds_belief_is_off() -> None:
    liar = {"mission": {"h_final_truth": 0.0715, "h_final_ground": 0.0693}}
    assert belief_line(liar) == [
        "final H: the ground's 0.0693, the truth's 0.0715 (the ground 3.1% optimistic)"
    ]
    lag = {"mission": {"h_final_truth": 0.0715, "h_final_ground": 0.0749}}
    assert belief_line(lag)[0].endswith("(the ground 4.8% conservative)")
    assert belief_line({"mission": {"h_final_truth": None, "h_final_ground": 0.1}}) == []
    faulty = {"faults_injected": [{"agent": 0, "type": "nav_sensor", "start_s": 10.0}]}
    assert belief_line(liar)[0] in fault_lines({**faulty, **liar, "agents": []})


def test_the_headline_says_why_an_action_was_not_carried_out() -> None:
    """A passivation whose coast would leave the safe set waits; a re-task without re-plans is
    recorded only; a deferred passivation that goes out later is a second, executed line."""
    base = {"agent": 3, "type": "orbit_actuator", "policy": "passivate", "action": "apply"}
    deferred = base | {"t_ns": 2_615_000_000_000, "command_ids": [], "executed": False}
    sent = base | {"t_ns": 2_800_000_000_000, "command_ids": [4], "executed": True}
    sent |= {"delivered": True, "delivery_delay_s": 2.0}
    retask = {"agent": 1, "type": "pointing_actuator", "policy": "retask", "action": "apply"}
    retask |= {"t_ns": 91_000_000_000, "command_ids": [], "executed": False}
    summary = {
        "recovery": {"actions": [deferred, sent, retask]},
        "scenario_resolved": {"recovery": {"enabled": True, "replan": False}},
    }
    assert recovery_lines(summary) == [
        "recovery: apply passivate of agent 3 (orbit_actuator) at 2615 s"
        " (deferred: its coast would leave the safe set; re-checked at each report)",
        "recovery: apply passivate of agent 3 (orbit_actuator) at 2800 s,"
        " commands delivered in 2 s",
        "recovery: apply retask of agent 1 (pointing_actuator) at 91 s"
        " (recorded only: re-plans are off, recovery.replan)",
    ]
