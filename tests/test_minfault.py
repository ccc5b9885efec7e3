"""The smallest-fault grid's pure parts (``swarm_fdir.studies.minfault``), on analytic cases."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from swarm_fdir.scenario import NOMINAL_MAGNITUDE
from swarm_fdir.studies import minfault
from swarm_fdir.studies.minfault import Crossing, active_sizes, crossing

Z95 = 1.959963984540054


# ----------------------------------------------------------------------------------- sizes


def test_magnitude_scales_additive_types_and_the_excess_of_multipliers() -> None:
    assert minfault.magnitude("nav_sensor", 0.35, 10.0) == pytest.approx(3.5)
    assert minfault.magnitude("orbit_actuator", 1.0, 0.05) == 0.05
    # 4x variance: 0.1 of it is 1.3x, 0 is healthy (1x), 1 is nominal
    assert minfault.magnitude("inspection_sensor", 0.1, 4.0) == pytest.approx(1.3)
    assert minfault.magnitude("spurious_report", 0.0, 3.0) == 1.0
    assert minfault.magnitude("spurious_report", 1.0, 3.0) == 3.0
    assert minfault.magnitude("transmitter_loss", 5.0, 0.0) == 0.0
    for t, nominal in NOMINAL_MAGNITUDE.items():
        if t != "transmitter_loss":
            assert minfault.magnitude(t, 1.0, nominal) == pytest.approx(nominal)
    with pytest.raises(ValueError, match="fraction"):
        minfault.magnitude("nav_sensor", -0.1, 10.0)


def test_outage_is_windows_for_transmitter_loss_and_forever_otherwise() -> None:
    assert minfault.outage_s("transmitter_loss", 3, 60.0) == 180.0
    assert minfault.outage_s("nav_sensor", 3, 60.0) == math.inf
    with pytest.raises(ValueError, match="size"):
        minfault.outage_s("transmitter_loss", 0, 60.0)


def test_detection_origin_is_the_first_receivable_window() -> None:
    always = minfault.detection_origin_s(600.0, 60.0, lambda t: True, 6000.0)
    assert always == 600.0  # fault at a report tick, in range: its own window
    assert minfault.detection_origin_s(630.0, 60.0, lambda t: True, 6000.0) == 630.0
    # out of range until t = 900: the window closed by the report at 900 starts at 840
    assert minfault.detection_origin_s(600.0, 60.0, lambda t: t >= 900.0, 6000.0) == 840.0
    assert minfault.detection_origin_s(600.0, 60.0, lambda t: False, 6000.0) is None
    with pytest.raises(ValueError, match="report_interval_s"):
        minfault.detection_origin_s(600.0, 0.0, lambda t: True, 6000.0)


# ----------------------------------------------------------------------------------- intervals


@pytest.mark.parametrize("n", [1, 5, 20, 100])
def test_wilson_at_zero_and_all_successes_has_its_closed_form(n: int) -> None:
    lo, hi = minfault.wilson(0, n)
    assert lo == 0.0 and hi == pytest.approx(Z95**2 / (n + Z95**2))
    lo, hi = minfault.wilson(n, n)
    assert hi == 1.0 and lo == pytest.approx(n / (n + Z95**2))


def test_wilson_is_symmetric_and_contains_the_estimate() -> None:
    lo, hi = minfault.wilson(5, 10)
    assert lo == pytest.approx(1 - hi) and lo < 0.5 < hi
    lo, hi = minfault.wilson(9, 10)
    assert lo < 0.9 < hi
    assert all(math.isnan(x) for x in minfault.wilson(0, 0))
    with pytest.raises(ValueError, match="k"):
        minfault.wilson(11, 10)


@pytest.mark.parametrize("n", [1, 6, 30])
def test_clopper_pearson_at_the_ends_has_its_closed_form(n: int) -> None:
    lo, hi = minfault.clopper_pearson(0, n)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / n))
    lo, hi = minfault.clopper_pearson(n, n)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / n))
    # exact is wider than Wilson
    assert minfault.clopper_pearson(3, n if n > 3 else 3)[0] <= minfault.wilson(3, max(n, 3))[0]


# ----------------------------------------------------------------------------------- crossing


def test_crossing_interpolates_in_log_size() -> None:
    c = crossing([0.1, 1.0], [0.8, 1.0])
    assert c.kind == "interpolated" and c.value == pytest.approx(math.sqrt(0.1))
    c = crossing([0.2, 0.4], [0.0, 0.9])  # exactly on the upper point
    assert c.value == pytest.approx(0.4)


def test_crossing_takes_the_point_from_which_the_rate_stays_up() -> None:
    # 0.2 reaches 1.0, 0.5 falls back to 0.5: the crossing is between 0.5 and 1
    c = crossing([0.1, 0.2, 0.5, 1.0], [0.0, 1.0, 0.5, 1.0])
    assert c.kind == "interpolated" and c.value == pytest.approx(0.5 * 2**0.8)


def test_crossing_ends_and_missing_points() -> None:
    assert crossing([0.1, 0.2], [0.95, 1.0]) == Crossing(0.1, "below")
    assert crossing([0.1, 0.2, 1.5], [0.0, 0.5, 0.8]) == Crossing(1.5, "above")
    assert crossing([0.1, 0.2], [math.nan, math.nan]).kind == "none"
    # a size without runs is skipped: 0.3 (nan) does not end the interpolation
    c = crossing([0.1, 0.3, 1.0], [0.8, math.nan, 1.0])
    assert c.value == pytest.approx(math.sqrt(0.1))
    assert crossing([0.1, 0.2], [0.95, 1.0]).text() == "<= 0.1"
    assert crossing([0.1, 0.2], [0.0, 0.5]).text() == "> 0.2"
    with pytest.raises(ValueError, match="ascending"):
        crossing([0.2, 0.1], [0.0, 1.0])
    with pytest.raises(ValueError, match="> 0"):
        crossing([0.0, 0.1], [0.0, 1.0])


# ----------------------------------------------------------------------------------- bookkeeping


def test_active_sizes_keep_the_bracket_of_the_crossing() -> None:
    s = [1.0, 2.0, 3.0, 4.0, 5.0]
    counts = {1.0: (0, 1), 2.0: (0, 1), 3.0: (1, 2), 4.0: (1, 1), 5.0: (1, 1)}
    assert active_sizes(s, counts) == [2.0, 3.0, 4.0]
    assert active_sizes(s, {x: (1, 1) for x in s}) == [1.0]
    assert active_sizes(s, {x: (0, 1) for x in s}) == [5.0]
    # non-monotone: a miss above a hit keeps everything in between
    counts = {1.0: (0, 1), 2.0: (1, 1), 3.0: (0, 1), 4.0: (1, 1), 5.0: (1, 1)}
    assert active_sizes(s, counts) == [1.0, 2.0, 3.0, 4.0]
    # a size not yet measured keeps the whole grid
    assert active_sizes(s, {1.0: (0, 1)}) == s
    assert active_sizes(s, {x: (1, 1) for x in s}, min_runs=2) == s


def test_records_resume_skipping_done_runs_and_torn_lines(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    assert minfault.load_records(path) == []
    minfault.record(path, {"key": "a", "status": "ok"})
    minfault.record(path, {"key": "b", "status": "failed"})
    with path.open("a") as f:
        f.write('{"key": "c", "sta')  # interrupted write
    recs = minfault.load_records(path)
    assert [r["key"] for r in recs] == ["a", "b"]
    assert minfault.pending(["a", "b", "c"], recs) == ["b", "c"]
    assert minfault.point_key("nav_sensor", 0.35, 0.3, 101) == "nav_sensor/0.35/0.3/101"


def _rec(key: str, size: float, detected: bool, delay: float | None = None) -> dict:
    return {
        "key": key,
        "status": "ok",
        "type": "nav_sensor",
        "drop": 0.0,
        "size": size,
        "detected": detected,
        "delay_windows": delay,
        "false_alarms": 0,
        "healthy_agent_orbits": 1.5,
    }


def test_summarize_counts_each_key_once_with_wilson_intervals() -> None:
    recs = [
        _rec("a", 0.5, False),
        _rec("a", 0.5, True, 2.0),  # rerun of the same key: the last one counts
        _rec("b", 0.5, False),
        _rec("c", 0.5, True, 4.0),
        {**_rec("d", 0.5, True, 1.0), "status": "failed"},
    ]
    p = minfault.summarize(recs)[("nav_sensor", 0.0, 0.5)]
    assert (p.runs, p.detected) == (3, 2)
    assert (p.lo, p.hi) == pytest.approx(minfault.wilson(2, 3))
    assert p.median_delay_windows == 4.0  # upper median of [2, 4]
    assert p.healthy_agent_orbits == pytest.approx(4.5)


def _result(alarms: dict) -> dict:
    return {
        "faults": [{"agent": 1, "type": "nav_sensor", "start_s": 600.0, "magnitude": 5.0}],
        "alarms": alarms,
        "trace": {},
        "report_interval_s": 60.0,
        "sim_time_s": 3000.0,
        "orbits": 0.5,
        "persistence": 2,
    }


def test_score_run_counts_delay_from_the_origin_and_false_alarms() -> None:
    al = {"t_s": 0.0, "type": "nav_sensor"}
    r = _result({"1": [{**al, "t_s": 1020.0}], "0": [], "2": [{**al, "t_s": 300.0}]})
    s = minfault.score_run(r, origin_s=840.0, healthy_agents=4)
    assert s["detected"] and s["delay_windows"] == pytest.approx(3.0)
    assert s["identified"] == "nav_sensor" and s["false_alarms"] == 1
    assert s["false_alarm_list"] == [{"agent": "2", "t_s": 300.0, "type": "nav_sensor"}]
    # healthy agents' orbits + the faulty agent's orbits before the fault (period 6000 s)
    assert s["healthy_agent_orbits"] == pytest.approx(4 * 0.5 + 600.0 / 6000.0)
    late = minfault.score_run(_result({"1": [{**al, "t_s": 840.0 + 661.0}]}), 840.0, 4)
    assert late["detected_any"] and not late["detected"]
    early = minfault.score_run(_result({"1": [{**al, "t_s": 500.0}]}), 840.0, 4)
    assert not early["detected"] and early["false_alarms"] == 1
    never = minfault.score_run(_result({"1": [{**al, "t_s": 700.0}]}), None, 4)
    assert never["detected_any"] and not never["detected"]


def test_active_sizes_skip_unmeasured_sizes_outside_the_bracket() -> None:
    s = [1.0, 2.0, 3.0, 4.0, 5.0]
    # a climb that stopped at two detections: 5 never ran and is not needed
    assert active_sizes(s, {1.0: (0, 1), 2.0: (0, 1), 3.0: (1, 1), 4.0: (1, 1)}) == [2.0, 3.0]
    # a climb still missing at its top: everything above the last all-miss stays
    assert active_sizes(s, {1.0: (0, 1), 2.0: (0, 1)}) == [2.0, 3.0, 4.0, 5.0]


def test_saturated_needs_the_two_largest_sizes_detected_every_time() -> None:
    assert minfault.saturated({1.0: (0, 1), 2.0: (1, 1), 3.0: (1, 1)})
    assert not minfault.saturated({1.0: (1, 1), 2.0: (1, 1), 3.0: (0, 1)})
    assert not minfault.saturated({3.0: (1, 1)})
    assert not minfault.saturated({2.0: (1, 1), 3.0: (1, 2)})
