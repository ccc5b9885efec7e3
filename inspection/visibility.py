"""Camera model and POI visibility with self-occlusion by ray casting (paper eq. "variance_function").

A POI ``s`` is seen from camera ``c``, boresight ``b``, when (docs/design.md#information-model):
  1. in range: ``|s - c| <= max_range_m``;
  2. in the cone: ``angle(b, s - c) <= fov_half_angle_rad``;
  3. facing within the incidence limit: ``angle(n(s), c - s) <= max_incidence_rad``;
  4. not occluded: the segment from ``s`` (offset along its normal) to ``c`` hits no triangle.

Tests 1-3 are cheap and vectorised; only the survivors are ray-cast, all cameras in one embree call
with the segment length as the ray's far limit (so nothing behind the camera occludes, which
matters on concave targets). Frame: the target body frame (= LVLH, docs/design.md#frames-and-units).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

try:  # embree is a hard requirement: trimesh's pure-Python fallback is ~1000x slower.
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh
except ImportError as exc:  # pragma: no cover - exercised only on broken installs
    raise ImportError(
        "embreex is required for ray-cast visibility (pip install embreex); "
        "trimesh's pure-Python ray fallback is too slow to use"
    ) from exc

from swarm_fdir.inspection.target import MeshArrays, Pois

if TYPE_CHECKING:
    import trimesh

RAY_OFFSET_M = 1.0e-4
"""Ray origins start this far out along the POI normal so a POI does not hit its own face."""


@dataclass(frozen=True, kw_only=True)
class CameraModel:
    """A cone camera: half-angle field of view, maximum range, maximum incidence angle.

    Raises ValueError naming the field when a value is out of range.
    """

    fov_half_angle_rad: float
    max_range_m: float
    max_incidence_rad: float

    def __post_init__(self) -> None:
        _require(
            0.0 < self.fov_half_angle_rad < math.pi / 2,
            "fov_half_angle_rad",
            self.fov_half_angle_rad,
            "in (0, pi/2): the full field of view must be below 180 deg",
        )
        _require(
            0.0 < self.max_range_m < math.inf, "max_range_m", self.max_range_m, "finite and > 0"
        )
        _require(
            0.0 < self.max_incidence_rad <= math.pi / 2,
            "max_incidence_rad",
            self.max_incidence_rad,
            "in (0, pi/2]",
        )


def _require(ok: bool, name: str, value: object, allowed: str) -> None:
    """Raise ``ValueError('name = value: must be allowed')`` unless ``ok`` (NaN fails every test)."""
    if not ok:
        raise ValueError(f"{name} = {value!r}: must be {allowed}")


def check_finite_array(name: str, array: np.ndarray, shape_tail: tuple[int, ...]) -> np.ndarray:
    """Return ``array`` as float64 with trailing shape ``shape_tail``; raise on NaN/inf or shape."""
    arr = np.asarray(array, dtype=np.float64)
    if arr.shape[arr.ndim - len(shape_tail) :] != shape_tail:
        raise ValueError(
            f"{name}: shape {arr.shape}, expected (..., {', '.join(map(str, shape_tail))})"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or inf")
    return arr


def _unit_axes(boresight: np.ndarray) -> np.ndarray:
    """(C, 3) unit boresights from (C, 3) or (3,) directions; raise on NaN/inf or zero length."""
    axis = check_finite_array("boresight", boresight, (3,)).reshape(-1, 3)
    norm = np.sqrt(np.einsum("ck,ck->c", axis, axis))[:, None]
    if (norm < 1e-12).any():
        raise ValueError("boresight: zero-length direction")
    return axis / norm


@dataclass(frozen=True)
class Visibility:
    """Result of a visibility query for C cameras and M POIs.

    Attributes:
        visible: (C, M) bool, POI m visible from camera c.
        range_m: (C, M) distance camera-POI in metres (computed for every pair).
    """

    visible: np.ndarray
    range_m: np.ndarray


class VisibilityModel:
    """Vectorised visibility of a fixed set of POIs on a fixed target mesh.

    Builds the embree scene once; ``query`` is then called per tick with the camera poses.
    """

    def __init__(self, mesh: trimesh.Trimesh | MeshArrays, pois: Pois, camera: CameraModel) -> None:
        """``mesh``: a ``trimesh.Trimesh`` or anything with its ``vertices`` and ``faces``
        (``inspection.target.MeshArrays``)."""
        self.camera = camera
        self.pois = pois
        self._scene = rtcore_scene.EmbreeScene()
        TriangleMesh(
            scene=self._scene,
            vertices=np.ascontiguousarray(mesh.vertices, dtype=np.float32),
            indices=np.ascontiguousarray(mesh.faces, dtype=np.int32),
        )
        self._origin_m = pois.pos_body_m + RAY_OFFSET_M * pois.normal_body
        self._origin32 = np.ascontiguousarray(self._origin_m, dtype=np.float32)
        self._cos_fov = math.cos(camera.fov_half_angle_rad)
        self._cos_inc = math.cos(camera.max_incidence_rad)
        # Per-POI constants of the expanded dot products (see ``_geometry``): (3, M) layouts.
        self._pos_t = np.ascontiguousarray(pois.pos_body_m.T)
        self._normal_t = np.ascontiguousarray(pois.normal_body.T)
        self._pos_sq = np.einsum("mk,mk->m", pois.pos_body_m, pois.pos_body_m)
        self._normal_dot_pos = np.einsum("mk,mk->m", pois.normal_body, pois.pos_body_m)

    def _geometry(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(range_m, safe_range_m)`` (C, M) from camera positions ``pos`` (C, 3).

        Computed without the (C, M, 3) camera-to-POI vectors: ``|s - c|^2 = |s|^2 - 2 s.c + |c|^2``
        with the per-POI ``|s|^2`` precomputed (the rounding differs from the direct form by
        ~1e-16 relative at inspection ranges; clipped at 0). The dot products are per-element sums
        (``einsum`` without BLAS), so a camera's row does not depend on how many cameras are
        queried together.
        """
        range_sq = self._pos_sq - 2.0 * np.einsum("ck,km->cm", pos, self._pos_t)
        range_sq += np.einsum("ck,ck->c", pos, pos)[:, None]
        range_m = np.sqrt(np.maximum(range_sq, 0.0, out=range_sq), out=range_sq)
        return range_m, np.maximum(range_m, 1e-12)

    def _in_cone(self, pos: np.ndarray, axis: np.ndarray, safe_range: np.ndarray) -> np.ndarray:
        """(C, M) cone test ``b.(s - c) >= cos(fov) |s - c|`` for unit boresights ``axis`` (C, 3)."""
        along = np.einsum("ck,km->cm", axis, self._pos_t)
        along -= np.einsum("ck,ck->c", axis, pos)[:, None]
        return along >= self._cos_fov * safe_range

    def query(self, pos_m: np.ndarray, boresight: np.ndarray | None) -> Visibility:
        """Visibility of every POI from C cameras.

        Args:
            pos_m: (C, 3) or (3,) camera positions, body frame, metres.
            boresight: (C, 3) or (3,) boresight directions (normalised here), or ``None`` to skip
                the cone test: "could be seen with some pointing" (used by the pointing policy).

        Returns:
            Visibility with (C, M) arrays (C = 1 for a single (3,) camera).
        """
        pos = check_finite_array("camera position pos_m", pos_m, (3,)).reshape(-1, 3)
        range_m, safe_range = self._geometry(pos)
        # facing * range = n.(c - s) = n.c - n.s
        facing_range = np.einsum("ck,km->cm", pos, self._normal_t)
        facing_range -= self._normal_dot_pos
        candidate = range_m <= self.camera.max_range_m
        candidate &= facing_range >= self._cos_inc * safe_range
        candidate &= facing_range > 0
        if boresight is not None:
            candidate &= self._in_cone(pos, _unit_axes(boresight), safe_range)
        flat = np.flatnonzero(candidate)
        if flat.size:
            cam_idx, poi_idx = np.divmod(flat, candidate.shape[1])
            cam_pos = np.take(pos, cam_idx, axis=0)
            candidate.ravel()[flat] = ~self._occluded(cam_pos, poi_idx)
        return Visibility(visible=candidate, range_m=range_m)

    def cone(self, pos_m: np.ndarray, boresight: np.ndarray) -> Visibility:
        """Only the cone test (no range, incidence or occlusion): (C, M) in-cone mask and ranges.

        ``query(pos, b).visible == query(pos, None).visible & cone(pos, b).visible`` exactly (the
        same ``_geometry`` and ``_in_cone``), so a caller that holds the pointing candidates of a
        position (``query(pos, None)``) gets the visibility of any number of boresights from there
        without casting a ray.
        """
        pos = check_finite_array("camera position pos_m", pos_m, (3,)).reshape(-1, 3)
        range_m, safe_range = self._geometry(pos)
        return Visibility(
            visible=self._in_cone(pos, _unit_axes(boresight), safe_range), range_m=range_m
        )

    def cone_fan(self, pos_m: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cone test for S boresights per camera position, sharing the geometry.

        Args:
            pos_m: (C, 3) camera positions.
            axes: (C, S, 3) boresights (normalised here).

        Returns:
            ``(in_cone (C, S, M), range_m (C, M))``; row ``[c, s]`` equals
            ``cone(pos_m[c], axes[c, s])`` exactly.
        """
        pos = check_finite_array("camera position pos_m", pos_m, (3,)).reshape(-1, 3)
        axes = np.asarray(axes, dtype=np.float64)
        axes = axes / np.maximum(np.linalg.norm(axes, axis=-1, keepdims=True), 1e-12)
        range_m, safe_range = self._geometry(pos)
        along = np.einsum("csk,km->csm", axes, self._pos_t)
        along -= np.einsum("csk,ck->cs", axes, pos)[:, :, None]
        return along >= (self._cos_fov * safe_range)[:, None, :], range_m

    def _occluded(self, cam_pos_m: np.ndarray, poi_idx: np.ndarray) -> np.ndarray:
        """Occlusion of the segments POI (offset) -> camera, one embree call with far limits.

        Ray set-up is in float32, embree's own precision (origins precomputed once).
        """
        origin = np.take(self._origin32, poi_idx, axis=0)  # (faster than fancy indexing)
        seg = cam_pos_m.astype(np.float32) - origin
        length = np.sqrt(np.einsum("rk,rk->r", seg, seg))
        seg /= length[:, None]
        hits = self._scene.run(origin, seg, dists=length, query="OCCLUDED")
        return np.asarray(hits) != -1

    def cast_rays_any(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Raw embree occlusion test for arbitrary rays (benchmarks: the physical limit)."""
        hits = self._scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(directions, dtype=np.float32),
            query="OCCLUDED",
        )
        return np.asarray(hits) != -1
