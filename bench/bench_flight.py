"""Benchmark of flying the plan (issue 33, item 4; docs/planning.md, "Flying the plan").

For each geometry: the scenario's fixed PROs; the informative PROs flown (``[planning] pros =
"informative"``, from the scenario's PROs, execution errors at their defaults), with the
assignment's two objectives (``objective = "horizon"``: H at the horizon, ``"time"``: the
predicted time to complete); the assigned PROs (``pros = "assigned"``, ``objective = "time"``:
the orbit assignment before the run, the swarm deployed on them at t = 0 like the fixed and
random sets, so the comparison is between PRO sets alone); and the best of ``--random`` random
safe PRO sets (fixed, drawn from the planning package's safe candidate generator, pairwise at
least the minimum separation apart), each a full in-process run; the metric is the mission
block's ``time_to_complete_s`` where the runs complete, else the final true ``H``. Also: the fuel spent, the safe-set violations in the truth, the alarms raised (every
run is fault-free: any alarm is a false one) and a figure of the true H over time.

Tuned on ``scenarios/short.toml`` (the planning parameters below), reported on the others.

With ``--truth-top K`` all ``--random`` sets are ranked by the assignment's predictor (time to
complete, then final H, flown from t = 0 on a 10 s grid) and only the best K are run in the truth
(on the default geometry the predictor's ranking of 20 sets matched the truth's, each predicted
time within 10 s of the truth's: docs/planning.md).

Usage: ``python bench/bench_flight.py [--random 20] [--truth-top K] [--out DIR] [--only NAME]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.app.outputs import build_summary, merge_events
from swarm_fdir.inspection.orbits import default_pros
from swarm_fdir.planning.family import candidate_pros, period_grid_s, pro_positions_grid_m
from swarm_fdir.planning.safe_set import min_pairwise_separation_m
from swarm_fdir.scenario import PlanningConfig, load_scenario
from swarm_fdir.scenario.views import keep_out_radius_m
from swarm_fdir.wire.worldcache import world_for

ROOT = Path(__file__).resolve().parents[1]
# tuned on short.toml (300 s; there with a 0.04-orbit insertion from t = 30 s): fuel weight
# 3e-4 H0 per m/s (0: 4.0 m/s, 1e-3: H no better than half-way, 3e-3: nobody moves)
PLANNING = {
    "pros": "informative",
    "plan_start_s": 60.0,
    "transfer_orbits": 0.1,
    "fuel_weight": 3e-4,
}
# the orbit assignment before the run (not tuned: the objective's and the scenario's defaults)
ASSIGNED = {"pros": "assigned", "objective": "time"}


def geometries(tmp: Path, duration_orbits: float):
    """(name, scenario) of every geometry benchmarked."""
    base = load_scenario(ROOT / "scenarios" / "default.toml")
    n = base.orbit.mean_motion_rad_s
    period = 2 * np.pi / n
    dur = round(duration_orbits * period)

    def shaped(s, count=None, mesh=None, max_range=None, name=""):
        if count is not None:
            s = dataclasses.replace(
                s,
                agents=dataclasses.replace(s.agents, count=count, pros=tuple(default_pros(count))),
            )
        if mesh is not None:
            s = dataclasses.replace(s, target=dataclasses.replace(s.target, mesh=mesh))
        if max_range is not None:
            s = dataclasses.replace(s, sensor=dataclasses.replace(s.sensor, max_range_m=max_range))
        s = dataclasses.replace(s, time=dataclasses.replace(s.time, duration_s=float(dur)))
        return dataclasses.replace(s, name=name)

    import trimesh

    box = tmp / "box.stl"
    trimesh.creation.box(extents=(8.0, 5.0, 4.0)).export(box)
    short = load_scenario(ROOT / "scenarios" / "short.toml")
    return [
        ("short (tuning)", short),  # the tuning scenario
        ("default", shaped(base, name="default")),
        ("3 agents", shaped(base, count=3, name="n3")),
        ("8 agents", shaped(base, count=8, name="n8")),
        ("12 agents", shaped(base, count=12, name="n12")),
        ("own mesh (box 8x5x4 m)", shaped(base, mesh=str(box), name="box")),
        ("camera reach 120 m", shaped(base, max_range=120.0, name="reach120")),
    ]


def run(s, out: Path) -> dict:
    """One in-process run: its mission block, alarms and the true H series."""
    t = time.perf_counter()
    result = run_in_process(s, out)
    events = merge_events(out, s.agents.count)
    summary = build_summary(out, s, "bench", wall_time_s=0.0, mode="in_process")
    m = summary["mission"]
    return {
        "metric_t": m["time_to_complete_s"],
        "h_final": m["h_final_truth"],
        "dv": m["delta_v_total_mps"],
        "violations": m["safe_set_violations"],
        "min_sep": m["min_separation_m"],
        "alarms": sum(e["kind"] == "alarm_raised" for e in events),
        "wall_s": time.perf_counter() - t,
        "h_series": result.cores["sim"].mission.h_series,
    }


def random_sets(s, count: int, seed: int) -> list[tuple]:
    """``count`` random safe PRO sets for ``s`` (module doc)."""
    world = world_for(s.public())
    n = world.n_rad_s
    keep = keep_out_radius_m(s, world)
    pool = candidate_pros(200, n, seed=seed, keep_out_radius_m=keep, reach_m=s.sensor.max_range_m)
    sep = min_pairwise_separation_m(pro_positions_grid_m(pool, n, period_grid_s(n)))
    rng = np.random.default_rng(seed)
    out: list[tuple] = []
    while len(out) < count:
        pick = rng.choice(len(pool), size=s.agents.count, replace=False)
        if all(sep[a, b] >= s.planning.min_separation_m for a in pick for b in pick if a != b):
            out.append(tuple(pool[i] for i in pick))
    return out


def predicted_key(s, pros: tuple) -> tuple[float, float]:
    """(predicted time to complete or inf, predicted final H) of ``pros`` flown from t = 0 over
    the run, by the assignment's predictor on a 10 s grid (``planning.mission``)."""
    from swarm_fdir.planning.mission import predicted_completion_s, predicted_h
    from swarm_fdir.scenario.views import planning_options, target_model

    world = world_for(s.public())
    options = dataclasses.replace(
        planning_options(s, world), horizon_s=s.time.duration_s, grid_step_s=10.0
    )
    tm = target_model(s, world)
    t = predicted_completion_s(tm, s.target.prior_variance, pros, options)
    return (np.inf if t is None else t, predicted_h(tm, s.target.prior_variance, pros, options))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--random", type=int, default=20)
    ap.add_argument(
        "--orbits", type=float, default=0.5, help="run length of the default-based geometries"
    )
    ap.add_argument("--only", default=None)
    ap.add_argument(
        "--truth-top",
        type=int,
        default=0,
        help="run only the K random sets the predictor ranks best (0: run all)",
    )
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-flight-"))
    rows = []
    for name, s in geometries(tmp, args.orbits):
        if args.only and not any(part in name for part in args.only.split(",")):
            continue
        fixed = run(s, tmp / f"{s.name}-fixed")
        informed_s = dataclasses.replace(
            s, planning=PlanningConfig(**PLANNING, objective="horizon")
        )
        informed = run(informed_s, tmp / f"{s.name}-informative")
        timed_s = dataclasses.replace(s, planning=PlanningConfig(**PLANNING, objective="time"))
        timed = run(timed_s, tmp / f"{s.name}-informative-time")
        assigned_s = dataclasses.replace(s, planning=PlanningConfig(**ASSIGNED))
        assigned = run(assigned_s, tmp / f"{s.name}-assigned")
        rand = []
        sets = random_sets(s, args.random, seed=1000)
        if args.truth_top:  # only the best-predicted sets are run (the predictor's rank)
            order = sorted(range(len(sets)), key=lambda j: predicted_key(s, sets[j]))
            sets = [sets[j] for j in order[: args.truth_top]]
        for j, pros in enumerate(sets):
            rs = dataclasses.replace(s, agents=dataclasses.replace(s.agents, pros=pros))
            rand.append(run(rs, tmp / f"{s.name}-random{j}"))
        best = min(rand, key=lambda r: (r["metric_t"] or np.inf, r["h_final"])) if rand else None
        row = {
            "geometry": name,
            "fixed": fixed,
            "informative": informed,
            "informative_time": timed,
            "assigned": assigned,
            "best_random": best,
        }
        row["random_alarms"] = sum(r["alarms"] for r in rand)
        row["random_violations"] = sum(r["violations"] for r in rand)
        rows.append(row)

        def fmt(r):
            t = "never" if r["metric_t"] is None else f"{r['metric_t']:.0f} s"
            return f"t_complete {t:>7}  H_final {r['h_final']:8.3f}  dv {r['dv']:.3f} m/s  viol {r['violations']}  alarms {r['alarms']}"

        print(f"== {name} ({s.agents.count} agents, {s.time.duration_s:.0f} s)", flush=True)
        print(f"   fixed        {fmt(fixed)}")
        print(f"   informative  {fmt(informed)}  (flown, objective horizon)")
        print(f"   informative  {fmt(timed)}  (flown, objective time)")
        print(f"   assigned     {fmt(assigned)}  (deployed at t = 0, objective time)")
        if best:
            print(
                f"   best random  {fmt(best)}  (of {len(rand)}; their alarms {row['random_alarms']}, violations {row['random_violations']})",
                flush=True,
            )
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "bench_flight.json").write_text(json.dumps(rows, indent=1, default=float))
        figure(rows, args.out / "h_over_time.png")


def figure(rows: list[dict], path: Path) -> None:
    """True H over time, fixed vs informative PROs (and the best random set), per geometry."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(rows), figsize=(4 * len(rows), 3.2), squeeze=False)
    for ax, row in zip(axes[0], rows, strict=True):
        for key, style in (
            ("fixed", "-"),
            ("informative", "-"),
            ("informative_time", "-"),
            ("assigned", "-"),
            ("best_random", ":"),
        ):
            r = row[key]
            if r and r["h_series"]:
                t, h = zip(*r["h_series"], strict=True)
                ax.semilogy(t, h, style, label=key.replace("_", " "))
        ax.set_title(row["geometry"], fontsize=9)
        ax.set_xlabel("t [s]")
    axes[0][0].set_ylabel("true H")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
