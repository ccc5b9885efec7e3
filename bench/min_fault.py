"""The smallest fault the detector sees (issue 14, item 8): detection within 10 report windows vs
fault size, per fault type and drop probability, on the default scenario cut to the question.

Each run: ``scenarios/default.toml`` (5 agents, J2 truth, its own threshold rule) with
``--pois`` POIs, one fault on an agent drawn from the seed, starting at a report tick drawn from
the seed in [``--warmup``, ``--warmup`` + 6) report windows (after the thresholds are armed),
and the run ending ``DETECT_WINDOWS + 1`` windows after the detection origin -- the first window
whose report the ground could receive (the plan puts the agent within the comm radius). The
agent and start depend on the seed only, so every size and drop of one seed is the same case
(common random numbers: the curves compare like with like). The scenario seed is the seed too
(navigation noise, link drops, fault draws).

Sizes are fractions of the nominal magnitude (``swarm_fdir.scenario.NOMINAL_MAGNITUDE``):
additive types scale it, multiplier types (``inspection_sensor``, ``spurious_report``) scale its
excess over 1 (fraction 0.1 of 4x is 1.3x); ``transmitter_loss`` has no magnitude and is sized
by its outage length in report windows (``--tx-windows``; 12 outlasts the measurement).

Per point: detection rate with a Wilson 95 % interval, the 90 % crossing interpolated in log
size (:func:`swarm_fdir.studies.minfault.crossing`), false alarms (healthy agents, and the faulty
one before its fault) per healthy agent-orbit. Results are appended to ``--out`` (JSONL) one run
at a time; a rerun skips the runs done (resumable), and ``--report`` only prints the table and
draws the figure from what is there.

Usage: ``python bench/min_fault.py [--seeds 6] [--workers 1] [--budget-min 50] [--out F.jsonl]
[--figure docs/img/min_fault.png] [--report]``.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
import typing
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

from swarm_fdir.scenario.faults import (
    FAULT_BY_NAME,
    INSPECTION_SENSOR,
    NAV_SENSOR,
    ORBIT_ACTUATOR,
    POINTING_ACTUATOR,
    SPURIOUS_REPORT,
    Sizing,
)
from swarm_fdir.scenario.model import FaultType

ROOT = Path(__file__).resolve().parents[1]
LADDER = (
    0.0005,
    0.001,
    0.002,
    0.0035,
    0.006,
    0.01,
    0.02,
    0.035,
    0.06,
    0.1,
    0.2,
    0.35,
    0.6,
    1.0,
    1.5,
    2.5,
    4.0,
)
"""Sizes, fractions of nominal (steps of ~1.7x, log-uniform)."""
START = {
    # the first size of each ladder, ~3 steps below the crossing the documented thresholds
    # predict (docs/fdir.md: velocity 1.6e-3 m/s, pointing 0.024 deg, |log sensor| 0.19,
    # position 1.5 m, H_m 0.5): chosen before any run, from the thresholds, not from results
    ORBIT_ACTUATOR.name: 0.001,
    POINTING_ACTUATOR.name: 0.0005,
    INSPECTION_SENSOR.name: 0.02,
    NAV_SENSOR.name: 0.035,
    SPURIOUS_REPORT.name: 0.06,
}
END = {SPURIOUS_REPORT.name: 4.0}  # beyond nominal (1.5x) only for the type known to be missed at 1
TX_WINDOWS = "1,2,4,8,12"
TYPES = typing.get_args(FaultType)  # every fault type, in the scenario model's order
CASE_TAG = 0x31F4  # the seed's agent and start stream


def _sized_by_outage(t: str) -> bool:
    """Whether type ``t`` is sized by its outage in report windows, not by a magnitude."""
    return FAULT_BY_NAME[t].sizing is Sizing.DURATION


def _case(seed: int, n_agents: int, warmup: int) -> tuple[int, int]:
    """(faulty agent, start report tick) of one seed."""
    import numpy as np

    rng = np.random.default_rng(np.random.SeedSequence([CASE_TAG, seed]))
    return int(rng.integers(0, n_agents)), warmup + int(rng.integers(0, 6))


def build_job(args: argparse.Namespace, fault_type: str, size: float, drop: float, seed: int):
    """The scenario of one grid run, its key and its detection origin."""
    from swarm_fdir import load_scenario, override
    from swarm_fdir.inspection.orbits import pro_state_lvlh
    from swarm_fdir.scenario import NOMINAL_MAGNITUDE, FaultSpec, scenario_to_dict
    from swarm_fdir.studies import minfault

    s = load_scenario(args.scenario, seed=seed, overrides={"target.n_pois": args.pois})
    interval = s.fdir.report_interval_s
    agent, tick = _case(seed, s.agents.count, args.warmup)
    start = tick * interval
    n, radius, pro = s.orbit.mean_motion_rad_s, s.comms.radius_m, s.agents.pros[agent]

    def in_range(t: float) -> bool:
        return bool(math.hypot(*pro_state_lvlh(pro, n, t)[:3]) <= radius)

    origin = minfault.detection_origin_s(start, interval, in_range, start + s.orbit.period_s)
    if origin is None:
        raise RuntimeError(f"seed {seed}: agent {agent} never in range within an orbit")
    end = origin + (minfault.DETECT_WINDOWS + 1) * interval + 5 * s.time.dt_s
    fault = FaultSpec(
        agent=agent,
        type=fault_type,
        start_s=start,
        duration_s=minfault.outage_s(fault_type, size, interval),
        magnitude=minfault.magnitude(fault_type, size, NOMINAL_MAGNITUDE[fault_type]),
    )
    s = override(s, {"comms.drop_probability": drop, "time.duration_s": end, "faults": (fault,)})
    key = minfault.point_key(fault_type, size, drop, seed)
    job = {
        "key": key,
        "scenario": scenario_to_dict(s),
        "mode": "in-process",
        "run_id": "minfault",
        "out_dir": None,
    }
    meta = {
        "key": key,
        "type": fault_type,
        "size": size,
        "magnitude": fault.magnitude,
        "drop": drop,
        "seed": seed,
        "agent": agent,
        "start_s": start,
        "origin_s": origin,
        "end_s": end,
        "n_agents": s.agents.count,
    }
    return job, meta


def run_one(item: tuple[dict, dict]) -> dict:
    """One in-process run, scored (``swarm_fdir.studies.minfault.score_run``)."""
    from swarm_fdir.app.campaign import execute_run
    from swarm_fdir.studies.minfault import score_run

    job, meta = item
    cpu0 = time.process_time()
    result = execute_run(job)
    rec = {**meta, "status": result["status"], "error": result["error"]}
    rec["wall_s"] = result["wall_s"]
    rec["cpu_s"] = time.process_time() - cpu0
    if result["status"] == "ok":
        rec.update(score_run(result, meta["origin_s"], meta["n_agents"] - 1))
        rec["alarms"] = {a: v for a, v in result["alarms"].items() if v}
    return rec


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x]


def sizes_of(args: argparse.Namespace, t: str) -> list[float]:
    """The size ladder of one type (``--fractions`` overrides the per-type ladders)."""
    if _sized_by_outage(t):
        return _floats(args.tx_windows)
    if args.fractions:
        return _floats(args.fractions)
    return [f for f in LADDER if START[t] <= f <= END.get(t, 1.5)]


def grid(args: argparse.Namespace, records: list[dict]):
    """(type, size, drop, seed), seed-major and lazy: a partial grid covers every curve evenly.

    The first ``--full-seeds`` seeds climb each curve's ladder from its smallest size and stop
    once two consecutive sizes detected (``minfault.saturated``); later seeds run only the
    sizes still bracketing the 90 % crossing given every result so far
    (``minfault.active_sizes``, read when the curve comes up). Both assume detection grows with
    size; the table shows which sizes were run.
    """
    from swarm_fdir.studies import minfault

    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for t in args.types.split(","):
            for drop in _floats(args.drops):
                sizes = sizes_of(args, t)
                if seed >= args.first_seed + args.full_seeds:
                    for size in minfault.active_sizes(sizes, _counts(records, t, drop)):
                        yield (t, size, drop, seed)
                    continue
                for size in sizes:
                    mine = [r for r in records if r.get("seed") == seed]
                    if minfault.saturated(_counts(mine, t, drop)):
                        break
                    yield (t, size, drop, seed)


def _counts(records: list[dict], t: str, drop: float) -> dict[float, tuple[int, int]]:
    """size -> (detected, runs) of one curve so far."""
    counts: dict[float, tuple[int, int]] = {}
    for r in records:
        if r.get("status") == "ok" and r["type"] == t and float(r["drop"]) == drop:
            k, n = counts.get(float(r["size"]), (0, 0))
            counts[float(r["size"])] = (k + bool(r["detected"]), n + 1)
    return counts


def commit() -> str:
    """The worktree's commit (``-dirty`` when ground/, sim/ or agents/ differ from it)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "ground", "sim", "agents", "comms"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        ).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except OSError:
        return "unknown"


def run_grid(args: argparse.Namespace) -> None:
    """Run the pending points, appending each result; stop submitting after the budget."""
    from swarm_fdir.studies import minfault

    records = minfault.load_records(args.out)
    done_keys = {r["key"] for r in records if r.get("status") == "ok"}
    print(f"{len(done_keys)} runs done already; results -> {args.out}", flush=True)
    head, t0 = commit(), time.monotonic()
    deadline = t0 + args.budget_min * 60.0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        running: set = set()
        it = (p for p in grid(args, records) if minfault.point_key(*p) not in done_keys)
        done = 0
        while True:
            while len(running) < args.workers and time.monotonic() < deadline:
                p = next(it, None)
                if p is None:
                    break
                running.add(pool.submit(run_one, build_job(args, *p)))
            if not running:
                break
            finished, running = wait(running, return_when=FIRST_COMPLETED)
            for f in finished:
                rec = {**f.result(), "commit": head, "load1": os.getloadavg()[0]}
                minfault.record(args.out, rec)
                records.append(rec)
                done += 1
                print(
                    f"  [{done} {time.monotonic() - t0:.0f} s] {rec['key']}: "
                    f"{rec['status']} cpu {rec['cpu_s']:.0f} s detected {rec.get('detected')} "
                    f"delay {rec.get('delay_windows')} typed {rec.get('identified')} "
                    f"false {rec.get('false_alarm_list')}",
                    flush=True,
                )
    print(f"{done} runs in {time.monotonic() - t0:.0f} s wall", flush=True)


def table(records: list[dict], args: argparse.Namespace) -> list[str]:
    """The markdown tables: detection per size, the 90 % crossing, false alarms."""
    from swarm_fdir.scenario import NOMINAL_MAGNITUDE
    from swarm_fdir.studies import minfault

    pts = minfault.summarize(records)
    lines = []
    for t in args.types.split(","):
        sizes = sorted({k[2] for k in pts if k[0] == t})
        if not sizes:
            continue
        if _sized_by_outage(t):
            head = "column: outage in report windows"
        else:
            head = f"column: x nominal / magnitude in {_UNIT[t]}"
        lines += ["", f"**{t}** ({head}; cell: detected within 10 windows / runs)", ""]
        lines.append(
            "| drop | " + " | ".join(_header(t, s) for s in sizes) + " | 90 % at | typed right |"
        )
        lines.append("|---" * (len(sizes) + 3) + "|")
        for drop in sorted({k[1] for k in pts if k[0] == t}):
            row = [pts.get((t, drop, s)) for s in sizes]
            cells = [f"{p.detected}/{p.runs}" if p else "" for p in row]
            c = minfault.crossing(sizes, [p.rate if p else math.nan for p in row])
            text = c.text()
            if not _sized_by_outage(t) and c.kind == "interpolated":
                nominal = NOMINAL_MAGNITUDE[t]
                mag = minfault.magnitude(t, c.value, nominal)
                unit_mag = FAULT_BY_NAME[t].from_si(mag)
                text += f" ({unit_mag:.3g} {_UNIT[t]})"
            rs = [
                r
                for r in records
                if r.get("status") == "ok"
                and r["type"] == t
                and float(r["drop"]) == drop
                and r["detected"]
            ]
            typed = sum(r["identified"] == t for r in rs)
            lines.append(f"| {drop:g} | " + " | ".join(cells) + f" | {text} | {typed}/{len(rs)} |")
    ok = [r for r in records if r.get("status") == "ok"]
    fa = sum(int(r["false_alarms"]) for r in ok)
    orbits = sum(float(r["healthy_agent_orbits"]) for r in ok)
    failed = [r["key"] for r in records if r.get("status") != "ok"]
    lines += [
        "",
        f"{len(ok)} runs ok, {len(failed)} failed; false alarms {fa} over {orbits:.1f} healthy "
        f"agent-orbits ({fa / orbits if orbits else math.nan:.3f} per agent-orbit)",
    ]
    by_drop: dict[float, list[dict]] = {}
    for r in ok:
        by_drop.setdefault(float(r["drop"]), []).append(r)
    for drop, rs in sorted(by_drop.items()):
        f = sum(int(r["false_alarms"]) for r in rs)
        o = sum(float(r["healthy_agent_orbits"]) for r in rs)
        kinds = sorted({(x["type"]) for r in rs for x in r["false_alarm_list"]})
        lines.append(f"  drop {drop:g}: {f} false alarms / {o:.1f} agent-orbits {kinds}")
    cpu = [r["cpu_s"] for r in ok]
    if cpu:
        lines.append(
            f"cpu per run: median {sorted(cpu)[len(cpu) // 2]:.0f} s, total {sum(cpu):.0f} s"
        )
    return lines


def _header(t: str, size: float) -> str:
    """A size column's header: the fraction and the magnitude in the file's unit."""
    from swarm_fdir.scenario import NOMINAL_MAGNITUDE
    from swarm_fdir.studies import minfault

    if _sized_by_outage(t):
        return f"{size:g}"
    mag = minfault.magnitude(t, size, NOMINAL_MAGNITUDE[t])
    mag = FAULT_BY_NAME[t].from_si(mag)
    return f"{size:g}<br>{mag:.2g}"


_UNIT = {
    ORBIT_ACTUATOR.name: "m/s",
    POINTING_ACTUATOR.name: "deg",
    INSPECTION_SENSOR.name: "x variance",
    NAV_SENSOR.name: "m",
    SPURIOUS_REPORT.name: "x H",
}


def figure(records: list[dict], args: argparse.Namespace, path: Path) -> None:
    """Detection rate vs size, one panel per type, one line per drop, Wilson 95 % bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarm_fdir.scenario import NOMINAL_MAGNITUDE
    from swarm_fdir.studies import minfault

    pts = minfault.summarize(records)
    types = args.types.split(",")
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharey=True)
    for ax, t in zip(axes.flat, types, strict=False):
        for j, drop in enumerate(sorted({k[1] for k in pts if k[0] == t})):
            sizes = sorted(k[2] for k in pts if k[0] == t and k[1] == drop)
            p = [pts[(t, drop, s)] for s in sizes]
            xs = [s * (1 + 0.03 * (j - 1)) for s in sizes]  # offset the bars a little
            line = ax.errorbar(
                xs,
                [q.rate for q in p],
                yerr=[[q.rate - q.lo for q in p], [q.hi - q.rate for q in p]],
                marker="o",
                capsize=3,
                label=f"drop {drop:g} (n={min(q.runs for q in p)}-{max(q.runs for q in p)}/pt)",
            )
            c = minfault.crossing(sizes, [q.rate for q in p])
            if c.kind == "interpolated":
                color = line.lines[0].get_color()
                ax.axvline(c.value, color=color, ls=":", lw=1.2)
        ax.axhline(minfault.TARGET_RATE, color="grey", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_title(t)
        if _sized_by_outage(t):
            ax.set_xlabel("outage, report windows (60 s)")
        else:
            nominal = NOMINAL_MAGNITUDE[t]
            nominal = FAULT_BY_NAME[t].from_si(nominal)
            ax.axvline(1.0, color="k", lw=0.6)
            excess = " (of the excess over 1)" if t in minfault.MULTIPLIER_TYPES else ""
            ax.set_xlabel(f"x nominal{excess}; nominal = {nominal:g} {_UNIT[t]}")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="center right")
    for ax in axes[:, 0]:
        ax.set_ylabel("detected within 10 windows")
    fig.suptitle(
        f"Detection within 10 report windows vs fault size: default scenario, {args.pois} POIs, "
        "one fault on one agent; bars: Wilson 95 %; dotted: the 90 % crossing"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"figure -> {path}")


def main() -> int:
    """Run (or only report) the grid."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "default.toml")
    ap.add_argument("--types", default=",".join(TYPES))
    ap.add_argument("--fractions", default="", help="sizes for every type (default: ladders)")
    ap.add_argument("--tx-windows", default=TX_WINDOWS)
    ap.add_argument("--drops", default="0,0.3,0.5")
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--first-seed", type=int, default=100)
    ap.add_argument("--full-seeds", type=int, default=1, help="seeds run at every size")
    ap.add_argument("--pois", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=12, help="report windows before the fault")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--budget-min", type=float, default=50.0, help="stop submitting after this")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "data" / "min_fault.jsonl")
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--report", action="store_true", help="only print the table / draw")
    args = ap.parse_args()
    if not args.report:
        run_grid(args)
    from swarm_fdir.studies import minfault

    records = minfault.load_records(args.out)
    for line in table(records, args):
        print(line)
    if args.figure:
        figure(records, args, args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
