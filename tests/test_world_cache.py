"""The launcher's world file: the same world as building it, and never another scenario's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm_fdir.inspection import world as world_mod
from swarm_fdir.inspection.world import (
    WORLD_CACHE_ENV,
    build_world,
    cached_world,
    load_world,
    save_world,
    world_key,
)
from swarm_fdir.scenario import load_scenario
from tests.e2e_util import SHORT


@pytest.fixture
def scenario():
    return load_scenario(SHORT).public()


def test_a_loaded_world_is_the_built_one(scenario, tmp_path) -> None:
    built = build_world(scenario)
    key = world_key(scenario)
    assert key is not None
    save_world(built, tmp_path / "w.npz", key)
    loaded = load_world(scenario, tmp_path / "w.npz", key)
    assert loaded is not None
    for name in ("pos_body_m", "normal_body", "importance", "face_index"):
        assert np.array_equal(getattr(loaded.pois, name), getattr(built.pois, name))
    assert loaded.poi_check is not None and built.poi_check is not None
    assert loaded.poi_check.as_dict() == built.poi_check.as_dict()
    assert np.array_equal(loaded.poi_check.mask, built.poi_check.mask)
    assert np.array_equal(loaded.mesh.bounds, built.mesh.bounds)
    assert len(loaded.mesh.copy().faces) == len(built.mesh.faces)  # the recording's copy
    pos = built.planned_positions_lvlh_m(100.0)
    a, b = built.visibility.query(pos, -pos), loaded.visibility.query(pos, -pos)
    assert np.array_equal(a.visible, b.visible) and np.array_equal(a.range_m, b.range_m)
    assert a.visible.any()


def test_another_scenario_never_uses_the_file(scenario, tmp_path, monkeypatch) -> None:
    path = tmp_path / "w.npz"
    key = world_key(scenario)
    assert key is not None
    save_world(build_world(scenario), path, key)
    monkeypatch.setattr(world_mod, "_LOADED", {})
    monkeypatch.setenv(WORLD_CACHE_ENV, str(path))
    assert cached_world(scenario) is not None
    other = dataclasses.replace(
        scenario, target=dataclasses.replace(scenario.target, n_pois=scenario.target.n_pois + 1)
    )
    reseeded = dataclasses.replace(scenario, seed=scenario.seed + 1)
    for changed in (other, reseeded):
        assert world_key(changed) != key
        assert cached_world(changed) is None  # built instead: its own POIs
        assert build_world(changed).pois.count == changed.target.n_pois
    monkeypatch.setenv(WORLD_CACHE_ENV, str(tmp_path / "missing.npz"))
    assert cached_world(scenario) is None
    path.write_bytes(b"garbage")
    monkeypatch.setattr(world_mod, "_LOADED", {})
    monkeypatch.setenv(WORLD_CACHE_ENV, str(path))
    assert cached_world(scenario) is None


def test_the_key_covers_a_mesh_file_s_bytes(scenario, tmp_path) -> None:
    import trimesh

    stl = tmp_path / "t.stl"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(stl)
    on_file = dataclasses.replace(
        scenario, target=dataclasses.replace(scenario.target, mesh=str(stl))
    )
    key = world_key(on_file)
    trimesh.creation.box(extents=(1.0, 2.0, 1.0)).export(stl)
    assert world_key(on_file) not in (None, key)
    stl.unlink()
    assert world_key(on_file) is None
