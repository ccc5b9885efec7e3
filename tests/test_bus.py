"""Loopback tests of the transport adapter ``wire.bus`` with real OS processes.

Every child is ``sys.executable`` running a small helper script written into ``tmp_path``; it
talks to the test through stdout lines (``READY``, ``GOT <json>``...) and exits when its stdin is
closed.  Every endpoint is ``tcp/127.0.0.1:<free port>`` and multicast scouting is off (the bus
never enables it).  Children are always killed in a ``finally`` (the ``procs`` fixture).
"""

from __future__ import annotations

import contextlib
import json
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the project is not necessarily installed in the venv
    sys.path.insert(0, str(ROOT))

from swarm_fdir.wire.bus import (  # noqa: E402
    BusConfig,
    BusError,
    Event,
    client_config,
    free_tcp_port,
    open_bus,
    peer_config,
    run_router,
)

HELPER = r"""
import json, sys
from swarm_fdir.wire.bus import BusConfig, open_bus, run_router

def say(*args):
    print(*args, flush=True)

spec = json.loads(sys.argv[1])
role = spec["role"]
if role == "router":
    run_router(tuple(spec["listen"]), on_ready=lambda: say("READY"))
    sys.exit(0)

cfg = BusConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in spec["cfg"].items()})
with open_bus(cfg) as bus:
    for token in spec.get("tokens", []):
        bus.declare_token(token)
    if role == "hold":
        say("READY", bus.zid)
        sys.stdin.read()
    elif role == "sub":
        if spec.get("gate"):
            say("OPEN", bus.zid)
            sys.stdin.readline()
        for key in spec["keys"]:
            bus.subscribe(key)
        say("READY", bus.zid)
        got = []
        while len(got) < spec["n"]:
            ev = bus.get(spec.get("idle_s", 5.0))
            if ev is None:
                break
            got.append([ev.key, int.from_bytes(ev.payload[:8], "big")])
        say("GOT", json.dumps(got))
        say("PEERS", json.dumps(bus.peers()))
        sys.stdin.read()
    elif role == "pub":
        for key in spec["keys"]:
            if not bus.wait_for_subscribers(key, 10.0):
                say("NOMATCH", key)
                sys.exit(1)
        say("MATCHED", bus.zid)
        keys, pad = spec["keys"], b"x" * (spec.get("size", 200) - 8)
        for i in range(spec["n"]):
            bus.put(keys[i % len(keys)], i.to_bytes(8, "big") + pad)
        say("SENT")
        sys.stdin.read()
    elif role == "echo":
        bus.subscribe(spec["in"])
        if not bus.wait_for_subscribers(spec["out"], 10.0):
            say("NOMATCH", spec["out"])
            sys.exit(1)
        say("READY", bus.zid)
        while (ev := bus.get(spec.get("idle_s", 10.0))) is not None:
            bus.put(spec["out"], ev.payload)
"""


class Child:
    """A helper subprocess with a line-oriented stdout reader thread."""

    def __init__(self, script: Path, spec: dict) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(script), json.dumps(spec)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
            env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        )
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def expect(self, word: str, timeout_s: float = 10.0) -> str:
        """Wait for a line starting with ``word``; return the rest of it."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no {word!r} line from child {self.proc.args}") from None
            head, _, rest = line.partition(" ")
            if head == word:
                return rest
            if head in ("NOMATCH",):
                raise AssertionError(f"child reported {line!r}")

    def send(self, line: str) -> None:
        """Write one line to the child's stdin."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def stop(self) -> None:
        """Close stdin (the child then closes its bus and exits); kill it if it lingers."""
        if self.proc.poll() is None:
            try:
                assert self.proc.stdin is not None
                self.proc.stdin.close()
                self.proc.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self.kill()

    def kill(self) -> None:
        """SIGKILL the child (also ends a stopped one) and reap it."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=5)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator:
    """Factory of helper children; every child is killed at the end of the test."""
    script = tmp_path / "bus_helper.py"
    script.write_text(HELPER)
    children: list[Child] = []

    def spawn(**spec: object) -> Child:
        child = Child(script, dict(spec))
        children.append(child)
        return child

    try:
        yield spawn
    finally:
        for child in children:
            with contextlib.suppress(Exception):  # keep killing the others
                child.kill()


def endpoint() -> str:
    """A fresh loopback TCP endpoint."""
    return f"tcp/127.0.0.1:{free_tcp_port()}"


def inversions(seqs: list[int]) -> int:
    """Number of adjacent pairs out of order."""
    return sum(1 for a, b in zip(seqs, seqs[1:], strict=False) if b < a)


# -- in-process ------------------------------------------------------------------------------


def test_config_validation() -> None:
    with pytest.raises(BusError):
        BusConfig(mode="router")  # type: ignore[arg-type]
    with pytest.raises(BusError):
        BusConfig(mode="client")  # a client needs a router to connect to
    with pytest.raises(BusError):
        BusConfig(mode="client", connect=("tcp/127.0.0.1:1",), listen=("tcp/127.0.0.1:2",))
    with pytest.raises(BusError):
        BusConfig(connect=("127.0.0.1:7447",))  # no protocol
    with pytest.raises(BusError):
        BusConfig(lease_ms=10)
    assert peer_config(connect=["tcp/127.0.0.1:1"]).connect == ("tcp/127.0.0.1:1",)
    assert client_config(connect=["tcp/127.0.0.1:1"]).mode == "client"
    port = free_tcp_port()
    assert 0 < port < 65536


def test_inbox_semantics_in_process() -> None:
    """Two sessions in one process: FIFO inbox, timeouts, close wakes a blocked get."""
    ep = endpoint()
    with open_bus(peer_config(listen=[ep])) as a, open_bus(peer_config(connect=[ep])) as b:
        assert a.peers() == [b.zid] and b.peers() == [a.zid]
        t = time.monotonic()
        assert b.get(0.05) is None and b.get(0) is None
        assert time.monotonic() - t < 1.0
        assert not a.wait_for_subscribers("x/1", 0.05)
        b.subscribe("x/**")
        assert a.wait_for_subscribers("x/1", 5.0) and a.has_subscribers("x/2")
        for i in range(5):
            a.put(f"x/{i % 2}", b"%d" % i)
        got = [b.get(5.0) for _ in range(5)]
        assert got == [Event(kind="sample", key=f"x/{i % 2}", payload=b"%d" % i) for i in range(5)]

        woke: list[Event | None] = []
        reader = threading.Thread(target=lambda: woke.append(b.get(None)))
        reader.start()
        time.sleep(0.05)
        b.close()
        reader.join(2.0)
        assert not reader.is_alive() and woke == [None]
        assert b.get(None) is None  # closed: never blocks
        b.close()  # idempotent
        with pytest.raises(BusError):
            b.put("x/1", b"late")


def test_run_router_in_a_thread_stops_on_event() -> None:
    ep = endpoint()
    stop, ready = threading.Event(), threading.Event()
    t = threading.Thread(target=run_router, args=((ep,), stop), kwargs={"on_ready": ready.set})
    t.start()
    try:
        assert ready.wait(5.0)
        with open_bus(client_config(connect=[ep])) as a, open_bus(client_config(connect=[ep])) as b:
            b.subscribe("r/x")
            assert a.wait_for_subscribers("r/x", 5.0)
            a.put("r/x", b"hello")
            assert b.get(5.0) == Event(kind="sample", key="r/x", payload=b"hello")
    finally:
        stop.set()
        t.join(5.0)
    assert not t.is_alive()


# -- two processes -------------------------------------------------------------------------


def test_two_processes_10k_messages_block_none_lost_in_order(procs) -> None:
    ep = endpoint()
    n = 10_000
    sub = procs(role="sub", cfg={"listen": [ep]}, keys=["t/data"], n=n)
    sub.expect("READY")
    with open_bus(peer_config(connect=[ep])) as bus:
        assert bus.wait_for_subscribers("t/data", 5.0)
        pad = b"x" * 192
        for i in range(n):
            bus.put("t/data", i.to_bytes(8, "big") + pad)
        got = json.loads(sub.expect("GOT", 20.0))
    assert [s for _, s in got] == list(range(n))
    assert {k for k, _ in got} == {"t/data"}


def test_put_before_subscription_is_not_guaranteed_wait_for_subscribers_is(procs) -> None:
    """A put before the remote subscriber is declared has no route: it is usually lost
    (always, measured on an idle machine) but may still be delivered when the receiver is slow
    enough to process it after declaring the subscriber (seen under CPU load).  After
    ``wait_for_subscribers`` returned True, delivery is guaranteed."""
    ep = endpoint()
    with open_bus(peer_config(listen=[ep])) as bus:
        sub = procs(role="sub", cfg={"connect": [ep]}, keys=["t/first"], n=3, idle_s=1.0, gate=1)
        sub_zid = sub.expect("OPEN")  # its session is up and connected, no subscriber yet
        assert sub_zid in bus.peers()
        assert not bus.has_subscribers("t/first")
        bus.put("t/first", (0).to_bytes(8, "big"))  # no route: not guaranteed
        sub.send("go")
        assert bus.wait_for_subscribers("t/first", 5.0)
        bus.put("t/first", (1).to_bytes(8, "big"))
        bus.put("t/first", (2).to_bytes(8, "big"))
        got = [s for _, s in json.loads(sub.expect("GOT"))]
    print(f"put before subscription delivered: {got[0] == 0}")
    assert got in ([1, 2], [0, 1, 2])


@pytest.mark.parametrize("topology", ["peer", "router"])
def test_cross_key_order_from_one_session_is_preserved(procs, topology: str) -> None:
    """One publisher session interleaves 4 keys; the inbox (4 subscriptions) sees wire order."""
    n, keys = 20_000, [f"t/k{i}" for i in range(4)]
    ep = endpoint()
    if topology == "router":
        procs(role="router", listen=[ep]).expect("READY")
        mine, theirs = client_config(connect=[ep]), {"mode": "client", "connect": [ep]}
    else:
        mine, theirs = peer_config(listen=[ep]), {"connect": [ep]}
    with open_bus(mine) as bus:
        for k in keys:
            bus.subscribe(k)
        pub = procs(role="pub", cfg=theirs, keys=keys, n=n)
        pub.expect("MATCHED")
        seqs: list[int] = []
        while len(seqs) < n and (ev := bus.get(10.0)) is not None:
            assert ev.key == keys[int.from_bytes(ev.payload[:8], "big") % 4]
            seqs.append(int.from_bytes(ev.payload[:8], "big"))
    assert len(seqs) == n
    assert inversions(seqs) == 0 and seqs == list(range(n))


# -- three processes -----------------------------------------------------------------------


def test_three_processes_connected_only_through_one_listener(procs) -> None:
    """C listens; A and B only connect to C; gossip links A and B directly; A -> B works."""
    ep = endpoint()
    c = procs(role="hold", cfg={"listen": [ep]})
    c_zid = c.expect("READY")
    b = procs(role="sub", cfg={"connect": [ep]}, keys=["t/ab"], n=100)
    b.expect("READY")
    a = procs(role="pub", cfg={"connect": [ep]}, keys=["t/ab"], n=100)
    a_zid = a.expect("MATCHED")
    got = json.loads(b.expect("GOT"))
    assert [s for _, s in got] == list(range(100))
    b_peers = json.loads(b.expect("PEERS"))
    assert set(b_peers) == {a_zid, c_zid}  # a direct A-B transport, found by gossip


# -- router --------------------------------------------------------------------------------


def test_router_two_clients_exchange_messages(procs) -> None:
    ep = endpoint()
    procs(role="router", listen=[ep]).expect("READY")
    with open_bus(client_config(connect=[ep])) as bus:
        bus.subscribe("r/pong")
        echo = procs(
            role="echo", cfg={"mode": "client", "connect": [ep]}, **{"in": "r/ping"}, out="r/pong"
        )
        echo.expect("READY")
        assert bus.wait_for_subscribers("r/ping", 5.0)
        n = 2000
        for i in range(n):
            bus.put("r/ping", i.to_bytes(8, "big"))
        back = []
        while len(back) < n and (ev := bus.get(5.0)) is not None:
            assert ev.kind == "sample" and ev.key == "r/pong"
            back.append(int.from_bytes(ev.payload, "big"))
        assert back == list(range(n))
        # Clients only talk to the router: no peer transport between the two clients.
        assert len(bus.peers()) == 1


# -- liveliness ----------------------------------------------------------------------------


def _expect_event(bus, kind: str, key: str, timeout_s: float) -> float:
    """Wait for a liveliness event; return the time it took."""
    t0 = time.monotonic()
    while (left := timeout_s - (time.monotonic() - t0)) > 0:
        ev = bus.get(left)
        if ev is not None and ev.kind == kind and ev.key == key:
            return time.monotonic() - t0
    raise AssertionError(f"no {kind} event for {key} within {timeout_s} s")


def test_liveliness_sigkill_gives_gone_within_one_second(procs) -> None:
    ep = endpoint()
    with open_bus(peer_config(listen=[ep])) as bus:
        bus.watch_liveliness("alive/**")
        child = procs(role="hold", cfg={"connect": [ep]}, tokens=["alive/agent-1"])
        child.expect("READY")
        _expect_event(bus, "alive", "alive/agent-1", 5.0)
        child.proc.send_signal(signal.SIGKILL)
        dt = _expect_event(bus, "gone", "alive/agent-1", 1.0)
        print(f"SIGKILL -> gone after {dt * 1000:.1f} ms")


def test_liveliness_sigstop_detected_at_the_stopped_peers_lease(procs) -> None:
    """A stopped process is only seen gone when *its own announced* lease expires."""
    ep = endpoint()
    with open_bus(peer_config(listen=[ep])) as bus:  # our lease (3 s) does not matter here
        bus.watch_liveliness("alive/**")
        child = procs(role="hold", cfg={"connect": [ep], "lease_ms": 1000}, tokens=["alive/s"])
        child.expect("READY")
        _expect_event(bus, "alive", "alive/s", 5.0)
        child.proc.send_signal(signal.SIGSTOP)
        dt = _expect_event(bus, "gone", "alive/s", 3.0)
        print(f"SIGSTOP (lease 1000 ms) -> gone after {dt * 1000:.0f} ms")
        assert 0.5 < dt < 2.0


def test_stopped_peer_under_traffic_put_is_bounded_gone_arrives_close_is_bounded(procs) -> None:
    """Flooding a SIGSTOPped subscriber: put blocks <= block_timeout_ms, its token goes, and
    close returns within close_timeout_s even in Zenoh's occasional ~10 s teardown case."""
    ep = endpoint()
    cfg = peer_config(listen=[ep], lease_ms=1000, block_timeout_ms=1000, close_timeout_s=1.0)
    bus = open_bus(cfg)
    try:
        bus.watch_liveliness("alive/**")
        child = procs(
            role="sub",
            cfg={"connect": [ep], "lease_ms": 1000},
            keys=["t/s"],
            n=10**9,
            idle_s=60.0,
            tokens=["alive/s"],
        )
        child.expect("READY")
        _expect_event(bus, "alive", "alive/s", 5.0)
        assert bus.wait_for_subscribers("t/s", 5.0)
        child.proc.send_signal(signal.SIGSTOP)
        worst, gone_after, t0, pad = 0.0, None, time.monotonic(), b"x" * 200
        while gone_after is None and time.monotonic() - t0 < 5.0:
            for _ in range(100):
                t = time.monotonic()
                bus.put("t/s", pad)
                worst = max(worst, time.monotonic() - t)
            ev = bus.get(0)
            if ev is not None and ev.kind == "gone":
                gone_after = time.monotonic() - t0
        print(f"SIGSTOP under traffic: worst put {worst:.2f} s, gone after {gone_after} s")
        # Upper bounds with head-room for a loaded 2-core CI machine: what is tested is that
        # put is bounded by block_timeout_ms (not the 5 s loop) and close by close_timeout_s
        # (not Zenoh's ~10 s teardown), not how fast this machine is.
        assert 0.8 < worst < 2.5
        assert gone_after is not None and gone_after < 3.5
    finally:
        t = time.monotonic()
        bus.close()
        assert time.monotonic() - t < 3.0


def test_close_is_prompt_when_peers_died(procs) -> None:
    ep = endpoint()
    bus = open_bus(peer_config(listen=[ep]))
    bus.watch_liveliness("alive/**")
    child = procs(role="hold", cfg={"connect": [ep]}, tokens=["alive/x"])
    child.expect("READY")
    _expect_event(bus, "alive", "alive/x", 5.0)
    child.kill()
    t = time.monotonic()
    bus.close()
    assert time.monotonic() - t < 1.0


def test_shared_memory_transport_is_off_unless_asked() -> None:
    """Zenoh's implicit SHM pools (16 MiB per peer, mapped by every receiver) stay off;
    ``extra`` can turn them back on (docs/protocol.md "Transport")."""
    from swarm_fdir.wire.bus import _zenoh_config

    common = {
        "lease_ms": 3000,
        "keep_alive": 4,
        "block_timeout_ms": 3000,
        "gossip": True,
        "connect_retry_ms": (100, 1000),
    }
    off = _zenoh_config("peer", (), (), **common)
    assert off.get_json("transport/shared_memory/enabled") == "false"
    on = _zenoh_config(
        "peer", (), (), **common, extra=(("transport/shared_memory/enabled", "true"),)
    )
    assert on.get_json("transport/shared_memory/enabled") == "true"


def test_free_ports_are_outside_the_ephemeral_range_and_bindable() -> None:
    """Listen ports come from outside the range outgoing connections draw from (a parallel
    run's connection cannot take one before the listener binds it)."""
    import socket

    from swarm_fdir.wire.bus import LISTEN_PORTS, _ephemeral_range

    low, high = _ephemeral_range()
    ports = {free_tcp_port() for _ in range(20)}
    assert len(ports) > 10  # drawn at random, not the same one each time
    for port in ports:
        assert LISTEN_PORTS[0] <= port < LISTEN_PORTS[1] and not low <= port <= high
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", port))  # free when handed out
