"""Paired runs, recovery off vs on (same scenario, same seed), and the fault-free twin
(issue 34; docs/fdir.md, "Recovery"). One JSON line per run on stdout.

    python bench/bench_recovery.py SCENARIO --fault TYPE [--mode scaled|consistent]
        [--magnitude X] [--agent 1] [--start-s S] [--duration-s D] [--drop P] [--seed N]
        [--n-pois M]

Each line: the fault, the drop rate, the seed, recovery on/off, the mission's
``time_to_complete_s``, the true and believed final H, the belief error, the safe-set
violations, the recovery actions (policy, action, decision time, delivery delay). The last line
is the pair's summary: belief errors (against the truth) of the three runs, the ground's
optimism off/on, the belief against the fault-free run's ground map off/on
(``|H_ground - H_ground(nofault)| / H_ground(nofault)``, docs/fdir.md, "The ground's belief")
and ``(T_off - T_on) / (T_off - T_nofault)``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import tempfile
from pathlib import Path

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.app.outputs import build_summary, merge_events
from swarm_fdir.scenario import FaultSpec, RecoveryConfig, load_scenario


def _run(scenario) -> tuple[list[dict], dict]:
    with tempfile.TemporaryDirectory(prefix="bench-recovery-") as tmp:
        out = Path(tmp)
        run_in_process(scenario, out)
        events = merge_events(out, scenario.agents.count)
        summary = build_summary(out, scenario, "bench", wall_time_s=0.0, mode="in_process")
    return events, summary


def main() -> None:
    """Run the nominal, faulty-off and faulty-on runs; print a line each and the pair's line."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--fault", required=True)
    ap.add_argument("--mode", default="scaled")
    ap.add_argument("--magnitude", type=float, default=None)
    ap.add_argument("--agent", type=int, default=1)
    ap.add_argument("--start-s", type=float, default=None)
    ap.add_argument("--duration-s", type=float, default=None)
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--n-pois", type=int, default=None)
    a = ap.parse_args()
    s = load_scenario(a.scenario, seed=a.seed)
    if a.n_pois:
        s = dataclasses.replace(s, target=dataclasses.replace(s.target, n_pois=a.n_pois))
    if a.duration_s:
        s = dataclasses.replace(s, time=dataclasses.replace(s.time, duration_s=a.duration_s))
    s = dataclasses.replace(s, comms=dataclasses.replace(s.comms, drop_probability=a.drop))
    interval = s.fdir.report_interval_s
    start = (
        a.start_s if a.start_s is not None else round(s.time.duration_s / 3 / interval) * interval
    )
    from swarm_fdir.scenario import NOMINAL_MAGNITUDE

    magnitude = a.magnitude if a.magnitude is not None else NOMINAL_MAGNITUDE[a.fault]
    spec = FaultSpec(
        agent=a.agent,
        type=a.fault,  # type: ignore[arg-type]
        start_s=start,
        duration_s=math.inf,
        magnitude=magnitude,
        mode=a.mode,  # type: ignore[arg-type]
    )
    rows = {}
    for tag, faults, on in (("nofault", (), False), ("off", (spec,), False), ("on", (spec,), True)):
        events, summary = _run(
            dataclasses.replace(s, faults=faults, recovery=RecoveryConfig(enabled=on))
        )
        m = summary["mission"]
        row = {
            "run": tag,
            "fault": a.fault,
            "mode": a.mode,
            "magnitude": magnitude,
            "drop": a.drop,
            "seed": s.seed,
            "time_to_complete_s": m["time_to_complete_s"],
            "h_final_truth": m["h_final_truth"],
            "h_final_ground": m["h_final_ground"],
            "belief_error": m["belief_error"],
            "belief_optimism": m["belief_optimism"],
            "safe_set_violations": m["safe_set_violations"],
            "alarms": [
                (e["kind"], e.get("agent"), e.get("type"), e["t_ns"] / 1e9)
                for e in events
                if e["kind"] in ("alarm_raised", "fault_identified", "alarm_cleared")
            ],
            "actions": [
                (x["policy"], x["action"], x["t_ns"] / 1e9, x["delivery_delay_s"], x["weight"])
                for x in (summary.get("recovery") or {}).get("actions", [])
            ],
        }
        rows[tag] = row
        print(json.dumps(row), flush=True)
    t = {k: rows[k]["time_to_complete_s"] for k in rows}
    loss = None
    if None not in t.values() and t["off"] != t["nofault"]:
        loss = (t["off"] - t["on"]) / (t["off"] - t["nofault"])
    g0 = rows["nofault"]["h_final_ground"]

    def vs_fault_free(tag: str) -> float | None:
        g = rows[tag]["h_final_ground"]
        return abs(g - g0) / g0 if isinstance(g, float) and isinstance(g0, float) else None

    pair = {
        "run": "pair",
        "belief_error_nofault": rows["nofault"]["belief_error"],
        "belief_error_off": rows["off"]["belief_error"],
        "belief_error_on": rows["on"]["belief_error"],
        "belief_optimism_off": rows["off"]["belief_optimism"],
        "belief_optimism_on": rows["on"]["belief_optimism"],
        "vs_fault_free_ground_off": vs_fault_free("off"),
        "vs_fault_free_ground_on": vs_fault_free("on"),
        "recovered_fraction_of_loss": loss,
        "on_vs_off_time": t["on"] / t["off"] - 1.0 if t["on"] and t["off"] else None,
    }
    print(json.dumps(pair), flush=True)


if __name__ == "__main__":
    main()
