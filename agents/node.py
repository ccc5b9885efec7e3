"""An observer spacecraft as a process: ``fdir agent --id I --scenario S --run-id R --out D``.

The agent sees the public scenario only (no fault plan) and builds its world from public fields.
"""

from __future__ import annotations

from swarm_fdir.agents.core import AgentCore
from swarm_fdir.comms import keys
from swarm_fdir.comms.shell import NodeOptions, serve
from swarm_fdir.inspection.world import World, build_world
from swarm_fdir.scenario import Scenario


def build_core(scenario: Scenario, agent_id: int, world: World | None = None) -> AgentCore:
    """Agent ``agent_id``'s core from the public scenario (``world``: a public world to share)."""
    public = scenario.public()
    return AgentCore(public, world or build_world(public), agent_id)


def build_recorder(scenario: Scenario, opts: NodeOptions, agent_id: int):
    """The agent's part of the Rerun recording."""
    from swarm_fdir.agents.viz import AgentRecorder

    node = keys.agent_node(agent_id)
    return AgentRecorder(opts.part_rrd(node), opts.rerun_id, node, opts.viewer)


def main(opts: NodeOptions) -> int:
    """Run agent ``opts.agent_id`` until the sim's stop; returns the exit code."""
    agent_id = int(opts.agent_id if opts.agent_id is not None else -1)
    return serve(
        opts,
        keys.agent_node(agent_id),
        lambda sc: build_core(sc, agent_id),
        lambda sc, o: build_recorder(sc, o, agent_id),
    )
