"""Runs that differ only in their fault plan share their fault-free prefix
(``app.harness.InProcessRun.run_forked``, ``SimCore.replan_faults``): a fork taken before the fault
starts gives, event for event and summary for summary, the run of its own scenario from tick 0.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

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


ORPHAN_SCRIPT = """
import sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[3])
from tests.test_prefix_fork import _base
from swarm_fdir.app.harness import InProcessRun
base = _base()
run = InProcessRun(base)
run.advance(until_tick=10)

def then(_run, _result):
    import os
    Path(sys.argv[1]).write_text(str(os.getpid()))
    time.sleep(120)

run.run_forked(base, Path(sys.argv[2]), then)
"""


def test_a_killed_parent_takes_its_forked_run_with_it(tmp_path) -> None:
    """A campaign worker killed (any signal) leaves no forked run finishing as an orphan."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from tests.e2e_util import ROOT

    if not sys.platform.startswith("linux"):
        pytest.skip("the parent-death signal is Linux's (prctl)")
    marker = tmp_path / "child.pid"
    parent = subprocess.Popen(
        [sys.executable, "-c", ORPHAN_SCRIPT, str(marker), str(tmp_path / "out"), str(ROOT)],
        cwd=ROOT,
    )
    try:
        deadline = time.monotonic() + 60
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        child = int(marker.read_text())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            # a zombie until init reaps it: gone as a run either way
            status = Path(f"/proc/{child}/status")
            if status.exists() and "State:\tZ" in status.read_text():
                break
            time.sleep(0.1)
        else:
            os.kill(child, signal.SIGKILL)
            raise AssertionError("the forked run outlived its killed parent")
    finally:
        if parent.poll() is None:
            parent.kill()
