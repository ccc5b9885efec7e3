"""Build every core from a scenario, and run them all in one process without Zenoh.

The in-process harness routes each core's ``(topic, message)`` outputs to the cores that subscribe
to the topic, through ``encode``/``decode`` exactly as the bus would, so a run gives the same
events and summary as the multi-process run with the same scenario and seed (tested). Cores are
stepped in a fixed order whenever they are ready, which is a valid schedule of the lockstep
protocol; the protocol makes the results independent of the schedule.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from agents.core import AgentCore
from comms import keys
from comms.core import CommsCore
from comms.runtime import PartWriter, flush_core
from comms.schema import decode, encode
from ground.core import GroundCore
from inspection.world import SEED_COMMS, World, build_world, component_seed


def make_sim(scenario, world: World | None = None):
    """The sim core (sees the full scenario, faults included)."""
    from sim.core import SimCore

    return SimCore(scenario, world or build_world(scenario))


def make_agent(scenario, agent_id: int, world: World | None = None) -> AgentCore:
    """Agent ``agent_id``'s core from the public scenario."""
    public = scenario.public()
    return AgentCore(public, world or build_world(public), agent_id)


def make_comms(scenario) -> CommsCore:
    """The comms proxy core (its own seed child)."""
    public = scenario.public()
    import numpy as np

    return CommsCore(public, component_seed(public.seed, SEED_COMMS), np.zeros(3))


def make_ground(scenario, world: World | None = None) -> GroundCore:
    """The ground core with the project's detector."""
    public = scenario.public()
    world = world or build_world(public)
    return GroundCore(public, world, detector=make_detector(public, world))


def make_detector(public_scenario, world: World):
    """The FDIR detector (``ground.fdir`` when present, else the recording placeholder)."""
    try:
        from ground.fdir import build_detector
    except ImportError:
        return None
    return build_detector(public_scenario, world)


@dataclass
class InProcessResult:
    """What an in-process run leaves behind besides its part files."""

    ticks: int
    aborted: str | None


def run_in_process(
    scenario,
    out_dir: Path,
    *,
    viz_factory: Callable[[str], object] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> InProcessResult:
    """Run every core in this process; writes ``out_dir/parts/*`` like the processes do."""
    world = build_world(scenario)
    public_world = world  # the POIs and plan are built from public fields only
    sim = make_sim(scenario, world)
    agents = [make_agent(scenario, i, public_world) for i in range(scenario.agents.count)]
    comms = make_comms(scenario)
    ground = make_ground(scenario, public_world)
    nodes = [
        (keys.SIM, sim),
        (keys.COMMS, comms),
        *[(a.node, a) for a in agents],
        (keys.GROUND, ground),
    ]
    subscribers: dict[tuple, list] = defaultdict(list)
    for _, core in nodes[1:]:
        for topic in core.subscriptions():
            subscribers[topic].append(core)
    for topic in sim.subscriptions():
        subscribers[topic].append(sim)
    writers = {name: PartWriter(out_dir, name) for name, _ in nodes}
    vizs = {name: (viz_factory(name) if viz_factory else None) for name, _ in nodes}
    progressed = True
    while progressed and not sim.finished:
        progressed = False
        for name, core in nodes:
            while core.ready() and not getattr(core, "stopped", False):
                for topic, msg in core.step():
                    data = encode(msg)
                    for sub in subscribers.get(topic, []):
                        sub.accept(decode(data))
                flush_core(core, writers[name], vizs[name])
                progressed = True
                if core is sim and progress is not None:
                    progress(sim.tick, sim.n_ticks)
    for name, core in nodes:
        flush_core(core, writers[name], vizs[name])
        writers[name].summary(core.summary())
        writers[name].close()
        if vizs[name] is not None:
            vizs[name].close()
    return InProcessResult(ticks=sim.tick, aborted=sim.aborted if sim.finished else "stalled")
