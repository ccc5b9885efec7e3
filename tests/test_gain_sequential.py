"""Full evidence's sequential test on the H test's improved side (``FdirDetector._gain_sequential``,
issue 36): a consistent liar close in, whose ``H_m`` sits in the healthy pool's extreme tail
window after window but only now and then above the single-window threshold."""

from __future__ import annotations

import pytest

from tests.e2e_util import suite_detector


@pytest.mark.slow
def test_a_close_in_consistent_liar_is_found_by_the_sequential_test(tmp_path) -> None:
    """Held-out suite case 2032 (6 agents, 30 s windows, drop 0.32): agent 4 books its images
    x2.2 closer from 3,060 s, on a PRO passing within a few metres of the target, where the pose
    bounds are loose. Before the test: found after 66 windows (5,035 s); now within 10."""
    s, det = suite_detector(2032, "spurious_report", tmp_path)
    (fault,) = s.faults
    assert fault.agent == 4 and fault.mode == "consistent"
    window_s = s.fdir.report_interval_s
    first = det.state[4].alarms[0]
    assert first["type"] == "spurious_report"
    assert fault.start_s < first["evidence_t_s"] <= fault.start_s + 10 * window_s
    # found first by the range test since 2026-12-24 (tests/test_range_claim.py); the
    # sequential test on the improved side still crosses on the liar's windows
    crossed = [w.t_ns / 1e9 for w in det.state[4].windows if w.features.get("seq_exceeded")]
    assert crossed and fault.start_s < crossed[0] <= fault.start_s + 10 * window_s
    assert all(not st.alarms for i, st in enumerate(det.state) if i != 4)


@pytest.mark.slow
def test_the_sequential_test_raises_nothing_on_the_same_case_fault_free(tmp_path) -> None:
    """The same case with no fault: no alarm, the pool armed (the test ran)."""
    _, det = suite_detector(2032, "none", tmp_path)
    assert [a for st in det.state for a in st.alarms] == []
    assert len(det.h_pool) >= det.h_pool.min_count
    seq = [w.features.get("gain_seq_s", 0.0) for st in det.state for w in st.windows]
    assert max(seq) < 16.0
