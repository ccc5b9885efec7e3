"""Unit tests of the FDIR core: metric, guard, Table 1 classes, threshold rules, silence runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.ground.features import (
    band_metric,
    fault_metric,
    performance_class,
)
from swarm_fdir.ground.shadow import random_directions_in_cone
from swarm_fdir.ground.silence import silence_run_needed
from swarm_fdir.ground.thresholds import (
    ROBUST_FLOOR,
    THRESHOLD_POLICIES,
    TailPool,
    paper_threshold,
    robust_threshold,
    threshold_policy,
)
from swarm_fdir.scenario import THRESHOLD_RULES


def test_metric_is_zero_when_as_predicted_and_grows_with_deviation() -> None:
    assert fault_metric(2.0, 2.0, 1e-9) == 0.0
    assert fault_metric(1.0, 2.0, 1e-9) == pytest.approx(0.5)
    assert fault_metric(6.0, 2.0, 1e-9) == pytest.approx(2.0)
    assert fault_metric(-1.0, 2.0, 1e-9) == pytest.approx(1.5)


def test_band_metric_is_the_paper_metric_for_a_degenerate_band_and_zero_inside_a_band() -> None:
    for dh in (2.0, 1.0, 6.0, -1.0, 0.0):
        assert band_metric(dh, 2.0, (2.0, 2.0), 1e-9) == fault_metric(dh, 2.0, 1e-9)
    band = (1.5, 30.0)  # a never-seen POI at the edge of visibility: up to 15x the prediction
    assert band_metric(9.0, 2.0, band, 1e-9) == 0.0  # what a healthy agent could have got
    assert band_metric(1.5, 2.0, band, 1e-9) == 0.0 and band_metric(30.0, 2.0, band, 1e-9) == 0.0
    assert band_metric(60.0, 2.0, band, 1e-9) == pytest.approx(1.0)  # twice the band's top
    assert band_metric(0.75, 2.0, band, 1e-9) == pytest.approx(0.5)  # half its bottom
    for dh in (0.1, 0.75, 1.9, 2.0, 2.5, 29.0, 31.0, 90.0):  # never above the paper's metric
        assert band_metric(dh, 2.0, band, 1e-9) <= fault_metric(dh, 2.0, 1e-9)
    assert band_metric(0.0, 2.0, (0.0, 3.0), 1e-9) == 0.0  # it could have seen nothing
    assert band_metric(-1.0, 2.0, (0.0, 3.0), 1e-9) == math.inf  # H_i never falls
    # guarded: unexpected progress only above the band's top too
    assert band_metric(0.5, 1e-12, (0.0, 1e-12), 1e-9, unexpected=0.1) == math.inf
    assert band_metric(0.5, 1e-12, (0.0, 0.8), 1e-9, unexpected=0.1) is None


def test_shadow_band_brackets_the_prediction_and_is_degenerate_without_a_band() -> None:
    """``dH_lo <= dH_pred <= dH_hi`` on every window; with ``band_m`` 0 the band is the prediction
    itself; a wider band is no narrower (its positions see at least the edge POIs of the plan)."""
    from swarm_fdir.ground.shadow import ShadowSwarm
    from swarm_fdir.scenario import load_scenario
    from swarm_fdir.wire.worldcache import world_for

    s = load_scenario("scenarios/short.toml", overrides={"target.n_pois": 300})
    world = world_for(s)
    shadows = {}
    for band_m in (0.0, 1.0, 5.0):
        sh = ShadowSwarm(world, s, np.random.default_rng(0), samples=0)
        sh.band_m[:] = band_m
        for _ in range(120):
            sh.step()
        shadows[band_m] = sh
    widths = {}
    for band_m, sh in shadows.items():
        for i in range(s.agents.count):
            for a, b in ((0, 30), (30, 119)):
                lo, hi = sh.predicted_band(i, a, b)
                pred = sh.predicted(i, a, b)
                assert lo <= pred * (1 + 1e-12) and pred <= hi * (1 + 1e-12)
                widths[(band_m, i, a)] = hi - lo
                if band_m == 0.0:
                    assert lo == pytest.approx(pred, rel=1e-12) and hi == pytest.approx(
                        pred, rel=1e-12
                    )
    assert any(widths[(5.0, i, a)] > 0 for i in range(s.agents.count) for a in (0, 30))
    assert sum(widths[k] for k in widths if k[0] == 5.0) >= sum(
        widths[k] for k in widths if k[0] == 1.0
    )
    # the band does not move the prediction itself
    assert shadows[5.0].predicted(0, 0, 119) == shadows[0.0].predicted(0, 0, 119)


def test_shadow_holds_its_target_and_re_anchors_it_on_a_report() -> None:
    """With the pointing hysteresis the shadow holds a target per agent; a fresh report's
    ``target_poi`` replaces it (and the attitude), a target that is no POI leaves it."""
    from swarm_fdir.ground.shadow import ShadowSwarm
    from swarm_fdir.scenario import load_scenario
    from swarm_fdir.wire.worldcache import world_for

    s = load_scenario("scenarios/short.toml", overrides={"target.n_pois": 300})
    sh = ShadowSwarm(world_for(s), s, np.random.default_rng(0), samples=0)
    assert sh.switch_ratio == s.sensor.target_switch_ratio > 1.0
    for _ in range(20):
        sh.step()
    held = sh.target_poi.copy()
    assert (held >= 0).any()
    other = (int(held[0]) + 1) % 300
    sh.anchor_attitude(0, np.array([0.0, 0.0, 2.0]), other)
    assert sh.target_poi[0] == other and np.allclose(sh.boresight[0], [0.0, 0.0, 1.0])
    for bad in (-1, 300, 10**6):
        sh.anchor_attitude(0, np.array([0.0, 1.0, 0.0]), bad)
        assert sh.target_poi[0] == other
    assert np.array_equal(sh.target_poi[1:], held[1:])


def test_guard_nothing_expected() -> None:
    assert fault_metric(0.0, 1e-12, 1e-9) is None  # no information: not a fault by itself
    assert fault_metric(0.5, 1e-12, 1e-9) is None  # no typical increment known: no basis
    assert fault_metric(0.5, 1e-12, 1e-9, unexpected=0.1) == math.inf  # unexpected progress
    assert fault_metric(0.05, 1e-12, 1e-9, unexpected=0.1) is None  # within healthy noise


def test_guarded_window_with_unexpected_progress_raises_an_alarm() -> None:
    """The former bug: a guarded window gave H_m = inf but tau = inf too, and inf > inf is false."""
    from swarm_fdir.ground.alarms import AgentAlarms, WindowVerdict
    from swarm_fdir.scenario import FAULT_TYPES

    machine = AgentAlarms(FAULT_TYPES, 2)
    tau = 0.8  # the calibrated threshold is finite once armed
    verdict = WindowVerdict(anchored=True, exceeded=math.inf > tau, candidates=(), position_ok=True)
    assert machine.step(verdict) is None
    assert machine.step(verdict) == "alarm_raised" and machine.type == "unknown"


@pytest.mark.parametrize(
    ("dh", "pred", "cls"),
    [
        (0.5, 1.0, "deteriorating"),
        (-0.5, 1.0, "deteriorating"),
        (2.0, 1.0, "improved"),
        (1.0, 1.0, "nominal"),
        (-2.0, -1.0, "improved"),
        (2.0, -1.0, "deteriorating"),
    ],
)
def test_table1_classes(dh: float, pred: float, cls: str) -> None:
    assert performance_class(dh, pred) == cls


def test_paper_threshold_is_minimal_nonzero_deviation() -> None:
    samples = np.array([1.0, 0.9, 1.2, 0.5])
    assert paper_threshold(1.0, samples) == pytest.approx(0.1)
    assert paper_threshold(1.0, np.array([1.0, 1.0])) == math.inf  # no non-zero deviation


def test_robust_threshold_is_median_with_floor() -> None:
    assert robust_threshold(1.0, np.array([1.0, 0.95, 1.02])) == ROBUST_FLOOR
    wide = np.array([0.1, 0.2, 0.3, 2.0, 3.0])
    assert robust_threshold(1.0, wide) == pytest.approx(0.9)
    assert robust_threshold(0.0, wide) == math.inf


def test_threshold_rule_is_one_policy_per_scenario_rule() -> None:
    """Every ``fdir.threshold_rule`` has its policy, and each policy reads what its rule says:
    the pool (calibrated) or the threshold samples (paper, robust)."""
    assert set(THRESHOLD_POLICIES) == set(THRESHOLD_RULES)
    pool = TailPool(size=100, min_count=10)
    for x in np.linspace(0.0, 0.3, 60):
        pool.add(float(x))
    samples = np.array([1.0, 0.9, 1.2, 0.5])
    p = 1e-3
    assert threshold_policy("calibrated").threshold(1.0, samples, pool, p) == pool.threshold(p)
    assert threshold_policy("paper").threshold(1.0, samples, pool, p) == pytest.approx(0.1)
    assert threshold_policy("robust").threshold(1.0, samples, pool, p) == ROBUST_FLOOR
    assert all(threshold_policy(r).name == r for r in THRESHOLD_RULES)


def test_silence_run_needed_scales_with_loss() -> None:
    assert silence_run_needed(0.0, 2) == 2
    assert silence_run_needed(0.4, 2) == math.ceil(math.log(1e-4) / math.log(0.4))
    assert silence_run_needed(0.2, 2) < silence_run_needed(0.4, 2)


def test_cone_samples_within_epsilon() -> None:
    rng = np.random.default_rng(0)
    axes = np.array([[1.0, 0, 0], [0, 0, 1.0], [0.6, 0.8, 0]])
    d = random_directions_in_cone(rng, axes, math.radians(5), 200)
    assert d.shape == (3, 200, 3)
    assert np.allclose(np.linalg.norm(d, axis=2), 1.0)
    ang = np.degrees(np.arccos(np.clip(np.einsum("cnk,ck->cn", d, axes), -1, 1)))
    assert ang.max() <= 5.0 + 1e-9 and ang.mean() > 2.0


def test_state_machine_rules_and_events() -> None:
    from swarm_fdir.ground.alarms import CLEAR_RUNS, AgentAlarms, Mode, WindowVerdict, event
    from swarm_fdir.scenario import FAULT_TYPES

    m = AgentAlarms(FAULT_TYPES, 2)
    nav = WindowVerdict(
        anchored=True, exceeded=False, candidates=("nav_sensor",), position_ok=False
    )
    quiet = WindowVerdict(anchored=True, exceeded=False, candidates=(), position_ok=True)
    assert m.step(nav) is None and m.mode is Mode.NOMINAL
    assert m.step(nav) == "alarm_raised" and (m.mode, m.type) == (Mode.ALARM_TYPED, "nav_sensor")
    kinds = [m.step(quiet) for _ in range(CLEAR_RUNS * 2)]
    assert kinds[-1] == "alarm_cleared" and m.mode is Mode.NOMINAL and set(kinds[:-1]) == {None}
    assert m.silent() == "alarm_raised" and m.type == "transmitter_loss"
    assert all(m.step(quiet) is None for _ in range(20))  # transmitter loss never clears
    e = event("alarm_raised", 5, 1, "nav_sensor", metric=0.5)
    assert e.as_dict() == {
        "t_ns": 5,
        "agent": 1,
        "metric": 0.5,
        "kind": "alarm_raised",
        "type": "nav_sensor",
    }
    with pytest.raises(AttributeError):
        e.kind = "x"  # type: ignore[misc]


def test_cleared_alarm_sets_status_back_and_keeps_ever_flagged(tmp_path) -> None:
    import json
    from pathlib import Path

    from swarm_fdir.app.outputs import build_summary
    from swarm_fdir.scenario import load_scenario

    root = Path(__file__).resolve().parents[1]
    s = load_scenario(root / "scenarios" / "short.toml")
    parts = tmp_path / "parts"
    parts.mkdir()
    alarms = {
        "0": [{"t_s": 60.0, "type": "pointing_actuator", "cleared_t_s": 240.0}],
        "1": [{"t_s": 90.0, "type": "nav_sensor"}],
    }
    (parts / "ground.summary.json").write_text(json.dumps({"detector": {"alarms": alarms}}))
    summary = build_summary(tmp_path, s, "t", wall_time_s=0.0, mode="in_process")
    by_id = {a["id"]: a for a in summary["agents"]}
    assert (by_id[0]["status"], by_id[0]["ever_flagged"]) == ("nominal", True)
    assert (by_id[1]["status"], by_id[1]["ever_flagged"]) == ("faulty", True)
    assert (by_id[2]["status"], by_id[2]["ever_flagged"]) == ("nominal", False)


def test_an_exceedance_run_restarts_when_its_direction_flips() -> None:
    """A healthy agent that saw POIs a tick before its shadow reads +x then -x: two
    exceedances of opposite direction are no persistence; two of one direction are."""
    from swarm_fdir.ground.alarms import AgentAlarms, WindowVerdict

    def window(direction: int) -> WindowVerdict:
        return WindowVerdict(
            anchored=True, exceeded=True, candidates=(), position_ok=True, direction=direction
        )

    alternating = AgentAlarms(fault_types=("spurious_report",), persistence=2)
    assert [alternating.step(window(d)) for d in (1, -1, 1, -1, 1, -1)] == [None] * 6
    assert alternating.exceed_run == 1
    steady = AgentAlarms(fault_types=("spurious_report",), persistence=2)
    assert [steady.step(window(-1)) for _ in range(2)] == [None, "alarm_raised"]
    unknown_sign = AgentAlarms(fault_types=("spurious_report",), persistence=2)
    assert [unknown_sign.step(window(0)) for _ in range(2)] == [None, "alarm_raised"]


def test_a_high_psi_ratio_alone_is_no_signature_and_types_a_persisting_improved_h_test() -> None:
    """The psi ratio never flags a window by itself (held-out cases 7176, 7331, 7468); with a
    persisting "improved" H exceedance and nothing else it confirms a spurious report."""
    from swarm_fdir.ground.alarms import AgentAlarms, WindowVerdict
    from swarm_fdir.ground.candidates import window_candidates

    nominal = {
        "sensor_ratio": 1.0,
        "sensor_log_thr": 0.5,
        "pos_step_m": 0.0,
        "pos_step_thr_m": 1.0,
        "vel_dev_mps": 0.0,
        "vel_thr_mps": 1.0,
        "pos_dev_m": 0.0,
        "pos_thr_m": 1.0,
        "pointing_err_rad": 0.0,
        "pointing_thr_rad": 1.0,
        "anchored": 1.0,
        "psi_ratio": 1.74,
        "psi_thr": 1.41,
        "dH": 0.45,
        "dH_pred": 0.295,
    }
    assert window_candidates(nominal) == ()
    machine = AgentAlarms(("orbit_actuator", "spurious_report"), persistence=2)
    up = WindowVerdict(anchored=True, exceeded=True, candidates=(), position_ok=True, direction=1)
    assert machine.step(up, unexplained_gain=True) is None
    assert machine.step(up, unexplained_gain=True) == "alarm_raised"
    assert machine.type == "spurious_report"


def test_unexplained_gain_is_an_improved_window_without_a_telemetry_signature() -> None:
    """``unexplained_gain``: "improved" and (psi above its threshold, or no candidate)."""
    from swarm_fdir.ground.candidates import unexplained_gain

    healthy_psi = {"psi_ratio": 1.0, "psi_thr": 1.4}
    high_psi = {"psi_ratio": 2.0, "psi_thr": 1.4}
    assert unexplained_gain(healthy_psi, (), "improved")
    assert not unexplained_gain(healthy_psi, ("nav_sensor",), "improved")
    assert unexplained_gain(high_psi, ("nav_sensor",), "improved")
    for perf in ("deteriorating", "nominal", "no_information"):
        assert not unexplained_gain(high_psi, (), perf)


def test_a_late_report_re_anchors_the_shadows_target_and_not_its_attitude() -> None:
    """A report that arrives ticks after its own tick (a retry) carries a target the agent holds
    for a dwell, and an attitude that has moved on: the detector takes the target into the
    shadow and leaves its boresight (held-out case 14083: a shadow on the old target for a
    window after the agent switched, a false ``spurious_report``). A fresh report anchors both."""
    import dataclasses

    from swarm_fdir.ground import node as ground_node
    from swarm_fdir.ground.view import GroundView
    from swarm_fdir.scenario import load_scenario
    from tests.test_schema import _report

    s = load_scenario("scenarios/short.toml", overrides={"target.n_pois": 300})
    det = ground_node.build_core(s).detector
    sh = det.shadow
    every = round(s.fdir.report_interval_s / s.time.dt_s)
    for _ in range(every + 4):
        sh.step()
    reports: tuple[dict, ...] = tuple({} for _ in range(s.agents.count))
    boresight = sh.boresight[1].copy()
    other = (int(sh.target_poi[1]) + 1) % 300
    late = _report(seq=1, t_ns=round(every * s.time.dt_s * 1e9), target_poi=other)
    view = GroundView(tick=every + 4, reports=reports, shares=(), map_cost=lambda: 1.0)
    det.on_report(1, late, view)
    assert sh.target_poi[1] == other
    assert np.array_equal(sh.boresight[1], boresight)  # the late attitude is not taken
    fresh = dataclasses.replace(
        late, seq=2, t_ns=round((every + 3) * s.time.dt_s * 1e9), target_poi=(other + 1) % 300
    )
    det.on_report(1, fresh, view)
    assert sh.target_poi[1] == (other + 1) % 300
    assert np.allclose(sh.boresight[1], [0.0, 1.0, 0.0])
