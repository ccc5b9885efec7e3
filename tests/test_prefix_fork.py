"""Runs that differ only in their fault plan share their fault-free prefix
(``app.harness.InProcessRun.fork``, ``SimCore.replan_faults``): a fork taken before the fault
starts gives, event for event and summary for summary, the run of its own scenario from tick 0.
"""

from __future__ import annotations

import dataclasses
import math

from swarm_fdir.app.harness import InProcessRun
from swarm_fdir.app.outputs import build_summary, comparable, merge_events
from swarm_fdir.scenario import FAULT_TYPES, NOMINAL_MAGNITUDE, FaultSpec, load_scenario
from tests.e2e_util import SHORT, run_inprocess

START_S = 120.0


def _base():
    return load_scenario(
        SHORT,
        overrides={
            "target.n_pois": 120,
            "time.duration_s": 240.0,
            "comms.drop_probability": 0.2,
        },
    )


def _with(scenario, kind: str, agent: int = 1):
    fault = FaultSpec(
        agent=agent,
        type=kind,  # type: ignore[arg-type]
        start_s=START_S,
        duration_s=math.inf,
        magnitude=NOMINAL_MAGNITUDE[kind],  # type: ignore[index]
    )
    return dataclasses.replace(scenario, faults=(fault,))


def _forked(run: InProcessRun, scenario, out) -> tuple[list[dict], dict]:
    assert run.run_forked(scenario, out) == 0
    summary = build_summary(out, scenario, "test", wall_time_s=0.0, mode="in_process")
    return merge_events(out, scenario.agents.count), summary


def test_forks_at_the_fault_start_equal_their_own_runs(tmp_path) -> None:
    base = _base()
    prefix = InProcessRun(base)
    prefix.advance(until_tick=round(START_S / base.time.dt_s))
    assert prefix.sim.tick == round(START_S / base.time.dt_s) and not prefix.sim.finished
    variants = {"none": base, **{k: _with(base, k) for k in FAULT_TYPES}}
    alarms = {}
    for name, scenario in variants.items():
        events, summary = _forked(prefix, scenario, tmp_path / f"fork_{name}")
        want_events, want_summary = run_inprocess(scenario, tmp_path / f"own_{name}")
        assert events == want_events, name
        assert comparable(summary) == comparable(want_summary), name
        alarms[name] = [e for e in events if e["kind"] == "alarm_raised"]
    assert not alarms["none"] and all(alarms[k] for k in ("pointing_actuator", "spurious_report"))
    assert prefix.sim.tick == round(START_S / base.time.dt_s)  # the parent did not move


def test_a_fork_after_a_fault_started_or_of_another_scenario_fails(tmp_path, capfd) -> None:
    base = _base()
    prefix = InProcessRun(_with(base, "nav_sensor"))
    prefix.advance(until_tick=round(START_S / base.time.dt_s) + 5)
    assert prefix.run_forked(base, tmp_path / "late") == 1
    assert "a fault started at 120" in capfd.readouterr().err
    assert (
        InProcessRun(base).run_forked(
            dataclasses.replace(base, seed=base.seed + 1), tmp_path / "other"
        )
        == 1
    )
    assert "differ in more than their faults" in capfd.readouterr().err
