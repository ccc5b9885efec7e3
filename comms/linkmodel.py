"""The radio link model (pure): range gate, Bernoulli loss, Gilbert-Elliott bursts, latency.

Links are directed node pairs (``agent-i -> agent-j``, ``agent-i -> ground``, ``ground ->
agent-i``). For a message sent at tick ``k`` over link ``l``:

1. range gate: dropped (``dropped_range``) if the distance at send time exceeds ``radius_m``;
2. burst: each link carries a two-state Gilbert-Elliott chain stepped once per tick
   (``P(good->bad) = burst_p_enter``, ``P(bad->good) = burst_p_exit``); in the bad state every
   message is dropped (``dropped_burst``);
3. random loss: otherwise dropped with probability ``drop_probability`` (``dropped_random``);
4. else delivered at tick ``k + 1 + latency_ticks``.

Determinism: each directed link owns a generator spawned from the comms seed in a fixed link
order; burst chains step every tick whatever the traffic, and messages draw in a canonical order
(sender order, then the order in the sender's bundle), so the same scenario and seed give the same
drop pattern regardless of process scheduling.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.inspection.vectors import row_norms

OUTCOMES = ("delivered", "dropped_range", "dropped_random", "dropped_burst")


@dataclass
class LinkCounters:
    """Per-link message counters: ``sent = delivered + dropped_* + in_flight``."""

    sent: int = 0
    delivered: int = 0
    dropped_range: int = 0
    dropped_random: int = 0
    dropped_burst: int = 0
    in_flight: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict."""
        return dict(self.__dict__)


@dataclass
class _Link:
    rng: np.random.Generator
    bad: bool = False
    in_range: bool | None = None
    counters: LinkCounters = field(default_factory=LinkCounters)


class LinkModel:
    """State of every directed link between ``nodes``.

    Args:
        nodes: node names in canonical order (agents by id, then ``ground``).
        radius_m, drop_probability, burst_p_enter, burst_p_exit, latency_ticks: see module doc.
        seed: the comms component's ``SeedSequence``.
    """

    def __init__(
        self,
        nodes: tuple[str, ...],
        *,
        radius_m: float,
        drop_probability: float,
        burst_p_enter: float,
        burst_p_exit: float,
        latency_ticks: int,
        seed: np.random.SeedSequence,
    ) -> None:
        self.nodes = nodes
        self.radius_m = radius_m
        self.drop_probability = drop_probability
        self.burst_p_enter = burst_p_enter
        self.burst_p_exit = burst_p_exit
        self.latency_ticks = latency_ticks
        pairs = [(a, b) for a in nodes for b in nodes if a != b]
        seeds = seed.spawn(len(pairs))
        self.links: dict[tuple[str, str], _Link] = {
            pair: _Link(rng=np.random.default_rng(s)) for pair, s in zip(pairs, seeds, strict=True)
        }
        self.range_m: dict[tuple[str, str], float] = {}

    def step(self, pos_m: dict[str, np.ndarray]) -> list[tuple[tuple[str, str], bool]]:
        """Advance every link one tick with node positions ``pos_m`` (LVLH, m).

        Nodes missing from ``pos_m`` (lost) are out of range. Returns the links whose range state
        changed, as ``((src, dst), now_in_range)``, in canonical order.
        """
        present = [n for n in self.nodes if n in pos_m]
        row = {n: i for i, n in enumerate(present)}
        table = _distances_m(np.array([pos_m[n] for n in present], dtype=np.float64))
        changes = []
        for pair, link in self.links.items():
            a, b = pair
            dist = table[row[a]][row[b]] if a in row and b in row else math.inf
            self.range_m[pair] = dist
            in_range = dist <= self.radius_m
            if link.in_range is not None and in_range != link.in_range:
                changes.append((pair, in_range))
            link.in_range = in_range
            u = link.rng.random()
            link.bad = (u >= self.burst_p_exit) if link.bad else (u < self.burst_p_enter)
        return changes

    def transmit(self, src: str, dst: str) -> str:
        """Outcome of one message over ``src -> dst`` at the current tick (see ``OUTCOMES``)."""
        link = self.links[(src, dst)]
        link.counters.sent += 1
        u = link.rng.random()  # drawn for every message, so the stream does not depend on range
        if not link.in_range:
            outcome = "dropped_range"
        elif link.bad:
            outcome = "dropped_burst"
        elif u < self.drop_probability:
            outcome = "dropped_random"
        else:
            outcome = "delivered"
            link.counters.in_flight += 1
            return outcome
        setattr(link.counters, outcome, getattr(link.counters, outcome) + 1)
        return outcome

    def delivered(self, src: str, dst: str) -> None:
        """Record that an in-flight message over ``src -> dst`` reached its receiver."""
        counters = self.links[(src, dst)].counters
        counters.in_flight -= 1
        counters.delivered += 1

    def totals(self) -> dict[str, int]:
        """Counters summed over every link."""
        total = LinkCounters()
        for link in self.links.values():
            for name, value in link.counters.as_dict().items():
                setattr(total, name, getattr(total, name) + value)
        return total.as_dict()

    def per_link(self) -> dict[str, dict[str, int]]:
        """Counters per link, keyed ``"src->dst"``."""
        return {f"{a}->{b}": link.counters.as_dict() for (a, b), link in self.links.items()}


def _distances_m(pos_m: np.ndarray) -> list[list[float]]:
    """``d[a][b] = |pos_a - pos_b|`` for (P, 3) positions, as floats: each equals
    ``float(np.linalg.norm(pos_m[a] - pos_m[b]))`` (the same differences, squared and summed
    left to right: ``inspection.vectors``), for all pairs in three numpy calls instead of one
    ``linalg.norm`` per directed link."""
    if not pos_m.size:
        return []
    diff = pos_m[:, None, :] - pos_m[None, :, :]
    return row_norms(diff.reshape(-1, 3)).reshape(pos_m.shape[0], -1).tolist()
