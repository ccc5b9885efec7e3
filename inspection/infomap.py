"""Information maps with per-source bookkeeping, fused by max (docs/design.md#decomposition).

A map holds, for each source agent ``j``, the cumulative information ``G_j(s)`` it has added to
each POI. The fused information is ``I(s) = 1/w + sum_j G_j(s)`` (paper eq. "information_gain":
information from independent observations adds). Cumulative rows only grow, so fusing a received
row by ``max`` is idempotent and order-free: duplicated, late or reordered shares change nothing.

Quarantine (recovery of a spurious report, ``ground.recovery``): a map built with
``keep_history=True`` remembers, per source, the rows it fused with the time of the share they
came in. :meth:`InformationMap.quarantine` then puts back the source's row as it stood from the
shares up to the evidence time, exactly (the rows are cumulative, so that is their elementwise
max), and from then on counts what the source adds beyond it at a ``weight`` (0: nothing, the
map that never fused the retracted rows; ``1/g``: an information inflated ``g`` times counted
for what it is worth); :meth:`InformationMap.release` (the alarm cleared) fuses back what it
held, less what the weight discounted over the quarantine's span: that part stays off the
source's row from then on (a discount), so a liar that stopped lying gets its later, honest
information back and not its lies (its rows are cumulative maxima: they carry the lies
forward), while an honest source falsely alarmed (weight about 1) loses about nothing; a
quarantine at weight 0 (nothing yet measured of the source's worth) is released whole. The
fused information is recomputed from the rows after either.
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

    def __init__(
        self,
        importance: np.ndarray,
        prior_variance: float,
        n_sources: int,
        *,
        keep_history: bool = False,
    ) -> None:
        self.importance = np.asarray(importance, dtype=np.float64)
        self.prior_information = 1.0 / prior_variance
        self.gains = np.zeros((n_sources, self.importance.size))
        self._information = np.full(self.importance.size, self.prior_information)
        self.keep_history = keep_history
        # per source: (share time [ns], row) of every fused row that changed it (keep_history)
        self._history: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(n_sources)]
        self.quarantined: dict[int, np.ndarray] = {}  # source -> newest raw row held back
        self._kept: dict[int, tuple[np.ndarray, float]] = {}  # source -> (row kept, weight)
        # a released quarantine's part not counted: source -> (discount (M,), raw row (M,))
        self._discount: dict[int, tuple[np.ndarray, np.ndarray]] = {}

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

    def fuse(self, sources: tuple[int, ...], rows: np.ndarray, t_ns: int = 0) -> int:
        """Merge received cumulative rows (elementwise max per source). Returns rows that changed.

        ``t_ns``: the time of the share the rows came in (the history's clock, ``keep_history``).
        A quarantined source's row is held back, not fused.
        """
        changed = 0
        for source, row in zip(sources, rows, strict=True):
            if not 0 <= source < self.gains.shape[0] or row.shape != self.gains[source].shape:
                continue
            if self.keep_history:
                self._history[source].append((t_ns, np.array(row, dtype=np.float64)))
            held = self.quarantined.get(source)
            if held is not None:
                np.maximum(held, row, out=held)
                self._weigh(source)
                continue
            discounted = self._discount.get(source)
            if discounted is not None:  # a released quarantine: its discount stays
                discount, raw = discounted
                if not np.array_equal(np.maximum(raw, row), raw):
                    np.maximum(raw, row, out=raw)
                    new = raw - discount
                    self._information += new - self.gains[source]
                    self.gains[source] = new
                    changed += 1
                continue
            merged = np.maximum(self.gains[source], row)
            if not np.array_equal(merged, self.gains[source]):
                self._information += merged - self.gains[source]
                self.gains[source] = merged
                changed += 1
        return changed

    def row_until(self, source: int, t_ns: int) -> np.ndarray:
        """``source``'s row as fused from the shares of time ``<= t_ns`` (``keep_history``)."""
        row = np.zeros(self.importance.size)
        for t, r in self._history[source]:
            if t <= t_ns:
                np.maximum(row, r, out=row)
        return row

    def _refresh(self) -> None:
        """Recompute the fused information from the rows (after a retraction or a release)."""
        self._information = self.prior_information + self.gains.sum(axis=0)

    def _weigh(self, source: int) -> None:
        """A quarantined source's row: the row kept plus ``weight`` times what came after it."""
        kept, weight = self._kept[source]
        held = self.quarantined[source]
        row = kept if weight == 0.0 else kept + weight * (held - kept)
        discounted = self._discount.get(source)
        self.gains[source] = row if discounted is None else row - discounted[0]
        self._refresh()

    def quarantine(self, source: int, since_t_ns: int, weight: float = 0.0) -> float:
        """Retract ``source``'s rows fused from shares after ``since_t_ns``; from then on count
        what it adds beyond them at ``weight`` in ``[0, 1]`` (0: nothing).

        Returns the information retracted (summed over POIs). Needs ``keep_history``. A source
        already quarantined keeps its retraction; a *larger* weight re-weighs what it added
        since (the ground's first weight is provisional when it had no evidence yet of what the
        source's information is worth: ``ground.core``), a smaller or equal one changes nothing
        (a late copy of the first command must not undo the re-weighing). Returns the change
        of the source's fused information then (<= 0: added back).
        """
        if not self.keep_history:
            raise ValueError("quarantine needs a map built with keep_history=True")
        if not 0 <= source < self.gains.shape[0]:
            return 0.0
        if not 0.0 <= weight <= 1.0:
            raise ValueError(f"quarantine weight {weight!r}: must be in [0, 1]")
        if source in self.quarantined:
            kept, old = self._kept[source]
            if weight <= old:
                return 0.0
            before = float(self.gains[source].sum())
            self._kept[source] = (kept, float(weight))
            self._weigh(source)
            return before - float(self.gains[source].sum())
        before = float(self.gains[source].sum())
        self._kept[source] = (self.row_until(source, since_t_ns), float(weight))
        discounted = self._discount.get(source)  # the raw row (an earlier release's discount
        raw = self.gains[source] if discounted is None else discounted[1]  # stays applied)
        self.quarantined[source] = raw.copy()
        self._weigh(source)
        return before - float(self.gains[source].sum())

    def quarantine_weight(self, source: int) -> float | None:
        """The weight a quarantined source's later information counts at (``None``: free)."""
        kept = self._kept.get(source)
        return None if kept is None else kept[1]

    def release(self, source: int) -> None:
        """End ``source``'s quarantine (a cleared alarm undone): fuse back the rows held, less
        ``(1 - weight)`` of what the source added over the quarantine's span, which stays
        discounted from its row from then on (module doc); at weight 0, everything."""
        held = self.quarantined.pop(source, None)
        if held is None:
            return
        kept, weight = self._kept.pop(source)
        previous = self._discount.get(source)
        discount = np.zeros_like(held) if previous is None else previous[0]
        if weight > 0.0:
            discount = discount + (1.0 - weight) * (held - kept)
        if discount.any():
            self._discount[source] = (discount, held)
            self.gains[source] = held - discount
        else:
            self._discount.pop(source, None)
            self.gains[source] = held
        self._refresh()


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
