"""Co-simulation benchmark: the default scenario as separate processes over Zenoh, and the same
scenario in-process without Zenoh, in one run of this script.

Prints wall time and real-time factor of both, and their ratio (the messaging overhead), plus the
same for the recording switched off (the cost of Rerun logging). Optionally per-process profiles
(``--profile DIR``: one more, untimed run with every node under cProfile, a top-5 summary
per node), and CPU seconds and peak RSS per process.

Usage: ``python bench/bench_cosim.py [--scenario scenarios/default.toml] [--no-viz-too]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(scenario: Path, out: Path, *extra: str, env: dict | None = None) -> dict:
    """Run ``fdir run`` and return its summary (raises if it failed)."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarm_fdir.app.cli",
            "run",
            str(scenario),
            "--out",
            str(out),
            "--quiet",
            *extra,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    summary = json.loads((out / "summary.json").read_text())
    summary["outer_wall_s"] = time.perf_counter() - t0
    return summary


def main() -> None:
    """Run and print the figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "default.toml")
    ap.add_argument("--no-viz-too", action="store_true", help="also time both runs without Rerun")
    ap.add_argument("--profile", type=Path, default=None, help="per-process cProfile output dir")
    ap.add_argument(
        "--agents-per-process",
        type=int,
        default=1,
        metavar="K",
        help="also time the processes run with K agents to an agent process",
    )
    args = ap.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        variants = [("processes", ()), ("in-process", ("--in-process",))]
        if args.no_viz_too:
            variants += [
                ("processes, no viz", ("--no-viz",)),
                ("in-process, no viz", ("--in-process", "--no-viz")),
            ]
        if args.agents_per_process > 1:
            k = str(args.agents_per_process)
            variants.append((f"processes, {k} agents each", ("--agents-per-process", k)))
        for name, extra in variants:
            s = run(args.scenario, Path(tmp) / name.replace(" ", "_").replace(",", ""), *extra)
            rows.append((name, s))
        if args.profile:  # a separate run: cProfile slows the nodes, so it is not timed above
            env = {**os.environ, "FDIR_PROFILE_DIR": str(args.profile)}
            run(args.scenario, Path(tmp) / "profiled", "--no-viz", env=env)
    sim_s = rows[0][1]["sim_time_s"]
    for name, s in rows:
        print(
            f"{name:20s}: {s['wall_time_s']:7.1f} s wall ({s['outer_wall_s']:.1f} s with start-up), "
            f"{sim_s / s['wall_time_s']:6.0f}x real time, {s['ticks']} ticks"
        )
    for name, s in rows:
        cpu = s.get("wall_process_cpu_s", {})
        rss = s.get("wall_process_max_rss_mb", {})
        if cpu and not name.startswith("in-process"):
            per = ", ".join(f"{k} {v:.1f}" for k, v in cpu.items())
            print(f"CPU s per process ({name}): {per}; total {sum(cpu.values()):.1f}")
            print(f"peak RSS MB ({name}): " + ", ".join(f"{k} {v:.0f}" for k, v in rss.items()))
    print(
        f"messaging overhead (processes / in-process): {rows[0][1]['wall_time_s'] / rows[1][1]['wall_time_s']:.2f}x"
    )
    for name, s in rows:
        if "agents each" in name:
            print(
                f"messaging overhead ({name} / in-process): "
                f"{s['wall_time_s'] / rows[1][1]['wall_time_s']:.2f}x"
            )
    if args.no_viz_too:
        print(
            f"recording overhead, processes: {rows[0][1]['wall_time_s'] / rows[2][1]['wall_time_s']:.2f}x; "
            f"in-process: {rows[1][1]['wall_time_s'] / rows[3][1]['wall_time_s']:.2f}x"
        )
    if args.profile:
        for prof in sorted(args.profile.glob("*.prof")):
            stats = pstats.Stats(str(prof))
            total = stats.total_tt
            print(f"-- {prof.stem}: {total:.1f} s profiled")
            stats.sort_stats("tottime").print_stats(5)


if __name__ == "__main__":
    main()
