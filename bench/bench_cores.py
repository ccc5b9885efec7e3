"""The model's cost per core, without transport: every core's ``step()`` on a recorded input stream.

One in-process run of the scenario (the harness's routing, inlined) records, for every core, the
encoded messages it accepts between two steps. Each core is then rebuilt and replayed
``--repeat`` times on its own recording: the inputs are decoded beforehand, so the figure is the
core's own ``step()`` (the model: visibility, pointing, information maps, FDIR), and decode and
encode are timed apart on the same messages. The replay checks that every step publishes the
same bytes as in the recording (a replay is deterministic). Times are the main thread's CPU
time (``time.thread_time``), minimum over repeats, to read through a noisy, shared machine.

Usage: ``python bench/bench_cores.py [--scenario scenarios/default.toml] [--duration-s 600]
[--repeat 3]``.
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import json
import platform
import pstats
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

import swarm_fdir
from swarm_fdir.agents import node as agent_node
from swarm_fdir.comms import node as comms_node
from swarm_fdir.ground import node as ground_node
from swarm_fdir.sim import node as sim_node
from swarm_fdir.wire import keys
from swarm_fdir.wire.schema import decode, encode
from swarm_fdir.wire.worldcache import world_for

Recording = list[tuple[list[bytes], list[bytes]]]  # per step: (inputs before it, outputs)


def build_cores(scenario) -> list[tuple[str, object]]:
    """Every core of the scenario in the harness's stepping order."""
    world = world_for(scenario)
    sim = sim_node.build_core(scenario, world)
    agents = [agent_node.build_core(scenario, i, world) for i in range(scenario.agents.count)]
    return [
        (keys.SIM, sim),
        (keys.COMMS, comms_node.build_core(scenario)),
        *[(a.node, a) for a in agents],
        (keys.GROUND, ground_node.build_core(scenario, world)),
    ]


def record(scenario) -> tuple[dict[str, Recording], dict[str, bytes]]:
    """Run in process (the harness's schedule) and record each core's inputs and outputs.

    Also returns each core's events and summary, canonical JSON (for ``--digest``)."""
    nodes = build_cores(scenario)
    sim = nodes[0][1]
    subscribers: dict[tuple, list[str]] = defaultdict(list)
    for name, core in nodes:
        for topic in core.subscriptions():
            subscribers[topic].append(name)
    cores = dict(nodes)
    pending: dict[str, list[bytes]] = {name: [] for name in cores}
    recs: dict[str, Recording] = {name: [] for name in cores}
    progressed = True
    while progressed and not sim.finished:
        progressed = False
        for name, core in nodes:
            while core.ready() and not core.stopped:
                published = core.step()
                outputs = [encode(msg) for _, msg in published]
                recs[name].append((pending[name], outputs))
                pending[name] = []
                for data, (topic, _) in zip(outputs, published, strict=True):
                    for sub in subscribers.get(topic, []):
                        cores[sub].accept(decode(data))
                        pending[sub].append(data)
                progressed = True
    results = {
        name: json.dumps(
            [[e.as_dict() for e in core.events], core.summary()], sort_keys=True, default=str
        ).encode()
        for name, core in nodes
    }
    return recs, results


def replay(scenario, name: str, rec: Recording) -> dict[str, float]:
    """Seconds in decode, step and encode of core ``name`` replayed on ``rec``."""
    core = dict(build_cores(scenario))[name]
    t0 = time.thread_time()
    decoded = [[decode(d) for d in inputs] for inputs, _ in rec]
    t_decode = time.thread_time() - t0
    t_step = t_encode = 0.0
    for msgs, (_, expected) in zip(decoded, rec, strict=True):
        for msg in msgs:
            if msg is not None:
                core.accept(msg)
        core.ready()  # the protocol's own call before a step (a query; the sim's step closes its barrier)
        t0 = time.thread_time()
        out = core.step()
        t1 = time.thread_time()
        data = [encode(m) for _, m in out]
        t_encode += time.thread_time() - t1
        t_step += t1 - t0
        if data != expected:
            raise SystemExit(f"{name}: replay diverged from the recording")
    return {"decode": t_decode, "step": t_step, "encode": t_encode}


def check_digest(recs: dict[str, Recording], results: dict[str, bytes], path: Path) -> None:
    """Write the per-core digests of the recorded outputs, events and summaries to ``path``, or
    compare with it."""
    got = {
        name: hashlib.sha256(
            b"".join(d for _, outs in rec for d in outs) + results[name]
        ).hexdigest()
        for name, rec in recs.items()
    }
    if not path.exists():
        path.write_text(json.dumps(got, indent=1))
        print(f"digests written to {path}")
        return
    stored = json.loads(path.read_text())
    diff = sorted(name for name in got if stored.get(name) != got[name])
    print(f"digests vs {path}: " + (f"DIFFER for {diff}" if diff else "identical"))


def main() -> None:
    """Record, replay and print per-core figures (µs per tick)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="scenarios/default.toml")
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--repeat", type=int, default=3, help="replays per core (0: record only)")
    ap.add_argument("--profile", metavar="CORE", help="print a cProfile of this core's replay")
    ap.add_argument(
        "--digest",
        metavar="FILE",
        help="write the digest of every core's outputs to FILE, or compare with it if it exists",
    )
    args = ap.parse_args()
    scenario = swarm_fdir.override(
        swarm_fdir.load_scenario(args.scenario), {"time.duration_s": args.duration_s}
    )
    print(
        f"machine: {platform.machine()} python {platform.python_version()} numpy {np.__version__}"
    )
    recs, results = record(scenario)
    ticks = len(recs[keys.SIM])
    if args.digest:
        check_digest(recs, results, Path(args.digest))
    if args.repeat == 0:
        return
    if args.profile:
        profile = cProfile.Profile()
        profile.runcall(replay, scenario, args.profile, recs[args.profile])
        pstats.Stats(profile).sort_stats("tottime").print_stats(30)
        return
    print(f"{args.scenario}: {ticks} ticks recorded; min of {args.repeat} replays, µs per tick")
    print(f"{'core':10s} {'steps':>6s} {'step':>9s} {'decode':>9s} {'encode':>9s}")
    total: dict[str, float] = defaultdict(float)
    for name, rec in recs.items():
        best: dict[str, float] = {}
        for _ in range(args.repeat):
            for key, value in replay(scenario, name, rec).items():
                best[key] = min(best.get(key, value), value)
        for key, value in best.items():
            total[key] += value
        row = " ".join(f"{best[k] / ticks * 1e6:9.1f}" for k in ("step", "decode", "encode"))
        print(f"{name:10s} {len(rec):6d} {row}")
    row = " ".join(f"{total[k] / ticks * 1e6:9.1f}" for k in ("step", "decode", "encode"))
    print(f"{'all':10s} {'':6s} {row}   sum {sum(total.values()) / ticks * 1e6:.1f}")


if __name__ == "__main__":
    main()
