"""FDIR quality on the generalization suite (``swarm_fdir.studies.suite``), and the CI gate.

Runs ``--count`` suite cases from ``--first-seed`` (each fault-free and with ``--faults``; cases
above ``--max-cost`` agent-ticks are skipped, the next seeds fill in) in-process on
``--workers`` processes, scores them with the campaign scoring (``swarm_fdir.studies.scoring``)
and prints: false alarms (fault-free runs and healthy agents of faulty runs; the latter also on
their own, ``false_alarms_in_faulty_runs``: isolation) per agent-orbit with the 95 % upper bound,
detection within 10 report windows (overall, per type and for drop <= 0.3 / > 0.3), delays,
identification per type. Detection windows and delays are counted from the first window whose
report the ground could receive (``origin_s``: ``studies.minfault.detection_origin_s``), as the
issue's targets are; a fault whose agent never comes within the comm radius of the ground
between its start and the end of the run is not scored.

Seed ranges: the thresholds were tuned on seeds 0-99 (``--first-seed 0``); report on 1000+.
``make fdir-gate`` runs the fixed slice ``--first-seed 1000 --count 6 --max-cost 1.5e4 --orbits 1``
and, with ``--check``, exits 1 when a quality target of the slice fails (never on time):
no false alarm, every detected fault typed correctly >= ``--min-ident``, detection within 10
windows >= ``--min-detect``.

Usage: ``python bench/fdir_gate.py [--first-seed 1000] [--count 6] [--max-cost 1.5e4]
[--orbits 1] [--seeds S1,S2,...] [--workers 2] [--faults each|new|all|type[:mode][@ramp_s],...]
[--evidence full|task] [--claim-proofs share|geometry] [--drift-test trend|kinematic]
[--improved-test window|sequential]
[--nav-gm-sigma-m 0] [--nav-gm-tau-s 600] [--actuation-latency-ticks 0]
[--planning fixed|assigned|informative] [--recovery off|on|replan] [--check]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from swarm_fdir.app.options import scenario_override

DETECT_WINDOWS = 10


def _jobs(args: argparse.Namespace) -> list[dict]:

    from swarm_fdir.scenario import (
        FAULT_TYPES,
        apply_overrides,
        parse_scenario,
        scenario_to_dict,
    )
    from swarm_fdir.studies import suite

    if args.faults == "each":
        faults: tuple[str, ...] = ("none", *FAULT_TYPES)
    elif args.faults == "new":  # issue 36's classes, and an incipient nav bias
        faults = ("none", *suite.VARIANTS, "nav_sensor@1200")
    elif args.faults == "all":  # every type and issue 36's classes
        faults = ("none", *FAULT_TYPES, *suite.VARIANTS, "nav_sensor@1200")
    else:
        faults = tuple(args.faults.split(","))
    jobs = []
    seeds = (
        [int(x) for x in args.seeds.split(",")]
        if args.seeds
        else suite.seeds_within(
            args.first_seed, args.count, args.max_cost, duration_orbits=args.orbits
        )
    )
    for seed in seeds:
        for fault in faults:
            base = fault.partition("~")[0].partition("@")[0].partition(":")[0]
            c = suite.case(seed, base, duration_orbits=args.orbits)
            doc = suite.scenario_doc(c)
            if fault != base:
                doc = suite.with_variant(doc, fault)
            if args.evidence != "full":  # issue 36's switches (None: the scenario's default)
                doc = apply_overrides(doc, {"fdir.evidence": args.evidence})
            if args.claim_proofs is not None:
                doc = apply_overrides(doc, {"fdir.claim_proofs": args.claim_proofs})
            if args.drift_test is not None:
                doc = apply_overrides(doc, {"fdir.drift_test": args.drift_test})
            if args.improved_test is not None:
                doc = apply_overrides(doc, {"fdir.improved_test": args.improved_test})
            if args.nav_gm_sigma_m > 0:  # time-correlated navigation error, healthy noise
                doc = apply_overrides(
                    doc,
                    {
                        "sensor.nav_gm_sigma_m": args.nav_gm_sigma_m,
                        "sensor.nav_gm_tau_s": args.nav_gm_tau_s,
                    },
                )
            if args.planning != "fixed":  # issue 33: FDIR with the orbit assignment on
                doc = apply_overrides(doc, planning_overrides(doc, args.planning))
            # issue 34: the R of FDIR on the suite (on is the default of every scenario)
            doc = apply_overrides(doc, recovery_overrides(args.recovery))
            if args.actuation_latency_ticks:  # in each case's own ticks (dt_s varies)
                lag_s = args.actuation_latency_ticks * doc["time"]["dt_s"]
                doc = apply_overrides(doc, {"sensor.actuation_latency_s": lag_s})
            if getattr(args, "set", None):  # --set KEY=VALUE: every case, after the flags
                doc = apply_overrides(doc, dict(args.set))
            s = parse_scenario(doc, base_dir=Path("."))
            jobs.append(
                {
                    "key": f"case{seed}-{fault}",
                    "scenario": scenario_to_dict(s),
                    "mode": "in-process",
                    "run_id": "gate",
                    "out_dir": None,
                    "case": seed,
                    "fault": fault,
                    "origin_s": origin_s(s),
                }
            )
    return jobs


def planning_overrides(doc: dict, pros: str) -> dict:
    """``[planning]`` of a suite case with the orbit assignment on: ``pros`` and a safe set that
    the case's own PROs satisfy (the suite's meshes and PROs span 1-15 m, where the default
    10 m separation and +5 m keep-out leave no safe orbit): keep-out and separation at 85 % of
    the own PROs' smallest range and pairwise distance over a period, less a margin of 10 %
    of them (at most the default 2 m) that the planner keeps beyond the checked bounds."""
    from swarm_fdir.planning.family import period_grid_s, pro_positions_grid_m
    from swarm_fdir.planning.safe_set import min_pairwise_separation_m
    from swarm_fdir.scenario import parse_scenario

    s = parse_scenario(doc, base_dir=Path("."))
    n = s.orbit.mean_motion_rad_s
    pos = pro_positions_grid_m(tuple(s.agents.pros), n, period_grid_s(n))
    r = float(np.linalg.norm(pos, axis=2).min())
    sep = min_pairwise_separation_m(pos)
    off = ~np.eye(len(pos), dtype=bool)
    d = float(sep[off].min()) if off.any() else r
    margin = min(2.0, 0.1 * r, 0.1 * d)
    return {
        "planning.pros": pros,
        "planning.keep_out_m": max(0.01, 0.85 * r - margin),
        "planning.min_separation_m": max(0.0, 0.85 * d - margin),
        "planning.margin_m": margin,
    }


def recovery_overrides(mode: str) -> dict:
    """``[recovery]`` of a suite case (issue 34): ``on`` (every scenario's default) applies each
    identified type's policy with the passivation's safe-set check; ``replan`` also re-plans the
    others around a lost, re-tasked or quarantined agent; ``no-detours``: ``on`` without the
    collision-avoidance detours (``recovery.avoid_collisions``); ``off``: detection only
    (docs/fdir.md, "Recovery")."""
    if mode == "off":
        return {"recovery.enabled": False}
    keys: dict = {"recovery.enabled": True, "recovery.check_passivation": True}
    if mode == "replan":
        keys["recovery.replan"] = True
    if mode == "no-detours":
        keys["recovery.avoid_collisions"] = False
    return keys


def origin_s(s) -> float | None:
    """Where the detection clock starts for a faulty scenario: the first report window whose
    report the ground could receive (``studies.minfault.detection_origin_s``: the plan puts the
    faulty agent within the comm radius of the ground at the window's report tick); ``None``
    for a fault-free run or when that never happens before the run ends."""
    from swarm_fdir.inspection.orbits import pro_state_lvlh
    from swarm_fdir.studies import minfault

    if not s.faults:
        return None
    from swarm_fdir.wire.worldcache import world_for

    f = s.faults[0]
    # the PROs flown (assigned PROs with ``--planning assigned``; with ``informative`` the
    # scenario's, an approximation during and after the insertion)
    pros = world_for(s.public()).pros if s.planning.pros == "assigned" else s.agents.pros
    pro, n = pros[f.agent], s.orbit.mean_motion_rad_s

    def in_range(t: float) -> bool:  # the ground antenna is at the target (comms.ground_position)
        return bool(math.hypot(*pro_state_lvlh(pro, n, t)[:3]) <= s.comms.radius_m)

    return minfault.detection_origin_s(
        f.start_s, s.fdir.report_interval_s, in_range, s.time.duration_s
    )


def run_one(job: dict) -> dict:
    """One in-process run, kept as a campaign keeps it."""
    from swarm_fdir.app.campaign import execute_run

    result = execute_run(job)
    return {**result, "case": job["case"], "fault": job["fault"]}


def _typed_in_time(r: dict, fault: dict, origin: float) -> bool:
    """Whether ``fault``'s agent had an alarm of its type within ``DETECT_WINDOWS`` windows."""
    alarms = r["alarms"].get(str(fault["agent"]), [])
    if not alarms or alarms[0]["t_s"] < fault["start_s"]:
        return False
    windows = max(0.0, alarms[0]["t_s"] - origin) / r["report_interval_s"]
    return windows <= DETECT_WINDOWS and alarms[0]["type"] == fault["type"]


def upper95(events: int, trials: float) -> float:
    """One-sided 95 % upper bound of a rate with ``events`` in ``trials`` (0 events: 1-0.05^(1/n))."""
    if trials <= 0:
        return math.nan
    if events == 0:
        return 1.0 - 0.05 ** (1.0 / trials)
    from scipy.stats import beta

    return float(beta.ppf(0.95, events + 1, trials - events))


def score(results: list[dict]) -> dict:
    """False alarms per agent-orbit, detection within 10 windows, delays, identification."""
    from swarm_fdir.studies.scoring import outcome

    fa = 0
    in_faulty = 0
    agent_orbits = 0.0
    per_type: dict[str, dict[str, int]] = {}
    per_drop: dict[str, dict[str, int]] = {}  # the detection targets by link loss
    delays: list[float] = []
    delay_by: dict[str, list[float]] = {}  # per type or variant (a ramp's detection time)
    failed = [r["key"] for r in results if r["status"] != "ok"]
    false_runs = []
    for r in results:
        if r["status"] != "ok":
            continue
        n_agents = len(r["scenario_agents"]) if "scenario_agents" in r else r["n_agents"]
        o = outcome(r)
        healthy = n_agents - len({f["agent"] for f in r["faults"]})
        agent_orbits += healthy * r["orbits"]
        fa += o.false_alarms
        if r["faults"]:
            in_faulty += o.false_alarms  # healthy agents of a faulty run (or before the start)
        if o.false_alarms:
            false_runs.append(r["key"])
        # counted from the first window whose report the ground could receive (the issue's
        # clock); a fault the ground could not hear of before the run ended is not scored
        if r["faults"] and r.get("origin_s") is not None:
            origin = r["origin_s"]
            t = r["faults"][0]["type"]
            variant = str(r.get("fault", t))  # a type, or one of suite.VARIANTS (issue 36)
            d = per_type.setdefault(variant, {"runs": 0, "detected": 0, "typed": 0})
            b = per_drop.setdefault(
                "drop <= 0.3" if r.get("drop", 0.0) <= 0.3 else "drop > 0.3",
                {"runs": 0, "detected": 0},
            )
            d["runs"] += 1
            b["runs"] += 1
            t_alarm = r["faults"][0]["start_s"] + (o.delay_s or 0.0)
            windows = max(0.0, t_alarm - origin) / r["report_interval_s"]
            if o.detected and windows <= DETECT_WINDOWS:
                d["detected"] += 1
                b["detected"] += 1
                d["typed"] += o.identified == t
                if len(r["faults"]) > 1:  # colluding liars: every one of them typed in time
                    d["all_typed"] = d.get("all_typed", 0) + all(
                        _typed_in_time(r, f, origin) for f in r["faults"]
                    )
                delay_by[variant] = [*delay_by.get(variant, []), round(windows, 2)]
                delays.append(windows)
            ramp_s = float(r["faults"][0].get("ramp_s") or 0.0)
            if ramp_s > 0.0:  # an incipient fault: also scored from its reaching nominal
                # (the "nominal-magnitude" clock; before it the fault is smaller)
                nominal_s = max(origin, r["faults"][0]["start_s"] + ramp_s)
                after = max(0.0, t_alarm - nominal_s) / r["report_interval_s"]
                d["detected_at_nominal"] = d.get("detected_at_nominal", 0) + bool(
                    o.detected and after <= DETECT_WINDOWS
                )
                d["typed_at_nominal"] = d.get("typed_at_nominal", 0) + bool(
                    o.detected and after <= DETECT_WINDOWS and o.identified == t
                )
    # the safe set of planned runs only (``--planning``): a fixed PRO table is not held to the
    # planner's safe set (the suite's PROs pass 1-15 m from small targets), its counts say so
    missions = [
        m
        for r in results
        if r["status"] == "ok" and (m := r.get("mission")) and m.get("pros") not in (None, "fixed")
    ]
    runs = sum(d["runs"] for d in per_type.values())
    det = sum(d["detected"] for d in per_type.values())
    typed = sum(d["typed"] for d in per_type.values())
    delays.sort()
    return {
        "failed_runs": failed,
        "false_alarms": fa,
        "false_alarm_runs": false_runs,
        "false_alarms_in_faulty_runs": in_faulty,
        "healthy_agent_orbits": agent_orbits,
        "false_alarm_upper95_per_agent_orbit": upper95(fa, agent_orbits),
        "faulty_runs": runs,
        "detected_within_10": det,
        "detection_rate": det / runs if runs else math.nan,
        "identification_accuracy": typed / det if det else math.nan,
        "median_delay_windows": delays[len(delays) // 2] if delays else math.nan,
        "p95_delay_windows": delays[min(len(delays) - 1, int(0.95 * len(delays)))]
        if delays
        else math.nan,
        "per_type": per_type,
        "delay_windows_per_type": delay_by,
        "per_drop": per_drop,
        "lowest_type_identification": min(
            (d["typed"] / d["detected"] for d in per_type.values() if d["detected"]),
            default=math.nan,
        ),
        # the safe set in the truth (issue 33's target: zero across the suite, planning on)
        "safe_set_violations": sum(m.get("safe_set_violations") or 0 for m in missions)
        if missions
        else None,
        # of those, the ones that started once an agent in them had an alarm (recovery's share)
        "safe_set_violations_after_alarm": sum(
            m.get("safe_set_violations_after_alarm") or 0 for m in missions
        )
        if missions
        else None,
        "min_separation_m": min(
            (m["min_separation_m"] for m in missions if m.get("min_separation_m") is not None),
            default=math.nan,
        ),
        "delta_v_total_mps": sum(m.get("delta_v_total_mps") or 0.0 for m in missions),
    }


def main() -> int:
    """Run the slice, print the scores, check the targets with ``--check``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--first-seed", type=int, default=1000)
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--max-cost", type=float, default=1.5e4)
    ap.add_argument(
        "--seeds", default="", help="these case seeds (comma-separated) instead of --first-seed"
    )
    ap.add_argument("--orbits", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--faults", default="each")
    ap.add_argument("--min-detect", type=float, default=0.8)
    ap.add_argument("--min-ident", type=float, default=0.8)
    ap.add_argument("--json", type=Path, default=None, help="write the results and scores here")
    ap.add_argument(
        "--actuation-latency-ticks",
        type=int,
        default=0,
        help="every case with [sensor] actuation_latency_s = this many of its ticks (default 0)",
    )
    ap.add_argument("--evidence", choices=("full", "task"), default="full")
    ap.add_argument(
        "--claim-proofs", choices=("share", "geometry"), default=None, help="(the scenario's)"
    )
    ap.add_argument(
        "--drift-test", choices=("trend", "kinematic"), default=None, help="(the scenario's)"
    )
    ap.add_argument(
        "--improved-test", choices=("window", "sequential"), default=None, help="(the scenario's)"
    )
    ap.add_argument("--nav-gm-sigma-m", type=float, default=0.0, help="sensor.nav_gm_sigma_m")
    ap.add_argument("--nav-gm-tau-s", type=float, default=600.0, help="sensor.nav_gm_tau_s")
    ap.add_argument(
        "--planning",
        choices=("fixed", "assigned", "informative"),
        default="fixed",
        help="[planning] pros of every case (issue 33: FDIR with the orbit assignment on)",
    )
    ap.add_argument(
        "--recovery",
        choices=("off", "on", "replan", "no-detours"),
        default="on",
        help="[recovery] of every case (on: the scenario default; no-detours: on without "
        "collision avoidance; issue 34's bench/recovery_suite.py pairs two such runs)",
    )
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        type=scenario_override,
        metavar="KEY=VALUE",
        help="a scenario key of every case, in file units (as fdir run --set), e.g. "
        "sensor.nav_noise_m=0.6 for a noisier-sensor slice; repeatable, applied last",
    )
    ap.add_argument("--check", action="store_true", help="exit 1 when a target fails")
    args = ap.parse_args()
    t0 = time.monotonic()
    jobs = _jobs(args)
    n_agents = {j["key"]: j["scenario"]["agents"]["count"] for j in jobs}
    drop = {j["key"]: j["scenario"]["comms"]["drop_probability"] for j in jobs}
    origin = {j["key"]: j["origin_s"] for j in jobs}
    print(f"{len(jobs)} runs ({args.count} cases from seed {args.first_seed})", flush=True)
    from swarm_fdir.app.process import die_with_parent  # workers end with this process

    with ProcessPoolExecutor(
        max_workers=args.workers, initializer=die_with_parent, initargs=(os.getpid(),)
    ) as pool:
        results = []
        for r in pool.map(run_one, jobs):
            r["n_agents"], r["drop"] = n_agents[r["key"]], drop[r["key"]]
            r["origin_s"] = origin[r["key"]]
            results.append(r)
            alarms = {a: [x["type"] for x in v] for a, v in r.get("alarms", {}).items() if v}
            print(f"  {r['key']}: {r['status']} {r['wall_s']:.0f} s alarms {alarms}", flush=True)
    s = score(results)
    s["wall_s"] = time.monotonic() - t0
    print(json.dumps(s, indent=1, default=str))
    if args.json:
        args.json.write_text(json.dumps({"scores": s, "results": results}, default=str))
    if not args.check:
        return 0
    problems = []
    if s["failed_runs"]:
        problems.append(f"failed runs {s['failed_runs']}")
    if s["false_alarms"]:
        problems.append(f"{s['false_alarms']} false alarms in {s['false_alarm_runs']}")
    if args.min_detect > 0 and not s["detection_rate"] >= args.min_detect:
        problems.append(f"detection {s['detection_rate']:.2f} < {args.min_detect}")
    if args.min_ident > 0 and not s["identification_accuracy"] >= args.min_ident:
        problems.append(f"identification {s['identification_accuracy']:.2f} < {args.min_ident}")
    for p in problems:
        print("fdir-gate FAILED:", p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
