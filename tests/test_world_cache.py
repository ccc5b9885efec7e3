"""The launcher's world file: the same world as building it, and never another scenario's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm_fdir.inspection.world import build_world
from swarm_fdir.scenario import load_scenario
from swarm_fdir.scenario.views import world_spec
from swarm_fdir.wire import worldcache as world_mod
from swarm_fdir.wire.worldcache import (
    WORLD_CACHE_ENV,
    cached_world,
    load_world,
    save_world,
    world_for,
    world_key,
)
from tests.e2e_util import SHORT


@pytest.fixture
def scenario():
    return load_scenario(SHORT).public()


def test_a_loaded_world_is_the_built_one(scenario, tmp_path) -> None:
    built = build_world(world_spec(scenario))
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
    save_world(world_for(scenario), path, key)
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
        assert world_for(changed).pois.count == changed.target.n_pois
    monkeypatch.setenv(WORLD_CACHE_ENV, str(tmp_path / "missing.npz"))
    assert cached_world(scenario) is None
    path.write_bytes(b"garbage")
    monkeypatch.setattr(world_mod, "_LOADED", {})
    monkeypatch.setenv(WORLD_CACHE_ENV, str(path))
    assert cached_world(scenario) is None


def test_a_stored_world_takes_the_loading_scenario_s_orbit(scenario, tmp_path, monkeypatch):
    """The file holds the mesh and POIs only: the mean motion and PROs are the scenario's own,
    also when one process loads the file for two scenarios that differ only in the orbit."""
    path = tmp_path / "w.npz"
    save_world(world_for(scenario), path, world_key(scenario) or "")
    monkeypatch.setattr(world_mod, "_LOADED", {})
    monkeypatch.setenv(WORLD_CACHE_ENV, str(path))
    higher = dataclasses.replace(
        scenario,
        orbit=dataclasses.replace(scenario.orbit, altitude_m=scenario.orbit.altitude_m * 2),
    )
    assert world_key(higher) == world_key(scenario)  # the same stored arrays
    first, second = cached_world(scenario), cached_world(higher)
    assert first is not None and second is not None
    assert first.n_rad_s == scenario.orbit.mean_motion_rad_s
    assert second.n_rad_s == higher.orbit.mean_motion_rad_s != first.n_rad_s


def test_the_pure_model_reads_no_environment_and_writes_no_file() -> None:
    """``inspection`` only reads the mesh: the world file and its variable live in wire (the
    import contract forbids ``os``/``tempfile``/``shutil``; calls through numpy are checked here)."""
    from pathlib import Path

    import swarm_fdir.inspection as model

    for source in sorted(Path(model.__file__).parent.glob("*.py")):
        # reading the mesh is the model's one file access (the STL header check opens it "rb")
        text = source.read_text().replace('.open("rb")', "")
        for call in (
            "np.save",
            "np.load",
            "environ",
            "getenv",
            "open(",
            "write_bytes",
            "write_text",
        ):
            assert call not in text, (source.name, call)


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
