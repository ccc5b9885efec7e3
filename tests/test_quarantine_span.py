"""A quarantine's span and weight (issue 34, the liars' belief): it retracts from the onset of
the evidence, not from the deciding window, and weighs the liar by the larger of what its
information and its claimed ranges say it books."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from swarm_fdir.ground.fdir import evidence_onset_ns
from swarm_fdir.ground.recovery import APPLY, Decision
from swarm_fdir.ground.state import Window
from swarm_fdir.scenario.faults import Recovery

S = 10**9


def _w(t_s: float, metric: float | None, *, improved: bool = True, **features: float) -> Window:
    return Window(
        t_ns=round(t_s * S),
        metric=metric,
        threshold=1.0,
        performance="improved" if improved else "deteriorating",
        features=dict(features),
        candidates=(),
    )


def test_the_onset_walks_back_through_suspect_windows_to_the_first_healthy_one() -> None:
    """Windows end at 60, 120, ...: healthy until 180, then more progress than predicted --
    over the threshold, or under it with a sequential test still positive -- with one
    unanchored window among them: the run starts at the end of the last healthy one."""
    windows = [
        _w(60, 0.2),
        _w(120, 0.3),
        _w(180, 0.1, improved=False),  # the last healthy one: the run starts at its end
        _w(240, 2.5),  # over the threshold
        _w(300, 0.4, gain_seq_s=3.0),  # under it, the CUSUM of that side positive
        _w(360, None),  # unanchored: passed over
        _w(420, 0.5, range_seq_s=1.0),
        _w(480, 1.7),  # the deciding window
    ]
    assert evidence_onset_ns(windows, 480 * S) == 180 * S
    # a healthy window in between ends the run there
    broken = windows[:5] + [_w(360, 0.2)] + windows[6:]
    assert evidence_onset_ns(broken, 480 * S) == 360 * S
    # the previous alarm's end is a floor: no window starting before it joins (the window
    # ending at 300 s starts at 240 s; the unanchored one is passed over, not a start)
    assert evidence_onset_ns(windows, 480 * S, floor_ns=300 * S) == 360 * S
    # a deciding window that is not itself suspect: the evidence time
    assert evidence_onset_ns(windows + [_w(540, 0.1)], 540 * S) == 540 * S
    # a window whose psi snapshot had not reached the ground is passed over like one without
    # H_m, even with a positive CUSUM: it neither starts nor breaks the run
    late = [_w(60, 0.1), _w(120, 0.2, anchored=0.0, gain_seq_s=1.0), _w(180, 2.0), _w(240, 2.0)]
    assert evidence_onset_ns(late, 240 * S) == 120 * S
    # a deteriorating exceedance is not a liar's
    assert evidence_onset_ns([_w(60, 0.1), _w(120, 3.0, improved=False)], 120 * S) == 120 * S


def test_a_decision_retracts_from_its_onset() -> None:
    d = Decision(1, "spurious_report", Recovery.QUARANTINE, APPLY, 480 * S, 180 * S)
    assert d.since_t_ns == 180 * S
    plain = Decision(1, "spurious_report", Recovery.QUARANTINE, APPLY, 480 * S)
    assert plain.since_t_ns == 480 * S


@pytest.mark.gate  # two whole suite-case runs in-process: the FDIR gate
def test_a_late_found_consistent_liar_is_retracted_from_its_onset_at_its_true_factor(
    tmp_path: Path,
) -> None:
    """Suite case 2307 (7 agents, 60 s windows, assigned PROs): a x2.8 consistent liar from
    2,280 s, found only at 2,895 s (its evidence window 2,880 s) under a wide calibrated
    threshold. The onset walks back to 2,280 s; its claimed ranges say x2.86 where its
    information over the shadow's prediction said 1.4, so the quarantine weighs it ~1/2.8.
    Before, it retracted from 2,880 s at 0.7 and the ground ended 7.4 % optimistic; now the
    ground is within 3 % of the truth, on the conservative side."""
    import swarm_fdir
    from swarm_fdir.scenario import apply_overrides, parse_scenario
    from swarm_fdir.studies import suite
    from tests.e2e_util import GAUSS_MARKOV_NAV
    from tests.test_avoidance import _load_gate

    doc = suite.with_variant(
        suite.scenario_doc(suite.case(2307, "spurious_report", duration_orbits=1.0)),
        "spurious_report:consistent",
    )
    doc = apply_overrides(doc, _load_gate().planning_overrides(doc, "assigned"))
    s = parse_scenario(apply_overrides(doc, GAUSS_MARKOV_NAV), base_dir=Path("."))
    (fault,) = s.faults
    res = swarm_fdir.run(s, out=tmp_path, in_process=True, no_viz=True, force=True)
    (raised,) = [e for e in res.events if e["kind"] == "alarm_raised" and e["agent"] == fault.agent]
    assert raised["type"] == "spurious_report"
    assert raised["onset_t_s"] == fault.start_s < raised["evidence_t_s"]
    actions = [
        e for e in res.events if e["kind"] == "recovery_action" and e["agent"] == fault.agent
    ]
    assert actions[0]["action"] == "apply" and actions[0]["since_t_s"] == fault.start_s
    weight = [a for a in actions if a["action"] in ("apply", "reweigh")][-1]["weight"]
    assert math.isclose(weight, 1.0 / fault.magnitude, rel_tol=0.1)
    m = res.summary["mission"]
    assert m["belief_optimism"] == 0.0 and m["belief_error"] < 0.03


def test_a_count_liars_factor_is_read_against_its_own_healthy_windows() -> None:
    """``image_ratio``: claimed over predicted images since the evidence, over the same ratio
    of the windows before the onset -- a camera that always sees 1.6x its shadow's images
    (close in, a metre off its plan) reads 1 healthy and ``g`` when it books each image ``g``
    times; fewer than five baseline windows or one window after: no measurement."""
    from swarm_fdir.ground.fdir import IMAGE_BASELINE_WINDOWS, FdirDetector

    det = object.__new__(FdirDetector)  # only the image track is read
    healthy = [(t * S, 16.0, 10.0) for t in range(60, 660, 60)]  # 1.6x, windows to 600 s
    lying = [(t * S, 3.0 * 16.0, 10.0) for t in range(660, 900, 60)]  # x3 from 600 s
    det.image_track = [healthy + lying]
    assert math.isclose(det.image_ratio(0, 660 * S, 600 * S), 3.0)
    # a healthy stretch against the healthy baseline: 1, though its raw ratio is 1.6
    det.image_track = [healthy]
    assert math.isclose(det.image_ratio(0, 420 * S, 360 * S), 1.0)
    det.image_track = [healthy + lying]
    det.image_track = [healthy[: IMAGE_BASELINE_WINDOWS - 1] + lying]
    assert det.image_ratio(0, 660 * S, 600 * S) is None  # too short a baseline
    det.image_track = [healthy + lying[:1]]
    assert det.image_ratio(0, 660 * S, 600 * S) is None  # one window after the evidence
