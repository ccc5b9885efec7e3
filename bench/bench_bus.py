"""Benchmark of ``wire.bus`` between two OS processes on loopback.

Prints the one-way throughput (messages/s of ``--size``-byte payloads, reliable + BLOCK, none
lost) and the ping-pong round-trip latency (p50 / p99), peer to peer or through a router::

    .venv/bin/python bench/bench_bus.py            # peer to peer
    .venv/bin/python bench/bench_bus.py --router   # both processes are clients of a router

The child process is this same file run with ``--child`` (a counting subscriber, then an echo).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from swarm_fdir.wire.bus import (  # noqa: E402
    BusConfig,
    client_config,
    free_tcp_port,
    open_bus,
    peer_config,
    run_router,
)

THR_KEY, PING_KEY, PONG_KEY = "bench/thr", "bench/ping", "bench/pong"


def child(cfg: BusConfig, n: int) -> None:
    """Count ``n`` samples on THR_KEY and report the receive rate, then echo PING -> PONG."""
    with open_bus(cfg) as bus:
        bus.subscribe(THR_KEY)
        bus.subscribe(PING_KEY)
        if not bus.wait_for_subscribers(PONG_KEY, 10.0):
            raise SystemExit("nobody subscribes to the pong key")
        print("READY", flush=True)
        count, t_first = 0, 0.0
        while count < n:
            ev = bus.get(10.0)
            if ev is None:
                break
            if count == 0:
                t_first = time.perf_counter()
            count += 1
        t_last = time.perf_counter()
        print("THR", json.dumps({"count": count, "seconds": t_last - t_first}), flush=True)
        while (ev := bus.get(10.0)) is not None:
            if ev.key == PING_KEY:
                bus.put(PONG_KEY, ev.payload)


def run_router_child(listen: str) -> None:
    """Run a router on ``listen`` until SIGTERM."""
    run_router((listen,), on_ready=lambda: print("READY", flush=True))


def spawn(*args: str) -> subprocess.Popen[str]:
    """Start this file in a child process with the given arguments."""
    return subprocess.Popen(
        [sys.executable, __file__, *args],
        stdout=subprocess.PIPE,
        text=True,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )


def expect(proc: subprocess.Popen[str], word: str) -> str:
    """Read child lines until one starts with ``word``; return the rest."""
    assert proc.stdout is not None
    for line in proc.stdout:
        head, _, rest = line.strip().partition(" ")
        if head == word:
            return rest
    raise RuntimeError(f"child exited before printing {word}")


def main() -> None:
    """Run the benchmark (or the child role) according to the command line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000, help="messages for the throughput run")
    ap.add_argument("--size", type=int, default=200, help="payload bytes")
    ap.add_argument("--pings", type=int, default=5_000, help="round trips for the latency run")
    ap.add_argument("--router", action="store_true", help="go through a router (clients)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--router-child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.router_child:
        run_router_child(args.router_child)
        return
    if args.child:
        spec = json.loads(args.child)
        mode = spec.pop("mode")
        cfg = client_config(**spec) if mode == "client" else peer_config(**spec)
        child(cfg, args.n)
        return

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    procs: list[subprocess.Popen[str]] = []
    try:
        if args.router:
            procs.append(spawn("--router-child", ep))
            expect(procs[-1], "READY")
            mine, theirs = client_config(connect=[ep]), {"mode": "client", "connect": [ep]}
        else:
            mine, theirs = peer_config(listen=[ep]), {"mode": "peer", "connect": [ep]}
        with open_bus(mine) as bus:
            bus.subscribe(PONG_KEY)
            procs.append(spawn("--child", json.dumps(theirs), "--n", str(args.n)))
            echo = procs[-1]
            expect(echo, "READY")
            assert bus.wait_for_subscribers(THR_KEY, 10.0)
            payload = b"x" * args.size
            t0 = time.perf_counter()
            for _ in range(args.n):
                bus.put(THR_KEY, payload)
            t_sent = time.perf_counter() - t0
            thr = json.loads(expect(echo, "THR"))
            assert bus.wait_for_subscribers(PING_KEY, 10.0)
            rtts: list[float] = []
            for i in range(args.pings + 100):
                t = time.perf_counter()
                bus.put(PING_KEY, i.to_bytes(8, "big") + payload[8:])
                ev = bus.get(5.0)
                if ev is None:
                    raise RuntimeError("ping lost")
                if i >= 100:  # warm-up
                    rtts.append(time.perf_counter() - t)
        rtts.sort()
        q = statistics.quantiles(rtts, n=100)
        where = "through a router (client-router-client)" if args.router else "peer to peer"
        print(f"wire.bus bench, {where}, {args.size}-byte payloads, reliable + BLOCK")
        print(
            f"  one-way: {thr['count']}/{args.n} received, "
            f"{thr['count'] / thr['seconds']:,.0f} msg/s at the receiver "
            f"(sender put rate {args.n / t_sent:,.0f} msg/s)"
        )
        print(
            f"  round trip ({args.pings} ping-pongs): p50 {q[49] * 1e3:.3f} ms, "
            f"p99 {q[98] * 1e3:.3f} ms, max {rtts[-1] * 1e3:.3f} ms"
        )
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == "__main__":
    main()
