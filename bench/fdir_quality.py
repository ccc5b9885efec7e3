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
the project's detector) identification accuracy.

Usage: ``python bench/fdir_quality.py [--seeds 2] [--drops 0,0.2,0.4] [--workers 2] [--pois 400]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FAULTS = {
    "none": 0.0,
    "orbit_actuator": 0.05,
    "pointing_actuator": math.radians(15.0),
    "inspection_sensor": 4.0,
    "nav_sensor": 10.0,
    "spurious_report": 3.0,
    "transmitter_loss": 0.0,
}
FAULTY_AGENT = 1


def run_one(job: tuple[str, float, int, int, float]) -> dict:
    """One in-process run; returns the windows per agent and the project detector's alarms."""
    fault, drop, seed, n_pois, orbits = job
    import sim.harness as harness
    from inspection.scenario import FaultSpec, load_scenario

    captured = {}
    original = harness.make_detector

    def capture(scenario, world):
        detector = original(scenario, world)
        captured["d"] = detector
        return detector

    harness.make_detector = capture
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
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        harness.run_in_process(s, Path(tmp))
    det = captured["d"]
    windows = {
        i: [
            (w.t_ns / 1e9, w.metric, w.threshold, w.features.get("anchored", 1.0), _paper_tau(w))
            for w in st.windows
        ]
        for i, st in enumerate(det.state)
    }
    alarms = {i: [(a["t_s"], a["type"]) for a in st.alarms] for i, st in enumerate(det.state)}
    return {
        "fault": fault,
        "drop": drop,
        "seed": seed,
        "start_s": start if fault != "none" else None,
        "interval_s": interval,
        "orbits": orbits,
        "persistence": s.fdir.persistence,
        "windows": windows,
        "alarms": alarms,
        "wall_s": time.perf_counter() - t0,
    }


def _paper_tau(w) -> float:
    return w.features.get("tau_paper", math.inf)


def _first_alarm(windows, rule: str, persistence: int) -> float | None:
    run, cusum = 0, 0.0
    for t_s, metric, _tau, anchored, tau_paper in windows:
        if metric is None or not anchored:
            continue
        m = min(metric, 1e6)
        if rule == "cusum":
            cusum = max(0.0, cusum + m - 0.1)
            if cusum > 1.0:
                return t_s
            continue
        limit = tau_paper if rule == "paper" else 0.2
        run = run + 1 if m > limit else 0
        if run >= persistence:
            return t_s
    return None


def score(results: list[dict]) -> list[str]:
    """The summary table as text lines."""
    lines = [
        "| detector | drop | detection | false alarms / orbit | median delay | worst delay | type correct |",
        "|---|---|---|---|---|---|---|",
    ]
    drops = sorted({r["drop"] for r in results})
    for rule in ("project", "paper", "fixed", "cusum"):
        for drop in drops:
            rs = [r for r in results if r["drop"] == drop]
            detected, delays, correct, faulty_runs, false_alarms, orbits = 0, [], 0, 0, 0, 0.0
            for r in rs:
                orbits += r["orbits"]
                for agent, win in r["windows"].items():
                    if rule == "project":
                        first = r["alarms"][agent][0] if r["alarms"][agent] else None
                        t_first = first[0] if first else None
                    else:
                        t_first = _first_alarm(win, rule, r["persistence"])
                    is_faulty = r["fault"] != "none" and agent == FAULTY_AGENT
                    if is_faulty:
                        faulty_runs += 1
                        if t_first is not None and t_first >= r["start_s"]:
                            detected += 1
                            delays.append((t_first - r["start_s"]) / r["interval_s"])
                            if rule == "project" and first[1] == r["fault"]:
                                correct += 1
                        elif t_first is not None:
                            false_alarms += 1  # before the fault started
                    elif t_first is not None:
                        false_alarms += 1
            rate = detected / faulty_runs if faulty_runs else float("nan")
            med = statistics.median(delays) if delays else float("nan")
            worst = max(delays) if delays else float("nan")
            ident = f"{correct / detected:.0%}" if rule == "project" and detected else "-"
            lines.append(
                f"| {rule} | {drop:.1f} | {rate:.0%} ({detected}/{faulty_runs}) | "
                f"{false_alarms / orbits:.2f} | {med:.1f} | {worst:.1f} | {ident} |"
            )
    return lines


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
