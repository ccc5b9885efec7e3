"""Issue 36's fault classes and healthy noise: modes (thruster bias, stuck attitude, count liar),
incipient ramps, colluding liars, Gauss-Markov navigation error (``sim/faults.py``).

Each test checks the truth effect against what the mode claims, and that a scenario without the
new keys resolves to the dict it had before they existed (the digests' guard).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm_fdir.app.harness import InProcessRun
from swarm_fdir.scenario import (
    FaultSpec,
    ScenarioError,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from swarm_fdir.scenario.faults import FAULT_BY_NAME
from swarm_fdir.sim.faults import ORBIT_IMPULSE_PERIOD_S, FaultPlan, NavMarkov
from swarm_fdir.wire import keys
from tests.e2e_util import SHORT
from tests.test_scenario import parse, with_fault


def _plan(*specs: FaultSpec, dt_s: float = 1.0) -> FaultPlan:
    return FaultPlan(specs, np.random.SeedSequence(5), dt_s)


def _spec(type_: str, magnitude: float, **kw: object) -> FaultSpec:
    return FaultSpec(
        agent=0,
        type=type_,  # type: ignore[arg-type]
        start_s=100.0,
        duration_s=math.inf,
        magnitude=magnitude,
        **kw,  # type: ignore[arg-type]
    )


# ------------------------------------------------------------------------------ parser
def test_modes_default_to_their_own_nominal_magnitude() -> None:
    data = with_fault(type="orbit_actuator", mode="bias")
    del data["faults"][0]["magnitude"]
    (f,) = parse(data).faults
    assert (
        f.mode == "bias" and f.magnitude == FAULT_BY_NAME["orbit_actuator"].mode("bias").nominal_si
    )
    data = with_fault(type="pointing_actuator", mode="stuck")
    del data["faults"][0]["magnitude"]
    assert parse(data).faults[0].magnitude == 0.0


def test_a_mode_of_another_type_is_refused_naming_the_allowed_ones() -> None:
    with pytest.raises(ScenarioError, match=r'^faults\[0\]\.mode = .*"scaled" \| "bias"'):
        parse(with_fault(type="orbit_actuator", mode="stuck"))


def test_ramp_is_refused_where_there_is_no_magnitude() -> None:
    with pytest.raises(ScenarioError, match=r"^faults\[0\]\.ramp_s = "):
        parse(with_fault(type="pointing_actuator", mode="stuck", ramp_s=60.0))
    with pytest.raises(ScenarioError, match=r"^faults\[0\]\.ramp_s = "):
        parse(with_fault(type="transmitter_loss", magnitude=0.0, ramp_s=60.0))
    assert parse(with_fault(ramp_s=600.0)).faults[0].ramp_s == 600.0


def _liars(**second: object) -> dict:
    data = with_fault(type="spurious_report", mode="consistent", magnitude=2.0, colluding_with=1)
    partner = {**data["faults"][0], "agent": 1, "colluding_with": 3, **second}
    data["faults"].append(partner)
    return data


def test_colluding_liars_must_name_each_other_and_tell_the_same_lie() -> None:
    pair = parse(_liars()).faults
    assert [(f.agent, f.colluding_with) for f in pair] == [(3, 1), (1, 3)]
    with pytest.raises(ScenarioError, match=r"^faults\[0\]\.colluding_with = 1: agent 1 needs"):
        parse(_liars(colluding_with=2))
    with pytest.raises(ScenarioError, match=r"same mode and magnitude"):
        parse(_liars(magnitude=3.0))
    with pytest.raises(ScenarioError, match=r"^faults\[0\]\.colluding_with = .*spurious_report"):
        parse(with_fault(colluding_with=1))


def test_new_keys_off_are_not_written_and_round_trip_when_on() -> None:
    plain = scenario_to_dict(parse(with_fault()))
    assert "nav_gm_sigma_m" not in plain["sensor"] and "ramp_s" not in plain["faults"][0]
    data = with_fault(ramp_s=300.0)
    data["sensor"]["nav_gm_sigma_m"] = 2.0
    s = parse(data)
    d = scenario_to_dict(s)
    assert d["sensor"]["nav_gm_sigma_m"] == 2.0 and d["faults"][0]["ramp_s"] == 300.0
    assert scenario_from_dict(d) == s
    assert scenario_from_dict(plain) == parse(with_fault())


# ------------------------------------------------------------------------------ truth
def test_thruster_bias_is_the_same_impulse_every_period() -> None:
    plan = _plan(_spec("orbit_actuator", 0.01, mode="bias"))
    kicks = [plan.delta_v_lvlh_mps(0, 100.0 + k * ORBIT_IMPULSE_PERIOD_S) for k in range(4)]
    assert all(k is not None for k in kicks)
    for k in kicks:
        np.testing.assert_array_equal(k, kicks[0])
    assert np.linalg.norm(kicks[0]) == pytest.approx(0.01)
    assert plan.delta_v_lvlh_mps(0, 130.0) is None


def test_stuck_attitude_keeps_the_first_faulty_tick_boresight() -> None:
    plan = _plan(_spec("pointing_actuator", 0.0, mode="stuck"))
    before = np.array([0.0, 1.0, 0.0])
    np.testing.assert_array_equal(plan.pointing_error(0, 99.0, before), before)
    first = np.array([1.0, 0.0, 0.0])
    assert np.array_equal(plan.pointing_error(0, 100.0, first), first)
    later = plan.pointing_error(0, 500.0, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_array_equal(later, first)


def test_count_liar_books_each_image_magnitude_times_and_nothing_else() -> None:
    plan = _plan(_spec("spurious_report", 3.0, mode="counts"))
    e = plan.sensor_effects(0, 200.0)
    assert e.count_gain == 3.0 and e.booked_gain == 1.0 and e.report_gain == 1.0
    assert plan.sensor_effects(0, 50.0).count_gain == 1.0


@pytest.mark.parametrize(
    ("type_", "magnitude", "probe", "healthy"),
    [
        ("inspection_sensor", 4.0, lambda p, t: p.variance_multiplier(0, t), 1.0),
        ("nav_sensor", 10.0, lambda p, t: float(np.linalg.norm(p.nav_bias_m(0, t))), 0.0),
        ("spurious_report", 3.0, lambda p, t: p.report_gain(0, t), 1.0),
    ],
)
def test_a_ramp_grows_linearly_from_healthy_to_the_magnitude(type_, magnitude, probe, healthy):
    plan = _plan(_spec(type_, magnitude, ramp_s=400.0))
    assert probe(plan, 100.0) == pytest.approx(healthy)
    assert probe(plan, 200.0) == pytest.approx(healthy + 0.25 * (magnitude - healthy))
    assert probe(plan, 500.0) == pytest.approx(magnitude)
    assert probe(plan, 5000.0) == pytest.approx(magnitude)


def test_a_ramped_orbit_noise_grows_with_time() -> None:
    plan = _plan(_spec("orbit_actuator", 0.05, ramp_s=6000.0))
    early = [plan.delta_v_lvlh_mps(0, 100.0 + 60.0 * k) for k in range(1, 11)]
    late = [plan.delta_v_lvlh_mps(0, 6100.0 + 60.0 * k) for k in range(10)]
    assert np.std(np.concatenate(early)) < 0.5 * np.std(np.concatenate(late))


def test_gauss_markov_error_has_its_sigma_and_correlation() -> None:
    gm = NavMarkov(np.random.SeedSequence(3), 1, sigma_m=2.0, tau_s=50.0, dt_s=1.0)
    x = np.array([gm.step(0) for _ in range(40_000)])[:, 0]
    assert np.std(x) == pytest.approx(2.0, rel=0.1)
    lag = 50
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=0.08)


def test_count_liar_and_gauss_markov_noise_end_to_end() -> None:
    """In-process, 120 s of the short scenario: agent 1 books each image 3 times from 30 s, and
    every agent's navigation carries a 5 m Gauss-Markov error; agent 1's count per image seen is
    inflated about 3x, agent 0's is not."""
    scenario = load_scenario(
        SHORT,
        overrides={
            "target.n_pois": 200,
            "time.duration_s": 120.0,
            "sensor.nav_gm_sigma_m": 5.0,
            "sensor.nav_gm_tau_s": 300.0,
        },
    )
    liar = FaultSpec(
        agent=1,
        type="spurious_report",
        start_s=30.0,
        duration_s=math.inf,
        magnitude=3.0,
        mode="counts",
    )
    scenario = dataclasses.replace(scenario, faults=(liar,))
    seen: dict[int, int] = {0: 0, 1: 0}
    seen_after: dict[int, int] = {0: 0, 1: 0}
    nav_err: list[float] = []
    run = InProcessRun(scenario)
    sim = run.sim
    frames = sim._sensor_frames

    def counting(k, t_s, t_ns, live, pos, vel, actual, vis):
        out = frames(k, t_s, t_ns, live, pos, vel, actual, vis)
        for agent in (0, 1):
            if agent in out:
                seen[agent] += int(out[agent].poi_idx.size)
                seen_after[agent] += int(out[agent].poi_idx.size) if t_s >= 30.0 else 0
        nav_err.append(float(np.linalg.norm(np.subtract(out[0].nav_pos_lvlh_m, pos[0]))))
        return out

    sim._sensor_frames = counting  # type: ignore[method-assign]
    cores = dict(run.nodes)
    start = {a: cores[keys.agent_node(a)] for a in (0, 1)}
    run.advance()
    assert sim.nav_markov is not None and np.mean(nav_err) > 2.0  # white noise alone: ~0.3 m
    liar_core, honest = start[1], start[0]
    assert seen_after[1] > 1000 and seen_after[0] > 1000
    assert honest.n_obs == pytest.approx(seen[0], rel=0.02)  # the last frame may be unread
    assert liar_core.n_obs == pytest.approx(seen[1] + 2 * seen_after[1], rel=0.02)
