"""The demo that shows the job (``make demo-fault``) and the headline of a run with faults."""

from __future__ import annotations

import re

from swarm_fdir.app.launcher import fault_lines, headline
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
    assert lines[-1] == (
        f"fdir: messages lost: {lost} of {c['sent']} ({c['dropped_range']} out of range, "
        f"{c['dropped_random']} at random, {c['dropped_burst']} in bursts)"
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
