"""Benchmark of station keeping against the J2 drift (issue 33, part 3; docs/planning.md,
"Station keeping").

For each geometry, two in-process runs in the J2 truth, without and with ``[planning]
station_keeping_s``: the largest distance of any agent's true position from its PRO in force
(sampled every 10 ticks), the corrections and their Δv (the mission block's
``station_keeping``), Δv per orbit, alarms (every run is fault-free: any alarm is a false one)
and safe-set violations in the truth. The tolerance is the documented default (half of
``[planning] margin_m``: 1 m), not tuned on any of these geometries; the tests' 0.3 m
tolerance was set on ``scenarios/short.toml``, which is not benchmarked here.

Usage: ``python bench/bench_station_keeping.py [--orbits 1.0] [--every-s 300] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from swarm_fdir.app.harness import InProcessRun
from swarm_fdir.app.outputs import build_summary, merge_events
from swarm_fdir.inspection.orbits import default_pros, pro_state_lvlh
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire import keys

ROOT = Path(__file__).resolve().parents[1]


def geometries(orbits: float):
    """(name, scenario) of every geometry benchmarked (200 POIs: the dynamics do not depend
    on them, the run time does)."""
    base = load_scenario(ROOT / "scenarios" / "default.toml")
    period = 2 * np.pi / base.orbit.mean_motion_rad_s
    dur = float(round(orbits * period))

    def shaped(s, name, count=None, **planning):
        if count is not None:
            s = dataclasses.replace(
                s,
                agents=dataclasses.replace(s.agents, count=count, pros=tuple(default_pros(count))),
            )
        return dataclasses.replace(
            s,
            name=name,
            target=dataclasses.replace(s.target, n_pois=200),
            time=dataclasses.replace(s.time, duration_s=dur),
            planning=dataclasses.replace(s.planning, **planning),
        )

    three = load_scenario(ROOT / "scenarios" / "stretched_three.toml")
    return [
        ("default, 5 agents", shaped(base, "default")),
        ("default PROs, 3 agents", shaped(base, "n3", count=3)),
        ("stretched_three", shaped(three, "three")),
        (
            "default, informative from a deployment train",
            shaped(
                base,
                "deploy",
                pros="informative",
                start="deployment",
                plan_start_s=60.0,
                transfer_orbits=0.05,
                fuel_weight=3e-4,
            ),
        ),
    ]


def run(s, out: Path) -> dict:
    """One in-process run: the deviation from the PROs in force, the mission block, alarms."""
    cores: dict = {}
    worst: list[float] = []
    after_insertion: list[float] = []  # informative runs: once the insertion is over
    second_half: list[float] = []

    def sample(k: int, n: int) -> None:
        if k % 10:
            return
        sim, ground = cores[keys.SIM], cores[keys.GROUND]
        if ground.keeper is not None:
            pros = ground.keeper.pros
        elif ground.plan is not None:
            pros = ground.plan.pros
        else:
            pros = ground.world.pros
        t = sim.truth.t_s
        truth = sim.truth.rel_states_lvlh()
        dev = max(
            float(np.linalg.norm(truth[a, :3] - pro_state_lvlh(p, ground.world.n_rad_s, t)[:3]))
            for a, p in enumerate(pros)
        )
        worst.append(dev)
        plan = ground.plan
        if plan is None or t > plan.plan_start_s + plan.mission.transfer_end_s:
            after_insertion.append(dev)
        if t > s.time.duration_s / 2:
            second_half.append(dev)

    wall = time.perf_counter()
    r = InProcessRun(s, prepare=cores.update)
    r.open_outputs(out, None)
    r.advance(progress=sample)
    r.finish()
    events = merge_events(out, s.agents.count)
    m = build_summary(out, s, "bench", wall_time_s=0.0, mode="in_process")["mission"]
    period = 2 * np.pi / s.orbit.mean_motion_rad_s
    sk = m.get("station_keeping") or {}
    dv = sk.get("delta_v_total_mps", 0.0)
    return {
        "max_dev_m": max(worst),
        "max_dev_on_pro_m": max(after_insertion) if after_insertion else None,
        "max_dev_second_half_m": max(second_half),
        "final_dev_m": worst[-1],
        "sk_corrections": int(sum(sk.get("adopted", []))),
        "sk_dv_mps": dv,
        "sk_dv_per_orbit_mps": dv / (s.time.duration_s / period),
        "dv_total_mps": m["delta_v_total_mps"],
        "alarms": sum(e["kind"] == "alarm_raised" for e in events),
        "violations": m["safe_set_violations"],
        "wall_s": time.perf_counter() - wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--orbits", type=float, default=1.0, help="run length [orbits]")
    ap.add_argument("--every-s", type=float, default=300.0, help="station_keeping_s")
    ap.add_argument("--only", default=None, help="one geometry (a substring of its name)")
    ap.add_argument("--out", type=Path, default=None, help="write the rows as JSON")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, s in geometries(args.orbits):
            if args.only and args.only not in name:
                continue
            row: dict = {"geometry": name}
            for tag, every in (("off", 0.0), ("on", args.every_s)):
                scn = dataclasses.replace(
                    s, planning=dataclasses.replace(s.planning, station_keeping_s=every)
                )
                row[tag] = run(scn, Path(tmp) / f"{s.name}_{tag}")
                print(name, tag, json.dumps(row[tag]), flush=True)
            rows.append(row)
    print()
    print(
        "| geometry | max deviation off / on [m] | after the insertion off / on [m] "
        "| second half off / on [m] | corrections | Δv per orbit [mm/s] | alarms off / on "
        "| violations off / on |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in rows:
        off, on = row["off"], row["on"]
        after = (
            f"{off['max_dev_on_pro_m']:.2f} / {on['max_dev_on_pro_m']:.2f}"
            if off["max_dev_on_pro_m"] is not None
            else "-"
        )
        print(
            f"| {row['geometry']} | {off['max_dev_m']:.2f} / {on['max_dev_m']:.2f} | {after} "
            f"| {off['max_dev_second_half_m']:.2f} / {on['max_dev_second_half_m']:.2f} "
            f"| {on['sk_corrections']} | {1000 * on['sk_dv_per_orbit_mps']:.2f} "
            f"| {off['alarms']} / {on['alarms']} | {off['violations']} / {on['violations']} |"
        )
    if args.out is not None:
        args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
