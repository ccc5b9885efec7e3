"""Information maps with per-source bookkeeping, fused by max (docs/design.md#decomposition).

A map holds, for each source agent ``j``, the cumulative information ``G_j(s)`` it has added to
each POI. The fused information is ``I(s) = 1/w + sum_j G_j(s)`` (paper eq. "information_gain":
information from independent observations adds). Cumulative rows only grow, so fusing a received
row by ``max`` is idempotent and order-free: duplicated, late or reordered shares change nothing.
"""

from __future__ import annotations

import numpy as np

from swarm_fdir.inspection.information import consensus_weights


class InformationMap:
    """Per-source cumulative information gains over M POIs for S sources.

    Args:
        importance: (M,) POI weights ``phi``.
        prior_variance: ``w``.
        n_sources: number of source agents S.
    """

    def __init__(self, importance: np.ndarray, prior_variance: float, n_sources: int) -> None:
        self.importance = np.asarray(importance, dtype=np.float64)
        self.prior_information = 1.0 / prior_variance
        self.gains = np.zeros((n_sources, self.importance.size))
        self._information = np.full(self.importance.size, self.prior_information)

    @property
    def information(self) -> np.ndarray:
        """(M,) fused information ``I(s)``."""
        return self._information

    def variance(self) -> np.ndarray:
        """(M,) fused variance ``V = 1/I``."""
        return 1.0 / self._information

    def cost(self) -> float:
        """``H = sum phi V`` of the fused map."""
        return float(np.dot(self.importance, 1.0 / self._information))

    def add(self, source: int, delta_information: np.ndarray) -> None:
        """Add (M,) new information observed by ``source``."""
        self.gains[source] += delta_information
        self._information += delta_information

    def fuse(self, sources: tuple[int, ...], rows: np.ndarray) -> int:
        """Merge received cumulative rows (elementwise max per source). Returns rows that changed."""
        changed = 0
        for source, row in zip(sources, rows, strict=True):
            if not 0 <= source < self.gains.shape[0] or row.shape != self.gains[source].shape:
                continue
            merged = np.maximum(self.gains[source], row)
            if not np.array_equal(merged, self.gains[source]):
                self._information += merged - self.gains[source]
                self.gains[source] = merged
                changed += 1
        return changed


class ContributionTracker:
    """An agent's cumulative contribution ``H_i`` with ``psi = V^2`` frozen at consensus epochs.

    ``H_i(t) = sum over epochs e of sum_s phi psi_e dI_i`` (paper eq. "decomposed_cost"); ``H_i >= 0``
    and grows with progress.
    """

    def __init__(self, importance: np.ndarray, information_epoch: np.ndarray) -> None:
        self.importance = importance
        self._freeze(information_epoch)
        self.h_i = 0.0
        self.epoch = 0

    def _freeze(self, information_epoch: np.ndarray) -> None:
        self.psi = consensus_weights(information_epoch)
        # phi psi, formed once per epoch: ``contribution`` evaluates ``(phi * psi) * dI`` in this
        # order anyway, so the per-tick product is the same
        self._weight = self.importance * self.psi

    def new_epoch(self, information_epoch: np.ndarray) -> None:
        """Freeze ``psi = V^2`` from the map at this consensus epoch."""
        self._freeze(information_epoch)
        self.epoch += 1

    def add(self, delta_information: np.ndarray) -> float:
        """Account (M,) new own information; returns the increment of ``H_i``
        (``contribution(phi, psi, dI)`` with ``phi psi`` formed at the epoch)."""
        inc = float((self._weight * delta_information).sum(axis=-1))
        self.h_i += inc
        return inc
