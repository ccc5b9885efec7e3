"""``fdir merge DIR``: a run whose nodes were started by hand gets the outputs of ``fdir run``.

``fdir run`` collects every node's ``parts/`` into ``events.jsonl``, ``summary.json``,
``recording.rrd`` and the detector windows table (``windows.csv``/``.parquet``) (``app.outputs``, ``launcher.merge_recordings``). Nodes started by hand (one
host, or several: copy every host's ``parts/`` into one directory) leave only ``parts/``; this
module runs the same collection on them, so ``fdir report`` and ``fdir view`` work on any run.

The scenario is the one the sim ran: ``fdir sim`` started by hand writes it resolved to
``parts/scenario.json`` (as the launcher does for its children) and the run id to
``parts/run.json``; a directory without them needs ``--scenario`` (with the same ``--seed`` and
``--set`` the nodes were given).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Mapping
from pathlib import Path

from swarm_fdir.app.launcher import headline, merge_recordings
from swarm_fdir.app.outputs import (
    build_summary,
    mark_run_dir,
    merge_events,
    node_order,
    write_summary,
    write_windows_table,
)
from swarm_fdir.jsonfile import write_json_atomic
from swarm_fdir.scenario import Scenario, ScenarioError, load_scenario, scenario_to_dict
from swarm_fdir.wire.shell import BadInput

RUN_FILE = "run.json"
"""``parts/run.json``: the run id of a run whose sim was started by hand."""
PART_WAIT_S = 10.0
"""How long the sim started by hand waits for the other local nodes' part summaries."""


def record_manual_run(out: Path, scenario: Scenario, run_id: str) -> None:
    """Write ``parts/scenario.json`` and ``parts/run.json`` (the sim started by hand, before it
    runs): what ``fdir merge`` needs to collect the run later, on this host or another."""
    write_json_atomic(out / "parts" / "scenario.json", scenario_to_dict(scenario))
    write_json_atomic(out / "parts" / RUN_FILE, {"run_id": run_id, "scenario": scenario.name})


def run_scenario(
    out: Path,
    scenario_path: Path | None = None,
    *,
    seed: int | None = None,
    overrides: Mapping[str, object] | None = None,
) -> Scenario:
    """The scenario of the run in ``out``: ``scenario_path`` (with ``seed``/``overrides``) if
    given, else ``parts/scenario.json``; :class:`BadInput` with one line if neither is there."""
    shipped = out / "parts" / "scenario.json"
    path = scenario_path if scenario_path is not None else shipped
    if not path.is_file():
        raise BadInput(
            f"{out}: no parts/scenario.json (the sim writes it); give --scenario S.toml with "
            "the nodes' --seed and --set"
        )
    try:
        return load_scenario(path, seed=seed, overrides=dict(overrides or {}) or None)
    except ScenarioError as exc:
        raise BadInput(str(exc)) from None


def missing_parts(out: Path, n_agents: int) -> list[str]:
    """The nodes whose part summary is not in ``out/parts`` (run elsewhere, or still running)."""
    return [n for n in node_order(n_agents) if not (out / "parts" / f"{n}.summary.json").is_file()]


def wait_for_local_parts(out: Path, n_agents: int, wait_s: float = PART_WAIT_S) -> None:
    """Wait up to ``wait_s`` for the part summary of every node that writes into ``out`` (its
    events file is there: it ran on this host) -- they finish just after the sim's stop."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        pending = [
            n
            for n in missing_parts(out, n_agents)
            if (out / "parts" / f"{n}.events.jsonl").exists()
        ]
        if not pending:
            return
        time.sleep(0.1)


def merge_run(
    out: Path,
    scenario: Scenario,
    *,
    run_id: str | None = None,
    no_viz: bool = False,
) -> dict:
    """Collect ``out/parts`` into ``events.jsonl``, ``summary.json`` and (unless ``no_viz`` or
    there are no part recordings) ``recording.rrd``: the collection ``fdir run`` does. Missing
    parts are reported in the summary (``process_errors``), not fatal. Returns the summary."""
    if not (out / "parts").is_dir():
        raise BadInput(f"{out}: no parts/ directory (give the --out of the nodes)")
    n = scenario.agents.count
    run_file = out / "parts" / RUN_FILE
    launcher_file = out / "parts" / "launcher.json"
    for path in (run_file, launcher_file):
        if run_id is None and path.is_file():
            with contextlib.suppress(OSError, ValueError):
                run_id = json.loads(path.read_text()).get("run_id")
    errors = {
        node: "no part summary in parts/ (merged without it)" for node in missing_parts(out, n)
    }
    mark_run_dir(out)
    merge_events(out, n)
    if not no_viz:
        err = merge_recordings(out)
        if err:
            errors["recording"] = err
    sim_part = out / "parts" / "sim.summary.json"
    wall_s = 0.0
    if sim_part.is_file():
        try:
            wall_s = float(json.loads(sim_part.read_text()).get("loop_wall_s") or 0.0)
        except (OSError, ValueError, TypeError):
            wall_s = 0.0
    summary = build_summary(
        out,
        scenario,
        run_id or out.name,
        wall_time_s=wall_s,
        mode="processes",
        process_errors=errors,
        write=False,
    )
    absent = [n for n, why in errors.items() if why.startswith("no part summary")]
    if absent and summary["complete"]:  # the run went on, but its outputs lack those nodes
        summary["complete"] = False
        summary["reason"] = f"no part of {', '.join(absent)} in {out}/parts (merge them in)"
    reason = write_summary(out, summary)
    if reason is not None:
        summary["complete"], summary["write_error"] = False, reason
    write_windows_table(out)
    return summary


def report_merged(summary: dict, out: Path) -> None:
    """The headline of a merged run (``fdir run``'s), and what is missing, on stderr."""
    print(headline(summary), file=sys.stderr)
    missing = [
        n for n, why in summary.get("process_errors", {}).items() if why.startswith("no part")
    ]
    if missing:
        print(
            f"fdir: {out}/parts has no part of {', '.join(missing)} (run on another host?): copy "
            f"their parts/ into it and run fdir merge {out}",
            file=sys.stderr,
        )


class _ProgressLines:
    """A stdout stand-in for the sim started by hand: its ``PROGRESS tick n_ticks`` lines (the
    launcher's protocol, ``sim/node.py``) drive the progress display ``fdir run`` shows."""

    def __init__(self, progress, dt_s: float) -> None:
        self.progress, self.dt_s, self.buffer = progress, dt_s, ""

    def write(self, text: str) -> int:
        self.buffer += text
        *lines, self.buffer = self.buffer.split("\n")
        for line in lines:
            parts = line.split()
            if len(parts) == 3 and parts[0] == "PROGRESS" and parts[1].isdigit():
                tick = int(parts[1])
                if tick:
                    self.progress.update_to(tick, f"sim {tick * self.dt_s:.0f} s")
            elif line:
                print(line, file=sys.stderr)
        return len(text)

    def flush(self) -> None:
        """Nothing is buffered but a partial line."""

    def isatty(self) -> bool:
        return False


def sim_by_hand(opts, sim_main, *, quiet: bool = False) -> int:
    """Run ``fdir sim`` started by hand (``sim_main``: ``sim.node.main``) as ``fdir run`` ends:
    it records the scenario and run id for ``fdir merge``, shows the run's progress, then
    collects the parts on this host into ``events.jsonl``, ``summary.json`` and
    ``recording.rrd`` and prints the headline (and which nodes' parts are elsewhere)."""
    import dataclasses

    from swarm_fdir.app.progress import Progress
    from swarm_fdir.wire.exitcodes import ExitCode

    try:
        scenario = run_scenario(
            opts.out, opts.scenario, seed=opts.seed, overrides=dict(opts.overrides)
        )
        record_manual_run(opts.out, scenario, opts.run_id)
    except (BadInput, OSError):
        return int(sim_main(opts))  # the node reports the bad input itself, in its own words
    n_ticks = scenario.time.n_ticks
    progress = Progress(n_ticks, desc="sim", unit="ticks", quiet=quiet)
    every = max(1, n_ticks // 200)
    stdout, sys.stdout = sys.stdout, _ProgressLines(progress, scenario.time.dt_s)
    wall0 = time.monotonic()
    try:
        code = int(sim_main(dataclasses.replace(opts, progress_every=every)))
    finally:
        sys.stdout = stdout
        progress.close()
    if code == ExitCode.BAD_INPUT:
        return code
    wait_for_local_parts(opts.out, scenario.agents.count)
    try:
        summary = merge_run(opts.out, scenario, run_id=opts.run_id, no_viz=opts.no_viz)
    except (BadInput, OSError) as exc:
        print(f"fdir: sim: the run's outputs were not merged: {exc}", file=sys.stderr)
        return code
    summary["wall_time_s"] = time.monotonic() - wall0
    report_merged(summary, opts.out)
    return code
