"""Data out: a run's detector windows table and the example that loads a run and a campaign."""

from __future__ import annotations

import math
import subprocess
import sys

import pandas as pd
import pytest

from swarm_fdir.studies.tables import COLUMNS, read_run_windows, window_rows
from tests.e2e_util import ROOT, SHORT, fdir


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory):
    """short.toml with a pointing fault on agent 1 from 60 s and 20 % random loss, run as
    ``fdir run --in-process`` (which writes the table)."""
    tmp = tmp_path_factory.mktemp("tables")
    text = SHORT.read_text().replace("drop_probability = 0.0", "drop_probability = 0.2")
    text = text.replace("latency_s = 0.0", "latency_s = 2.0")
    text += (
        '\n[[faults]]\nagent = 1\ntype = "pointing_actuator"\nstart_s = 60.0\nmagnitude = 30.0\n'
    )
    path = tmp / "faulty.toml"
    path.write_text(text)
    out = tmp / "run"
    result = fdir("run", str(path), "--out", str(out), "--in-process", "--no-viz", "--quiet")
    assert result.returncode == 0, result.stderr
    return out


def test_the_run_writes_its_windows_table(faulty_run) -> None:
    windows = pd.read_parquet(faulty_run / "windows.parquet")
    csv = pd.read_csv(faulty_run / "windows.csv")
    assert list(windows.columns) == list(COLUMNS) == list(csv.columns)
    assert len(windows) == len(csv)
    summary = pd.read_json(faulty_run / "summary.json", typ="series")
    for agent in summary["agents"]:  # one delivered row per report the ground received in order
        rows = windows[(windows["agent"] == agent["id"])]
        assert len(rows) == agent["reports_received"]
        assert (rows["status"] == "delivered").sum() == agent["reports_received"] - agent[
            "report_late"
        ]
    delivered = windows[windows["status"] == "delivered"]
    assert (delivered["delay_s"] >= 2.0).all()  # the 2 s latency: made at t_s, received later
    # the pointing test that fired on agent 1: its statistic over its own threshold, named
    alarm_t_s = summary["agents"][1]["alarms"][0]["evidence_t_s"]
    row = delivered[(delivered["agent"] == 1) & (delivered["t_s"] == alarm_t_s)].iloc[0]
    assert row["pointing_err_rad"] > row["pointing_thr_rad"] > 0
    assert "pointing_actuator" in row["candidates"]
    healthy = delivered[delivered["agent"] == 0]
    assert (healthy["pointing_err_rad"] < healthy["pointing_thr_rad"]).all()
    # an unarmed H test is inf (not 0) in both files
    assert math.isinf(windows["tau"].max()) and math.isinf(csv["tau"].max())


def test_rows_mark_late_reports_and_keep_trace_values() -> None:
    detector = {
        "trace": {"0": [[30.0, 0.5, "inf", 1.0, "inf"], [60.0, None, 0.4, 1.0, 0.3]]},
        "window_features": {"0": [{"sensor_ratio": math.e, "sensor_valid": 1.0}, {}]},
    }
    events = [
        {"kind": "report_received", "agent": 0, "report_t_ns": 30 * 10**9, "t_s": 31.0, "seq": 1},
        {"kind": "report_received", "agent": 0, "report_t_ns": 60 * 10**9, "t_s": 65.0, "seq": 2},
        {"kind": "report_late", "agent": 0, "report_t_ns": 45 * 10**9, "t_s": 70.0, "seq": 1},
    ]
    rows = window_rows(detector, events)
    assert [(r["t_s"], r["status"]) for r in rows] == [
        (30.0, "delivered"),
        (45.0, "late"),
        (60.0, "delivered"),
    ]
    assert rows[0]["tau"] == math.inf and rows[0]["sensor_log_ratio"] == pytest.approx(1.0)
    assert rows[2]["H_m"] is None and rows[2]["delay_s"] == 5.0 and rows[1]["H_m"] is None
    with pytest.raises(ValueError, match="cannot read"):
        read_run_windows(ROOT / "no-such-run")


def test_the_example_loads_a_run_and_a_campaign(faulty_run, tmp_path) -> None:
    campaign = tmp_path / "smoke"
    made = fdir("campaign", str(ROOT / "scenarios/campaigns/smoke.toml"), "--out", str(campaign))
    assert made.returncode == 0, made.stderr
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "load_run.py"), str(faulty_run), str(campaign)],
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "injected pointing_actuator on agent 1 at 60.0 s" in out
    assert "alarm on agent 1 at " in out and "agent 0: " in out
    assert "campaign: 4 runs" in out and "pointing_actuator at drop 0.2: 1 runs, detected" in out
