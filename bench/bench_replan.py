"""Re-plan after a recovery on vs off, paired (same scenario, same seed), and the fault-free
twin (issues 33/34; docs/fdir.md "Recovery", docs/planning.md "Re-planning after a
recovery"). One JSON line per run on stdout.

    python bench/bench_replan.py SCENARIO --seeds 7 8 [--fault orbit_actuator]
        [--magnitude 0.05] [--agent 1] [--start-s 60] [--duration-s 600]
        [--transfer-orbits 0.03] [--fuel-weight 3e-4] [--drop 0]
        [--false-alarm AGENT [--alarm-type orbit_actuator] [--raise-s 90] [--clear-s 180]]
        [--replan-start report|plan] [--set planning.pros=assigned ...]

Runs per seed: ``nofault`` (recovery off), ``off`` (the fault, recovery off: issue 34's
``T_off``), ``recovery`` (recovery on, no re-plan: the
passivation / re-task is applied or recorded only), ``replan`` (recovery and ``[recovery]
replan`` on; ``--replan-start``: ``[recovery] replan_start``). ``--set KEY=VALUE`` (repeatable):
a scenario key in file units, as ``fdir run --set`` (``planning.pros=assigned``: every run,
the fault-free twin included, deployed on the assigned PROs, so a re-plan's gain is the lost
agent's coverage recovered, not the fixed PROs improved). With ``--false-alarm AGENT`` no fault is injected: the ground's detector is made
to raise an alarm (``--alarm-type``) on that healthy agent at ``--raise-s`` and clear it at
``--clear-s`` (the test hook ``tests.hooks.forced_false_alarm``), runs ``none`` (recovery and
re-plan on, no alarm: identical to off), ``false_passivate`` (recovery on, re-plan off) and
``false_replan`` (both on): the cost of a false alarm. Each line: the mission's ``time_to_complete_s`` (the truth's) and
``time_to_complete_ground_s`` (the ground's map at the level: what was delivered), final true and believed H, the
re-plans' delta-v (planned and flown), the safe-set violations in the truth, the alarms on
agents other than the faulty one (false alarms), the replan events.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.app.options import scenario_override
from swarm_fdir.app.outputs import build_summary, merge_events
from swarm_fdir.scenario import FaultSpec, RecoveryConfig, load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the test hooks
from tests.hooks import forced_false_alarm  # noqa: E402


def _run(scenario, prepare: Callable[[dict], None] | None = None) -> tuple[list[dict], dict]:
    with tempfile.TemporaryDirectory(prefix="bench-replan-") as tmp:
        out = Path(tmp)
        run_in_process(scenario, out, prepare=prepare)
        events = merge_events(out, scenario.agents.count)
        summary = build_summary(out, scenario, "bench", wall_time_s=0.0, mode="in_process")
    return events, summary


def main() -> None:
    """The three runs per seed (module doc)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--seeds", type=int, nargs="+", default=[None])
    ap.add_argument("--fault", default="orbit_actuator")
    ap.add_argument("--magnitude", type=float, default=0.05)
    ap.add_argument("--agent", type=int, default=1)
    ap.add_argument("--start-s", type=float, default=60.0)
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--transfer-orbits", type=float, default=0.03)
    ap.add_argument("--fuel-weight", type=float, default=3e-4)
    ap.add_argument("--drop", type=float, default=0.0)
    ap.add_argument("--false-alarm", type=int, default=None, metavar="AGENT")
    ap.add_argument("--alarm-type", default="orbit_actuator")
    ap.add_argument("--raise-s", type=float, default=90.0)
    ap.add_argument("--clear-s", type=float, default=180.0)
    ap.add_argument("--replan-start", choices=("report", "plan"), default="report")
    ap.add_argument("--set", action="append", default=[], type=scenario_override)
    a = ap.parse_args()
    spec = FaultSpec(
        agent=a.agent,
        type=a.fault,
        start_s=a.start_s,
        duration_s=math.inf,
        magnitude=a.magnitude,
        mode="scaled",
    )
    for seed in a.seeds:
        s = load_scenario(a.scenario, seed=seed, overrides=dict(a.set))
        s = dataclasses.replace(
            s,
            time=dataclasses.replace(s.time, duration_s=a.duration_s),
            comms=dataclasses.replace(s.comms, drop_probability=a.drop),
            planning=dataclasses.replace(
                s.planning, transfer_orbits=a.transfer_orbits, fuel_weight=a.fuel_weight
            ),
        )
        on = RecoveryConfig(enabled=True)
        replan = RecoveryConfig(enabled=True, replan=True, replan_start=a.replan_start)
        runs: tuple = (
            ("nofault", (), RecoveryConfig(), None),
            ("off", (spec,), RecoveryConfig(), None),
            ("recovery", (spec,), on, None),
            ("replan", (spec,), replan, None),
        )
        if a.false_alarm is not None:
            hook = forced_false_alarm(a.false_alarm, a.raise_s, a.clear_s, a.alarm_type)
            runs = (
                ("none", (), replan, None),
                ("false_passivate", (), on, hook),
                ("false_replan", (), replan, hook),
            )
        for tag, faults, recovery, prepare in runs:
            events, summary = _run(
                dataclasses.replace(s, faults=faults, recovery=recovery), prepare
            )
            m = summary["mission"]
            replans = [e for e in events if e["kind"] == "replan"]
            row = {
                "scenario": s.name,
                "seed": s.seed,
                "run": tag,
                "fault": a.fault if a.false_alarm is None else f"false {a.alarm_type}",
                "drop": a.drop,
                "time_to_complete_s": m["time_to_complete_s"],
                "time_to_complete_ground_s": m["time_to_complete_ground_s"],
                "h_final_truth": m["h_final_truth"],
                "h_final_ground": m["h_final_ground"],
                "belief_error": m["belief_error"],
                "delta_v_planned_mps": sum(e["delta_v_mps"] for e in replans),
                "delta_v_flown_mps": m["delta_v_total_mps"],
                "safe_set_violations": m["safe_set_violations"],
                "min_separation_m": m["min_separation_m"],
                "false_alarms": sorted(
                    {
                        e["agent"]
                        for e in events
                        if e["kind"] == "alarm_raised"
                        and e.get("agent") != a.agent
                        and a.false_alarm is None
                    }
                ),
                "replans": [
                    (
                        e["t_ns"] / 1e9,
                        e["reason"],
                        e["agents"],
                        round(e["delta_v_mps"], 4),
                        e.get("new_time_to_complete_s"),
                        e.get("keep_time_to_complete_s"),
                        round(e.get("new_h_final", -1), 4),
                        round(e.get("keep_h_final", -1), 4),
                    )
                    for e in replans
                ],
                "declined": [
                    (
                        e["t_ns"] / 1e9,
                        e["reason"],
                        e["why"],
                        e["new_time_to_complete_s"],
                        e["keep_time_to_complete_s"],
                        round(e["new_h_final"], 4),
                        round(e["keep_h_final"], 4),
                    )
                    for e in events
                    if e["kind"] == "replan_declined"
                ],
                "adopted": sum(e["kind"] == "replan_adopted" for e in events),
                "failed": sum(e["kind"] == "replan_failed" for e in events),
            }
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
