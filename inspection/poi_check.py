"""Which POIs can never be seen: buried or hidden faces of a mesh (a check when a mesh is loaded).

A non-watertight union (a cylinder plus panels, boxes touching one another) puts faces inside the
solid or against another face; POIs sampled there can never be observed, so ``H`` can never fall
below their prior variance and the run looks like a failure. The check casts, with the same
embree visibility the run uses (range, incidence limit, occlusion; no cone: any pointing), from
``N`` camera positions spread evenly on a sphere around the target (a Fibonacci lattice: fixed,
no randomness) and marks the POIs no position sees.

The sphere's radius is the sensor's range less the target's bounding radius (so every POI is in
range from every position), at most ``CHECK_RADIUS_MAX_M``, and at least a tenth of the sensor
range when the target is larger than that. Positions are cast in batches; after a batch that saw
new POIs, the model is rebuilt on the POIs not seen yet, so the cost is a few batches of ``M`` ray
casts plus ``N`` x (the few unseen): ~10-40 ms for ``M = 1000``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from swarm_fdir.inspection.target import Pois
from swarm_fdir.inspection.visibility import CameraModel, VisibilityModel

if TYPE_CHECKING:
    import trimesh

CHECK_POSITIONS = 400
CHECK_RADIUS_MAX_M = 60.0
"""Closer than the sensor range allows, so concave parts are seen as an inspector would."""
CHECK_CELLS = 20_000_000
"""Camera-POI pairs per visibility query (memory bound: a few (C, M) float arrays)."""
POLICIES = ("exclude", "keep")


@dataclass(frozen=True, kw_only=True)
class PoiCheck:
    """Result of :func:`check_pois`.

    Attributes:
        checked: POIs checked (the scenario's ``n_pois``).
        unseeable: how many no camera position can see.
        mask: (checked,) True where a POI can never be seen.
        positions: camera positions cast from.
        radius_m: radius of their sphere.
        policy: ``"exclude"`` (left out of H) or ``"keep"``.
    """

    checked: int
    unseeable: int
    mask: np.ndarray
    positions: int
    radius_m: float
    policy: str

    def as_dict(self) -> dict[str, object]:
        """The ``summary.json`` fragment (no mask)."""
        return {
            "checked": self.checked,
            "unseeable": self.unseeable,
            "policy": self.policy,
            "positions": self.positions,
            "radius_m": round(self.radius_m, 3),
        }

    def warning(self) -> str | None:
        """One warning line, or None when every POI can be seen."""
        return warning_line(self.as_dict()) if self.unseeable else None


def warning_line(check: dict[str, object]) -> str:
    """The one warning line of a check (its ``summary.json`` fragment)."""
    fate = "left out of H" if check["policy"] == "exclude" else "kept in H (H cannot reach 0)"
    return (
        f"warning: {check['unseeable']} of {check['checked']} POIs can never be seen (buried or "
        f"hidden faces of the mesh: none of {check['positions']} camera positions at "
        f"{float(check['radius_m']):.0f} m sees them); {fate} "  # type: ignore[arg-type]
        f'(target.unseeable_pois = "{check["policy"]}")'
    )


def sphere_positions(count: int, radius_m: float, centre: np.ndarray) -> np.ndarray:
    """(count, 3) points spread evenly on a sphere (Fibonacci lattice, deterministic)."""
    k = np.arange(count, dtype=float) + 0.5
    z = 1.0 - 2.0 * k / count
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return centre + radius_m * np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def check_pois(
    mesh: trimesh.Trimesh,
    pois: Pois,
    camera: CameraModel,
    *,
    policy: str = "exclude",
    positions: int = CHECK_POSITIONS,
) -> PoiCheck:
    """Mark the POIs no camera position within range can see (see the module docstring)."""
    if policy not in POLICIES:
        raise ValueError(f"policy = {policy!r}: must be one of {POLICIES}")
    lo, hi = np.asarray(mesh.bounds, dtype=float)
    centre = 0.5 * (lo + hi)
    bound = float(np.max(np.linalg.norm(pois.pos_body_m - centre, axis=1)))
    radius = min(CHECK_RADIUS_MAX_M, camera.max_range_m - bound)
    radius = max(radius, bound + 0.1 * camera.max_range_m, 1e-3)
    radius = min(radius, camera.max_range_m)  # a target larger than the range: check what we can
    cams = sphere_positions(positions, radius, centre)
    seen = np.zeros(pois.count, dtype=bool)
    todo = np.arange(pois.count)  # POIs not seen yet: the model shrinks to them as they are seen
    batch = int(max(1, min(50, CHECK_CELLS // max(pois.count, 1))))
    start = 0
    while start < positions and todo.size:
        sub = drop_pois(pois, np.isin(np.arange(pois.count), todo, invert=True))
        vis = VisibilityModel(mesh, sub, camera)
        while start < positions:
            hit = vis.query(cams[start : start + batch], None).visible.any(axis=0)
            start += batch
            if hit.any():
                seen[todo[hit]] = True
                todo = todo[~hit]
                break
    mask = ~seen
    mask = ~seen
    return PoiCheck(
        checked=pois.count,
        unseeable=int(mask.sum()),
        mask=mask,
        positions=positions,
        radius_m=float(radius),
        policy=policy,
    )


def drop_pois(pois: Pois, mask: np.ndarray) -> Pois:
    """The POIs without those where ``mask`` is True (order kept)."""
    keep = ~np.asarray(mask, dtype=bool)
    return Pois(
        pos_body_m=pois.pos_body_m[keep],
        normal_body=pois.normal_body[keep],
        importance=pois.importance[keep],
        face_index=pois.face_index[keep],
    )
