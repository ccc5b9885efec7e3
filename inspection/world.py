"""What every process knows of the mission before it starts: target model, POIs, camera, orbit plan.

Built deterministically from the (public part of the) scenario, so the sim, each agent and the
ground hold identical POIs without exchanging them (the launcher builds it once and hands its
children a stored copy, ``wire.worldcache``: the same arrays). Randomness streams: every
component draws from its own child of ``numpy.random.SeedSequence(scenario.seed)`` at a fixed
index, never from ``seed + i`` (docs/design.md#seeding).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from swarm_fdir.inspection.flight import Flight
from swarm_fdir.inspection.orbits import (
    Pro,
    pro_positions_lvlh_m,
    pro_state_lvlh,
    pro_table,
)
from swarm_fdir.inspection.poi_check import PoiCheck, check_pois, drop_pois
from swarm_fdir.inspection.target import MeshArrays, Pois, load_mesh, sample_pois
from swarm_fdir.inspection.visibility import CameraModel, VisibilityModel

if TYPE_CHECKING:
    import trimesh

SEED_POIS = 0
SEED_SIM = 1
SEED_COMMS = 2
SEED_GROUND = 3
SEED_AGENT0 = 4
_SEED_CHILDREN = 4 + 1024  # room for up to 1024 agents


def component_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The ``index``-th child of ``SeedSequence(seed)`` (see the ``SEED_*`` constants).

    That child is ``SeedSequence(seed, spawn_key=(index,))`` (what ``spawn`` builds, the same
    state; tested): built directly instead of spawning all ``_SEED_CHILDREN`` (~15 ms a call).
    """
    if not 0 <= index < _SEED_CHILDREN:
        raise IndexError(f"seed child {index} out of range 0..{_SEED_CHILDREN - 1}")
    return np.random.SeedSequence(seed, spawn_key=(index,))


def component_rng(seed: int, index: int) -> np.random.Generator:
    """A generator on the ``index``-th child seed."""
    return np.random.default_rng(component_seed(seed, index))


@dataclass(frozen=True, kw_only=True)
class World:
    """Shared mission model (no truth, no faults).

    Attributes:
        mesh: target mesh, body frame (= LVLH, target-centred).
        pois: the POIs.
        camera: the nominal camera.
        visibility: ray-cast visibility engine for ``pois`` on ``mesh``.
        n_rad_s: chief mean motion.
        pros: assigned PRO of each agent, in id order.
        ground_pos_lvlh_m: (3,) the ground agent's antenna (relay at the target by default).
        poi_check: POIs no camera position can see (``inspection.poi_check``); with
            ``target.unseeable_pois = "exclude"`` they are not in ``pois``.
    """

    mesh: trimesh.Trimesh | MeshArrays
    pois: Pois
    camera: CameraModel
    visibility: VisibilityModel
    n_rad_s: float
    pros: tuple[Pro, ...]
    ground_pos_lvlh_m: np.ndarray
    poi_check: PoiCheck | None = None
    flight: Flight | None = None  # the ground's plan when the swarm flies one (issue 33)

    def planned_state_lvlh(self, agent: int, t_s: float) -> np.ndarray:
        """(6,) the agent's nominal state at ``t_s``: on its HCW PRO, or along the planned
        flight (``inspection.flight``) when there is one."""
        if self.flight is not None:
            return self.flight.state_lvlh(agent, t_s)
        return pro_state_lvlh(self.pros[agent], self.n_rad_s, t_s)

    def planned_positions_lvlh_m(self, t_s: float) -> np.ndarray:
        """(N, 3) every agent's nominal position at ``t_s`` (rows equal ``planned_state_lvlh``)."""
        if self.flight is not None:
            return self.flight.positions_lvlh_m(t_s)
        return pro_positions_lvlh_m(self._pro_table, self.n_rad_s, t_s)

    @cached_property
    def _pro_table(self) -> np.ndarray:
        """(N, 5) the PROs' parameters, built on first use (the dataclass stays frozen)."""
        return pro_table(self.pros)


@dataclass(frozen=True, kw_only=True)
class WorldSpec:
    """Every input of :func:`build_world`, as plain values (built from a scenario by the layer
    above, ``swarm_fdir.scenario.views.world_spec``).

    Attributes:
        mesh: the target mesh, ``"builtin:<name>"`` or a mesh file's path.
        n_pois: POIs to sample on the surface.
        importance: POI importance model (``"uniform"``).
        seed: the scenario's root seed (the POIs draw from its child ``SEED_POIS``).
        camera: the nominal camera.
        unseeable_pois: ``"exclude"`` or ``"keep"`` the POIs no camera position can see.
        n_rad_s: chief mean motion [rad/s].
        pros: assigned PRO of each agent, in id order.
    """

    mesh: str
    n_pois: int
    importance: str
    seed: int
    camera: CameraModel
    unseeable_pois: str
    n_rad_s: float
    pros: tuple[Pro, ...]


def build_world(spec: WorldSpec) -> World:
    """Build the shared model: load the mesh, sample the POIs, check which can be seen (and drop
    the unseeable ones under ``unseeable_pois = "exclude"``)."""
    mesh = load_mesh(spec.mesh)
    pois = sample_pois(mesh, spec.n_pois, component_rng(spec.seed, SEED_POIS), spec.importance)
    check = check_pois(mesh, pois, spec.camera, policy=spec.unseeable_pois)
    if check.unseeable and check.policy == "exclude":
        pois = drop_pois(pois, check.mask)
    return assemble_world(spec, mesh, pois, check)


def assemble_world(
    spec: WorldSpec, mesh: trimesh.Trimesh | MeshArrays, pois: Pois, check: PoiCheck | None
) -> World:
    """The :class:`World` of ``spec`` around an already built mesh, POIs and POI check (what
    :func:`build_world` computes, or a stored copy of it)."""
    return World(
        mesh=mesh,
        pois=pois,
        camera=spec.camera,
        visibility=VisibilityModel(mesh, pois, spec.camera),
        n_rad_s=spec.n_rad_s,
        pros=spec.pros,
        ground_pos_lvlh_m=np.zeros(3),
        poi_check=check,
    )
