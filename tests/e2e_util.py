"""Helpers for the end-to-end tests: run ``fdir`` as a subprocess, variants of shipped scenarios."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "scenarios" / "short.toml"


def fdir(*args: str, timeout: float = 240.0, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m sim.cli ARGS`` and return the completed process (text output)."""
    return subprocess.run(
        [sys.executable, "-m", "sim.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        check=False,
        **kw,
    )


def variant(tmp: Path, name: str, base: Path = SHORT, **replace: object) -> Path:
    """Write a copy of ``base`` with ``key = value`` lines replaced (keys must exist once)."""
    text = base.read_text()
    for key, value in replace.items():
        literal = json.dumps(value) if isinstance(value, str) else repr(value)
        text, count = re.subn(rf"(?m)^{key}\s*=.*$", f"{key} = {literal}", text)
        assert count == 1, f"{key} occurs {count} times in {base}"
    path = tmp / f"{name}.toml"
    path.write_text(text)
    return path


def read_run(out: Path) -> tuple[list[dict], dict]:
    """(events, summary) of a finished run."""
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    return events, json.loads((out / "summary.json").read_text())


def run_inprocess(scenario, out: Path) -> tuple[list[dict], dict]:
    """Run a scenario object with the in-process harness; (events, summary) like a real run."""
    from sim.harness import run_in_process
    from sim.outputs import build_summary, merge_events

    run_in_process(scenario, out)
    events = merge_events(out, scenario.agents.count)
    summary = build_summary(out, scenario, "test", wall_time_s=0.0, mode="in_process")
    return events, summary


def wait_for_child(out, node: str, timeout: float) -> int:
    """PID of the run's child process for ``node`` (from /proc), once it runs."""
    deadline = time.monotonic() + timeout
    needle = ["agent", "--id", node.split("-")[1]] if node.startswith("agent-") else [node]
    while time.monotonic() < deadline:
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                with open(f"/proc/{entry}/cmdline", "rb") as fh:
                    cmd = fh.read().split(b"\0")
            except OSError:
                continue
            args = [c.decode(errors="replace") for c in cmd]
            if str(out) in args and all(n in args for n in needle) and "sim.cli" in args:
                return int(entry)
        time.sleep(0.1)
    raise AssertionError(f"no process for {node}")
