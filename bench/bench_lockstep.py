"""Message-path benchmark: the co-simulation's lockstep with empty work, as separate processes.

The same topology, keys pattern and messages as a real run (docs/protocol.md "Lockstep"), with no
model at all: a sim, a comms proxy, a ground and N agents, each its own OS process on one Zenoh
network (peers on loopback, or clients of a router with ``--router``). Per tick, the protocol
before the ground left the critical path (``--protocol 3``; a tick with no radio mail for the
agents, the common case):

* sim(k) waits for step(k-1) from every agent, the ground's tx(k-1) and comms' mail(k), then
  publishes frame(k) (the truth, to comms) and sensor(k) to each agent on its own key;
* comms(k) waits for frame(k-1), step(k-1) from every agent and the ground's tx(k-1), then
  publishes rx(k) to the ground and mail(k) to the sim;
* agent i(k) waits for sensor(k), then publishes step(k);
* ground(k) waits for rx(k), then publishes tx(k) (to comms and the sim).

``--protocol 4`` (today, the default) is 3 with the ground off the critical path: the ground reads comms'
mail(k) as its clock and gets rx(k) and publishes tx(k) only at its sync ticks (every
``GROUND_SYNC_TICKS`` and the last; a real run adds the ticks with packets for it), and the sim
and comms wait for the ground's tx(k) only after those ticks.

``--protocol 2`` is issue 16's first frame protocol: one frame(k) carrying the truth and every
agent's encoded sensor part, read by comms and every agent (each agent unpacks the envelope and
decodes its own part), so every reader receives all N parts.

``--protocol 1`` is the lockstep before issue 16 (4N + 3 messages per tick): sim(k) waits for
actuation(k-1) and the ground's tx(k-1) and publishes sensor(k) to each agent and truth(k);
comms(k) waits for truth(k-1) and every tx(k-1) and publishes rx(k) to every node; agent i(k)
waits for sensor(k) and rx(k) and publishes tx(k) and actuation(k).

Every message is a real ``wire.schema`` message of a real run's size (a sensor frame with
``--pois-seen`` POIs, empty radio bundles), encoded per tick and decoded on receipt, so the
figure is the ceiling that transport + codec + lockstep put on a real run: lockstep ticks per
second with empty work. (A default-scenario sensor frame is ~7 kB, about 330 POIs seen; at
4,000 POIs about 26 kB.)

Usage: ``python bench/bench_lockstep.py [--agents 5 20] [--ticks 3000] [--router]
[--protocol 1|2|3|4] [--pois-seen 330]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench_bus import expect, run_router_child  # noqa: E402  (bench/ is on sys.path[0])

from swarm_fdir.wire import schema  # noqa: E402
from swarm_fdir.wire.bus import client_config, free_tcp_port, open_bus, peer_config  # noqa: E402

N_POIS_SEEN = [330]  # POIs in a sensor frame (``--pois-seen``; the default scenario's ~7 kB)


def _key(run: str, *parts: object) -> str:
    return "/".join(("lockstep", run, *map(str, parts)))


def _sensor(tick: int, agent: int) -> schema.SensorFrame:
    rng = np.random.default_rng(agent)
    v3 = (1.0, 2.0, 3.0)
    return schema.SensorFrame(
        src="sim",
        tick=tick,
        agent=agent,
        dt_s=1.0,
        nav_pos_lvlh_m=v3,
        nav_vel_lvlh_mps=v3,
        boresight_lvlh=(0.0, 0.6, 0.8),
        poi_idx=np.arange(N_POIS_SEEN[0]),
        sigma=rng.random(N_POIS_SEEN[0]) + 0.1,
        range_m=rng.random(N_POIS_SEEN[0]) * 100,
    )


def _frame(tick: int, n_agents: int) -> schema.Frame:
    """The sim's truth frame: the agents' positions."""
    return schema.Frame(
        src="sim",
        tick=tick,
        agent_ids=tuple(range(n_agents)),
        pos_lvlh_m=np.random.default_rng(0).random((n_agents, 3)),
    )


def _frame_with_parts(tick: int, n_agents: int) -> bytes:
    """Protocol 2's frame: the truth frame and every agent's encoded sensor frame, one envelope."""
    parts = [schema.encode(_sensor(tick, a)) for a in range(n_agents)]
    return msgpack.packb({"frame": schema.encode(_frame(tick, n_agents)), "parts": parts})


def _step(tick: int, agent: int) -> schema.AgentStep:
    return schema.AgentStep(
        src=f"agent-{agent}",
        tick=tick,
        agent=agent,
        boresight_cmd_lvlh=(0.0, 0.6, 0.8),
        target_poi=3,
    )


def _plan(name: str, run: str, agents: list[str], protocol: int):
    """(subscriptions, publications, inputs needed per tick) of one role."""
    if protocol == 1:
        if name == "sim":
            subs = [_key(run, a, "act") for a in agents] + [_key(run, "ground", "tx")]
            pubs = [_key(run, "sim", "sensor", a) for a in agents] + [_key(run, "sim", "truth")]
        elif name == "comms":
            subs = [_key(run, "sim", "truth")] + [_key(run, n, "tx") for n in (*agents, "ground")]
            pubs = [_key(run, "rx", n) for n in (*agents, "ground")]
        elif name == "ground":
            subs, pubs = [_key(run, "rx", "ground")], [_key(run, "ground", "tx")]
        else:
            subs = [_key(run, "sim", "sensor", name), _key(run, "rx", name)]
            pubs = [_key(run, name, "tx"), _key(run, name, "act")]
    elif name == "sim":
        subs = [_key(run, a, "step") for a in agents]
        subs += [_key(run, "ground", "tx"), _key(run, "comms", "mail")]
        pubs = [_key(run, "sim", "frame")]
        if protocol >= 3:
            pubs += [_key(run, "sim", "sensor", a) for a in agents]
    elif name == "comms":
        subs = [_key(run, "sim", "frame")] + [_key(run, a, "step") for a in agents]
        subs += [_key(run, "ground", "tx")]
        pubs = [_key(run, "rx", "ground"), _key(run, "comms", "mail")]
    elif name == "ground":
        subs, pubs = [_key(run, "rx", "ground")], [_key(run, "ground", "tx")]
        if protocol == 4:
            subs.append(_key(run, "comms", "mail"))
    else:
        sensor = _key(run, "sim", "frame") if protocol == 2 else _key(run, "sim", "sensor", name)
        subs, pubs = [sensor], [_key(run, name, "step")]
    return subs, pubs, len(subs)


def _sync(k: int, ticks: int) -> bool:
    """Protocol 4: the ground's sync ticks (``wire.lockstep.ground_sync_tick``)."""
    from swarm_fdir.wire.lockstep import ground_sync_tick

    return ground_sync_tick(k, ticks)


def _need(name: str, k: int, need: int, ticks: int, protocol: int) -> int:
    """Inputs ``name`` counts for tick ``k`` (protocol 4: the ground's tx only after its sync
    ticks; the ground's own: its mail from tick 1, its rx at sync ticks)."""
    if protocol != 4:
        return need
    if name in ("sim", "comms"):
        return need - (0 if _sync(k, ticks) else 1)
    if name == "ground":
        return (1 if k > 0 else 0) + (1 if _sync(k, ticks) else 0)
    return need


def _publish(  # noqa: ANN001
    bus, name: str, run: str, k: int, agents: list[str], protocol: int, ticks: int
) -> None:
    put = bus.put
    enc = schema.encode
    if protocol == 1:
        if name == "sim":
            for i, a in enumerate(agents):
                put(_key(run, "sim", "sensor", a), enc(_sensor(k, i)))
            put(_key(run, "sim", "truth"), enc(_frame(k, len(agents))))
        elif name == "comms":
            for n in (*agents, "ground"):
                put(_key(run, "rx", n), enc(schema.RxBundle(src="comms", tick=k, dst=n)))
        elif name == "ground":
            put(_key(run, "ground", "tx"), enc(schema.TxBundle(src="ground", tick=k)))
        else:
            i = int(name.split("-")[1])
            put(_key(run, name, "tx"), enc(schema.TxBundle(src=name, tick=k)))
            put(_key(run, name, "act"), enc(_step(k, i)))
    elif name == "sim" and protocol == 2:
        put(_key(run, "sim", "frame"), _frame_with_parts(k, len(agents)))
    elif name == "sim":
        put(_key(run, "sim", "frame"), enc(_frame(k, len(agents))))
        for i, a in enumerate(agents):
            put(_key(run, "sim", "sensor", a), enc(_sensor(k, i)))
    elif name == "comms":
        ground = protocol != 4 or _sync(k, ticks)
        if ground:
            put(_key(run, "rx", "ground"), enc(schema.RxBundle(src="comms", tick=k, dst="ground")))
        if k > 0:
            dst = ("ground",) if ground and protocol == 4 else ()
            put(_key(run, "comms", "mail"), enc(schema.Mail(src="comms", tick=k, dst=dst)))
    elif name == "ground":
        if protocol != 4 or _sync(k, ticks):
            put(_key(run, "ground", "tx"), enc(schema.TxBundle(src="ground", tick=k)))
    else:
        put(_key(run, name, "step"), enc(_step(k, int(name.split("-")[1]))))


def _tick_of(payload: bytes, reader: str) -> int:
    """The tick a received message counts for: a mail(k) belongs to the sim's barrier of k-1;
    of protocol 2's frame, comms decodes the truth and an agent its own part."""
    if not payload.startswith(b"\x82\xa5frame"):  # a schema message: its map starts with "v"
        msg = schema.decode(payload)
    else:
        envelope = msgpack.unpackb(payload)
        own = reader.startswith("agent-")
        msg = schema.decode(
            envelope["parts"][int(reader.split("-")[1])] if own else envelope["frame"]
        )
    if isinstance(msg, schema.Mail):
        return msg.tick if reader == "ground" else msg.tick - 1  # the ground's clock: tick k
    return msg.tick  # type: ignore[attr-defined]


def role(name: str, run: str, n_agents: int, ticks: int, cfg_json: str, protocol: int) -> None:
    """Run one process of the lockstep: ``sim``, ``comms``, ``ground`` or ``agent-<i>``."""
    spec = json.loads(cfg_json)
    mode = spec.pop("mode")
    spec["extra"] = tuple(tuple(kv) for kv in spec.get("extra", ()))
    cfg = client_config(**spec) if mode == "client" else peer_config(**spec)
    agents = [f"agent-{i}" for i in range(n_agents)]
    with open_bus(cfg) as bus:
        subs, pubs, need = _plan(name, run, agents, protocol)
        for key in subs:
            bus.subscribe(key)
        for key in pubs:
            if not bus.wait_for_subscribers(key, 30.0):
                raise SystemExit(f"{name}: nobody subscribes to {key}")
        print("READY", flush=True)
        if name == "sim":
            sys.stdin.readline()  # GO from the parent once every process is ready
        counts: dict[int, int] = {}

        def wait_for(tick: int, n: int) -> None:
            while counts.get(tick, 0) < n:
                ev = bus.get(30.0)
                if ev is None:
                    raise SystemExit(f"{name}: stalled at tick {tick}")
                t = _tick_of(ev.payload, name)
                counts[t] = counts.get(t, 0) + 1
            counts.pop(tick)

        t0 = time.perf_counter()
        # tick -1's inputs do not exist: sim and comms start at once, agents and ground wait
        start_now = name in ("sim", "comms")
        for k in range(ticks):
            if k > 0 or not start_now:
                tick = k - 1 if start_now else k
                wait_for(tick, _need(name, tick, need, ticks, protocol))
            _publish(bus, name, run, k, agents, protocol, ticks)
        if name == "sim":  # wait for the last tick's barrier (protocols 2-4: no mail after it)
            wait_for(ticks - 1, _need(name, ticks - 1, need, ticks, protocol) - (protocol >= 2))
            wall = time.perf_counter() - t0
            print("RESULT", json.dumps({"ticks": ticks, "wall_s": wall}), flush=True)
        else:
            time.sleep(0.5)  # let the last puts drain before the session closes


def _spawn(*args: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, __file__, *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )


def measure(
    n_agents: int,
    ticks: int,
    use_router: bool,
    express: bool = False,
    zenoh_extra: tuple[tuple[str, str], ...] = (),
    protocol: int = 2,
) -> dict[str, float]:
    """One lockstep run with ``n_agents``; returns ticks/s, ms/tick and CPU seconds."""
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    run = f"b{os.getpid()}n{n_agents}"
    procs: list[subprocess.Popen[str]] = []
    cpu0 = os.times()
    try:
        if use_router:
            procs.append(_spawn("--router-child", ep))
            expect(procs[-1], "READY")
            sim_cfg = other_cfg = {"mode": "client", "connect": [ep]}
        else:
            sim_cfg, other_cfg = {"mode": "peer", "listen": [ep]}, {"mode": "peer", "connect": [ep]}
        common = {"express": express, "extra": [list(kv) for kv in zenoh_extra]}
        sim_cfg, other_cfg = {**sim_cfg, **common}, {**other_cfg, **common}
        names = ["sim", "comms", "ground", *(f"agent-{i}" for i in range(n_agents))]
        for name in names:
            cfg = sim_cfg if name == "sim" else other_cfg
            procs.append(
                _spawn(
                    "--role",
                    name,
                    "--run",
                    run,
                    "--agents",
                    str(n_agents),
                    "--ticks",
                    str(ticks),
                    "--cfg",
                    json.dumps(cfg),
                    "--protocol",
                    str(protocol),
                    "--pois-seen",
                    str(N_POIS_SEEN[0]),
                )
            )
        for p in procs[-len(names) :]:
            expect(p, "READY")
        sim = procs[-len(names)]
        assert sim.stdin is not None
        sim.stdin.write("GO\n")
        sim.stdin.flush()
        result = json.loads(expect(sim, "RESULT"))
        for p in procs[-len(names) :]:
            p.wait(30)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
    cpu1 = os.times()
    cpu_s = (cpu1.children_user - cpu0.children_user) + (
        cpu1.children_system - cpu0.children_system
    )
    wall = result["wall_s"]
    return {
        "agents": n_agents,
        "ticks": ticks,
        "wall_s": wall,
        "ticks_per_s": ticks / wall,
        "ms_per_tick": 1e3 * wall / ticks,
        "cpu_s_all_processes": cpu_s,
        "messages_per_tick": {
            1: 4 * n_agents + 3,
            2: n_agents + 4,
            3: 2 * n_agents + 4,
            4: 2 * n_agents + 2,  # + 2 at the ground's sync ticks
        }[protocol],
    }


def ab_express(agents: list[int], ticks: int, use_router: bool, rounds: int) -> None:
    """Plain and express publishers run in turn; the ratio is taken pair by pair (drift)."""
    for n in agents:
        ratios = []
        for _ in range(rounds):
            plain = measure(n, ticks, use_router, express=False)
            fast = measure(n, ticks, use_router, express=True)
            ratios.append(plain["ms_per_tick"] / fast["ms_per_tick"])
            print(
                f"N={n}: plain {plain['ms_per_tick']:.2f} ms/tick ({plain['cpu_s_all_processes']:.1f}"
                f" CPU-s), express {fast['ms_per_tick']:.2f} ms/tick "
                f"({fast['cpu_s_all_processes']:.1f} CPU-s), plain/express {ratios[-1]:.2f}"
            )
        print(f"N={n}: median plain/express {float(np.median(ratios)):.2f} over {rounds} pairs")


def main() -> None:
    """Run the benchmark (or one child role) according to the command line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[5, 20])
    ap.add_argument("--ticks", type=int, default=3000)
    ap.add_argument("--router", action="store_true", help="every process a client of a router")
    ap.add_argument("--express", action="store_true", help="Zenoh express publishers")
    ap.add_argument(
        "--protocol",
        type=int,
        choices=(1, 2, 3, 4),
        default=4,
        help="4: 3 with the ground off the critical path (today); 3: truth frame, a sensor "
        "frame per agent, one step per agent, mail only, the ground every tick; 2: one frame "
        "with every agent's part; 1: the old 4N + 3",
    )
    ap.add_argument("--pois-seen", type=int, default=330, help="POIs in each sensor frame")
    ap.add_argument(
        "--ab-express",
        type=int,
        metavar="ROUNDS",
        help="alternate plain and express publishers ROUNDS times per N; print the paired ratios",
    )
    ap.add_argument(
        "--zenoh",
        action="append",
        default=[],
        metavar="KEY=JSON5",
        help="a raw Zenoh config override for every process (repeatable), e.g. "
        "transport/unicast/lowlatency=true",
    )
    ap.add_argument("--json", type=Path, help="also write the figures here")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--run", help=argparse.SUPPRESS)
    ap.add_argument("--cfg", help=argparse.SUPPRESS)
    ap.add_argument("--router-child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    N_POIS_SEEN[0] = args.pois_seen
    if args.router_child:
        run_router_child(args.router_child)
        return
    if args.role:
        role(args.role, args.run, args.agents[0], args.ticks, args.cfg, args.protocol)
        return
    print(
        f"lockstep message path, empty work: {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"{'clients of a router' if args.router else 'peers on loopback'}"
    )
    print(
        f"{'agents':>6} {'msgs/tick':>9} {'ticks/s':>9} {'ms/tick':>8} {'CPU-s':>7}  (ticks: {args.ticks})"
    )
    if args.ab_express:
        ab_express(args.agents, args.ticks, args.router, args.ab_express)
        return
    rows = []
    for n in args.agents:
        extra = tuple(tuple(kv.split("=", 1)) for kv in args.zenoh)
        row = measure(n, args.ticks, args.router, args.express, extra, args.protocol)  # type: ignore[arg-type]
        rows.append(row)
        print(
            f"{n:>6} {row['messages_per_tick']:>9} {row['ticks_per_s']:>9.0f} "
            f"{row['ms_per_tick']:>8.2f} {row['cpu_s_all_processes']:>7.1f}"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
