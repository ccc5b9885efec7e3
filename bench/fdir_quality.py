"""FDIR quality Monte Carlo: fault types x drop rates x seeds on the default scenario (in-process).

For every run one fault (or none) is injected on one agent a third of the way into the run. Each
run is evaluated once and the report windows the ground saw are scored by four detectors on the
same residual:

* ``project``  -- the project's detector as it ran (robust threshold, feature tests, typing);
* ``paper``    -- the paper's plain rule: ``H_m > min non-zero tau_s`` for ``persistence`` windows;
* ``fixed``    -- a fixed threshold ``H_m > 0.2`` for ``persistence`` windows;
* ``cusum``    -- CUSUM on the same residual: ``S = max(0, S + H_m - 0.1)``, alarm at ``S > 1``.

Printed per detector and drop rate: detection rate, false alarms per orbit (alarms on healthy
agents and on fault-free runs), median and worst detection delay in report intervals, and (for
the project's detector) identification accuracy. The scoring is `swarm_fdir.app.campaign`'s (`fdir campaign`
uses the same); `fdir campaign scenarios/campaigns/drop_sweep.toml` is the full version.

Usage: ``python bench/fdir_quality.py [--seeds 2] [--drops 0,0.2,0.4] [--workers 2] [--pois 400]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from swarm_fdir.scenario.faults import FAULTS as REGISTRY

ROOT = Path(__file__).resolve().parents[1]
FAULTS = {"none": 0.0, **{k.name: k.nominal_si for k in REGISTRY}}  # nominal magnitudes, SI
FAULTY_AGENT = 1


def run_one(job: tuple[str, float, int, int, float]) -> dict:
    """One in-process run, kept as a campaign keeps it (``swarm_fdir.app.campaign.execute_run``)."""
    fault, drop, seed, n_pois, orbits = job
    from swarm_fdir.app.campaign import execute_run
    from swarm_fdir.scenario import FaultSpec, load_scenario, scenario_to_dict

    s = load_scenario(ROOT / "scenarios" / "default.toml", seed=seed)
    duration = orbits * s.orbit.period_s
    s = dataclasses.replace(
        s,
        comms=dataclasses.replace(s.comms, drop_probability=drop),
        target=dataclasses.replace(s.target, n_pois=n_pois),
        time=dataclasses.replace(s.time, duration_s=duration),
    )
    interval = s.fdir.report_interval_s
    start = round(duration / 3 / interval) * interval
    if fault != "none":
        s = dataclasses.replace(
            s,
            faults=(
                FaultSpec(
                    agent=FAULTY_AGENT,
                    type=fault,
                    start_s=start,
                    duration_s=math.inf,
                    magnitude=FAULTS[fault],
                ),
            ),
        )
    job = {"key": f"{fault}-{drop}-{seed}", "scenario": scenario_to_dict(s), "mode": "in-process"}
    result = execute_run({**job, "run_id": "bench", "out_dir": None})
    if result["status"] != "ok":
        raise RuntimeError(f"{job['key']}: {result['error']}")
    return {**result, "fault": fault, "drop": drop, "seed": seed}


def score(results: list[dict]) -> list[str]:
    """The summary table as text lines (the campaign's scoring, ``swarm_fdir.app.campaign``)."""
    from swarm_fdir.studies.scoring import by_drop, quality_lines

    return quality_lines(by_drop(results), ("project", "paper", "fixed", "cusum"))


def main() -> None:
    """Run the campaign and print the table."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--drops", default="0,0.2,0.4")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--pois", type=int, default=400)
    ap.add_argument("--orbits", type=float, default=2.0)
    ap.add_argument("--faults", default=",".join(FAULTS))
    args = ap.parse_args()
    jobs = [
        (f, float(d), 100 + s, args.pois, args.orbits)
        for f in args.faults.split(",")
        for d in args.drops.split(",")
        for s in range(args.seeds)
    ]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(run_one, jobs))
    print(
        f"{len(jobs)} runs ({args.pois} POIs, {args.orbits} orbits, fault on agent {FAULTY_AGENT} "
        f"at 1/3 of the run) in {time.perf_counter() - t0:.0f} s wall, {args.workers} workers"
    )
    for line in score(results):
        print(line)
    for r in results:
        flagged = {a: al for a, al in r["alarms"].items() if al}
        print(f"  {r['fault']:18s} drop {r['drop']:.1f} seed {r['seed']}: alarms {flagged}")


if __name__ == "__main__":
    main()
