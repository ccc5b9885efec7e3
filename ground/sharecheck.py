"""The exact share-consistency test of an agent's reported ``H_i`` (docs/fdir.md, "Share check").

What the agent core does (``agents/core.py``, ``inspection/infomap.py``), tick ``t``:

1. fuses received shares into its map (information only grows);
2. at a consensus epoch tick ``k_e`` freezes ``psi_e = 1 / I(k_e)^2`` from the fused map and
   takes its share snapshot, the map's rows ``G_j(k_e - 1)`` (before this tick's measurement);
3. accounts the measurement ``delta_t`` (``>= 0`` per POI): ``G_i += delta_t`` and
   ``H_i += c_t``, ``c_t = sum_m phi_m psi_{e(t)}(m) delta_t(m) >= 0`` with ``e(t)`` the last
   epoch at or before ``t``; reports at report ticks carry ``h_i = H_i(t)`` and
   ``gain_sum = sum_m G_i(t)(m)`` (both after the measurement).

So for two of the agent's own shares received by the ground, at epoch ticks ``k_j < k_n`` (its
row ``g_j = G_i(k_j - 1)`` and its whole map, hence ``psi_j``), every tick ``t`` in
``[k_j, k_n - 1]`` has ``psi_{e(t)} <= psi_j`` elementwise (information never decreases), so

    H_i(k_n - 1) - H_i(k_j - 1) <= S_jn = sum over consecutive held shares l of
                                           sum_m phi_m psi_l(m) (g_{l+1} - g_l)(m)

with equality when no epoch in between was lost. With reports ``a`` (tick ``t_a >= k_j - 1``)
and ``b`` (tick ``t_b >= k_n``; ``t_b <= k_{n+1} - 1`` when a later share ``n+1`` is held),
``H_i`` being non-decreasing:

    h(b) - h(a) <= S_jn + E_n(b),   E_n(b) = max { sum_m phi_m psi_n(m) y_m :
                                                 0 <= y <= g_{n+1} - g_n,  sum y = D_b }

``D_b = gain_sum(b) - sum g_n`` (the information gained in ticks ``k_n .. t_b``, each of whose
``psi <= psi_n``; ``y`` is that gain per POI, at most the next share's row increment). The max
is a fractional knapsack (fill the largest ``phi psi_n`` first); without a later share the caps
are absent and ``E = max(phi psi_n) D_b``. The virtual share at tick 0 (``g = 0``, the prior
``psi``) and the virtual report at tick -1 (``h = 0``) start the chain.

An honest agent satisfies the bound whatever its faults, loss, bursts, reordering or lost
shares: it holds by construction, with no noise model and no pool. A spurious report that
multiplies its reported increments by ``x`` (``faults[].mode = "scaled"``: shares and
``gain_sum`` honest) exceeds it by about ``(x - 1)`` times the chain's increment minus the edge
slack. The only tolerance is floating point: every quantity is a sum of at most
``N = (n_agents + 2) n_ticks + M + 16`` non-negative rounded terms (the agent's incremental
information, rows and ``H_i``; the ground's ``I`` from the rows, products and dot products), so
each is within ``N eps`` relative of its exact value and

    flag  iff  h(b) - h(a) > S_jn + E_n(b) + 8 N eps (h(a) + h(b) + A_jn + max(phi psi_n)
               (gain_sum(b) + sum g_n))

with ``A_jn`` the same sums as ``S_jn`` on ``g_{l+1} + g_l`` (the terms' magnitudes). The factor
8 counts the error terms: ``psi`` on both sides, the rows, ``h`` and the dot products.

Pure: numpy and the standard library.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

NUMERIC_FACTOR = 8.0
"""Error terms of the floating-point bound (module doc)."""

CHAIN_SHARES = 10
"""Chains start at most this many held shares before their end (so a stopped liar clears)."""

EPS = float(np.finfo(np.float64).eps)


def max_weighted_fill(weights: np.ndarray, caps: np.ndarray | None, total: float) -> float:
    """``max sum w y`` over ``0 <= y <= caps``, ``sum y = total`` (fractional knapsack).

    Fills the largest weights first. ``caps = None`` (no cap known) gives ``max(w) total``; a
    ``total`` beyond ``sum caps`` (rounding) puts the rest at ``max(w)``, so the result is
    always an upper bound. ``total <= 0`` gives 0.
    """
    if total <= 0.0 or weights.size == 0:
        return 0.0
    w_max = float(weights.max())
    if caps is None:
        return w_max * total
    order = np.argsort(-weights, kind="stable")
    c = np.maximum(caps[order], 0.0)
    filled = np.cumsum(c)
    k = int(np.searchsorted(filled, total, side="left"))
    if k >= c.size:
        return float(np.dot(weights[order], c)) + w_max * (total - float(filled[-1]))
    before = float(filled[k - 1]) if k > 0 else 0.0
    head = float(np.dot(weights[order[:k]], c[:k])) if k > 0 else 0.0
    return head + float(weights[order[k]]) * (total - before)


@dataclass
class HeldShare:
    """One own share of the agent as the ledger keeps it (arrays for the last chain only)."""

    tick: int
    total: float  # sum of the agent's own row g (= gain_sum at tick - 1, up to rounding)
    prefix_s: float  # S from the chain's start (virtual share) to this share
    prefix_a: float  # the same sums on g_{l+1} + g_l (magnitudes, for the rounding margin)
    phi_psi: np.ndarray | None = None
    row: np.ndarray | None = None
    max_phi_psi: float = 0.0
    ends: dict[int, tuple[float, float]] = field(default_factory=dict)  # t_b -> (E, |E| scale)


@dataclass(frozen=True)
class ShareVerdict:
    """The tightest pair of the check: the claim, the bound (margin included) and the pair."""

    claim: float
    bound: float
    start_tick: int
    end_tick: int

    @property
    def excess(self) -> float:
        """``claim - bound`` (> 0: the reported ``H_i`` is impossible for an honest agent)."""
        return self.claim - self.bound


@dataclass
class ShareLedger:
    """The agent's own shares received by the ground, and the check of its reports against them.

    Args:
        importance: (M,) ``phi``.
        prior_variance: ``w`` (the prior ``psi = w^2`` of the virtual share at tick 0).
        agent: the agent whose shares these are.
        n_ops: ``N`` of the rounding margin (module doc).
    """

    importance: np.ndarray
    prior_variance: float
    agent: int
    n_ops: int
    shares: list[HeldShare] = field(default_factory=list)

    def __post_init__(self) -> None:
        m = self.importance.size
        self.prior_information = 1.0 / self.prior_variance
        phi_psi = self.importance / self.prior_information**2
        self.shares.append(
            HeldShare(
                tick=0,
                total=0.0,
                prefix_s=0.0,
                prefix_a=0.0,
                phi_psi=phi_psi,
                row=np.zeros(m),
                max_phi_psi=float(phi_psi.max()) if m else 0.0,
            )
        )

    @property
    def rel_margin(self) -> float:
        """``8 N eps``: the relative rounding margin (module doc)."""
        return NUMERIC_FACTOR * self.n_ops * EPS

    def add(self, epoch_tick: int, sources: tuple[int, ...], rows: np.ndarray) -> bool:
        """Hold the agent's share of ``epoch_tick`` (its whole map). A share not newer than the
        newest held (duplicate or late) is ignored: the chain stays valid without it."""
        last = self.shares[-1]
        if epoch_tick <= last.tick or self.agent not in sources:
            return False
        rows = np.asarray(rows, dtype=np.float64)
        own = rows[list(sources).index(self.agent)]
        information = self.prior_information + rows.sum(axis=0)
        phi_psi = self.importance / information**2
        assert last.phi_psi is not None and last.row is not None
        s = float(np.dot(last.phi_psi, own - last.row))
        a = float(np.dot(last.phi_psi, own + last.row))
        self.shares.append(
            HeldShare(
                tick=epoch_tick,
                total=float(own.sum()),
                prefix_s=last.prefix_s + s,
                prefix_a=last.prefix_a + a,
                phi_psi=phi_psi,
                row=own.copy(),
                max_phi_psi=float(phi_psi.max()),
            )
        )
        old = len(self.shares) - 2 - CHAIN_SHARES
        if old >= 0:
            self.shares[old].phi_psi = self.shares[old].row = None  # no chain ends there now
        return True

    def _end_bound(self, n: int, t_b: int, gain_b: float) -> tuple[float, float] | None:
        """``(E_n(b), max(phi psi_n) (gain_b + sum g_n))`` for a report at ``t_b`` after share
        ``n`` (module doc), capped by share ``n + 1`` when held; ``None`` outside its span."""
        sh = self.shares[n]
        nxt = self.shares[n + 1] if n + 1 < len(self.shares) else None
        if t_b < sh.tick or (nxt is not None and t_b > nxt.tick - 1) or sh.phi_psi is None:
            return None
        if not math.isfinite(gain_b):  # no gain_sum reported (fdir.evidence = "task"):
            if nxt is None:  # the next share's row bounds the gain up to its epoch
                return None
            gain_b = nxt.total
        if nxt is None:  # no cap yet: cheap, not cached (the next share tightens it)
            e = max_weighted_fill(sh.phi_psi, None, gain_b - sh.total)
            return e, sh.max_phi_psi * (abs(gain_b) + abs(sh.total))
        if t_b not in sh.ends:
            assert nxt.row is not None and sh.row is not None
            e = max_weighted_fill(sh.phi_psi, nxt.row - sh.row, gain_b - sh.total)
            sh.ends[t_b] = (e, sh.max_phi_psi * (abs(gain_b) + abs(sh.total)))
        return sh.ends[t_b]

    def check(self, reports: list[tuple[int, float, float]]) -> ShareVerdict | None:
        """The tightest (largest excess) chain over the reports held.

        Args:
            reports: ``(tick, h_i, gain_sum)`` of every report held, sorted by tick (``gain_sum
                = inf`` when not reported: the next held share's row total stands for it).

        Returns:
            The verdict of the pair with the largest ``claim - bound``, or ``None`` when no
            pair can be formed yet.
        """
        if len(self.shares) < 2 or not reports:
            return None
        start_ticks = np.array([-1] + [t for t, _, _ in reports])
        start_h = [0.0] + [h for _, h, _ in reports]
        rel = self.rel_margin
        last = len(self.shares) - 1
        best = None
        for n in range(max(1, last - CHAIN_SHARES), last + 1):
            sh_n = self.shares[n]
            lo = int(np.searchsorted(start_ticks, sh_n.tick, side="left")) - 1
            for t_b, h_b, gain_b in reports[max(lo, 0) :]:
                end = self._end_bound(n, t_b, gain_b)
                if end is None:
                    if t_b > sh_n.tick:
                        break
                    continue
                e, e_abs = end
                for j in range(max(0, n - CHAIN_SHARES), n):
                    sh_j = self.shares[j]
                    i = int(np.searchsorted(start_ticks, sh_j.tick - 1, side="left"))
                    if i >= start_ticks.size or start_ticks[i] > t_b:
                        continue
                    h_a = start_h[i]
                    scale = abs(h_a) + abs(h_b) + (sh_n.prefix_a - sh_j.prefix_a) + e_abs
                    bound = (sh_n.prefix_s - sh_j.prefix_s) + e + rel * scale
                    claim = h_b - h_a
                    if best is None or claim - bound > best[0] - best[1]:
                        best = (claim, bound, sh_j.tick, t_b)
        return None if best is None else ShareVerdict(*best)


# ----------------------------------------------------------------- geometry caps (issue 36)
CONE_DIRECTIONS = 4096
"""Directions of the Fibonacci lattice :func:`cone_image_cap` maximises over."""

CALIBRATION_SIGMAS = 6.0
"""How many 1-sigma of the camera's log calibration error :func:`poi_increment_cap` allows, for
the per-agent bias and again for the per-image noise (``sensor.sigma_calibration_noise``)."""


def fibonacci_directions(n: int) -> tuple[np.ndarray, float]:
    """(n, 3) unit vectors spread evenly over the sphere, and a covering radius [rad]: every unit
    vector is within it of one of them (``sqrt(4 pi / n)``, above the lattice's; tested)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return dirs, math.sqrt(4.0 * math.pi / n)


def cone_image_cap(
    normals: np.ndarray,
    fov_half_angle_rad: float,
    max_incidence_rad: float,
    n_directions: int = CONE_DIRECTIONS,
) -> int:
    """The most POIs one image can hold, whatever the camera's pose (an upper bound).

    A POI ``s`` seen from camera ``c`` along boresight ``b`` is in the cone
    (``angle(b, s - c) <= fov``) and faces the camera (``angle(n_s, c - s) <= inc``,
    ``inspection.visibility``), so ``angle(n_s, -b) <= fov + inc``: every POI of one image has
    its normal within ``fov + inc`` of one direction. This counts the POIs whose normals fall
    in the fullest such cap, over a lattice of directions widened by its covering radius (so
    the bound holds for every direction between them). Occlusion and range only lower the real
    count. Each POI is seen at most once per tick, so ``ticks * cap`` bounds a window's images.

    Args:
        normals: (M, 3) the POIs' unit outward normals.
        fov_half_angle_rad, max_incidence_rad: the camera (``sensor``).
        n_directions: lattice size.
    """
    if normals.shape[0] == 0:
        return 0
    dirs, cover_rad = fibonacci_directions(n_directions)
    half = fov_half_angle_rad + max_incidence_rad + cover_rad
    if half >= math.pi:
        return int(normals.shape[0])
    cos_half = math.cos(half)
    counts = np.zeros(n_directions, dtype=np.int64)
    for lo in range(0, n_directions, 512):  # (512, M) at a time
        counts[lo : lo + 512] = (dirs[lo : lo + 512] @ normals.T >= cos_half).sum(axis=1)
    return int(counts.max())


def count_violation(d_obs: int, ticks: int, cap: float) -> bool:
    """Whether a window's claimed images exceed ``cap``, the most its ``ticks`` images can
    hold (:func:`window_image_cap`): a proof of an inflated observation count."""
    return ticks > 0 and d_obs > cap


def facing_image_cap(
    cameras_m: np.ndarray,
    pois_m: np.ndarray,
    normals: np.ndarray,
    max_incidence_rad: float,
    max_range_m: float,
    margin_m: float,
) -> np.ndarray:
    """(T,) the most POIs one image can hold from a camera within ``margin_m`` of each of
    ``cameras_m`` (T, 3), whatever its attitude (an upper bound; target body frame = LVLH).

    A POI ``s`` is seen from ``c`` only in range (``|s - c| <= max_range``) and facing the
    camera (``angle(n_s, c - s) <= inc``, ``inspection.visibility`` tests 1 and 3). Moving the
    camera by ``delta <= margin`` moves ``s``'s range by at most ``margin`` and its direction
    seen from ``s`` by at most ``asin(margin / |s - c|)`` (all directions once ``margin >=
    |s - c|``), so a POI that fails both widened tests from ``c`` fails them from every camera
    in the ball. The field of view and occlusion only lower the real count. On a convex target
    seen from afar, the facing set is about what the camera sees: the pose-free
    :func:`cone_image_cap` counts the fullest cap of normals *any* pose could face (a box's three
    faces from its corner direction) and stays the cap where it is the smaller.
    """
    facing, _ = _facing_pairs(cameras_m, pois_m, normals, max_incidence_rad, max_range_m, margin_m)
    return np.count_nonzero(facing, axis=1)


def _facing_pairs(
    cameras_m: np.ndarray,
    pois_m: np.ndarray,
    normals: np.ndarray,
    max_incidence_rad: float,
    max_range_m: float,
    margin_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(facing, range_m)``, both (T, M): which POIs a camera within ``margin_m`` of each of
    ``cameras_m`` could face in range (:func:`facing_image_cap`), and their planned ranges."""
    cams = np.asarray(cameras_m, dtype=np.float64).reshape(-1, 3)
    margin_m = max(0.0, margin_m)
    to_cam = cams[:, None, :] - pois_m[None, :, :]  # (T, M, 3) POI -> camera
    rng_m = np.linalg.norm(to_cam, axis=2)
    ratio = margin_m / np.maximum(rng_m, 1e-12)
    widen = np.where(ratio >= 1.0, math.pi, np.arcsin(np.minimum(1.0, ratio)))
    limit = np.minimum(math.pi, max_incidence_rad + widen)
    facing = np.einsum("tmj,mj->tm", to_cam, normals) >= rng_m * np.cos(limit)
    return facing & (rng_m <= max_range_m + margin_m), rng_m


@dataclass(frozen=True)
class WindowClaimBounds:
    """What a window's ``n`` images can sum to, from cameras within the margin of the plan
    (:func:`window_claim_bounds`): the most images, the smallest range sum and the largest
    ``1 / d^2`` sum of any ``n`` of them."""

    image_cap: float
    range_sum_floor_m: float
    inv_range_sq_ceiling: float


def window_claim_bounds(
    cameras_m: np.ndarray,
    pois_m: np.ndarray,
    normals: np.ndarray,
    max_incidence_rad: float,
    max_range_m: float,
    margin_m: float,
    cone_cap: int,
    n_images: int,
) -> WindowClaimBounds:
    """Bounds on a window's claimed images taken from ``cameras_m`` (T, 3), one per tick, each
    within ``margin_m`` of the truth camera (target body frame = LVLH).

    Every image is a (tick, POI) pair the tick's camera could face (:func:`facing_image_cap`),
    each pair at most once. ``n`` images therefore sum to no less range than the ``n`` smallest
    ``r - margin`` over the facing pairs, and to no more ``1 / d^2`` than the ``n`` largest
    ``1 / (r - margin)^2`` (infinite once a pair's ``r <= margin``). A consistent liar books its
    images as if taken ``sqrt(m)`` closer (``sim.faults``): its range sum shrinks by ``1 /
    sqrt(m)`` and its ``1 / d^2`` sum grows by ``m``, while an honest camera's sums lie within
    the bounds whatever it pointed at. Tight where the target is small against the range (all
    pairs near one range), loose close in. ``n`` above the facing pairs: the image cap proves it.
    """
    facing, rng_m = _facing_pairs(
        cameras_m, pois_m, normals, max_incidence_rad, max_range_m, margin_m
    )
    cap = window_image_cap(np.count_nonzero(facing, axis=1), cone_cap)
    near_m = rng_m[facing] - max(0.0, margin_m)  # each facing pair's closest possible range
    n = int(n_images)
    if n <= 0 or n > near_m.size:
        return WindowClaimBounds(cap, 0.0, math.inf)
    smallest = np.partition(near_m, n - 1)[:n]
    inv_sq = math.inf if smallest.min() <= 0.0 else float((1.0 / smallest**2).sum())
    return WindowClaimBounds(cap, float(np.maximum(smallest, 0.0).sum()), inv_sq)


def window_image_cap(facing_caps: np.ndarray, cone_cap: int) -> float:
    """The most images a window can hold: per tick the smaller of the pose's
    :func:`facing_image_cap` and the pose-free :func:`cone_image_cap`, summed (each POI is seen
    at most once per tick)."""
    return float(np.minimum(np.asarray(facing_caps), cone_cap).sum())


def poi_increment_cap(
    ticks: int,
    dt_s: float,
    variance_coeff: float,
    range_floor_m: float,
    sigma_calibration: float,
) -> float:
    """The most information one POI can gain in ``ticks`` ticks from a camera never closer than
    ``range_floor_m`` to any POI.

    Each tick adds at most ``dt / sigma``, ``sigma = k d^2`` (paper eq. "info_gain" with
    "variance_function"), ``d >= range_floor_m``; the agent books its camera's reported
    variance, ``sigma exp(b + e)`` (``sim.faults.SensorKnowledge``), so the cap allows
    ``exp(-b)`` and each image's ``exp(-e)`` down to ``CALIBRATION_SIGMAS`` 1-sigma each (exact
    when ``sigma_calibration = 0``). ``inf`` for a floor at or below 0 (no proof possible).
    """
    if range_floor_m <= 0.0 or ticks <= 0:
        return math.inf
    calibration = math.exp(2.0 * CALIBRATION_SIGMAS * sigma_calibration)
    return ticks * dt_s / (variance_coeff * range_floor_m**2) * calibration


def poi_increment_violation(
    row_before: np.ndarray, row_after: np.ndarray, cap: float
) -> tuple[int, float] | None:
    """``(POI, increment)`` of the largest per-POI increment of an agent's own share row when it
    exceeds ``cap`` (:func:`poi_increment_cap`), else ``None``."""
    if not math.isfinite(cap) or row_after.size == 0:
        return None
    inc = np.asarray(row_after, dtype=np.float64) - np.asarray(row_before, dtype=np.float64)
    m = int(np.argmax(inc))
    return (m, float(inc[m])) if float(inc[m]) > cap else None
