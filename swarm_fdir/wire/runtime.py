"""Process runtime shared by every node shell: part files and the lockstep node loop.

A node process owns one core (``on_tick``-style state machine) and one ``Bus``. The loop drains the
bus inbox, decodes each sample (a malformed one is counted by reason and logged once per source
and reason, never raised), hands it to the core, and publishes whatever ``core.step()`` returns as
soon as ``core.ready()``. Outputs of a node go to ``<out>/parts/<node>.*`` and are merged by the
launcher (``events.jsonl``, ``summary.json``, ``recording.rrd``).
"""

from __future__ import annotations

import json
import resource
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

from swarm_fdir.jsonfile import json_safe, write_json_atomic
from swarm_fdir.wire import keys
from swarm_fdir.wire.exitcodes import ExitCode
from swarm_fdir.wire.keys import BatchTopic, Topic, TopicName
from swarm_fdir.wire.ports import (
    BusEvent,
    BusPort,
    CoreOutputs,
    NodeCore,
    RecorderPort,
    RefusalAware,
    RejectLog,
    Rejects,
)
from swarm_fdir.wire.schema import (
    Batch,
    Message,
    SchemaError,
    Stop,
    TickedMessage,
    decode,
    encode,
    fingerprint,
    raw_tick,
)

SIM_GONE_GRACE_S = 2.0
STOP_CONFIRM_S = 10.0
"""A ``Stop`` is handed to the core once the sim's liveliness token has gone (the sim ends right
after sending it), or this long after it arrived; the core then checks its tick against its own.
A forged stop while the run goes on is thereby stale by the time the core sees it (``bad_stop``)."""
MAX_PENDING_STOPS = 16
RECONNECT_S = 30.0
"""How long a node whose own link is gone (no peer, no router: a router restart) waits for the
sim's token to come back before it stops. When a node's token comes back, every node publishes
its last step's messages again (the in-flight ones died with the router; a duplicate is dropped)."""
_signal_received: list[int] = []


def install_interrupt_handlers() -> None:
    """Make SIGINT and SIGTERM request a clean stop instead of killing the process.

    The node loops poll :func:`interrupted` (at least once a second), then flush their recording,
    write their part summary marked ``interrupted`` and exit with code 130. Main thread only.
    """

    def on_signal(signum: int, frame: FrameType | None) -> None:
        _signal_received.append(signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)


def interrupted() -> str | None:
    """``"interrupted (SIGINT)"`` (or SIGTERM) once such a signal arrived, else None."""
    if not _signal_received:
        return None
    return f"interrupted ({signal.Signals(_signal_received[0]).name})"


class PartWriter:
    """Writes one node's part files under ``<out>/parts``: events (appended) and summary."""

    def __init__(self, out_dir: Path, node: str) -> None:
        self.dir = Path(out_dir) / "parts"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.node = node
        self._events = open(self.dir / f"{node}.events.jsonl", "w")  # noqa: SIM115

    def events(self, events: list[dict]) -> None:
        """Append events (each gets ``node`` and ``t_s``)."""
        for ev in events:
            row = {"node": self.node, "t_s": ev["t_ns"] / 1e9, **ev}
            self._events.write(json.dumps(json_safe(row), sort_keys=True, allow_nan=False) + "\n")
        if events:
            self._events.flush()

    def summary(self, summary: dict) -> None:
        """Write the node's summary fragment atomically."""
        write_json_atomic(self.dir / f"{self.node}.summary.json", summary)

    def close(self) -> None:
        """Flush and close the events file."""
        self._events.close()


class RateLimitedLog:
    """Logs each (source, reason) once, then counts silently (no traceback per message)."""

    def __init__(self, node: str) -> None:
        self.node = node
        self.seen: set[tuple[str, str]] = set()

    def __call__(self, source: str, reason: str, detail: str) -> None:
        """Log the first occurrence of ``reason`` from ``source``."""
        if (source, reason) not in self.seen:
            self.seen.add((source, reason))
            print(
                f"[{self.node}] rejected message from {source}: {reason} ({detail}); "
                "further ones are counted silently",
                file=sys.stderr,
            )


def route(bus: BusPort, run_id: str, outputs: list[tuple[Topic, Message]]) -> None:
    """Publish a core's outputs on their keys."""
    for topic, msg in outputs:
        bus.put(keys.topic_key(run_id, topic), encode(msg))


def check_contract(key: str, msg: Message) -> Message:
    """``msg``; raises ``SchemaError`` unless it is the kind its key carries, from that key's
    publisher."""
    expected = keys.contract(key)
    if expected is None:
        raise SchemaError("unknown_key", key)
    publisher, kind = expected
    if msg.KIND != kind:  # noqa: SIM300
        raise SchemaError("wrong_kind", f"{msg.KIND} on a {kind} key")
    if msg.src != publisher:
        raise SchemaError("forged_source", f"src {msg.src!r} on a key of {publisher!r}")
    return msg


def accept_sample(core: NodeCore, key: str, payload: bytes, log: RejectLog) -> Message | None:
    """Decode one sample and hand it to the core; malformed input is counted, never raised.

    Rejections by the core itself (a stale tick, a duplicate) are logged like decode errors:
    once per key and reason. Returns the decoded message (None if rejected by the shell).
    """
    try:
        msg = check_contract(key, decode(payload))
    except SchemaError as exc:
        refuse(core, key, payload, exc.reason)
        log(key, exc.reason, str(exc))
        return None
    before = dict(core.rejected)
    try:
        core.accept(msg)
    except Exception as exc:  # a core never raises on a message; if one does, count it here
        core.reject("core_error")
        log(key, "core_error", f"{msg.KIND}: {type(exc).__name__}: {str(exc)[:120]}")
        return None
    if core.rejected != before:
        for reason, count in core.rejected.items():
            if count != before.get(reason, 0):
                tick = msg.tick if isinstance(msg, TickedMessage) else "-"
                log(key, reason, f"{msg.KIND} tick {tick} seq {msg.seq}")
    return msg


def refuse(core: NodeCore, key: str, payload: bytes, reason: str) -> None:
    """Count one message on ``key`` that failed to decode or to fit the key's contract: by
    reason, and by sender where the key names its publisher (``CoreOutputs.reject_from``); and
    tell a core that tracks refusals which message it was (:func:`note_refused`). The one path
    of a receiving process (:func:`accept_sample`) and of the in-process harness."""
    expected = keys.contract(key)
    if expected is not None and isinstance(core, CoreOutputs):
        core.reject_from(expected[0], reason)  # the key's publisher
    else:
        core.reject(reason)
    note_refused(core, key, payload, reason)


def note_refused(core: NodeCore, key: str, payload: bytes, reason: str) -> None:
    """Tell a core that tracks refusals (``RefusalAware``: the comms proxy) which sender's
    message of which tick was refused, by its fingerprint: if its clock names that message, the
    slot closes as the sender's loss instead of stalling the lockstep (docs/protocol.md)."""
    expected = keys.contract(key)
    if not isinstance(core, RefusalAware) or expected is None or expected[1] != "tx_bundle":
        return
    data = bytes(payload) if isinstance(payload, bytes | bytearray | memoryview) else b""
    core.refused(expected[0], raw_tick(data), fingerprint(data), reason)


def _valid(event: BusEvent) -> bool:
    """Whether a sample decodes and fits its key's contract (a malformed one is counted later)."""
    try:
        check_contract(event.key, decode(event.payload))
    except SchemaError:
        return False
    return True


@dataclass
class Member:
    """One core a node process drives, with its own outputs (``<out>/parts/<node>.*``).

    A process hosts one core, or several agents (``fdir agent --id 0-4``): each member keeps its
    own part files, recording, rejection log and last publication, and receives the samples of
    the keys it subscribes to (``keys``; a key no member names goes to every member, which
    rejects what is not its own, as a single core does)."""

    core: NodeCore
    writer: PartWriter
    viz: RecorderPort | None = None
    keys: frozenset[str] = frozenset()
    log: RateLimitedLog = field(init=False)
    last_out: list[tuple[str, bytes]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.log = RateLimitedLog(self.writer.node)


def node_loop(
    members: Sequence[Member],
    bus: BusPort,
    run_id: str,
    *,
    idle_timeout_s: float = 60.0,
    confirm_stop: bool = True,
    process: str | None = None,
) -> int:
    """Run a non-sim node process (named ``process``; its members' names joined if None) until
    the sim's ``Stop`` (exit code 0; 1 if the run was aborted) or an idle timeout (exit 3).

    ``idle_timeout_s`` bounds how long the node waits with nothing arriving. If the sim's
    liveliness token vanishes (the sim died, or this node lost the network) and no ``Stop`` follows
    within ``SIM_GONE_GRACE_S``, the node stops with exit code 1. With ``confirm_stop`` a
    ``Stop`` is handed to the cores only once the sim's token has gone (or ``STOP_CONFIRM_S``).
    The process ends when every member's core has stopped.
    """
    host = process if len(members) > 1 else None  # a host batches its agents' steps
    loop = _NodeLoop(
        members=members,
        bus=bus,
        run_id=run_id,
        name=process or "+".join(m.writer.node for m in members),
        host=host,
        hosted={keys.agent_id(m.writer.node): host for m in members} if host else {},
        idle_timeout_s=idle_timeout_s,
        confirm_stop=confirm_stop,
    )
    for m in members:  # a tick that needs no input (comms' tick 0)
        m.last_out = run_ready(m.core, bus, run_id, m.writer, m.viz, m.last_out)
    code = loop.run()
    named = {"process": loop.name} if host else {}
    for i, m in enumerate(members):
        finish_node(m.core, m.writer, m.viz, named, process_stats=i == 0)
    return code


@dataclass
class _NodeLoop:
    """The state of one :func:`node_loop`: what came, what is held, what was last published."""

    members: Sequence[Member]
    bus: BusPort
    run_id: str
    name: str  # the process, in log lines
    host: str | None  # a process hosting several agents (their steps go out in one batch)
    hosted: dict[int, str]  # agent -> host name (empty for a single core)
    idle_timeout_s: float
    confirm_stop: bool
    last: float = field(default_factory=time.monotonic)  # when something last arrived
    sim_gone: float | None = None  # when the sim's liveliness token vanished (None: it is there)
    link_lost: bool = False  # this process had no link while the sim's token was gone
    link_back: float = 0.0  # when the link came back (the sim's token's grace starts then)
    pending_stops: list[tuple[float, str, bytes]] = field(default_factory=list)  # arrival, sample
    gone_nodes: set[str] = field(default_factory=set)  # whose token vanished (back: re-send)
    host_out: list[tuple[str, bytes]] = field(default_factory=list)  # a host's last publication
    code: int = 0

    def run(self) -> int:
        """Take samples until every member's core has stopped, or a reason to stop; the exit
        code."""
        while not all(m.core.stopped for m in self.members):
            if self._stop_due():
                _, key, payload = self.pending_stops.pop(0)
                self.deliver(key, payload)
                continue
            failed = self._reason_to_stop()
            if failed is not None:
                return failed
            event = self.bus.get(timeout_s=1.0)
            if event is None:
                if time.monotonic() - self.last > self.idle_timeout_s:
                    print(
                        f"[{self.name}] nothing received for {self.idle_timeout_s:.0f} s: "
                        "the sim is gone; stopping",
                        file=sys.stderr,
                    )
                    return ExitCode.IDLE
                continue
            self.last = time.monotonic()
            if event.kind != "sample":
                self._liveliness(event)
            elif not self._hold_stop(event):
                self.deliver(event.key, event.payload)
        return self.code

    def _stop_due(self) -> bool:
        """Whether the oldest held ``Stop`` goes to the cores now: the sim's token has gone, or
        it has waited ``STOP_CONFIRM_S``."""
        return bool(self.pending_stops) and (
            self.sim_gone is not None
            or time.monotonic() - self.pending_stops[0][0] > STOP_CONFIRM_S
        )

    def _reason_to_stop(self) -> int | None:
        """The exit code if this process must stop now (a signal; the sim's token gone with no
        stop for the grace period), logged once; None to go on."""
        if interrupted():
            print(f"[{self.name}] {interrupted()}: stopping", file=sys.stderr)
            return ExitCode.INTERRUPTED
        # the session query (bus.peers) only once the sim's token is gone: not per message
        if self.sim_gone is None:
            return None
        now = time.monotonic()
        if not self.bus.peers():  # no link (a router restart): wait for it up to RECONNECT_S
            self.link_lost = True
            if now - self.sim_gone > RECONNECT_S:
                print(
                    f"[{self.name}] no link to the Zenoh network (the router or every peer) for "
                    f"{RECONNECT_S:.0f} s, and the sim's liveliness token with it: stopping",
                    file=sys.stderr,
                )
                return ExitCode.FAILED
            return None
        if self.link_lost:  # the link is back: the sim's token gets its grace from now on (it is
            self.link_lost = False  # re-announced after the peers are visible again)
            self.link_back = now
        if now - max(self.sim_gone, self.link_back) > SIM_GONE_GRACE_S:
            print(
                f"[{self.name}] the sim's liveliness token vanished and no stop came "
                f"within {SIM_GONE_GRACE_S:.0f} s (the sim died): stopping",
                file=sys.stderr,
            )
            return ExitCode.FAILED
        return None

    def _liveliness(self, event: BusEvent) -> None:
        """A node's token came or went: note the sim's; re-send after a node came back."""
        node = keys.node_from_alive_key(event.key)
        if node == keys.SIM:
            self.sim_gone = time.monotonic() if event.kind == "gone" else None
            if event.kind != "gone":
                self.link_lost = False
        if event.kind == "gone":
            self.gone_nodes.add(node)
        elif node in self.gone_nodes:  # back after a network outage (a router restart): the
            self.gone_nodes.discard(node)  # current tick's messages may have died with it
            for m in self.members:
                resend(self.bus, m.last_out)
            resend(self.bus, self.host_out)

    def _hold_stop(self, event: BusEvent) -> bool:
        """Hold a valid ``Stop`` until the sim's token goes (``confirm_stop``); True if held or
        refused (too many held), False if the sample goes to the cores now."""
        stop_key = keys.control(self.run_id)
        if not (event.key == stop_key and self.sim_gone is None and self.confirm_stop):
            return False
        if not _valid(event):
            return False
        if len(self.pending_stops) < MAX_PENDING_STOPS:
            self.pending_stops.append((time.monotonic(), event.key, event.payload))
        else:
            for m in self.members:
                m.core.reject("too_many_stops")
                m.log(event.key, "too_many_stops", f"more than {MAX_PENDING_STOPS} pending")
        return True

    def deliver(self, key: str, payload: bytes) -> None:
        """Hand one sample (or each part of a batch for a host) to the members it is for, step
        them, and publish (a host: its agents' steps in one batch)."""
        first = self.members[0]
        samples = (
            expand_batch(first.core, self.run_id, key, payload, first.log)
            if self.host
            else [(key, payload)]
        )
        outputs: list[tuple[Topic, Message]] = []
        for k, p in samples:
            for m in [m for m in self.members if k in m.keys] or self.members:
                outputs += self._hand(m, k, p)
        if self.host is not None and outputs:
            out = encoded(self.run_id, batch_outputs(outputs, "step", self.hosted, self.host))
            resend(self.bus, out)
            self.host_out = out

    def _hand(self, m: Member, key: str, payload: bytes) -> list[tuple[Topic, Message]]:
        """One sample to one member, which steps while ready: published at once, or (a host)
        returned to be batched."""
        msg = accept_sample(m.core, key, payload, m.log)  # a stop: the core checks its tick
        if isinstance(msg, Stop) and msg.reason != "complete" and m.core.stopped:
            if self.code != ExitCode.FAILED:
                print(f"[{self.name}] the sim aborted the run: {msg.reason}", file=sys.stderr)
            self.code = ExitCode.FAILED  # the run failed: this node stops with it
        if self.host is None:
            m.last_out = run_ready(m.core, self.bus, self.run_id, m.writer, m.viz, m.last_out)
            return []
        return step_ready(m.core, m.writer, m.viz)


def run_ready(
    core: NodeCore,
    bus: BusPort,
    run_id: str,
    writer: PartWriter,
    viz: RecorderPort | None,
    last_out: list[tuple[str, bytes]],
) -> list[tuple[str, bytes]]:
    """Step ``core`` while it is ready, publishing each step's messages; returns the last
    non-empty publication (kept to be re-sent after an outage: the ground and the comms proxy
    publish only at some ticks)."""
    while core.ready() and not core.stopped:
        out = encoded(run_id, core.step())
        resend(bus, out)
        if out:
            last_out = out
        flush_core(core, writer, viz)
    return last_out


def step_ready(
    core: NodeCore, writer: PartWriter, viz: RecorderPort | None
) -> list[tuple[Topic, Message]]:
    """Step ``core`` while it is ready and return what it would publish (a host publishes its
    agents' outputs together: :func:`batch_outputs`)."""
    outputs: list[tuple[Topic, Message]] = []
    while core.ready() and not core.stopped:
        outputs += core.step()
        flush_core(core, writer, viz)
    return outputs


def batch_outputs(
    outputs: list[tuple[Topic, Message]], topic: BatchTopic, hosts: dict[int, str], src: str
) -> list[tuple[Topic, Message]]:
    """``outputs`` with the messages of the per-agent ``topic`` (``Topic("sensor", i)``,
    ``Topic("step", i)``) of agents in ``hosts`` (agent -> host name) packed into one
    :class:`Batch` per host and tick, published where the first of them was; every other output
    as it is.

    Each part is the message's own encoding, so a receiver unpacking the batch
    (:func:`expand_batch`) holds exactly the samples it would have received one by one."""
    batch_topic: TopicName = "sensors" if topic == "sensor" else "steps"
    grouped: dict[tuple[str, int], list[tuple[int, Message]]] = {}
    order: list[tuple[Topic, Message] | tuple[str, int]] = []  # an output, or a batch's slot
    for t, msg in outputs:
        agent = t.arg if t.name == topic and isinstance(t.arg, int) else None
        host = hosts.get(agent) if agent is not None else None
        if agent is None or host is None:
            order.append((t, msg))
            continue
        slot = (host, msg.tick if isinstance(msg, TickedMessage) else 0)
        if slot not in grouped:
            grouped[slot] = []
            order.append(slot)
        grouped[slot].append((agent, msg))

    def batch(host: str, tick: int) -> tuple[Topic, Message]:
        parts = grouped[(host, tick)]
        head = parts[0][1]
        msg = Batch(
            src=src,
            seq=head.seq,
            t_ns=head.t_ns,
            tick=tick,
            topic=topic,
            agents=tuple(a for a, _ in parts),
            parts=tuple(encode(m) for _, m in parts),
        )
        return Topic(batch_topic, host), msg

    return [batch(*item) if isinstance(item[0], str) else item for item in order]


def expand_batch(
    core: Rejects, run_id: str, key: str, payload: bytes, log: RejectLog
) -> list[tuple[str, bytes]]:
    """The samples a sample stands for: itself, or the parts of a :class:`Batch` on a batch key
    as samples of its agents' own keys (each then decoded and checked as usual).

    A batch that does not decode or fit its key's contract, whose topic is not its key's, or
    that names an agent its host does not host, is counted on ``core`` by reason and logged
    (``forged_source`` for a foreign agent): none of its parts is taken."""
    where = keys.batch_host(key)
    if where is None:
        return [(key, payload)]
    host, topic = where
    try:
        batch = check_contract(key, decode(payload))
        assert isinstance(batch, Batch)
        if batch.topic != topic:
            raise SchemaError("wrong_kind", f"a {batch.topic} batch on a {topic} key")
        foreign = set(batch.agents) - set(keys.host_ids(host) or ())
        if foreign:
            raise SchemaError("forged_source", f"agents {sorted(foreign)} are not on {host}")
    except SchemaError as exc:
        core.reject(exc.reason)
        log(key, exc.reason, str(exc))
        return []
    return [
        (keys.topic_key(run_id, Topic(topic, a)), part)
        for a, part in zip(batch.agents, batch.parts, strict=True)
    ]


def encoded(run_id: str, outputs: list[tuple[Topic, Message]]) -> list[tuple[str, bytes]]:
    """A core's outputs as ``(key, payload)``, kept to be published again after an outage."""
    return [(keys.topic_key(run_id, topic), encode(msg)) for topic, msg in outputs]


def resend(bus: BusPort, outputs: list[tuple[str, bytes]]) -> None:
    """Publish ``(key, payload)`` pairs (again: receivers drop a duplicate, idempotent)."""
    for key, payload in outputs:
        bus.put(key, payload)


def finish_node(
    core: NodeCore,
    writer: PartWriter,
    viz: RecorderPort | None,
    extra: dict | None = None,
    *,
    process_stats: bool = True,
) -> None:
    """Flush the core, write its part summary (marked if interrupted), close the outputs.

    The summary adds the process's CPU seconds and peak RSS (and ``extra``, e.g. the sim's loop
    wall time) to the core's own summary. A process hosting several cores reports them once,
    in its first core's summary (``process_stats``), so per-process sums stay right.
    """
    flush_core(core, writer, viz)
    stats = {"cpu_s": time.process_time(), "max_rss_mb": peak_rss_mb()}
    writer.summary(
        {
            **core.summary(),
            **(extra or {}),
            **(stats if process_stats else {}),
            "interrupted": interrupted(),
        }
    )
    writer.close()
    if viz is not None:
        viz.close()


def peak_rss_mb() -> float:
    """This process's peak resident memory [MiB]: ``VmHWM`` of ``/proc/self/status``.

    Not ``getrusage(RUSAGE_SELF).ru_maxrss``: Linux keeps that across ``execve``, so a child the
    launcher forked reports the launcher's peak (measured: every process of a run read the same
    97 MiB). ``ru_maxrss`` where ``/proc`` is missing."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def flush_core(core: NodeCore, writer: PartWriter, viz: RecorderPort | None) -> None:
    """Move a core's pending events to the part file and its telemetry to the recording."""
    if core.events:
        rows = [e.as_dict() for e in core.events]
        writer.events(rows)
        if viz is not None:
            viz.events(rows)
        core.events.clear()
    if viz is not None and core.telemetry:
        viz.consume(core.telemetry)
    core.telemetry.clear()
