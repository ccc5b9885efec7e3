"""An observer spacecraft as a process: ``fdir agent --id I --scenario S --run-id R --out D``.

The agent sees the public scenario only (no fault plan) and builds its world from public fields.
"""

from __future__ import annotations

from swarm_fdir.agents.core import AgentCore
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.shell import NodeOptions, serve_hosted
from swarm_fdir.wire.worldcache import world_for


def build_core(scenario: Scenario, agent_id: int, world: World | None = None) -> AgentCore:
    """Agent ``agent_id``'s core from the public scenario (``world``: a public world to share)."""
    public = scenario.public()
    return AgentCore(public, world or world_for(public), agent_id)


def build_recorder(scenario: Scenario, opts: NodeOptions, agent_id: int):
    """The agent's part of the Rerun recording."""
    from swarm_fdir.agents.viz import AgentRecorder

    node = keys.agent_node(agent_id)
    return AgentRecorder(opts.part_rrd(node), opts.rerun_id, node, opts.viewer)


def main(opts: NodeOptions) -> int:
    """Run the agents ``opts.agent_ids`` (one, or several in this one process) until the sim's
    stop; returns the exit code.

    Several agents in one process (``fdir agent --id 0-4``, ``fdir run --agents-per-process``)
    keep everything of their own -- core, map, liveliness token, keys, part files, recording --
    and share the process, its Zenoh session and its copy of the public world: the run's results
    are the same (the lockstep fixes what every agent sees), its cost per tick lower (one process
    wakes instead of five; ``docs/performance.md``)."""
    ids = opts.agent_ids or (-1,)  # -1: load_checked names the bad --id
    world: list[World] = []  # one public world for the process's agents

    def core(sc: Scenario, node: str) -> AgentCore:
        if not world:
            world.append(world_for(sc.public()))
        return build_core(sc, keys.agent_id(node), world[0])

    return serve_hosted(
        opts,
        keys.host_node(ids),
        [keys.agent_node(i) for i in ids],
        core,
        lambda sc, o, node: build_recorder(sc, o, keys.agent_id(node)),
    )
