"""Pointing policy and attitude slew (docs/design.md#pointing).

Each agent points its camera at the POI of maximum ``phi * V`` in its own information map among
the POIs it could see from its (estimated) position with some pointing (range, incidence and
occlusion tests, no cone), holding its current target until a rival scores ``switch_ratio``
times more (``select_target_poi``; ``[sensor] target_switch_ratio``, default
``TARGET_SWITCH_RATIO_DEFAULT``: a dwell margin the plain greedy rule lacks, against chatter
between near-equal POIs). With no such POI it points at the target centre (body origin).
The attitude follows the command at most ``slew_rate_rad_s`` per second (the sim applies this to
the truth; the ground's prediction applies the same function), ``actuation_latency_ticks`` ticks
after it was computed (``CommandDelay``; ``[sensor] actuation_latency_s``, default 0).
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING, Generic, Protocol, TypeVar, cast, overload

import numpy as np

from swarm_fdir.inspection.vectors import Vec, clip_unit, dot_einsum, row_norms

if TYPE_CHECKING:
    from swarm_fdir.inspection.visibility import Visibility

CANDIDATE_REFRESH_S = 10.0
"""The pointing candidates (POIs visible from a position with some pointing) change slowly -- PRO
speeds are ~0.1 m/s at ~100 m -- so policies recompute them about every this many seconds of
mission time (``candidate_refresh_ticks``): a period in time, not in ticks, so a 5 s tick does
not leave a 50 s old occlusion mask (it did: the ground's shadow then missed POIs rising over the
limb for up to 50 s while the truth saw them, and its prediction fell far below the report)."""


TARGET_SWITCH_RATIO_DEFAULT = 1.25
"""Default ``[sensor] target_switch_ratio``: a new pointing target must score ``phi V`` 25 %
above the held one to replace it. Without a margin the greedy argmax chatters between near-equal
POIs -- each image lowers the held target's ``V`` just below its rival's, so the camera flips every
tick or two and spends its slew on the flips -- and the ground's shadow, whose map differs from
the agent's by the camera's calibration noise, flips at other ticks: held-out fault-free case
12177 read ``dH`` 0.43-2.3x ``dH_pred`` over 120 s windows and raised a false alarm. With the
margin each target is held until its score fell by a factor ``switch_ratio^2`` relative to its
rival's, and agent and shadow switch within a tick or two of each other (a crossing of a ratio
by a smooth quantity, not a tie). 1.25 is well above the map's relative disagreement (a few %:
the calibration noise ``SIGMA_CALIBRATION_DEFAULT`` of the gains since the last share) and small
against the spread of ``phi V`` over a mesh (decades); ``1`` restores the plain argmax."""


def candidate_refresh_ticks(dt_s: float, refresh_s: float = CANDIDATE_REFRESH_S) -> int:
    """Ticks between candidate refreshes: ``round(refresh_s / dt_s)``, at least 1 (10 at 1 s)."""
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0 s, got {dt_s}")
    return max(1, round(refresh_s / dt_s))


class VisibilityQuery(Protocol):
    """What a :class:`CandidateCache` asks: ``inspection.visibility.VisibilityModel.query``."""

    def query(self, pos_m: np.ndarray, boresight: np.ndarray | None) -> Visibility:
        """Visibility of every POI from cameras at ``pos_m`` (C, 3) (any pointing if None)."""
        ...


class CandidateCache:
    """Pointing candidates per camera, recomputed every ``refresh_ticks`` ticks (deterministic).

    Args:
        visibility: an ``inspection.visibility.VisibilityModel``.
        refresh_ticks: recompute period in ticks (``candidate_refresh_ticks(dt_s)``).
    """

    def __init__(self, visibility: VisibilityQuery, refresh_ticks: int) -> None:
        self.visibility = visibility
        self.refresh_ticks = refresh_ticks
        self._mask: np.ndarray | None = None
        self._tick = -(10**9)

    @property
    def tick(self) -> int:
        """The tick of the mask held (its last refresh)."""
        return self._tick

    def get(self, pos_m: np.ndarray, tick: int) -> np.ndarray:
        """(C, M) candidate mask for cameras at ``pos_m`` (C, 3) at ``tick``."""
        if self._mask is None or tick - self._tick >= self.refresh_ticks or tick < self._tick:
            self._mask = self.visibility.query(pos_m, None).visible
            self._tick = tick
        return self._mask


def select_target_poi(
    importance: np.ndarray,
    variance_map: np.ndarray,
    candidate: np.ndarray,
    current: np.ndarray | None = None,
    switch_ratio: float = 1.0,
) -> np.ndarray:
    """Index of the max ``phi * V`` candidate POI per camera, or -1 where none, with hysteresis.

    A camera keeps its ``current`` target while that POI is still a candidate and its score is
    at least ``1 / switch_ratio`` of the best one (docs/design.md#pointing: a dwell margin, see
    ``TARGET_SWITCH_RATIO_DEFAULT``); ``switch_ratio = 1`` or no ``current`` is the plain argmax.

    Args:
        importance: (M,) ``phi``.
        variance_map: (M,) or (C, M) variance ``V`` in each camera's own map.
        candidate: (C, M) bool, POIs visible from the camera's position with some pointing.
        current: (C,) int, each camera's previous target (-1: none), or None.
        switch_ratio: >= 1, how much better a new target must score to replace the current one.

    Returns:
        (C,) int indices (ties resolved to the lowest index, deterministic).
    """
    score = np.where(candidate, importance * variance_map, -np.inf)
    best = score.argmax(axis=-1)  # the methods: np.argmax/np.any's dispatch costs more here
    if current is not None and switch_ratio > 1.0:
        rows = np.arange(score.shape[0])
        held = np.maximum(current, 0)
        keep = (
            (current >= 0)
            & candidate[rows, held]
            & (score[rows, held] * switch_ratio >= score[rows, best])
        )
        best = np.where(keep, held, best)
    return np.where(candidate.any(axis=-1), best, -1)


def boresight_towards(pos_m: np.ndarray, aim_m: np.ndarray) -> np.ndarray:
    """(C, 3) unit vectors from ``pos_m`` (C, 3) towards ``aim_m`` (C, 3), body frame."""
    d = np.asarray(aim_m, dtype=np.float64) - np.asarray(pos_m, dtype=np.float64)
    n = row_norms(d.reshape(-1, 3)).reshape(*d.shape[:-1], 1)  # = linalg.norm(axis=-1)
    return d / np.maximum(n, 1e-12)


def pointing_command(
    pos_m: np.ndarray,
    importance: np.ndarray,
    variance_map: np.ndarray,
    candidate: np.ndarray,
    pois_pos_m: np.ndarray,
    current: np.ndarray | None = None,
    switch_ratio: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Commanded boresights (C, 3) and target POI indices (C,) of the pointing policy
    (``select_target_poi``; ``current`` and ``switch_ratio`` its hysteresis)."""
    target = select_target_poi(importance, variance_map, candidate, current, switch_ratio)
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
    # np.clip(x, -1, 1) is minimum(maximum(x, -1), 1), without np.clip's dispatch
    cosang = np.minimum(np.maximum(np.einsum("ck,ck->c", cur, cmd), -1.0), 1.0)
    angle = np.arccos(cosang)
    out = cmd.copy()
    slow = angle > max_angle_rad
    if slow.any():
        c, t = cur[slow], cmd[slow]
        perp = t - cosang[slow, None] * c
        pn = np.linalg.norm(perp, axis=1, keepdims=True)
        degenerate = pn < 1e-12
        if degenerate.any():  # (antiparallel) only then is the fallback axis needed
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


def slew_one(current: Vec, commanded: Vec, max_angle_rad: float) -> Vec | None:
    """``slew_towards(current, commanded, max_angle_rad)[0]`` for one pair of unit vectors, bit for
    bit, in Python floats (the same operations in the same order; tested); None where the
    antiparallel fallback axis would be needed (then call :func:`slew_towards`)."""
    cosang = clip_unit(dot_einsum(current, commanded))
    if not math.acos(cosang) > max_angle_rad:
        return commanded
    c0, c1, c2 = current
    p0, p1, p2 = (
        commanded[0] - cosang * c0,
        commanded[1] - cosang * c1,
        commanded[2] - cosang * c2,
    )
    pn = math.sqrt((p0 * p0 + p1 * p1) + p2 * p2)  # linalg.norm(axis=1)'s order
    if pn < 1e-12:
        return None
    cos_max, sin_max = math.cos(max_angle_rad), math.sin(max_angle_rad)
    return (
        cos_max * c0 + sin_max * (p0 / pn),
        cos_max * c1 + sin_max * (p1 / pn),
        cos_max * c2 + sin_max * (p2 / pn),
    )


def angle_between_one(a: Vec, b: Vec) -> float:
    """``float(angle_between_rad(a, b))`` for two 3-vectors, bit for bit (tested)."""
    return math.acos(clip_unit(dot_einsum(a, b)))


def angle_between_rad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit vectors ``a`` and ``b`` (..., 3), radians."""
    return np.arccos(np.clip(np.einsum("...k,...k->...", a, b), -1.0, 1.0))


_Command = TypeVar("_Command", bound=np.ndarray | None)


class CommandDelay(Generic[_Command]):
    """The attitude actuator's latency: which command drives the next slew.

    With ``latency_ticks = L`` the command computed from the sensors of tick ``k`` drives the
    slew from ``k + L`` to ``k + L + 1`` (``L = 0``: from ``k`` to ``k + 1``, the paper's
    discrete-time model and the code's behaviour before the key existed). Until ``L`` commands
    are computed the actuator holds ``initial`` -- the sim's initial command, the boresight at the
    target centre -- or, where the holder does not know it (``initial=None``), :meth:`push` says
    so with None. The sim, the agents' tracking-error model, the ground's shadow and the nominal
    prediction use one rule, so a healthy agent's attitude matches what each expects.
    """

    @overload
    def __init__(self: CommandDelay[np.ndarray | None], latency_ticks: int) -> None: ...

    @overload
    def __init__(
        self: CommandDelay[np.ndarray], latency_ticks: int, initial: np.ndarray
    ) -> None: ...

    def __init__(self, latency_ticks: int, initial: np.ndarray | None = None) -> None:
        """``initial``: the command held until ``latency_ticks`` were computed (None: unknown,
        then :meth:`push` returns None for the first ``latency_ticks`` calls)."""
        if latency_ticks < 0:
            raise ValueError(f"latency_ticks = {latency_ticks!r}: must be >= 0")
        self.latency_ticks = latency_ticks
        self._queue: deque[_Command] = deque([cast("_Command", initial)] * latency_ticks)

    def source_tick(self, tick: int) -> int:
        """The tick whose command drives the slew from ``tick - 1`` to ``tick``: ``tick - 1 - L``
        (negative: none yet, ``initial`` holds). :meth:`push`'s rule by index, for a holder that
        keeps the commands by tick and may compute ahead of the newest one (the sim)."""
        return tick - 1 - self.latency_ticks

    def push(self, command: _Command) -> _Command:
        """Take the command just computed; return the one that drives the next slew (the same
        object when ``latency_ticks`` is 0)."""
        if not self.latency_ticks:
            return command
        self._queue.append(command)
        return self._queue.popleft()
