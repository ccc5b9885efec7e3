"""The calibration pool's suspect neighbourhoods (``FdirDetector._calibrate``, issue 36): an agent
that exceeds the threshold again and again without making ``persistence`` in a row never feeds
its own windows into the swarm's pool, so it cannot lift the threshold it is tested against."""

from __future__ import annotations

import pytest

from swarm_fdir.ground.alarms import CLEAR_RUNS
from tests.e2e_util import suite_detector


@pytest.mark.slow
def test_a_count_liar_does_not_calibrate_its_own_threshold(tmp_path) -> None:
    """Suite case 2160 (3 agents, 2 s ticks, 120 s windows): agent 1 books each image x3.1 from
    2,640 s, just as the pool arms. Its first window read ``H_m`` ~128 (over the threshold of
    ~2), the next one under it; admitted between the two, that window lifted the threshold to
    ~300 for the rest of the run and the liar was never found. Now: the threshold stays at the
    healthy spread, the liar is found within 10 windows and typed, nobody else raises."""
    s, det = suite_detector(2160, "spurious_report:counts", tmp_path)
    (fault,) = s.faults
    assert fault.agent == 1 and fault.mode == "counts"
    window_s = s.fdir.report_interval_s
    first = det.state[1].alarms[0]
    assert first["type"] == "spurious_report"
    assert fault.start_s < first["evidence_t_s"] <= fault.start_s + 10 * window_s
    assert all(not st.alarms for i, st in enumerate(det.state) if i != 1)
    after = [w for w in det.state[0].windows if w.t_ns / 1e9 > fault.start_s]
    assert max(w.threshold for w in after) < 10.0  # was ~300 (the liar's window in the pool)
    assert max(det.h_pool.values) < 10.0


@pytest.mark.slow
def test_the_same_case_fault_free_raises_nothing_and_calibrates(tmp_path) -> None:
    """Fault-free, the rule costs the pool only windows near a healthy exceedance: no alarm,
    the pool armed, and every agent's windows in it apart from the few near its exceedances."""
    _, det = suite_detector(2160, "none", tmp_path)
    assert [a for st in det.state for a in st.alarms] == []
    assert len(det.h_pool) >= det.h_pool.min_count
    assert det.suspect_span == CLEAR_RUNS * det.persistence
    informative = sum(
        1 for st in det.state for w in st.windows if w.metric is not None and not w.candidates
    )
    assert len(det.h_pool) >= 0.6 * min(informative, det.h_pool.values.maxlen or informative)
