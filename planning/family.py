"""The PRO family and the candidate generator (docs/planning.md "PRO family").

A drift-free passive relative orbit (``inspection.orbits.Pro``) is five numbers: the in-plane
amplitude ``rho_x`` (the along-track semi-axis is ``2 rho_x``), the along-track offset ``rho_y``,
the cross-track amplitude ``rho_z`` and the phases ``alpha`` (in-plane) and ``beta`` (cross-track);
``beta - alpha`` picks the plane of the orbit (``inspection.orbits.default_pros``). Candidates are
drawn from a seeded generator and kept only if the orbit alone stays in the safe set for all time
(outside the keep-out sphere, within the camera's reach: :func:`pro_range_extremes_m`).
"""

from __future__ import annotations

import math

import numpy as np

from swarm_fdir.inspection.orbits import Pro, orbital_period_s, pro_positions_lvlh_m, pro_table

PERIOD_SAMPLES = 180
"""Samples per orbital period for range and separation extremes over a whole PRO (2 deg steps)."""


def period_grid_s(n_rad_s: float, samples: int = PERIOD_SAMPLES) -> np.ndarray:
    """(samples,) times [s] spread evenly over one orbital period ``2 pi / n`` (end excluded)."""
    return np.arange(samples) * (orbital_period_s(n_rad_s) / samples)


def pro_positions_grid_m(pros: tuple[Pro, ...], n_rad_s: float, t_s: np.ndarray) -> np.ndarray:
    """(N, T, 3) LVLH positions [m] of N PROs at the T times ``t_s`` (``inspection.orbits``)."""
    table = pro_table(pros)
    out = np.empty((table.shape[0], len(t_s), 3))
    for j, t in enumerate(np.asarray(t_s, dtype=float)):
        out[:, j] = pro_positions_lvlh_m(table, n_rad_s, float(t))
    return out


def pro_range_extremes_m(pros: tuple[Pro, ...], n_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(min, max)`` (N,) range [m] from the target centre of each PRO over a whole period.

    A PRO is periodic, so one period sampled at :data:`PERIOD_SAMPLES` bounds it for all time
    (to the sampling: 2 deg of phase moves a 100 m orbit by at most 3.5 m).
    """
    ranges = np.linalg.norm(pro_positions_grid_m(pros, n_rad_s, period_grid_s(n_rad_s)), axis=2)
    return ranges.min(axis=1), ranges.max(axis=1)


def random_pro(rng: np.random.Generator, rho_min_m: float, rho_max_m: float) -> Pro:
    """One PRO drawn from the family: ``rho_x, rho_z ~ U[rho_min, rho_max]``,
    ``rho_y ~ U[-rho_min/2, rho_min/2]``, ``alpha ~ U[0, 2 pi)``, ``beta = alpha + delta`` with the
    plane offset ``delta ~ U[0, 2 pi)``."""
    alpha = rng.uniform(0.0, 2.0 * math.pi)
    delta = rng.uniform(0.0, 2.0 * math.pi)
    return Pro(
        rho_x_m=float(rng.uniform(rho_min_m, rho_max_m)),
        rho_y_m=float(rng.uniform(-0.5 * rho_min_m, 0.5 * rho_min_m)),
        rho_z_m=float(rng.uniform(rho_min_m, rho_max_m)),
        alpha_rad=float(alpha),
        beta_rad=float((alpha + delta) % (2.0 * math.pi)),
    )


def candidate_pros(
    count: int,
    n_rad_s: float,
    *,
    seed: int,
    keep_out_radius_m: float,
    reach_m: float,
    rho_min_m: float | None = None,
    rho_max_m: float | None = None,
    include: tuple[Pro, ...] = (),
    max_draws: int = 100_000,
) -> tuple[Pro, ...]:
    """``count`` candidate PROs: ``include`` first (e.g. the scenario's own PROs, when safe), then
    seeded draws of :func:`random_pro` that stay, for all time, farther than
    ``keep_out_radius_m`` from the target centre and within ``reach_m`` of it.

    Default amplitude range: ``rho_min = keep_out_radius_m`` (smaller amplitudes mostly dip into
    the keep-out sphere and are rejected anyway) and ``rho_max = reach_m / sqrt(5)`` (the
    along-track semi-axis is ``2 rho_x``: with ``rho_z <= rho_max`` the range stays below
    ``sqrt(4 rho_x^2 + rho_z^2) <= reach`` up to the offset ``rho_y``).

    Raises:
        ValueError: bad arguments, or fewer than ``count`` safe PROs in ``max_draws`` draws.
    """
    if count < 0 or keep_out_radius_m < 0 or reach_m <= keep_out_radius_m:
        raise ValueError(
            f"need count >= 0 and 0 <= keep_out_radius_m < reach_m, got {count}, "
            f"{keep_out_radius_m}, {reach_m}"
        )
    lo = keep_out_radius_m if rho_min_m is None else rho_min_m
    hi = reach_m / math.sqrt(5.0) if rho_max_m is None else rho_max_m
    lo = max(lo, 1e-3)
    if hi < lo:
        raise ValueError(f"empty amplitude range [{lo}, {hi}] m")
    out: list[Pro] = []
    if include:
        r_min, r_max = pro_range_extremes_m(include, n_rad_s)
        out += [
            p
            for p, a, b in zip(include, r_min, r_max, strict=True)
            if _safe(a, b, keep_out_radius_m, reach_m)
        ]
    out = out[:count]
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    draws = 0
    while len(out) < count:
        batch = tuple(random_pro(rng, lo, hi) for _ in range(min(256, max_draws - draws)))
        if not batch:
            raise ValueError(f"only {len(out)} safe PROs in {max_draws} draws (want {count})")
        draws += len(batch)
        r_min, r_max = pro_range_extremes_m(batch, n_rad_s)
        ok = [
            p
            for p, a, b in zip(batch, r_min, r_max, strict=True)
            if _safe(a, b, keep_out_radius_m, reach_m)
        ]
        out += ok[: count - len(out)]
    return tuple(out)


def _safe(r_min_m: float, r_max_m: float, keep_out_radius_m: float, reach_m: float) -> bool:
    return bool(r_min_m > keep_out_radius_m and r_max_m <= reach_m)
