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
    facing_image_cap,
    fibonacci_directions,
    poi_increment_cap,
    poi_increment_violation,
    window_claim_bounds,
    window_image_cap,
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
    assert not count_violation(300, 3, 300.0) and count_violation(301, 3, 300.0)
    assert not count_violation(5, 0, 0.0)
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


def _cube_pois(per_face: int = 9) -> tuple[np.ndarray, np.ndarray]:
    """A unit cube's POIs: a 3x3 grid on each face (target body frame), and their normals."""
    g = np.linspace(-1.0 / 3.0, 1.0 / 3.0, 3)
    pos, nrm = [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            for u in g:
                for v in g:
                    p = np.zeros(3)
                    p[axis] = 0.5 * sign
                    p[(axis + 1) % 3], p[(axis + 2) % 3] = u, v
                    pos.append(p)
                    n = np.zeros(3)
                    n[axis] = sign
                    nrm.append(n)
    return np.array(pos), np.array(nrm)


def test_the_facing_cap_of_a_cube_seen_face_on_is_one_face() -> None:
    pos, nrm = _cube_pois()
    far = np.array([[100.0, 0.0, 0.0]])
    inc = math.radians(60.0)
    assert facing_image_cap(far, pos, nrm, inc, 500.0, 0.0).tolist() == [9]
    # out of range: nothing; from the corner direction, the three faces it sees
    assert facing_image_cap(far, pos, nrm, inc, 50.0, 0.0).tolist() == [0]
    corner = np.array([[60.0, 60.0, 60.0]])
    assert facing_image_cap(corner, pos, nrm, inc, 500.0, 0.0).tolist() == [27]
    # a margin as large as the range admits every direction: every POI in range
    assert facing_image_cap(far, pos, nrm, inc, 500.0, 200.0).tolist() == [54]


def test_the_facing_cap_bounds_every_camera_within_the_margin() -> None:
    """Brute force: cameras anywhere within the margin of the planned position, any attitude,
    never face more POIs than the cap (visibility tests 1 and 3; the cone and occlusion only
    lower the count)."""
    rng = np.random.default_rng(3)
    normals = rng.normal(size=(400, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pos = rng.normal(scale=1.0, size=(400, 3))
    inc, reach, margin = math.radians(60.0), 12.0, 1.5
    for _ in range(200):
        plan = rng.normal(size=3)
        plan *= rng.uniform(3.0, 15.0) / np.linalg.norm(plan)
        cap = int(facing_image_cap(plan[None, :], pos, normals, inc, reach, margin)[0])
        for _ in range(10):
            step = rng.normal(size=3)
            c = plan + step / np.linalg.norm(step) * rng.uniform(0.0, margin)
            to_cam = c - pos
            d = np.linalg.norm(to_cam, axis=1)
            facing = np.einsum("ij,ij->i", normals, to_cam) >= math.cos(inc) * d
            assert int((facing & (d <= reach)).sum()) <= cap
    caps = facing_image_cap(np.array([[5.0, 0, 0], [0, 9.0, 0]]), pos, normals, inc, reach, 0.0)
    assert window_image_cap(caps, 10) == float(np.minimum(caps, 10).sum())


def test_a_count_liar_far_below_the_cone_cap_is_proven_from_its_pose(tmp_path) -> None:
    """Agent 1 of the short scenario images ~30 % of the cone cap per tick (it escaped the
    pose-free cap at x3); from its pose its facing cap is about what it sees, so a x1.2 count
    liar is proven."""
    liar = FaultSpec(
        agent=1,
        type="spurious_report",
        start_s=60.0,
        duration_s=math.inf,
        magnitude=1.2,
        mode="counts",
    )
    assert _alarms((liar,), "geometry", tmp_path) == [(1, "spurious_report", ["count_claim"])]


def test_the_range_bounds_hold_for_any_images_of_cameras_within_the_margin() -> None:
    """Brute force: cameras within the margin of each planned tick position, any images they
    could face (each POI at most once a tick): the range sum never falls below the floor, the
    ``1 / d^2`` sum never exceeds the ceiling, and a x1.5 consistent lie of the same images
    (ranges / sqrt(1.5)) breaks the floor once the target is small against the range."""
    rng = np.random.default_rng(4)
    normals = rng.normal(size=(300, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    pos = rng.normal(scale=1.0, size=(300, 3))
    inc, reach, margin = math.radians(70.0), 200.0, 1.0
    for trial in range(40):
        base = rng.normal(size=3)
        base *= (6.0 if trial % 2 else 40.0) / np.linalg.norm(base)
        plan = base + rng.normal(scale=0.5, size=(5, 3))  # five ticks
        truth = plan + rng.normal(size=(5, 3)) * (margin / 2.0 / math.sqrt(3.0))
        ranges: list[np.ndarray] = []
        for c in truth:
            to_cam = c - pos
            d = np.linalg.norm(to_cam, axis=1)
            ok = (np.einsum("ij,ij->i", normals, to_cam) >= math.cos(inc) * d) & (d <= reach)
            pick = rng.random(ok.sum()) < rng.uniform(0.3, 1.0)  # some of what it faces
            ranges.append(d[ok][pick])
        r = np.concatenate(ranges)
        b = window_claim_bounds(plan, pos, normals, inc, reach, margin, 10_000, r.size)
        assert r.size <= b.image_cap
        assert r.sum() >= b.range_sum_floor_m
        assert (1.0 / r**2).sum() <= b.inv_range_sq_ceiling
        if trial % 2 == 0:  # 40 m from a ~2 m target: the lie is proven
            assert r.sum() / math.sqrt(1.5) < b.range_sum_floor_m


def test_a_consistent_liar_is_proven_by_its_range_sums(tmp_path) -> None:
    """A x1.5 consistent liar of the short scenario (its rows, gains and ranges all agree with
    its H_i, below the per-POI cap's allowance) claims images closer than any camera within its
    position margin could take them."""
    liar = FaultSpec(
        agent=1,
        type="spurious_report",
        start_s=60.0,
        duration_s=math.inf,
        magnitude=1.5,
        mode="consistent",
    )
    (alarm,) = _alarms((liar,), "geometry", tmp_path)
    assert alarm[:2] == (1, "spurious_report")
    assert {"range_sum_claim", "inv_range_sq_claim"} & set(alarm[2])
