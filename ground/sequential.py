"""A sequential test on the task-aware metric's p-values (``fdir.evidence = "task"``, issue 36).

Each window's band metric (``ground.features.band_metric``: the paper's ``|1 - dH/dH_ref|``
against the nearest prediction of the visibility band) gets a p-value from the swarm's pool of
healthy windows, ``p = (1 + #{pool >= m}) / (n + 1)`` (a conservative empirical tail: exact
for exchangeable healthy windows, never 0), and a one-sided CUSUM per direction of the
residual (more or less progress than predicted, paper Table 1) accumulates its surprise:

    S_k = max(0, S_{k-1} + (-ln p_k) - DRIFT),      flag while S_k > LIMIT

Under the healthy hypothesis ``-ln p`` is at most Exp(1) (a p-value is super-uniform), so with
``DRIFT = 2`` the walk has a negative mean drift of at least 1 per window; its exceedance
probability decays as ``exp(-theta* S)``, ``theta* ~ 0.80`` solving
``E[exp(theta (X - DRIFT))] = 1`` for X ~ Exp(1); ``LIMIT = 16`` gives an average run length
above 3e5 windows for independent windows. Healthy windows are correlated (the shadow's error
persists over a few windows), which shortens it: the limit keeps a margin of about
``e^{0.8 * 16 / 3}`` against a correlation length of three windows. A fault whose windows sit in
the pool's tail (``p`` near ``1/(n+1)``, ``-ln p ~ ln n ~ 5-6``) crosses in 4-6 windows; a
small one that shifts p only partly crosses later -- the test's gain over the single-window
threshold is exactly these faults.

Pure: standard library only.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

DRIFT = 2.0
"""Subtracted per window (above Exp(1)'s mean of 1: a negative healthy drift)."""

LIMIT = 16.0
"""CUSUM alarm level (module doc)."""


def tail_p_value(sorted_pool: list[float], metric: float, prior_below: int = 0) -> float:
    """``(1 + #{pool >= metric}) / (n + 1)``: the conservative empirical tail p-value; with
    ``prior_below``, that many more healthy values below ``metric`` join the pool (a prior from
    design-time runs: ``FdirDetector``'s ``RANGE_PRIOR_WINDOWS``)."""
    n = len(sorted_pool)
    above = n - bisect.bisect_left(sorted_pool, metric)
    return (1.0 + above) / (n + prior_below + 1.0)


@dataclass
class Cusum:
    """Two one-sided CUSUMs of one agent (``+1``: more progress than predicted, ``-1``: less)."""

    drift: float = DRIFT
    limit: float = LIMIT
    s: dict[int, float] = field(default_factory=lambda: {1: 0.0, -1: 0.0})

    def step(self, p_value: float, direction: int) -> bool:
        """Add one window's p-value on its direction (the other side decays by ``drift``);
        True while that side is above the limit."""
        surprise = -math.log(max(p_value, 1e-300))
        for side in (1, -1):
            inc = surprise if side == direction else 0.0
            self.s[side] = max(0.0, self.s[side] + inc - self.drift)
        return direction in self.s and self.s[direction] > self.limit

    def reset(self) -> None:
        """Back to 0 on both sides (after an alarm clears)."""
        self.s = {1: 0.0, -1: 0.0}
