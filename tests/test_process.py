"""``app.process.ManagedProcess``: a child dies with the process that started it, even when that
process is killed by SIGKILL and its own stop path never runs (Linux: ``PR_SET_PDEATHSIG``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from swarm_fdir.app.process import ManagedProcess

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl is Linux")

PARENT = textwrap.dedent(
    """
    import sys, time
    from swarm_fdir.app.process import ManagedProcess
    child = ManagedProcess("sleeper", [sys.executable, "-c", "import time; time.sleep(120)"])
    print(child.pid, flush=True)
    time.sleep(120)
    """
)


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its reaper counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"


def test_a_child_dies_with_its_sigkilled_parent(tmp_path: Path) -> None:
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True, cwd=tmp_path
    )
    try:
        assert parent.stdout is not None
        child_pid = int(parent.stdout.readline())
        assert _alive(child_pid)
        time.sleep(0.5)
        assert _alive(child_pid), "the child must run while its parent does"
        parent.send_signal(signal.SIGKILL)  # no stop path, no atexit, no finally
        parent.wait(10)
        deadline = time.monotonic() + 20.0
        while _alive(child_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(child_pid), "the child outlived its SIGKILLed parent"
    finally:
        if parent.poll() is None:
            parent.kill()


def test_a_child_still_runs_its_own_session_and_stops_the_one_way() -> None:
    with ManagedProcess("sleeper", [sys.executable, "-c", "import time; time.sleep(60)"]) as p:
        assert p.running()
        assert os.getsid(p.pid) == p.pid  # its own session: the terminal's Ctrl-C misses it
    assert p.returncode == -signal.SIGTERM


def test_in_process_pacing_holds_the_run_to_its_realtime_factor() -> None:
    """``--in-process --realtime-factor X`` paces like the sim node (``launcher.paced``): tick
    ``k`` is not passed on before ``k dt / X`` of wall time (a lower bound: no timing ceiling)."""
    from swarm_fdir.app.launcher import paced

    seen: list[int] = []
    on_tick = paced(lambda k, n: seen.append(k), dt_s=2.0, realtime_factor=100.0)
    t0 = time.monotonic()
    for k in range(1, 11):
        on_tick(k, 10)
    assert seen == list(range(1, 11))
    assert time.monotonic() - t0 >= 9 * 2.0 / 100.0 - 1e-3  # 9 ticks after the first
    fast = paced(lambda k, n: None, dt_s=2.0, realtime_factor=None)
    t0 = time.monotonic()
    for k in range(1, 1001):
        fast(k, 1000)
    assert time.monotonic() - t0 < 0.5 * 1000 * 2.0 / 100.0  # unpaced: no sleeping at all


def test_an_interrupted_run_gives_ctrl_c_back_to_its_caller(tmp_path: Path, monkeypatch) -> None:
    """The launcher ignores a second Ctrl-C while it stops its children (one must not orphan
    them), and restores the caller's SIGINT handler once it returns: a Python API caller (a
    notebook, a test session) could not interrupt anything after one interrupted run before."""
    from swarm_fdir.app import launcher
    from swarm_fdir.app.options import RunOptions
    from swarm_fdir.scenario import load_scenario
    from tests.e2e_util import SHORT

    started: list[str] = []

    class Idle:  # a child that is never started: the interrupt comes before the sim's first line
        def __init__(self, name: str, cmd, **kw) -> None:
            started.append(name)
            self.returncode = 0

        def stop(self, grace_s: float = 8.0) -> int:
            return 0

        def wait(self, timeout_s: float | None = None) -> int:
            return 0

        def signal(self, sig: int) -> None:
            pass

    def interrupted(*args) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(launcher, "ManagedProcess", Idle)
    monkeypatch.setattr(launcher, "_watch_sim", interrupted)
    mine = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        opts = RunOptions(scenario=SHORT, out=tmp_path)
        errors, was_interrupted = launcher._run_processes(
            load_scenario(SHORT), opts, tmp_path, "run", None, None
        )
        assert was_interrupted and "sim" in started
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, mine)
