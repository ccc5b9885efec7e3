"""``fdir run``: validate, start every process, show progress, merge outputs.

The sim listens on a free loopback port; every other process connects to it (peers then find each
other by gossip). Children are started with ``python -m sim.cli <node> ...`` so the launcher works
from a source tree as well as from an installed package. Outputs: ``DIR/events.jsonl``,
``DIR/summary.json``, ``DIR/recording.rrd`` (the per-process recordings merged).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

from comms import keys
from comms.runtime import write_json_atomic
from sim.outputs import build_summary, merge_events

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
CHILD_GRACE_S = 15.0
CHILD_STOP_S = 8.0  # after Ctrl-C: SIGTERM, then SIGKILL whoever is still running


def _check_out_dir(out: Path) -> None:
    """Fail before any process starts if ``out`` cannot be written."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out, prefix=".fdir-write-test."):
            pass  # a unique probe: several node processes may check one directory at once
    except OSError as exc:
        print(f"fdir: --out {out}: cannot write there ({exc.strerror or exc})", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT) from None


def _clean(out: Path) -> None:
    for name in ("parts", "events.jsonl", "summary.json", "recording.rrd", ".recording.rrd.tmp"):
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


class Progress:
    """A progress bar on a terminal; one line per 10% otherwise (or with ``--quiet``)."""

    def __init__(self, quiet: bool, dt_s: float) -> None:
        self.bar = sys.stderr.isatty() and not quiet
        self.dt_s = dt_s
        self.t0 = time.monotonic()
        self.last_decile = -1

    def __call__(self, tick: int, total: int) -> None:
        """Show progress at ``tick`` of ``total``."""
        frac = tick / max(total, 1)
        wall = time.monotonic() - self.t0
        rate = tick / wall if wall > 0 else 0.0
        eta = (total - tick) / rate if rate > 0 else float("inf")
        text = (
            f"sim {tick * self.dt_s:8.0f} s  {100 * frac:5.1f}%  {rate:7.0f} ticks/s  "
            f"ETA {eta:5.0f} s"
        )
        if self.bar:
            filled = int(30 * frac)
            sys.stderr.write(f"\r[{'#' * filled}{'.' * (30 - filled)}] {text}")
            if tick >= total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif int(10 * frac) > self.last_decile:
            self.last_decile = int(10 * frac)
            print(text, file=sys.stderr, flush=True)


def _merge_recordings(out: Path) -> str | None:
    """Merge ``parts/*.rrd`` into ``recording.rrd`` with the ``rerun`` CLI. Returns an error or None."""
    parts = sorted((out / "parts").glob("*.rrd"))
    if not parts:
        return None
    rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    tmp = out / ".recording.rrd.tmp"  # then renamed: a crash never leaves half a recording
    proc = subprocess.run(
        [rerun, "rrd", "merge", *map(str, parts), "-o", str(tmp)],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        return f"rerun rrd merge failed: {proc.stderr.strip()[-500:]}"
    tmp.replace(out / "recording.rrd")
    return None


def _child_cmd(
    node: str, scenario_path: Path, run_id: str, out: Path, args, endpoint: str
) -> list[str]:
    cmd = [sys.executable, "-m", "sim.cli"]
    if node.startswith("agent-"):
        cmd += ["agent", "--id", node.split("-", 1)[1]]
    else:
        cmd += [node]
    cmd += ["--scenario", str(scenario_path), "--run-id", run_id, "--out", str(out)]
    if args.seed is not None:
        cmd += ["--seed", str(args.seed)]
    if args.no_viz:
        cmd += ["--no-viz"]
    elif getattr(args, "live_url", None):
        cmd += ["--viewer", args.live_url]
    secure = getattr(args, "secure", None)
    if secure is not None:
        cmd += ["--secure", str(secure)]
    if node == keys.SIM:
        joins = getattr(args, "router", None) or secure is not None
        cmd += ["--connect", endpoint] if joins else ["--listen", endpoint]
        cmd += [
            "--progress-every",
            "50",
            "--barrier-timeout",
            str(args.barrier_timeout),
        ]
        if args.realtime_factor:
            cmd += ["--realtime-factor", str(args.realtime_factor)]
    else:
        cmd += ["--connect", endpoint]
    return cmd


def launch(args) -> int:
    """Run ``fdir run``."""
    from inspection.scenario import ScenarioError, load_scenario
    from inspection.target import TargetError, load_mesh

    try:
        scenario = load_scenario(args.scenario, seed=args.seed)
        load_mesh(scenario.target.mesh)
    except (ScenarioError, TargetError, OSError) as exc:
        print(f"fdir: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    _check_live_viewer(args)
    if getattr(args, "secure", None) is not None:
        from comms.security import SecurityError, check_cert_dir

        try:
            check_cert_dir(args.secure, scenario.agents.count)
        except SecurityError as exc:
            print(f"fdir: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
    out = Path(args.out)
    _check_out_dir(out)
    _clean(out)
    run_id = keys.check_run_id(args.run_id or f"run-{uuid.uuid4().hex[:12]}")
    web = _start_live_viewer(args)
    try:
        return _run(args, scenario, out, run_id, web)
    finally:
        if web is not None:
            web.stop()  # whatever happened (Ctrl-C included), no server is left behind


def _run(args, scenario, out: Path, run_id: str, web) -> int:
    """Run the scenario (in-process or as processes), merge the outputs, serve if asked."""
    progress = Progress(args.quiet, scenario.time.dt_s)
    wall0 = time.monotonic()
    errors: dict[str, str] = {}
    interrupted = False
    if args.in_process:
        from sim.harness import run_in_process

        viz_factory = None if args.no_viz else _in_process_viz(out, run_id, scenario, args.live_url)
        result = run_in_process(scenario, out, viz_factory=viz_factory, progress=progress)
        if result.aborted:
            errors["sim"] = result.aborted
        mode = "in_process"
    else:
        errors, interrupted = _run_processes(scenario, args, out, run_id, progress)
        mode = "processes"
    merge_events(out, scenario.agents.count)
    if not args.no_viz:
        err = _merge_recordings(out)
        if err:
            errors["recording"] = err
    summary = build_summary(
        out,
        scenario,
        run_id,
        wall_time_s=time.monotonic() - wall0,
        mode=mode,
        process_errors=errors,
        interrupted=interrupted,
    )
    print(_headline(summary), file=sys.stderr)
    if web is not None and not interrupted:
        from sim.viewer import serve_until_interrupted

        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C here is the normal way out
            print(
                f"fdir: still serving at {web.web_url} (Ctrl-C stops)", file=sys.stderr, flush=True
            )
            serve_until_interrupted(web)
    if interrupted:
        return 130
    return EXIT_OK if summary["complete"] and "sim" not in errors else EXIT_FAILED


def _check_live_viewer(args) -> None:
    """Set ``args.live_url`` from ``--viewer`` and check a viewer listens there (exit 2 if not)."""
    from sim.viewer import ViewerError, check_viewer

    args.live_url = None if args.no_viz else getattr(args, "viewer", None)
    if args.live_url:
        try:
            check_viewer(args.live_url)
        except ViewerError as exc:
            print(f"fdir: {exc}", file=sys.stderr)
            raise SystemExit(EXIT_BAD_INPUT) from None


def _start_live_viewer(args):
    """With ``--serve-web``: start the web server and stream to it (``args.live_url``)."""
    from sim.viewer import ViewerError, start_web_server

    if args.no_viz or not getattr(args, "serve_web", False):
        return None

    try:
        web = start_web_server(args.grpc_port, args.web_port)
    except ViewerError as exc:
        print(f"fdir: --serve-web: {exc}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT) from None
    args.live_url = web.grpc_url
    print(f"fdir: web viewer at {web.web_url}", file=sys.stderr, flush=True)
    return web


def _headline(summary: dict) -> str:
    c = summary["comms"]
    alarms = sum(len(a["alarms"]) for a in summary["agents"])
    return (
        f"fdir: {summary['ticks']} ticks, {summary['sim_time_s']:.0f} s sim in "
        f"{summary['wall_time_s']:.1f} s wall; H {summary['global']['H_final']:.4g}; "
        f"messages {c['sent']} sent / {c['delivered']} delivered; {alarms} alarms; "
        f"{'complete' if summary['complete'] else 'INCOMPLETE'}"
    )


def _in_process_viz(out: Path, run_id: str, scenario, live_url: str | None):
    from inspection.world import build_world
    from sim.viz import make_recorder

    def factory(node: str):
        world = build_world(scenario) if node == keys.SIM else None
        path = out / "parts" / f"{node}.rrd"
        return make_recorder(node, path, run_id, scenario, world=world, live_url=live_url)

    return factory


def _start_secure_router(endpoint: str, cert_dir, log: Path, env: dict) -> subprocess.Popen:
    """Start ``fdir router --secure`` (mutual TLS, access control) and wait until it listens."""
    cmd = [sys.executable, "-m", "sim.cli", "router", "--listen", endpoint]
    cmd += ["--secure", str(cert_dir)]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=open(log, "w"),  # noqa: SIM115
        env=env,
        text=True,
        start_new_session=True,
    )
    assert proc.stdout is not None
    if proc.stdout.readline().strip() != "READY":
        proc.wait()
        raise RuntimeError(f"the secure router did not start: {log.read_text()[-400:]}")
    return proc


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def _signal_all(procs: dict[str, subprocess.Popen], sig: int) -> None:
    """Send ``sig`` to the process group of every child still running."""
    for proc in procs.values():
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, sig)


def _run_processes(scenario, args, out: Path, run_id: str, progress) -> tuple[dict[str, str], bool]:
    """Start and supervise every process. Returns (errors per node, interrupted)."""
    from comms.bus import free_tcp_port

    secure = getattr(args, "secure", None)
    scheme = "tls" if secure is not None else "tcp"
    endpoint = args.router or f"{scheme}/127.0.0.1:{free_tcp_port()}"
    nodes = [
        keys.SIM,
        keys.COMMS,
        keys.GROUND,
        *[keys.agent_node(i) for i in range(scenario.agents.count)],
    ]
    logs = out / "parts" / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs: dict[str, subprocess.Popen] = {}
    interrupted = False
    main = threading.current_thread() is threading.main_thread()
    previous_term = signal.signal(signal.SIGTERM, _raise_interrupt) if main else None
    router = None
    try:
        if secure is not None and not args.router:
            router = _start_secure_router(endpoint, secure, logs / "router.log", env)
        for node in nodes:
            cmd = _child_cmd(node, Path(args.scenario).resolve(), run_id, out, args, endpoint)
            stderr = open(logs / f"{node}.log", "w")  # noqa: SIM115
            stdout = subprocess.PIPE if node == keys.SIM else stderr
            procs[node] = subprocess.Popen(
                cmd, stdout=stdout, stderr=stderr, env=env, text=True, start_new_session=True
            )
        sim = procs[keys.SIM]
        assert sim.stdout is not None
        for line in sim.stdout:
            if line.startswith("PROGRESS"):
                _, tick, total = line.split()
                progress(int(tick), int(total))
        sim.wait()
        deadline = time.monotonic() + CHILD_GRACE_S
        for proc in procs.values():
            remaining = max(0.1, deadline - time.monotonic())
            try:
                proc.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: every child stops cleanly (flushes, exits 130)
        interrupted = True
        if main:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a 2nd Ctrl-C must not orphan children
        _signal_all(procs, signal.SIGTERM)
        deadline = time.monotonic() + CHILD_STOP_S
        for proc in procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_all({"": proc}, signal.SIGKILL)
                proc.wait()
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous_term)
        if router is not None:
            _signal_all({"": router}, signal.SIGTERM)
            router.wait()
    errors = {}
    for node, proc in procs.items():
        code = proc.returncode
        if code not in (0, None):
            tail = (
                (logs / f"{node}.log").read_text()[-400:] if (logs / f"{node}.log").exists() else ""
            )
            errors[node] = (
                f"exit code {code}: {tail.strip().splitlines()[-1] if tail.strip() else ''}"
            )
    write_json_atomic(
        out / "parts" / "launcher.json",
        {
            "run_id": run_id,
            "endpoint": endpoint,
            "exit_codes": {n: p.returncode for n, p in procs.items()},
        },
    )
    return errors, interrupted
