"""The generalization suite's generator: seeded, within the documented ranges, always a valid
scenario, usable as `fdir campaign` input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.scenario import FAULT_TYPES, NOMINAL_MAGNITUDE, STUDIED_FAULT_TYPES, parse_scenario
from swarm_fdir.studies import suite
from swarm_fdir.studies.campaign import CampaignError, load_campaign

ROOT = Path(__file__).resolve().parents[1]


def test_same_seed_same_case_and_fault_types_share_the_case() -> None:
    a, b = suite.case(5), suite.case(5)
    assert a.doc == b.doc and np.array_equal(a.vertices, b.vertices)
    none, nav = suite.case(5, "none"), suite.case(5, "nav_sensor")
    assert {k: v for k, v in nav.doc.items() if k != "faults"} == none.doc
    assert suite.case(6).doc != a.doc


@pytest.mark.parametrize("seed", range(0, 20))
def test_cases_are_valid_and_in_range(seed: int, tmp_path: Path) -> None:
    c = suite.case(seed)
    doc = dict(c.doc)
    doc["target"] = {**doc["target"], "mesh": str(suite.write_mesh(c, tmp_path))}
    s = parse_scenario(doc, base_dir=tmp_path)
    span = float(np.max(c.vertices.max(axis=0) - c.vertices.min(axis=0)))
    assert 1.0 - 1e-6 <= span <= 25.0 + 1e-6
    assert 2 <= s.agents.count <= 12 and 100 <= s.target.n_pois <= 3000
    assert s.time.dt_s in suite.DT_CHOICES_S and s.fdir.report_interval_s in (30, 60, 90, 120)
    assert 0 <= s.comms.drop_probability <= 0.5
    assert 400e3 <= s.orbit.altitude_m <= 800e3 and s.orbit.dynamics in suite.DYNAMICS
    for f in s.faults:
        assert f.type in FAULT_TYPES
        if f.type != "transmitter_loss":
            assert 0.5 <= f.magnitude / NOMINAL_MAGNITUDE[f.type] <= 1.5
        assert 0 < f.start_s < s.time.duration_s and f.duration_s == math.inf


def test_suite_campaign_file_and_bad_keys(tmp_path: Path) -> None:
    c = load_campaign(ROOT / "scenarios" / "campaigns" / "suite_report.toml")
    assert len(c.runs) == 70 and {r.point["fault.type"] for r in c.runs} == {
        "none",
        *STUDIED_FAULT_TYPES,
    }
    assert all(r.point["suite.case"] >= 1000 for r in c.runs)
    bad = tmp_path / "bad.toml"
    bad.write_text('[suite]\ncount = 2\nfaults = ["gremlin"]\n')
    with pytest.raises(CampaignError, match="suite.faults"):
        load_campaign(bad)
    bad.write_text("[suite]\ncount = 2\nspeed = 3\n")
    with pytest.raises(CampaignError, match="suite.speed"):
        load_campaign(bad)


def test_seeds_within_picks_the_first_cheap_enough_cases_and_says_when_none_are(tmp_path) -> None:
    costs = {seed: suite.case(seed, duration_orbits=1.0).cost for seed in range(40, 60)}
    limit = sorted(costs.values())[len(costs) // 2]  # about half of them
    want = [seed for seed in sorted(costs) if costs[seed] <= limit][:3]
    assert suite.seeds_within(40, 3, limit, duration_orbits=1.0) == want
    with pytest.raises(ValueError, match="max_cost"):
        suite.seeds_within(40, 1, 0.0, duration_orbits=1.0)
    doc = suite.scenario_doc(suite.case(want[0], duration_orbits=1.0), tmp_path)
    assert Path(doc["target"]["mesh"]).parent == tmp_path and Path(doc["target"]["mesh"]).exists()


def test_a_variant_can_ramp_and_stop() -> None:
    """``type[:mode][@ramp_s][~duration_s]``: an intermittent fault stops after its duration
    (the variant keeps the case's draws: agent, start, size), and the scenario is valid."""
    c = suite.case(11, "nav_sensor")
    (plain,) = c.doc["faults"]
    (f,) = suite.with_variant(suite.scenario_doc(c), "nav_sensor~1200")["faults"]
    assert f["duration_s"] == 1200.0 and "ramp_s" not in f
    assert (f["agent"], f["start_s"], f["magnitude"]) == (
        plain["agent"],
        plain["start_s"],
        plain["magnitude"],
    )
    both = suite.with_variant(suite.scenario_doc(c), "nav_sensor@300~900")
    (g,) = both["faults"]
    assert (g["ramp_s"], g["duration_s"]) == (300.0, 900.0)
    s = parse_scenario(both, base_dir=ROOT / "scenarios")
    assert s.faults[0].end_s == s.faults[0].start_s + 900.0
