"""The POI check: POIs on buried or hidden faces are counted, warned about, and left out of H."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

import swarm_fdir
from swarm_fdir.inspection.poi_check import check_pois, sphere_positions
from swarm_fdir.inspection.target import builtin_mesh, sample_pois
from swarm_fdir.inspection.visibility import CameraModel
from swarm_fdir.wire.worldcache import world_for

ROOT = Path(__file__).resolve().parents[1]
CAMERA = CameraModel(fov_half_angle_rad=0.17, max_range_m=250.0, max_incidence_rad=1.31)


def buried_mesh(path: Path) -> Path:
    """A non-watertight union: a 4 m box with a 1 m box inside it (its faces are buried)."""
    outer = trimesh.creation.box(extents=(4.0, 4.0, 4.0))
    inner = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    mesh = trimesh.util.concatenate([outer, inner])
    mesh.export(path)
    return path


def test_sphere_positions_are_deterministic_and_on_the_sphere() -> None:
    a = sphere_positions(100, 50.0, np.array([1.0, 2.0, 3.0]))
    assert np.array_equal(a, sphere_positions(100, 50.0, np.array([1.0, 2.0, 3.0])))
    assert np.allclose(np.linalg.norm(a - [1.0, 2.0, 3.0], axis=1), 50.0)


@pytest.mark.parametrize("name", ["satellite", "cube", "sphere"])
def test_builtin_meshes_have_no_unseeable_poi(name) -> None:
    mesh = builtin_mesh(name)
    pois = sample_pois(mesh, 1000, np.random.default_rng(7))
    assert check_pois(mesh, pois, CAMERA).unseeable == 0


def test_buried_faces_are_counted(tmp_path) -> None:
    mesh = trimesh.load(buried_mesh(tmp_path / "buried.stl"), force="mesh")
    pois = sample_pois(mesh, 600, np.random.default_rng(3))
    check = check_pois(mesh, pois, CAMERA)
    inside = np.all(np.abs(pois.pos_body_m) <= 0.5 + 1e-9, axis=1)  # on the inner box
    assert inside.sum() > 10
    assert np.array_equal(check.mask, inside)
    assert check.unseeable == int(inside.sum())
    line = check.warning()
    assert line is not None and f"{check.unseeable} of 600 POIs can never be seen" in line


def test_a_run_on_a_buried_mesh_warns_counts_and_leaves_them_out_of_h(tmp_path, capsys) -> None:
    scenario_file = tmp_path / "buried.toml"
    text = (ROOT / "scenarios" / "short.toml").read_text()
    buried_mesh(tmp_path / "buried.stl")
    text = text.replace('mesh = "builtin:satellite"', 'mesh = "buried.stl"')
    scenario_file.write_text(text)
    scenario = swarm_fdir.load_scenario(scenario_file, overrides={"time.duration_s": 60.0})
    world = world_for(scenario)
    assert world.poi_check is not None
    n_buried = world.poi_check.unseeable
    assert n_buried > 0 and world.pois.count == 200 - n_buried  # excluded by default
    result = swarm_fdir.run(scenario, out=tmp_path / "run", in_process=True, no_viz=True)
    assert result.summary["poi_check"]["unseeable"] == n_buried
    assert result.summary["poi_check"]["policy"] == "exclude"
    err = capsys.readouterr().err
    assert err.count("POIs can never be seen") == 1
    assert f"{n_buried} of 200 POIs" in err
    kept = swarm_fdir.override(scenario, {"target.unseeable_pois": "keep"})
    assert world_for(kept).pois.count == 200
    # kept, H can never fall below the buried POIs' prior variance
    kept_run = swarm_fdir.run(kept, out=tmp_path / "kept", in_process=True, no_viz=True)
    assert kept_run.summary["global"]["H_final"] >= n_buried * scenario.target.prior_variance
    assert result.summary["global"]["H_final"] < kept_run.summary["global"]["H_final"]


def test_the_scenario_key_is_checked(tmp_path) -> None:
    text = (ROOT / "scenarios" / "short.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(
        text.replace('importance = "uniform"', 'importance = "uniform"\nunseeable_pois = "drop"')
    )
    with pytest.raises(swarm_fdir.ScenarioError, match="target.unseeable_pois"):
        swarm_fdir.load_scenario(bad)
