"""The range test's own pool and CUSUM (``FdirDetector._admit_ranges``, ``_range_sequential``,
issue 36): a consistent liar never calibrates the pool it is tested against, the test runs from
``RANGE_MIN_POOL`` healthy windows, and a window of closer images but less progress holds the
CUSUM instead of draining it."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from swarm_fdir.ground.fdir import RANGE_MIN_POOL, RANGE_PRIOR_WINDOWS, FdirDetector
from swarm_fdir.ground.sequential import DRIFT
from swarm_fdir.ground.state import Window
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire.worldcache import world_for
from tests.e2e_util import suite_detector

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def setup():
    s = load_scenario(ROOT / "scenarios" / "short.toml").public()
    return s, world_for(s)


def _window(t_s: float, log_ratio: float, allow: float, performance: str = "improved") -> Window:
    """A healthy-looking, anchored, informative window with the range test's two features."""
    return Window(
        t_ns=round(t_s * 1e9),
        metric=0.1,
        threshold=10.0,
        performance=performance,
        features={
            "anchored": 1.0,
            "psi_ratio": 1.0,
            "psi_valid": 0.0,
            "range_log_ratio": log_ratio,
            "range_allow": allow,
        },
        candidates=(),
    )


def test_a_run_of_closer_claims_never_enters_the_pool(setup) -> None:
    """Agent 0 claims images 0.1 closer than the allowance in every window (a consistent liar
    whose H test stays quiet): none of its excesses calibrates, while agent 1's healthy windows
    do; one isolated excess of agent 2 is the tail the pool must learn, and calibrates."""
    s, world = setup
    det = FdirDetector(s, world)
    for k in range(1, 30):
        det._calibrate(0, _window(30 * k, -0.4, 0.3))
        det._calibrate(1, _window(30 * k, -0.01, 0.3))
        det._calibrate(2, _window(30 * k, -0.45 if k == 5 else 0.0, 0.3))
    values = sorted(det.range_pool.values)
    assert values[-1] == pytest.approx(0.15)  # agent 2's one excess
    assert values.count(0.0) == len(values) - 1 and len(values) > 40
    assert 0.1 not in [round(v, 6) for v in values]  # agent 0's never


def test_the_range_cusum_runs_from_a_small_pool(setup) -> None:
    """From ``RANGE_MIN_POOL`` healthy values of its run a lying window adds
    ``ln(n + RANGE_PRIOR_WINDOWS + 1) - DRIFT`` (the design-time prior counts beside the run's
    pool); below it the test waits (the prior alone does not arm it)."""
    s, world = setup
    det = FdirDetector(s, world)
    for _ in range(RANGE_MIN_POOL - 1):
        det.range_pool.add(0.0)
    lie = _window(30, -0.4, 0.3)
    det._range_sequential(0, lie)
    assert "range_seq_s" not in lie.features
    det.range_pool.add(0.0)
    lie = _window(60, -0.4, 0.3)
    det._range_sequential(0, lie)
    n = RANGE_MIN_POOL
    assert lie.features["range_seq_s"] == pytest.approx(
        math.log(n + RANGE_PRIOR_WINDOWS + 1) - DRIFT
    )


def test_closer_images_with_less_progress_hold_the_cusum(setup) -> None:
    """A liar's window can show less progress than its shadow predicts while its ranges still
    lie: it leaves the CUSUM where it was (and says so: the quarantine's onset walks back over
    windows whose sequential test is positive); a window within the allowance drains it."""
    s, world = setup
    det = FdirDetector(s, world)
    for _ in range(100):
        det.range_pool.add(0.0)
    det._range_sequential(0, _window(30, -0.4, 0.3))
    det._range_sequential(0, _window(60, -0.4, 0.3))
    held = det.range_cusums[0].s[1]
    assert held == pytest.approx(2 * (math.log(101 + RANGE_PRIOR_WINDOWS) - DRIFT))
    for t in (90, 120, 150):
        w = _window(t, -0.5, 0.35, performance="deteriorating")
        det._range_sequential(0, w)
        assert w.features["range_seq_s"] == pytest.approx(held)  # the onset's walk-back reads it
    assert det.range_cusums[0].s[1] == pytest.approx(held)
    det._range_sequential(0, _window(180, -0.01, 0.35, performance="deteriorating"))
    assert det.range_cusums[0].s[1] == pytest.approx(held - DRIFT)


@pytest.mark.slow
def test_a_consistent_liar_of_a_small_swarm_is_found_by_its_ranges(tmp_path) -> None:
    """Suite case 2415 (3 agents, 90 s windows, ranges 3-7 m): agent 1 books its images x3.6
    closer from 1,260 s. Its own windows calibrated the range pool before (excesses up to 0.6
    in a pool of healthy zeros) and it was never found; now the pool holds healthy windows only
    and the liar is found (13 windows: the pool is small, so each window's p-value is no
    smaller than ``1 / (n + 1)``), typed, and no other agent raises."""
    s, det = suite_detector(2415, "spurious_report:consistent", tmp_path)
    (fault,) = s.faults
    assert fault.agent == 1 and fault.mode == "consistent"
    first = det.state[1].alarms[0]
    assert first["type"] == "spurious_report"
    assert fault.start_s < first["evidence_t_s"] <= fault.start_s + 15 * s.fdir.report_interval_s
    assert all(not st.alarms for i, st in enumerate(det.state) if i != 1)
    assert max(det.range_pool.values) < 0.1  # the liar's 0.3-0.5 never in it


@pytest.mark.slow
def test_the_same_small_swarm_fault_free_raises_nothing(tmp_path) -> None:
    """The same case without the liar: the range test armed early and nothing raised."""
    _, det = suite_detector(2415, "none", tmp_path)
    assert [a for st in det.state for a in st.alarms] == []
    assert len(det.range_pool) >= RANGE_MIN_POOL
