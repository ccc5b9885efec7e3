"""Load a run and a campaign into pandas: the tables a notebook starts from.

    .venv/bin/fdir run scenarios/demo_fault.toml --out runs/demo-fault      # or make demo-fault
    .venv/bin/fdir campaign scenarios/campaigns/smoke.toml --out runs/smoke
    .venv/bin/python examples/load_run.py runs/demo-fault runs/smoke

A run directory holds ``summary.json`` (one record), ``events.jsonl`` (one event per line) and
``windows.parquet`` / ``windows.csv`` (one row per report the ground received: each detector
test's statistic and threshold, ``inf`` while a test is not armed; ``swarm_fdir.studies.tables``).
A campaign directory holds ``runs.parquet`` / ``runs.csv`` (one row per run; docs/campaigns.md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd


def load_run(run_dir: Path) -> tuple[dict, pd.DataFrame, pd.DataFrame]:
    """``(summary, events, windows)`` of a run directory."""
    summary = json.loads((run_dir / "summary.json").read_text())
    events = pd.read_json(run_dir / "events.jsonl", lines=True)
    windows = pd.read_parquet(run_dir / "windows.parquet")
    return summary, events, windows


def load_campaign(campaign_dir: Path) -> pd.DataFrame:
    """One row per run of a campaign."""
    return pd.read_parquet(campaign_dir / "runs.parquet")


def describe_run(summary: dict, events: pd.DataFrame, windows: pd.DataFrame) -> list[str]:
    """A few lines a notebook would show first: faults, alarms, each agent's windows."""
    lines = [f"run {summary['run_id']} of {summary['scenario']}: {summary['ticks']} ticks"]
    for fault in summary["faults_injected"]:
        lines.append(
            f"  injected {fault['type']} on agent {fault['agent']} at {fault['start_s']} s"
        )
    alarms = events[events["kind"] == "alarm_raised"] if "kind" in events else events.iloc[:0]
    for _, ev in alarms.iterrows():
        lines.append(f"  alarm on agent {int(ev['agent'])} at {ev['t_s']:.0f} s: {ev['type']}")
    delivered = windows[windows["status"] == "delivered"]
    armed = delivered[delivered["tau"] < float("inf")]
    per_agent = delivered.groupby("agent").size()
    for agent, count in per_agent.items():
        over = armed[(armed["agent"] == agent) & (armed["H_m"] > armed["tau"])]
        lines.append(f"  agent {agent}: {count} windows, {len(over)} with H_m over an armed tau")
    return lines


def describe_campaign(runs: pd.DataFrame) -> list[str]:
    """Per fault type and drop probability: the runs, detections (faulty runs) and false alarms."""
    lines = [f"campaign: {len(runs)} runs"]
    for (fault, drop), group in runs.groupby(["fault_type", "drop_probability"]):
        text = f"  {fault} at drop {drop:g}: {len(group)} runs"
        if fault != "none":
            text += f", detected {group['detected'].astype(bool).mean():.0%}"
        lines.append(text + f", {int(group['false_alarms'].sum())} false alarms")
    return lines


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    summary, events, windows = load_run(Path(argv[0]))
    print("\n".join(describe_run(summary, events, windows)))
    print("\n".join(describe_campaign(load_campaign(Path(argv[1])))))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
