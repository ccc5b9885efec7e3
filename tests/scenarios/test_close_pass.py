"""A PRO passing within the position margin of the target (held-out suite case 2056: 3
agents, agent 2's plan 2.3 m from the target's POIs against a 2.5 m position threshold, 0.5 m
Gauss-Markov navigation error). Its camera may be at the surface, where it sees nothing while
its shadow predicts a close pass's gain: the visibility band's low edge is then nothing
(``FdirDetector._evaluate``). Without it the H test raised ``unknown`` on the healthy agent.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.scenario import apply_overrides, parse_scenario
from swarm_fdir.studies import suite

pytestmark = pytest.mark.slow
CASE = 2056
CLOSE_AGENT = 2


def _run(fault: str, tmp_path: Path) -> list[tuple[int, str, float]]:
    doc = suite.scenario_doc(suite.case(CASE, fault, duration_orbits=1.0))
    doc = apply_overrides(doc, {"sensor.nav_gm_sigma_m": 0.5, "sensor.nav_gm_tau_s": 600.0})
    s = parse_scenario(doc, base_dir=Path("."))
    r = run_in_process(s, tmp_path)
    det = r.cores["ground"].detector  # type: ignore[attr-defined]
    return [(i, a["type"], a["t_s"]) for i, st in enumerate(det.state) for a in st.alarms]


def test_a_healthy_agent_passing_at_the_surface_raises_nothing(tmp_path) -> None:
    assert _run("none", tmp_path) == []


def test_a_sensor_fault_on_the_close_agent_is_still_found(tmp_path) -> None:
    c = suite.case(CASE, "inspection_sensor", duration_orbits=1.0)
    (fault,) = suite.scenario_doc(c)["faults"]
    assert fault["agent"] == CLOSE_AGENT
    alarms = _run("inspection_sensor", tmp_path)
    assert alarms and alarms[0][:2] == (CLOSE_AGENT, "inspection_sensor")
    assert {a for a, _, _ in alarms} == {CLOSE_AGENT}
