"""``fdir run``: validate, start every process, show progress, merge outputs.

The sim listens on a free loopback port; every other process connects to it (peers then find each
other by gossip). Children are started with ``python -m swarm_fdir.app.cli <node> ...`` so the launcher works
from a source tree as well as from an installed package. Outputs: ``DIR/events.jsonl``,
``DIR/summary.json``, ``DIR/recording.rrd`` (the per-process recordings merged).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from swarm_fdir.app.options import RunOptions
from swarm_fdir.app.outputs import (
    build_summary,
    lock_out_dir,
    merge_events,
    prepare_out_dir,
    write_summary,
    write_windows_table,
)
from swarm_fdir.app.process import EOF, ManagedProcess, ProcessStartError, raise_interrupt
from swarm_fdir.app.progress import Progress
from swarm_fdir.inspection.poi_check import warning_line as poi_warning
from swarm_fdir.jsonfile import write_json_atomic
from swarm_fdir.scenario import PlanningConfig, Scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.exitcodes import ExitCode
from swarm_fdir.wire.shell import BadInput
from swarm_fdir.wire.worldcache import WORLD_CACHE_ENV

CHILD_GRACE_S = 15.0
CHILD_STOP_S = 8.0  # after Ctrl-C: SIGTERM, then SIGKILL whoever is still running
ROUTER_START_S = 30.0


def tick_progress(
    opts: RunOptions, scenario: Scenario
) -> tuple[Progress, Callable[[int, int], None]]:
    """The run's progress display and its ``(tick, n_ticks)`` callback."""
    progress = Progress(scenario.time.n_ticks, desc="sim", unit="ticks", quiet=opts.quiet)
    dt_s = scenario.time.dt_s

    def on_tick(tick: int, total: int) -> None:
        progress.update_to(tick, f"sim {tick * dt_s:.0f} s")

    return progress, on_tick


def paced(
    on_tick: Callable[[int, int], None], dt_s: float, realtime_factor: float | None
) -> Callable[[int, int], None]:
    """``on_tick`` that also holds the in-process run at ``realtime_factor`` times real time
    (``--realtime-factor``): after sim tick ``k`` it sleeps until ``k dt / factor`` of wall
    time has passed since the first tick -- the sim node's pacing of the processes
    (``sim.node``), so ``--in-process --realtime-factor X`` paces the run as the processes do
    (before, the in-process path ignored the flag). ``None`` or 0: as fast as possible."""
    if not realtime_factor:
        return on_tick
    wall0: list[float] = []

    def on_paced_tick(tick: int, total: int) -> None:
        if not wall0:
            wall0.append(time.monotonic())
        lag = tick * dt_s / realtime_factor - (time.monotonic() - wall0[0])
        if lag > 0:
            time.sleep(lag)
        on_tick(tick, total)

    return on_paced_tick


def merge_recordings(out: Path) -> str | None:
    """Merge ``parts/*.rrd`` into ``recording.rrd`` with the ``rerun`` CLI. Returns an error or None.

    ``rrd optimize`` merges and compacts (~20x fewer chunks than ``rrd merge``: a viewer loads it
    in seconds instead of minutes)."""
    parts = sorted((out / "parts").glob("*.rrd"))
    if not parts:
        return None
    rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    tmp = out / ".recording.rrd.tmp"  # then renamed: a crash never leaves half a recording
    proc = subprocess.run(
        [rerun, "rrd", "optimize", *map(str, parts), "-o", str(tmp)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        return f"rerun rrd optimize failed: {proc.stderr.strip()[-500:]}"
    tmp.replace(out / "recording.rrd")
    return None


@dataclass(frozen=True)
class LaunchResult:
    """What a run leaves: the exit code, and the summary (None if nothing ran)."""

    code: int
    summary: dict | None


def load_run_scenario(opts: RunOptions) -> Scenario:
    """The scenario of ``fdir run`` (and its mesh), or :class:`BadInput` with one line."""
    from swarm_fdir.inspection.target import TargetError, load_mesh
    from swarm_fdir.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(
            opts.scenario, seed=opts.seed, overrides=dict(opts.overrides) or None
        )
        load_mesh(scenario.target.mesh)
    except (ScenarioError, TargetError, OSError) as exc:
        raise BadInput(str(exc)) from None
    return scenario


def launch(opts: RunOptions) -> int:
    """Run ``fdir run``: 0 ok, 1 failed, 2 bad input (nothing started), 130 interrupted."""
    try:
        return execute(opts, load_run_scenario(opts)).code
    except BadInput as exc:
        print(f"fdir: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT


def execute(opts: RunOptions, scenario: Scenario) -> LaunchResult:
    """Run a validated scenario end to end (raises :class:`BadInput` before anything starts)."""
    from swarm_fdir.wire.shell import check_out_dir

    live_url = _check_live_viewer(opts)
    check_agents_per_process(opts)
    if opts.secure is not None:
        from swarm_fdir.wire.security import SecurityError, check_cert_dir

        n = scenario.agents.count
        hosts = agent_processes(n, opts.agents_per_process) if opts.agents_per_process > 1 else []
        try:  # an agent host proves its own identity (fdir certs --agent-host)
            check_cert_dir(opts.secure, n, processes=tuple(hosts))
        except SecurityError as exc:
            raise BadInput(str(exc)) from None
    check_memory(scenario, processes=not opts.in_process)
    check_planning(scenario)
    out = Path(opts.out)
    lock = lock_out_dir(out)  # one launch per --out at a time, held until this returns
    try:
        prepare_out_dir(out, force=opts.force)
        check_out_dir(out)
        return _execute_locked(opts, scenario, out, live_url)
    finally:
        if lock is not None:
            lock.close()


def _execute_locked(
    opts: RunOptions, scenario: Scenario, out: Path, live_url: str | None
) -> LaunchResult:
    """:func:`execute` once ``out`` is locked and prepared."""
    run_id = keys.check_run_id(opts.run_id or f"run-{uuid.uuid4().hex[:12]}")
    main = threading.current_thread() is threading.main_thread()
    previous_term = signal.signal(signal.SIGTERM, raise_interrupt) if main else None
    web = None
    try:
        web = _start_live_viewer(opts)
        if web is not None:
            live_url = web.grpc_url
        return _run(opts, scenario, out, run_id, web, live_url)
    except OSError as exc:  # a full disk, a vanished directory: one line, a valid summary
        reason = f"cannot write the outputs in {out}: {exc.strerror or exc}"
        print(f"fdir: {reason}", file=sys.stderr)
        summary = {"complete": False, "reason": reason, "run_id": run_id, "scenario": scenario.name}
        write_summary(out, summary)
        return LaunchResult(ExitCode.FAILED, summary)
    finally:
        if web is not None:
            web.stop()  # whatever happened (Ctrl-C, SIGTERM included), no server is left behind
        if main:
            signal.signal(signal.SIGTERM, previous_term)


def check_agents_per_process(opts: RunOptions) -> None:
    """:class:`BadInput` unless ``agents_per_process`` is a whole number >= 1 that the run's mode
    can use (:func:`agents_per_process_problem`)."""
    problem = agents_per_process_problem(opts.agents_per_process, in_process=opts.in_process)
    if problem:
        raise BadInput(problem)


def agents_per_process_problem(k: object, *, in_process: bool) -> str | None:
    """Why ``--agents-per-process k`` cannot be used (``fdir run``, ``fdir campaign``), or None:
    not a whole number >= 1, or above 1 in-process (no agent processes). Secured, each agent
    host proves its own identity (``fdir certs --agent-host``; checked with the certificates)."""
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        return f"--agents-per-process {k!r}: give a whole number >= 1 (1: one per process)"
    if k > 1 and in_process:
        return (
            f"--agents-per-process {k}: in-process runs have no agent processes; drop "
            "--in-process (fdir campaign: add --mode processes) or --agents-per-process"
        )
    return None


def agent_processes(n_agents: int, per_process: int) -> list[str]:
    """The agent processes' names: consecutive ids, ``per_process`` to a process (the last may
    host fewer): ``agent-I`` for one, ``agents-A-B`` for several (``keys.host_node``)."""
    return [
        keys.host_node(range(a, min(a + per_process, n_agents)))
        for a in range(0, n_agents, per_process)
    ]


def check_memory(scenario: Scenario, *, processes: bool = True) -> None:
    """:class:`BadInput` (one line naming ``target.n_pois``) if the run's largest message or its
    estimated memory (``swarm_fdir.wire.footprint``) does not fit, before anything starts."""
    from swarm_fdir.wire.shell import check_resources

    check_resources(scenario, in_process=not processes)


def check_planning(scenario: Scenario) -> None:
    """:class:`BadInput` (one line naming ``[planning]``) if a planned run's safe set admits no
    candidate PROs (a keep-out and reach that leave no safe orbit: ``planning.family``), before
    anything starts; for ``pros = "assigned"`` the assignment itself is made here (and cached
    for this process)."""
    if scenario.planning.pros == "fixed":
        return
    from swarm_fdir.planning.family import candidate_pros
    from swarm_fdir.scenario.views import planning_options
    from swarm_fdir.wire.worldcache import world_for

    public = scenario.public()
    base = world_for(dataclasses.replace(public, planning=PlanningConfig()))
    options = planning_options(public, base)
    try:
        candidate_pros(
            options.n_candidates,
            base.n_rad_s,
            seed=options.seed,
            keep_out_radius_m=options.safe.keep_out_radius_m,
            reach_m=options.safe.max_range_m,
            include=base.pros,
        )
        world_for(public)
    except ValueError as exc:
        raise BadInput(
            f"[planning] pros = {scenario.planning.pros!r}: no safe PRO set ({exc}) with keep-out "
            f"{options.safe.keep_out_radius_m:.1f} m (planning.keep_out_m + margin_m) and reach "
            f"{options.safe.max_range_m:.1f} m (sensor.max_range_m); lower planning.keep_out_m, "
            "margin_m or min_separation_m, or raise sensor.max_range_m"
        ) from None


def _ship_scenario(scenario: Scenario, out: Path) -> Path:
    """Write the resolved scenario for the children (they run exactly what was validated)."""
    from swarm_fdir.scenario import scenario_to_dict

    path = out / "parts" / "scenario.json"
    write_json_atomic(path, scenario_to_dict(scenario))
    return path


def _ship_world(scenario: Scenario, directory: Path) -> Path | None:
    """Build the world once and write it for the children (``wire.worldcache.WORLD_CACHE_ENV``):
    each then loads it (0.05 s) instead of importing trimesh and building it (~0.8 CPU-s). The
    file carries the scenario's content key, so a child uses it only for its own scenario; a
    node started by hand, without it, builds the world itself. None if there is no key (an
    unreadable mesh file: the children build, and report it) or the file cannot be written."""
    from swarm_fdir.wire.worldcache import save_world, world_for, world_key

    public = scenario.public()
    key = world_key(public)
    if key is None:
        return None
    path = directory / "world.npz"
    try:
        save_world(world_for(public), path, key)
    except OSError:  # a full disk: the file is an optimisation, the children build their own
        return None
    return path


def _run(
    opts: RunOptions, scenario, out: Path, run_id: str, web, live_url: str | None
) -> LaunchResult:
    """Run the scenario (in-process or as processes), merge the outputs, serve if asked."""
    progress_display, progress = tick_progress(opts, scenario)
    wall0 = time.monotonic()
    errors: dict[str, str] = {}
    interrupted = False
    if opts.in_process:
        from swarm_fdir.app.harness import recorder_factory, run_in_process
        from swarm_fdir.wire.shell import NodeOptions

        viz_factory = None
        if not opts.no_viz:
            node_opts = NodeOptions(scenario=opts.scenario, run_id=run_id, out=out, viewer=live_url)
            viz_factory = recorder_factory(scenario, node_opts)
        pace = paced(progress, scenario.time.dt_s, opts.realtime_factor)
        result = run_in_process(scenario, out, viz_factory=viz_factory, progress=pace)
        if result.aborted:
            errors["sim"] = result.aborted
        mode = "in_process"
    else:
        shipped = _ship_scenario(scenario, out)
        opts = dataclasses.replace(opts, scenario=shipped, seed=None)
        with tempfile.TemporaryDirectory(prefix="fdir-world-") as tmp:  # not in --out: a cache
            world_file = _ship_world(scenario, Path(tmp))
            errors, interrupted = _run_processes(
                scenario, opts, out, run_id, progress, live_url, world_file
            )
        mode = "processes"
    progress_display.close()
    try:
        merge_events(out, scenario.agents.count)
        if not opts.no_viz:
            err = merge_recordings(out)
            if err:
                errors["recording"] = err
    except OSError as exc:  # a full disk: the summary is still built (in memory) and written small
        errors["outputs"] = f"cannot write the outputs in {out}: {exc.strerror or exc}"
    summary = build_summary(
        out,
        scenario,
        run_id,
        wall_time_s=time.monotonic() - wall0,
        mode=mode,
        process_errors=errors,
        interrupted=interrupted,
    )
    print(headline(summary), file=sys.stderr)
    table_error = write_windows_table(out)
    if table_error:
        print(f"fdir: {table_error}", file=sys.stderr)
    write_error = errors.get("outputs") or summary.get("write_error")
    if write_error:
        print(f"fdir: {write_error}", file=sys.stderr)
    if (summary.get("poi_check") or {}).get("unseeable"):
        print(f"fdir: {poi_warning(summary['poi_check'])}", file=sys.stderr)
    if not interrupted and not opts.no_viz:
        prog = sys.argv[0] if Path(sys.argv[0]).name == "fdir" else "fdir"  # as the user typed it
        print(f"fdir: next: {prog} report {out}  |  {prog} view {out}", file=sys.stderr)
    if web is not None and not interrupted:
        from swarm_fdir.app.viewer import serve_until_interrupted

        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C here is the normal way out
            print(
                f"fdir: still serving at {web.web_url} (Ctrl-C stops)", file=sys.stderr, flush=True
            )
            serve_until_interrupted(web)
    if interrupted:
        return LaunchResult(ExitCode.INTERRUPTED, summary)
    ok = summary["complete"] and "sim" not in errors and not write_error
    return LaunchResult(ExitCode.OK if ok else ExitCode.FAILED, summary)


def _check_live_viewer(opts: RunOptions) -> str | None:
    """The live viewer URL from ``--viewer`` (checked: :class:`BadInput` if nobody listens)."""
    live_url = None if opts.no_viz else opts.viewer
    if live_url:
        from swarm_fdir.app.viewer import ViewerError, check_viewer  # imports rerun: only if used

        try:
            check_viewer(live_url)
        except ViewerError as exc:
            raise BadInput(str(exc)) from None
    return live_url


def _start_live_viewer(opts: RunOptions):
    """With ``--serve-web``: start the web server (the run streams to its gRPC URL)."""
    if opts.no_viz or not opts.serve_web:
        return None
    from swarm_fdir.app.viewer import ViewerError, start_web_server  # imports rerun: only if used

    try:
        web = start_web_server(opts.grpc_port, opts.web_port)
    except ViewerError as exc:
        raise BadInput(f"--serve-web: {exc}") from None
    print(f"fdir: web viewer at {web.web_url}", file=sys.stderr, flush=True)
    return web


def headline(summary: dict) -> str:
    """One line about a run; any field may be missing or None (a run that died)."""
    c = summary.get("comms") or {}
    alarms = sum(len(a.get("alarms") or []) for a in summary.get("agents") or [])
    h = (summary.get("global") or {}).get("H_final")
    h_text = f"{h:.4g}" if isinstance(h, int | float) else "n/a"
    state = "complete" if summary.get("complete") else "INCOMPLETE"
    if not summary.get("complete") and summary.get("reason"):
        state += f" ({summary['reason']})"
    tampered = summary.get("tampered") or {}
    if tampered:
        explained = tampered.get("explained_by_fdir")
        state += (
            f"; TAMPERED: {tampered.get('conflicts', 0)} message conflicts, "
            f"{tampered.get('refused_messages', 0)} messages refused"
            + (f" ({explained} of them from agents the FDIR identified)" if explained else "")
            + ("; the router refused peers" if "router_refusals" in tampered else "")
            + " (summary.json: tampered)"
        )
    elif summary.get("refused_explained"):  # a fault's own refused messages, not an attack
        state += "; refused " + ", ".join(
            f"{row['refused_messages']} messages of {sender} (identified: {row['type']})"
            for sender, row in summary["refused_explained"].items()
        )
    return (
        f"fdir: {summary.get('ticks', 0)} ticks, {summary.get('sim_time_s') or 0:.0f} s sim in "
        f"{summary.get('wall_time_s') or 0:.1f} s wall; H {h_text}; "
        f"messages {c.get('sent', 0)} sent / {c.get('delivered', 0)} delivered; "
        f"{alarms} alarms; {state}"
    ) + "".join(f"\nfdir: {line}" for line in (*fault_lines(summary), *recovery_lines(summary)))


RECOVERY_LINES = 4
"""Recovery actions the headline names one by one (the rest are counted; every one is a
``recovery_action`` event and a row of the report's "Recovery" table)."""


def recovery_lines(summary: dict) -> list[str]:
    """The headline's lines of a run with ``[recovery] enabled`` (none without, nor for a run
    with no fault and no alarm): each action
    of the ground (the policy, its agent and type, apply / undo / recovered, the decision time,
    whether its commands were delivered and how long that took): what the R of FDIR did (what
    it left is :func:`belief_line`)."""
    block = summary.get("recovery")
    if not isinstance(block, dict):
        return []
    actions = [a for a in block.get("actions") or [] if isinstance(a, dict)]
    lines = []
    for a in actions[:RECOVERY_LINES]:
        t_s = float(a.get("t_ns") or 0) / 1e9
        text = f"recovery: {a.get('action')} {a.get('policy')} of agent {a.get('agent')}"
        text += f" ({a.get('type')}) at {t_s:.0f} s"
        since, evidence = a.get("since_t_s"), a.get("evidence_t_s")
        if (  # a liar found late: what it fused from the evidence's onset on is retracted
            a.get("action") == "apply"
            and isinstance(since, int | float)
            and isinstance(evidence, int | float)
            and since < evidence
        ):
            text += f", retracted from {since:.0f} s"
        if a.get("command_ids"):
            delay = a.get("delivery_delay_s")
            text += (
                f", commands delivered in {delay:.0f} s"
                if a.get("delivered") and isinstance(delay, int | float)
                else ", commands NOT delivered"
            )
        lines.append(text if a.get("executed", True) else f"{text} ({_not_executed(a, summary)})")
    if len(actions) > RECOVERY_LINES:
        lines.append(f"recovery: {len(actions) - RECOVERY_LINES} more actions (events.jsonl)")
    avoidance = block.get("avoidance") or {}
    flown, declined = sum(avoidance.get("adopted") or []), avoidance.get("declined", 0)
    if flown or declined:
        dv = float(avoidance.get("delta_v_total_mps") or 0.0)
        lines.append(
            f"recovery: collision avoidance: {flown} detour(s) flown ({dv:.3g} m/s), "
            f"{declined} declined (its own execution error would drift more than it buys; "
            "events.jsonl)"
        )
    found = summary.get("faults_injected") or any(
        a.get("alarms") for a in summary.get("agents") or [] if isinstance(a, dict)
    )
    if not actions and found:  # a clean run (recovery is the default) says nothing of it
        lines.append("recovery: enabled, no action")
    return lines


def _not_executed(action: dict, summary: dict) -> str:
    """Why a recovery action was not carried out, in the headline's words: a passivation whose
    coast would leave the safe set waits (``check_passivation``; a later ``apply`` line when it
    goes out), a re-task or re-plan-around flies only with ``recovery.replan``."""
    if action.get("policy") == "passivate" and action.get("action") == "apply":
        return "deferred: its coast would leave the safe set; re-checked at each report"
    recovery = (summary.get("scenario_resolved") or {}).get("recovery") or {}
    if action.get("policy") in ("retask", "replan_around") and not recovery.get("replan"):
        return "recorded only: re-plans are off, recovery.replan"
    return "recorded, not executed"


def fault_lines(summary: dict) -> list[str]:
    """The headline's lines for a run with faults (none without): each fault injected and what
    the ground found for it (the alarm of the same agent at or after its start: its type and
    time, and the delay), alarms on agents without a fault, and the messages the comm model
    lost (out of range, at random, in bursts) -- what a user evaluating the detector asks first."""
    faults = summary.get("faults_injected") or []
    if not faults:
        return []
    agents = {a.get("id"): a for a in summary.get("agents") or []}
    lines = []
    for f in faults:
        agent, start_s = f.get("agent"), float(f.get("start_s") or 0.0)
        text = f"fault: {f.get('type')} on agent {agent} from {start_s:.0f} s"
        alarms = [
            al
            for al in (agents.get(agent) or {}).get("alarms") or []
            if float(al.get("t_s") or 0.0) >= start_s
        ]
        if alarms:
            first = alarms[0]
            t_s = float(first.get("t_s") or 0.0)
            text += (
                f" -> found as {first.get('type')} at {t_s:.0f} s ({t_s - start_s:.0f} s after"
                f" onset)"
            )
        else:
            text += " -> NOT found"
        lines.append(text)
    faulty = {f.get("agent") for f in faults}
    false = [a["id"] for a in agents.values() if a.get("alarms") and a.get("id") not in faulty]
    if false:
        lines.append(f"false alarms on agents {', '.join(map(str, false))}")
    lines.extend(belief_line(summary))
    c = summary.get("comms") or {}
    lost = {k: int(c.get(f"dropped_{k}") or 0) for k in ("range", "random", "burst")}
    lines.append(
        f"messages lost: {sum(lost.values())} of {c.get('sent', 0)} ({lost['range']} out of "
        f"range, {lost['random']} at random, {lost['burst']} in bursts)"
    )
    return lines


def belief_line(summary: dict) -> list[str]:
    """The ground's final H against the truth's (``mission``), and which way it is off:
    *optimistic* (the ground believes the inspection further along than it is: what a liar
    does, and what an FDIR system exists to prevent) or *conservative* (the ground's map lags
    the truth by the shares still in flight: every healthy run's floor). Empty without both."""
    mission = summary.get("mission") or {}
    h, g = mission.get("h_final_truth"), mission.get("h_final_ground")
    if not (isinstance(h, int | float) and isinstance(g, int | float)) or h <= 0:
        return []
    side = "optimistic" if g < h else "conservative"
    return [
        f"final H: the ground's {g:.4g}, the truth's {h:.4g} (the ground {abs(g - h) / h:.1%} {side})"
    ]


def _start_secure_router(endpoint: str, cert_dir, log: Path, env: dict) -> ManagedProcess:
    """Start ``fdir router --secure`` (mutual TLS, access control) and wait until it listens."""
    cmd = [sys.executable, "-m", "swarm_fdir", "router", "--listen", endpoint]
    cmd += ["--secure", str(cert_dir), "--stats", str(log.parent.parent / "router.refusals.json")]
    router = ManagedProcess("the secure router", cmd, log=log, env=env, stdout_pipe=True)
    try:
        router.wait_ready_line(ROUTER_START_S)
    except ProcessStartError as exc:
        raise RuntimeError(str(exc)) from None
    return router


def silence_limit_s(barrier_timeout_s: float) -> float:
    """How long the launcher waits with no line from the sim (it prints a heartbeat every
    second, ``sim/node.py``) before it declares the sim stopped or hung: tied to the barrier
    timeout (the longest the sim itself waits for a node)."""
    return barrier_timeout_s + CHILD_GRACE_S


def _watch_sim(sim: ManagedProcess, progress, limit_s: float) -> str | None:
    """Follow the sim's stdout until it closes; None, or why the sim had to be stopped."""
    last_heard = time.monotonic()
    while True:
        line = sim.next_line(1.0)
        if line is EOF:
            return None
        now = time.monotonic()
        if line is False:
            if now - last_heard > limit_s:
                how = "was stopped (SIGSTOP)" if sim.stopped_by_signal() else "stopped responding"
                return f"the sim {how}: nothing from it for {limit_s:.0f} s; the run was ended"
            continue
        last_heard = now
        parts = str(line).split()
        if len(parts) == 3 and parts[0] == "PROGRESS" and parts[1].isdigit() and parts[2].isdigit():
            progress(int(parts[1]), int(parts[2]))


def _stop_all(procs: dict[str, ManagedProcess], grace_s: float) -> None:
    """SIGTERM (and SIGCONT) to every child still running, then SIGKILL after ``grace_s``."""
    for proc in procs.values():
        proc.signal(signal.SIGTERM)
        proc.signal(signal.SIGCONT)
    deadline = time.monotonic() + grace_s
    for proc in procs.values():
        if proc.wait(max(0.1, deadline - time.monotonic())) is None:
            proc.stop(grace_s=0.1)


def _run_processes(
    scenario,
    opts: RunOptions,
    out: Path,
    run_id: str,
    progress,
    live_url: str | None,
    world_file: Path | None = None,
) -> tuple[dict[str, str], bool]:
    """Start and supervise every process. Returns (errors per node, interrupted).

    Every wait is bounded: the sim's stdout by :func:`silence_limit_s` (a SIGSTOPped or hung sim
    ends the run with a reason), the other children by ``CHILD_GRACE_S`` after the sim.
    """
    from swarm_fdir.wire.bus import free_tcp_port

    secure = opts.secure
    scheme = "tls" if secure is not None else "tcp"
    endpoint = opts.router or f"{scheme}/127.0.0.1:{free_tcp_port()}"
    nodes = [
        keys.SIM,
        keys.COMMS,
        keys.GROUND,
        *agent_processes(scenario.agents.count, opts.agents_per_process),
    ]
    logs = out / "parts" / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop(WORLD_CACHE_ENV, None)
    if world_file is not None:
        env[WORLD_CACHE_ENV] = str(world_file.resolve())
    procs: dict[str, ManagedProcess] = {}
    errors: dict[str, str] = {}
    interrupted = False
    main = threading.current_thread() is threading.main_thread()
    previous_term = signal.signal(signal.SIGTERM, raise_interrupt) if main else None
    previous_int = signal.getsignal(signal.SIGINT) if main else None
    router = None
    try:
        if secure is not None and not opts.router:
            router = _start_secure_router(endpoint, secure, logs / "router.log", env)
        for node in nodes:
            command = "agent" if node.startswith(("agent-", "agents-")) else node
            node_opts = opts.node(run_id, endpoint, node, live_url=live_url)
            if node == keys.SIM:  # the processes hosting several agents get batched frames
                hosts = [keys.host_ids(n) for n in nodes if n.startswith("agents-")]
                node_opts = dataclasses.replace(
                    node_opts, agent_hosts=tuple(ids for ids in hosts if ids)
                )
            cmd = [sys.executable, "-m", "swarm_fdir", *node_opts.to_argv(command)]
            procs[node] = ManagedProcess(
                node, cmd, log=logs / f"{node}.log", env=env, stdout_pipe=node == keys.SIM
            )
        sim = procs[keys.SIM]
        stalled = _watch_sim(sim, progress, silence_limit_s(opts.barrier_timeout_s))
        if stalled is not None:
            errors["launcher"] = stalled
            _stop_all(procs, CHILD_STOP_S)
        if sim.wait(CHILD_GRACE_S) is None:
            sim.stop(grace_s=CHILD_STOP_S)
        deadline = time.monotonic() + CHILD_GRACE_S
        for proc in procs.values():
            if proc.wait(max(0.1, deadline - time.monotonic())) is None:
                proc.stop(grace_s=0.1)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: every child stops cleanly (flushes, exits 130)
        interrupted = True
        if main:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a 2nd Ctrl-C must not orphan children
        _stop_all(procs, CHILD_STOP_S)
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous_term)
        for proc in procs.values():
            proc.stop(grace_s=0.1)  # closes the logs; a no-op for children that ended
        if main and previous_int is not None:  # Ctrl-C works again for the caller (the API
            signal.signal(signal.SIGINT, previous_int)  # in a notebook, a test session)
        if router is not None:
            router.stop()
    for node, proc in procs.items():
        code = proc.returncode
        if code not in (0, None) and node not in errors:
            tail = proc.log_tail()
            last = tail.splitlines()[-1] if tail else ""
            errors[node] = f"{proc.exit_reason()}: {last}".rstrip(": ")
    try:
        write_json_atomic(
            out / "parts" / "launcher.json",
            {
                "run_id": run_id,
                "endpoint": endpoint,
                "exit_codes": {n: p.returncode for n, p in procs.items()},
                "router_exit_code": None if router is None else router.returncode,
            },
        )
    except OSError as exc:  # a full disk: reported, the summary still written (small)
        errors["outputs"] = f"cannot write the outputs in {out}: {exc.strerror or exc}"
    return errors, interrupted
