"""Scaling benchmark: cost per tick and peak memory against the number of agents N and of POIs M.

Runs the default scenario as separate processes over Zenoh (``fdir run --no-viz``), cut to
``--duration`` seconds of sim time, for N in ``--agents`` at M = 1,000 and for M in ``--pois`` at
N = 5 (agents on ``default_pros(N)`` orbits when N differs from the file's 5). Prints per run: wall
time per tick, real-time factor, total CPU seconds, peak RSS per process kind; then the fitted
exponent ``b`` of ``wall per tick ~ N^b`` and ``~ M^b`` (least squares in log-log). Wall time is
the sim's stepping loop (``wall_loop_s``: process start-up and output merging excluded; ``start s``
is the rest of the command's wall time). ``--extra`` adds N:M points (default the issue's 20:4000).

Usage: ``python bench/bench_scaling.py [--duration 600] [--agents 2,5,10,20]
[--pois 250,1000,4000,16000] [--in-process]``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarm_fdir.studies.campaign import to_toml  # noqa: E402


def scenario_file(tmp: Path, n_agents: int, n_pois: int, duration_s: float) -> Path:
    """The default scenario with N agents, M POIs and the given duration, as a TOML file."""
    doc = tomllib.loads((ROOT / "scenarios" / "default.toml").read_text())
    doc["target"]["mesh"] = "builtin:satellite"
    doc["target"]["n_pois"] = n_pois
    doc["time"].pop("duration_orbits", None)
    doc["time"]["duration_s"] = duration_s
    if n_agents != len(doc["agents"].get("pro", [])):
        doc["agents"] = {"count": n_agents}
    doc.pop("faults", None)
    path = tmp / f"scaling_n{n_agents}_m{n_pois}.toml"
    path.write_text(to_toml(doc))
    return path


def run(path: Path, out: Path, in_process: bool, per_process: int = 1) -> dict:
    """One ``fdir run`` (``per_process`` agents to an agent process); its summary plus the
    measured wall time."""
    cmd = [sys.executable, "-m", "swarm_fdir", "run", str(path), "--out", str(out), "--quiet"]
    cmd += ["--no-viz"] + (["--in-process"] if in_process else [])
    if per_process > 1:
        cmd += ["--agents-per-process", str(per_process)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{path.name}: fdir run failed:\n{proc.stderr[-1500:]}")
    summary = json.loads((out / "summary.json").read_text())
    summary["bench_wall_s"] = wall
    return summary


def peak_rss(summary: dict) -> str:
    """Peak RSS by process kind (MB): sim, comms, ground, the largest agent."""
    rss = summary.get("wall_process_max_rss_mb", {})
    if not rss:
        return "n/a (in-process)"
    agents = [v for k, v in rss.items() if k.startswith("agent-")]
    return (
        f"sim {rss.get('sim', 0):.0f}, comms {rss.get('comms', 0):.0f}, "
        f"ground {rss.get('ground', 0):.0f}, agent max {max(agents, default=0):.0f}"
    )


def fit_exponent(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of log(y) against log(x)."""
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def main() -> None:
    """Run the sweep and print its table and exponents."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="sim seconds per run")
    ap.add_argument("--agents", default="2,5,10,20")
    ap.add_argument("--pois", default="250,1000,4000,16000")
    ap.add_argument("--extra", default="20:4000", help="more N:M points (the issue's N=20, M=4000)")
    ap.add_argument("--in-process", action="store_true", help="in-process runs instead")
    ap.add_argument(
        "--agents-per-process",
        type=int,
        default=1,
        metavar="K",
        help="K agents to an agent process (fdir run --agents-per-process; default 1)",
    )
    args = ap.parse_args()
    agents = [int(x) for x in args.agents.split(",")]
    pois = [int(x) for x in args.pois.split(",")]
    print(f"machine: {platform.machine()}, {platform.python_version()}, {platform.platform()}")
    mode = "in-process" if args.in_process else "processes over Zenoh"
    if not args.in_process and args.agents_per_process > 1:
        mode += f", {args.agents_per_process} agents per agent process"
    print(f"mode: {mode}; {args.duration:.0f} s of sim time per run, 1 s ticks, --no-viz")
    print(
        f"{'N':>3} {'M':>6} {'ms/tick':>8} {'x real':>7} {'start s':>7} {'CPU s':>7}  peak RSS [MB]"
    )
    per_tick: dict[tuple[int, int], float] = {}
    configs = [(n, 1000) for n in agents] + [(5, m) for m in pois]
    configs += [tuple(int(v) for v in x.split(":")) for x in args.extra.split(",") if x]
    seen = set()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for n, m in configs:
            if (n, m) in seen:
                continue
            seen.add((n, m))
            summary = run(
                scenario_file(tmp, n, m, args.duration),
                tmp / f"out_{n}_{m}",
                args.in_process,
                args.agents_per_process,
            )
            ticks = max(summary["ticks"], 1)
            wall = summary.get("wall_loop_s") or summary["wall_time_s"]  # start-up excluded
            per_tick[(n, m)] = wall / ticks
            cpu = sum(summary.get("wall_process_cpu_s", {}).values()) or math.nan
            print(
                f"{n:>3} {m:>6} {1e3 * wall / ticks:8.2f} {summary['sim_time_s'] / wall:7.0f} "
                f"{summary['bench_wall_s'] - wall:7.1f} {cpu:7.1f}  {peak_rss(summary)}",
                flush=True,
            )
    b_n = fit_exponent([float(n) for n in agents], [per_tick[(n, 1000)] for n in agents])
    b_m = fit_exponent([float(m) for m in pois], [per_tick[(5, m)] for m in pois])
    print(f"fitted exponent of wall time per tick: N^{b_n:.2f} (M = 1000), M^{b_m:.2f} (N = 5)")


if __name__ == "__main__":
    main()
