"""A quarantine's weight re-measured as its evidence grows (``GroundCore._refine_weights``,
issue 34): the first weight comes from two report windows; each time the windows since the
evidence double it is measured again from all of them and raised when they say the source is
worth more, on the ground's map and by command in every peer's."""

from __future__ import annotations

from pathlib import Path

import pytest


def _run(fault: str, tmp_path: Path):
    import swarm_fdir
    from swarm_fdir.scenario import apply_overrides, parse_scenario
    from swarm_fdir.studies import suite
    from tests.e2e_util import GAUSS_MARKOV_NAV
    from tests.test_avoidance import _load_gate

    base = fault.partition(":")[0]
    doc = suite.scenario_doc(suite.case(2415, base, duration_orbits=1.0))
    if fault != base:
        doc = suite.with_variant(doc, fault)
    doc = apply_overrides(doc, _load_gate().planning_overrides(doc, "assigned"))
    s = parse_scenario(apply_overrides(doc, GAUSS_MARKOV_NAV), base_dir=Path("."))
    return s, swarm_fdir.run(s, out=tmp_path, in_process=True, no_viz=True, force=True)


@pytest.mark.slow
def test_a_liar_of_its_share_alone_gets_its_honest_rows_back(tmp_path: Path) -> None:
    """Suite case 2415 (3 agents, 90 s windows, assigned PROs): agent 1 inflates its ``H_i``
    x3.6 from 1,260 s, its rows honest. Its first two windows after the evidence read an
    information ratio of 1.8 (the shadow under-predicts this close-in camera), so it was weighed
    0.55 and the ground ended 21 % above its fault-free twin. Re-measured as the windows double,
    the weight rises towards 1 and the ground ends within 3 % of the twin; every re-weigh went to
    both peers, and was executed once by each."""
    s, liar = _run("spurious_report", tmp_path / "liar")
    (fault,) = s.faults
    assert fault.mode == "scaled"
    actions = [
        e for e in liar.events if e["kind"] == "recovery_action" and e["agent"] == fault.agent
    ]
    weights = [a["weight"] for a in actions if a["action"] in ("apply", "reweigh")]
    assert weights == sorted(weights) and weights[-1] > 0.9 and len(weights) >= 3
    assert weights[1] < 0.7  # the two-window measurement
    for a in actions:
        assert len(a["command_ids"]) == s.agents.count - 1
    executed = [e for e in liar.events if e["kind"] == "command_executed"]
    ids = [e["command_id"] for e in executed]
    assert len(ids) == len(set(ids))  # each command executed once
    _, twin = _run("none", tmp_path / "twin")
    h, h_twin = liar.summary["mission"]["h_final_ground"], twin.summary["mission"]["h_final_ground"]
    assert abs(h - h_twin) / h_twin < 0.03


@pytest.mark.slow
def test_a_consistent_liar_keeps_its_measured_weight(tmp_path: Path) -> None:
    """The same case with a x3.6 consistent liar (its rows inflated too): its claimed ranges
    say 3.6 from the first two windows, and the windows after them say no more: its weight stays
    at ~1/3.6 (never raised towards its lies)."""
    s, liar = _run("spurious_report:consistent", tmp_path)
    (fault,) = s.faults
    weights = [
        e["weight"]
        for e in liar.events
        if e["kind"] == "recovery_action"
        and e["agent"] == fault.agent
        and e["action"] in ("apply", "reweigh")
    ]
    assert abs(weights[-1] * fault.magnitude - 1.0) < 0.15
