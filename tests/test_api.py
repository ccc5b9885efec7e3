"""The public Python API: load with overrides, override a loaded scenario, run it (in-process
and as real processes over Zenoh) and get summary, events and paths back."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import swarm_fdir
from swarm_fdir.app.outputs import comparable

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "scenarios" / "short.toml"


def test_load_with_overrides_in_file_units() -> None:
    s = swarm_fdir.load_scenario(
        SHORT, overrides={"sensor.fov_half_angle_deg": 15.0, "comms.drop_probability": 0.25}
    )
    assert math.isclose(s.sensor.fov_half_angle_rad, math.radians(15.0))
    assert s.comms.drop_probability == 0.25


def test_a_bad_override_names_the_key() -> None:
    with pytest.raises(swarm_fdir.ScenarioError) as info:
        swarm_fdir.load_scenario(SHORT, overrides={"comms.drop_probability": 1.5})
    assert "comms.drop_probability" in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(swarm_fdir.ScenarioError, match="sensor.fov_deg"):
        swarm_fdir.load_scenario(SHORT, overrides={"sensor.fov_deg": 15.0})


def test_override_replaces_dataclass_fields_and_revalidates() -> None:
    s = swarm_fdir.load_scenario(SHORT)
    t = swarm_fdir.override(s, {"seed": 11, "comms.drop_probability": 0.1})
    assert (t.seed, t.comms.drop_probability) == (11, 0.1) and s.seed == 7
    with pytest.raises(swarm_fdir.ScenarioError, match="comms.nope"):
        swarm_fdir.override(s, {"comms.nope": 1})
    with pytest.raises(swarm_fdir.ScenarioError, match="agents.count"):
        swarm_fdir.override(s, {"agents.count": 2})  # the PROs no longer match: caught


def test_a_bad_out_raises_before_anything_starts(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(ValueError, match="out="):  # the API's words, not the CLI's --out
        swarm_fdir.run(SHORT, out=blocker / "sub", in_process=True, no_viz=True)


@pytest.mark.slow
def test_an_in_memory_scenario_runs_as_processes_like_in_process(tmp_path: Path) -> None:
    """A scenario built in Python (never written by the user) runs as real processes: the
    launcher ships it resolved to the children, and the results equal the in-process run's."""
    s = swarm_fdir.override(
        swarm_fdir.load_scenario(SHORT, overrides={"time.duration_s": 120.0}),
        {"seed": 5, "comms.drop_probability": 0.2},
    )
    a = swarm_fdir.run(s, out=tmp_path / "a", in_process=True, no_viz=True)
    b = swarm_fdir.run(s, out=tmp_path / "b", no_viz=True)
    assert a.ok and b.ok, (a.summary.get("process_errors"), b.summary.get("process_errors"))
    assert b.summary["mode"] == "processes" and a.summary["mode"] == "in_process"
    assert b.summary["seed"] == 5 and b.summary["ticks"] == 120
    assert comparable(a.summary) == comparable(b.summary)
    assert a.events == b.events
    assert (tmp_path / "b" / "parts" / "scenario.json").is_file()
