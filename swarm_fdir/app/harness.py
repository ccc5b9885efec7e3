"""Build every core from a scenario, and run them all in one process without Zenoh.

The in-process harness routes each core's ``(topic, message)`` outputs to the cores that subscribe
to the topic, as the record a process decoding the bytes would hold (``schema.wire_record``: the
same values and types, arrays copied and frozen; :func:`deliver_record`) -- or, with
``codec=True``, through ``encode``/``decode`` exactly as the bus would (:func:`deliver`) -- so a
run gives the same events and summary as the multi-process run with the same scenario and seed
(tested, both ways). Skipping the codec is ~10 % of an in-process run (docs/performance.md); a
scenario with a fault that corrupts the agent's messages (``FaultKind.corrupts_messages``:
``invalid_messages``) always goes through the bytes, since only ``decode`` refuses them.
Cores are
stepped in a fixed order whenever they are ready, which is a valid schedule of the lockstep
protocol; the protocol makes the results independent of the schedule.
"""

from __future__ import annotations

import os
import sys
import traceback
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from swarm_fdir.agents import node as agent_node
from swarm_fdir.app.process import die_with_parent
from swarm_fdir.comms import node as comms_node
from swarm_fdir.ground import node as ground_node
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.faults import FAULT_BY_NAME
from swarm_fdir.sim import node as sim_node
from swarm_fdir.wire import keys
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.ports import NodeCore, RecorderPort
from swarm_fdir.wire.runtime import PartWriter, flush_core, refuse
from swarm_fdir.wire.schema import Message, SchemaError, decode, encode, wire_record
from swarm_fdir.wire.shell import NodeOptions
from swarm_fdir.wire.worldcache import world_for


def recorder_factory(
    scenario: Scenario, opts: NodeOptions, world: World | None = None
) -> Callable[[str], RecorderPort]:
    """``node -> recorder`` for an in-process run: each package's own ``build_recorder``."""
    world = world or world_for(scenario)

    def factory(node: str) -> RecorderPort:
        if node == keys.SIM:
            return sim_node.build_recorder(scenario, opts, world)
        if node == keys.COMMS:
            return comms_node.build_recorder(scenario, opts)
        if node == keys.GROUND:
            return ground_node.build_recorder(scenario, opts)
        return agent_node.build_recorder(scenario, opts, keys.agent_id(node))

    return factory


def _needs_bytes(scenario: Scenario) -> bool:
    """Whether ``scenario`` has a fault whose messages only the wire's validation refuses
    (``FaultKind.corrupts_messages``): in-process, those need the bytes, or the run would believe
    what every receiving process refuses. The codec changes nothing else (tested equal)."""
    return any(FAULT_BY_NAME[f.type].corrupts_messages for f in scenario.faults)


_RUN = "in-process"
"""The run id of the keys the harness names its topics by (only their contract is read)."""


def deliver(data: bytes, readers: list[tuple[str, NodeCore]], key: str = "") -> None:
    """Hand one published message to every reader, as each receiving process would.

    Every reader gets the same bytes, so the message is decoded once and the one decoded record
    goes to all of them: records are frozen and their float arrays read-only views of ``data``
    (``wire.schema``), so no reader can change what another receives. A message that fails to
    decode is rejected by every reader, counted by reason as ``wire.runtime.accept_sample``
    counts it, and tells a core that tracks refusals which sender's message was refused
    (``runtime.note_refused``: the comms proxy closes that slot as the sender's loss), as a
    receiving process does for the message's ``key``.
    """
    try:
        msg = decode(data)
    except SchemaError as exc:
        for _, core in readers:
            refuse(core, key, data, exc.reason)
        return
    for _, core in readers:
        core.accept(msg)


def deliver_record(msg: Message, readers: list[tuple[str, NodeCore]]) -> None:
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
    scenario: Scenario,
    out_dir: Path,
    *,
    viz_factory: Callable[[str], RecorderPort] | None = None,
    progress: Callable[[int, int], None] | None = None,
    prepare: Callable[[dict[str, NodeCore]], None] | None = None,
    codec: bool = False,
) -> InProcessResult:
    """Run every core in this process; writes ``out_dir/parts/*`` like the processes do.

    ``prepare`` is called with the cores by node name once they are built, before the first
    tick (a study switching on an instrument of a core, e.g. the ground shadow's gradients).
    ``codec``: route every message through its bytes (``encode``/``decode``), as the bus does.
    """
    run = InProcessRun(scenario, prepare=prepare, codec=codec)
    run.open_outputs(out_dir, viz_factory)
    run.advance(progress=progress)
    return run.finish()


class InProcessRun:
    """An in-process run that can stop at a tick, be copied, and go on (:func:`run_in_process`
    is build, :meth:`open_outputs`, :meth:`advance`, :meth:`finish`).

    Runs that differ only in their fault plan share their fault-free prefix: :meth:`advance`
    to the first fault's tick without outputs, then per run :meth:`run_forked` (a child process
    that takes that run's fault plan, ``SimCore.replan_faults``, and finishes). Each child's
    results are those of its own run from tick 0 (tested): the cores are deterministic
    functions of their inputs, which do not depend on when the schedule paused; events held
    while no outputs were open are written, in order, by the first flush after they open.
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        prepare: Callable[[dict[str, NodeCore]], None] | None = None,
        codec: bool = False,
    ) -> None:
        self.world = world_for(scenario)
        public_world = self.world  # the POIs and plan are built from public fields only
        self.sim = sim_node.build_core(scenario, self.world)
        agents = [
            agent_node.build_core(scenario, i, public_world) for i in range(scenario.agents.count)
        ]
        comms = comms_node.build_core(scenario, public_world)
        ground = ground_node.build_core(scenario, public_world)
        self.nodes: list[tuple[str, NodeCore]] = [
            (keys.SIM, self.sim),
            (keys.COMMS, comms),
            *[(a.node, a) for a in agents],
            (keys.GROUND, ground),
        ]
        if prepare is not None:
            prepare(dict(self.nodes))
        self.subscribers: dict[Topic, list[tuple[str, NodeCore]]] = defaultdict(list)
        for name, core in (*self.nodes[1:], self.nodes[0]):
            for topic in core.subscriptions():
                self.subscribers[topic].append((name, core))
        self.codec = codec or _needs_bytes(scenario)
        self.writers: dict[str, PartWriter] = {}
        self.vizs: dict[str, RecorderPort | None] = {}

    def open_outputs(
        self, out_dir: Path, viz_factory: Callable[[str], RecorderPort] | None = None
    ) -> None:
        """Write the part files (and recordings) of every core under ``out_dir`` from now on."""
        self.writers = {name: PartWriter(out_dir, name) for name, _ in self.nodes}
        self.vizs = {name: (viz_factory(name) if viz_factory else None) for name, _ in self.nodes}

    def _flush(self, name: str, core: NodeCore) -> None:
        if name in self.writers:
            flush_core(core, self.writers[name], self.vizs[name])
        else:  # no outputs yet: the events wait for them, the telemetry is nobody's
            core.telemetry.clear()

    def advance(
        self,
        *,
        until_tick: int | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> None:
        """Step the cores until the run ends or nothing can go on; with ``until_tick``, the sim
        stops before its tick ``until_tick`` (the others go as far as that lets them)."""
        sim = self.sim
        progressed = True
        while progressed and not sim.finished:
            progressed = False
            for name, core in self.nodes:
                while core.ready() and not core.stopped:
                    if core is sim and until_tick is not None and sim.tick >= until_tick:
                        break
                    for topic, msg in core.step():
                        readers = self.subscribers.get(topic, [])
                        if self.codec:
                            deliver(encode(msg), readers, keys.topic_key(_RUN, topic))
                        else:
                            deliver_record(msg, readers)
                    self._flush(name, core)
                    progressed = True
                    if core is sim and progress is not None:
                        progress(sim.tick, sim.n_ticks)

    def run_forked(
        self,
        scenario: Scenario,
        out_dir: Path,
        then: Callable[[InProcessRun, InProcessResult], None] | None = None,
    ) -> int:
        """Finish, in a forked child process, this run as a run of ``scenario`` -- which
        differs from this run's only in its fault plan, none of whose faults has started
        (``SimCore.replan_faults``) -- writing its outputs under ``out_dir``; ``then(run,
        result)`` runs in the child after :meth:`finish`. This run is left as it was, to fork
        again. Returns the child's exit code (0 ok, 1 an exception, printed; POSIX only). The
        child gets SIGTERM if this process dies (``app.process.die_with_parent``).

        A fork, not a deep copy: the child holds the parent's memory at the same addresses, so
        every array keeps its alignment and numpy's BLAS reductions round exactly as in the run
        of ``scenario`` from tick 0 (a deep copy moves the arrays, and a ``np.dot`` of the same
        values at another alignment may differ in the last bit: measured). One BLAS thread per
        process (``app.cli.one_blas_thread``) keeps the fork free of worker threads.
        """
        sys.stdout.flush()
        sys.stderr.flush()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the child: go on as the run of ``scenario``, then leave at once
            code = 0
            try:
                die_with_parent(parent)  # a killed campaign leaves no run behind (prctl)
                self.sim.replan_faults(scenario)
                self.codec = self.codec or _needs_bytes(scenario)  # as the run from tick 0
                self.open_outputs(out_dir)
                self.advance()
                result = self.finish()
                if then is not None:
                    then(self, result)
            except BaseException:  # noqa: BLE001 - reported, and the child's exit code says so
                traceback.print_exc()
                code = 1
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        _, status = os.waitpid(pid, 0)
        return os.waitstatus_to_exitcode(status)

    def finish(self) -> InProcessResult:
        """Flush every core, write its summary, close the outputs."""
        for name, core in self.nodes:
            self._flush(name, core)
            self.writers[name].summary(core.summary())
            self.writers[name].close()
            viz = self.vizs[name]
            if viz is not None:
                viz.close()
        sim = self.sim
        return InProcessResult(
            ticks=sim.tick,
            aborted=sim.aborted if sim.finished else "stalled",
            cores=dict(self.nodes),
        )
