"""Benchmark of the pure model (issue: foundation).

Prints:
* visibility time per step and per camera per POI for 5 cameras x 2,000 POIs on the built-in
  target (cone + range + incidence culling, then one embree occlusion call for all cameras);
* the raw embree limit on the same number of rays (``cast_rays_any``) for comparison;
* the full in-process nominal model (5 observers on PROs, 2,000 POIs, 1 s steps, 2 orbits):
  wall time, per-step time and the real-time factor.

Usage: ``python bench/bench_model.py [--pois 2000] [--orbits 2]``.
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from swarm_fdir.inspection.orbits import (
    default_pros,
    mean_motion_rad_s,
    orbital_period_s,
    pro_state_lvlh,
)
from swarm_fdir.inspection.prediction import NominalSwarm
from swarm_fdir.inspection.target import builtin_satellite, sample_pois
from swarm_fdir.inspection.visibility import CameraModel, VisibilityModel
from swarm_fdir.inspection.world import World


def main() -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--pois", type=int, default=2000)
    ap.add_argument("--orbits", type=float, default=2.0)
    ap.add_argument("--cameras", type=int, default=5)
    args = ap.parse_args()
    print(
        f"machine: {platform.machine()} {platform.processor() or ''} python {platform.python_version()}"
    )
    mesh = builtin_satellite()
    pois = sample_pois(mesh, args.pois, np.random.default_rng(0))
    camera = CameraModel(
        fov_half_angle_rad=math.radians(10), max_range_m=250.0, max_incidence_rad=math.radians(75)
    )
    vis = VisibilityModel(mesh, pois, camera)
    n = mean_motion_rad_s(500e3)
    pros = default_pros(args.cameras)
    times = np.linspace(0, orbital_period_s(n), 200)
    samples, rays = [], 0
    for t in times:
        pos = np.array([pro_state_lvlh(p, n, t)[:3] for p in pros])
        bore = -pos / np.linalg.norm(pos, axis=1, keepdims=True)
        t0 = time.perf_counter()
        res = vis.query(pos, bore)
        samples.append(time.perf_counter() - t0)
        rays += int(res.visible.sum())
    step = float(np.median(samples))
    print(
        f"visibility {args.cameras} cameras x {args.pois} POIs: median {step * 1e3:.3f} ms/step, "
        f"{step / (args.cameras * args.pois) * 1e9:.1f} ns per camera per POI "
        f"(target < 3 ms/step); mean visible {rays / len(times):.0f}"
    )
    m = args.cameras * args.pois
    origins = np.random.default_rng(1).normal(size=(m, 3)) * 50
    dirs = -origins / np.linalg.norm(origins, axis=1, keepdims=True)
    t0 = time.perf_counter()
    for _ in range(20):
        vis.cast_rays_any(origins, dirs)
    raw = (time.perf_counter() - t0) / 20
    print(f"embree limit: {m} rays in {raw * 1e3:.3f} ms ({m / raw / 1e6:.1f} M rays/s)")

    world = World(
        mesh=mesh,
        pois=pois,
        camera=camera,
        visibility=vis,
        n_rad_s=n,
        pros=pros,
        ground_pos_lvlh_m=np.zeros(3),
    )
    steps = int(args.orbits * orbital_period_s(n))
    model = NominalSwarm(
        world,
        prior_variance=1.0,
        variance_coeff=1e-4,
        dt_s=1.0,
        slew_rate_rad_s=math.radians(3),
        consensus_every=300,
    )
    h0 = model.map.cost()
    t0 = time.perf_counter()
    for _ in range(steps):
        model.step()
    wall = time.perf_counter() - t0
    print(
        f"nominal model: {args.cameras} observers, {args.pois} POIs, {steps} x 1 s steps: "
        f"{wall:.2f} s wall, {wall / steps * 1e3:.3f} ms/step, {steps / wall:.0f}x real time; "
        f"H {h0:.1f} -> {model.map.cost():.3f}"
    )


if __name__ == "__main__":
    main()
