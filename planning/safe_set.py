"""The safe set ``P`` of the paper's Problem 1 (eq. "info_problem_constraints", "Safe Set") and its
checker (docs/planning.md "Safe set").

Three constraints on the observers' LVLH positions ``p_i(t)`` over the horizon:

- keep-out: ``|p_i(t)| >= keep_out_radius_m`` (a sphere around the target's bounding sphere);
- separation: ``|p_i(t) - p_j(t)| >= min_separation_m`` for every pair ``i < j``;
- reach: ``|p_i(t)| <= max_range_m`` (the camera's reach, ``[sensor] max_range_m``).

The checker works on sampled trajectories and reports each violated interval once, with its
start, end and worst sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class SafeSet:
    """The safe-set radii [m]."""

    keep_out_radius_m: float
    min_separation_m: float
    max_range_m: float

    def __post_init__(self) -> None:
        if not 0.0 <= self.keep_out_radius_m < self.max_range_m:
            raise ValueError(
                f"need 0 <= keep_out_radius_m ({self.keep_out_radius_m}) < max_range_m "
                f"({self.max_range_m})"
            )
        if self.min_separation_m < 0.0:
            raise ValueError(f"min_separation_m must be >= 0, got {self.min_separation_m}")


@dataclass(frozen=True, kw_only=True)
class Violation:
    """One interval of samples where a constraint is violated.

    Attributes:
        kind: ``"keep_out"``, ``"separation"`` or ``"range"``.
        agents: the agent (one index) or the pair (two indices).
        t_start_s, t_end_s: first and last violating sample time [s].
        t_worst_s: time of the worst sample [s].
        worst_m: the distance there [m] (range to the target, or the pair's separation).
        limit_m: the bound it breaks [m].
    """

    kind: str
    agents: tuple[int, ...]
    t_start_s: float
    t_end_s: float
    t_worst_s: float
    worst_m: float
    limit_m: float


def check_trajectories(pos_lvlh_m: np.ndarray, t_s: np.ndarray, safe: SafeSet) -> list[Violation]:
    """Every violation of ``safe`` by N sampled trajectories.

    Args:
        pos_lvlh_m: (N, T, 3) positions [m] at the (T,) times ``t_s`` [s].
        t_s: sample times [s], increasing.
        safe: the radii.

    Returns:
        The violated intervals: keep-out and reach per agent, then separation per pair.
    """
    pos = np.asarray(pos_lvlh_m, dtype=float)
    t = np.asarray(t_s, dtype=float)
    if pos.ndim != 3 or pos.shape[2] != 3 or pos.shape[1] != t.shape[0]:
        raise ValueError(f"pos_lvlh_m must be (N, T, 3) with T = len(t_s), got {pos.shape}")
    out: list[Violation] = []
    ranges = np.linalg.norm(pos, axis=2)
    for i in range(pos.shape[0]):
        out += _intervals(
            "keep_out",
            (i,),
            t,
            ranges[i],
            ranges[i] < safe.keep_out_radius_m,
            safe.keep_out_radius_m,
            worst_is_min=True,
        )
        out += _intervals(
            "range",
            (i,),
            t,
            ranges[i],
            ranges[i] > safe.max_range_m,
            safe.max_range_m,
            worst_is_min=False,
        )
    for i in range(pos.shape[0]):
        for j in range(i + 1, pos.shape[0]):
            sep = np.linalg.norm(pos[i] - pos[j], axis=1)
            out += _intervals(
                "separation",
                (i, j),
                t,
                sep,
                sep < safe.min_separation_m,
                safe.min_separation_m,
                worst_is_min=True,
            )
    return out


def min_pairwise_separation_m(pos_lvlh_m: np.ndarray) -> np.ndarray:
    """(N, N) the smallest distance [m] between every two of N sampled trajectories (N, T, 3)
    at common sample times (``inf`` on the diagonal)."""
    pos = np.asarray(pos_lvlh_m, dtype=float)
    n = pos.shape[0]
    out = np.full((n, n), np.inf)
    for i in range(n):
        d = np.linalg.norm(pos[i + 1 :] - pos[i], axis=2).min(axis=1) if i + 1 < n else np.empty(0)
        out[i, i + 1 :] = d
        out[i + 1 :, i] = d
    return out


def _intervals(
    kind: str,
    agents: tuple[int, ...],
    t: np.ndarray,
    value: np.ndarray,
    bad: np.ndarray,
    limit: float,
    *,
    worst_is_min: bool,
) -> list[Violation]:
    """The runs of ``True`` in ``bad`` as violations."""
    if not bad.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate(([0], bad.astype(np.int8), [0]))))
    out = []
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        seg = value[a:b]
        k = a + int(np.argmin(seg) if worst_is_min else np.argmax(seg))
        out.append(
            Violation(
                kind=kind,
                agents=agents,
                t_start_s=float(t[a]),
                t_end_s=float(t[b - 1]),
                t_worst_s=float(t[k]),
                worst_m=float(value[k]),
                limit_m=float(limit),
            )
        )
    return out
