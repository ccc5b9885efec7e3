"""3-vector arithmetic in plain Python floats, bit for bit what the numpy expressions it replaces give.

On a 3-vector numpy's per-call cost (1-10 µs: dispatch, a 1-element array, the reduction set-up)
is 10-40x the arithmetic, and the model calls such expressions tens of times per agent and tick.
Each helper here performs the same IEEE operations in the same order as the numpy expression it
names, so results do not change; ``tests/test_vectors.py`` holds every one of them to its numpy
expression on random inputs (a numpy whose reductions summed in another order would fail there).

The orders, as numpy 2.x evaluates them on x86_64:

* ``np.dot(a, b)`` / ``np.linalg.norm(v)`` of (3,) float64 (BLAS ``ddot``, left to right):
  ``(a0 b0 + a1 b1) + a2 b2``;
* ``np.einsum("k,k->", a, b)`` and every ``einsum`` that sums over a last axis of 3 (its 2-lane
  inner loop): ``(a0 b0 + a2 b2) + a1 b1`` -- a different order, hence two dot products;
* ``np.linalg.norm(v, axis=-1)`` (``add.reduce`` of the squares, sequential below 8 terms):
  ``(x^2 + y^2) + z^2``.
"""

from __future__ import annotations

import math

import numpy as np

Vec = tuple[float, float, float]


def row_norms(v: np.ndarray) -> np.ndarray:
    """(R,) Euclidean norms of the rows of ``v`` (R, 3): ``np.linalg.norm(v, axis=1)`` bit for bit.

    ``linalg.norm`` squares and sums each row left to right, ``(x^2 + y^2) + z^2``; written out
    here it skips the general reduction's per-row set-up (2.5x faster at 400 rows).
    """
    sq = v * v
    return np.sqrt((sq[:, 0] + sq[:, 1]) + sq[:, 2])


def as_vec(v: np.ndarray | Vec) -> Vec:
    """A (3,) float64 array (or 3 floats) as a tuple of 3 Python floats (the same values)."""
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
    return (float(x), float(y), float(z))


def dot_blas(a: Vec, b: Vec) -> float:
    """``float(np.dot(a, b))`` of two (3,) float64 vectors: ``(a0 b0 + a1 b1) + a2 b2``."""
    return (a[0] * b[0] + a[1] * b[1]) + a[2] * b[2]


def norm(v: Vec) -> float:
    """``float(np.linalg.norm(v))`` of a (3,) float64 vector (``sqrt(v.dot(v))``)."""
    return math.sqrt((v[0] * v[0] + v[1] * v[1]) + v[2] * v[2])


def dot_einsum(a: Vec, b: Vec) -> float:
    """``float(np.einsum("k,k->", a, b))`` (also each row of ``einsum("ck,ck->c")``): numpy's
    einsum sums the 3 products as ``(a0 b0 + a2 b2) + a1 b1``."""
    return (a[0] * b[0] + a[2] * b[2]) + a[1] * b[1]


def clip_unit(x: float) -> float:
    """``np.clip(x, -1.0, 1.0)`` of one float (NaN stays NaN)."""
    if x < -1.0:
        return -1.0
    if x > 1.0:
        return 1.0
    return x
