"""``fdir check SCENARIO``: what a run will meet, from the pure model, before it runs.

Nothing is simulated: each agent's nominal passive relative orbit (the drift-free HCW solution,
``inspection.orbits.pro_state_lvlh``; docs/design.md, "Dynamics") is sampled over the horizon,
which gives its range to the target and to the ground antenna, the fraction of the time each link
is within the comm radius (the comm model drops every message of a link beyond it: docs/design.md,
"Comms"), the closest approach of every pair, and the POIs no camera position can see
(``inspection.poi_check``, as the run's world builds it). The run's size is counted from the
scenario's intervals, its wall time from a stated per-tick cost.

The truth the sim integrates (J2, two-body) departs from the HCW orbit slowly, and faults move an
agent off it: the numbers are the plan, not the run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.inspection.orbits import pro_state_lvlh
from swarm_fdir.inspection.world import build_world
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.views import world_spec

SAMPLES_MAX = 20_000
"""Times sampled over the horizon (every tick up to this many, else evenly spread)."""
LINK_UP_WARN = 0.6
"""Warn when an agent's link to the ground is up less than this fraction of the time."""
SEPARATION_WARN_M = 10.0
"""Warn when two agents come closer than this."""
TICK_COST_S = 1.0e-3
TICK_COST_PER_AGENT_S = 0.5e-3
TICK_COST_PER_AGENT_POI_S = 0.2e-6
"""Wall time per tick of ``fdir run`` (processes) on this project's 2-core VM (:func:`expected_wall_s`):
``TICK_COST_S + agents * (TICK_COST_PER_AGENT_S + TICK_COST_PER_AGENT_POI_S * POIs)``. The POI
term is the slope of the (N, M) arrays (the sim's visibility, the ground's shadow): 0.19 us per
agent and POI per tick between 1,000 and 16,000 POIs at 5 agents (docs/performance.md,
"Scaling"); the rest is set so that the default run (5 agents, 1,000 POIs: 0.7 ms per agent)
takes the 45-57 s for 11,353 ticks it took (README "First steps"). A busier machine or a
recording viewer cost more."""


def expected_wall_s(ticks: int, agents: int, pois: int) -> float:
    """Expected wall time [s] of a run of ``ticks`` ticks (the stated per-tick cost above)."""
    per_agent_s = TICK_COST_PER_AGENT_S + TICK_COST_PER_AGENT_POI_S * pois
    return ticks * (TICK_COST_S + agents * per_agent_s)


@dataclass(frozen=True)
class AgentPlan:
    """One agent over the horizon (nominal PRO)."""

    agent: int
    range_min_m: float
    range_max_m: float
    ground_min_m: float
    ground_max_m: float
    ground_link_up: float
    """Fraction of the sampled times the agent is within the comm radius of the ground."""
    ground_outages: int
    """Periods the ground link is down (a period running over the end counts once)."""
    in_sensor_range: float
    """Fraction of the time the target is within the sensor's range."""


@dataclass(frozen=True)
class Preflight:
    """What :func:`preflight` found (every distance in metres)."""

    scenario: str
    agents: tuple[AgentPlan, ...]
    peer_link_up: dict[tuple[int, int], float]
    min_separation_m: dict[tuple[int, int], float]
    comm_radius_m: float
    pois: int
    unseeable_pois: int
    unseeable_policy: str
    ticks: int
    reports: int
    consensus_epochs: int
    messages: int
    wall_s: float
    warnings: tuple[str, ...] = field(default=())


def sample_times_s(duration_s: float, dt_s: float) -> np.ndarray:
    """The times sampled over ``[0, duration_s]``: every tick, at most ``SAMPLES_MAX``."""
    count = min(int(duration_s / dt_s) + 1, SAMPLES_MAX)
    return np.linspace(0.0, duration_s, max(count, 2))


def _outages(up: np.ndarray) -> int:
    """Number of runs of False in ``up``."""
    down = ~up
    return int(np.count_nonzero(down[1:] & ~down[:-1]) + bool(down[0]))


def run_size(scenario: Scenario) -> tuple[int, int, int, int]:
    """``(ticks, reports, consensus epochs, messages)`` of a run.

    Each agent sends the ground a report every ``fdir.report_interval_s`` (the first at the
    first interval), which the ground acknowledges, and at each consensus epoch
    (``fdir.consensus_interval_s``) one information share to every other agent and to the ground
    (docs/protocol.md). That is the lossless count: retries of lost reports
    (``fdir.report_retries``) come on top and acknowledgements of lost reports drop out (the
    default run: 2,815 counted, 2,865 sent).
    """
    n = scenario.agents.count
    ticks = scenario.time.n_ticks
    reports = (ticks - 1) // scenario.fdir.report_interval_ticks  # none at tick 0, the last
    epochs = (ticks - 1) // scenario.fdir.consensus_interval_ticks  # tick is n_ticks - 1
    messages = n * (2 * reports + epochs) + n * (n - 1) * epochs
    return ticks, reports, epochs, messages


def preflight(scenario: Scenario) -> Preflight:
    """Every number ``fdir check`` prints, from the pure model (no simulation)."""
    world = build_world(world_spec(scenario))  # the public model, faults not in it
    t_s = sample_times_s(scenario.time.duration_s, scenario.time.dt_s)
    pos = np.stack([pro_state_lvlh(p, world.n_rad_s, t_s)[:, :3] for p in world.pros])
    ground = np.asarray(world.ground_pos_lvlh_m, dtype=float)
    radius = scenario.comms.radius_m
    sensor_range = scenario.sensor.max_range_m
    agents = []
    for i, track in enumerate(pos):
        rng = np.linalg.norm(track, axis=1)  # the target is the LVLH origin
        gnd = np.linalg.norm(track - ground, axis=1)
        up = gnd <= radius
        agents.append(
            AgentPlan(
                agent=i,
                range_min_m=float(rng.min()),
                range_max_m=float(rng.max()),
                ground_min_m=float(gnd.min()),
                ground_max_m=float(gnd.max()),
                ground_link_up=float(up.mean()),
                ground_outages=_outages(up),
                in_sensor_range=float((rng <= sensor_range).mean()),
            )
        )
    peer_up, separation = {}, {}
    for a in range(len(pos)):
        for b in range(a + 1, len(pos)):
            d = np.linalg.norm(pos[a] - pos[b], axis=1)
            peer_up[(a, b)] = float((d <= radius).mean())
            separation[(a, b)] = float(d.min())
    check = world.poi_check
    ticks, reports, epochs, messages = run_size(scenario)
    n = scenario.agents.count
    wall_s = expected_wall_s(ticks, n, scenario.target.n_pois)
    plan = Preflight(
        scenario=scenario.name,
        agents=tuple(agents),
        peer_link_up=peer_up,
        min_separation_m=separation,
        comm_radius_m=radius,
        pois=scenario.target.n_pois,
        unseeable_pois=check.unseeable if check is not None else 0,
        unseeable_policy=scenario.target.unseeable_pois,
        ticks=ticks,
        reports=reports,
        consensus_epochs=epochs,
        messages=messages,
        wall_s=wall_s,
    )
    return Preflight(**{**plan.__dict__, "warnings": tuple(warnings_of(plan))})


def warnings_of(plan: Preflight) -> list[str]:
    """The warnings of a plan: weak ground links, near misses, targets out of sensor range,
    unseeable POIs."""
    out = []
    for a in plan.agents:
        if a.ground_link_up < LINK_UP_WARN:
            out.append(
                f"agent {a.agent}: its link to the ground is up {100 * a.ground_link_up:.0f} % of "
                f"the time (< {100 * LINK_UP_WARN:.0f} %; {a.ground_outages} outages, up to "
                f"{a.ground_max_m:.0f} m from it, comm radius {plan.comm_radius_m:.0f} m): most "
                "of its reports will be lost or late"
            )
        if a.in_sensor_range == 0.0:
            out.append(
                f"agent {a.agent}: never within sensor range of the target (closest "
                f"{a.range_min_m:.0f} m): it adds nothing to the inspection"
            )
    for (i, j), d in plan.min_separation_m.items():
        if d < SEPARATION_WARN_M:
            out.append(f"agents {i} and {j} come within {d:.1f} m (< {SEPARATION_WARN_M:.0f} m)")
    if plan.unseeable_pois:
        fate = "left out of H" if plan.unseeable_policy == "exclude" else "kept in H"
        out.append(
            f"{plan.unseeable_pois} of {plan.pois} POIs can never be seen ({fate}; "
            "target.unseeable_pois)"
        )
    return out


def format_preflight(plan: Preflight) -> list[str]:
    """The lines ``fdir check`` prints: per agent, the pairs, the run's size, the warnings."""
    lines = [
        f"scenario {plan.scenario}: {len(plan.agents)} agents, comm radius "
        f"{plan.comm_radius_m:.0f} m (nominal PROs over the horizon, no simulation)",
        "agent  range to target [m]  to ground [m]   ground link up  outages  target in sensor range",
    ]
    for a in plan.agents:
        lines.append(
            f"{a.agent:>5}  {a.range_min_m:7.0f} - {a.range_max_m:<7.0f}  "
            f"{a.ground_min_m:5.0f} - {a.ground_max_m:<5.0f}  {100 * a.ground_link_up:11.0f} %  "
            f"{a.ground_outages:>7}  {100 * a.in_sensor_range:18.0f} %"
        )
    lines.append("pair   link up  min separation [m]")
    for (i, j), up in plan.peer_link_up.items():
        lines.append(f"{i}-{j}  {100 * up:7.0f} %  {plan.min_separation_m[(i, j)]:18.1f}")
    lines.append(
        f"POIs: {plan.pois}, {plan.unseeable_pois} never seeable"
        + (f" ({plan.unseeable_policy})" if plan.unseeable_pois else "")
    )
    wall = f"{plan.wall_s:.0f} s" + (
        f" ({plan.wall_s / 60.0:.0f} min)" if plan.wall_s >= 120 else ""
    )
    lines.append(
        f"size: {plan.ticks} ticks, {plan.reports} reports per agent, {plan.consensus_epochs} "
        f"consensus epochs, about {plan.messages} messages; expected wall time "
        f"{wall} at {1e3 * TICK_COST_S:.1f} ms + "
        f"({1e3 * TICK_COST_PER_AGENT_S:.1f} ms + {1e6 * TICK_COST_PER_AGENT_POI_S:.1f} us "
        "per POI) per agent per tick"
    )
    lines += [f"warning: {w}" for w in plan.warnings]
    if not plan.warnings:
        lines.append("no warnings")
    return lines
