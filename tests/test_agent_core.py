"""The agent's pointing statistic: the actuator's tracking error under the slew-rate limit."""

from __future__ import annotations

import math

import numpy as np

from swarm_fdir.agents.node import build_core as make_agent
from swarm_fdir.inspection.pointing import slew_towards
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire.worldcache import world_for
from tests.e2e_util import SHORT


def _agent():
    scenario = load_scenario(SHORT)
    return make_agent(scenario, 0, world_for(scenario.public()))


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    return (
        v * math.cos(angle)
        + np.cross(axis, v) * math.sin(angle)
        + axis * np.dot(axis, v) * (1 - math.cos(angle))
    )


def test_a_healthy_slew_to_a_far_target_reads_zero_and_a_tilt_reads_its_angle() -> None:
    agent = _agent()
    prev = np.array([1.0, 0.0, 0.0])
    command = _rotate(prev, np.array([0.0, 0.0, 1.0]), math.radians(60.0))  # 60 deg away
    agent.last_boresight, agent.last_command = prev, command
    healthy = slew_towards(prev, command, agent.max_slew_rad)[0]
    raw = math.degrees(math.acos(np.clip(np.dot(healthy, command), -1, 1)))
    assert raw > 50.0  # the old statistic (angle to the command) read this as a fault
    assert agent.tracking_error_rad(healthy) < 1e-6  # arccos near 1 resolves ~1e-8 rad
    tilted = _rotate(healthy, np.cross(healthy, [0.0, 0.0, 1.0]), math.radians(15.0))
    assert math.isclose(math.degrees(agent.tracking_error_rad(tilted)), 15.0, rel_tol=1e-6)
    # within the slew limit the healthy attitude is the command itself
    near = _rotate(prev, np.array([0.0, 0.0, 1.0]), 0.5 * agent.max_slew_rad)
    agent.last_command = near
    assert agent.tracking_error_rad(near) < 1e-6  # arccos near 1 resolves ~1e-8 rad


def test_a_report_names_the_neighbour_shares_fused_since_the_own_share() -> None:
    """Isolation: the ground's shadow of an agent can fuse what the agent fused, because its
    report names each neighbour share (sender, epoch tick) once, until its own next share."""
    from swarm_fdir.wire.schema import InfoShare, Packet, RxBundle, decode, encode

    agent = _agent()
    m = agent.map.gains.shape[1]
    tick = 2 * agent.consensus_every
    share = InfoShare(
        src="agent-1",
        seq=1,
        t_ns=tick * agent.dt_ns,
        agent=1,
        sources=(0, 1),
        gains=np.vstack([np.zeros(m), np.full(m, 0.5)]),
    )
    bundle = RxBundle(
        src="comms", tick=0, dst="agent-0", packets=(Packet(src="agent-1", dst="*", payload=share),)
    )
    agent._apply_radio(bundle)
    agent._apply_radio(bundle)  # a re-sent copy is named once
    assert agent.fused_since_share == [(1, tick)]
    assert np.all(agent.map.gains[1] == 0.5)
    sensor = decode(encode(_sensor_frame(agent)))
    report = agent._file_report(sensor, 0, tick * agent.dt_ns)
    assert report.fused_shares == (1, tick)
    assert decode(encode(report)).fused_shares == (1, tick)


def _sensor_frame(agent):
    from swarm_fdir.wire.schema import SensorFrame

    return SensorFrame(
        src="sim",
        tick=1,
        agent=agent.agent_id,
        dt_s=1.0,
        nav_pos_lvlh_m=(50.0, 0.0, 0.0),
        nav_vel_lvlh_mps=(0.0, 0.0, 0.0),
        boresight_lvlh=(-1.0, 0.0, 0.0),
        poi_idx=np.zeros(0, dtype=np.int64),
        sigma=np.zeros(0),
        range_m=np.zeros(0),
    )
