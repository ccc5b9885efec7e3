"""Closed-loop FDIR behaviour (in-process runs of short.toml, 100 POIs): a fault-free run raises
nothing; each fault the analytic tests cover is detected on the faulty agent, identified, and no
healthy agent alarms (isolation) -- with the sim's attitude-knowledge and camera-calibration noise
on, so no healthy statistic is exact."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.scenario import FaultSpec, load_scenario
from swarm_fdir.wire import keys
from tests.e2e_util import with_fault

ROOT = Path(__file__).resolve().parents[1]
FAULT_START_S = 90.0


def _run(tmp_path: Path, fault: str | None, scale: float = 1.0, mode: str = "scaled"):
    s = load_scenario(ROOT / "scenarios" / "short.toml", overrides={"target.n_pois": 100})
    assert s.sensor.attitude_noise_rad > 0 and s.sensor.sigma_calibration_noise > 0
    if fault:
        s = with_fault(s, fault, start_s=FAULT_START_S, scale=scale, mode=mode)
    return run_in_process(s, tmp_path).cores[keys.GROUND].detector


def test_fault_free_run_raises_nothing_and_healthy_statistics_are_noisy(tmp_path) -> None:
    det = _run(tmp_path, None)
    assert all(not st.alarms for st in det.state)
    windows = [w for st in det.state for w in st.windows]
    assert windows
    # real noise: no healthy statistic is exact, and each stays below its own threshold
    assert all(abs(math.log(w.features["sensor_ratio"])) > 1e-6 for w in windows)
    assert all(w.features["pointing_err_rad"] > 1e-6 for w in windows)
    assert all(w.features["pos_dev_m"] < w.features["pos_thr_m"] for w in windows)
    assert all(w.features["pointing_err_rad"] < w.features["pointing_thr_rad"] for w in windows)
    # the exact share check ran on every agent and never fired: claim / bound below 1
    assert all(st.share_margin and max(st.share_margin) <= 1.0 for st in det.state)
    assert not any("share_claim" in w.features for w in windows)


@pytest.mark.parametrize(
    ("fault", "scale", "mode"),
    [
        ("nav_sensor", 0.5, "scaled"),
        ("orbit_actuator", 0.5, "scaled"),
        ("pointing_actuator", 0.5, "scaled"),
        ("inspection_sensor", 0.5, "scaled"),
        # the consistent liar (x1.5 on everything it books): its ratios are healthy, its claimed
        # images are closer than its camera can be to any POI
        ("spurious_report", 0.5, "consistent"),
        # the scaled liar at 1.3x (its shares honest): its reported H_i change exceeds what its
        # own shares' rows allow (the exact share check, ground.sharecheck)
        ("spurious_report", 1.3 / 3.0, "scaled"),
    ],
)
def test_fault_detected_identified_and_isolated(tmp_path, fault, scale, mode) -> None:
    det = _run(tmp_path, fault, scale, mode)
    alarms = det.state[1].alarms
    assert alarms, f"{fault} not detected"
    assert alarms[0]["t_s"] >= FAULT_START_S
    assert alarms[0]["type"] == fault
    assert alarms[0]["t_s"] <= FAULT_START_S + 4 * 30.0  # within 4 report windows
    healthy = [i for i in range(len(det.state)) if i != 1]
    assert all(not det.state[i].alarms for i in healthy)


def _lossy_transmitter_loss(tmp_path: Path, retries: int):
    """short.toml (5 agents, 30 s windows, 300 s), every link up and 50 % of messages lost,
    agent 1's transmitter dead from 60 s."""
    s = load_scenario(
        ROOT / "scenarios" / "short.toml",
        overrides={
            "target.n_pois": 100,
            "comms.radius_m": math.inf,
            "comms.drop_probability": 0.5,
            "fdir.report_retries": retries,
        },
    )
    spec = FaultSpec(
        agent=1,
        type="transmitter_loss",
        start_s=60.0,
        duration_s=math.inf,
        magnitude=0.0,
        mode="scaled",
    )
    s = dataclasses.replace(s, faults=(spec,))
    return run_in_process(s, tmp_path).cores[keys.GROUND].detector


def test_retries_convict_a_dead_transmitter_at_50_percent_loss(tmp_path) -> None:
    """At 50 % loss one try per window needs ~14 silent windows (0.5^14 < 1e-4): not within
    this 10-window run. Five tries per window lose a live agent's window 3 % of the time, so
    the silence is proven in a few windows; no healthy agent alarms either way."""
    without = _lossy_transmitter_loss(tmp_path / "a", 0)
    assert all(not st.alarms for st in without.state)
    det = _lossy_transmitter_loss(tmp_path / "b", 4)
    assert [i for i, st in enumerate(det.state) if st.alarms] == [1]
    alarm = det.state[1].alarms[0]
    assert alarm["type"] == "transmitter_loss"
    assert alarm["t_s"] <= 60.0 + 6 * 30.0
    assert alarm["features"]["loss_rate"] < 0.25  # whole windows lost, not single tries
