"""Per-window FDIR statistics of one run (the figures of docs/fdir.md, "Measured healthy spread").

Runs a shipped scenario in-process (``--scenario``, default ``scenarios/default.toml``) with
overrides, keeps the ground's detector, and prints the healthy spread of every statistic the
detector computed -- over the windows of the agents that carry no fault -- and the alarms:

* ``H_m`` of anchored windows (median, 99th percentile, largest) and the metric's threshold;
* the psi ratio, ``|log sensor ratio|``, the position residual against its threshold;
* the geometric margin of the liar test: claimed RMS image range over its floor (> 1 healthy).

Usage: ``python bench/fdir_windows.py [--scenario S] [--seed 22] [--pois 400] [--drop 0.4]
[--fault spurious_report] [--mode consistent] [--oracle-neighbours] [--json out.json]`` (a fault
goes on agent 1 from a third of the run, as in tests/scenarios/test_fdir_scenarios.py).

``--oracle-neighbours`` is the isolation experiment of docs/fdir.md: after every report the
shadow of agent i takes its neighbours' rows from agent i's *actual* map (read from the agent
core, which no ground could do) -- the best any re-anchoring on received shares could achieve.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run(args: argparse.Namespace):
    """The detector of one in-process run."""
    from swarm_fdir.app.harness import run_in_process
    from swarm_fdir.ground import fdir as ground_fdir
    from swarm_fdir.scenario import NOMINAL_MAGNITUDE, FaultSpec, load_scenario
    from swarm_fdir.wire import keys

    overrides = {"target.n_pois": args.pois, "comms.drop_probability": args.drop}
    if args.rule:
        overrides["fdir.threshold_rule"] = args.rule
    s = load_scenario(args.scenario, seed=args.seed, overrides=overrides)
    if args.fault:
        interval = s.fdir.report_interval_s
        start = round(s.time.duration_s / 3 / interval) * interval
        spec = FaultSpec(
            agent=1,
            type=args.fault,
            start_s=start,
            duration_s=math.inf,
            magnitude=NOMINAL_MAGNITUDE[args.fault] * args.scale,
            mode=args.mode,
        )
        s = dataclasses.replace(s, faults=(spec,))
    cores: dict = {}
    if args.oracle_neighbours:
        on_report = ground_fdir.FdirDetector.on_report

        def oracle(self, agent, report, view):
            out = on_report(self, agent, report, view)
            for j in range(self.n):
                if j != agent:
                    self.shadow.gains[agent][j] = cores[keys.agent_node(agent)].map.gains[j]
            return out

        ground_fdir.FdirDetector.on_report = oracle
    with tempfile.TemporaryDirectory() as tmp:
        run_in_process(s, Path(tmp), prepare=cores.update)
    return cores[keys.GROUND].detector, s


def quantiles(x: list[float]) -> str:
    """``median / 99th percentile / max`` of ``x``."""
    if not x:
        return "-"
    a = np.asarray(x)
    return f"{np.median(a):.3g} / {np.quantile(a, 0.99):.3g} / {a.max():.3g} (n={a.size})"


def main() -> int:
    """Run, print the healthy spread and the alarms."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "default.toml")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--pois", type=int, default=400)
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--rule", default=None)
    ap.add_argument("--fault", default=None)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--mode", default="scaled")
    ap.add_argument("--oracle-neighbours", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    det, s = run(args)
    faulty = {f.agent for f in s.faults}
    windows = [w for i, st in enumerate(det.state) if i not in faulty for w in st.windows]
    informative = [w for w in windows if w.metric is not None and math.isfinite(w.metric)]
    anchored = [w for w in informative if w.features["anchored"]]
    f = [w.features for w in windows]
    margin = [
        x["range_claim_m"] / x["range_floor_m"]
        for x in f
        if math.isfinite(x.get("range_claim_m", math.inf)) and x.get("range_floor_m", 0) > 0
    ]
    out = {
        "H_m anchored (median / p99 / max)": quantiles([w.metric for w in anchored]),
        "tau used (median / p99 / max, finite)": quantiles(
            [w.threshold for w in anchored if math.isfinite(w.threshold)]
        ),
        "psi ratio anchored": quantiles(
            [w.features["psi_ratio"] for w in anchored if w.features["psi_valid"]]
        ),
        "|log sensor ratio|": quantiles(
            [abs(math.log(x["sensor_ratio"])) for x in f if x.get("sensor_valid")]
        ),
        "position residual / threshold": quantiles([x["pos_dev_m"] / x["pos_thr_m"] for x in f]),
        "liar test margin: claimed RMS range / floor, min / p01 / median (healthy > 1)": (
            f"{min(margin):.3f} / {np.quantile(margin, 0.01):.3f} / {np.median(margin):.3f}"
            if margin
            else "-"
        ),
        "alarms": {
            i: [(a["t_s"], a["type"], a.get("performance_since")) for a in st.alarms]
            for i, st in enumerate(det.state)
            if st.alarms
        },
    }
    for k, v in out.items():
        print(f"{k}: {v}")
    if args.json:
        args.json.write_text(json.dumps(out, default=str, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
