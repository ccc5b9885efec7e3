"""The range test (``FeatureExtractor.range_test``, issue 36): the images' claimed mean range
against the shadow's predicted images, beyond what the reported offset from the plan allows --
a consistent liar close in, where the H test's spread is wider than the lie."""

from __future__ import annotations

import math

import pytest

from tests.e2e_util import suite_detector


def _liar_found(case: int, agent: int, windows: int, tmp_path):
    """Run suite case ``case``'s liar: it is ``agent``'s consistent liar, and its first alarm is
    a spurious report within ``windows`` report windows of the start; (scenario, detector,
    that alarm)."""
    s, det = suite_detector(case, "spurious_report", tmp_path)
    (fault,) = s.faults
    assert fault.agent == agent and fault.mode == "consistent"
    first = det.state[agent].alarms[0]
    assert first["type"] == "spurious_report"
    limit_s = fault.start_s + windows * s.fdir.report_interval_s
    assert fault.start_s < first["evidence_t_s"] <= limit_s
    return s, det, first


@pytest.mark.slow
def test_a_consistent_liar_found_by_nothing_else_is_found_by_its_ranges(tmp_path) -> None:
    """Suite case 2097 (8 agents, 5 s ticks, 120 s windows, a PRO 10-14 m from the target):
    agent 4 books its images x1.68 closer from 1,680 s. The H test's calibrated threshold sat at
    10-16 over its windows' 0.5-2 (never found before); its claimed mean range reads ~-0.26 below
    the predicted one, past the geometric allowance window after window: found within 10
    windows by the range test's CUSUM, typed, and no other agent raises."""
    _, det, first = _liar_found(2097, 4, 10, tmp_path)
    assert first["features"].get("range_seq_exceeded") == 1.0
    assert all(not st.alarms for i, st in enumerate(det.state) if i != 4)


@pytest.mark.slow
def test_a_close_in_consistent_liar_is_found_by_its_ranges(tmp_path) -> None:
    """Suite case 2119 (4 agents, 2 s ticks, 60 s windows, ranges 3-8 m): agent 1 books its
    images x2.16 closer from 3,180 s. Its ``dH / dH_pred`` spans 0.001-9 healthy and faulty
    alike (never found before); its claimed mean range reads ~ln(1/sqrt(2.16)) = -0.38 below
    the predicted one: found (13 windows: half its windows show less progress than predicted,
    and only the liar's side counts), typed."""
    s, det, _ = _liar_found(2119, 1, 15, tmp_path)
    (fault,) = s.faults
    lies = [
        w.features["range_log_ratio"]
        for w in det.state[1].windows
        if w.t_ns / 1e9 > fault.start_s + s.fdir.report_interval_s
        and "range_log_ratio" in w.features
    ]
    assert lies and abs(sorted(lies)[len(lies) // 2] - math.log(1 / math.sqrt(2.16))) < 0.1
    assert all(not st.alarms for i, st in enumerate(det.state) if i != 1)


@pytest.mark.slow
def test_the_same_case_fault_free_stays_within_the_allowance(tmp_path) -> None:
    """Fault-free: no alarm, the test ran (the statistic there, the pool armed), and no
    agent's range CUSUM came near its limit."""
    _, det = suite_detector(2119, "none", tmp_path)
    assert [a for st in det.state for a in st.alarms] == []
    windows = [w for st in det.state for w in st.windows if "range_log_ratio" in w.features]
    assert len(windows) > 100
    assert len(det.range_pool) >= det.range_pool.min_count
    assert max(w.features.get("range_seq_s", 0.0) for w in windows) < 0.75 * 16.0
