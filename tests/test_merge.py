"""Runs started by hand end with the outputs of ``fdir run`` (``fdir merge``, the sim by hand).

The nodes of ``scenarios/short.toml`` are started by hand on loopback as the README's recipe
does, the agents writing to another directory (another host's): the sim collects what is on its
host and says what is missing; ``fdir merge`` after copying the other host's ``parts/`` in gives
the summary and events of the in-process run of the same scenario.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from swarm_fdir.app.merge import merge_run, run_scenario
from swarm_fdir.app.outputs import comparable
from swarm_fdir.scenario import load_scenario
from swarm_fdir.studies.run_report import load_run
from swarm_fdir.wire.bus import free_tcp_port
from swarm_fdir.wire.shell import BadInput
from tests.e2e_util import ROOT, SHORT, fdir, read_run, run_inprocess

CUT = ("--set", "time.duration_s=90")  # every node the same override: a shorter run


def _node(command: list[str], out, run_id: str, endpoint: str, *, listen: bool = False):
    bus = ["--listen" if listen else "--connect", endpoint]
    argv = [*command, "--scenario", str(SHORT), "--run-id", run_id, "--out", str(out), *bus, *CUT]
    if command[0] == "agent":
        argv.append("--no-viz")  # the sim's, comms' and ground's recordings are merged
    return subprocess.Popen(
        [sys.executable, "-m", "swarm_fdir", *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@pytest.mark.slow
@pytest.mark.gate
def test_nodes_started_by_hand_on_two_hosts_merge_into_the_run(tmp_path) -> None:
    here, there = tmp_path / "host-a", tmp_path / "host-b"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    sim = _node(["sim"], here, "hand", endpoint, listen=True)
    others = [_node([n], here, "hand", endpoint) for n in ("comms", "ground")]
    others += [_node(["agent", "--id", str(i)], there, "hand", endpoint) for i in range(5)]
    try:
        _, sim_err = sim.communicate(timeout=120)
        for proc in others:
            proc.communicate(timeout=60)
    finally:
        for proc in (sim, *others):
            proc.kill()
    assert sim.returncode == 0, sim_err[-2000:]
    # the sim by hand: progress, the headline, and what the other host holds
    assert "sim: 90/90 ticks" in sim_err
    assert "fdir: 90 ticks, 90 s sim" in sim_err
    assert "has no part of agent-0, agent-1, agent-2, agent-3, agent-4" in sim_err
    partial = json.loads((here / "summary.json").read_text())
    assert not partial["complete"] and "agent-0" in partial["reason"]
    assert (here / "recording.rrd").is_file() and (here / "events.jsonl").is_file()
    # the other host's parts copied in, then fdir merge: the run's outputs, complete
    for part in (there / "parts").iterdir():
        if part.is_file():
            shutil.copy(part, here / "parts" / part.name)
    merged = fdir("merge", str(here))
    assert merged.returncode == 0, merged.stderr
    assert "messages 45 sent" in merged.stderr and "has no part" not in merged.stderr
    events, summary = read_run(here)
    assert summary["complete"] and summary["run_id"] == "hand"
    cut = load_scenario(SHORT, overrides={"time.duration_s": 90})
    ev_ref, s_ref = run_inprocess(cut, tmp_path / "ref")
    assert events == ev_ref
    skip = ("process_errors", "complete", "reason", "wall_loop_s")
    mine = {k: v for k, v in comparable(summary).items() if k not in skip}
    assert mine == {k: v for k, v in comparable(s_ref).items() if k not in skip}
    assert load_run(here)[1] == here / "recording.rrd"  # a merged run is a run for fdir report


def test_merge_needs_the_scenario_and_the_parts(tmp_path) -> None:
    (tmp_path / "parts").mkdir()
    with pytest.raises(BadInput, match="--scenario"):
        run_scenario(tmp_path)
    scenario = run_scenario(tmp_path, SHORT)
    with pytest.raises(BadInput, match="no parts/"):
        merge_run(tmp_path / "nothing", scenario)
    summary = merge_run(tmp_path, scenario, no_viz=True)  # nothing ran: said, not a crash
    assert not summary["complete"] and summary["process_errors"]["sim"].startswith("no part")
    result = fdir("merge", str(tmp_path / "nothing"))
    assert result.returncode == 2 and "no parts/" in result.stderr


def test_merge_of_an_in_process_run_rebuilds_its_outputs(tmp_path) -> None:
    """The same collection as the launcher: deleting a run's outputs and merging its parts
    gives them back unchanged."""
    out = tmp_path / "r"
    result = fdir("run", str(SHORT), "--out", str(out), "--in-process", "--no-viz", "--quiet")
    assert result.returncode == 0, result.stderr
    events, summary = read_run(out)
    (out / "events.jsonl").unlink()
    (out / "summary.json").unlink()
    merged = merge_run(out, run_scenario(out, SHORT), no_viz=True)
    events2, summary2 = read_run(out)
    assert events2 == events and merged["complete"]
    skip = ("process_errors", "mode", "wall_loop_s")
    assert {k: v for k, v in comparable(summary2).items() if k not in skip} == {
        k: v for k, v in comparable(summary).items() if k not in skip
    }
