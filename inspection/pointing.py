"""Pointing policy and attitude slew (DESIGN.md §4 "Pointing").

Each agent points its camera at the POI of maximum ``phi * V`` in its own information map among
the POIs it could see from its (estimated) position with some pointing (range, incidence and
occlusion tests, no cone). With no such POI it points at the target centre (body origin).
The attitude follows the command at most ``slew_rate_rad_s`` per second (the sim applies this to
the truth; the ground's prediction applies the same function).
"""

from __future__ import annotations

from typing import Any

import numpy as np

CANDIDATE_REFRESH_TICKS = 10
"""The pointing candidates (POIs visible from a position with some pointing) change slowly -- PRO
speeds are ~0.1 m/s at ~100 m -- so policies recompute them every this many ticks."""


class CandidateCache:
    """Pointing candidates per camera, recomputed every ``refresh_ticks`` ticks (deterministic).

    Args:
        visibility: an ``inspection.visibility.VisibilityModel``.
        refresh_ticks: recompute period in ticks.
    """

    def __init__(self, visibility: Any, refresh_ticks: int = CANDIDATE_REFRESH_TICKS) -> None:
        self.visibility = visibility
        self.refresh_ticks = refresh_ticks
        self._mask: np.ndarray | None = None
        self._tick = -(10**9)

    def get(self, pos_m: np.ndarray, tick: int) -> np.ndarray:
        """(C, M) candidate mask for cameras at ``pos_m`` (C, 3) at ``tick``."""
        if self._mask is None or tick - self._tick >= self.refresh_ticks or tick < self._tick:
            self._mask = self.visibility.query(pos_m, None).visible
            self._tick = tick
        return self._mask


def select_target_poi(
    importance: np.ndarray, variance_map: np.ndarray, candidate: np.ndarray
) -> np.ndarray:
    """Index of the max ``phi * V`` candidate POI per camera, or -1 where none.

    Args:
        importance: (M,) ``phi``.
        variance_map: (M,) or (C, M) variance ``V`` in each camera's own map.
        candidate: (C, M) bool, POIs visible from the camera's position with some pointing.

    Returns:
        (C,) int indices (ties resolved to the lowest index, deterministic).
    """
    score = np.where(candidate, importance * variance_map, -np.inf)
    best = np.argmax(score, axis=-1)
    return np.where(np.any(candidate, axis=-1), best, -1)


def boresight_towards(pos_m: np.ndarray, aim_m: np.ndarray) -> np.ndarray:
    """(C, 3) unit vectors from ``pos_m`` (C, 3) towards ``aim_m`` (C, 3), body frame."""
    d = np.asarray(aim_m, dtype=np.float64) - np.asarray(pos_m, dtype=np.float64)
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    return d / np.maximum(n, 1e-12)


def pointing_command(
    pos_m: np.ndarray,
    importance: np.ndarray,
    variance_map: np.ndarray,
    candidate: np.ndarray,
    pois_pos_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Commanded boresights (C, 3) and target POI indices (C,) of the pointing policy."""
    target = select_target_poi(importance, variance_map, candidate)
    aim = np.where(target[:, None] >= 0, pois_pos_m[np.maximum(target, 0)], 0.0)
    return boresight_towards(pos_m, aim), target


def slew_towards(current: np.ndarray, commanded: np.ndarray, max_angle_rad: float) -> np.ndarray:
    """Rotate unit vectors ``current`` (C, 3) towards ``commanded`` (C, 3) by at most ``max_angle_rad``.

    Rotation in the plane of the two vectors (a great-circle step); when the angle is within the
    limit the result is exactly ``commanded``. Antiparallel vectors rotate about an arbitrary
    perpendicular axis chosen deterministically.
    """
    cur = np.atleast_2d(current)
    cmd = np.atleast_2d(commanded)
    cosang = np.clip(np.einsum("ck,ck->c", cur, cmd), -1.0, 1.0)
    angle = np.arccos(cosang)
    out = cmd.copy()
    slow = angle > max_angle_rad
    if np.any(slow):
        c, t = cur[slow], cmd[slow]
        perp = t - cosang[slow, None] * c
        pn = np.linalg.norm(perp, axis=1, keepdims=True)
        degenerate = pn < 1e-12
        if np.any(degenerate):  # (antiparallel) only then is the fallback axis needed
            fallback = np.cross(c, np.array([0.0, 0.0, 1.0]))
            fallback = np.where(
                np.linalg.norm(fallback, axis=1, keepdims=True) < 1e-9,
                np.cross(c, np.array([0.0, 1.0, 0.0])),
                fallback,
            )
            perp = np.where(degenerate, fallback, perp)
        perp /= np.linalg.norm(perp, axis=1, keepdims=True)
        out[slow] = np.cos(max_angle_rad) * c + np.sin(max_angle_rad) * perp
    return out


def angle_between_rad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit vectors ``a`` and ``b`` (..., 3), radians."""
    return np.arccos(np.clip(np.einsum("...k,...k->...", a, b), -1.0, 1.0))
