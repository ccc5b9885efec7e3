"""The ``fdir`` command: ``run`` (launcher), the per-process nodes, and ``router``.

Each node is runnable on its own (one host or several)::

    fdir sim    --scenario S --run-id ID --out DIR [--listen EP | --connect EP]
    fdir agent  --id I --scenario S --run-id ID --out DIR --connect EP
    fdir comms  --scenario S --run-id ID --out DIR --connect EP
    fdir ground --scenario S --run-id ID --out DIR --connect EP
    fdir router --listen tcp/127.0.0.1:7447
    fdir certs  DIR          # then --secure DIR on run, router and nodes (docs/security.md)

``fdir run SCENARIO --out DIR`` validates the scenario, starts them all as child processes and
merges their outputs (``--viewer`` / ``--serve-web`` also stream it live). ``fdir view DIR`` opens
a run's recording; ``fdir report DIR`` writes the paper's figures to ``DIR/report/``; ``fdir merge
DIR`` collects the ``parts/`` of nodes started by hand into the outputs ``fdir run`` writes (the
sim started by hand does it for the parts on its host, and shows progress and the headline);
``fdir check SCENARIO`` previews a run without running it; ``fdir rerun DIR KEY`` re-runs
one campaign row as a full run. Exit codes:
0 success, 1 run failed (a node crashed), 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TypeAlias

from swarm_fdir.wire.exitcodes import ExitCode

BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread(environ: dict[str, str] | os._Environ) -> None:
    """Default every process of a run to one BLAS thread (set before numpy loads; inherited).

    The processes are the parallelism. OpenBLAS threads a dot product over 10,000 elements and
    its idle workers spin, so with several processes per core each large ``np.dot`` waited for
    a descheduled worker: 7 ms per ``InformationMap.cost`` at 16,000 POIs, a run 2.7x slower
    (bench/bench_scaling.py). A threaded reduction also rounds differently with the machine's
    core count, which would break same-seed-same-result across machines. A value the user set
    is kept.
    """
    for var in BLAS_THREAD_VARS:
        environ.setdefault(var, "1")


def _version() -> str:
    try:
        return version("swarm-fdir")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "0+unknown"


def _bus_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to (repeatable)",
    )
    p.add_argument(
        "--client", action="store_true", help="join as a Zenoh client (through a router)"
    )
    _secure_arg(p)


def _secure_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--secure",
        default=None,
        type=Path,
        metavar="CERT_DIR",
        help="mutual TLS with this process's certificate from CERT_DIR (made by fdir certs) "
        "and the router's access control; implies --client (docs/security.md)",
    )


def _node_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, type=Path, help="scenario TOML file")
    p.add_argument("--run-id", required=True, help="run id (namespaces every key)")
    p.add_argument("--out", required=True, type=Path, help="run output directory")
    _seed_arg(p)
    _set_arg(p)
    p.add_argument("--recording-id", default=None, help="Rerun recording id (default: the run id)")
    _no_viz_arg(p)
    p.add_argument(
        "--viewer",
        default=None,
        metavar="URL",
        help="also stream the recording live to a Rerun viewer at this gRPC URL",
    )
    _bus_args(p)


def _port_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--web-port", type=int, default=9090, help="web viewer port (--serve-web)")
    p.add_argument("--grpc-port", type=int, default=9877, help="gRPC proxy port (--serve-web)")


def _scenario_override(text: str) -> tuple[str, object]:
    """``--set KEY=VALUE`` (``options.scenario_override``, imported when used)."""
    from swarm_fdir.app.options import scenario_override

    return scenario_override(text)


def _set_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        default=[],
        type=_scenario_override,
        metavar="KEY=VALUE",
        help="override one scenario key, in file units (docs/scenario.md), e.g. --set "
        "sensor.actuation_latency_s=1.0; repeatable; checked before anything starts (nodes "
        "started by hand: give every node the same, the sim checks that they agree)",
    )


Subcommands: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"
"""What ``ArgumentParser.add_subparsers`` returns: each ``_add_*`` helper adds one command to it."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``fdir``: one ``_add_*`` helper per subcommand, in help order."""
    parser = argparse.ArgumentParser(
        prog="fdir",
        description="swarm-fdir: task-aware FDIR co-simulation for multi-spacecraft inspection",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_run(sub)
    _add_process_nodes(sub)
    _add_agent(sub)
    _add_view(sub)
    _add_report(sub)
    _add_merge(sub)
    _add_check(sub)
    _add_campaign(sub)
    _add_rerun(sub)
    _add_router(sub)
    _add_certs(sub)
    _add_plan(sub)
    return parser


def _add_run(sub: Subcommands) -> None:
    """``fdir run SCENARIO --out DIR``: the launcher."""
    run = sub.add_parser("run", help="run a scenario end to end (every process)")
    run.add_argument("scenario", type=Path, help="scenario TOML file")
    run.add_argument(
        "--out",
        required=True,
        type=Path,
        help="output directory: new or empty, or a previous run with --force",
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="overwrite a previous run in --out (its parts/, report/ and outputs; nothing else)",
    )
    _seed_arg(run)
    _set_arg(run)
    _agents_per_process_arg(
        run,
        "host K agents (consecutive ids) in each agent process instead of one: same "
        "results, fewer processes to wake per tick (default 1)",
    )
    run.add_argument("--quiet", action="store_true", help="one progress line per 10%% only")
    run.add_argument(
        "--in-process",
        action="store_true",
        help="run every core in this process, without Zenoh (same results)",
    )
    _no_viz_arg(run)
    _realtime_factor_arg(run, "pace the sim at X times real time (default: as fast as possible)")
    _barrier_timeout_arg(run, "seconds the sim waits for a node before dropping it (default 30)")
    run.add_argument(
        "--viewer",
        nargs="?",
        const="rerun+http://127.0.0.1:9876/proxy",
        default=None,
        metavar="URL",
        help="also stream live to a running Rerun viewer (default URL: the local viewer's, "
        "rerun+http://127.0.0.1:9876/proxy); the recording file is written as well",
    )
    run.add_argument(
        "--serve-web",
        action="store_true",
        help="serve the web viewer on 127.0.0.1 and stream to it live; keeps serving after the "
        "run until Ctrl-C",
    )
    _port_args(run)
    run.add_argument("--run-id", default=None, help="run id (default: generated)")
    run.add_argument(
        "--router",
        default=None,
        metavar="ENDPOINT",
        help="join every process to this Zenoh router (e.g. tcp/127.0.0.1:7447) instead of "
        "having the sim listen on a free loopback port",
    )
    _secure_arg(run)  # starts a TLS router with access control unless --router is given


def _add_process_nodes(sub: Subcommands) -> None:
    """``fdir sim``, ``fdir comms``, ``fdir ground``: one node each, started by hand."""
    for name, helptext in (
        ("sim", "the simulator (clock master)"),
        ("comms", "the comm-model proxy"),
        ("ground", "the ground FDIR agent"),
    ):
        p = sub.add_parser(name, help=f"run {helptext} as a process")
        _node_args(p)
        if name == "sim":
            _sim_args(p)


def _sim_args(p: argparse.ArgumentParser) -> None:
    """What only the sim takes: the agent hosts it serves, its barrier, pacing and progress."""
    _agent_host_arg(
        p,
        "agents hosted by one process (its fdir agent --id, e.g. 0-4; repeatable): "
        "the sim sends that process their sensor frames in one message per tick",
    )
    _barrier_timeout_arg(p)
    _realtime_factor_arg(p)
    p.add_argument(
        "--progress-every",
        type=int,
        default=0,
        help="print 'PROGRESS k n' every this many ticks (launcher protocol)",
    )


def _add_agent(sub: Subcommands) -> None:
    """``fdir agent --id IDS``: one observer, or several hosted by one process."""
    agent = sub.add_parser(
        "agent", help="run one observer spacecraft (or several: --id 0-4) as a process"
    )
    agent.add_argument(
        "--id",
        required=True,
        type=_agent_ids,
        metavar="IDS",
        help="agent id (0..count-1), or several hosted by this one process: 0,2,5 or 0-4",
    )
    _node_args(agent)


def _add_view(sub: Subcommands) -> None:
    """``fdir view DIR``: open a run's recording."""
    view = sub.add_parser("view", help="open a run's recording in the Rerun viewer")
    view.add_argument("run_dir", type=Path, help="run directory (or an .rrd file)")
    view.add_argument(
        "--serve-web", action="store_true", help="serve the web viewer on 127.0.0.1 instead"
    )
    _port_args(view)


def _add_report(sub: Subcommands) -> None:
    """``fdir report DIR``: the paper's figures of a run."""
    report = sub.add_parser("report", help="write the paper's figures for a run to DIR/report/")
    report.add_argument("run_dir", type=Path, help="run directory (made by fdir run)")
    report.add_argument("--agent", type=int, default=None, help="agent for the per-agent figures")
    report.add_argument(
        "--time", type=float, default=None, metavar="T_S", help="sim time of the visible-set figure"
    )


def _add_merge(sub: Subcommands) -> None:
    """``fdir merge DIR``: a run started by hand gets the outputs of ``fdir run``."""
    merge = sub.add_parser(
        "merge",
        help="collect the parts/ of nodes started by hand into summary.json, events.jsonl and "
        "recording.rrd (as fdir run does)",
    )
    merge.add_argument(
        "run_dir", type=Path, help="the nodes' --out (every host's parts/ copied into DIR/parts)"
    )
    merge.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help="the nodes' scenario (default: DIR/parts/scenario.json, written by the sim)",
    )
    _seed_arg(merge)
    _set_arg(merge)
    merge.add_argument("--run-id", default=None, help="run id (default: the sim's)")
    _no_viz_arg(merge)


def _add_check(sub: Subcommands) -> None:
    """``fdir check SCENARIO``: the pre-flight, without running."""
    check = sub.add_parser(
        "check",
        help="preview a scenario without running it: ranges, link-up fractions, separations, "
        "unseeable POIs, the run's size, warnings",
    )
    check.add_argument("scenario", type=Path, help="scenario TOML file")
    _seed_arg(check)
    _set_arg(check)


def _add_campaign(sub: Subcommands) -> None:
    """``fdir campaign FILE --out DIR``: a Monte Carlo campaign and its report."""
    campaign = sub.add_parser(
        "campaign", help="run a Monte Carlo campaign (grid x seeds) and write its report"
    )
    campaign.add_argument("campaign", type=Path, help="campaign TOML file (docs/campaigns.md)")
    campaign.add_argument("--out", required=True, type=Path, help="campaign output directory")
    campaign.add_argument("--workers", type=int, default=1, help="runs at a time (default 1)")
    campaign.add_argument(
        "--mode",
        choices=("in-process", "processes"),
        default="in-process",
        help="in-process (default, fast) or processes (each run a real fdir run on one router)",
    )
    campaign.add_argument(
        "--cluster", default=None, metavar="ADDRESS", help="Dask scheduler, e.g. tcp://HOST:8786"
    )
    campaign.add_argument("--seeds", type=int, default=None, help="override runs per grid point")
    _agents_per_process_arg(
        campaign, "--mode processes: host K agents in each agent process of a run (default 1)"
    )
    campaign.add_argument("--no-report", action="store_true", help="skip DIR/report/")
    campaign.add_argument(
        "--no-shared-prefix",
        action="store_true",
        help="run every run from tick 0, even runs that share their fault-free prefix "
        '(seeding = "common"; by default that prefix runs once: the same results)',
    )
    campaign.add_argument(
        "--keep-recordings",
        choices=("all", "failures"),
        default=None,
        help="keep each run's recording in DIR/runs/KEY/run/ (fdir report / fdir view open it): "
        "all runs, or only failures (failed, missed, mistyped or a false alarm: re-run with the "
        "recording after the campaign, the same results)",
    )


def _add_rerun(sub: Subcommands) -> None:
    """``fdir rerun DIR KEY``: one campaign row again, as a full run."""
    rerun = sub.add_parser(
        "rerun",
        help="re-run one campaign row by its key (the run_key column) as a full fdir run "
        "(recording included)",
    )
    rerun.add_argument("campaign_dir", type=Path, help="the campaign's --out directory")
    rerun.add_argument("key", help="the row's run_key, e.g. 0003-6c8dcf69d7")
    rerun.add_argument(
        "--out", type=Path, default=None, help="output directory (default: DIR/runs/KEY/replay)"
    )
    rerun.add_argument("--in-process", action="store_true", help="without Zenoh (same results)")
    rerun.add_argument("--force", action="store_true", help="overwrite a previous re-run")
    _no_viz_arg(rerun)


def _add_certs(sub: Subcommands) -> None:
    """``fdir certs DIR``: a development CA and one certificate per process."""
    certs = sub.add_parser(
        "certs", help="make a development CA and one certificate per process (docs/security.md)"
    )
    certs.add_argument("dir", type=Path, help="directory to write ca.pem, NODE.pem, NODE.key")
    certs.add_argument("--agents", type=int, default=5, help="number of agent identities")
    certs.add_argument(
        "--host",
        action="append",
        default=[],
        help="an extra name or IP address the router is reached at (repeatable)",
    )
    _agent_host_arg(
        certs,
        "also an identity for a process hosting these agents (its fdir agent --id, e.g. "
        "0-4; fdir run --agents-per-process K hosts 0..K-1, K..2K-1, ...; repeatable)",
    )


def _add_router(sub: Subcommands) -> None:
    """``fdir router``: a Zenoh router for multi-host runs."""
    router = sub.add_parser("router", help="run a Zenoh router (multi-host deployments)")
    router.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    router.add_argument(
        "--stats",
        type=Path,
        default=None,
        metavar="FILE",
        help="with --secure: write the counts of refused connections and denials here on exit",
    )
    router.add_argument(
        "--run-id",
        default=None,
        metavar="ID",
        help="end with run ID: exit once every node of it has left (default: run until Ctrl-C)",
    )
    _secure_arg(router)


def _add_plan(sub: Subcommands) -> None:
    """``fdir plan SCENARIO``: its options live with it (``app/plan.py``, docs/planning.md)."""
    from swarm_fdir.app.plan import add_parser

    add_parser(sub)


def _seed_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=None, help="override the scenario seed")


def _no_viz_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-viz", action="store_true", help="write no Rerun recording")


def _agents_per_process_arg(p: argparse.ArgumentParser, helptext: str) -> None:
    p.add_argument("--agents-per-process", type=int, default=1, metavar="K", help=helptext)


def _agent_host_arg(p: argparse.ArgumentParser, helptext: str) -> None:
    p.add_argument(
        "--agent-host", action="append", default=[], type=_agent_ids, metavar="IDS", help=helptext
    )


def _barrier_timeout_arg(p: argparse.ArgumentParser, helptext: str | None = None) -> None:
    p.add_argument("--barrier-timeout", type=float, default=30.0, help=helptext)


def _realtime_factor_arg(p: argparse.ArgumentParser, helptext: str | None = None) -> None:
    p.add_argument("--realtime-factor", type=float, default=None, help=helptext)


def _agent_ids(text: str) -> tuple[int, ...]:
    """argparse type of ``fdir agent --id`` (``wire.keys.parse_ids``)."""
    from swarm_fdir.wire.keys import parse_ids

    try:
        return parse_ids(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _cmd_router(args) -> int:
    """``fdir router``: prints ``READY`` once listening; runs until SIGINT/SIGTERM or, with
    ``--run-id``, until every node of that run has left."""
    from swarm_fdir.wire import keys
    from swarm_fdir.wire.bus import BusError, run_router

    until_left = None
    if args.run_id is not None:
        try:
            until_left = (keys.alive_all(args.run_id), keys.alive(args.run_id, keys.SIM))
        except ValueError as exc:
            print(f"fdir: --run-id: {exc}", file=sys.stderr)
            return ExitCode.BAD_INPUT

    extra: tuple[tuple[str, str], ...] = ()
    if args.secure is not None:
        from swarm_fdir.wire.security import SecurityError, router_extra

        try:
            extra = router_extra(args.secure)
        except SecurityError as exc:
            print(f"fdir: {exc}", file=sys.stderr)
            return ExitCode.BAD_INPUT
    counter = None
    if args.secure is not None:  # log and count refused connections and denials (docs/security.md)
        from swarm_fdir.wire.bus import watch_zenoh_log
        from swarm_fdir.wire.refusals import RefusalCounter

        counter = RefusalCounter()
        watch_zenoh_log(counter, lambda line: print(line, file=sys.stderr, flush=True))
    try:
        ended = run_router(
            tuple(args.listen) or ("tcp/127.0.0.1:7447",),
            extra=extra,
            on_ready=lambda: print("READY", flush=True),
            until_left=until_left,
        )
        if ended:
            print(f"[router] run {args.run_id} ended (every node left): stopped", file=sys.stderr)
    except BusError as exc:
        print(f"fdir: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    finally:
        if counter is not None:
            refused = counter.summary()
            print(f"[router] refusals: {json.dumps(refused, sort_keys=True)}", file=sys.stderr)
            if args.stats is not None:
                from swarm_fdir.jsonfile import write_json_atomic

                with contextlib.suppress(OSError):
                    write_json_atomic(args.stats, refused)
    return 0


def _cmd_certs(args) -> int:
    """``fdir certs DIR``: a development CA and one certificate per process."""
    from swarm_fdir.wire.security import make_certs

    if not 1 <= args.agents <= 1000:
        print(f"fdir: --agents {args.agents}: must be in 1..1000", file=sys.stderr)
        return ExitCode.BAD_INPUT
    try:
        written = make_certs(
            args.dir, args.agents, hosts=tuple(args.host), agent_hosts=tuple(args.agent_host)
        )
    except ImportError as exc:  # cryptography is the 'secure' extra
        return missing_extra(exc, "fdir certs", "secure")
    except (OSError, ValueError) as exc:
        print(f"fdir: certs {args.dir}: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    print(f"fdir: {len(written)} files written to {args.dir} (keep ca.key off the hosts)")
    return 0


NODE_MAINS = {
    "sim": "swarm_fdir.sim.node",
    "agent": "swarm_fdir.agents.node",
    "comms": "swarm_fdir.comms.node",
    "ground": "swarm_fdir.ground.node",
}
"""Each node command's module (its ``main(opts: NodeOptions) -> int``)."""


def _node_main(args: argparse.Namespace) -> int:
    """Run one node process: its package's ``node.main`` with typed options."""
    import importlib

    from swarm_fdir.app.options import node_from_args

    module = importlib.import_module(NODE_MAINS[args.command])
    if args.command == "sim" and not args.progress_every:  # started by hand, not by fdir run
        from swarm_fdir.app.merge import sim_by_hand

        return sim_by_hand(node_from_args(args), module.main)
    return int(module.main(node_from_args(args)))


def _cmd_merge(args: argparse.Namespace) -> int:
    """``fdir merge DIR``: 0 merged (the run complete), 1 merged but incomplete, 2 bad input."""
    from swarm_fdir.app.merge import merge_run, report_merged, run_scenario
    from swarm_fdir.wire.shell import BadInput

    try:
        scenario = run_scenario(
            args.run_dir, args.scenario, seed=args.seed, overrides=dict(args.set)
        )
        summary = merge_run(args.run_dir, scenario, run_id=args.run_id, no_viz=args.no_viz)
    except BadInput as exc:
        print(f"fdir: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    report_merged(summary, args.run_dir)
    return ExitCode.OK if summary.get("complete") else ExitCode.FAILED


def _cmd_check(args: argparse.Namespace) -> int:
    """``fdir check SCENARIO``: 0 printed (warnings included), 2 bad scenario."""
    from swarm_fdir.inspection.target import TargetError
    from swarm_fdir.scenario import ScenarioError, load_scenario
    from swarm_fdir.studies.preflight import format_preflight, preflight

    try:
        scenario = load_scenario(args.scenario, seed=args.seed, overrides=dict(args.set) or None)
        plan = preflight(scenario)
    except (ScenarioError, TargetError, OSError) as exc:
        print(f"fdir: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    print("\n".join(format_preflight(plan)))
    return 0


def _cmd_rerun(args: argparse.Namespace) -> int:
    """``fdir rerun DIR KEY``: the run's exit code; 2 no such row or bad output directory."""
    from swarm_fdir.app.rerun import rerun
    from swarm_fdir.wire.shell import BadInput

    try:
        return rerun(
            args.campaign_dir,
            args.key,
            out=args.out,
            in_process=args.in_process,
            force=args.force,
            no_viz=args.no_viz,
        )
    except BadInput as exc:
        print(f"fdir: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT


def _cmd_campaign(args: argparse.Namespace) -> int:
    """``fdir campaign``: 0 all runs ok, 1 some failed, 2 bad campaign (nothing ran)."""
    from swarm_fdir.app.campaign import main_campaign
    from swarm_fdir.app.options import campaign_from_args
    from swarm_fdir.studies.campaign import CampaignError

    try:
        return main_campaign(campaign_from_args(args))
    except ImportError as exc:
        if exc.name != "distributed":
            raise
        return missing_extra(exc, "fdir campaign --cluster", "cluster")
    except CampaignError as exc:
        print(f"fdir: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT


def missing_extra(exc: ImportError, command: str, extra: str) -> int:
    """One line naming the extra to install for an optional command; exit 2."""
    print(
        f"fdir: {command} needs the optional dependency {exc.name!r}: "
        f"pip install 'swarm-fdir[{extra}]'",
        file=sys.stderr,
    )
    return ExitCode.BAD_INPUT


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``fdir`` console script."""
    one_blas_thread(os.environ)
    args = build_parser().parse_args(argv)
    if args.command == "run":
        from swarm_fdir.app.launcher import launch
        from swarm_fdir.app.options import run_from_args

        return launch(run_from_args(args))
    if args.command == "view":
        from swarm_fdir.app.viewer import ViewerError, view

        try:
            return view(
                args.run_dir,
                serve_web=args.serve_web,
                grpc_port=args.grpc_port,
                web_port=args.web_port,
            )
        except ViewerError as exc:
            print(f"fdir: {exc}", file=sys.stderr)
            return ExitCode.BAD_INPUT
    if args.command == "report":
        from swarm_fdir.studies.run_report import ReportError, write_report

        try:
            index = write_report(args.run_dir, agent=args.agent, t_s=args.time)
        except ReportError as exc:
            print(f"fdir: {exc}", file=sys.stderr)
            return ExitCode.BAD_INPUT
        print(f"fdir: report written to {index}", file=sys.stderr)
        return 0
    if args.command == "merge":
        return _cmd_merge(args)
    if args.command == "check":
        return _cmd_check(args)
    if args.command == "campaign":
        return _cmd_campaign(args)
    if args.command == "rerun":
        return _cmd_rerun(args)
    if args.command == "router":
        return _cmd_router(args)
    if args.command == "certs":
        return _cmd_certs(args)
    if args.command == "plan":
        from swarm_fdir.app.plan import run_plan

        return run_plan(args)
    profile_dir = os.environ.get("FDIR_PROFILE_DIR")
    if profile_dir:  # per-process profiles for benchmarks: FDIR_PROFILE_DIR=DIR fdir run ...
        import cProfile

        node = (  # agent-3, or agent-0+1+2 for a host
            "agent-" + "+".join(str(i) for i in args.id)
            if args.command == "agent"
            else args.command
        )
        Path(profile_dir).mkdir(parents=True, exist_ok=True)
        profiler = cProfile.Profile()
        try:
            return profiler.runcall(_node_main, args)
        finally:
            profiler.dump_stats(str(Path(profile_dir) / f"{node}.prof"))
    return _node_main(args)


if __name__ == "__main__":
    sys.exit(main())
