"""Campaign rows you can open: ``--keep-recordings`` and ``fdir rerun DIR KEY``."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from swarm_fdir.app.campaign import is_failure
from tests.e2e_util import SHORT, fdir


def _campaign(tmp_path) -> str:
    """short.toml cut to 150 s and 100 POIs; a pointing fault on agent 1 at 60 s, too small to
    see (0.001 deg: missed) and nominal (30 deg: found)."""
    path = tmp_path / "rows.toml"
    path.write_text(
        f'name = "rows"\nbase = "{SHORT}"\nseed = 5\nseeds = 1\n\n[set]\n'
        '"target.n_pois" = 100\n"time.duration_s" = 150.0\n\n[axes]\n'
        '"fault.type" = ["pointing_actuator"]\n"fault.agent" = [1]\n"fault.start_s" = [60.0]\n'
        '"fault.magnitude" = [0.001, 30.0]\n'
    )
    return str(path)


def test_keep_recordings_failures_records_only_the_missed_fault(tmp_path) -> None:
    out = tmp_path / "c"
    result = fdir(
        "campaign",
        _campaign(tmp_path),
        "--out",
        str(out),
        "--keep-recordings",
        "failures",
        "--no-report",
    )
    assert result.returncode == 0, result.stderr
    rows = pd.read_parquet(out / "runs.parquet").set_index("run_key")
    missed = rows.index[rows["detected"] == False]  # noqa: E712 (a column of booleans)
    found = rows.index[rows["detected"] == True]  # noqa: E712
    assert len(missed) == 1 and len(found) == 1
    assert (out / "runs" / missed[0] / "run" / "recording.rrd").is_file()
    assert (out / "runs" / missed[0] / "run" / "windows.parquet").is_file()
    assert not (out / "runs" / found[0] / "run" / "recording.rrd").exists()
    assert "recording 1 failure(s)" in result.stderr
    # the recorded run is the row: the same alarms as its stored result
    stored = json.loads((out / "runs" / missed[0] / "result.json").read_text())
    summary = json.loads((out / "runs" / missed[0] / "run" / "summary.json").read_text())
    assert {str(a["id"]): len(a["alarms"]) for a in summary["agents"]} == {
        k: len(v) for k, v in stored["alarms"].items()
    }
    # a recorded row is a run: fdir report opens it
    report = fdir("report", str(out / "runs" / missed[0] / "run"))
    assert report.returncode == 0, report.stderr


def test_rerun_replays_a_row_by_its_key(tmp_path) -> None:
    out = tmp_path / "c"
    result = fdir("campaign", _campaign(tmp_path), "--out", str(out))
    assert result.returncode == 0, result.stderr
    # the report explains its baselines and writes no nan for what was not measured
    index = (out / "report" / "index.html").read_text()
    assert "are <b>baselines</b> re-scored offline" in index
    detectors = (out / "report" / "detectors.md").read_text()
    assert "nan" not in detectors and "| paper |" in detectors
    key = pd.read_parquet(out / "runs.parquet")["run_key"].iloc[1]
    (out / "runs" / key / "scenario.toml").unlink()  # a campaign from before: found from its file
    again = fdir("rerun", str(out), key, "--in-process")
    assert again.returncode == 0, again.stderr
    assert f"campaign row {key} re-run in" in again.stderr and "are the row's" in again.stderr
    assert "fault: pointing_actuator on agent 1 from 60 s -> found" in again.stderr
    assert (out / "runs" / key / "replay" / "recording.rrd").is_file()
    assert (out / "runs" / key / "scenario.toml").is_file()
    missing = fdir("rerun", str(out), "0099-nope")
    assert missing.returncode == 2 and "no campaign row '0099-nope'" in missing.stderr
    # campaign runs kept no recording: fdir report says how to get one
    report = fdir("report", str(out / "runs" / key / "run"))
    assert report.returncode == 2 and "fdir rerun CAMPAIGN_DIR KEY" in report.stderr


@pytest.mark.parametrize(
    ("result", "failure"),
    [
        ({"status": "failed"}, True),
        ({"status": "ok", "faults": [], "alarms": {}, "trace": {}, "persistence": 2}, False),
        (
            {
                "status": "ok",
                "faults": [],
                "alarms": {"0": [{"t_s": 5.0, "type": "x"}]},
                "trace": {},
                "persistence": 2,
            },
            True,
        ),
    ],
)
def test_what_counts_as_a_failure(result, failure) -> None:
    assert is_failure(result) is failure


def test_quality_table_writes_a_dash_where_nothing_was_measured() -> None:
    from swarm_fdir.studies.scoring import quality_lines

    missed = {
        "status": "ok",
        "faults": [{"agent": 1, "type": "nav_sensor", "start_s": 60.0}],
        "alarms": {"0": [], "1": []},
        "trace": {},
        "persistence": 2,
        "orbits": 0.1,
        "report_interval_s": 30.0,
    }
    lines = quality_lines({0.0: [missed]}, ["project"])
    assert lines[-1] == "| project | 0.0 | 0% (0/1) | 0.00 | - | - | - |"
