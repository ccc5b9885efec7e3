"""The ground's completion time (``mission.time_to_complete_ground_s``,
``ground.core.GroundCompletion``): when the information that reached the ground's map meets the
completion level, the mission's product, beside the truth's ``time_to_complete_s``."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.app.outputs import build_summary
from swarm_fdir.ground.core import GroundCompletion
from swarm_fdir.scenario import FaultSpec, load_scenario
from swarm_fdir.scenario.views import completion_h, prior_cost
from swarm_fdir.wire.worldcache import world_for

ROOT = Path(__file__).resolve().parents[1]
STRETCHED = ROOT / "scenarios" / "stretched_three.toml"


def test_the_ground_completes_at_the_first_tick_below_the_level_and_a_rise_resets_it():
    c = GroundCompletion(level_h=1.0)
    for t, h in ((0.0, 5.0), (1.0, 1.5), (2.0, 1.0), (3.0, 0.9)):
        c.update(t, h)
    assert c.time_s == 2.0  # at the level counts
    c.update(4.0, 1.2)  # a quarantine retracted rows: not complete any more
    assert c.time_s is None
    c.update(5.0, 0.8)
    c.update(6.0, 0.7)
    assert c.time_s == 5.0


def test_the_completion_level_is_the_fraction_of_the_prior_cost():
    s = load_scenario(STRETCHED)
    w = world_for(s)
    assert prior_cost(s, w) == pytest.approx(s.target.n_pois * s.target.prior_variance)
    assert completion_h(s, w) == pytest.approx(s.planning.completion_fraction * prior_cost(s, w))


def _mission(scenario, out: Path) -> dict:
    run_in_process(scenario, out)
    return build_summary(out, scenario, "t", wall_time_s=0.0, mode="in_process")["mission"]


def test_a_silent_transmitter_delays_the_grounds_completion_but_not_the_truths(tmp_path):
    """Three observers on assigned PROs (each covers what the others do not), a level the
    fault-free swarm reaches in the run: the agent that cannot transmit still observes (the
    truth completes as before, within the other agents' pointing changes), but what it saw
    never reaches the ground, which completes later or not at all."""
    s = load_scenario(
        STRETCHED,
        overrides={"planning.pros": "assigned", "planning.completion_fraction": 3e-4},
    )
    s = dataclasses.replace(s, time=dataclasses.replace(s.time, duration_s=900.0))
    free = _mission(s, tmp_path / "free")
    lost = FaultSpec(
        agent=1, type="transmitter_loss", start_s=60.0, duration_s=math.inf, magnitude=1.0
    )
    silent = _mission(dataclasses.replace(s, faults=(lost,)), tmp_path / "silent")
    assert free["time_to_complete_s"] is not None
    assert free["time_to_complete_ground_s"] is not None
    # fault-free, the ground lags the truth by the shares not yet sent, never by more than
    # a few consensus intervals here
    lag = free["time_to_complete_ground_s"] - free["time_to_complete_s"]
    assert abs(lag) <= 3 * s.fdir.consensus_interval_s
    assert silent["time_to_complete_s"] is not None
    assert silent["time_to_complete_s"] <= 1.1 * free["time_to_complete_s"]
    t_ground = silent["time_to_complete_ground_s"]
    assert t_ground is None or t_ground > free["time_to_complete_ground_s"] + 60.0


def test_a_replan_around_a_silent_agent_is_judged_on_what_reaches_the_ground(tmp_path):
    """A silent agent's camera works but its images never reach the ground: the re-plan round
    around it is judged without its camera (``GroundCore._execute``), so it is sent where,
    counted, the agent made the plan in force look as good (seed 8 of this geometry: declined,
    the ground's final H 17.1 against 0.06 with the re-plan), and the ground ends knowing far
    more than with recovery off."""
    from swarm_fdir.app.outputs import merge_events
    from swarm_fdir.scenario import RecoveryConfig

    s = load_scenario(
        STRETCHED,
        seed=8,
        overrides={
            "planning.pros": "assigned",
            "planning.completion_fraction": 3e-4,
            "planning.transfer_orbits": 0.03,  # bench/bench_replan.py's re-plan insertions
            "planning.fuel_weight": 3e-4,
        },
    )
    lost = FaultSpec(
        agent=1, type="transmitter_loss", start_s=60.0, duration_s=math.inf, magnitude=1.0
    )
    s = dataclasses.replace(s, faults=(lost,))
    off = _mission(s, tmp_path / "off")
    on = dataclasses.replace(s, recovery=RecoveryConfig(enabled=True, replan=True))
    replanned = _mission(on, tmp_path / "on")
    events = merge_events(tmp_path / "on", s.agents.count)
    rounds = [e for e in events if e["kind"] == "replan" and e["reason"] == "exclude"]
    assert [e["agents"] for e in rounds] == [[0, 2]]  # sent, the silent agent left out
    assert not [e for e in events if e["kind"] == "replan_declined"]
    assert replanned["safe_set_violations"] == 0
    assert replanned["h_final_ground"] < 0.5 * off["h_final_ground"]
