"""The inspected target: its surface mesh and the points of interest (POIs) sampled on it.

Frame: the target body frame, which the co-simulation takes aligned with LVLH and centred on the
target's centre of mass (the chief is the LVLH origin, docs/design.md#frames-and-units); metres.
"""

from __future__ import annotations

import logging
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import trimesh

BUILTIN_PREFIX = "builtin:"
BUILTIN_NAMES = ("satellite", "cube", "sphere")


MAX_MESH_BYTES = 256 * 2**20
"""Largest mesh file read (a 5-million-triangle binary STL): bigger is refused before reading."""

MAX_VERTEX_M = 1.0e4
"""Largest vertex coordinate accepted [m]: an inspection target is metres across; a vertex
beyond 10 km is a unit or file error (and 1e300 overflows the POI sampling)."""


class TargetError(ValueError):
    """A target mesh that cannot be used: unreadable, empty or not a triangle mesh."""


@dataclass(frozen=True, kw_only=True)
class Pois:
    """Points of interest on the target surface (paper eq. "information_gain", POIs ``s``).

    Attributes:
        pos_body_m: (M, 3) positions on the surface, target body frame, metres.
        normal_body: (M, 3) outward unit normals of the faces the POIs lie on.
        importance: (M,) importance weights ``phi(s) > 0``.
        face_index: (M,) index of the mesh face each POI lies on.
    """

    pos_body_m: np.ndarray
    normal_body: np.ndarray
    importance: np.ndarray
    face_index: np.ndarray

    @property
    def count(self) -> int:
        """Number of POIs ``M``."""
        return int(self.pos_body_m.shape[0])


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


def _box(
    extents_m: tuple[float, float, float], centre_m: tuple[float, float, float]
) -> trimesh.Trimesh:
    """An axis-aligned box mesh of the given extents centred at ``centre_m``."""
    import trimesh  # imported where a mesh is built (0.7 s): a node with a cached world needs none

    box = trimesh.creation.box(extents=extents_m)
    box.apply_translation(centre_m)
    return box


def builtin_satellite() -> trimesh.Trimesh:
    """The built-in target: a 2 x 2 x 3 m bus with two 5.5 x 2 m solar panels, 14 m span.

    The bus is centred at the origin with its long (3 m) axis along body z; the panels extend
    along body y on thin booms, leaving a 0.5 m gap on each side (span 2 + 2 x (0.5 + 5.5) = 14 m).
    Panels are 4 cm thick so that both faces carry POIs and occlude.
    """
    import trimesh

    parts = [
        _box((2.0, 2.0, 3.0), (0.0, 0.0, 0.0)),
        _box((0.1, 0.5, 0.1), (0.0, 1.25, 0.0)),
        _box((0.1, 0.5, 0.1), (0.0, -1.25, 0.0)),
        _box((0.04, 5.5, 2.0), (0.0, 4.25, 0.0)),
        _box((0.04, 5.5, 2.0), (0.0, -4.25, 0.0)),
    ]
    mesh = trimesh.util.concatenate(parts)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


def builtin_mesh(name: str) -> trimesh.Trimesh:
    """A built-in mesh by name: ``satellite``, ``cube`` (unit cube) or ``sphere`` (1 m radius)."""
    import trimesh

    if name == "satellite":
        return builtin_satellite()
    if name == "cube":
        return trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    if name == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    raise TargetError(
        f"target.mesh = 'builtin:{name}': unknown built-in, use one of {BUILTIN_NAMES}"
    )


def _mesh_error(path: Path, problem: str) -> TargetError:
    """One line naming the key, the value, the problem and what is allowed."""
    return TargetError(
        f'target.mesh = "{path}": {problem}; must be a triangle mesh file trimesh reads '
        f"(STL, OBJ, PLY, GLB) or builtin:satellite"
    )


def load_mesh(spec: str | Path) -> trimesh.Trimesh:
    """Load a target mesh from ``builtin:<name>`` or any file trimesh reads (STL, OBJ, PLY, GLB).

    Scenes (GLB, multi-object OBJ) are flattened into one mesh in the scene's frame.

    Raises:
        TargetError: naming the file when it is unreadable, empty or not a triangle mesh.
    """
    import trimesh

    text = str(spec)
    if text.startswith(BUILTIN_PREFIX):
        return builtin_mesh(text[len(BUILTIN_PREFIX) :])
    path = Path(text)
    problem = file_problem(path, MAX_MESH_BYTES)
    if problem is None and path.suffix.lower() == ".stl":
        problem = _stl_problem(path)
    if problem is not None:
        raise _mesh_error(path, problem)
    try:  # unprocessed first: trimesh's processing drops NaN vertices silently
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise _mesh_error(path, f"unreadable ({type(exc).__name__}: {exc})") from exc
    if not isinstance(loaded, trimesh.Trimesh):
        raise _mesh_error(path, f"not a triangle mesh ({type(loaded).__name__})")
    problem = _vertex_problem(np.asarray(loaded.vertices, dtype=np.float64))
    if problem is not None:
        raise _mesh_error(path, problem)
    loaded.process()  # what ``trimesh.load`` does by default (merge vertices, ...)
    if len(loaded.faces) == 0 or float(loaded.area) <= 0.0:
        raise _mesh_error(path, "empty (no faces with area)")
    return loaded


def file_problem(path: Path, max_bytes: int) -> str | None:
    """Why ``path`` cannot be read as an input file (missing, a device, a FIFO, a directory,
    too large), or None. Checked before opening: ``/dev/zero`` would be read forever."""
    try:
        info = path.stat()
    except OSError:
        return "no such file"
    if not stat.S_ISREG(info.st_mode):
        kind = "a directory" if stat.S_ISDIR(info.st_mode) else "a special file (device or FIFO)"
        return f"not a regular file: {kind}"
    if info.st_size > max_bytes:
        return f"too large ({info.st_size} bytes > {max_bytes})"
    return None


def _stl_problem(path: Path) -> str | None:
    """A binary STL whose triangle count does not match its size and that is not ASCII STL
    (trimesh would try to guess an encoding, and fail with an unrelated import error)."""
    with path.open("rb") as f:
        head = f.read(84)
        size = path.stat().st_size
        if head[:5].lower() == b"solid":
            f.seek(0)
            sample = f.read(4096)
            if all(32 <= b < 127 or b in (9, 10, 13) for b in sample):
                return None  # ASCII STL: trimesh's text parser checks the rest
    if len(head) < 84:
        return f"not an STL file ({size} bytes: shorter than a binary STL header)"
    count = int.from_bytes(head[80:84], "little")
    if 84 + 50 * count != size:
        return (
            f"corrupt binary STL: its header says {count} triangles "
            f"({84 + 50 * count} bytes) but the file has {size} bytes"
        )
    return None


def _vertex_problem(vertices: np.ndarray) -> str | None:
    """NaN/inf or absurd vertex coordinates (``MAX_VERTEX_M``), or None."""
    if vertices.size and not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        return f"{bad} vertices are NaN or infinite"
    if vertices.size and float(np.abs(vertices).max()) > MAX_VERTEX_M:
        return (
            f"a vertex coordinate is {float(np.abs(vertices).max()):.3g} m (> {MAX_VERTEX_M:g} m)"
        )
    return None


def sample_pois(
    mesh: trimesh.Trimesh,
    n_pois: int,
    rng: np.random.Generator,
    importance: str = "uniform",
) -> Pois:
    """Sample exactly ``n_pois`` POIs spread evenly over the surface, with normals and weights.

    ``trimesh.sample.sample_surface_even`` rejects points closer than a radius and may return
    fewer than asked; the shortfall is topped up with area-weighted random samples so the count
    is exact. Deterministic for a given generator state.

    Args:
        mesh: the target mesh, body frame.
        n_pois: number of POIs ``M >= 1``.
        rng: seeded generator (the only source of randomness).
        importance: weighting rule for ``phi(s)``; ``"uniform"`` gives ``phi = 1``.
    """
    if isinstance(n_pois, bool) or not isinstance(n_pois, int | np.integer) or n_pois < 1:
        raise ValueError(f"n_pois = {n_pois!r}: must be an integer >= 1")
    if importance != "uniform":
        raise ValueError(f"importance = {importance!r}: only 'uniform' is implemented")
    import trimesh

    seed_even, seed_top = rng.integers(0, 2**32 - 1, size=2)
    sample_log = logging.getLogger("trimesh.sample")
    level = sample_log.level
    sample_log.setLevel(logging.ERROR)  # the shortfall warning is handled below
    try:
        points, faces = trimesh.sample.sample_surface_even(mesh, n_pois, seed=int(seed_even))
    finally:
        sample_log.setLevel(level)
    points, faces = np.asarray(points)[:n_pois], np.asarray(faces)[:n_pois]
    shortfall = n_pois - len(points)
    if shortfall > 0:
        extra_pts, extra_faces = trimesh.sample.sample_surface(mesh, shortfall, seed=int(seed_top))
        points = np.vstack([points.reshape(-1, 3), extra_pts])
        faces = np.concatenate([faces.astype(np.int64), np.asarray(extra_faces, dtype=np.int64)])
    faces = faces.astype(np.int64)
    return Pois(
        pos_body_m=np.ascontiguousarray(points, dtype=np.float64),
        normal_body=np.ascontiguousarray(mesh.face_normals[faces], dtype=np.float64),
        importance=np.ones(n_pois, dtype=np.float64),
        face_index=faces,
    )
