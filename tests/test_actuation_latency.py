"""The attitude actuator's latency (``[sensor] actuation_latency_s``, ``pointing.CommandDelay``).

0 (the default) is the paper's discrete-time model and every earlier release's results
(``tests/test_digests.py``); ``L`` ticks delays every command by ``L`` ticks in the sim's truth,
and the agents' tracking-error model, the ground's shadow and the nominal prediction apply the
same delay, so a healthy agent stays healthy and each fault is still found on its agent.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.inspection.pointing import CommandDelay, slew_towards
from swarm_fdir.scenario import ScenarioError, load_scenario
from swarm_fdir.wire import keys
from tests.e2e_util import SHORT, fdir, read_run, with_fault

FAULT_START_S = 90.0


def _scenario(latency_s: float, **overrides: object):
    return load_scenario(
        SHORT,
        overrides={"target.n_pois": 100, "sensor.actuation_latency_s": latency_s, **overrides},
    )


def test_command_delay_holds_the_initial_command_then_replays_in_order() -> None:
    same = object()
    assert CommandDelay(0).push(same) is same  # no latency: the command itself, at once
    delay = CommandDelay(2, initial="c_init")
    assert [delay.push(c) for c in ("c0", "c1", "c2", "c3")] == ["c_init", "c_init", "c0", "c1"]
    assert CommandDelay(1).push("c0") is None  # the holder does not know the initial command
    with pytest.raises(ValueError, match="latency_ticks"):
        CommandDelay(-1)


@pytest.mark.parametrize("latency", [0, 1, 3])
def test_the_index_rule_is_the_queue_rule(latency: int) -> None:
    """``source_tick`` (the sim, commands held by tick) names the command ``push`` returns (the
    agent, shadow and nominal plan, commands computed in order): one rule in two forms."""
    delay = CommandDelay(latency, initial="initial")
    for tick in range(1, 12):  # the slew from tick - 1 to tick, after the command of tick - 1
        driving = delay.push(tick - 1)
        source = delay.source_tick(tick)
        assert driving == (source if source >= 0 else "initial")


def test_the_key_is_a_whole_number_of_ticks_named_in_the_error() -> None:
    s = _scenario(3.0)
    assert (s.sensor.actuation_latency_s, s.sensor.actuation_latency_ticks) == (3.0, 3)
    assert load_scenario(SHORT).sensor.actuation_latency_ticks == 0  # the default
    with pytest.raises(ScenarioError, match=r"sensor\.actuation_latency_s.*multiple of time\.dt_s"):
        _scenario(1.5)
    with pytest.raises(ScenarioError, match=r"sensor\.actuation_latency_s"):
        _scenario(-1.0)
    with pytest.raises(ScenarioError, match=r"sensor\.actuation_latency_ticks"):
        dataclasses.replace(s, sensor=dataclasses.replace(s.sensor, actuation_latency_ticks=2))


def _truth_and_commands(tmp_path: Path, latency_s: float):
    """(per tick the sim's applied command and true boresight, per tick the agents' commands)."""
    truth: list[tuple[np.ndarray, np.ndarray]] = []
    commands: dict[int, np.ndarray] = {}

    def instrument(cores) -> None:
        sim = cores[keys.SIM]
        step = sim.step

        def recorded():
            tick = sim.tick
            out = step()
            if sim.tick == tick + 1 and tick < sim.n_ticks:
                truth.append((sim.command.copy(), sim.boresight_ctrl.copy()))
            return out

        sim.step = recorded
        for i in range(sim.n_agents):
            agent = cores[keys.agent_node(i)]
            agent_step = agent.step

            def stepped(agent=agent, agent_step=agent_step, i=i):
                out = agent_step()
                for _, msg in out:
                    if msg.KIND == "agent_step":
                        commands.setdefault(msg.tick, np.zeros((sim.n_agents, 3)))[i] = (
                            msg.boresight_cmd_lvlh
                        )
                return out

            agent.step = stepped

    run_in_process(_scenario(latency_s), tmp_path, prepare=instrument)
    return truth, commands


@pytest.mark.parametrize("latency_s", [0.0, 2.0])
def test_the_truth_applies_each_command_latency_ticks_later(tmp_path, latency_s) -> None:
    truth, commands = _truth_and_commands(tmp_path, latency_s)
    lag = round(latency_s)
    initial = truth[0][0]
    max_slew = math.radians(3.0)
    for k in range(1, len(truth)):
        command, boresight = truth[k]
        if k - 1 - lag < 0:  # nothing computed yet reaches the actuator: the initial command
            np.testing.assert_array_equal(command, initial)
        else:
            want = commands[k - 1 - lag]
            want = want / np.linalg.norm(want, axis=1, keepdims=True)
            np.testing.assert_allclose(command, want, rtol=0, atol=1e-15)
        # the attitude slews towards the applied command, at most the slew rate per tick
        np.testing.assert_allclose(boresight, slew_towards(truth[k - 1][1], command, max_slew))
    assert any(not np.allclose(truth[k][0], initial) for k in range(len(truth)))  # it moved


def _detector(tmp_path: Path, latency_s: float, fault: str | None = None, instrument=None):
    s = _scenario(latency_s)
    if fault:
        s = with_fault(s, fault, start_s=FAULT_START_S, scale=0.5)
    return run_in_process(s, tmp_path, prepare=instrument).cores[keys.GROUND].detector


def test_healthy_agents_track_their_delayed_commands(tmp_path) -> None:
    """L = 2, no fault: no alarm, every window's pointing error below its threshold -- and the
    same run with agents that assume no latency reads several times that error (the model
    matters: this test can fail; measured 24x here, 23x at seed 11, 21x on the default
    scenario's geometry)."""
    det = _detector(tmp_path / "matched", 2.0)
    assert all(not st.alarms for st in det.state)
    windows = [w for st in det.state for w in st.windows]
    assert windows
    assert all(w.features["pointing_err_rad"] < w.features["pointing_thr_rad"] for w in windows)
    matched = np.mean([w.features["pointing_err_rad"] for w in windows])

    def unaware(cores) -> None:
        for name, core in cores.items():
            if name.startswith("agent"):
                core.actuator = CommandDelay(0)

    det = _detector(tmp_path / "unaware", 2.0, instrument=unaware)
    mismatched = np.mean([w.features["pointing_err_rad"] for st in det.state for w in st.windows])
    assert mismatched > 3 * matched


@pytest.mark.parametrize(
    "fault", ["pointing_actuator", "orbit_actuator", "nav_sensor", "inspection_sensor"]
)
def test_faults_are_found_on_their_agent_with_a_latency(tmp_path, fault) -> None:
    det = _detector(tmp_path, 2.0, fault)
    alarms = det.state[1].alarms
    assert alarms, f"{fault} not detected"
    assert alarms[0]["type"] == fault
    assert FAULT_START_S <= alarms[0]["t_s"] <= FAULT_START_S + 4 * 30.0
    assert all(not det.state[i].alarms for i in range(len(det.state)) if i != 1)


@pytest.mark.gate
def test_processes_give_the_in_process_results_with_a_latency(tmp_path) -> None:
    """The sim computes tick k while the agents decide k - 1: the same events, over Zenoh
    (the key set with ``fdir run --set``, which reaches every process)."""
    latency = ("--set", "sensor.actuation_latency_s=1.0")
    for mode, extra in (("proc", ()), ("inproc", ("--in-process",))):
        out = str(tmp_path / mode)
        proc = fdir("run", str(SHORT), "--no-viz", "--out", out, *latency, *extra)
        assert proc.returncode == 0, proc.stderr
    events = {m: read_run(tmp_path / m)[0] for m in ("proc", "inproc")}
    assert events["proc"] == events["inproc"]
    summary = read_run(tmp_path / "proc")[1]
    assert summary["scenario_resolved"]["sensor"]["actuation_latency_ticks"] == 1
    base = fdir("run", str(SHORT), "--no-viz", "--in-process", "--out", str(tmp_path / "l0"))
    assert base.returncode == 0, base.stderr
    h = {m: read_run(tmp_path / m)[1]["global"]["H_final"] for m in ("inproc", "l0")}
    assert h["inproc"] != h["l0"]  # the latency changes the run


@pytest.mark.parametrize(
    ("setting", "needle"),
    [
        ("sensor.actuation_latency_s=1.5", "sensor.actuation_latency_s = 1.5: must be a multiple"),
        ("sensor.latency=1", "sensor.latency: unknown key"),
        ("latency", "give KEY=VALUE with a dotted scenario key"),
        ("sensor.actuation_latency_s=", "give KEY=VALUE"),
    ],
)
def test_a_bad_set_fails_before_anything_starts(tmp_path, setting, needle) -> None:
    out = tmp_path / "out"
    proc = fdir("run", str(SHORT), "--out", str(out), "--set", setting, timeout=60)
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
    assert not out.exists()


def _shadow_attitude_error_deg(
    tmp_path: Path, latency_s: float, aware: bool, seed: int = 7
) -> float:
    """Mean angle between the ground shadow's predicted attitude and the true one [deg]."""
    truth: dict[int, np.ndarray] = {}
    shadow: dict[int, np.ndarray] = {}

    def instrument(cores) -> None:
        sim, ground = cores[keys.SIM], cores[keys.GROUND]
        swarm = ground.detector.shadow
        if not aware:
            swarm.actuator = CommandDelay(0)
        sim_step, ground_step = sim.step, ground.step

        def sim_recorded():
            tick = sim.tick
            out = sim_step()
            if sim.tick == tick + 1:
                truth[tick] = sim.boresight_ctrl.copy()
            return out

        def ground_recorded():
            out = ground_step()
            shadow[swarm.tick] = swarm.boresight.copy()  # its prediction for that tick
            return out

        sim.step, ground.step = sim_recorded, ground_recorded

    run_in_process(_scenario(latency_s, seed=seed), tmp_path, prepare=instrument)
    ticks = sorted(set(truth) & set(shadow))
    assert len(ticks) > 100
    cos = [np.clip((truth[k] * shadow[k]).sum(axis=1), -1.0, 1.0) for k in ticks]
    return float(np.degrees(np.arccos(np.array(cos))).mean())


@pytest.mark.parametrize("seed", [7, 11])
def test_the_ground_shadow_follows_the_delayed_attitude(tmp_path, seed) -> None:
    """L = 5: the shadow that delays its commands like the actuator predicts the attitude
    closer to the truth than one that does not. Measured (unaware / aware mean angle): 2.6 on
    short.toml seed 7 (0.26 vs 0.68 deg), 1.9 on seed 11, 1.5 on the default scenario's
    geometry over 600 s; the bound is below all three."""
    aware = _shadow_attitude_error_deg(tmp_path / "aware", 5.0, aware=True, seed=seed)
    unaware = _shadow_attitude_error_deg(tmp_path / "unaware", 5.0, aware=False, seed=seed)
    assert unaware > 1.3 * aware
