"""Campaign throughput: runs per hour of a campaign's in-process runs (issue 16, item 4).

The in-process run is the campaign's unit. This bench takes an evenly spread sample of
``--sample`` runs of a campaign file (default: the 350-run drop sweep, every fault type and
drop probability represented), runs them with ``app.campaign.run_campaign`` on ``--workers``
processes exactly as ``fdir campaign`` does, and prints wall time, runs per hour, CPU seconds
per run (this process and its workers) and the projected wall time of the whole campaign at
that rate.

Usage: ``python bench/bench_campaign.py [--campaign scenarios/campaigns/drop_sweep.toml]
[--sample 8] [--workers 2] [--mode in-process]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def cpu_s() -> float:
    """User + system CPU seconds of this process and its finished children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def sample_runs(runs: tuple, count: int) -> tuple:
    """``count`` runs spread evenly over the campaign's run list (all of them if fewer)."""
    if count >= len(runs):
        return runs
    step = len(runs) / count
    return tuple(runs[int(i * step)] for i in range(count))


def main() -> int:
    """Run the sample and print the figures."""
    sys.path.insert(0, str(ROOT))
    from swarm_fdir.app.campaign import run_campaign
    from swarm_fdir.studies.campaign import load_campaign

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", type=Path, default=ROOT / "scenarios/campaigns/drop_sweep.toml")
    ap.add_argument("--sample", type=int, default=8, help="runs to time (spread over the grid)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--mode", default="in-process", choices=("in-process", "processes"))
    args = ap.parse_args()
    campaign = load_campaign(args.campaign)
    sample = sample_runs(campaign.runs, args.sample)
    part = dataclasses.replace(campaign, runs=sample)
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as out:
        cpu0, t0 = cpu_s(), time.perf_counter()
        results = run_campaign(part, Path(out), mode=args.mode, workers=args.workers)
        wall, cpu = time.perf_counter() - t0, cpu_s() - cpu0
    ok = sum(r.get("status") == "ok" for r in results)
    per_hour = len(sample) / wall * 3600.0
    print(f"machine: {platform.machine()}, {platform.python_version()}, {args.workers} workers")
    print(f"campaign {campaign.name}: {len(campaign.runs)} runs; timed {len(sample)} ({ok} ok)")
    print(f"wall {wall:.1f} s, {per_hour:.0f} runs/hour, {cpu / len(sample):.1f} CPU-s per run")
    print(
        f"projected whole campaign: {len(campaign.runs) / per_hour * 60:.0f} min "
        f"at {args.workers} workers"
    )
    return 0 if ok == len(sample) else 1


if __name__ == "__main__":
    sys.exit(main())
