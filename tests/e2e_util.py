"""Helpers for the end-to-end tests: run ``fdir`` as a subprocess, variants of shipped scenarios."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from swarm_fdir.app.process import ManagedProcess

if TYPE_CHECKING:
    from swarm_fdir.wire.schema import Report

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "scenarios" / "short.toml"


def fdir(*args: str, timeout: float = 240.0, **kw) -> subprocess.CompletedProcess:
    """Run ``python -m swarm_fdir.app.cli ARGS`` and return the completed process (text output)."""
    return subprocess.run(
        [sys.executable, "-m", "swarm_fdir", *args],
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


def run_both_ways(scenario_file: Path, tmp: Path) -> tuple[tuple[list[dict], dict], ...]:
    """``fdir run`` of ``scenario_file`` as processes, then ``--in-process``: their (events,
    summary), each run checked to exit 0 (the processes == in-process tests)."""
    runs = []
    for name, extra in (("proc", ()), ("inproc", ("--in-process",))):
        out = tmp / name
        proc = fdir("run", str(scenario_file), "--out", str(out), "--quiet", "--no-viz", *extra)
        assert proc.returncode == 0, proc.stderr[-2000:]
        runs.append(read_run(out))
    return tuple(runs)


def run_inprocess(scenario, out: Path, *, codec: bool = False) -> tuple[list[dict], dict]:
    """Run a scenario object with the in-process harness; (events, summary) like a real run.
    ``codec``: every message through its bytes, as between processes."""
    from swarm_fdir.app.harness import run_in_process
    from swarm_fdir.app.outputs import build_summary, merge_events

    run_in_process(scenario, out, codec=codec)
    events = merge_events(out, scenario.agents.count)
    summary = build_summary(out, scenario, "test", wall_time_s=0.0, mode="in_process")
    return events, summary


def run_processes(out) -> dict[int, list[str]]:
    """Every running ``python -m swarm_fdir`` process of the run writing to ``out``: pid -> argv (from /proc)."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                args = [c.decode(errors="replace") for c in fh.read().split(b"\0")]
            with open(f"/proc/{entry}/stat") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] == "Z":
                    continue  # a zombie has exited (its parent has not reaped it yet)
        except OSError:
            continue
        if str(out) in args and "swarm_fdir" in args:
            found[int(entry)] = args
    return found


def wait_for_child(out, node: str, timeout: float) -> int:
    """PID of the run's child process for ``node`` (from /proc), once it runs."""
    deadline = time.monotonic() + timeout
    if node.startswith(("agent-", "agents-")):  # one agent, or a process hosting several
        needle = ["agent", "--id", node.split("-", 1)[1].replace("_", ",")]
    else:
        needle = [node]
    while time.monotonic() < deadline:
        for pid, args in run_processes(out).items():
            if all(n in args for n in needle):
                return pid
        time.sleep(0.1)
    raise AssertionError(f"no process for {node}")


def start_run(out, *extra: str, realtime_factor: str = "40", **kw) -> subprocess.Popen:
    """Start a paced ``fdir run`` of the short scenario (text pipes for stdout and stderr)."""
    cmd = [sys.executable, "-m", "swarm_fdir", "run", str(SHORT), "--out", str(out), "--quiet"]
    cmd += ["--realtime-factor", realtime_factor, *extra]
    return subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw
    )


def wait_joined(out, node: str) -> int:
    """PID of ``node`` once it joined the run (its part events file exists)."""
    pid = wait_for_child(out, node, timeout=60)
    if node.startswith("agents-"):  # a process hosting several agents: its first one's part
        from swarm_fdir.wire.keys import host_ids

        node = f"agent-{(host_ids(node) or (0,))[0]}"
    part = out / "parts" / f"{node}.events.jsonl"  # written once the node joined the run
    deadline = time.monotonic() + 90
    while not part.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    return pid


def run_and_kill(out, node: str, *extra: str) -> tuple[int, str]:
    """Start a paced run of the short scenario, SIGKILL ``node`` once it joined, wait for the end."""
    proc = start_run(out, *extra)
    try:
        pid = wait_joined(out, node)
        time.sleep(2.0)  # inside the ~7.5 s of paced sim
        os.kill(pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err


def start_router(endpoint: str, *extra: str, log: Path | None = None) -> ManagedProcess:
    """``fdir router`` on ``endpoint`` (``extra``: e.g. ``--secure DIR``), ready on its READY line."""
    router = ManagedProcess(
        "fdir router",
        [sys.executable, "-m", "swarm_fdir", "router", "--listen", endpoint, *extra],
        log=log,
        stdout_pipe=True,
        cwd=ROOT,
    )
    router.wait_ready_line(timeout_s=30.0)
    return router


def run_by_hand(
    argvs: dict[str, list[str]], common: list[str], timeout: float = 180.0
) -> dict[str, tuple[int, str]]:
    """Start every node by hand (``python -m swarm_fdir ARGV COMMON --connect ROUTER``) on a
    router of their own on loopback, wait for all: ``{name: (exit code, stderr)}``."""
    from swarm_fdir.wire.bus import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = start_router(endpoint)
    procs = {
        n: subprocess.Popen(
            [sys.executable, "-m", "swarm_fdir", *a, *common, "--connect", endpoint],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for n, a in argvs.items()
    }
    try:
        errs = {n: p.communicate(timeout=timeout)[1] for n, p in procs.items()}
    finally:
        for p in procs.values():
            stop_process(p)
        router.stop()
    return {n: (p.returncode, errs[n]) for n, p in procs.items()}


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout: float = 10.0) -> None:
    """Send ``sig`` to ``proc`` if it runs; SIGKILL it if it has not exited after ``timeout``."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def make_report(agent: int, seq: int, t_s: float, h_i: float) -> Report:
    """A valid report of ``agent`` (the cumulative fields grow with ``seq``)."""
    from swarm_fdir.wire import keys
    from swarm_fdir.wire.schema import Report

    return Report(
        src=keys.agent_node(agent),
        seq=seq,
        t_ns=round(t_s * 1e9),
        agent=agent,
        h_i=h_i,
        n_obs=10 * seq,
        gain_sum=float(seq),
        range_sum_m=100.0 * seq,
        nav_range_sum_m=100.0 * seq,
        inv_range_sq_sum=1e-3 * seq,
        pointing_err_sum_rad=0.0,
        nav_pos_lvlh_m=(50.0, 0, 0),
        nav_vel_lvlh_mps=(0.0, 0, 0),
        boresight_lvlh=(-1.0, 0, 0),
        target_poi=0,
        epoch=0,
    )


def with_fault(scenario, fault: str, *, start_s: float, scale: float = 1.0, mode: str = "scaled"):
    """``scenario`` with one fault on agent 1 from ``start_s`` to the end, ``scale`` times the
    type's nominal magnitude."""
    import dataclasses
    import math

    from swarm_fdir.scenario import NOMINAL_MAGNITUDE, FaultSpec

    spec = FaultSpec(
        agent=1,
        type=fault,  # type: ignore[arg-type]
        start_s=start_s,
        duration_s=math.inf,
        magnitude=NOMINAL_MAGNITUDE[fault] * scale,  # type: ignore[index]
        mode=mode,  # type: ignore[arg-type]
    )
    return dataclasses.replace(scenario, faults=(spec,))


GAUSS_MARKOV_NAV = {"sensor.nav_gm_sigma_m": 0.5, "sensor.nav_gm_tau_s": 600.0}
"""The suite slices' healthy time-correlated navigation error (``bench/fdir_gate.py``'s
``--nav-gm-sigma-m 0.5``)."""


def suite_detector(seed: int, fault: str, tmp_path: Path, overrides: dict | None = None):  # noqa: ANN201
    """Suite case ``seed`` with ``fault`` (a type or a ``type:mode`` variant,
    ``studies.suite.with_variant``) and the Gauss-Markov error, run in-process: ``(scenario,
    the ground's FdirDetector)`` in its final state."""
    from swarm_fdir.app.harness import run_in_process
    from swarm_fdir.scenario import apply_overrides, parse_scenario
    from swarm_fdir.studies import suite

    base = fault.partition(":")[0]
    doc = suite.scenario_doc(suite.case(seed, base, duration_orbits=1.0))
    if fault != base:
        doc = suite.with_variant(doc, fault)
    s = parse_scenario(apply_overrides(doc, overrides or GAUSS_MARKOV_NAV), base_dir=Path("."))
    return s, run_in_process(s, tmp_path).cores["ground"].detector  # type: ignore[attr-defined]
