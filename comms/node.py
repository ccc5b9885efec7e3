"""The comms-model proxy as a process: ``fdir comms --scenario S --run-id R --out D``.

It is the only bridge between what agents transmit and what anyone receives; its random streams
are its own seed child (``SEED_COMMS``).
"""

from __future__ import annotations

import numpy as np

from swarm_fdir.comms.core import CommsCore
from swarm_fdir.inspection.world import SEED_COMMS, World, component_seed
from swarm_fdir.scenario import Scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.shell import NodeOptions, serve
from swarm_fdir.wire.worldcache import world_for


def build_core(scenario: Scenario, world: World | None = None) -> CommsCore:
    """The comms proxy core from the public scenario (ground antenna at the target: LVLH origin).

    The shares' shape is checked against the world's POI count, not ``target.n_pois``: the POI
    check (``target.unseeable_pois = "exclude"``) may leave fewer POIs than asked for, and a
    limit of ``n_pois`` then rejected every information share as ``wrong_shape``.
    """
    public = scenario.public()
    world = world or world_for(public)
    return CommsCore(
        public, component_seed(public.seed, SEED_COMMS), np.zeros(3), n_pois=world.pois.count
    )


def build_recorder(scenario: Scenario, opts: NodeOptions):
    """The comms proxy's part of the recording (links, counters)."""
    from swarm_fdir.comms.viz import CommsRecorder

    return CommsRecorder(
        opts.part_rrd(keys.COMMS),
        opts.rerun_id,
        keys.COMMS,
        scenario.comms.radius_m,
        opts.viewer,
        window_s=scenario.fdir.report_interval_s,
    )


def main(opts: NodeOptions) -> int:
    """Run the comms proxy until the sim's stop; returns the exit code."""
    return serve(opts, keys.COMMS, build_core, build_recorder)
