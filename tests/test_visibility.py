"""Camera visibility: analytic cases on a cube, occlusion by a panel, cone/range/incidence edges."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from swarm_fdir.inspection.target import builtin_satellite, sample_pois
from swarm_fdir.inspection.visibility import CameraModel, VisibilityModel
from tests.conftest import pois_from

WIDE = CameraModel(
    fov_half_angle_rad=math.radians(30), max_range_m=100.0, max_incidence_rad=math.radians(75)
)


def test_cube_from_plus_x_sees_exactly_the_plus_x_face(unit_cube) -> None:
    pois = sample_pois(unit_cube, 600, np.random.default_rng(0))
    vis = VisibilityModel(unit_cube, pois, WIDE).query(
        np.array([10.0, 0, 0]), np.array([-1.0, 0, 0])
    )
    on_plus_x = pois.normal_body[:, 0] > 0.99
    assert on_plus_x.sum() > 50
    assert np.array_equal(vis.visible[0], on_plus_x)


def test_panel_between_camera_and_cube_hides_the_face(unit_cube) -> None:
    panel = trimesh.creation.box(extents=(0.05, 3.0, 3.0))
    panel.apply_translation((3.0, 0.0, 0.0))
    scene_mesh = trimesh.util.concatenate([unit_cube, panel])
    pois = sample_pois(unit_cube, 600, np.random.default_rng(0))  # POIs on the cube only
    vis = VisibilityModel(scene_mesh, pois, WIDE).query(
        np.array([10.0, 0, 0]), np.array([-1.0, 0, 0])
    )
    assert not vis.visible.any()
    # The same camera placed between the panel and the cube sees the whole face again.
    vis2 = VisibilityModel(scene_mesh, pois, WIDE).query(
        np.array([2.0, 0, 0]), np.array([-1.0, 0, 0])
    )
    assert np.array_equal(vis2.visible[0], pois.normal_body[:, 0] > 0.99)


def test_occluder_behind_the_camera_does_not_occlude(unit_cube) -> None:
    wall = trimesh.creation.box(extents=(0.05, 10.0, 10.0))
    wall.apply_translation((20.0, 0.0, 0.0))  # beyond the camera, on the same ray
    pois = pois_from([[0.5, 0.0, 0.0]], [[1.0, 0, 0]])
    model = VisibilityModel(trimesh.util.concatenate([unit_cube, wall]), pois, WIDE)
    assert model.query(np.array([10.0, 0, 0]), np.array([-1.0, 0, 0])).visible[0, 0]


def _rotated(direction: np.ndarray, angle: float) -> np.ndarray:
    """Rotate a vector in the x-y plane by ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * direction[0] - s * direction[1], s * direction[0] + c * direction[1], 0.0])


def test_cone_edge(unit_cube) -> None:
    fov = math.radians(10)
    cam = CameraModel(fov_half_angle_rad=fov, max_range_m=100.0, max_incidence_rad=math.radians(75))
    pois = pois_from([[0.5, 0.0, 0.0]], [[1.0, 0, 0]])
    model = VisibilityModel(unit_cube, pois, cam)
    pos = np.array([10.5, 0.0, 0.0])
    los = np.array([-1.0, 0.0, 0.0])
    assert model.query(pos, _rotated(los, fov - 1e-6)).visible[0, 0]
    assert not model.query(pos, _rotated(los, fov + 1e-6)).visible[0, 0]


def test_range_edge(unit_cube) -> None:
    pois = pois_from([[0.5, 0.0, 0.0]], [[1.0, 0, 0]])
    pos, los = np.array([10.5, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0])
    for max_range, expected in [(10.0 + 1e-6, True), (10.0 - 1e-6, False)]:
        cam = CameraModel(fov_half_angle_rad=0.2, max_range_m=max_range, max_incidence_rad=1.3)
        assert VisibilityModel(unit_cube, pois, cam).query(pos, los).visible[0, 0] == expected


def test_incidence_edge(unit_cube) -> None:
    limit = math.radians(60)
    cam = CameraModel(fov_half_angle_rad=0.3, max_range_m=100.0, max_incidence_rad=limit)
    pois = pois_from([[0.5, 0.0, 0.0]], [[1.0, 0, 0]])
    model = VisibilityModel(unit_cube, pois, cam)
    poi = pois.pos_body_m[0]
    for angle, expected in [(limit - 1e-4, True), (limit + 1e-4, False)]:
        pos = poi + 10.0 * np.array([math.cos(angle), math.sin(angle), 0.0])
        assert model.query(pos, poi - pos).visible[0, 0] == expected


def test_several_cameras_match_single_queries() -> None:
    mesh = builtin_satellite()
    pois = sample_pois(mesh, 1000, np.random.default_rng(3))
    cam = CameraModel(
        fov_half_angle_rad=math.radians(10), max_range_m=250.0, max_incidence_rad=math.radians(75)
    )
    model = VisibilityModel(mesh, pois, cam)
    rng = np.random.default_rng(4)
    pos = rng.normal(size=(5, 3)) * 60
    bore = -pos / np.linalg.norm(pos, axis=1, keepdims=True)
    together = model.query(pos, bore)
    for c in range(5):
        assert np.array_equal(together.visible[c], model.query(pos[c], bore[c]).visible[0])
    assert together.visible.any(axis=1).all()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"max_range_m": -1.0}, "max_range_m"),
        ({"fov_half_angle_rad": math.pi / 2}, "fov_half_angle_rad"),
        ({"fov_half_angle_rad": math.pi}, "fov_half_angle_rad"),
        ({"max_incidence_rad": float("nan")}, "max_incidence_rad"),
    ],
)
def test_bad_camera_raises_naming_the_field(kwargs: dict, field: str) -> None:
    base = {"fov_half_angle_rad": 0.2, "max_range_m": 10.0, "max_incidence_rad": 1.0}
    with pytest.raises(ValueError, match=field):
        CameraModel(**{**base, **kwargs})


def test_nan_pose_raises(unit_cube) -> None:
    model = VisibilityModel(unit_cube, pois_from([[0.5, 0, 0]], [[1.0, 0, 0]]), WIDE)
    with pytest.raises(ValueError, match="pos_m"):
        model.query(np.array([np.nan, 0, 0]), np.array([-1.0, 0, 0]))
    with pytest.raises(ValueError, match="boresight"):
        model.query(np.array([5.0, 0, 0]), np.array([np.nan, 0, 0]))


def test_cone_and_candidates_compose_to_the_full_query() -> None:
    mesh = builtin_satellite()
    pois = sample_pois(mesh, 800, np.random.default_rng(8))
    cam = CameraModel(
        fov_half_angle_rad=math.radians(10), max_range_m=250.0, max_incidence_rad=math.radians(75)
    )
    model = VisibilityModel(mesh, pois, cam)
    rng = np.random.default_rng(9)
    pos = rng.normal(size=(4, 3)) * 40
    bore = -pos / np.linalg.norm(pos, axis=1, keepdims=True) + rng.normal(size=(4, 3)) * 0.05
    full = model.query(pos, bore).visible
    composed = model.query(pos, None).visible & model.cone(pos, bore).visible
    assert np.array_equal(full, composed) and full.any()


def test_cone_fan_matches_cone_per_axis() -> None:
    mesh = builtin_satellite()
    pois = sample_pois(mesh, 300, np.random.default_rng(2))
    cam = CameraModel(
        fov_half_angle_rad=math.radians(10), max_range_m=250.0, max_incidence_rad=math.radians(75)
    )
    model = VisibilityModel(mesh, pois, cam)
    rng = np.random.default_rng(3)
    pos = rng.normal(size=(3, 3)) * 40
    axes = -pos[:, None, :] + rng.normal(size=(3, 4, 3)) * 5
    fan, rng_m = model.cone_fan(pos, axes)
    for c in range(3):
        for s in range(4):
            single = model.cone(pos[c], axes[c, s])
            assert np.array_equal(fan[c, s], single.visible[0])
            assert np.allclose(rng_m[c], single.range_m[0])


def test_expanded_geometry_matches_the_direct_vectors() -> None:
    """The kernel's ``|s|^2 - 2 s.c + |c|^2`` ranges and its facing/cone tests agree with the
    direct camera-to-POI vectors (to 1e-12 relative), so culling decides like the textbook form."""
    mesh = builtin_satellite()
    pois = sample_pois(mesh, 500, np.random.default_rng(4))
    cam = CameraModel(
        fov_half_angle_rad=math.radians(10), max_range_m=250.0, max_incidence_rad=math.radians(75)
    )
    model = VisibilityModel(mesh, pois, cam)
    rng = np.random.default_rng(5)
    pos = rng.normal(size=(6, 3)) * 80
    bore = -pos / np.linalg.norm(pos, axis=1, keepdims=True) + rng.normal(size=(6, 3)) * 0.05
    rel = pois.pos_body_m[None] - pos[:, None]
    direct_range = np.linalg.norm(rel, axis=2)
    res = model.query(pos, bore)
    assert np.allclose(res.range_m, direct_range, rtol=1e-12, atol=0)
    unit = bore / np.linalg.norm(bore, axis=1, keepdims=True)
    in_cone = np.einsum("cmk,ck->cm", rel, unit) >= math.cos(cam.fov_half_angle_rad) * direct_range
    facing = -np.einsum("cmk,mk->cm", rel, pois.normal_body) / direct_range
    candidate = (direct_range <= cam.max_range_m) & (facing >= math.cos(cam.max_incidence_rad))
    # visible implies every cheap test passes; and it is exactly the composed query
    assert not (res.visible & ~(candidate & in_cone)).any() and res.visible.any()
    assert np.array_equal(model.cone(pos, bore).visible, in_cone)


def test_candidate_refresh_is_a_period_of_mission_time() -> None:
    """Pointing candidates age by seconds, not ticks: 10 ticks at 1 s, 2 at 5 s, every tick at
    30 s (a 5 s tick with a 10-tick period left the ground's shadow a 50 s old occlusion mask)."""
    from swarm_fdir.inspection.pointing import (
        CANDIDATE_REFRESH_S,
        CandidateCache,
        candidate_refresh_ticks,
    )

    assert candidate_refresh_ticks(1.0) == 10
    assert candidate_refresh_ticks(5.0) == 2
    assert candidate_refresh_ticks(0.5) == 20
    assert candidate_refresh_ticks(30.0) == 1
    for dt_s in (0.5, 1.0, 2.0, 5.0):
        assert candidate_refresh_ticks(dt_s) * dt_s <= CANDIDATE_REFRESH_S * 1.25
    with pytest.raises(ValueError, match="dt_s"):
        candidate_refresh_ticks(0.0)

    class Counting:
        calls = 0

        def query(self, pos, _axes):
            Counting.calls += 1
            return type("V", (), {"visible": np.ones((len(pos), 3), dtype=bool)})()

    cache = CandidateCache(Counting(), candidate_refresh_ticks(5.0))
    for tick in range(10):
        cache.get(np.zeros((1, 3)), tick)
    assert Counting.calls == 5  # ticks 0, 2, 4, 6, 8
