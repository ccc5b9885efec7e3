"""What every process knows of the mission before it starts: target model, POIs, camera, orbit plan.

Built deterministically from the (public part of the) scenario, so the sim, each agent and the
ground hold identical POIs without exchanging them (the launcher builds it once and hands its
children the result, :func:`cached_world`, keyed by the scenario's content: the same arrays). Randomness streams: every component draws from
its own child of ``numpy.random.SeedSequence(scenario.seed)`` at a fixed index, never from
``seed + i`` (docs/design.md#seeding).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import dataclass
from functools import cached_property
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarm_fdir.inspection.orbits import (
    Pro,
    mean_motion_rad_s,
    pro_positions_lvlh_m,
    pro_state_lvlh,
    pro_table,
)
from swarm_fdir.inspection.poi_check import PoiCheck, check_pois, drop_pois
from swarm_fdir.inspection.target import BUILTIN_PREFIX, Pois, load_mesh, sample_pois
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

    def planned_state_lvlh(self, agent: int, t_s: float) -> np.ndarray:
        """(6,) the agent's nominal (HCW PRO) state at ``t_s``."""
        return pro_state_lvlh(self.pros[agent], self.n_rad_s, t_s)

    def planned_positions_lvlh_m(self, t_s: float) -> np.ndarray:
        """(N, 3) every agent's nominal position at ``t_s`` (rows equal ``planned_state_lvlh``)."""
        return pro_positions_lvlh_m(self._pro_table, self.n_rad_s, t_s)

    @cached_property
    def _pro_table(self) -> np.ndarray:
        """(N, 5) the PROs' parameters, built on first use (the dataclass stays frozen)."""
        return pro_table(self.pros)


WORLD_CACHE_ENV = "SWARM_FDIR_WORLD_CACHE"
"""Environment variable naming a world file (:func:`save_world`) that :func:`build_world` uses
when its key is the scenario's own; the launcher sets it for the processes it starts."""

_WORLD_SOURCES = ("target.py", "poi_check.py", "visibility.py", "world.py")
_WORLD_PACKAGES = ("numpy", "trimesh", "embreex")


@dataclass(frozen=True)
class MeshArrays:
    """A target mesh as its arrays (a cached world's): what the visibility kernel and the
    recording read, without importing trimesh (0.7 s per process) until a mesh is needed."""

    vertices: np.ndarray
    faces: np.ndarray

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) the axis-aligned bounds, as ``trimesh.Trimesh.bounds``."""
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def copy(self) -> trimesh.Trimesh:
        """The mesh as a ``trimesh.Trimesh`` (the recording's flat-shaded copy)."""
        import trimesh

        return trimesh.Trimesh(
            vertices=self.vertices.copy(), faces=self.faces.copy(), process=False
        )


def world_key(scenario: Any) -> str | None:
    """The content key of the world ``scenario`` builds: a digest of every input of
    :func:`build_world` (the mesh spec and, for a file, its bytes; POI count, importance, seed,
    camera, unseeable-POI policy), of the code that builds it and of the numpy, trimesh and
    embree versions. None if the mesh file cannot be read (then the world is built, and fails
    there with the usual message) or a version is unknown."""
    target, sensor = scenario.target, scenario.sensor
    try:
        versions = [metadata.version(name) for name in _WORLD_PACKAGES]
    except metadata.PackageNotFoundError:  # not an installed distribution: no key, no cache
        return None
    inputs = {
        "format": 1,
        "mesh": str(target.mesh),
        "n_pois": target.n_pois,
        "importance": target.importance,
        "seed": scenario.seed,
        "camera": [sensor.fov_half_angle_rad, sensor.max_range_m, sensor.max_incidence_rad],
        "unseeable_pois": target.unseeable_pois,
        "versions": versions,
    }
    digest = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode())
    here = Path(__file__).resolve().parent
    for name in _WORLD_SOURCES:
        digest.update((here / name).read_bytes())
    if not str(target.mesh).startswith(BUILTIN_PREFIX):
        try:
            digest.update(Path(target.mesh).read_bytes())
        except OSError:
            return None
    return digest.hexdigest()


def save_world(world: World, path: Path, key: str) -> None:
    """Write what :func:`build_world` computed (mesh arrays, POIs, the POI check) to ``path``
    under ``key`` (:func:`world_key`), atomically."""
    check = world.poi_check
    arrays: dict[str, Any] = {
        "key": np.array(key),
        "vertices": np.asarray(world.mesh.vertices, dtype=np.float64),
        "faces": np.asarray(world.mesh.faces, dtype=np.int64),
        "pos_body_m": world.pois.pos_body_m,
        "normal_body": world.pois.normal_body,
        "importance": world.pois.importance,
        "face_index": world.pois.face_index,
    }
    if check is not None:
        arrays |= {
            "check_mask": check.mask,
            "check_ints": np.array([check.checked, check.unseeable, check.positions]),
            "check_radius_m": np.array(check.radius_m),
            "check_policy": np.array(check.policy),
        }
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as fh:
        try:
            np.savez(fh, **arrays)
        except BaseException:
            Path(fh.name).unlink(missing_ok=True)
            raise
    os.replace(fh.name, path)


def load_world(scenario: Any, path: Path, key: str) -> World | None:
    """The world stored at ``path`` if it was stored under ``key``, else None (no such file,
    unreadable, or another scenario's or code version's world: never used)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            if str(data["key"]) != key:
                return None
            arrays = {name: data[name] for name in data.files}
    except (OSError, ValueError, KeyError):
        return None
    mesh = MeshArrays(vertices=arrays["vertices"], faces=arrays["faces"])
    pois = Pois(
        pos_body_m=arrays["pos_body_m"],
        normal_body=arrays["normal_body"],
        importance=arrays["importance"],
        face_index=arrays["face_index"],
    )
    check = None
    if "check_mask" in arrays:
        checked, unseeable, positions = (int(v) for v in arrays["check_ints"])
        check = PoiCheck(
            checked=checked,
            unseeable=unseeable,
            mask=arrays["check_mask"],
            positions=positions,
            radius_m=float(arrays["check_radius_m"]),
            policy=str(arrays["check_policy"]),
        )
    return _assemble(scenario, mesh, pois, check)


_LOADED: dict[tuple[str, str], World] = {}


def cached_world(scenario: Any) -> World | None:
    """The world of ``scenario`` from the file named by ``$SWARM_FDIR_WORLD_CACHE`` if that file
    holds exactly this scenario's world (:func:`world_key`), else None. Read once per process."""
    path = os.environ.get(WORLD_CACHE_ENV)
    key = world_key(scenario) if path else None
    if not path or key is None:
        return None
    if (path, key) not in _LOADED:
        world = load_world(scenario, Path(path), key)
        if world is None:
            return None
        _LOADED[(path, key)] = world
    return _LOADED[(path, key)]


def build_world(scenario: Any) -> World:
    """Build the shared model from a validated ``swarm_fdir.scenario.Scenario`` (or take it from
    the launcher's world file, :func:`cached_world`: the same arrays, so the same world)."""
    cached = cached_world(scenario)
    if cached is not None:
        return cached
    mesh = load_mesh(scenario.target.mesh)
    pois = sample_pois(
        mesh,
        scenario.target.n_pois,
        component_rng(scenario.seed, SEED_POIS),
        scenario.target.importance,
    )
    camera = _camera(scenario)
    check = check_pois(mesh, pois, camera, policy=scenario.target.unseeable_pois)
    if check.unseeable and check.policy == "exclude":
        pois = drop_pois(pois, check.mask)
    return _assemble(scenario, mesh, pois, check)


def _camera(scenario: Any) -> CameraModel:
    return CameraModel(
        fov_half_angle_rad=scenario.sensor.fov_half_angle_rad,
        max_range_m=scenario.sensor.max_range_m,
        max_incidence_rad=scenario.sensor.max_incidence_rad,
    )


def _assemble(
    scenario: Any, mesh: trimesh.Trimesh | MeshArrays, pois: Pois, check: PoiCheck | None
) -> World:
    camera = _camera(scenario)
    return World(
        mesh=mesh,
        pois=pois,
        camera=camera,
        visibility=VisibilityModel(mesh, pois, camera),
        n_rad_s=mean_motion_rad_s(scenario.orbit.altitude_m),
        pros=tuple(scenario.agents.pros),
        ground_pos_lvlh_m=np.zeros(3),
        poi_check=check,
    )
