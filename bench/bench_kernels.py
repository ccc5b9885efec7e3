"""Compiled camera kernels (numba) against the numpy forms: issue 38's decision, measured.

On the default scenario's target (its POIs and normals), for ``--cameras`` cameras (5: the
sim's truth and the ground's shadows per tick; 30: the ground's visibility band), times the
range/incidence/cone screen of ``inspection.visibility`` two ways -- its numpy forms (a dozen
array calls, each its own pass over the (C, M) grid) and three numba kernels doing the same
arithmetic in one pass (``KERNELS`` below: element by element in numpy's order, the per-camera
dot products formed by numpy since ``einsum("ck,ck->c")`` does not sum in order, so the bits are
the same -- checked) -- and what the kernels cost a process: CPU and peak RSS (``VmHWM``) of a
fresh interpreter that imports numpy and scipy, then numba, then loads the kernels with an empty
numba cache (compiling) and with a warm one. Times are the thread's CPU time, minimum over
``--repeat`` rounds (a shared machine).

numba is not a dependency of the project (docs/performance.md, "Issue 38": the kernels were
built, bit-identical, and dropped for the memory they cost every process); to run this:
``pip install numba==0.68.1`` into the venv, then ``python bench/bench_kernels.py [--cameras 5]``.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import swarm_fdir
from swarm_fdir.wire.worldcache import world_for

KERNELS = '''
from __future__ import annotations

import math

import numba
import numpy as np

# inputs read-only (a writable array converts; decoded messages hold read-only views), outputs
# writable; all C-contiguous
_F1 = numba.types.Array(numba.float64, 1, "C", readonly=True)
_F2 = numba.types.Array(numba.float64, 2, "C", readonly=True)
_F3 = numba.types.Array(numba.float64, 3, "C", readonly=True)
_OUT_F2 = numba.float64[:, ::1]
_OUT_B2 = numba.boolean[:, ::1]
_OUT_B3 = numba.boolean[:, :, ::1]


@numba.njit(numba.void(_F2, _F1, _F2, _F1, _OUT_F2), cache=True, nogil=True)
def _ranges(
    pos: np.ndarray, cam_sq: np.ndarray, pos_t: np.ndarray, pos_sq: np.ndarray, out: np.ndarray
) -> None:
    """``out[c, m] = |s_m - c_c|`` as ``sqrt(max((|s|^2 - 2 c.s) + |c|^2, 0))``."""
    for c in range(pos.shape[0]):
        p0, p1, p2, cc = pos[c, 0], pos[c, 1], pos[c, 2], cam_sq[c]
        for m in range(pos_t.shape[1]):
            e = (p0 * pos_t[0, m] + p1 * pos_t[1, m]) + p2 * pos_t[2, m]
            r2 = (pos_sq[m] - 2.0 * e) + cc
            out[c, m] = math.sqrt(r2 if r2 >= 0.0 else 0.0)


@numba.njit(
    numba.void(_F2, _F2, _F2, _F1, numba.float64, numba.float64, _OUT_B2), cache=True, nogil=True
)
def _screen(
    pos: np.ndarray,
    range_m: np.ndarray,
    normal_t: np.ndarray,
    normal_dot_pos: np.ndarray,
    max_range_m: float,
    cos_inc: float,
    out: np.ndarray,
) -> None:
    """``out[c, m]``: in range and facing within the incidence limit (tests 1 and 3)."""
    for c in range(pos.shape[0]):
        p0, p1, p2 = pos[c, 0], pos[c, 1], pos[c, 2]
        for m in range(normal_t.shape[1]):
            r = range_m[c, m]
            safe = r if r >= 1e-12 else 1e-12
            facing = ((p0 * normal_t[0, m] + p1 * normal_t[1, m]) + p2 * normal_t[2, m]) - (
                normal_dot_pos[m]
            )
            out[c, m] = r <= max_range_m and facing >= cos_inc * safe and facing > 0.0


@numba.njit(numba.void(_F3, _F2, _F2, _F2, numba.float64, _OUT_B3), cache=True, nogil=True)
def _cones(
    axes: np.ndarray,
    axis_dot_pos: np.ndarray,
    pos_t: np.ndarray,
    range_m: np.ndarray,
    cos_fov: float,
    out: np.ndarray,
) -> None:
    """``out[c, a, m]``: POI m in the cone of camera c's unit boresight ``axes[c, a]`` (test 2:
    ``b.s - b.c >= cos(fov) max(|s - c|, 1e-12)``)."""
    for c in range(axes.shape[0]):
        for a in range(axes.shape[1]):
            b0, b1, b2, bc = axes[c, a, 0], axes[c, a, 1], axes[c, a, 2], axis_dot_pos[c, a]
            for m in range(pos_t.shape[1]):
                r = range_m[c, m]
                safe = r if r >= 1e-12 else 1e-12
                along = ((b0 * pos_t[0, m] + b1 * pos_t[1, m]) + b2 * pos_t[2, m]) - bc
                out[c, a, m] = along >= cos_fov * safe


def ranges(
    pos: np.ndarray, cam_sq: np.ndarray, pos_t: np.ndarray, pos_sq: np.ndarray
) -> np.ndarray:
    """(C, M) camera-POI distances [m] from (C, 3) camera positions, their (C,) ``|c|^2``, the
    (3, M) POI positions and their (M,) ``|s|^2``."""
    out = np.empty((pos.shape[0], pos_t.shape[1]))
    _ranges(pos, cam_sq, pos_t, pos_sq, out)
    return out


def screen(
    pos: np.ndarray,
    range_m: np.ndarray,
    normal_t: np.ndarray,
    normal_dot_pos: np.ndarray,
    max_range_m: float,
    cos_inc: float,
) -> np.ndarray:
    """(C, M) bool: in range and facing the camera within the incidence limit."""
    out = np.empty(range_m.shape, dtype=np.bool_)
    _screen(pos, range_m, normal_t, normal_dot_pos, max_range_m, cos_inc, out)
    return out


def cones(
    axes: np.ndarray,
    axis_dot_pos: np.ndarray,
    pos_t: np.ndarray,
    range_m: np.ndarray,
    cos_fov: float,
) -> np.ndarray:
    """(C, A, M) bool: the cone test of A unit boresights (C, A, 3) per camera, with their
    (C, A) ``b.c`` and the cameras' (C, M) ranges."""
    out = np.empty(axes.shape[:2] + (pos_t.shape[1],), dtype=np.bool_)
    _cones(axes, axis_dot_pos, pos_t, range_m, cos_fov, out)
    return out
'''
"""The kernel module (written to a temporary directory and imported from there)."""


def load_kernels(directory: Path):
    """Write ``KERNELS`` to ``directory/camera_kernels.py`` and import it (numba caches beside it)."""
    (directory / "camera_kernels.py").write_text(KERNELS)
    sys.path.insert(0, str(directory))
    return importlib.import_module("camera_kernels")


def numpy_screen(model, pos: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The numpy forms of ``VisibilityModel.query``'s tests 1-3 (range, incidence, cone)."""
    range_sq = model._pos_sq - 2.0 * np.einsum("ck,km->cm", pos, model._pos_t)
    range_sq += np.einsum("ck,ck->c", pos, pos)[:, None]
    range_m = np.sqrt(np.maximum(range_sq, 0.0, out=range_sq), out=range_sq)
    safe = np.maximum(range_m, 1e-12)
    facing = np.einsum("ck,km->cm", pos, model._normal_t)
    facing -= model._normal_dot_pos
    candidate = range_m <= model.camera.max_range_m
    candidate &= facing >= model._cos_inc * safe
    candidate &= facing > 0
    along = np.einsum("ck,km->cm", axis, model._pos_t)
    along -= np.einsum("ck,ck->c", axis, pos)[:, None]
    candidate &= along >= model._cos_fov * safe
    return candidate, range_m


def kernel_screen(k, model, pos: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same with the kernels of module ``k``."""
    range_m = k.ranges(pos, np.einsum("ck,ck->c", pos, pos), model._pos_t, model._pos_sq)
    candidate = k.screen(
        pos,
        range_m,
        model._normal_t,
        model._normal_dot_pos,
        model.camera.max_range_m,
        model._cos_inc,
    )
    dots = np.einsum("ck,ck->c", axis, pos)[:, None]
    candidate &= k.cones(axis[:, None, :], dots, model._pos_t, range_m, model._cos_fov)[:, 0, :]
    return candidate, range_m


def best_us(fn, repeat: int, number: int = 200) -> float:
    """Minimum over ``repeat`` rounds of the thread CPU time per call [us]."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.thread_time()
        for _ in range(number):
            fn()
        best = min(best, (time.thread_time() - t0) / number)
    return best * 1e6


def fresh(statement: str, env: dict[str, str]) -> tuple[float, float]:
    """``(CPU s, peak RSS MiB)`` of a fresh interpreter running ``statement``."""
    probe = (
        f"{statement}; import sys; "
        "sys.stdout.write([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0])"
    )
    before = os.times()
    out = subprocess.run(
        [sys.executable, "-c", probe], check=True, env=env, capture_output=True, text=True
    ).stdout
    after = os.times()
    cpu = (after.children_user - before.children_user) + (
        after.children_system - before.children_system
    )
    return cpu, int(out.split()[1]) / 1024.0


def main() -> None:
    """Print the per-call times, the bit check and the start-up costs."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="scenarios/default.toml")
    ap.add_argument("--cameras", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    try:
        import numba  # noqa: F401 - only to say what is missing
    except ImportError:
        raise SystemExit("numba is not installed: pip install numba==0.68.1 (module doc)") from None
    world = world_for(swarm_fdir.load_scenario(args.scenario))
    model = world.visibility
    plan = world.planned_positions_lvlh_m(0.0)
    spread = 1.0 + 1e-3 * np.arange(args.cameras)[:, None]  # distinct cameras past N
    pos = np.ascontiguousarray(np.resize(plan, (args.cameras, 3)) * spread)
    axis = -pos / np.linalg.norm(pos, axis=1, keepdims=True)
    with tempfile.TemporaryDirectory() as tmp:
        k = load_kernels(Path(tmp))
        a, b = numpy_screen(model, pos, axis), kernel_screen(k, model, pos, axis)
        same = np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        print(f"C = {args.cameras} cameras, M = {model.pois.count} POIs; same bits: {same}")
        t_np = best_us(lambda: numpy_screen(model, pos, axis), args.repeat)
        t_nb = best_us(lambda: kernel_screen(k, model, pos, axis), args.repeat)
        print(f"numpy forms {t_np:8.1f} us per call")
        print(f"kernels     {t_nb:8.1f} us per call   ({t_np / t_nb:.1f}x)")
        base = "import numpy, scipy"
        load = f"{base}; import sys; sys.path.insert(0, {tmp!r}); import camera_kernels"
        rows = [
            ("numpy + scipy", base, os.environ),
            ("+ import numba", f"{base}; import numba", os.environ),
        ]
        with tempfile.TemporaryDirectory() as cache:
            cold = dict(os.environ, NUMBA_CACHE_DIR=cache)
            rows += [("+ kernels, empty cache", load, cold), ("+ kernels, warm cache", load, cold)]
            print(f"{'fresh interpreter':24s} {'CPU s':>6s} {'VmHWM MiB':>10s}")
            for label, statement, env in rows:
                cpu, rss = fresh(statement, dict(env))
                print(f"{label:24s} {cpu:6.2f} {rss:10.0f}")


if __name__ == "__main__":
    main()
