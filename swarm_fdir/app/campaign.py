"""The campaign runner: ``fdir campaign CAMPAIGN --out DIR`` (docs/campaigns.md is the guide).

The definition (file, grid, seeds) is :mod:`swarm_fdir.studies.campaign`, the scoring
:mod:`swarm_fdir.studies.scoring`; this module runs the runs (a worker pool in-process, real
process trees on one shared router, or a Dask cluster), resumes, and writes the tables.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import json
import math
import multiprocessing
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from swarm_fdir.app.options import CampaignOptions
from swarm_fdir.app.process import ManagedProcess, die_with_parent, raise_interrupt
from swarm_fdir.app.progress import Progress
from swarm_fdir.jsonfile import write_json_atomic
from swarm_fdir.scenario import (
    scenario_from_dict,
)
from swarm_fdir.studies.campaign import (
    Campaign,
    CampaignError,
    RunSpec,
    _plain,
    load_campaign,
    load_done,
    result_path,
)
from swarm_fdir.studies.scoring import by_drop, outcome
from swarm_fdir.wire.exitcodes import ExitCode

# ----------------------------------------------------------------------------------- one run


def _agent_alarms(summary: Mapping[str, Any]) -> dict[str, list[dict]]:
    return {
        str(a["id"]): [
            {
                "t_s": al["t_s"],
                "type": al["type"],
                "evidence_t_s": al.get("evidence_t_s"),
                # when it cleared (an intermittent fault that stopped, a recovered agent)
                **({"cleared_t_s": al["cleared_t_s"]} if "cleared_t_s" in al else {}),
            }
            for al in a["alarms"]
        ]
        for a in summary["agents"]
    }


def collect(out: Path, summary: Mapping[str, Any], scenario) -> dict[str, Any]:
    """What a campaign keeps of a finished run: truth, alarms, the ground's windows, comms."""
    ground_part = out / "parts" / "ground.summary.json"
    ground = json.loads(ground_part.read_text()) if ground_part.exists() else {}
    return {
        "complete": bool(summary["complete"]),
        "ticks": summary["ticks"],
        "sim_time_s": summary["sim_time_s"],
        "orbits": summary["sim_time_s"] / scenario.orbit.period_s,
        "report_interval_s": scenario.fdir.report_interval_s,
        "persistence": scenario.fdir.persistence,
        "drop_probability": scenario.comms.drop_probability,
        "faults": [
            {
                "agent": f.agent,
                "type": f.type,
                "start_s": f.start_s,
                "magnitude": f.magnitude,
                **({"ramp_s": f.ramp_s} if f.ramp_s > 0.0 else {}),  # an incipient fault
            }
            for f in scenario.faults
        ],
        "comms": dict(summary["comms"]),
        "alarms": _agent_alarms(summary),
        "trace": ground.get("detector", {}).get("trace", {}),
        "process_errors": dict(summary.get("process_errors") or {}),
        "aborted": summary.get("aborted"),
        # paired recovery studies (studies.campaign_report.recovery_lines): the seed, the
        # switch, the truth's and the ground's final H, and the mission block when there is one
        "seed": scenario.seed,
        "fault_modes": [f.mode for f in scenario.faults],
        "recovery_enabled": scenario.recovery.enabled,
        "H_final": (summary.get("global") or {}).get("H_final"),
        "H_ground_final": (summary.get("global") or {}).get("H_ground_final"),
        "mission": summary.get("mission"),
        "recovery_actions": len((summary.get("recovery") or {}).get("actions", [])),
    }


def _clear(out: Path) -> None:
    import shutil

    for name in ("parts", "events.jsonl", "summary.json", "recording.rrd"):
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def _in_process(job: Mapping[str, Any], out: Path) -> dict:
    from swarm_fdir.app.harness import recorder_factory, run_in_process

    scenario = scenario_from_dict(job["scenario"])
    _clear(out)
    t0 = time.monotonic()
    viz_factory = None
    if job.get("record"):  # --keep-recordings: the run's recording, as fdir run writes it
        from swarm_fdir.wire.shell import NodeOptions

        opts = NodeOptions(scenario=out / "scenario.toml", run_id=job["run_id"], out=out)
        viz_factory = recorder_factory(scenario, opts)
    result = run_in_process(scenario, out, viz_factory=viz_factory)
    summary = _in_process_summary(out, scenario, job, result, t0)
    if job.get("record"):
        _finish_recorded(out)
    return summary


def _finish_recorded(out: Path) -> None:
    """A recorded run's merged recording and windows table (what ``fdir report`` reads)."""
    from swarm_fdir.app.launcher import merge_recordings
    from swarm_fdir.app.outputs import write_windows_table

    err = merge_recordings(out)
    if err:
        raise RuntimeError(err)
    write_windows_table(out)


def _in_process_summary(out: Path, scenario, job: Mapping[str, Any], result, t0: float) -> dict:
    """The events merged and the summary of an in-process run that has finished in ``out``."""
    from swarm_fdir.app.outputs import build_summary, merge_events

    merge_events(out, scenario.agents.count)
    return build_summary(
        out,
        scenario,
        job["run_id"],
        wall_time_s=time.monotonic() - t0,
        mode="in_process",
        process_errors={"sim": result.aborted} if result.aborted else {},
    )


def _tail(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1][-300:] if lines else ""


def _processes(job: Mapping[str, Any], out: Path) -> dict:
    from swarm_fdir.app.outputs import mark_run_dir

    scenario_path = out / "scenario.toml"
    mark_run_dir(out)  # a run directory of ours: ``fdir run --force`` keeps scenario.toml
    scenario_path.write_text(job["toml"])
    cmd = [sys.executable, "-m", "swarm_fdir", "run", str(scenario_path), "--out", str(out)]
    cmd += ["--router", job["router"], "--run-id", job["run_id"], "--quiet"]
    if not job.get("record"):
        cmd.append("--no-viz")
    cmd.append("--force")
    if job.get("agents_per_process", 1) != 1:
        cmd += ["--agents-per-process", str(job["agents_per_process"])]
    log = out / "fdir-run.log"
    # its own session: a timeout stops the launcher's whole process tree, not just the launcher
    with ManagedProcess("fdir run", cmd, log=log) as proc:
        code = proc.wait(job.get("timeout_s"))
        if code is None:
            proc.stop()
            raise RuntimeError(
                f"fdir run timed out after {job.get('timeout_s')} s: {proc.log_tail()}"
            )
        stderr = proc.log_tail(4000)
    if not (out / "summary.json").exists():
        raise RuntimeError(f"fdir run exited {code}: {_tail(stderr)}")
    summary = json.loads((out / "summary.json").read_text())
    if code != 0:
        summary["process_errors"].setdefault("fdir run", f"exit code {code}: {_tail(stderr)}")
    return summary


class _RunDir:
    """The run's output directory, or a temporary one (cluster workers share no disk)."""

    def __init__(self, path: str | None) -> None:
        self.path = path
        self.tmp: tempfile.TemporaryDirectory | None = None

    def __enter__(self) -> Path:
        if self.path:
            Path(self.path).mkdir(parents=True, exist_ok=True)
            return Path(self.path)
        self.tmp = tempfile.TemporaryDirectory(prefix="fdir-campaign-")
        return Path(self.tmp.name)

    def __exit__(self, *exc: object) -> None:
        if self.tmp is not None:
            self.tmp.cleanup()


def _error(raw: Mapping[str, Any]) -> str | None:
    """A finished run's problems in one line (None: ok), from what :func:`collect` kept."""
    problems = dict(raw["process_errors"])
    if not raw["complete"]:
        problems.setdefault("sim", f"incomplete run (aborted: {raw['aborted']})")
    return "; ".join(f"{k}: {v}" for k, v in sorted(problems.items())) or None


def _result(job: Mapping[str, Any], error: str | None, t0: float, raw: Mapping[str, Any]) -> dict:
    """A run's campaign result: ``key``, ``status``, ``error``, ``wall_s``, ``mode``, ``raw``."""
    return {
        "key": job["key"],
        "status": "ok" if error is None else "failed",
        "error": error,
        "wall_s": time.monotonic() - t0,
        "mode": job["mode"],
        **raw,
    }


def execute_run(job: Mapping[str, Any]) -> dict[str, Any]:
    """Run one campaign run; never raises (a failure comes back as ``status = "failed"``).

    Args:
        job: ``key``, ``scenario`` (``scenario_to_dict``), ``toml``, ``mode`` (one of
            :data:`MODES`), ``run_id``, ``out_dir`` (``None``: a temporary directory), and for
            ``processes`` the ``router`` endpoint and an optional ``timeout_s``.

    Returns:
        ``key``, ``status`` (``ok``/``failed``), ``error``, ``wall_s``, ``mode`` and, when the run
        got far enough, what :func:`collect` keeps.
    """
    t0 = time.monotonic()
    raw: dict[str, Any] = {}
    try:
        with _RunDir(job.get("out_dir")) as out:
            summary = (_processes if job["mode"] == "processes" else _in_process)(job, out)
            raw = collect(out, summary, scenario_from_dict(job["scenario"]))
        error = _error(raw)
    except Exception as exc:  # a failed run is recorded, never raised
        error = f"{type(exc).__name__}: {exc} [{_tail(traceback.format_exc())}]"
    return _result(job, error, t0, raw)


def prefix_groups(specs: Sequence[RunSpec]) -> list[list[RunSpec]]:
    """The runs that are one run until their faults start, in run order: equal resolved
    scenarios but for ``faults`` (``seeding = "common"`` makes the runs of one seed index at
    every fault axis value so; with a seed per run every group is one run)."""
    groups: dict[str, list[RunSpec]] = {}
    for spec in specs:
        rest = {k: v for k, v in spec.scenario.items() if k != "faults"}
        groups.setdefault(json.dumps(rest, sort_keys=True), []).append(spec)
    return list(groups.values())


def execute_group(jobs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Run campaign runs that differ only in their fault plan (:func:`prefix_groups`), sharing
    their fault-free prefix: one in-process run to the tick the first fault starts, then each
    run finished in a forked child (``app.harness.InProcessRun.run_forked``: bit-identical to
    the run from tick 0, tested). A group of one, a fault at tick 0, or a prefix that fails runs
    each job with :func:`execute_run`. Never raises; results in ``jobs`` order, each with
    ``shared_prefix_ticks`` and ``shared_prefix_s`` (the prefix, counted once per group)."""
    scenarios = [scenario_from_dict(j["scenario"]) for j in jobs]
    dt_s = scenarios[0].time.dt_s
    starts = [f.start_s for s in scenarios for f in s.faults]
    fork_tick = int(min(starts, default=math.inf) // dt_s) if starts else scenarios[0].time.n_ticks
    fork_tick = min(fork_tick, scenarios[0].time.n_ticks)
    if len(jobs) < 2 or fork_tick < 1 or any(j.get("out_dir") is None for j in jobs):
        return [execute_run(j) for j in jobs]
    from swarm_fdir.app.harness import InProcessRun

    t0 = time.monotonic()
    try:
        prefix = InProcessRun(scenarios[0])
        prefix.advance(until_tick=fork_tick)
    except Exception:  # the runs on their own then: each records its own failure
        return [execute_run(j) for j in jobs]
    shared = {"shared_prefix_ticks": fork_tick, "shared_prefix_s": time.monotonic() - t0}
    return [
        {**_forked(prefix, job, scenario), **shared}
        for job, scenario in zip(jobs, scenarios, strict=True)
    ]


def _forked(prefix, job: Mapping[str, Any], scenario) -> dict[str, Any]:
    """One run of a group, finished from the shared prefix in a child process; the result
    :func:`execute_run` would give (the child writes what :func:`collect` keeps)."""
    t0 = time.monotonic()
    out = Path(job["out_dir"])
    out.mkdir(parents=True, exist_ok=True)
    _clear(out)
    kept = out / "campaign-result.json"

    def then(_run, result) -> None:
        summary = _in_process_summary(out, scenario, job, result, t0)
        write_json_atomic(kept, collect(out, summary, scenario))

    code = prefix.run_forked(scenario, out, then)
    raw: dict[str, Any] = json.loads(kept.read_text()) if code == 0 and kept.exists() else {}
    kept.unlink(missing_ok=True)
    error = _error(raw) if raw else f"forked run exited {code} (its traceback is on stderr)"
    return _result(job, error, t0, raw)


class Router:
    """A Zenoh router for ``--mode processes``, in a thread of the campaign process (a context
    manager): one free loopback port, ready when it listens, stopped on exit. Its log is the
    campaign's stderr (runs are real ``fdir run`` process trees that join it)."""

    START_TIMEOUT_S = 20.0

    def __init__(self) -> None:
        from swarm_fdir.wire.bus import free_tcp_port

        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: list[BaseException] = []
        self._thread = threading.Thread(target=self._serve, name="fdir-router", daemon=True)

    def _serve(self) -> None:
        from swarm_fdir.wire.bus import run_router

        try:
            run_router((self.endpoint,), self._stop, on_ready=self._ready.set)
        except BaseException as exc:  # reported by __enter__
            self._error.append(exc)
            self._ready.set()

    def __enter__(self) -> Router:
        self._thread.start()
        if not self._ready.wait(self.START_TIMEOUT_S) or self._error:
            self.__exit__()
            why = self._error[0] if self._error else f"not ready in {self.START_TIMEOUT_S:.0f} s"
            raise RuntimeError(f"the campaign's router on {self.endpoint} did not start: {why}")
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10.0)


def _job(
    spec: RunSpec,
    out: Path | None,
    mode: str,
    router: str | None,
    agents_per_process: int = 1,
    record: bool = False,
) -> dict[str, Any]:
    return {
        "record": record,
        "key": spec.key,
        "scenario": spec.scenario,
        "toml": spec.toml,
        "mode": mode,
        "run_id": f"c{spec.digest[:16]}-{os.urandom(4).hex()}",
        "out_dir": None if out is None else str(out / "runs" / spec.key / "run"),
        "router": router,
        "agents_per_process": agents_per_process,
    }


def _run_unit(runner: Callable[[Mapping[str, Any]], dict], jobs: list[dict]) -> list[dict]:
    """A pool job: one run (``runner``), or a group sharing its prefix (:func:`execute_group`)."""
    return execute_group(jobs) if len(jobs) > 1 else [runner(jobs[0])]


def _failed(spec: RunSpec, mode: str, exc: BaseException) -> dict[str, Any]:
    return {
        "key": spec.key,
        "status": "failed",
        "error": f"worker: {type(exc).__name__}: {exc}",
        "wall_s": 0.0,
        "mode": mode,
    }


def _execute(
    todo: Sequence[RunSpec],
    out: Path,
    *,
    mode: str,
    workers: int,
    cluster: str | None,
    router: str | None,
    runner: Callable[[Mapping[str, Any]], dict],
    done: Callable[[RunSpec, dict], None],
    agents_per_process: int = 1,
    share_prefix: bool = True,
    record: bool = False,
) -> None:
    """Run ``todo`` inline, on a local pool or on a Dask cluster; ``done`` gets each result.

    ``share_prefix``: local in-process runs with the default runner go by
    :func:`prefix_groups`, each group as one job (:func:`execute_group`); not with ``record``
    (each run writes its own recording from tick 0)."""
    if cluster is not None:
        from distributed import Client, as_completed

        try:
            client = Client(cluster, timeout=30)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(
                f"--cluster {cluster}: cannot reach the Dask scheduler ({exc}); "
                "start one with `dask scheduler` or check the address"
            ) from None
        with client:
            futures_d: dict[Any, RunSpec] = {
                client.submit(
                    runner,
                    _job(s, None, mode, router, agents_per_process),
                    pure=False,
                    key=f"fdir-{s.key}-{os.urandom(4).hex()}",
                ): s
                for s in todo
            }
            for fut in as_completed(futures_d):
                spec = futures_d[fut]
                try:
                    done(spec, fut.result())
                except Exception as exc:
                    done(spec, _failed(spec, mode, exc))
        return
    grouped = share_prefix and mode != "processes" and runner is execute_run and not record
    units = prefix_groups(todo) if grouped else [[spec] for spec in todo]

    def jobs(unit: list[RunSpec]) -> list[dict[str, Any]]:
        return [_job(s, out, mode, router, agents_per_process, record) for s in unit]

    def unit_done(unit: list[RunSpec], got: list[dict] | BaseException) -> None:
        if isinstance(got, BaseException):
            got = [_failed(s, mode, got) for s in unit]
        for spec, result in zip(unit, got, strict=True):
            done(spec, result)

    if workers <= 1:
        for unit in units:
            try:
                unit_done(unit, _run_unit(runner, jobs(unit)))
            except Exception as exc:
                unit_done(unit, exc)
        return
    pool: cf.Executor
    futures: dict[Any, list[RunSpec]]
    if mode == "processes":  # the work happens in the fdir run process trees
        pool = cf.ThreadPoolExecutor(max_workers=workers)
    else:
        pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=die_with_parent,
            initargs=(os.getpid(),),
        )
    main = threading.current_thread() is threading.main_thread()
    previous_term = signal.signal(signal.SIGTERM, raise_interrupt) if main else None
    try:
        with pool:
            futures = {pool.submit(_run_unit, runner, jobs(unit)): unit for unit in units}
            try:
                for fut in cf.as_completed(futures):
                    try:
                        got: list[dict] | BaseException = fut.result()
                    except Exception as exc:
                        got = exc
                    unit_done(futures[fut], got)
            except KeyboardInterrupt:
                _terminate_workers(pool)  # first: shutdown forgets the process table
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous_term)


def _terminate_workers(pool: cf.Executor) -> None:
    """SIGTERM the worker processes of an interrupted ``ProcessPoolExecutor``: its
    ``shutdown(cancel_futures=True)`` cancels the queued runs but lets the running ones finish
    (minutes each), and ``with pool`` would then wait for them. Python 3.14's
    ``terminate_workers`` where present, else the executor's process table."""
    terminate = getattr(pool, "terminate_workers", None)
    if callable(terminate):
        terminate()
        return
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(OSError, ValueError):
            proc.terminate()


def run_campaign(
    campaign: Campaign,
    out: Path,
    *,
    mode: str = "in-process",
    workers: int = 1,
    cluster: str | None = None,
    runner: Callable[[Mapping[str, Any]], dict] = execute_run,
    stream=None,
    agents_per_process: int = 1,
    share_prefix: bool = True,
    keep_recordings: str | None = None,
) -> list[dict[str, Any]]:
    """Run every unfinished run of ``campaign`` and write the results table.

    Args:
        campaign: from :func:`load_campaign`.
        out: the campaign directory (``runs/``, ``runs.parquet``, ``runs.csv``, ``campaign.json``).
        mode: ``in-process`` or ``processes`` (one loopback ``fdir router`` for all runs).
        workers: runs at a time on this machine (1: one after the other, in this process).
        cluster: a Dask scheduler address (``tcp://HOST:PORT``); in-process runs only.
        runner: the function that executes one job (:func:`execute_run`; tests wrap it).
        stream: where progress goes (stderr).
        agents_per_process: ``processes`` only: agents hosted by each agent process of a run
            (``fdir run --agents-per-process``; the same results, fewer processes).
        share_prefix: in-process runs that differ only in their fault plan (``seeding =
            "common"``) run their fault-free prefix once (:func:`execute_group`; the same
            results).
        keep_recordings: ``"all"``: every run writes its recording (and windows table) into
            ``DIR/runs/<key>/run/``, so ``fdir report`` and ``fdir view`` open it; ``"failures"``:
            only the runs that failed, missed their fault, mistyped it or raised a false alarm
            (:func:`is_failure`), each re-run with its recording after the campaign (runs are
            deterministic: the same results). Not on a cluster (its workers share no disk).

    Returns:
        The results in run order (stored ones for skipped runs).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "campaign.json", campaign_manifest(campaign))
    results: dict[str, dict] = {}
    todo = []
    for spec in campaign.runs:
        stored = load_done(out, spec)
        if stored is None:
            todo.append(spec)
        else:
            results[spec.key] = stored
    progress = Progress(
        len(campaign.runs),
        desc=f"campaign {campaign.name}",
        unit="runs",
        stream=stream,
        initial=len(campaign.runs) - len(todo),
    )
    failed = 0
    print(
        f"campaign {campaign.name}: {len(campaign.runs)} runs, {len(todo)} to run "
        f"({mode}, {cluster or f'{workers} worker(s)'})",
        file=progress.stream,
        flush=True,
    )

    def done(spec: RunSpec, result: dict) -> None:
        record = {
            **result,
            "key": spec.key,
            "index": spec.index,
            "digest": spec.digest,
            "point": _plain(spec.point),
            "seed_index": spec.seed_index,
            "seed": spec.seed,
        }
        write_json_atomic(result_path(out, spec), record)
        # the run's scenario beside its result: fdir rerun DIR KEY replays it from this alone
        result_path(out, spec).with_name("scenario.toml").write_text(spec.toml)
        results[spec.key] = json.loads(result_path(out, spec).read_text())
        nonlocal failed
        status = "ok" if record["status"] == "ok" else f"FAILED: {record['error']}"
        if record["status"] != "ok":
            failed += 1
            progress.note(f"campaign: run {spec.key} {status}")
        progress.update_to(
            progress.n + 1, f"{failed} failed | {spec.key} {record['wall_s']:.1f} s {status}"
        )

    try:
        router = Router() if todo and mode == "processes" else None
        with router or contextlib.nullcontext():
            _execute(
                todo,
                out,
                mode=mode,
                workers=workers,
                cluster=cluster,
                router=router.endpoint if router else None,
                runner=runner,
                done=done,
                agents_per_process=agents_per_process,
                share_prefix=share_prefix,
                record=keep_recordings == "all" and cluster is None,
            )
        if keep_recordings == "failures" and cluster is None:
            _record_failures(
                [s for s in todo if s.key in results and is_failure(results[s.key])],
                out,
                mode,
                router.endpoint if router else None,
                agents_per_process,
                progress,
            )
    finally:
        progress.close()
        ordered = [results[s.key] for s in campaign.runs if s.key in results]
        write_tables(out, results_table(campaign, results))
    return ordered


def is_failure(result: Mapping[str, Any]) -> bool:
    """A campaign row worth opening: the run failed, or the detector as it ran missed the
    fault, typed it wrong, or raised a false alarm."""
    if result.get("status") != "ok" or "faults" not in result:
        return True
    o = outcome(result)
    fault = result["faults"][0] if result["faults"] else None
    wrong_type = fault is not None and o.detected and o.identified != fault["type"]
    return o.detected is False or o.false_alarms > 0 or bool(wrong_type)


def _record_failures(
    specs: Sequence[RunSpec],
    out: Path,
    mode: str,
    router: str | None,
    agents_per_process: int,
    progress: Progress,
) -> None:
    """``--keep-recordings failures``: re-run each failure with its recording, in its own run
    directory (its stored result is kept: the re-run's results are the same)."""
    if specs:
        progress.note(f"campaign: recording {len(specs)} failure(s) (--keep-recordings failures)")
    for spec in specs:
        job = _job(spec, out, mode, router, agents_per_process, record=True)
        got = execute_run(job)
        if got["status"] != "ok":
            progress.note(f"campaign: recording {spec.key} failed: {got['error']}")


def campaign_manifest(campaign: Campaign) -> dict[str, Any]:
    """``DIR/campaign.json``: the campaign as loaded and its runs in order."""
    return {
        "name": campaign.name,
        "file": str(campaign.path.resolve()),
        "base": str(campaign.base.resolve()),
        "seed": campaign.seed,
        "seeds": campaign.seeds,
        "seeding": campaign.seeding,
        "detectors": list(campaign.detectors),
        "threshold_scales": list(campaign.threshold_scales),
        "set": _plain(campaign.fixed),
        "axes": _plain({k: list(v) for k, v in campaign.axes.items()}),
        "runs": [
            {"index": r.index, "key": r.key, "point": _plain(r.point), "seed": r.seed}
            for r in campaign.runs
        ],
    }


COMMS_COLUMNS = ("sent", "delivered", "dropped_range", "dropped_random", "dropped_burst")


def results_table(campaign: Campaign, results: Mapping[str, Mapping[str, Any]]) -> list[dict]:
    """One row per run in run order: axes, seed, outcome, messages dropped, wall time, status.

    A run with no result yet has ``status = "missing"``.
    """
    rows = []
    for spec in campaign.runs:
        r = results.get(spec.key) or {"status": "missing"}
        fault = (r.get("faults") or [None])[0]
        row: dict[str, Any] = {"index": spec.index, "run_key": spec.key}
        row.update(spec.point)
        row.update(
            {
                "seed_index": spec.seed_index,
                "seed": spec.seed,
                "status": r["status"],
                "error": r.get("error"),
                "wall_s": r.get("wall_s"),
                "mode": r.get("mode"),
                "fault_type": fault["type"] if fault else ("none" if r["status"] == "ok" else None),
                "fault_agent": fault["agent"] if fault else None,
                "fault_start_s": fault["start_s"] if fault else None,
                "drop_probability": r.get("drop_probability"),
            }
        )
        ok = r["status"] == "ok"
        o = outcome(r) if ok else None
        row.update(
            {
                "detected": o.detected if o else None,
                "detection_t_s": (fault["start_s"] + o.delay_s) if o and o.detected else None,
                "detection_delay_s": o.delay_s if o else None,
                "identified_type": o.identified if o else None,
                "identified_correct": (o.identified == fault["type"]) if o and o.detected else None,
                "false_alarms": o.false_alarms if o else None,
                "first_alarm_agent": o.first_agent if o else None,
            }
        )
        for name in campaign.detectors:
            if name == "project":
                continue
            od = outcome(r, name) if ok else None
            row[f"{name}_detected"] = od.detected if od else None
            row[f"{name}_delay_s"] = od.delay_s if od else None
            row[f"{name}_false_alarms"] = od.false_alarms if od else None
        comms = r.get("comms") or {}
        for c in COMMS_COLUMNS:
            row[f"msgs_{c}"] = comms.get(c)
        row["sim_time_s"] = r.get("sim_time_s")
        row["orbits"] = r.get("orbits")
        rows.append(row)
    return rows


def write_tables(out: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """``DIR/runs.parquet`` (pyarrow) and ``DIR/runs.csv``, each written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return
    columns = list(rows[0])
    table = pa.Table.from_pylist([dict(r) for r in rows])
    tmp = out / ".runs.parquet.tmp"
    pq.write_table(table, tmp)
    os.chmod(tmp, 0o644)
    tmp.replace(out / "runs.parquet")
    tmp = out / ".runs.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: "" if v is None else v for k, v in r.items()})
    os.chmod(tmp, 0o644)
    tmp.replace(out / "runs.csv")


def main_campaign(args: CampaignOptions) -> int:
    """``fdir campaign CAMPAIGN --out DIR``: validate everything, run, write tables and report.

    Returns 0 when every run is ok, 1 when some failed (they are recorded; re-run to retry).

    Raises:
        CampaignError: bad campaign or options (the CLI exits 2; nothing has run).
    """
    if args.workers < 1:
        raise CampaignError(f"--workers {args.workers}: must be at least 1", key="--workers")
    if args.cluster is not None and args.mode == "processes":
        raise CampaignError(
            "--cluster: runs on a cluster are in-process; drop --mode processes", key="--cluster"
        )
    from swarm_fdir.app.launcher import agents_per_process_problem

    problem = agents_per_process_problem(
        args.agents_per_process, in_process=args.mode != "processes"
    )
    if problem:
        raise CampaignError(problem, key="--agents-per-process")
    if args.cluster is not None and args.keep_recordings:
        raise CampaignError(
            "--keep-recordings: cluster workers share no disk with this machine; drop --cluster "
            "(or re-run a row with fdir rerun DIR KEY)",
            key="--keep-recordings",
        )
    if args.cluster is not None and not args.cluster.startswith(("tcp://", "tls://", "inproc://")):
        raise CampaignError(
            f"--cluster {args.cluster}: give a Dask scheduler address such as tcp://HOST:8786",
            key="--cluster",
        )
    campaign = load_campaign(args.campaign, seeds=args.seeds)
    out = Path(args.out)
    from swarm_fdir.wire.shell import BadInput, check_out_dir

    try:
        check_out_dir(out)
    except BadInput as exc:
        raise CampaignError(str(exc), key="--out") from None
    t0 = time.monotonic()
    try:
        results = run_campaign(
            campaign,
            out,
            mode=args.mode,
            workers=args.workers,
            cluster=args.cluster,
            agents_per_process=args.agents_per_process,
            share_prefix=not args.no_shared_prefix,
            keep_recordings=args.keep_recordings,
        )
    except KeyboardInterrupt:
        print("fdir: campaign interrupted; re-run the same command to resume", file=sys.stderr)
        return ExitCode.INTERRUPTED
    failed = [r for r in results if r["status"] != "ok"]
    if not args.no_report:
        from swarm_fdir.studies.campaign_report import headline_lines, write_report

        index = write_report(out, campaign)
        print("\n".join(headline_lines(by_drop(results))), file=sys.stderr)
        print(f"fdir: report written to {index}", file=sys.stderr)
    print(
        f"fdir: campaign {campaign.name}: {len(results) - len(failed)}/{len(campaign.runs)} runs "
        f"ok, {len(failed)} failed, {time.monotonic() - t0:.0f} s wall; results in "
        f"{out / 'runs.parquet'} and {out / 'runs.csv'}",
        file=sys.stderr,
    )
    return ExitCode.OK if not failed else ExitCode.FAILED
