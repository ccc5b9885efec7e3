"""The 3-vector helpers give the numpy expressions they replace bit for bit (results must not change
with how a 3-vector's norm, dot product or slew is computed); the BLAS-backed ones (``np.dot``,
``np.linalg.norm`` of a (3,) vector) bit for bit where this CPU's BLAS kernel sums in order,
within 2 ulp of the terms where it fuses (``_blas_sums_in_order``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.inspection.pointing import (
    angle_between_one,
    angle_between_rad,
    slew_one,
    slew_towards,
)
from swarm_fdir.inspection.vectors import (
    as_vec,
    clip_unit,
    dot_blas,
    dot_einsum,
    norm,
    row_norms,
)
from swarm_fdir.wire.linkmodel import _link_distances_m


def _vectors(n: int, seed: int, *, unit: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3, 6, size=(n, 1))
    return v / np.linalg.norm(v, axis=1, keepdims=True) if unit else v


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def _blas_sums_in_order() -> bool:
    """Whether this CPU's BLAS ``ddot`` of 3-vectors is the plain ``(x0 y0 + x1 y1) + x2 y2``.

    OpenBLAS picks its kernel at run time per CPU (``DYNAMIC_ARCH``); some kernels fuse the
    multiply-adds and round differently (seen on 2026-12-21's VM: 1 ulp on a third of the
    vectors), so ``np.dot`` and ``np.linalg.norm`` of a (3,) vector are bit-for-bit the
    helpers' on some CPUs and within an ulp on others. The helpers (and so every core) are
    deterministic on each; the shipped digests' reference level is what holds across CPUs.
    """
    a, b = _vectors(500, 11), _vectors(500, 12)
    return all(
        float(np.dot(p, q)) == (p[0] * q[0] + p[1] * q[1]) + p[2] * q[2]
        for p, q in zip(a, b, strict=True)
    )


BLAS_IN_ORDER = _blas_sums_in_order()


def _as_blas(a: float, b: float, scale: float | None = None) -> bool:
    """``a == b`` where this CPU's BLAS sums in order, else within 2 ulp of ``scale`` (the sum
    of the magnitudes of the terms; default the values': ``_blas_sums_in_order``)."""
    if BLAS_IN_ORDER:
        return a == b
    return abs(a - b) <= 2 * math.ulp(scale if scale is not None else max(abs(a), abs(b)))


def test_row_norms_equal_linalg_norm_bit_for_bit() -> None:
    for seed in range(4):
        v = _vectors(2000, seed)
        assert np.array_equal(row_norms(v), np.linalg.norm(v, axis=1))
    assert row_norms(np.zeros((0, 3))).shape == (0,)


def test_norm_and_dots_equal_numpy_bit_for_bit() -> None:
    a, b = _vectors(5000, 1), _vectors(5000, 2)
    rows = np.einsum("ck,ck->c", a, b)
    for k in range(len(a)):
        x, y = as_vec(a[k]), as_vec(b[k])
        assert _as_blas(norm(x), float(np.linalg.norm(a[k])))
        terms = float(np.abs(a[k] * b[k]).sum())
        assert _as_blas(dot_blas(x, y), float(np.dot(a[k], b[k])), terms)
        assert dot_einsum(x, y) == float(np.einsum("k,k->", a[k], b[k])) == rows[k]
    # the two dot products do differ: which one a call replaces matters
    assert any(
        dot_blas(as_vec(p), as_vec(q)) != dot_einsum(as_vec(p), as_vec(q))
        for p, q in zip(a, b, strict=True)
    )


@pytest.mark.parametrize("x", [-2.0, -1.0, -0.3, 0.0, 0.7, 1.0, 1.0 + 1e-16, 3.0, math.nan])
def test_clip_unit_equals_np_clip(x: float) -> None:
    assert _same(clip_unit(x), float(np.clip(x, -1.0, 1.0)))


def test_slew_and_angle_of_one_pair_equal_the_array_versions() -> None:
    cur, cmd = _vectors(4000, 3, unit=True), _vectors(4000, 4, unit=True)
    cmd[:1000] = cur[:1000] + 1e-3 * cmd[:1000]  # within the limit: the command itself
    cmd[:1000] /= np.linalg.norm(cmd[:1000], axis=1, keepdims=True)
    slowed = 0
    for max_rad in (0.01, 0.05):
        expected = slew_towards(cur, cmd, max_rad)
        for k in range(len(cur)):
            got = slew_one(as_vec(cur[k]), as_vec(cmd[k]), max_rad)
            assert got is not None and np.array_equal(np.array(got), expected[k])
            slowed += got != as_vec(cmd[k])
            one = slew_towards(cur[k], cmd[k], max_rad)[0]
            assert angle_between_one(as_vec(one), got) == float(angle_between_rad(one, expected[k]))
    assert slowed > 4000  # both branches were exercised
    assert slew_one((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), 0.01) is None  # antiparallel: fallback


def test_link_distances_equal_linalg_norm_per_link() -> None:
    """Every link's distance is ``linalg.norm`` of its ends' difference, ``inf`` for a lost end."""
    pos = _vectors(7, 5)
    nodes = tuple(f"n{i}" for i in range(7))
    pairs = [(a, b) for a in range(7) for b in range(7) if a != b]
    src, dst = np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])
    got = _link_distances_m({n: pos[i] for i, n in enumerate(nodes)}, nodes, src, dst)
    for (a, b), d in zip(pairs, got.tolist(), strict=True):
        assert _as_blas(d, float(np.linalg.norm(pos[a] - pos[b])))
    lost = _link_distances_m({n: pos[i] for i, n in enumerate(nodes) if i != 3}, nodes, src, dst)
    assert all((d == math.inf) == (3 in pair) for pair, d in zip(pairs, lost.tolist(), strict=True))
    assert _link_distances_m({}, (), src[:0], dst[:0]).size == 0
