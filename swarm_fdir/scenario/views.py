"""The pure model's parameters, read from a scenario (the one place that does it).

``inspection`` sits below the scenario and never sees the :class:`~.model.Scenario` type: its
functions take plain values or its own small config types (``CameraModel``, ``WorldSpec``). The
builders here are the only bridge; every layer above calls them instead of copying fields.
"""

from __future__ import annotations

from swarm_fdir.inspection.visibility import CameraModel
from swarm_fdir.inspection.world import WorldSpec
from swarm_fdir.scenario.model import Scenario

__all__ = ["camera_model", "world_spec"]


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
