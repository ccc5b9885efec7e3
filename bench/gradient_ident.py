"""Identification by the paper's gradient route vs the residual tests, on the same alarms.

Runs generalization-suite cases (``swarm_fdir.studies.suite``) with each fault type whose
effect shows in ``H`` (not transmitter loss: a silent agent leaves no ``H`` to attribute)
in-process, with the ground's shadow accumulating ``dH_pred/dr`` (``ShadowSwarm.enable_gradients``).
For every alarm raised on the faulty agent it attributes the residual ``dH - dH_pred`` of the
alarm's evidence window and the next ``--windows - 1`` windows with ``ground.gradients.attribute``
(majority over those windows) and prints, per fault type, how often each route named the true
type. The residual route's type is the alarm's type (``ground.fdir``), evaluated on the same
alarms, so the two are compared on the same detections.

Seeds: cases from ``--first-seed`` (default 300: the tuning range 0-999; this bench tunes
nothing). Usage: ``python bench/gradient_ident.py [--first-seed 300] [--count 6]
[--max-cost 1.5e4] [--orbits 1] [--step-m 2] [--json out.json]``; ``--report out.json``
prints the table of a previous run again.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from swarm_fdir.scenario.faults import (
    INSPECTION_SENSOR,
    NAV_SENSOR,
    ORBIT_ACTUATOR,
    POINTING_ACTUATOR,
    SPURIOUS_REPORT,
)

ROOT = Path(__file__).resolve().parents[1]
H_FAULTS = tuple(
    k.name
    for k in (ORBIT_ACTUATOR, POINTING_ACTUATOR, INSPECTION_SENSOR, NAV_SENSOR, SPURIOUS_REPORT)
)


def run_case(seed: int, fault: str, orbits: float, step_m: float) -> list[dict]:
    """One faulty suite run: per alarm on the faulty agent, both routes' types."""
    from swarm_fdir.app.harness import run_in_process
    from swarm_fdir.scenario import parse_scenario
    from swarm_fdir.studies import suite
    from swarm_fdir.wire import keys

    c = suite.case(seed, fault, duration_orbits=orbits)
    tmp = Path(tempfile.mkdtemp(prefix="gradid-"))
    s = parse_scenario(suite.scenario_doc(c), base_dir=Path("."))

    def prepare(cores) -> None:
        cores[keys.GROUND].detector.shadow.enable_gradients(step_m)

    ground = run_in_process(s, tmp / "run", prepare=prepare).cores[keys.GROUND]
    return alarms_both_routes(ground.detector, s.faults[0].agent, fault, seed)


def alarms_both_routes(det, agent: int, truth: str, seed: int, windows: int = 3) -> list[dict]:
    """The faulty agent's alarms: the residual route's type and the gradient route's inputs.

    The inputs of ``ground.gradients.attribute`` are kept per window (``gradient_type`` votes
    over them), so the comparison can be recomputed from the JSON without rerunning.
    """
    from swarm_fdir.ground.gradients import pointing_slope

    st = det.state[agent]
    shadow = det.shadow
    ticks = [t for t, _ in st.deviations]
    out = []
    for alarm in st.alarms:
        first = next(
            j for j, w in enumerate(st.windows) if w.t_ns / 1e9 >= alarm["evidence_t_s"] - 1e-9
        )
        inputs = []
        for j in range(first, min(first + windows, len(st.windows))):
            f = st.windows[j].features
            tick_a, tick_b = (ticks[j - 1] if j else 0), ticks[j]
            dev_a = st.deviations[j - 1][1][:3] if j else np.zeros(3)
            nominal, samples = shadow.sampled(agent, tick_a, tick_b)
            inputs.append(
                {
                    "dh": f["dH"],
                    "dh_pred": f["dH_pred"],
                    "grad_r": shadow.position_gradient(agent, tick_a, tick_b).tolist(),
                    "offset_m": (0.5 * (dev_a + st.deviations[j][1][:3])).tolist(),
                    "pointing_err_rad": f["pointing_err_rad"],
                    "slope": pointing_slope(nominal, samples, shadow.epsilon),
                    "offset_significant": f["pos_dev_m"] > f["pos_thr_m"],
                    "pointing_significant": f["pointing_err_rad"] > f["pointing_thr_rad"],
                }
            )
        out.append({"seed": seed, "truth": truth, "residual": alarm["type"], "windows": inputs})
    return out


def gradient_type(row: dict) -> str | None:
    """The gradient route's type of an alarm: the majority over its windows' attributions."""
    from swarm_fdir.ground.gradients import attribute

    votes = collections.Counter()
    for w in row["windows"]:
        a = attribute(
            w["dh"],
            w["dh_pred"],
            np.asarray(w["grad_r"]),
            np.asarray(w["offset_m"]),
            w["pointing_err_rad"],
            w["slope"],
            offset_significant=w["offset_significant"],
            pointing_significant=w["pointing_significant"],
        )
        if a.fault_type:
            votes[a.fault_type] += 1
    return votes.most_common(1)[0][0] if votes else None


def report(rows: list[dict]) -> None:
    """Print per fault type how often each route named the true type."""
    for r in rows:
        r["gradient"] = gradient_type(r)
    print("\n| fault | alarms | residual route right | gradient route right |")
    print("|---|---|---|---|")
    for fault in H_FAULTS:
        mine = [r for r in rows if r["truth"] == fault]
        res = sum(r["residual"] == fault for r in mine)
        grad = sum(r["gradient"] == fault for r in mine)
        print(f"| {fault} | {len(mine)} | {res} | {grad} |")
    print(
        f"| all | {len(rows)} | {sum(r['residual'] == r['truth'] for r in rows)} | "
        f"{sum(r['gradient'] == r['truth'] for r in rows)} |"
    )


def main() -> int:
    """Run the cases and print the comparison."""
    sys.path.insert(0, str(ROOT))
    from swarm_fdir.studies import suite

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first-seed", type=int, default=300)
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--max-cost", type=float, default=1.5e4)
    ap.add_argument("--orbits", type=float, default=1.0)
    ap.add_argument("--step-m", type=float, default=2.0)
    ap.add_argument("--json", type=Path, help="write the rows here (appended per run)")
    ap.add_argument("--report", type=Path, help="only print the table of a previous --json")
    args = ap.parse_args()
    if args.report:
        report(json.loads(args.report.read_text()))
        return 0
    rows = []
    for seed in suite.seeds_within(
        args.first_seed, args.count, args.max_cost, duration_orbits=args.orbits
    ):
        for fault in H_FAULTS:
            got = run_case(seed, fault, args.orbits, args.step_m)
            rows.extend(got)
            print(f"case {seed} {fault}: {[(g['residual']) for g in got]}", flush=True)
            if args.json:
                args.json.write_text(json.dumps(rows, indent=1))
    report(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
