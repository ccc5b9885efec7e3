"""The one generic node process: typed options and ``serve``.

Every process of a run is a node: a pure core (``wire.ports.NodeCore``) driven by a thin shell.
The shell is written once, here: load and check the scenario (exit 2 with one line before joining the
network), check ``--out`` and a live viewer, open the bus (plain, or mutual TLS with
``--secure``), install the interrupt handlers, and run :func:`run_node` (handshake, then
:func:`swarm_fdir.wire.runtime.node_loop`). Each package's ``node.py`` only says how to build its
core and its recorder (``agents/node.py``, ``ground/node.py``, ``comms/node.py``); the sim,
the clock master, has its own loop in ``sim/node.py`` on the same helpers.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from swarm_fdir.wire import keys
from swarm_fdir.wire.exitcodes import ExitCode
from swarm_fdir.wire.ports import NodeCore, RecorderPort
from swarm_fdir.wire.runtime import Member, PartWriter, install_interrupt_handlers, node_loop

if TYPE_CHECKING:  # pragma: no cover
    from swarm_fdir.scenario import Scenario
    from swarm_fdir.wire.bus import Bus
    from swarm_fdir.wire.viz import Recorder

HANDSHAKE_TIMEOUT_S = 120.0


class BadInput(ValueError):
    """Bad input for a node (one line naming the field and the fix); the process exits 2."""


@dataclass(frozen=True, kw_only=True)
class BusOptions:
    """How a process joins Zenoh: peer (default) or client, endpoints, optional mutual TLS."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    client: bool = False
    secure: Path | None = None  # certificate directory (``fdir certs``); implies client mode

    def to_argv(self) -> list[str]:
        """The command-line flags that give these options back."""
        argv: list[str] = []
        for ep in self.listen:
            argv += ["--listen", ep]
        for ep in self.connect:
            argv += ["--connect", ep]
        if self.client:
            argv.append("--client")
        if self.secure is not None:
            argv += ["--secure", str(self.secure)]
        return argv


@dataclass(frozen=True, kw_only=True)
class NodeOptions:
    """Options of one node process (``fdir sim|agent|comms|ground``), typed; see ``fdir NODE -h``."""

    scenario: Path
    run_id: str
    out: Path
    seed: int | None = None
    # ``--set KEY=VALUE``: dotted scenario keys in file units, applied when the node loads it
    overrides: tuple[tuple[str, object], ...] = ()
    recording_id: str | None = None
    no_viz: bool = False
    viewer: str | None = None  # live gRPC URL of a Rerun viewer
    bus: BusOptions = dataclasses.field(default_factory=BusOptions)
    agent_ids: tuple[int, ...] = ()  # ``fdir agent --id``: the agents this process hosts
    # ``fdir sim --agent-host``: the agents of each process that hosts several
    agent_hosts: tuple[tuple[int, ...], ...] = ()
    # the sim's own
    barrier_timeout_s: float = 30.0
    realtime_factor: float | None = None
    progress_every: int = 0

    def to_argv(self, command: str) -> list[str]:
        """``[command, flags...]`` for ``python -m swarm_fdir`` (the launcher's children)."""
        argv = [command]
        if command == "agent":
            argv += ["--id", keys.format_ids(self.agent_ids)]
        argv += ["--scenario", str(self.scenario), "--run-id", self.run_id, "--out", str(self.out)]
        if self.seed is not None:
            argv += ["--seed", str(self.seed)]
        for key, value in self.overrides:
            argv += ["--set", f"{key}={toml_literal(value)}"]
        if self.recording_id is not None:
            argv += ["--recording-id", self.recording_id]
        if self.no_viz:
            argv.append("--no-viz")
        elif self.viewer:
            argv += ["--viewer", self.viewer]
        argv += self.bus.to_argv()
        if command == keys.SIM:
            for ids in self.agent_hosts:
                argv += ["--agent-host", keys.format_ids(ids)]
            argv += ["--barrier-timeout", str(self.barrier_timeout_s)]
            argv += ["--progress-every", str(self.progress_every)]
            if self.realtime_factor:
                argv += ["--realtime-factor", str(self.realtime_factor)]
        return argv

    @property
    def rerun_id(self) -> str:
        """The Rerun recording id (the run id unless given)."""
        return self.recording_id or self.run_id

    def part_rrd(self, node: str) -> Path:
        """This node's part recording."""
        return self.out / "parts" / f"{node}.rrd"


def toml_literal(value: object) -> str:
    """``value`` as a TOML value literal (the inverse of reading ``--set KEY=VALUE``'s value):
    booleans, numbers (``inf``, ``nan``), strings, and lists of these."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    raise TypeError(f"--set value {value!r}: not a TOML value")


def check_out_dir(out: Path) -> None:
    """Raise :class:`BadInput` unless ``out`` can be written (a unique probe file: several node
    processes may check one directory at once)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out, prefix=".fdir-write-test."):
            pass
    except OSError as exc:
        raise BadInput(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


def available_memory_bytes() -> int | None:
    """What this machine can still give: ``MemAvailable``, capped by a cgroup v2 memory limit
    (``memory.max - memory.current``); None if unknown (not Linux)."""
    avail: int | None = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        used = int(Path("/sys/fs/cgroup/memory.current").read_text().strip())
        if limit != "max" and avail is not None:
            avail = min(avail, int(limit) - used)
    except (OSError, ValueError):
        pass
    return avail


def check_resources(
    scenario: Scenario, *, nodes: Sequence[str] = (), in_process: bool = False
) -> None:
    """:class:`BadInput` (one line naming ``target.n_pois``) if the run cannot work: its largest
    message over the wire limit, or its estimated memory (``wire.footprint``: the whole
    run, or the ``nodes`` one process hosts) over what the machine has available."""
    from swarm_fdir.wire import footprint
    from swarm_fdir.wire.schema import MAX_MESSAGE_BYTES

    m, n = scenario.target.n_pois, scenario.agents.count
    biggest = footprint.largest_message_bytes(scenario)
    if biggest > MAX_MESSAGE_BYTES:
        most = footprint.max_pois_for_message_limit(n, MAX_MESSAGE_BYTES)
        raise BadInput(
            f"target.n_pois = {m}: with {n} agents a consensus epoch's receive bundle is "
            f"{biggest / 2**20:.0f} MiB, over the {MAX_MESSAGE_BYTES // 2**20} MiB message "
            f"limit; use at most {most} POIs with {n} agents"
        )
    fp = footprint.estimate(scenario)
    if nodes:
        need = sum(fp.of(node) for node in nodes)
    else:
        need = fp.in_process if in_process else fp.processes
    avail = available_memory_bytes()
    if avail is not None and need > avail:
        what = "+".join(nodes) or (
            "the run (in one process)" if in_process else f"the run ({n + 3} processes)"
        )
        raise BadInput(
            f"target.n_pois = {m}: {what} needs about {need / 2**30:.1f} GiB, "
            f"{avail / 2**30:.1f} GiB available; use fewer POIs or agents"
        )


def load_checked(opts: NodeOptions, node: str | None = None) -> Scenario:
    """The scenario (and its mesh) of a node, its resources (:func:`check_resources`),
    ``--out`` and a live viewer checked: raises :class:`BadInput` with one line, before the
    process joins the network."""
    from swarm_fdir.inspection.target import TargetError, load_mesh
    from swarm_fdir.scenario import ScenarioError, load_scenario
    from swarm_fdir.wire.worldcache import cached_world

    try:
        scenario = load_scenario(
            opts.scenario, seed=opts.seed, overrides=dict(opts.overrides) or None
        )
        if cached_world(scenario.public()) is None:  # the launcher's world file: mesh checked
            load_mesh(scenario.target.mesh)
    except (ScenarioError, TargetError, OSError) as exc:
        raise BadInput(str(exc)) from None
    n = scenario.agents.count
    if bad := [i for i in opts.agent_ids if not 0 <= i < n]:
        raise BadInput(
            f"--id {keys.format_ids(opts.agent_ids)}: agent {bad[0]} is not in 0..{n - 1}"
        )
    seen: set[int] = set()
    for ids in opts.agent_hosts:
        text = keys.format_ids(ids)
        if bad := [i for i in ids if not 0 <= i < n]:
            raise BadInput(f"--agent-host {text}: agent {bad[0]} is not in 0..{n - 1}")
        if len(ids) < 2 or seen & set(ids):
            raise BadInput(
                f"--agent-host {text}: a host names two or more agents, each on one host only"
            )
        seen |= set(ids)
    hosted = [keys.agent_node(i) for i in opts.agent_ids] or ([node] if node else [])
    check_resources(scenario, nodes=hosted)
    check_out_dir(opts.out)
    if opts.viewer and not opts.no_viz:
        from swarm_fdir.wire.viz import ViewerError, check_viewer

        try:
            check_viewer(opts.viewer)
        except ViewerError as exc:
            raise BadInput(str(exc)) from None
    return scenario


def open_node_bus(bus: BusOptions, node: str) -> Bus:
    """Open this node's Zenoh session (mutual TLS with its own certificate under ``secure``)."""
    from swarm_fdir.wire.bus import BusConfig, open_bus

    extra: tuple[tuple[str, str], ...] = ()
    if bus.secure is not None:
        from swarm_fdir.wire.security import SecurityError, client_extra

        try:
            if bus.listen or not bus.connect:
                raise SecurityError("--secure: give --connect tls/ROUTER:PORT and no --listen")
            extra = client_extra(bus.secure, node)
        except SecurityError as exc:
            raise BadInput(str(exc)) from None
    cfg = BusConfig(
        mode="client" if bus.client or bus.secure is not None else "peer",
        listen=bus.listen,
        connect=bus.connect,
        extra=extra,
    )
    return open_bus(cfg)


def run_node(
    core: NodeCore | Sequence[tuple[str, NodeCore, RecorderPort | None]],
    node: str,
    run_id: str,
    bus: Bus,
    out_dir: Path,
    *,
    viz: RecorderPort | None = None,
    digests: Mapping[str, str] | None = None,
) -> int:
    """Subscribe, wait for subscribers on every published key, declare the token(s), run the loop.

    ``core`` is one core (of ``node``, recording to ``viz``) or several ``(node, core, viz)``
    hosted by this process (agents grouped: ``fdir agent --id 0-4``); each keeps its own
    liveliness token, part files and recording, so the rest of the run sees them as it sees
    agents in processes of their own. ``digests``: this process's scenario digests
    (``scenario.digest.scenario_digests``), announced per node before its liveliness token
    (``keys.scenario_token``) for the sim's start-up check."""
    hosted = [(node, core, viz)] if isinstance(core, NodeCore) else list(core)
    member_keys, subscribed = [], set()
    for _, c, _ in hosted:
        topics = [keys.topic_key(run_id, t) for t in c.subscriptions()]
        for key in topics:
            if key not in subscribed:  # the members' common keys (control) once
                subscribed.add(key)
                bus.subscribe(key)
        member_keys.append(frozenset(topics))
    published = [keys.topic_key(run_id, t) for _, c, _ in hosted for t in c.publishes()]
    if len(hosted) > 1:  # a host: its agents' frames and steps in one batch each per tick
        bus.subscribe(keys.sensors(run_id, node))
        published.append(keys.host_steps(run_id, node))
    bus.watch_liveliness(keys.alive_all(run_id))  # the sim gone: stop; a node back: re-send
    for key in published:
        if not bus.wait_for_subscribers(key, HANDSHAKE_TIMEOUT_S):
            print(
                f"[{node}] nobody subscribes to {key} after {HANDSHAKE_TIMEOUT_S:.0f} s",
                file=sys.stderr,
            )
            return ExitCode.BAD_INPUT
    for name, _, _ in hosted:
        if digests is not None:  # first: the sim checks it once it has seen the alive token
            bus.declare_token(keys.scenario_token(run_id, name, dict(digests)))
        bus.declare_token(keys.alive(run_id, name))
    # the part files once the node is in the run (a test's sign that it joined)
    members = [
        Member(core=c, writer=PartWriter(out_dir, name), viz=v, keys=k)
        for (name, c, v), k in zip(hosted, member_keys, strict=True)
    ]
    return node_loop(members, bus, run_id, process=node)


def serve(
    opts: NodeOptions,
    node: str,
    build_core: Callable[[Scenario], NodeCore],
    build_recorder: Callable[[Scenario, NodeOptions], Recorder],
) -> int:
    """Run a non-sim node process to completion; returns its exit code (:class:`ExitCode`)."""
    return serve_hosted(
        opts, node, [node], lambda sc, _: build_core(sc), lambda sc, o, _: build_recorder(sc, o)
    )


def serve_hosted(
    opts: NodeOptions,
    process: str,
    nodes: Sequence[str],
    build_core: Callable[[Scenario, str], NodeCore],
    build_recorder: Callable[[Scenario, NodeOptions, str], Recorder],
) -> int:
    """Run a process hosting the cores of ``nodes`` (one, or several agents) to completion."""
    from swarm_fdir.scenario.digest import scenario_digests

    install_interrupt_handlers()  # SIGINT/SIGTERM: stop cleanly, flush outputs, exit 130
    try:
        scenario = load_checked(opts, process)
        hosted = [
            (n, build_core(scenario, n), None if opts.no_viz else build_recorder(scenario, opts, n))
            for n in nodes
        ]
        with open_node_bus(opts.bus, process) as bus:
            return run_node(
                hosted, process, opts.run_id, bus, opts.out, digests=scenario_digests(scenario)
            )
    except (BadInput, OSError) as exc:
        return failure_exit(process, exc)


def failure_exit(process: str, exc: BadInput | OSError) -> ExitCode:
    """One line on stderr for a process that could not run, and its exit code: bad input
    (``BAD_INPUT``) or an output it cannot write, such as a full disk (``FAILED``, no traceback)."""
    if isinstance(exc, BadInput):
        print(f"fdir: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    print(f"fdir: {process}: cannot write its outputs: {exc.strerror or exc}", file=sys.stderr)
    return ExitCode.FAILED
