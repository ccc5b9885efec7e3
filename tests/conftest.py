"""Shared fixtures: small meshes and POI sets."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from swarm_fdir.inspection.target import Pois


def pois_from(points: np.ndarray, normals: np.ndarray) -> Pois:
    """A hand-made POI set (unit importance)."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    normals = np.atleast_2d(np.asarray(normals, dtype=float))
    return Pois(
        pos_body_m=points,
        normal_body=normals / np.linalg.norm(normals, axis=1, keepdims=True),
        importance=np.ones(len(points)),
        face_index=np.zeros(len(points), dtype=np.int64),
    )


@pytest.fixture
def unit_cube() -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(1.0, 1.0, 1.0))
