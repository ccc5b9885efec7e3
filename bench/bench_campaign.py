"""Campaign throughput: in-process runs per hour, the way a campaign runs them.

Each run goes through the campaign's own runner (``swarm_fdir.app.campaign.execute_run``, mode
``in-process``: build the world, run every core in one process, merge the outputs, score) in a
fresh worker process of a ``ProcessPoolExecutor`` (a new Python per run: imports and the world
build are part of a run's cost, as on a campaign's first run per worker). Two workloads:

* ``default``: the default scenario cut to ``--orbits`` orbits, ``--runs`` times (seeds 0, 1, ...);
* ``suite``: suite cases ``--first-seed`` .. (fault-free; the generalization suite,
  ``swarm_fdir.studies.suite``), cut to ``--orbits`` orbits, skipping cases above ``--max-cost``
  agent-ticks like ``bench/fdir_gate.py``;
* ``campaign`` (``--campaign FILE --sample K``): ``K`` runs spread evenly over a campaign file's
  grid (e.g. the 350-run drop sweep, every fault type and drop probability represented), at
  full length, and the projected wall time of the whole campaign at that rate.

Prints per workload: runs, wall, CPU of the workers (user + sys), runs per hour of one worker
(from its CPU, i.e. on a core of its own) and of ``--workers`` workers (from the wall clock).

Usage: ``python bench/bench_campaign.py [--runs 4] [--suite 4] [--orbits 0.4] [--workers 2]
[--campaign scenarios/campaigns/drop_sweep.toml --sample 8]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def default_jobs(runs: int, orbits: float) -> list[dict]:
    """The default scenario, cut to ``orbits``, with seeds 0 .. runs-1."""
    import math

    import swarm_fdir
    from swarm_fdir.inspection.orbits import mean_motion_rad_s
    from swarm_fdir.scenario import scenario_to_dict

    base = swarm_fdir.load_scenario(ROOT / "scenarios" / "default.toml")
    period_s = 2 * math.pi / mean_motion_rad_s(base.orbit.altitude_m)
    jobs = []
    for seed in range(runs):
        s = swarm_fdir.override(base, {"time.duration_s": orbits * period_s, "seed": seed})
        jobs.append(_job(f"default-{seed}", scenario_to_dict(s)))
    return jobs


def suite_jobs(count: int, first_seed: int, orbits: float, max_cost: float) -> list[dict]:
    """``count`` fault-free suite cases from ``first_seed`` (cheap enough: ``max_cost``)."""
    from swarm_fdir.scenario import parse_scenario, scenario_to_dict
    from swarm_fdir.studies import suite

    jobs = []
    for seed in suite.seeds_within(first_seed, count, max_cost, duration_orbits=orbits):
        c = suite.case(seed, "none", duration_orbits=orbits)
        jobs.append(
            _job(
                f"suite-{seed}",
                scenario_to_dict(parse_scenario(suite.scenario_doc(c), base_dir=ROOT)),
            )
        )
    return jobs


def campaign_jobs(path: Path, sample: int) -> tuple[list[dict], int]:
    """``sample`` runs spread evenly over the campaign's run list, and its total run count."""
    from swarm_fdir.studies.campaign import load_campaign

    runs = load_campaign(path).runs
    step = max(len(runs) / max(sample, 1), 1.0)
    picked = [runs[int(i * step)] for i in range(min(sample, len(runs)))]
    return [_job(spec.key, spec.scenario) for spec in picked], len(runs)


def _job(key: str, scenario: dict) -> dict:
    return {"key": key, "scenario": scenario, "mode": "in-process", "run_id": key, "out_dir": None}


def _run(job: dict) -> tuple[str, str, float]:
    from swarm_fdir.app.campaign import execute_run

    result = execute_run(job)
    return job["key"], result["status"], result["wall_s"]


def measure(name: str, jobs: list[dict], workers: int) -> tuple[float, float]:
    """Run ``jobs`` on ``workers`` fresh-per-run processes, print the throughput and return
    ``(wall, CPU)`` in seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    with ProcessPoolExecutor(max_workers=workers, max_tasks_per_child=1) as pool:
        results = list(pool.map(_run, jobs))
    wall = time.monotonic() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    failed = [key for key, status, _ in results if status != "ok"]
    n = len(jobs)
    print(
        f"{name:8s} runs {n:3d}  wall {wall:7.1f} s  CPU {cpu:7.1f} s ({cpu / n:5.2f} s/run)  "
        f"runs/h: 1 worker {3600 * n / cpu:6.0f} (CPU)  {workers} workers {3600 * n / wall:6.0f} "
        f"(wall)" + (f"  FAILED {failed}" if failed else "")
    )
    return wall, cpu


def main() -> None:
    """Build the workloads and print their throughput."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=4, help="default-scenario runs")
    ap.add_argument("--suite", type=int, default=4, help="suite cases (fault-free)")
    ap.add_argument("--first-seed", type=int, default=0, help="first suite seed (0-999)")
    ap.add_argument("--orbits", type=float, default=0.4)
    ap.add_argument("--max-cost", type=float, default=1.5e4, help="suite cases: agent-ticks")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--campaign", type=Path, help="also time a sample of this campaign's runs")
    ap.add_argument("--sample", type=int, default=8, help="campaign runs to time")
    args = ap.parse_args()
    print(
        f"machine: {platform.machine()} {os.cpu_count()} CPUs, python {platform.python_version()}; "
        f"load {os.getloadavg()[0]:.1f}; in-process; default and suite runs cut to "
        f"{args.orbits} orbits, campaign runs at full length"
    )
    if args.runs:
        measure("default", default_jobs(args.runs, args.orbits), args.workers)
    if args.suite:
        measure(
            "suite",
            suite_jobs(args.suite, args.first_seed, args.orbits, args.max_cost),
            args.workers,
        )
    if args.campaign:
        jobs, total = campaign_jobs(args.campaign, args.sample)
        wall, cpu = measure("campaign", jobs, args.workers)
        print(
            f"campaign {args.campaign.name}: {total} runs; projected at {args.workers} workers: "
            f"{total * wall / len(jobs) / 60:.0f} min at this run's rate (wall), "
            f"{total * cpu / len(jobs) / args.workers / 60:.0f} min on idle cores (CPU)"
        )


if __name__ == "__main__":
    main()
