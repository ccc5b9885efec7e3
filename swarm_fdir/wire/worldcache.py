"""The launcher's world file: the world built once, stored, and loaded by every child process.

Building the world (``inspection.world.build_world``) imports trimesh and ray-casts the POI
check (~0.8 CPU-s); the launcher builds it once, writes it (:func:`save_world`) and names the
file in ``$SWARM_FDIR_WORLD_CACHE`` for the processes it starts; each loads it (0.05 s) when the
file's content key is its own scenario's (:func:`world_key`), else builds. The file holds the
same arrays (npz is exact), so a loaded world is the built one. The pure model stays free of
files and environment: this module (the I/O layer) does the reading and writing.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import tempfile
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from swarm_fdir import inspection
from swarm_fdir.inspection.poi_check import PoiCheck
from swarm_fdir.inspection.target import BUILTIN_PREFIX, MeshArrays, Pois
from swarm_fdir.inspection.world import (
    World,
    WorldSpec,
    assemble_world,
    build_world,
)
from swarm_fdir.scenario import PlanningConfig, Scenario
from swarm_fdir.scenario.views import assigned_pros, world_spec

__all__ = [
    "WORLD_CACHE_ENV",
    "cached_world",
    "load_world",
    "save_world",
    "world_for",
    "world_key",
]

WORLD_CACHE_ENV = "SWARM_FDIR_WORLD_CACHE"
"""Environment variable naming a world file (:func:`save_world`) that :func:`world_for` uses
when its key is the scenario's own; the launcher sets it for the processes it starts."""

_WORLD_SOURCES = ("target.py", "poi_check.py", "visibility.py", "world.py")
_WORLD_PACKAGES = ("numpy", "trimesh", "embreex")


def world_key(scenario: Scenario) -> str | None:
    """The content key of the world ``scenario`` builds: a digest of every input of
    ``inspection.world.build_world`` that is stored (the mesh spec and, for a file, its bytes;
    POI count, importance, seed, camera, unseeable-POI policy), of the code that builds it and
    of the numpy, trimesh and embree versions. None if the mesh file cannot be read (then the
    world is built, and fails there with the usual message) or a version is unknown."""
    spec = world_spec(scenario)
    try:
        versions = [metadata.version(name) for name in _WORLD_PACKAGES]
    except metadata.PackageNotFoundError:  # not an installed distribution: no key, no cache
        return None
    camera = spec.camera
    inputs = {
        "format": 1,
        "mesh": str(spec.mesh),
        "n_pois": spec.n_pois,
        "importance": spec.importance,
        "seed": spec.seed,
        "camera": [camera.fov_half_angle_rad, camera.max_range_m, camera.max_incidence_rad],
        "unseeable_pois": spec.unseeable_pois,
        "versions": versions,
    }
    digest = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode())
    model_dir = Path(inspection.__file__).resolve().parent
    for name in _WORLD_SOURCES:
        digest.update((model_dir / name).read_bytes())
    digest.update(Path(__file__).resolve().read_bytes())  # the file layout below
    if not str(spec.mesh).startswith(BUILTIN_PREFIX):
        try:
            digest.update(Path(spec.mesh).read_bytes())
        except OSError:
            return None
    return digest.hexdigest()


def save_world(world: World, path: Path, key: str) -> None:
    """Write what ``build_world`` computed (mesh arrays, POIs, the POI check) to ``path``
    under ``key`` (:func:`world_key`), atomically."""
    check = world.poi_check
    arrays: dict[str, Any] = {  # (numpy types savez's keywords as its bool option)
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


def load_world(scenario: Scenario, path: Path, key: str) -> World | None:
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
    return assemble_world(world_spec(scenario), mesh, pois, _poi_check(arrays))


def _poi_check(arrays: dict[str, np.ndarray]) -> PoiCheck | None:
    """The stored POI check, None if the file holds none."""
    if "check_mask" not in arrays:
        return None
    checked, unseeable, positions = (int(v) for v in arrays["check_ints"])
    return PoiCheck(
        checked=checked,
        unseeable=unseeable,
        mask=arrays["check_mask"],
        positions=positions,
        radius_m=float(arrays["check_radius_m"]),
        policy=str(arrays["check_policy"]),
    )


_LOADED: dict[tuple[str, str, WorldSpec], World] = {}
"""The worlds this process loaded, by file, key and spec (the orbit and PROs are not stored)."""


def cached_world(scenario: Scenario) -> World | None:
    """The world of ``scenario`` from the file named by ``$SWARM_FDIR_WORLD_CACHE`` if that file
    holds exactly this scenario's world (:func:`world_key`), else None. Read once per process."""
    path = os.environ.get(WORLD_CACHE_ENV)
    key = world_key(scenario) if path else None
    if not path or key is None:
        return None
    memo = (path, key, world_spec(scenario))
    if memo not in _LOADED:
        world = load_world(scenario, Path(path), key)
        if world is None:
            return None
        _LOADED[memo] = world
    return _LOADED[memo]


_ASSIGNED: dict[Scenario, World] = {}
"""The worlds of ``[planning] pros = "assigned"`` runs this process resolved, by scenario."""


def world_for(scenario: Scenario) -> World:
    """The shared model of ``scenario``: the launcher's world file if it holds this scenario's
    world (:func:`cached_world`: the same arrays, so the same world), else built
    (``inspection.world.build_world``). With ``[planning] pros = "assigned"`` its PROs are the
    orbit assignment's (``scenario.views.assigned_pros``: every process computes the same)."""
    if scenario.planning.pros == "assigned":
        key = scenario.public()
        if key not in _ASSIGNED:
            base = world_for(dataclasses.replace(key, planning=PlanningConfig()))
            world = dataclasses.replace(base, pros=assigned_pros(key, base))
            _ASSIGNED[key] = world
        return _ASSIGNED[key]
    cached = cached_world(scenario)
    return cached if cached is not None else build_world(world_spec(scenario))
