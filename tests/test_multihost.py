"""Multi-host over network namespaces: a router in one, sim + comms + ground in another, each agent in
its own; every address is namespace-local (a private /24 on veth pairs that exist only inside the
test's namespaces, no default route, nothing in the host's namespace). Skipped with the reason when
namespaces cannot be made (not root, no ``ip``, no permission)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm_fdir.app.outputs import build_summary, comparable, comparable_results, merge_events
from swarm_fdir.scenario import load_scenario
from tests.e2e_util import ROOT, run_inprocess, stop_process, variant

pytestmark = pytest.mark.slow

NET = "10.213.77"  # namespace-local only: the veths live inside the test's namespaces
PORT = 7447
N_AGENTS = 5


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=30)


@pytest.fixture(scope="module")
def netns():
    """{role: namespace}: ``router`` (bridge at NET.1), ``ground`` (NET.2), ``agent-i`` (NET.10+i)."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 ('ip')")
    tag = f"fd{os.getpid() % 100000}"
    names = {"router": f"{tag}r", "ground": f"{tag}g"}
    names |= {f"agent-{i}": f"{tag}a{i}" for i in range(N_AGENTS)}
    addrs = {"router": f"{NET}.1", "ground": f"{NET}.2"}
    addrs |= {f"agent-{i}": f"{NET}.{10 + i}" for i in range(N_AGENTS)}
    created: list[str] = []
    try:
        for ns in names.values():
            _ip("netns", "add", ns)
            created.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        r = names["router"]
        _ip("-n", r, "link", "add", "br0", "type", "bridge")
        _ip("-n", r, "addr", "add", f"{addrs['router']}/24", "dev", "br0")
        _ip("-n", r, "link", "set", "br0", "up")
        for k, role in enumerate(n for n in names if n != "router"):
            ns, veth = names[role], f"v{k}"
            _ip("-n", r, "link", "add", veth, "type", "veth", "peer", "name", "eth0", "netns", ns)
            _ip("-n", r, "link", "set", veth, "master", "br0")
            _ip("-n", r, "link", "set", veth, "up")
            _ip("-n", ns, "addr", "add", f"{addrs[role]}/24", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        for ns in created:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)
        pytest.skip(f"cannot build network namespaces: {getattr(exc, 'stderr', exc)}".strip())
    try:
        yield names, addrs
    finally:
        for ns in created:  # deleting a namespace deletes its veth ends too
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, check=False)


def _in_ns(ns: str, *args: str, log: Path) -> subprocess.Popen:
    """``python -m swarm_fdir.app.cli ARGS`` inside namespace ``ns`` (``ip netns exec`` execs: same pid)."""
    fh = open(log, "w")  # noqa: SIM115 - closed with the process by the test's cleanup
    cmd = ["ip", "netns", "exec", ns, sys.executable, "-m", "swarm_fdir", *args]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, text=True)


def _start_router(names, addrs, log: Path) -> subprocess.Popen:
    endpoint = f"tcp/{addrs['router']}:{PORT}"
    router = _in_ns(names["router"], "router", "--listen", endpoint, log=log)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # a client fails at once if its router is not listening
        ss = subprocess.run(
            ["ip", "netns", "exec", names["router"], "ss", "-ltnH"],
            capture_output=True,
            text=True,
            check=False,
        )
        if f"{addrs['router']}:{PORT}" in ss.stdout:
            return router
        time.sleep(0.1)
    raise AssertionError(f"router not listening: {log.read_text()[-1000:]}")


@pytest.fixture(scope="module")
def scenario(tmp_path_factory) -> Path:
    """The short scenario cut to 150 s (it keeps the agent-link changes at ~112 s and ~147 s)."""
    return variant(tmp_path_factory.mktemp("scn"), "mh", duration_s=150.0)


def _start_nodes(
    names, addrs, scenario: Path, out: Path, run_id: str, *extra: str
) -> dict[str, subprocess.Popen]:
    """Start sim, comms and ground in the ground namespace and each agent in its own, as clients."""
    endpoint = f"tcp/{addrs['router']}:{PORT}"
    common = ["--scenario", str(scenario), "--run-id", run_id, "--out", str(out), "--no-viz"]
    common += ["--client", "--connect", endpoint]
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    procs = {}
    for node in ("comms", "ground"):
        procs[node] = _in_ns(names["ground"], node, *common, log=logs / f"{node}.log")
    for i in range(N_AGENTS):
        node = f"agent-{i}"
        procs[node] = _in_ns(
            names[node], "agent", "--id", str(i), *common, log=logs / f"{node}.log"
        )
    procs["sim"] = _in_ns(names["ground"], "sim", *common, *extra, log=logs / "sim.log")
    return procs


def _stop_all(procs: dict[str, subprocess.Popen]) -> None:
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    for proc in procs.values():
        stop_process(proc, timeout=15)


def _results(scenario: Path, out: Path, run_id: str) -> tuple[list[dict], dict]:
    loaded = load_scenario(scenario)
    events = merge_events(out, loaded.agents.count)
    return events, build_summary(out, loaded, run_id, wall_time_s=0.0, mode="processes")


def test_multi_host_run_equals_the_single_host_run(netns, scenario, tmp_path) -> None:
    names, addrs = netns
    out = tmp_path / "mh"
    out.mkdir()
    router = _start_router(names, addrs, tmp_path / "router.log")
    procs = _start_nodes(names, addrs, scenario, out, "mh")
    try:
        procs["sim"].wait(timeout=180)
        for proc in procs.values():
            proc.wait(timeout=30)
    finally:
        _stop_all({**procs, "router": router})
    logs = {n: (out / "logs" / f"{n}.log").read_text()[-1500:] for n in procs}
    assert {n: p.returncode for n, p in procs.items()} == dict.fromkeys(procs, 0), logs
    events, summary = _results(scenario, out, "mh")
    clean_events, clean_summary = run_inprocess(load_scenario(scenario), tmp_path / "single")
    assert summary["complete"] and summary["ticks"] == 150
    assert events == clean_events
    assert comparable(summary) == comparable(clean_summary)


@pytest.mark.gate
def test_router_restart_mid_run_gives_the_uninterrupted_results(netns, scenario, tmp_path) -> None:
    """SIGKILL the router mid-run and start a new one (issue 15 #7): every node's link drops, the
    sim waits for the nodes to come back instead of dropping them, and every node publishes its
    current tick's messages again once a token reappears (the in-flight ones died with the
    router; receivers drop the duplicates). The run completes with the uninterrupted run's events
    and summary (the rejection counters aside: the re-sent duplicates are counted there)."""
    names, addrs = netns
    out = tmp_path / "restart"
    out.mkdir()
    router = _start_router(names, addrs, tmp_path / "router1.log")
    procs = _start_nodes(names, addrs, scenario, out, "rr", "--realtime-factor", "20")
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (out / "parts" / "ground.events.jsonl").exists():
            time.sleep(0.1)
        time.sleep(2.0)
        router.kill()
        router.wait()
        router = _start_router(names, addrs, tmp_path / "router2.log")
        code = procs["sim"].wait(timeout=180)
        for proc in procs.values():
            proc.wait(timeout=60)
    finally:
        _stop_all({**procs, "router": router})
    full = {n: (out / "logs" / f"{n}.log").read_text() for n in procs}
    logs = {n: text[-1500:] for n, text in full.items()}
    assert code == 0, logs["sim"]
    assert {n: p.returncode for n, p in procs.items()} == dict.fromkeys(procs, 0), logs
    # Whether the sim sees every token vanish depends on how fast the new router is up (a
    # restart within the lease loses only the in-flight messages, which the re-sends replace):
    # either way the outcome below must hold; if it saw the loss, it must have seen the return.
    if "connection to the Zenoh network lost" in full["sim"]:
        assert "every node is back" in full["sim"], logs["sim"]
    events, summary = _results(scenario, out, "rr")
    clean_events, clean_summary = run_inprocess(load_scenario(scenario), tmp_path / "single")
    assert summary["complete"] and summary["ticks"] == 150
    assert events == clean_events
    strip = comparable_results
    assert strip(summary) == strip(clean_summary)


_FULL_OUTAGES = os.environ.get("FDIR_OUTAGE_FULL") == "1"


@pytest.mark.parametrize(
    "down_s",
    [
        pytest.param(5.0, marks=pytest.mark.gate),
        pytest.param(
            15.0,
            marks=[
                pytest.mark.gate,
                pytest.mark.skipif(not _FULL_OUTAGES, reason="FDIR_OUTAGE_FULL=1"),
            ],
        ),
        pytest.param(
            29.0,
            marks=[
                pytest.mark.gate,
                pytest.mark.skipif(not _FULL_OUTAGES, reason="FDIR_OUTAGE_FULL=1"),
            ],
        ),
        pytest.param(31.0, marks=pytest.mark.gate),
    ],
)
def test_router_down_for_seconds(netns, scenario, tmp_path, down_s) -> None:
    """Issue 35 #2: the router killed and restarted ``down_s`` later. Within the documented bound
    (``runtime.RECONNECT_S`` = 30 s, the barrier timeout 30 s) the run gives the uninterrupted
    run's results (before: 4 s already aborted -- the 2 s grace for the sim's token was counted
    from its loss, not from the link's return, and the peers are visible before the token is
    re-announced); beyond it a clean abort that names the router. In ``make test``: 5 s and 31 s
    (about a minute and a half); 15 s and 29 s with ``FDIR_OUTAGE_FULL=1``."""
    names, addrs = netns
    out = tmp_path / "down"
    out.mkdir()
    started = time.monotonic()
    router = _start_router(names, addrs, tmp_path / "router1.log")
    startup_s = time.monotonic() - started  # the new router is down this long after its start
    procs = _start_nodes(names, addrs, scenario, out, "rd", "--realtime-factor", "20")
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (out / "parts" / "ground.events.jsonl").exists():
            time.sleep(0.1)
        time.sleep(2.0)
        router.kill()
        router.wait()
        time.sleep(max(0.0, down_s - startup_s))  # not listening for down_s in all
        router = _start_router(names, addrs, tmp_path / "router2.log")
        code = procs["sim"].wait(timeout=180)
        for proc in procs.values():
            proc.wait(timeout=60)
    finally:
        _stop_all({**procs, "router": router})
    full = {n: (out / "logs" / f"{n}.log").read_text() for n in procs}
    logs = {n: text[-1500:] for n, text in full.items()}
    events, summary = _results(scenario, out, "rd")
    if down_s < 30.0:
        assert code == 0, logs["sim"]
        assert {n: p.returncode for n, p in procs.items()} == dict.fromkeys(procs, 0), logs
        clean_events, clean_summary = run_inprocess(load_scenario(scenario), tmp_path / "single")
        assert summary["complete"] and events == clean_events
        strip = comparable_results
        assert strip(summary) == strip(clean_summary)
    else:
        assert code == 1, logs["sim"]
        assert not summary["complete"]
        assert "router down?" in (summary["reason"] or "") + full["sim"], logs["sim"]
