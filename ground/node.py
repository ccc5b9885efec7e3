"""The central FDIR ground agent as a process: ``fdir ground --scenario S --run-id R --out D``.

It sees the public scenario only, and learns about agents only through messages that passed the
comm model.
"""

from __future__ import annotations

import dataclasses

from swarm_fdir.ground.core import GroundCore
from swarm_fdir.ground.fdir import build_detector
from swarm_fdir.inspection.world import World
from swarm_fdir.planning.replan import flight_on_pros
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.views import flight_plan
from swarm_fdir.wire import keys
from swarm_fdir.wire.commands import FlyPlan
from swarm_fdir.wire.shell import NodeOptions, serve
from swarm_fdir.wire.worldcache import world_for


def build_core(scenario: Scenario, world: World | None = None) -> GroundCore:
    """The ground core with the FDIR detector, from the public scenario.

    With ``[planning] pros = "informative"`` this is the orbit assignment phase: the ground
    plans (``scenario.views.flight_plan``), its shadow, nominal prediction and feature tests
    follow the planned flight, and each agent's plan is queued as a ``fly_plan`` command."""
    public = scenario.public()
    world = world or world_for(public)
    if not public.planning.informative:
        replans = public.recovery.enabled and public.recovery.replan
        # collision-avoidance detours (``ground.core._avoid``) where the swarm keeps a safe
        # set: assigned PROs (fixed ones have none, ``sim.maneuvers.MissionTruth``)
        r = public.recovery
        detours = r.enabled and r.avoid_collisions and public.planning.pros != "fixed"
        if replans or detours or public.planning.station_keeping_s > 0:  # a flight to graft on
            world = dataclasses.replace(world, flight=flight_on_pros(world.pros, world.n_rad_s))
        return GroundCore(public, world, detector=build_detector(public, world))
    plan = flight_plan(public, world)
    planned = dataclasses.replace(
        world, pros=plan.pros, flight=plan.flight(world.n_rad_s, public.time.dt_s)
    )
    ground = GroundCore(public, planned, detector=build_detector(public, planned))
    for agent, (pro, ticks, dvs) in enumerate(
        zip(plan.pros, plan.burn_ticks, plan.burn_dv_lvlh_mps, strict=True)
    ):
        args = FlyPlan(
            pro=(pro.rho_x_m, pro.rho_y_m, pro.rho_z_m, pro.alpha_rad, pro.beta_rad),
            burn_ticks=ticks,
            dv_lvlh_mps=dvs,
        )
        cid = ground.send_command(agent, args)
        if ground.replanner is not None:  # a refused first plan is re-timed (ground.replan)
            ground.replanner.track_initial(cid, agent)
    ground.plan = plan
    return ground


def build_recorder(scenario: Scenario, opts: NodeOptions):
    """The ground's part of the recording (H_ground, H_nom, metric, threshold, alarms)."""
    from swarm_fdir.ground.viz import GroundRecorder

    return GroundRecorder(
        opts.part_rrd(keys.GROUND), opts.rerun_id, keys.GROUND, scenario.agents.count, opts.viewer
    )


def main(opts: NodeOptions) -> int:
    """Run the ground until the sim's stop; returns the exit code."""
    return serve(opts, keys.GROUND, build_core, build_recorder)
