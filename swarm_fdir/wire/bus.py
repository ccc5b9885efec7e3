"""Transport adapter: the one module of swarm-fdir that imports :mod:`zenoh`.

Every process shell (sim, agents, comms proxy, ground, launcher) talks to the others through a
:class:`Bus`: a Zenoh session plus one FIFO *inbox* that collects, in arrival order, the samples
of every subscription and the liveliness events of every watch.  Nothing else in the project
imports zenoh.

Guarantees and measured behaviour (eclipse-zenoh 1.10, loopback, see ``tests/test_bus.py``):

* Every publisher is ``Reliability.RELIABLE`` with ``CongestionControl.BLOCK`` (Zenoh's default
  ``DROP`` silently loses messages under load) and one fixed priority, and is declared once per
  key and cached.
* Order: the messages one session publishes reach a subscribing session in publication order,
  *also across different keys*, as long as they travel over one link (peer to peer, or client to
  router to client).  Zenoh serialises all data of one priority of one session into one TCP
  stream, and the subscription callbacks here run directly on the thread that decodes that
  stream (``Callback(..., indirect=False)``), so the inbox keeps that order.  Zenoh's default
  Python callbacks (``indirect=True``) would not: each subscriber gets its own Python thread, so
  samples of two subscriptions may be interleaved differently from the wire order.
* Callbacks never block: they only append the raw ``zenoh.Sample`` to an unbounded
  :class:`queue.SimpleQueue` (a C-level, lock-free-for-the-caller push); conversion to
  :class:`Event` happens in :meth:`Bus.get`, on the consumer's thread.  They do take the GIL, so
  a main thread that runs long pure-Python loops delays reception by at most the interpreter
  switch interval (5 ms), never indefinitely (a C extension that holds the GIL for a long call
  delays it for that call).  Unbounded means no back pressure reaches a
  publisher from a slow *Python* consumer: the lockstep protocol bounds the traffic per tick.
* A put issued before the remote subscriber's declaration has reached this session is dropped
  without error (there is no route yet).  ``zenoh.open`` waits for the initial declarations of
  the peers it connects to while it opens, so a subscriber that exists *before* the publisher
  opens is seen; one that appears afterwards is not seen until its declaration arrives.  Use
  :meth:`Bus.wait_for_subscribers` before the first put of a handshake.
* Liveliness: a token of a process that is killed (SIGKILL, crash) disappears as soon as the TCP
  connection is reset (a few milliseconds); a process that is stopped (SIGSTOP) or whose host
  vanishes is only detected when the lease *it announced* expires (:attr:`BusConfig.lease_ms`,
  0.95 x lease measured), or, if a put to it is blocked meanwhile, when that put's block timeout
  expires (:attr:`BusConfig.block_timeout_ms`, which must therefore be >= the lease).

Configuration (docs/design.md#protocol): multicast scouting is always off, endpoints are always
explicit (a peer with no ``listen`` endpoint listens on ``tcp/127.0.0.1:0``, never on Zenoh's
default of every interface), config keys use ``/``.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import logging
import queue
import secrets
import signal
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, Literal, Self

import zenoh

__all__ = [
    "Bus",
    "BusConfig",
    "BusError",
    "Event",
    "EventKind",
    "client_config",
    "free_tcp_port",
    "open_bus",
    "peer_config",
    "run_router",
]

log = logging.getLogger(__name__)

EventKind = Literal["sample", "alive", "gone"]

#: Endpoint a peer listens on when no ``listen`` endpoint is given: loopback, ephemeral port.
DEFAULT_PEER_LISTEN: tuple[str, ...] = ("tcp/127.0.0.1:0",)


class BusError(RuntimeError):
    """Raised for an invalid bus configuration or a use of a closed bus."""


@dataclass(frozen=True, kw_only=True)
class BusConfig:
    """How a process joins the Zenoh network.

    Attributes:
        mode: ``"peer"`` (default, embedded deployment) or ``"client"`` (through a router).
        listen: endpoints this process accepts connections on, e.g. ``("tcp/127.0.0.1:7447",)``.
            A peer with none listens on ``tcp/127.0.0.1:0`` (loopback, ephemeral port) so that the
            peers it learns about by gossip can connect to it; a client never listens.
        connect: endpoints this process connects to.  Peers all connect to the launcher-chosen
            listen endpoint(s) and find each other by gossip.
        lease_ms: link lease this process announces to the other side: when this process stops
            sending anything (SIGSTOP, frozen host, pulled cable) the others declare it gone
            after about this long (measured: 0.95 x lease).  What counts is the *stopped*
            process's own setting, so give every process the same value.  Zenoh's default is
            10000 ms; 3000 ms gives detection in ~3 s.
        keep_alive: keep-alive messages sent per lease period when there is no data traffic.
        block_timeout_ms: how long a ``put`` may block on a full transmit queue (a peer that
            stopped reading) before Zenoh drops that link and the put returns; Zenoh's
            ``transport/link/tx/queue/congestion_control/block/wait_before_close`` (default
            5000 ms).  While a put is blocked the lease does *not* expire, so a stopped peer
            that is being sent to is detected after ``max(lease_ms, block_timeout_ms)``.  Must be
            ``>= lease_ms``: with a shorter block timeout Zenoh 1.10 drops the link but often
            keeps a stale transport, and the peer's liveliness tokens then only vanish ~10 s
            later (measured 5 of 6 runs with 500 ms vs a 3000 ms lease).
        gossip: gossip scouting (how peers that only know a common endpoint find each other).
        connect_retry_ms: initial and maximum period between attempts to reach a ``connect``
            endpoint that is not listening yet (peer mode retries forever in the background).
        close_timeout_s: :meth:`Bus.close` stops waiting for ``Session.close`` after this.
            Closing takes milliseconds when peers are alive or dead (killed).  The slow case is
            a peer that was *stopped* (SIGSTOP) while this process kept sending to it: then
            Zenoh 1.10 sometimes (~1 run in 10) takes up to ~10 s to close.  The abandoned close
            goes on in a non-daemon thread that the interpreter joins at exit, so the process
            can finish its work (write its outputs) first; exiting waits for it.
        extra: raw ``(key, json5 value)`` overrides applied last, e.g.
            ``(("transport/link/tx/queue/congestion_control/block/wait_before_close", "1000000"),)``.
        express: declare publishers with Zenoh's ``express`` flag (each message sent at once,
            not batched with others); ``bench/bench_lockstep.py --express`` measures it.
    """

    mode: Literal["peer", "client"] = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    lease_ms: int = 3000
    keep_alive: int = 4
    block_timeout_ms: int = 3000
    gossip: bool = True
    connect_retry_ms: tuple[int, int] = (100, 1000)
    close_timeout_s: float = 2.0
    extra: tuple[tuple[str, str], ...] = ()
    express: bool = False

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client"):
            raise BusError(f"mode must be 'peer' or 'client', not {self.mode!r}")
        for ep in (*self.listen, *self.connect):
            if not isinstance(ep, str) or "/" not in ep:
                raise BusError(f"invalid endpoint {ep!r} (expected e.g. 'tcp/127.0.0.1:7447')")
        if self.mode == "client":
            if self.listen:
                raise BusError("a client does not listen; use mode='peer' or drop 'listen'")
            if not self.connect:
                raise BusError("a client needs at least one 'connect' endpoint (a router)")
        if self.lease_ms < 100 or self.keep_alive < 1:
            raise BusError("lease_ms must be >= 100 and keep_alive >= 1")
        if self.block_timeout_ms < self.lease_ms:
            raise BusError(
                "block_timeout_ms must be >= lease_ms (a shorter block timeout leaves Zenoh with "
                "a stale transport to a stopped peer, whose tokens then vanish ~10 s late)"
            )
        lo, hi = self.connect_retry_ms
        if not 0 < lo <= hi:
            raise BusError("connect_retry_ms must be (initial, maximum) with 0 < initial <= max")
        if self.close_timeout_s <= 0:
            raise BusError("close_timeout_s must be positive")


def peer_config(
    *, listen: Iterable[str] = (), connect: Iterable[str] = (), **kwargs: object
) -> BusConfig:
    """Build a peer-mode :class:`BusConfig` (other fields as keyword arguments)."""
    return BusConfig(mode="peer", listen=tuple(listen), connect=tuple(connect), **kwargs)  # type: ignore[arg-type]


def client_config(*, connect: Iterable[str], **kwargs: object) -> BusConfig:
    """Build a client-mode :class:`BusConfig` connecting to the given router endpoint(s)."""
    return BusConfig(mode="client", connect=tuple(connect), **kwargs)  # type: ignore[arg-type]


def _zenoh_config(
    mode: str,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    *,
    lease_ms: int,
    keep_alive: int,
    block_timeout_ms: int,
    gossip: bool,
    connect_retry_ms: tuple[int, int],
    extra: tuple[tuple[str, str], ...] = (),
) -> zenoh.Config:
    """Translate our settings into a ``zenoh.Config`` (keys use ``/``, values are JSON5)."""
    conf = zenoh.Config()

    def put(key: str, value: object) -> None:
        conf.insert_json5(key, json.dumps(value))

    put("mode", mode)
    put("scouting/multicast/enabled", False)
    put("scouting/gossip/enabled", gossip)
    put("listen/endpoints", list(listen))
    put("connect/endpoints", list(connect))
    lo, hi = connect_retry_ms
    put(
        "connect/retry",
        {"period_init_ms": lo, "period_max_ms": hi, "period_increase_factor": 2},
    )
    # Zenoh's implicit shared-memory transport copies every message over 3 KB into a 16 MiB pool
    # per process, which every receiving peer maps: ~65 MB of RSS per process in a 5-agent run
    # for no speed-up (our messages are small; only consensus shares exceed 3 KB, every 300
    # ticks) and no use across hosts. Off; ``extra`` can turn it back on.
    put("transport/shared_memory/enabled", False)
    put("transport/link/tx/lease", lease_ms)
    put("transport/link/tx/keep_alive", keep_alive)
    put(
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        block_timeout_ms * 1000,
    )
    for key, value in extra:
        conf.insert_json5(key, value)
    return conf


@dataclass(frozen=True, slots=True)
class Event:
    """One inbox item.

    Attributes:
        kind: ``"sample"`` (a put on a subscribed key), ``"alive"`` (a liveliness token matching a
            watched expression appeared) or ``"gone"`` (it disappeared: undeclared, its session
            closed, its process died or its lease expired).
        key: the concrete key of the sample or token.
        payload: the sample's bytes; empty for liveliness events.
    """

    kind: EventKind
    key: str
    payload: bytes = field(default=b"")


# Inbox items are pushed raw by callbacks on Zenoh threads and converted in Bus.get():
# (_DATA, sample) | (_LIVE, sample) | _CLOSED.
_DATA = 0
_LIVE = 1
_CLOSED = object()


LISTEN_PORTS = (20000, 32767)
"""Where :func:`free_tcp_port` looks first: below Linux's default ephemeral range (32768-60999)."""


def _ephemeral_range() -> tuple[int, int]:
    """The kernel's range for outgoing connections' source ports (Linux; a default elsewhere)."""
    try:
        low, high = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        return int(low), int(high)
    except (OSError, ValueError):
        return 32768, 60999


def free_tcp_port() -> int:
    """Return a TCP port on 127.0.0.1 that is free right now, for a listener to bind next.

    Chosen at random among :data:`LISTEN_PORTS` outside the kernel's ephemeral range (each
    candidate checked by binding it), so that no outgoing connection -- whose source port
    comes from that range -- can take it between this call and the caller's bind (measured:
    with the tests in parallel, a port from ``bind(0)`` was taken by another run's Zenoh
    connection in that window: "Address already in use"). Falls back to ``bind(0)`` if none of
    32 candidates is free. Not simulation randomness: it never enters a result.
    """
    low, high = _ephemeral_range()
    candidates = [p for p in range(*LISTEN_PORTS) if not low <= p <= high]
    for _ in range(32 if candidates else 0):
        port = candidates[secrets.randbelow(len(candidates))]
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _close_session(session: zenoh.Session, timeout_s: float | None) -> bool:
    """Close ``session``; return False if that took longer than ``timeout_s`` (None: wait).

    With a timeout the close runs in a helper thread.  The thread is deliberately *not* a
    daemon: an abandoned close keeps running and the interpreter joins it at exit, because a
    daemon thread that returns from Zenoh after interpreter finalization aborts the process
    ("FATAL: exception not rethrown").
    """

    def target() -> None:
        try:
            session.close()
        except Exception:  # closing must never raise
            log.exception("zenoh session close failed")

    if timeout_s is None:
        target()
        return True
    t = threading.Thread(target=target, name="zenoh-close", daemon=False)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        log.warning("zenoh session close still running after %.1f s; not waiting", timeout_s)
        return False
    return True


class Bus:
    """A Zenoh session with cached reliable/BLOCK publishers and one FIFO inbox.

    Create it with :func:`open_bus`; use it as a context manager or call :meth:`close`.
    :meth:`put`, :meth:`subscribe`, :meth:`watch_liveliness`, :meth:`declare_token` and
    :meth:`get` are meant to be called from the process's main loop (one thread); :meth:`get`
    and :meth:`close` may be called from different threads (close wakes a blocked get).
    """

    def __init__(self, cfg: BusConfig) -> None:
        """Open the session described by ``cfg`` (prefer :func:`open_bus`)."""
        self.config = cfg
        listen = cfg.listen or (DEFAULT_PEER_LISTEN if cfg.mode == "peer" else ())
        zconf = _zenoh_config(
            cfg.mode,
            listen,
            cfg.connect,
            lease_ms=cfg.lease_ms,
            keep_alive=cfg.keep_alive,
            block_timeout_ms=cfg.block_timeout_ms,
            gossip=cfg.gossip,
            connect_retry_ms=cfg.connect_retry_ms,
            extra=cfg.extra,
        )
        self._inbox: queue.SimpleQueue[object] = queue.SimpleQueue()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self._tokens: dict[str, zenoh.LivelinessToken] = {}
        self._closed = False
        self._lock = threading.Lock()
        try:
            self._session = zenoh.open(zconf)
        except zenoh.ZError as exc:
            raise BusError(f"cannot open zenoh session ({cfg}): {exc}") from exc
        atexit.register(self._close_at_exit)

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> Self:
        """Return the bus itself."""
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the bus."""
        self.close()

    # -- info -------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._closed

    @property
    def zid(self) -> str:
        """This session's Zenoh id (hex string)."""
        return str(self._session.zid())

    def peers(self) -> list[str]:
        """Zenoh ids of the peers and routers this session currently has a transport with."""
        info = self._session.info
        return [str(z) for z in (*info.peers_zid(), *info.routers_zid())]

    def _check_open(self) -> None:
        if self._closed:
            raise BusError("bus is closed")

    # -- publishing -------------------------------------------------------------------------
    def _publisher(self, key: str) -> zenoh.Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            self._check_open()
            pub = self._session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
                priority=zenoh.Priority.DATA,
                express=self.config.express,
            )
            self._publishers[key] = pub
        return pub

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on the concrete key ``key`` (reliable, BLOCK, cached publisher).

        Blocks while the link's transmit queue is full (back pressure); if a subscriber stays
        unresponsive for :attr:`BusConfig.block_timeout_ms` Zenoh drops the link to it and the
        put returns.  A put with no matching subscriber known yet is silently dropped (see
        :meth:`wait_for_subscribers`).
        """
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._publisher(key)
        try:
            pub.put(payload)
        except zenoh.ZError as exc:
            self._check_open()
            raise BusError(f"put on {key!r} failed: {exc}") from exc

    def has_subscribers(self, key: str) -> bool:
        """Whether at least one subscriber (remote or in this session) matches ``key`` now."""
        return bool(self._publisher(key).matching_status.matching)  # type: ignore[attr-defined]

    def wait_for_subscribers(self, key: str, timeout_s: float, poll_s: float = 0.002) -> bool:
        """Wait until some subscriber matches ``key``; return False if ``timeout_s`` elapses.

        Uses the publisher's matching status, which is computed from the same routing tables
        that route the data, so a put issued after this returned True is routed to (at least)
        that subscriber.  It cannot tell *how many* subscribers match: a handshake with N
        processes needs an application-level acknowledgement from each of them.
        """
        pub = self._publisher(key)
        deadline = time.monotonic() + timeout_s
        while True:
            if pub.matching_status.matching:  # type: ignore[attr-defined]  # zenoh's stub says bool
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(poll_s)

    # -- receiving --------------------------------------------------------------------------
    def subscribe(self, key_expr: str) -> None:
        """Subscribe to ``key_expr`` (wildcards allowed); its samples go to the inbox.

        Only ``PUT`` samples are delivered (this bus never publishes deletes).
        """
        self._check_open()
        push = self._inbox.put

        def on_sample(sample: zenoh.Sample) -> None:
            push((_DATA, sample))

        sub = self._session.declare_subscriber(
            key_expr, zenoh.handlers.Callback(on_sample, None, indirect=False)
        )
        self._subscribers.append(sub)

    def watch_liveliness(self, key_expr: str) -> None:
        """Report liveliness tokens matching ``key_expr`` as ``alive`` / ``gone`` inbox events.

        Tokens that already exist when the watch is declared are reported as ``alive`` too.
        """
        self._check_open()
        push = self._inbox.put

        def on_token(sample: zenoh.Sample) -> None:
            push((_LIVE, sample))

        sub = self._session.liveliness().declare_subscriber(
            key_expr, zenoh.handlers.Callback(on_token, None, indirect=False), history=True
        )
        self._subscribers.append(sub)

    def declare_token(self, key: str) -> None:
        """Declare a liveliness token on ``key``, held until :meth:`close` (or process death)."""
        self._check_open()
        if key in self._tokens:
            return
        self._tokens[key] = self._session.liveliness().declare_token(key)

    def liveliness_tokens(self, key_expr: str, timeout_s: float = 2.0) -> list[str]:
        """The keys of the liveliness tokens alive now that match ``key_expr`` (a Zenoh
        liveliness query: every token on the network, whenever it was declared), sorted.
        Waits at most ``timeout_s`` for the replies."""
        self._check_open()
        replies = self._session.liveliness().get(key_expr, timeout=timeout_s)
        found = {str(reply.ok.key_expr) for reply in replies if reply.ok is not None}
        return sorted(found)

    def get(self, timeout_s: float | None) -> Event | None:
        """Return the next inbox item (FIFO), or None after ``timeout_s`` (None: wait forever).

        ``timeout_s <= 0`` polls without blocking.  Once the bus is closed, remaining items are
        still returned and then None, immediately.
        """
        try:
            if timeout_s is not None and timeout_s <= 0:
                item = self._inbox.get(block=False)
            else:
                item = self._inbox.get(timeout=timeout_s)
        except queue.Empty:
            return None
        if item is _CLOSED:
            self._inbox.put(_CLOSED)  # keep waking any other reader
            return None
        tag: object
        sample: Any
        tag, sample = item  # type: ignore[misc]
        key = str(sample.key_expr)
        if tag == _DATA:
            return Event(kind="sample", key=key, payload=sample.payload.to_bytes())
        kind: EventKind = "alive" if sample.kind == zenoh.SampleKind.PUT else "gone"
        return Event(kind=kind, key=key)

    def drain(self) -> list[Event]:
        """Return every item in the inbox right now without blocking (possibly empty)."""
        out: list[Event] = []
        while (ev := self.get(0)) is not None:
            out.append(ev)
        return out

    # -- shutdown ---------------------------------------------------------------------------
    def _close_at_exit(self) -> None:
        # atexit runs after non-daemon threads were joined: close synchronously here.
        self._close(timeout_s=None)

    def close(self) -> None:
        """Undeclare everything and close the session; idempotent, never hangs, never raises.

        Tokens are undeclared by the session close, so watchers see ``gone`` promptly.  If
        ``Session.close`` does not return within :attr:`BusConfig.close_timeout_s` (rare: a
        peer that was stopped while we sent to it), this returns anyway and the close finishes
        in a non-daemon thread that the interpreter joins at exit.
        """
        self._close(timeout_s=self.config.close_timeout_s)

    def _close(self, timeout_s: float | None) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        with contextlib.suppress(Exception):
            atexit.unregister(self._close_at_exit)
        _close_session(self._session, timeout_s)
        self._publishers.clear()
        self._subscribers.clear()
        self._tokens.clear()
        self._inbox.put(_CLOSED)


def open_bus(cfg: BusConfig) -> Bus:
    """Open a :class:`Bus` (a Zenoh session) as described by ``cfg``.

    ``zenoh.open`` returns once the ``connect`` endpoints (and the peers they gossip about) are
    connected and their initial declarations received: milliseconds on loopback.  A peer
    whose ``connect`` endpoint is not listening yet returns after Zenoh's 0.5 s scouting delay
    and keeps retrying in the background (:attr:`BusConfig.connect_retry_ms`): start the
    listener first.  A client whose router is unreachable fails at once with
    :class:`BusError`; so does a ``listen`` endpoint that is already in use.
    """
    return Bus(cfg)


def watch_zenoh_log(counter: Any, log: Callable[[str], None]) -> None:
    """Route Zenoh's own log (which it writes to file descriptor 1) through ``counter.feed``
    (``wire.refusals.RefusalCounter``); ``log`` gets the lines it returns. Python's own
    ``sys.stdout`` keeps the original standard output (``READY`` still reaches the launcher).
    Call once, before the session opens. ``RUST_LOG`` set by the user wins over the filter."""
    import os
    import sys

    from swarm_fdir.wire.refusals import RUST_LOG_FILTER

    os.environ.setdefault("RUST_LOG", RUST_LOG_FILTER)
    sys.stdout.flush()
    original = os.dup(1)
    read_fd, write_fd = os.pipe()
    os.dup2(write_fd, 1)
    os.close(write_fd)
    sys.stdout = open(original, "w", buffering=1)  # noqa: SIM115 - the process's stdout

    def pump() -> None:
        with open(read_fd, errors="replace") as lines:
            for line in lines:
                with contextlib.suppress(Exception):  # a log line never stops the router
                    text = counter.feed(line)
                    if text is not None:
                        log(text)

    threading.Thread(target=pump, daemon=True, name="zenoh-log").start()
    zenoh.init_log_from_env_or("warn")


def _stop_when_left(
    session: zenoh.Session,
    until_left: tuple[str, str],
    done: threading.Event,
    left: threading.Event,
) -> None:
    """Set ``left`` and ``done`` once the token ``until_left[1]`` has been alive and no token
    matching the expression ``until_left[0]`` is left."""
    key_expr, leader = until_left
    alive: set[str] = set()
    seen_leader = False
    lock = threading.Lock()

    def on_token(sample: zenoh.Sample) -> None:
        nonlocal seen_leader
        key = str(sample.key_expr)
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                alive.add(key)
                seen_leader = seen_leader or key == leader
            else:
                alive.discard(key)
                if seen_leader and not alive:
                    left.set()
                    done.set()

    # the subscriber lives as long as the session (closed with it)
    session.liveliness().declare_subscriber(
        key_expr, zenoh.handlers.Callback(on_token, None, indirect=False), history=True
    )


def run_router(
    listen: tuple[str, ...],
    stop: threading.Event | None = None,
    *,
    connect: tuple[str, ...] = (),
    lease_ms: int = 3000,
    keep_alive: int = 4,
    block_timeout_ms: int = 3000,
    on_ready: Callable[[], None] | None = None,
    close_timeout_s: float = 2.0,
    extra: tuple[tuple[str, str], ...] = (),
    until_left: tuple[str, str] | None = None,
) -> bool:
    """Run a Zenoh router (``zenoh.open`` in mode ``"router"``) until stopped.

    Blocks until ``stop`` is set or, when called from the main thread, SIGINT or SIGTERM is
    received (the previous handlers are restored on return).  ``listen`` must be explicit,
    e.g. ``("tcp/127.0.0.1:7447",)``; ``connect`` links it to other routers.  ``on_ready`` is
    called once the router is listening.  Multicast scouting is off; gossip stays on so that
    peers connected to the router also learn about each other.  ``extra`` are raw
    ``(key, json5 value)`` overrides (TLS, access control: ``wire.security``). With
    ``until_left = (expression, leader)`` (``keys.alive_all(run_id)`` and the sim's
    ``keys.alive(run_id, "sim")``) it also stops once the leader's token has been seen and no
    token matching the expression is left: every node of the run has closed its session (or died
    and its lease expired), so nothing needs the router any more; a node that gives up before
    the sim has joined does not stop it. Returns whether that is why it stopped.
    """
    if not listen:
        raise BusError("run_router needs at least one explicit listen endpoint")
    zconf = _zenoh_config(
        "router",
        tuple(listen),
        tuple(connect),
        lease_ms=lease_ms,
        keep_alive=keep_alive,
        block_timeout_ms=block_timeout_ms,
        gossip=True,
        connect_retry_ms=(100, 1000),
        extra=extra,
    )
    done = stop if stop is not None else threading.Event()
    left = threading.Event()
    installed: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def on_signal(signum: int, frame: FrameType | None) -> None:
            done.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            installed[sig] = signal.signal(sig, on_signal)
    try:
        try:
            session = zenoh.open(zconf)
        except zenoh.ZError as exc:
            raise BusError(f"cannot start zenoh router on {listen}: {exc}") from exc
        try:
            if until_left is not None:
                _stop_when_left(session, until_left, done, left)
            if on_ready is not None:
                on_ready()
            while not done.wait(0.1):
                pass
        finally:
            _close_session(session, close_timeout_s)
    finally:
        for sig, handler in installed.items():
            signal.signal(sig, handler)
    return left.is_set()
