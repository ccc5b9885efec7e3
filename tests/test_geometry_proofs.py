"""Proven liars (issue 36): the camera-cone image cap and the per-POI information cap
(``ground.sharecheck``), and the detector's use of them with ``fdir.claim_proofs = "geometry"``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.ground.sharecheck import (
    cone_image_cap,
    count_violation,
    fibonacci_directions,
    poi_increment_cap,
    poi_increment_violation,
)
from swarm_fdir.scenario import FaultSpec, load_scenario
from tests.e2e_util import SHORT


def test_the_lattice_covers_the_sphere_within_its_radius() -> None:
    dirs, cover = fibonacci_directions(4096)
    probe = np.random.default_rng(1).normal(size=(20_000, 3))
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    nearest = np.arccos(np.clip((probe @ dirs.T).max(axis=1), -1.0, 1.0))
    assert nearest.max() < cover


def test_a_cube_image_holds_the_faces_one_direction_can_face() -> None:
    faces = np.repeat(np.vstack([np.eye(3), -np.eye(3)]), 10, axis=0)  # 10 POIs per face
    # fov + incidence (+ the lattice's margin) below 45 deg: one face at a time
    assert cone_image_cap(faces, math.radians(10.0), math.radians(30.0)) == 10
    # above 54.7 deg: three faces from a corner direction, never a fourth below 90 deg
    assert cone_image_cap(faces, math.radians(10.0), math.radians(75.0)) == 30


def test_the_cone_cap_bounds_every_image_the_sim_takes() -> None:
    """Brute force over random cameras: no image from any pose beats the cap (tests 1-3 of
    ``inspection.visibility``, occlusion ignored, which only lowers the count)."""
    rng = np.random.default_rng(2)
    normals = rng.normal(size=(300, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pos = rng.normal(scale=1.0, size=(300, 3))
    fov, inc = math.radians(30.0), math.radians(60.0)
    cap = cone_image_cap(normals, fov, inc)
    best = 0
    for _ in range(2000):
        c = rng.normal(size=3)
        c *= rng.uniform(2.0, 20.0) / np.linalg.norm(c)
        b = -c / np.linalg.norm(c) + rng.normal(scale=0.1, size=3)
        b /= np.linalg.norm(b)
        los = pos - c
        d = np.linalg.norm(los, axis=1)
        in_cone = los @ b >= math.cos(fov) * d
        facing = np.einsum("ij,ij->i", normals, -los) >= math.cos(inc) * d
        best = max(best, int((in_cone & facing).sum()))
    assert 0 < best <= cap


def test_count_and_poi_caps() -> None:
    assert not count_violation(300, 3, 100) and count_violation(301, 3, 100)
    assert not count_violation(5, 0, 100)
    cap = poi_increment_cap(10, 1.0, 1e-4, 50.0, 0.0)
    assert cap == pytest.approx(10 / (1e-4 * 2500))
    assert poi_increment_cap(10, 1.0, 1e-4, 50.0, 0.05) == pytest.approx(cap * math.exp(0.6))
    assert poi_increment_cap(10, 1.0, 1e-4, -1.0, 0.0) == math.inf
    before = np.zeros(4)
    assert poi_increment_violation(before, np.array([0.0, cap, 1.0, 0.0]), cap) is None
    assert poi_increment_violation(before, np.array([0.0, 1.0, 1.01 * cap, 0.0]), cap) == (
        2,
        pytest.approx(1.01 * cap),
    )


def _alarms(faults: tuple[FaultSpec, ...], proofs: str, tmp_path) -> list[tuple[int, str, list]]:
    s = load_scenario(SHORT, overrides={"fdir.claim_proofs": proofs, "time.duration_s": 180.0})
    r = run_in_process(dataclasses.replace(s, faults=faults), tmp_path)
    det = r.cores["ground"].detector  # type: ignore[attr-defined]
    return [
        (i, a["type"], sorted(k for k in a["features"] if k.endswith("_claim")))
        for i, st in enumerate(det.state)
        for a in st.alarms
    ]


def test_a_count_liar_is_proven_only_with_the_geometry_proofs(tmp_path) -> None:
    liar = FaultSpec(
        agent=0,
        type="spurious_report",
        start_s=60.0,
        duration_s=math.inf,
        magnitude=3.0,
        mode="counts",
    )
    assert _alarms((liar,), "share", tmp_path / "a") == []
    assert _alarms((liar,), "geometry", tmp_path / "b") == [(0, "spurious_report", ["count_claim"])]


def test_healthy_run_has_no_proof_with_the_geometry_proofs(tmp_path) -> None:
    assert _alarms((), "geometry", tmp_path) == []
