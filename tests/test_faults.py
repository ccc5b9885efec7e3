"""Process faults with defined outcomes (docs/protocol.md "Failure modes"): the run never hangs and
its partial outputs are valid. SIGKILL of an agent and of the ground are in ``test_e2e.py``."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.e2e_util import ROOT, read_run, run_and_kill, run_processes, start_run, wait_joined

pytestmark = pytest.mark.slow


@contextlib.contextmanager
def running(out: Path, *extra: str, **kw):
    """A paced ``fdir run`` of the short scenario, killed on the way out if still running."""
    proc = start_run(out, *extra, **kw)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def finish(proc: subprocess.Popen, timeout: float = 120) -> tuple[str, float]:
    """Wait for the launcher: (its stderr, seconds it took)."""
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=timeout)
    return err, time.monotonic() - t0


def rrd_verify(path: Path) -> subprocess.CompletedProcess:
    rerun = ROOT / ".venv" / "bin" / "rerun"
    cmd = [str(rerun) if rerun.exists() else "rerun", "rrd", "verify", str(path)]
    return subprocess.run(cmd, capture_output=True, text=True, check=False)


def assert_valid_partial_outputs(out: Path) -> None:
    """Every JSON output parses, the merged recording verifies."""
    for path in [out / "summary.json", *(out / "parts").glob("*.json")]:
        json.loads(path.read_text())
    for line in (out / "events.jsonl").read_text().splitlines():
        json.loads(line)
    verify = rrd_verify(out / "recording.rrd")
    assert verify.returncode == 0, verify.stderr[-2000:]
    assert not list(out.glob(".*.tmp")) and not list((out / "parts").glob(".*.tmp"))


def test_killed_comms_proxy_aborts_the_run_with_valid_partial_outputs(tmp_path) -> None:
    """SIGKILL the comms proxy: its token vanishes, the sim aborts the run (exit 1, no hang)."""
    out = tmp_path / "kill_comms"
    code, err = run_and_kill(out, "comms")
    assert code == 1, err[-2000:]
    events, summary = read_run(out)
    assert not summary["complete"] and "comms lost" in (summary["aborted"] or "")
    assert 0 < summary["ticks"] < 300
    assert any(e["kind"] == "process_lost" and e["node"] == "comms" for e in events)
    assert "comms" in summary["process_errors"]  # killed: exit code -9
    assert_valid_partial_outputs(out)
    assert not run_processes(out)


def test_ctrl_c_stops_every_child_flushes_and_leaves_no_orphan(tmp_path) -> None:
    """SIGINT to the ``fdir run`` process group (what Ctrl-C does) mid-run."""
    out = tmp_path / "ctrl_c"
    # The launcher gets SIGINT's default action even when the test session was started with
    # SIGINT ignored (a background job: `make test &`, nohup), which its children would inherit:
    # Python then installs no KeyboardInterrupt handler and Ctrl-C would be ignored by design.
    with running(
        out,
        realtime_factor="10",
        start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    ) as proc:
        wait_joined(out, "agent-4")
        time.sleep(2.0)
        children = set(run_processes(out)) - {proc.pid}
        assert len(children) == 8  # sim, comms, ground, 5 agents
        assert proc.poll() is None, "the run ended before the interrupt"
        os.killpg(proc.pid, signal.SIGINT)
        err, stopped_s = finish(proc, timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert not run_processes(out), "orphans left"
    assert stopped_s < 30, stopped_s  # measured 1-3 s; generous for a loaded machine
    events, summary = read_run(out)
    assert summary["interrupted"] and not summary["complete"]
    assert 0 < summary["ticks"] < 300
    assert summary["aborted"].startswith("interrupted")
    for node in ("sim", "comms", "ground", *(f"agent-{i}" for i in range(5))):
        part = json.loads((out / "parts" / f"{node}.summary.json").read_text())
        assert part["interrupted"], node  # each child flushed and wrote its part
    assert_valid_partial_outputs(out)


def test_stopped_agent_is_dropped_and_the_run_completes(tmp_path) -> None:
    """SIGSTOP an agent for longer than the barrier timeout, then SIGCONT."""
    out = tmp_path / "stop"
    with running(out, "--no-viz", "--barrier-timeout", "2") as proc:
        pid = wait_joined(out, "agent-2")
        time.sleep(1.0)
        os.kill(pid, signal.SIGSTOP)
        time.sleep(5.0)  # > barrier timeout (2 s) and > the Zenoh lease (3 s)
        os.kill(pid, signal.SIGCONT)
        err, _ = finish(proc)
    events, summary = read_run(out)
    assert proc.returncode == 0, err[-2000:]
    assert summary["complete"] and summary["ticks"] == 300
    assert summary["agents"][2]["status"] == "lost"
    lost = [e for e in events if e["kind"] == "process_lost"]
    assert [e["node"] for e in lost] == ["agent-2"], lost
    # whichever comes first: the barrier timeout or the expiry of the stopped process's lease
    assert lost[0]["reason"] in ("barrier timeout (2 s)", "process exited"), lost
    assert [a["status"] for i, a in enumerate(summary["agents"]) if i != 2] == ["nominal"] * 4
    assert not run_processes(out)


def test_killed_sim_stops_every_node_quickly(tmp_path) -> None:
    """SIGKILL the sim mid-run: every node sees its liveliness token vanish and stops (exit 1)."""
    out = tmp_path / "kill_sim"
    with running(out, "--no-viz") as proc:
        sim = wait_joined(out, "sim")
        wait_joined(out, "ground")  # the ground has passed its handshake: the run is under way
        time.sleep(2.0)
        os.kill(sim, signal.SIGKILL)
        err, stopped_s = finish(proc)
    assert proc.returncode == 1, err[-2000:]
    assert stopped_s < 14, stopped_s  # < the launcher's 15 s grace: the nodes stopped themselves
    assert not run_processes(out)
    _, summary = read_run(out)
    assert not summary["complete"] and "sim" in summary["process_errors"]
    launcher = json.loads((out / "parts" / "launcher.json").read_text())
    assert {n: c for n, c in launcher["exit_codes"].items() if n != "sim"} == {
        n: 1 for n in launcher["exit_codes"] if n != "sim"
    }
    log = (out / "parts" / "logs" / "ground.log").read_text()
    assert "the sim's liveliness token vanished" in log
