"""The truth's safe-set check (``sim.maneuvers.MissionTruth.check``): which violations it reports,
once per episode, with the live agents' own ids, and the closest distances it keeps."""

from __future__ import annotations

import numpy as np

from swarm_fdir.sim.maneuvers import MissionTruth, SafeSetViolation


def _truth() -> MissionTruth:
    return MissionTruth(
        n_agents=4, keep_out_m=10.0, min_separation_m=5.0, completion_h=0.0, report_events=True
    )


def test_violations_are_reported_once_per_episode_with_the_agents_ids() -> None:
    truth = _truth()
    pos = np.array([[5.0, 0, 0], [50.0, 0, 0], [20.0, 0, 0], [23.0, 0, 0]])
    events = truth.check(0.0, 0, [0, 1, 2, 3], pos, 1.0)
    got = [(e.violation, e.agents, e.distance_m) for e in events]
    assert all(isinstance(e, SafeSetViolation) for e in events)
    assert got == [("keep_out", (0,), 5.0), ("separation", (2, 3), 3.0)]
    assert truth.violations == 2
    assert truth.check(1.0, 10**9, [0, 1, 2, 3], pos, 1.0) == []  # the same episodes go on
    assert truth.violations == 2
    assert truth.min_separation_seen_m == 3.0 and truth.min_target_distance_m == 5.0


def test_only_live_rows_count_and_pairs_name_the_live_ids() -> None:
    truth = _truth()
    pos = np.array([[5.0, 0, 0], [30.0, 0, 0], [60.0, 0, 0], [31.0, 1.0, 0]])
    events = truth.check(0.0, 0, [1, 3], pos, 1.0)  # agent 0 (inside keep-out) is not live
    assert [(e.violation, e.agents) for e in events] == [("separation", (1, 3))]
    assert truth.min_separation_seen_m == float(np.linalg.norm(pos[1] - pos[3]))
    # the pairs and their order match a brute-force loop over every live pair
    rng = np.random.default_rng(5)
    for _ in range(20):
        truth = _truth()
        live = sorted(rng.choice(4, size=rng.integers(2, 5), replace=False).tolist())
        pos = rng.uniform(-20, 20, size=(4, 3))
        events = truth.check(0.0, 0, live, pos, 1.0)
        expected = [("keep_out", (a,)) for a in live if np.linalg.norm(pos[a]) < 10.0]
        expected += [
            ("separation", (a, b))
            for j, a in enumerate(live)
            for b in live[j + 1 :]
            if np.linalg.norm(pos[a] - pos[b]) < 5.0
        ]
        assert [(e.violation, e.agents) for e in events] == expected
