"""A router started by hand for one run ends with it: ``fdir router --run-id ID`` exits once the
sim of run ``ID`` has joined and every node of the run has left (``wire.bus.run_router``)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from swarm_fdir.wire import keys
from swarm_fdir.wire.bus import free_tcp_port, open_bus, peer_config, run_router
from tests.e2e_util import ROOT, SHORT, start_router, stop_process

CUT = ("--set", "time.duration_s=30", "--set", "fdir.consensus_interval_s=30")


def test_the_router_stops_only_after_the_sim_joined_and_every_node_left() -> None:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    stop = threading.Event()
    ended: list[bool] = []
    ready = threading.Event()
    router = threading.Thread(
        target=lambda: ended.append(
            run_router(
                (endpoint,),
                stop,
                until_left=(keys.alive_all("rl"), keys.alive("rl", keys.SIM)),
                on_ready=ready.set,
            )
        ),
        daemon=True,
    )
    router.start()
    assert ready.wait(10.0)
    try:
        with open_bus(peer_config(connect=(endpoint,))) as early:  # gives up before the sim
            early.declare_token(keys.alive("rl", "agent-0"))
            time.sleep(0.5)
        time.sleep(0.5)
        assert router.is_alive()  # no sim yet: the run has not happened
        with open_bus(peer_config(connect=(endpoint,))) as other:
            other.declare_token(keys.alive("other-run", keys.SIM))  # another run's sim
            with open_bus(peer_config(connect=(endpoint,))) as sim:
                sim.declare_token(keys.alive("rl", keys.SIM))
                with open_bus(peer_config(connect=(endpoint,))) as ground:
                    ground.declare_token(keys.alive("rl", keys.GROUND))
                    time.sleep(0.5)
                time.sleep(0.5)
                assert router.is_alive()  # the sim is still there
            router.join(timeout=10.0)
            assert not router.is_alive() and ended == [True]  # the other run's sim: not ours
    finally:
        stop.set()
        router.join(timeout=5.0)


def test_a_router_started_by_hand_for_a_run_ends_with_it(tmp_path) -> None:
    """The README's recipe with ``--run-id`` on the router: every process exits by itself."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    started = time.monotonic()
    router = start_router(endpoint, "--run-id", "r1", log=tmp_path / "router.log")
    common = ["--scenario", str(SHORT), "--run-id", "r1", "--out", str(tmp_path / "r1")]
    common += ["--connect", endpoint, "--no-viz", *CUT]
    nodes = [
        subprocess.Popen(
            [sys.executable, "-m", "swarm_fdir", *argv, *common],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for argv in (["sim"], ["comms"], ["ground"], ["agent", "--id", "0-4"])
    ]
    try:
        errs = [p.communicate(timeout=60)[1] for p in nodes]
        assert [p.returncode for p in nodes] == [0, 0, 0, 0], errs[0][-2000:]
        assert router.wait(timeout_s=15.0) == 0, router.log_tail()  # ended with the run
        assert "run r1 ended (every node left)" in router.log_tail(2000)
        assert (tmp_path / "r1" / "summary.json").is_file()
        assert time.monotonic() - started < 60.0
    finally:
        for p in nodes:
            stop_process(p)
        router.stop()
