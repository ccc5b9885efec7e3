"""The sim process shell: clock master over the bus (thin: the logic is in ``sim.core``).

Start-up handshake: every other node subscribes, waits until its own publishers have matching
subscribers, then declares its liveliness token; the sim waits for every expected token, then for
matching subscribers on its own keys, then runs tick 0. A node whose token disappears (the
process died) or that misses a barrier for ``barrier_timeout_s`` is dropped: a lost agent leaves
the barrier and the run goes on; a lost comms proxy or ground aborts the run (exit code 1).
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from pathlib import Path

from swarm_fdir.inspection.world import World
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.digest import differing_sections, scenario_digests
from swarm_fdir.sim.core import ScenarioMismatch, SimCore
from swarm_fdir.wire import keys
from swarm_fdir.wire.bus import Bus
from swarm_fdir.wire.exitcodes import ExitCode
from swarm_fdir.wire.ports import RecorderPort
from swarm_fdir.wire.runtime import (
    PartWriter,
    RateLimitedLog,
    accept_sample,
    batch_outputs,
    encoded,
    expand_batch,
    finish_node,
    flush_core,
    install_interrupt_handlers,
    interrupted,
    resend,
    route,
)
from swarm_fdir.wire.shell import (
    BadInput,
    NodeOptions,
    failure_exit,
    load_checked,
    open_node_bus,
)
from swarm_fdir.wire.worldcache import world_for

STARTUP_TIMEOUT_S = 120.0
SCENARIO_WAIT_S = 5.0
"""How long the sim waits for a node's scenario digests once its alive token is in."""
GONE_WINDOW_S = 0.5
HEARTBEAT_S = 1.0


def start_heartbeat(state: dict, every_s: float = HEARTBEAT_S) -> threading.Event:
    """Print ``PROGRESS tick n_ticks`` every ``every_s`` from a daemon thread (launcher protocol;
    ``state["core"]`` is the core once it exists, ``0 0`` before): the launcher knows the sim is
    alive, and how far it got, from its start (loading a big scenario included); a stopped
    (SIGSTOP) or dead sim falls silent. Set the returned event to end it."""
    done = threading.Event()

    def beat() -> None:
        while not done.wait(every_s):
            core = state.get("core")
            tick, total = (min(core.tick, core.n_ticks), core.n_ticks) if core else (0, 0)
            with contextlib.suppress(OSError, ValueError):
                sys.stdout.write(f"PROGRESS {tick} {total}\n")
                sys.stdout.flush()

    threading.Thread(target=beat, daemon=True, name="sim-heartbeat").start()
    return done


def build_core(scenario: Scenario, world: World | None = None) -> SimCore:
    """The sim core (sees the full scenario, faults included)."""
    return SimCore(scenario, world or world_for(scenario))


def build_recorder(scenario: Scenario, opts: NodeOptions, world: World) -> RecorderPort:
    """The truth side of the recording (and the run's blueprint)."""
    from swarm_fdir.sim.viz import SimRecorder

    return SimRecorder(
        opts.part_rrd(keys.SIM),
        opts.rerun_id,
        world,
        scenario.agents.count,
        prior_variance=scenario.target.prior_variance,
        duration_s=scenario.time.duration_s,
        live_url=opts.viewer,
        # the ground keeps a navigation-error estimate (ground.nav_error): show it
        nav_estimate=scenario.sensor.nav_gm_sigma_m > 0 and scenario.fdir.evidence == "full",
    )


def main(opts: NodeOptions) -> int:
    """Run the sim process (the clock master) to completion; returns the exit code."""
    install_interrupt_handlers()  # SIGINT/SIGTERM: stop cleanly, flush outputs, exit 130
    state: dict = {}
    heartbeat = start_heartbeat(state) if opts.progress_every else None
    try:
        scenario = load_checked(opts, keys.SIM)
        world = world_for(scenario)
        viz = None if opts.no_viz else build_recorder(scenario, opts, world)
        with open_node_bus(opts.bus, keys.SIM) as bus:
            return run_sim(
                scenario,
                opts.run_id,
                bus,
                opts.out,
                viz=viz,
                barrier_timeout_s=opts.barrier_timeout_s,
                realtime_factor=opts.realtime_factor,
                progress_every=opts.progress_every,
                world=world,
                heartbeat_state=state,
                agent_hosts=opts.agent_hosts,
            )
    except (BadInput, OSError) as exc:
        return failure_exit(keys.SIM, exc)
    finally:
        if heartbeat is not None:
            heartbeat.set()


def expected_nodes(n_agents: int) -> list[str]:
    """Every node the sim waits for at start-up."""
    return [keys.COMMS, keys.GROUND, *[keys.agent_node(i) for i in range(n_agents)]]


def run_sim(
    scenario: Scenario,
    run_id: str,
    bus: Bus,
    out_dir: Path,
    *,
    viz: RecorderPort | None = None,
    barrier_timeout_s: float = 30.0,
    realtime_factor: float | None = None,
    progress_every: int = 0,
    world: World | None = None,
    heartbeat_state: dict | None = None,
    agent_hosts: tuple[tuple[int, ...], ...] = (),
) -> int:
    """Run the sim node to completion. Returns the process exit code.

    ``agent_hosts``: the agents hosted together by one process each; their sensor frames go
    to that process in one ``batch`` per tick (``runtime.batch_outputs``), the same frames. The
    sim takes the step batches of any host (validated part by part) whether it was told or not.
    """
    core = build_core(scenario, world)
    host_of = {a: keys.host_node(ids) for ids in agent_hosts for a in ids}
    writer = PartWriter(out_dir, keys.SIM)
    log = RateLimitedLog(keys.SIM)
    if heartbeat_state is not None:
        heartbeat_state["core"] = core
    for topic in core.subscriptions():
        bus.subscribe(keys.topic_key(run_id, topic))
    bus.subscribe(keys.host_steps_all(run_id))  # the step batches of agent hosts
    bus.watch_liveliness(keys.alive_all(run_id))
    bus.declare_token(keys.alive(run_id, keys.SIM))  # the nodes stop when it vanishes
    code = _handshake(core, bus, run_id, scenario.agents.count, sorted(set(host_of.values())))
    wall0 = time.monotonic()
    last_progress = time.monotonic()
    last_out: list[tuple[str, bytes]] = []  # the last tick's messages (re-sent after an outage)
    outage: tuple[float, set[str]] | None = None  # (since, nodes not back yet)
    link_back: float | None = None  # when the sim's link came back during an outage
    gone: set[str] = set()  # members whose token vanished
    while code == 0 and not core.finished:
        if core.outbox:  # a roster after a drop: the comms proxy stops waiting for that agent
            roster = encoded(run_id, core.outbox)
            core.outbox.clear()
            resend(bus, roster)
            last_out += roster
        while core.ready():
            if realtime_factor:
                lag = core.tick * core.dt_s / realtime_factor - (time.monotonic() - wall0)
                if lag > 0:
                    time.sleep(lag)
            last_out = encoded(run_id, batch_outputs(core.step(), "sensor", host_of, keys.SIM))
            resend(bus, last_out)
            flush_core(core, writer, viz)
            last_progress = time.monotonic()
            if progress_every and (core.tick % progress_every == 0 or core.finished):
                sys.stdout.write(f"PROGRESS {min(core.tick, core.n_ticks)} {core.n_ticks}\n")
                sys.stdout.flush()
        if core.finished:
            break
        core.prepare()  # the agents' steps are in: compute while the comms proxy does
        event = bus.get(timeout_s=0.2)
        if event is not None:
            node = keys.node_from_alive_key(event.key)
            if event.kind == "sample":
                accept_any(core, run_id, event.key, event.payload, log)
            elif event.kind == "gone":
                lost, back = _tokens_gone(core, bus, node, log, run_id)
                gone |= lost
                if lost and outage is None:
                    print(
                        "[sim] connection to the Zenoh network lost (every node vanished at "
                        f"once: router down?); waiting up to {barrier_timeout_s:.0f} s for it",
                        file=sys.stderr,
                    )
                    outage, link_back = (time.monotonic(), set(lost)), None
                for name in back:  # came back within the window: it may have missed messages
                    gone.discard(name)
                    resend(bus, last_out)
            elif event.kind == "alive" and node in gone:  # back after an outage: re-send
                gone.discard(node)
                resend(bus, last_out)
            if outage is not None:
                outage[1].difference_update(set(outage[1]) - gone)
                if not outage[1]:
                    print("[sim] every node is back: the run goes on", file=sys.stderr)
                    outage, last_progress = None, time.monotonic()
        if outage is not None:
            now = time.monotonic()
            if link_back is None and bus.peers():  # the sim's own link is back: the tokens
                link_back = now  # are re-announced after it (issue 35: grace from the return)
            limit = outage[0] + barrier_timeout_s
            if link_back is not None:
                limit = max(limit, link_back + OUTAGE_RETURN_GRACE_S)
            if now > limit:
                for name in sorted(outage[1]):
                    core.node_lost(
                        name,
                        "connection to the Zenoh network lost (every node vanished at once: "
                        f"router down?) and not back within {barrier_timeout_s:.0f} s",
                    )
                outage, last_progress = None, time.monotonic()
        elif event is None and time.monotonic() - last_progress > barrier_timeout_s:
            core.close_barrier()
            for node in core.missing():
                core.node_lost(node, f"barrier timeout ({barrier_timeout_s:.0f} s)")
            last_progress = time.monotonic()
        # a signal is the cause of whatever this loop saw since: Ctrl-C reaches every node of
        # the group, and a peer that exits first is no "lost" node (its token gone in the same
        # iteration made the reason "ground lost" under load)
        if interrupted():
            core.aborted = interrupted()
        if core.aborted:
            print(f"[sim] run aborted: {core.aborted}", file=sys.stderr)
            route(bus, run_id, core.abort_messages())
            code = ExitCode.INTERRUPTED if interrupted() else 1
    finish_node(core, writer, viz, extra={"loop_wall_s": time.monotonic() - wall0})
    time.sleep(0.2)  # let the Stop reach everyone before the session closes
    return code


OUTAGE_RETURN_GRACE_S = 5.0
"""After a network outage (every node vanished at once), how long the sim waits for the nodes'
tokens once its own link is back, even if the barrier timeout has passed by then: the link is
back before the tokens are re-announced, so an outage just under the bound still survives."""


def _tokens_gone(
    core: SimCore, bus: Bus, first: str, log: RateLimitedLog, run_id: str
) -> tuple[set[str], set[str]]:
    """A node's token vanished: its process exited, or this process lost its own network link.

    Tokens that vanish with it within ``GONE_WINDOW_S`` are gathered (samples meanwhile are
    accepted as usual): if every node still in the run vanished at once, or this process has no
    link left, the network is gone (a router restart), not the processes: those nodes are
    returned (the caller waits for them to come back, up to the barrier timeout) instead of
    dropped. Returns (nodes the network lost, nodes that came back within the window).
    """
    gone = [first]
    back: set[str] = set()
    deadline = time.monotonic() + GONE_WINDOW_S
    while (left := deadline - time.monotonic()) > 0:
        event = bus.get(timeout_s=left)
        if event is None:
            break
        if event.kind == "gone":
            gone.append(keys.node_from_alive_key(event.key))
        elif event.kind == "alive":
            back.add(keys.node_from_alive_key(event.key))
        elif event.kind == "sample":
            accept_any(core, run_id, event.key, event.payload, log)
    if interrupted():  # a Ctrl-C to the process group: the others exit with this one
        return set(), set()
    members = {keys.COMMS, keys.GROUND, *map(keys.agent_node, core.live)}
    if not bus.peers() or members <= set(gone):
        return {n for n in gone if n in members} - back, back & members
    for node in gone:
        if node not in back:
            core.node_lost(node, "process exited")
    return set(), set()


def accept_any(core: SimCore, run_id: str, key: str, payload: bytes, log: RateLimitedLog) -> None:
    """One sample, or each agent's part of a host's step batch, to the core (as a sample of
    the agent's own key: ``runtime.expand_batch``)."""
    for k, p in expand_batch(core, run_id, key, payload, log):
        accept_sample(core, k, p, log)


def _announced_digests(
    bus: Bus, run_id: str, nodes: list[str], wait_s: float = SCENARIO_WAIT_S
) -> dict[str, list[dict[str, str]]]:
    """Every node's announced scenario digests (``keys.scenario_token``), by node (one entry
    per token: a node declares one, a forger in plain mode may add more). A node declares its
    token before its alive token, so it is normally there at once; the query is repeated for
    up to ``wait_s`` while a node's is missing."""
    deadline = time.monotonic() + wait_s
    while True:
        found: dict[str, list[dict[str, str]]] = {}
        for key in bus.liveliness_tokens(keys.scenario_tokens_all(run_id)):
            parsed = keys.parse_scenario_token(run_id, key)
            if parsed is not None and parsed[0] in nodes:
                found.setdefault(parsed[0], []).append(parsed[1])
        if set(found) >= set(nodes) or time.monotonic() > deadline or interrupted():
            return found
        time.sleep(0.1)


def scenario_problem(
    mine: dict[str, str], announced: dict[str, list[dict[str, str]]], nodes: list[str]
) -> str | None:
    """Why the run must not start (the nodes read other scenarios than the sim), or None.

    Names each node that differs and the sections (``scenario.digest``) it differs in (any of
    its announcements that differs counts), and the nodes that announced nothing; the fix is
    one scenario for all (the path may differ)."""
    groups: dict[str, list[str]] = {}  # what is wrong -> the nodes it is wrong for
    for node in nodes:
        if not announced.get(node):
            groups.setdefault("announced no scenario digests (an older swarm-fdir?)", []).append(
                node
            )
            continue
        differ = sorted({s for d in announced[node] for s in differing_sections(mine, d)})
        if differ:
            groups.setdefault(f"in {', '.join(differ)}", []).append(node)
    if not groups:
        return None
    lines = [
        f"{', '.join(names)} "
        + (what if what.startswith("announced") else f"differ{'s' * (len(names) == 1)} {what}")
        for what, names in groups.items()
    ]
    return (
        "the nodes do not run the sim's scenario: " + "; ".join(lines) + ". Start every node "
        "from the same scenario (the same file content: its path may differ) with the same "
        "--seed and --set, and (software) the same swarm-fdir code and numpy, scipy, trimesh "
        "and embreex versions; `fdir run` does this itself"
    )


def _handshake(
    core: SimCore, bus: Bus, run_id: str, n_agents: int, hosts: list[str] | None = None
) -> int:
    """Wait for every node's token, then for subscribers on the sim's keys (a host's batch
    key too). 0 ok, 1 timeout."""
    waiting = set(expected_nodes(n_agents))
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while waiting and time.monotonic() < deadline and not interrupted():
        event = bus.get(timeout_s=0.5)
        if event is not None and event.kind == "alive":
            waiting.discard(keys.node_from_alive_key(event.key))
    if interrupted():
        core.aborted = interrupted()
        route(bus, run_id, core.abort_messages())
        return ExitCode.INTERRUPTED
    if waiting:
        print(f"[sim] start-up timed out waiting for {sorted(waiting)}", file=sys.stderr)
        core.aborted = f"start-up timed out waiting for {sorted(waiting)}"
        route(bus, run_id, core.abort_messages())
        return 1
    problem = scenario_problem(
        scenario_digests(core.scenario),
        _announced_digests(bus, run_id, expected_nodes(n_agents)),
        expected_nodes(n_agents),
    )
    if problem is not None:
        print(f"[sim] {problem}", file=sys.stderr)
        core.aborted = "scenario mismatch (the sim's log names the nodes and sections)"
        core.events.append(ScenarioMismatch(t_ns=0, detail=problem))
        route(bus, run_id, core.abort_messages())
        return ExitCode.BAD_INPUT
    published = [keys.topic_key(run_id, t) for t in core.publishes()]
    for key in published + [keys.sensors(run_id, h) for h in hosts or ()]:
        if not bus.wait_for_subscribers(key, timeout_s=30.0):
            print(f"[sim] no subscriber on {key}", file=sys.stderr)
            return 1
    return 0
