"""Build every core from a scenario, and run them all in one process without Zenoh.

The in-process harness routes each core's ``(topic, message)`` outputs to the cores that subscribe
to the topic, as the record a process decoding the bytes would hold (``schema.wire_record``: the
same values and types, arrays copied and frozen; :func:`deliver_record`) -- or, with
``codec=True``, through ``encode``/``decode`` exactly as the bus would (:func:`deliver`) -- so a
run gives the same events and summary as the multi-process run with the same scenario and seed
(tested, both ways). Skipping the codec is ~10 % of an in-process run (docs/performance.md).
Cores are
stepped in a fixed order whenever they are ready, which is a valid schedule of the lockstep
protocol; the protocol makes the results independent of the schedule.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_fdir.agents import node as agent_node
from swarm_fdir.comms import keys
from swarm_fdir.comms import node as comms_node
from swarm_fdir.comms.runtime import PartWriter, flush_core
from swarm_fdir.comms.schema import SchemaError, decode, encode, wire_record
from swarm_fdir.comms.shell import NodeCore, NodeOptions
from swarm_fdir.ground import node as ground_node
from swarm_fdir.inspection.world import World, build_world
from swarm_fdir.scenario import Scenario
from swarm_fdir.sim import node as sim_node


def recorder_factory(
    scenario: Scenario, opts: NodeOptions, world: World | None = None
) -> Callable[[str], object]:
    """``node -> recorder`` for an in-process run: each package's own ``build_recorder``."""
    world = world or build_world(scenario)

    def factory(node: str):
        if node == keys.SIM:
            return sim_node.build_recorder(scenario, opts, world)
        if node == keys.COMMS:
            return comms_node.build_recorder(scenario, opts)
        if node == keys.GROUND:
            return ground_node.build_recorder(scenario, opts)
        return agent_node.build_recorder(scenario, opts, keys.agent_id(node))

    return factory


def deliver(data: bytes, readers: list[tuple[str, NodeCore]]) -> None:
    """Hand one published message to every reader, as each receiving process would.

    Every reader gets the same bytes, so the message is decoded once and the one decoded record
    goes to all of them: records are frozen and their float arrays read-only views of ``data``
    (``comms.schema``), so no reader can change what another receives. A message that fails to
    decode is rejected by every reader, counted by reason as ``comms.runtime.accept_sample``
    counts it.
    """
    try:
        msg = decode(data)
    except SchemaError as exc:
        for _, core in readers:
            core.reject(exc.reason)
        return
    for _, core in readers:
        core.accept(msg)


def deliver_record(msg, readers: list[tuple[str, NodeCore]]) -> None:
    """Hand one published record to every reader without the bytes (``schema.wire_record``)."""
    record = wire_record(msg)
    for _, core in readers:
        core.accept(record)


@dataclass
class InProcessResult:
    """What an in-process run leaves behind besides its part files.

    ``cores``: every core by node name, in their final state (studies and tests read the
    ground's detector or an agent's map from here instead of patching ``build_core``).
    """

    ticks: int
    aborted: str | None
    cores: dict[str, NodeCore] = field(default_factory=dict)


def run_in_process(
    scenario,
    out_dir: Path,
    *,
    viz_factory: Callable[[str], object] | None = None,
    progress: Callable[[int, int], None] | None = None,
    prepare: Callable[[dict[str, NodeCore]], None] | None = None,
    codec: bool = False,
) -> InProcessResult:
    """Run every core in this process; writes ``out_dir/parts/*`` like the processes do.

    ``prepare`` is called with the cores by node name once they are built, before the first
    tick (a study switching on an instrument of a core, e.g. the ground shadow's gradients).
    ``codec``: route every message through its bytes (``encode``/``decode``), as the bus does.
    """
    world = build_world(scenario)
    public_world = world  # the POIs and plan are built from public fields only
    sim = sim_node.build_core(scenario, world)
    agents = [
        agent_node.build_core(scenario, i, public_world) for i in range(scenario.agents.count)
    ]
    comms = comms_node.build_core(scenario, public_world)
    ground = ground_node.build_core(scenario, public_world)
    nodes: list[tuple[str, NodeCore]] = [
        (keys.SIM, sim),
        (keys.COMMS, comms),
        *[(a.node, a) for a in agents],
        (keys.GROUND, ground),
    ]
    if prepare is not None:
        prepare(dict(nodes))
    subscribers: dict[tuple, list[tuple[str, NodeCore]]] = defaultdict(list)
    for name, core in (*nodes[1:], nodes[0]):
        for topic in core.subscriptions():
            subscribers[topic].append((name, core))
    writers = {name: PartWriter(out_dir, name) for name, _ in nodes}
    vizs: dict[str, Any] = {name: (viz_factory(name) if viz_factory else None) for name, _ in nodes}
    progressed = True
    while progressed and not sim.finished:
        progressed = False
        for name, core in nodes:
            while core.ready() and not core.stopped:
                for topic, msg in core.step():
                    if codec:
                        deliver(encode(msg), subscribers.get(topic, []))
                    else:
                        deliver_record(msg, subscribers.get(topic, []))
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
    return InProcessResult(
        ticks=sim.tick, aborted=sim.aborted if sim.finished else "stalled", cores=dict(nodes)
    )
