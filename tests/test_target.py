"""Target meshes and POI sampling."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from swarm_fdir.inspection.target import TargetError, builtin_satellite, load_mesh, sample_pois


def test_builtin_satellite_dimensions() -> None:
    mesh = builtin_satellite()
    extents = mesh.bounds[1] - mesh.bounds[0]
    assert extents[1] == pytest.approx(14.0)  # panel span along y
    assert extents[0] == pytest.approx(2.0) and extents[2] == pytest.approx(3.0)  # the bus


@pytest.mark.parametrize("n", [1, 7, 500, 2000])
def test_sample_pois_exact_count_with_unit_normals(n: int) -> None:
    pois = sample_pois(builtin_satellite(), n, np.random.default_rng(1))
    assert pois.count == n
    assert np.allclose(np.linalg.norm(pois.normal_body, axis=1), 1.0)
    assert np.all(pois.importance == 1.0)


def test_sample_pois_deterministic_and_seed_sensitive() -> None:
    mesh = builtin_satellite()
    a = sample_pois(mesh, 300, np.random.default_rng(5))
    b = sample_pois(mesh, 300, np.random.default_rng(5))
    c = sample_pois(mesh, 300, np.random.default_rng(6))
    assert np.array_equal(a.pos_body_m, b.pos_body_m)
    assert not np.array_equal(a.pos_body_m, c.pos_body_m)


def test_pois_lie_on_the_surface() -> None:
    mesh = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    pois = sample_pois(mesh, 400, np.random.default_rng(2))
    assert np.allclose(np.max(np.abs(pois.pos_body_m), axis=1), 0.5)


def test_sample_pois_rejects_bad_count() -> None:
    with pytest.raises(ValueError, match="n_pois"):
        sample_pois(builtin_satellite(), 0, np.random.default_rng(0))


@pytest.mark.parametrize("suffix", [".stl", ".obj", ".ply", ".glb"])
def test_load_mesh_formats(tmp_path, suffix: str) -> None:
    path = tmp_path / f"box{suffix}"
    trimesh.creation.box(extents=(1.0, 2.0, 3.0)).export(path)
    mesh = load_mesh(path)
    assert mesh.area == pytest.approx(22.0)


def test_load_mesh_errors_name_the_file(tmp_path) -> None:
    with pytest.raises(TargetError, match="nothere.stl"):
        load_mesh(tmp_path / "nothere.stl")
    bad = tmp_path / "garbage.stl"
    bad.write_bytes(b"\x00\x01 not a mesh at all")
    with pytest.raises(TargetError, match="garbage.stl"):
        load_mesh(bad)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(TargetError, match="empty.obj"):
        load_mesh(empty)
    with pytest.raises(TargetError, match="builtin"):
        load_mesh("builtin:nosuch")
