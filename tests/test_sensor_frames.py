"""The sim's sensor frames, all agents at once (``SimCore._sensor_frames``), against the
one-agent-at-a-time computation they replace, with every kind of frame-level fault acting.

The shipped scenarios' digests (``tests/test_digests.py``) pin the healthy and actuator-fault
cases; this pins the faults that change a frame (camera variance, navigation bias, booked and
reported gains, the transmitter) and a dead agent's frame left out, bit for bit.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.scenario import NOMINAL_MAGNITUDE, FaultSpec, load_scenario
from swarm_fdir.sim.faults import HEALTHY, FaultPlan
from swarm_fdir.wire import keys
from swarm_fdir.wire.schema import SensorFrame, vec3
from tests.e2e_util import SHORT

FAULTS = (
    ("inspection_sensor", 1, "scaled"),
    ("nav_sensor", 2, "scaled"),
    ("spurious_report", 3, "consistent"),
    ("spurious_report", 4, "scaled"),
    ("transmitter_loss", 0, "scaled"),
)


def _faults(start_s: float, duration_s: float = math.inf) -> tuple[FaultSpec, ...]:
    return tuple(
        FaultSpec(
            agent=agent,
            type=kind,  # type: ignore[arg-type]
            start_s=start_s,
            duration_s=duration_s,
            magnitude=NOMINAL_MAGNITUDE[kind],  # type: ignore[index]
            mode=mode,  # type: ignore[arg-type]
        )
        for kind, agent, mode in FAULTS
    )


def test_sensor_effects_are_the_single_queries_and_healthy_for_unnamed_agents() -> None:
    plan = FaultPlan(_faults(10.0, 20.0), np.random.SeedSequence(3), 1.0)
    for agent in range(5):
        for t_s in (0.0, 9.0, 10.0, 25.0, 30.0, 31.0):
            e = plan.sensor_effects(agent, t_s)
            assert e.variance_mult == plan.variance_multiplier(agent, t_s)
            assert e.nav_bias_m == tuple(plan.nav_bias_m(agent, t_s).tolist())
            assert e.report_gain == plan.report_gain(agent, t_s)
            assert e.booked_gain == plan.booked_gain(agent, t_s)
            assert e.tx_enabled == plan.tx_enabled(agent, t_s)
    assert plan.sensor_effects(1, 15.0).variance_mult == NOMINAL_MAGNITUDE["inspection_sensor"]
    assert plan.sensor_effects(0, 15.0).tx_enabled is False
    assert plan.sensor_effects(0, 30.0).tx_enabled is True  # the end is exclusive
    assert FaultPlan((), np.random.SeedSequence(3), 1.0).sensor_effects(2, 5.0) is HEALTHY


def _one_at_a_time(sim, k, t_s, t_ns, live, pos, vel, actual, vis) -> dict[int, SensorFrame]:
    """The frames as the sim computed them before they were batched: one agent per call."""
    frames = {}
    for row, agent in enumerate(live):
        idx = np.flatnonzero(vis.visible[row])
        rng_m = np.take(vis.range_m[row], idx)
        mult = sim.faults.variance_multiplier(agent, t_s)
        sigma = sim.variance_coeff * mult * rng_m**2
        sim.information[idx] += sim.dt_s / sigma
        n = sim.nav_rngs[agent].normal(scale=sim.nav_noise_m, size=6).tolist()
        p, v = pos[agent].tolist(), vel[agent].tolist()
        b = sim.faults.nav_bias_m(agent, t_s).tolist()
        frames[agent] = SensorFrame(
            src=keys.SIM,
            seq=k,
            t_ns=t_ns,
            tick=k,
            agent=agent,
            dt_s=sim.dt_s,
            nav_pos_lvlh_m=tuple((p[i] + n[i]) + b[i] for i in range(3)),
            nav_vel_lvlh_mps=tuple(v[i] + n[3 + i] * sim.world.n_rad_s for i in range(3)),
            boresight_lvlh=vec3(sim.knowledge.measured_boresight(agent, actual[agent])),
            poi_idx=idx.astype(np.int64),
            sigma=sigma * sim.knowledge.sigma_factor(agent),
            range_m=rng_m,
            report_gain=sim.faults.report_gain(agent, t_s),
            booked_gain=sim.faults.booked_gain(agent, t_s),
            tx_enabled=sim.faults.tx_enabled(agent, t_s),
        )
    return frames


def _assert_same_frame(got: SensorFrame, want: SensorFrame) -> None:
    for f in dataclasses.fields(SensorFrame):
        a, b = getattr(got, f.name), getattr(want, f.name)
        if isinstance(b, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape, f.name
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b and type(a) is type(b), f.name


def test_batched_frames_equal_one_agent_at_a_time_with_faults_and_a_dead_agent(tmp_path) -> None:
    scenario = load_scenario(SHORT, overrides={"target.n_pois": 300, "time.duration_s": 120.0})
    scenario = dataclasses.replace(scenario, faults=_faults(30.0, 60.0))
    checked = {"ticks": 0, "seen": 0, "faulty": 0, "without_4": 0}

    def instrument(cores) -> None:
        sim = cores[keys.SIM]
        batched = sim._sensor_frames

        ready = sim.ready

        def dropping() -> bool:  # agent 4's process dies at 60 s: it leaves the frames
            if sim.tick >= 60 and 4 in sim.live:
                sim.node_lost(keys.agent_node(4), "killed by the test")
            return ready()

        def compared(k, t_s, t_ns, live, pos, vel, actual, vis):
            checked["without_4"] += 4 not in live
            ref = copy.copy(sim)
            ref.information = sim.information.copy()
            ref.nav_rngs = copy.deepcopy(sim.nav_rngs)
            ref.knowledge = copy.deepcopy(sim.knowledge)
            want = _one_at_a_time(ref, k, t_s, t_ns, live, pos, vel, actual, vis)
            got = batched(k, t_s, t_ns, live, pos, vel, actual, vis)
            assert list(got) == list(want) == live
            for agent in live:
                _assert_same_frame(got[agent], want[agent])
                checked["seen"] += got[agent].poi_idx.size
                checked["faulty"] += sim.faults.sensor_effects(agent, t_s) is not HEALTHY
            np.testing.assert_array_equal(sim.information, ref.information)
            checked["ticks"] += 1
            return got

        sim._sensor_frames = compared
        sim.ready = dropping

    run_in_process(scenario, tmp_path, prepare=instrument)
    assert checked["ticks"] == 120
    assert checked["without_4"] >= 55  # the frames of a live subset were compared too
    assert checked["seen"] > 1000  # the cameras saw POIs: the sums were exercised
    assert checked["faulty"] >= 5 * 30 - 30  # the frame faults acted during [30, 90) s
