"""The pointing policy's target choice and its hysteresis (``inspection.pointing``)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_fdir.inspection.pointing import TARGET_SWITCH_RATIO_DEFAULT, select_target_poi


def test_plain_argmax_without_hysteresis() -> None:
    """``switch_ratio = 1`` (or no held target) is the max ``phi V`` candidate, -1 with none."""
    phi = np.array([1.0, 2.0, 1.0, 5.0])
    v = np.array([1.0, 1.0, 3.0, 1.0])
    cand = np.array([[True, True, True, False], [False, False, False, False]])
    assert select_target_poi(phi, v, cand).tolist() == [2, -1]
    assert select_target_poi(phi, v, cand, np.array([1, 1]), 1.0).tolist() == [2, -1]


def test_hysteresis_holds_within_the_ratio_and_switches_beyond() -> None:
    """The held target stays while its score is within ``switch_ratio`` of the best; a better
    rival beyond it, or the held POI no longer a candidate, switches."""
    phi = np.ones(3)
    cand = np.ones((1, 3), dtype=bool)
    held = np.array([0])
    assert select_target_poi(phi, np.array([1.0, 1.2, 0.1]), cand, held, 1.25).tolist() == [0]
    assert select_target_poi(phi, np.array([1.0, 1.3, 0.1]), cand, held, 1.25).tolist() == [1]
    gone = np.array([[False, True, True]])
    assert select_target_poi(phi, np.array([1.0, 1.2, 0.1]), gone, held, 1.25).tolist() == [1]
    none = np.zeros((1, 3), dtype=bool)
    assert select_target_poi(phi, np.ones(3), none, held, 1.25).tolist() == [-1]
    # -1 held (the first tick) is the plain argmax
    assert select_target_poi(phi, np.array([1.0, 1.2, 0.1]), cand, np.array([-1]), 1.25) == [1]


def _fly(v0: np.ndarray, rng: np.random.Generator, switch_ratio: float, ticks: int):
    """Two copies of a map (an agent and its shadow) image the targets they choose; the
    shadow's gains differ from the agent's by 5 % noise (the calibration noise), and every 30
    ticks the shadow is re-anchored on the agent's map and target (a share and a report).
    Returns the agent's switches and the ticks on which the two chose different targets."""
    phi = np.ones(v0.size)
    cand = np.ones((2, v0.size), dtype=bool)
    info = np.stack([1.0 / v0, 1.0 / v0])
    held = np.array([-1, -1])
    switches = disagree = 0
    for k in range(ticks):
        if k % 30 == 0:
            info[1], held[1] = info[0], held[0]
        target = select_target_poi(phi, 1.0 / info, cand, held, switch_ratio)
        switches += int(held[0] >= 0 and target[0] != held[0])
        disagree += int(target[0] != target[1])
        gain = 0.02 * info[0, target[0]] * np.array([1.0, 1.0 + 0.05 * rng.standard_normal()])
        info[[0, 1], target] += gain
        held = target.copy()
    return switches, disagree


def test_hysteresis_stops_chatter_between_near_equal_pois() -> None:
    """Four near-equal POIs, each image 2 % of a target's information: the plain argmax flips
    target every tick and a copy of the map with 5 % noisy gains, re-anchored every 30 ticks,
    disagrees with it on about half the ticks (held-out fault-free 12177's false alarm); the
    default margin holds each target for ~16 ticks and the copies disagree on < 5 %."""
    v0 = np.array([1.0, 0.999, 0.998, 0.997])
    plain = _fly(v0, np.random.default_rng(3), 1.0, 400)
    held = _fly(v0, np.random.default_rng(3), TARGET_SWITCH_RATIO_DEFAULT, 400)
    assert plain[0] > 300 and held[0] < 40
    assert plain[1] > 100 and held[1] < 20  # ~50 % of ticks against < 5 %


def test_the_scenario_key(tmp_path) -> None:
    """``[sensor] target_switch_ratio`` defaults to the documented margin; below 1 fails naming
    the key."""
    import tomllib
    from pathlib import Path

    from swarm_fdir.scenario import ScenarioError, parse_scenario

    root = Path(__file__).resolve().parents[1]
    doc = tomllib.loads((root / "scenarios" / "short.toml").read_text())
    s = parse_scenario(doc, base_dir=root / "scenarios")
    assert s.sensor.target_switch_ratio == TARGET_SWITCH_RATIO_DEFAULT
    doc["sensor"]["target_switch_ratio"] = 0.9
    with pytest.raises(ScenarioError, match="target_switch_ratio"):
        parse_scenario(doc, base_dir=root / "scenarios")
