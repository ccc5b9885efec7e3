"""The central FDIR ground agent as a process: ``fdir ground --scenario S --run-id R --out D``.

It sees the public scenario only, and learns about agents only through messages that passed the
comm model.
"""

from __future__ import annotations

from swarm_fdir.ground.core import GroundCore
from swarm_fdir.ground.fdir import build_detector
from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.shell import NodeOptions, serve
from swarm_fdir.wire.worldcache import world_for


def build_core(scenario: Scenario, world: World | None = None) -> GroundCore:
    """The ground core with the FDIR detector, from the public scenario."""
    public = scenario.public()
    world = world or world_for(public)
    return GroundCore(public, world, detector=build_detector(public, world))


def build_recorder(scenario: Scenario, opts: NodeOptions):
    """The ground's part of the recording (H_ground, H_nom, metric, threshold, alarms)."""
    from swarm_fdir.ground.viz import GroundRecorder

    return GroundRecorder(
        opts.part_rrd(keys.GROUND), opts.rerun_id, keys.GROUND, scenario.agents.count, opts.viewer
    )


def main(opts: NodeOptions) -> int:
    """Run the ground until the sim's stop; returns the exit code."""
    return serve(opts, keys.GROUND, build_core, build_recorder)
