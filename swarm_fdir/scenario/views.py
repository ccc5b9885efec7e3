"""The pure model's parameters, read from a scenario (the one place that does it).

``inspection`` sits below the scenario and never sees the :class:`~.model.Scenario` type: its
functions take plain values or its own small config types (``CameraModel``, ``WorldSpec``). The
builders here are the only bridge; every layer above calls them instead of copying fields.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from swarm_fdir.inspection.orbits import Pro, orbital_period_s, pro_state_lvlh
from swarm_fdir.inspection.visibility import CameraModel
from swarm_fdir.inspection.world import World, WorldSpec
from swarm_fdir.planning.flight_plan import FlightPlan, deployment_states, plan_flight
from swarm_fdir.planning.mission import PlanningOptions, TargetModel, assign_pros
from swarm_fdir.planning.safe_set import SafeSet
from swarm_fdir.scenario.model import Scenario

__all__ = [
    "StepModel",
    "camera_model",
    "flight_plan",
    "keep_out_radius_m",
    "planning_options",
    "safe_set",
    "start_states_lvlh",
    "step_model",
    "world_spec",
]


@dataclass(frozen=True, kw_only=True)
class StepModel:
    """What the per-tick models read of the scenario (the detector's parts, the shadow, the
    truth): the swarm, the clock, the report cadence and the camera's and navigation's noise.

    Attributes:
        n_agents: agents in the swarm.
        dt_s: the time step [s].
        report_every: ticks between two reports of an agent (``fdir.report_interval_s``).
        persistence: alarm persistence [windows].
        variance_coeff: the camera's variance coefficient ``k`` (Eq. 1).
        nav_noise_m: navigation noise, 1-sigma per axis [m].
        attitude_noise_rad: attitude knowledge noise, 1-sigma [rad].
        sigma_calibration_noise: 1-sigma of the camera's calibration bias (relative).
        radius_m: the communication radius [m].
        max_slew_rad: the largest boresight turn in one step [rad] (slew rate x step).
    """

    n_agents: int
    dt_s: float
    report_every: int
    persistence: int
    variance_coeff: float
    nav_noise_m: float
    attitude_noise_rad: float
    sigma_calibration_noise: float
    radius_m: float
    max_slew_rad: float


def step_model(scenario: Scenario) -> StepModel:
    """The :class:`StepModel` of ``scenario`` (public fields only)."""
    sensor = scenario.sensor
    return StepModel(
        n_agents=scenario.agents.count,
        dt_s=scenario.time.dt_s,
        report_every=round(scenario.fdir.report_interval_s / scenario.time.dt_s),
        persistence=scenario.fdir.persistence,
        variance_coeff=sensor.variance_coeff,
        nav_noise_m=sensor.nav_noise_m,
        attitude_noise_rad=sensor.attitude_noise_rad,
        sigma_calibration_noise=sensor.sigma_calibration_noise,
        radius_m=scenario.comms.radius_m,
        max_slew_rad=sensor.slew_rate_rad_s * scenario.time.dt_s,
    )


def camera_model(scenario: Scenario) -> CameraModel:
    """The nominal camera of ``scenario`` (``[sensor]`` field of view, range, incidence)."""
    sensor = scenario.sensor
    return CameraModel(
        fov_half_angle_rad=sensor.fov_half_angle_rad,
        max_range_m=sensor.max_range_m,
        max_incidence_rad=sensor.max_incidence_rad,
    )


def world_spec(scenario: Scenario) -> WorldSpec:
    """Every input of ``inspection.world.build_world`` that ``scenario`` gives (public fields
    only: the fault plan is not read, so ``scenario`` and ``scenario.public()`` give one spec)."""
    target = scenario.target
    return WorldSpec(
        mesh=target.mesh,
        n_pois=target.n_pois,
        importance=target.importance,
        seed=scenario.seed,
        camera=camera_model(scenario),
        unseeable_pois=target.unseeable_pois,
        n_rad_s=scenario.orbit.mean_motion_rad_s,
        pros=tuple(scenario.agents.pros),
    )


def prior_cost(scenario: Scenario, world: World) -> float:
    """``H0 = sum_j phi_j w``: the information cost of the prior alone (paper eq. "info_cost"
    at ``t = 0``), the scale of the fuel weight and of the completion level."""
    return float(np.sum(world.pois.importance)) * scenario.target.prior_variance


def completion_h(scenario: Scenario, world: World) -> float:
    """The mission's completion level, ``[planning] completion_fraction x H0``: the truth's
    ``time_to_complete_s``, the ground's ``time_to_complete_ground_s`` and the planner's
    time objective all count from it."""
    return scenario.planning.completion_fraction * prior_cost(scenario, world)


def keep_out_radius_m(scenario: Scenario, world: World) -> float:
    """``[planning] keep_out_m``, or (0) the target's bounding radius + 5 m (``fdir plan``)."""
    if scenario.planning.keep_out_m > 0:
        return scenario.planning.keep_out_m
    return float(np.linalg.norm(np.asarray(world.mesh.vertices), axis=1).max()) + 5.0


def safe_set(scenario: Scenario, world: World) -> SafeSet:
    """The safe set of ``[planning]``: keep-out, separation, the camera's reach."""
    return SafeSet(
        keep_out_radius_m=keep_out_radius_m(scenario, world),
        min_separation_m=scenario.planning.min_separation_m,
        max_range_m=scenario.sensor.max_range_m,
    )


def start_states_lvlh(scenario: Scenario, world: World) -> np.ndarray:
    """(N, 6) each agent's state at t = 0: on its scenario PRO (the default, and every run
    with fixed PROs), or the ``[planning] start = "deployment"`` train."""
    p = scenario.planning
    if p.informative and p.start == "deployment":
        return deployment_states(scenario.agents.count, p.start_offset_m, p.min_separation_m)
    return np.array([pro_state_lvlh(pro, world.n_rad_s, 0.0) for pro in world.pros])


def planning_options(scenario: Scenario, world: World) -> PlanningOptions:
    """The planning pass's parameters from ``[planning]`` (defaults as ``fdir plan``'s)."""
    p = scenario.planning
    period = orbital_period_s(world.n_rad_s)
    horizon = p.horizon_s or min(scenario.time.duration_s, 2.0 * period)
    h0 = prior_cost(scenario, world)
    truth = safe_set(scenario, world)
    margin = p.margin_m  # room for the execution error: the truth is checked against ``truth``
    return PlanningOptions(
        safe=dataclasses.replace(
            truth,
            keep_out_radius_m=truth.keep_out_radius_m + margin,
            min_separation_m=truth.min_separation_m + margin,
        ),
        horizon_s=horizon,
        grid_step_s=min(60.0, horizon / 20.0),
        fuel_weight=p.fuel_weight * h0,
        n_candidates=p.n_candidates,
        seed=scenario.seed,
        transfer_orbits=p.transfer_orbits,
        n_impulses=p.n_impulses,
        objective=p.objective,
        completion_h=completion_h(scenario, world),
    )


def target_model(scenario: Scenario, world: World) -> TargetModel:
    """The planner's model of the target and the sensor (``planning.mission.TargetModel``)."""
    return TargetModel(
        visibility=world.visibility,
        importance=world.pois.importance,
        variance_coeff=scenario.sensor.variance_coeff,
        n_rad_s=world.n_rad_s,
    )


def assigned_pros(scenario: Scenario, world: World) -> tuple[Pro, ...]:
    """The PROs of ``[planning] pros = "assigned"``: the orbit assignment phase before the run
    (the paper's Problem 1 restricted to PROs), the swarm deployed on them at t = 0.

    The planning pass's assignment alone (``planning.mission.assign_pros``) with the scenario's
    objective, horizon, safe set and candidates (its own PROs among them), from t = 0 and with
    no fuel term (no insertion is flown: the deployment is not part of the run). ``world`` is
    the world of the scenario's own PROs; the result replaces them
    (``wire.worldcache.world_for``). Pure and deterministic: every process of a run computes
    the same PROs.
    """
    options = dataclasses.replace(planning_options(scenario, world), fuel_weight=0.0)
    starts = np.array([pro_state_lvlh(pro, world.n_rad_s, 0.0) for pro in world.pros])
    return assign_pros(
        target_model(scenario, world),
        scenario.target.prior_variance,
        starts,
        options,
        include=world.pros,
    ).pros


def flight_plan(scenario: Scenario, world: World) -> FlightPlan:
    """The ground's plan at the orbit assignment phase, from the public scenario."""
    return plan_flight(
        target_model(scenario, world),
        scenario.target.prior_variance,
        start_states_lvlh(scenario, world),
        planning_options(scenario, world),
        plan_start_s=scenario.planning.plan_start_s,
        dt_s=scenario.time.dt_s,
        own_pros=world.pros,
    )
