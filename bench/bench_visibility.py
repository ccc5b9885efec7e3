"""Visibility-kernel benchmark: rays per second against the embree limit, in the same run.

For M POIs on the built-in target and 5 cameras on the default PROs (boresights at the target
centre, the worst case: most POIs are in the cone), over 200 poses along one orbit:

* **kernel**: ``VisibilityModel.query`` -- range, incidence and cone culling (vectorised), then one
  embree occlusion call for the survivors of every camera -- timed per call (median over poses); ``R`` is the number
  of rays it actually cast;
* **embree limit**: the same number ``R`` of random rays through trimesh's
  ``mesh.ray.intersects_any`` (the embree-backed ray engine), and through the raw embree scene
  (``VisibilityModel.cast_rays_any``, no trimesh wrapper), timed the same way.

Printed: kernel time per call, rays cast per call, kernel rays/s, the limit rays/s, and the fraction
of the limit the kernel reaches (``t_limit(R) / t_kernel``; it can exceed 100 % because culling
decides most pairs without a ray), plus camera-POI pairs decided per second, and the fraction
against trimesh on the kernel's *own* rays of one pose (POI -> camera segments).

Usage: ``python bench/bench_visibility.py [--pois 1000 4000 16000] [--poses 200]``.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from swarm_fdir.inspection.orbits import (  # noqa: E402
    default_pros,
    mean_motion_rad_s,
    orbital_period_s,
    pro_state_lvlh,
)
from swarm_fdir.inspection.target import builtin_satellite, sample_pois  # noqa: E402
from swarm_fdir.inspection.visibility import CameraModel, VisibilityModel  # noqa: E402


def _median_time(fn, repeats: int) -> float:  # noqa: ANN001
    """Median wall time of ``fn()`` over ``repeats`` calls (after one warm-up call)."""
    fn()
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return float(np.median(samples))


def measure(n_pois: int, n_poses: int, n_cameras: int = 5) -> dict[str, float]:
    """Kernel and limit figures for ``n_pois`` POIs (see the module docstring)."""
    mesh = builtin_satellite()
    pois = sample_pois(mesh, n_pois, np.random.default_rng(0))
    camera = CameraModel(
        fov_half_angle_rad=math.radians(10), max_range_m=250.0, max_incidence_rad=math.radians(75)
    )
    vis = VisibilityModel(mesh, pois, camera)
    n = mean_motion_rad_s(500e3)
    pros = default_pros(n_cameras)
    cast = [0]
    occluded = vis._occluded  # count (and keep) the rays the kernel casts
    last: list[tuple[np.ndarray, np.ndarray]] = []

    def counting(cam_pos_m: np.ndarray, poi_idx: np.ndarray) -> np.ndarray:
        cast[0] += len(poi_idx)
        last[:] = [(cam_pos_m, poi_idx)]
        return occluded(cam_pos_m, poi_idx)

    vis._occluded = counting  # type: ignore[method-assign]
    poses = []
    for t in np.linspace(0.0, orbital_period_s(n), n_poses, endpoint=False):
        pos = np.array([pro_state_lvlh(p, n, t)[:3] for p in pros])
        poses.append((pos, -pos / np.linalg.norm(pos, axis=1, keepdims=True)))
    kernel_s, rays = [], []
    for pos, bore in poses:
        vis.query(pos, bore)  # warm-up for this pose
        cast[0] = 0
        t0 = time.perf_counter()
        vis.query(pos, bore)
        kernel_s.append(time.perf_counter() - t0)
        rays.append(cast[0])
    t_kernel = float(np.median(kernel_s))
    r = int(round(np.mean(rays)))
    rng = np.random.default_rng(1)
    origins = rng.normal(size=(r, 3)) * 50.0
    dirs = rng.normal(size=(r, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces)
    assert "embree" in type(tm.ray).__module__, "trimesh is not using embree"
    t_trimesh = _median_time(lambda: tm.ray.intersects_any(origins, dirs), 50)
    t_raw = _median_time(lambda: vis.cast_rays_any(origins, dirs), 50)
    # the kernel's own rays of the last pose (POI -> camera), through the same two engines
    cam_pos_m, poi_idx = last[0]
    own_o = vis._origin_m[poi_idx]
    own_d = cam_pos_m - own_o
    own_d /= np.linalg.norm(own_d, axis=1, keepdims=True)
    own_n = len(poi_idx)
    t_own_trimesh = _median_time(lambda: tm.ray.intersects_any(own_o, own_d), 50)
    t_own_kernel = _median_time(lambda: vis.query(*poses[-1]), 50)
    pairs = n_cameras * n_pois
    return {
        "pois": n_pois,
        "cameras": n_cameras,
        "kernel_ms": 1e3 * t_kernel,
        "rays_per_call": r,
        "kernel_rays_per_s": r / t_kernel,
        "trimesh_limit_rays_per_s": r / t_trimesh,
        "raw_limit_rays_per_s": r / t_raw,
        "fraction_of_trimesh_limit": t_trimesh / t_kernel,
        "fraction_of_raw_limit": t_raw / t_kernel,
        "pairs_per_s": pairs / t_kernel,
        "own_rays": own_n,
        "own_fraction_of_trimesh": t_own_trimesh / t_own_kernel,
    }


def main() -> None:
    """Run the benchmark and print its figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pois", type=int, nargs="+", default=[1000, 4000, 16000])
    ap.add_argument("--poses", type=int, default=200)
    args = ap.parse_args()
    print(
        f"visibility kernel vs embree: {platform.machine()}, {platform.python_version()}, "
        f"trimesh {trimesh.__version__}, 5 cameras, boresights at the target centre"
    )
    print(
        f"{'POIs':>6} {'kernel ms':>9} {'rays':>6} {'kernel Mray/s':>13} {'trimesh Mray/s':>14} "
        f"{'raw Mray/s':>10} {'of trimesh':>10} {'of raw':>7} {'M pairs/s':>9} {'own rays':>8}"
    )
    for m in args.pois:
        row = measure(m, args.poses)
        print(
            f"{m:>6} {row['kernel_ms']:>9.3f} {row['rays_per_call']:>6} "
            f"{row['kernel_rays_per_s'] / 1e6:>13.2f} {row['trimesh_limit_rays_per_s'] / 1e6:>14.2f} "
            f"{row['raw_limit_rays_per_s'] / 1e6:>10.2f} {row['fraction_of_trimesh_limit']:>10.0%} "
            f"{row['fraction_of_raw_limit']:>7.0%} {row['pairs_per_s'] / 1e6:>9.2f} "
            f"{row['own_fraction_of_trimesh']:>8.0%}"
        )
    print(
        "of trimesh / of raw: the kernel's rays/s over the limit's on as many random rays "
        "(trimesh mesh.ray.intersects_any / the raw embree scene); own rays: the same fraction "
        "against trimesh on the kernel's own rays of one pose"
    )


if __name__ == "__main__":
    main()
