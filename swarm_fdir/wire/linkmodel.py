"""The radio link model (pure): range gate, Bernoulli loss, Gilbert-Elliott bursts, latency.

Links are directed node pairs (``agent-i -> agent-j``, ``agent-i -> ground``, ``ground ->
agent-i``). For a message sent at tick ``k`` over link ``l``:

1. range gate: dropped (``dropped_range``) if the distance at send time exceeds ``radius_m``;
2. burst: each link carries a two-state Gilbert-Elliott chain stepped once per tick
   (``P(good->bad) = burst_p_enter``, ``P(bad->good) = burst_p_exit``); in the bad state every
   message is dropped (``dropped_burst``);
3. random loss: otherwise dropped with probability ``drop_probability`` (``dropped_random``);
4. else delivered at tick ``k + 1 + latency_ticks``.

:func:`link_loss_probability` is the model's closed form for a live link: the probability that
every try at given ticks is lost (the ground's transmitter-loss monitor uses it).

Determinism: each directed link owns a generator spawned from the comms seed in a fixed link
order; burst chains step every tick whatever the traffic, and messages draw in a canonical order
(sender order, then the order in the sender's bundle), so the same scenario and seed give the same
drop pattern regardless of process scheduling.

Common random numbers across runs: the ground's commands and the agents' acknowledgements of
them (``Command``, ``CommandAck``: the recovery's traffic) draw their random loss from a second
generator per link (:data:`COMMAND_STREAM`), so a run with recovery on and its twin with it off
-- or a faulty run and its fault-free twin -- draw the same fate for every other message (the
same reports, shares and acks meet the same drops and the same burst chains) until the
recovery changes what the swarm sends or where it flies. With one stream per link, the first
command shifted every later draw on its link: at 39 % loss the ground of suite case 2420's
liar run lacked a healthy agent's last share that its twin received, and its final map was 6 %
further from the twin's than the quarantine itself left it (``docs/campaigns.md``, "Paired
runs: the recovery's traffic on its own streams"). A run that sends no command draws exactly as
before.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.inspection.vectors import row_norms


class LinkOutcome(enum.Enum):
    """What became of one message over a link (steps 1-4 of the module doc); the value is its
    counter's name in the summary (``comms.totals``, ``comms.per_link``)."""

    DELIVERED = "delivered"
    DROPPED_RANGE = "dropped_range"
    DROPPED_RANDOM = "dropped_random"
    DROPPED_BURST = "dropped_burst"


@dataclass
class LinkCounters:
    """Per-link message counters: ``sent = delivered + dropped_* + in_flight``.

    ``outcomes`` counts each :class:`LinkOutcome`; a delivered message is counted when it
    reaches its receiver (until then it is ``in_flight``)."""

    sent: int = 0
    outcomes: dict[LinkOutcome, int] = field(default_factory=lambda: dict.fromkeys(LinkOutcome, 0))
    in_flight: int = 0

    def add(self, other: LinkCounters) -> None:
        """Add ``other``'s counts to these."""
        self.sent += other.sent
        self.in_flight += other.in_flight
        for outcome, count in other.outcomes.items():
            self.outcomes[outcome] += count

    def as_dict(self) -> dict[str, int]:
        """The counters as a plain dict: ``sent``, one key per outcome (its value), ``in_flight``."""
        return {
            "sent": self.sent,
            **{outcome.value: count for outcome, count in self.outcomes.items()},
            "in_flight": self.in_flight,
        }


DRAW_BLOCK = 128  # uniforms pre-drawn per link and refill (memory: links x 128 x 8 bytes)

COMMAND_STREAM = 1
"""The spawn key appended to the comms seed's for the links' command generators (module doc)."""


class _Uniforms:
    """Each link's stream of uniforms, pre-drawn in blocks from its own generator.

    ``Generator.random(size=B)`` gives the values of ``B`` successive ``random()`` calls, so a
    link consumes exactly the stream it would draw one by one: the burst chains of all links can
    step as arrays (:meth:`take_all`) and a message takes the next value of its link (:meth:`take`)
    with the same drop pattern as the scalar draws.
    """

    def __init__(self, rngs: list[np.random.Generator]) -> None:
        self._rngs = rngs
        self._block = np.stack([r.random(DRAW_BLOCK) for r in rngs]) if rngs else np.empty((0, 0))
        self._next = np.zeros(len(rngs), dtype=np.int64)
        self._rows = np.arange(len(rngs))

    def _refill(self, links: np.ndarray) -> None:
        for link in links.tolist():
            self._block[link] = self._rngs[link].random(DRAW_BLOCK)
            self._next[link] = 0

    def take_all(self) -> np.ndarray:
        """(L,) the next uniform of every link."""
        spent = self._next == DRAW_BLOCK
        if spent.any():
            self._refill(np.flatnonzero(spent))
        u = self._block[self._rows, self._next]
        self._next += 1
        return u

    def take(self, link: int) -> float:
        """The next uniform of one link."""
        i = int(self._next[link])
        if i == DRAW_BLOCK:
            self._refill(np.array([link]))
            i = 0
        self._next[link] = i + 1
        return float(self._block[link, i])


class LinkModel:
    """State of every directed link between ``nodes``.

    Link state lives in arrays over the links in canonical order (``pairs``), so a tick costs a
    few numpy calls at any swarm size (the comms proxy steps quiet ticks in bursts: ``step`` is
    on the lockstep's chain at each mail tick).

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
        self.pairs = tuple((a, b) for a in nodes for b in nodes if a != b)
        # the command streams' root is derived, not spawned: spawning would move the seed's
        # child counter, and the regular streams are the first len(pairs) children as before
        self._command_root = np.random.SeedSequence(
            seed.entropy, spawn_key=(*seed.spawn_key, COMMAND_STREAM)
        )
        seeds = seed.spawn(len(self.pairs))
        self._link = {pair: i for i, pair in enumerate(self.pairs)}
        self._uniforms = _Uniforms([np.random.default_rng(s) for s in seeds])
        self._command_uniforms: _Uniforms | None = None  # drawn at the first command
        row = {n: i for i, n in enumerate(nodes)}
        self._src = np.array([row[a] for a, _ in self.pairs], dtype=np.int64)
        self._dst = np.array([row[b] for _, b in self.pairs], dtype=np.int64)
        self._bad = np.zeros(len(self.pairs), dtype=bool)
        self._in_range: np.ndarray | None = None  # unknown before the first step
        self._dist_m = np.full(len(self.pairs), math.inf)
        self.counters = [LinkCounters() for _ in self.pairs]

    @property
    def range_m(self) -> dict[tuple[str, str], float]:
        """Distance of every link at the last step [m] (``inf`` if an end is lost)."""
        return dict(zip(self.pairs, self._dist_m.tolist(), strict=True))

    def step(self, pos_m: dict[str, np.ndarray]) -> list[tuple[tuple[str, str], bool]]:
        """Advance every link one tick with node positions ``pos_m`` (LVLH, m).

        Nodes missing from ``pos_m`` (lost) are out of range. Returns the links whose range state
        changed, as ``((src, dst), now_in_range)``, in canonical order.
        """
        self._dist_m = _link_distances_m(pos_m, self.nodes, self._src, self._dst)
        in_range = self._dist_m <= self.radius_m
        changes = []
        if self._in_range is not None:
            changes = [
                (self.pairs[i], bool(in_range[i]))
                for i in np.flatnonzero(in_range != self._in_range).tolist()
            ]
        self._in_range = in_range
        u = self._uniforms.take_all()
        self._bad = np.where(self._bad, u >= self.burst_p_exit, u < self.burst_p_enter)
        return changes

    def transmit(self, src: str, dst: str, *, command: bool = False) -> LinkOutcome:
        """Outcome of one message over ``src -> dst`` at the current tick; ``command``: a
        recovery message (a command or its acknowledgement), whose random loss is drawn from
        the link's command stream (module doc). Range and bursts gate both alike."""
        link = self._link[(src, dst)]
        counters = self.counters[link]
        counters.sent += 1
        if command:
            if self._command_uniforms is None:
                children = self._command_root.spawn(len(self.pairs))
                self._command_uniforms = _Uniforms([np.random.default_rng(s) for s in children])
            u = self._command_uniforms.take(link)
        else:
            u = self._uniforms.take(link)  # drawn for every message: the stream ignores range
        if self._in_range is None or not self._in_range[link]:
            outcome = LinkOutcome.DROPPED_RANGE
        elif self._bad[link]:
            outcome = LinkOutcome.DROPPED_BURST
        elif u < self.drop_probability:
            outcome = LinkOutcome.DROPPED_RANDOM
        else:
            counters.in_flight += 1
            return LinkOutcome.DELIVERED
        counters.outcomes[outcome] += 1
        return outcome

    def delivered(self, src: str, dst: str) -> None:
        """Record that an in-flight message over ``src -> dst`` reached its receiver."""
        counters = self.counters[self._link[(src, dst)]]
        counters.in_flight -= 1
        counters.outcomes[LinkOutcome.DELIVERED] += 1

    def totals(self) -> dict[str, int]:
        """Counters summed over every link."""
        total = LinkCounters()
        for counters in self.counters:
            total.add(counters)
        return total.as_dict()

    def per_link(self) -> dict[str, dict[str, int]]:
        """Counters per link, keyed ``"src->dst"``."""
        return {
            f"{a}->{b}": c.as_dict() for (a, b), c in zip(self.pairs, self.counters, strict=True)
        }


def link_loss_probability(
    try_ticks: Iterable[int], drop_probability: float, burst_p_enter: float, burst_p_exit: float
) -> float:
    """``P(every try at try_ticks is lost)`` on a live link of :class:`LinkModel` (in range).

    The link is a two-state Gilbert-Elliott chain stepped once per tick (``P(G->B) = a =
    burst_p_enter``, ``P(B->G) = b = burst_p_exit``); in the bad state every message is lost, in
    the good one each with ``p = drop_probability``, independently. Forward recursion from the
    chain's stationary law ``pi = (b, a) / (a + b)`` over the sorted tries: ``v <- v M^d`` for
    the ``d`` ticks since the previous try, then ``v <- v diag(p, 1)`` (lost); the result is
    ``sum(v)``. ``M^d = 1 pi + lambda^d (I - 1 pi)`` with ``lambda = 1 - a - b`` (closed form).
    Starting from ``pi`` is conservative after a delivered message: a delivery means the good
    state, from which the bad one's probability rises towards ``pi_B`` (``lambda >= 0``), never
    above it. ``a = 0``: the link is always good (``p^n``); ``b = 0 < a``: always bad at
    stationarity (1). The ground's silence monitor reads it (``ground.fdir``); the tests check
    it against :class:`LinkModel` itself (Monte Carlo) and against a sum over the chain's paths.
    """
    ticks = sorted(int(t) for t in try_ticks)
    if not ticks:
        return 1.0
    p = min(max(float(drop_probability), 0.0), 1.0)
    a, b = float(burst_p_enter), float(burst_p_exit)
    if a <= 0.0:
        return p ** len(ticks)
    if b <= 0.0:
        return 1.0
    pi_b = a / (a + b)
    lam = 1.0 - a - b
    vg, vb = (1.0 - pi_b) * p, pi_b  # after the first try, lost
    log_scale = 0.0
    for prev, t in zip(ticks, ticks[1:], strict=False):
        total = (
            vg + vb
        )  # v is kept normalised (its scale in log_scale), so this is 1 after the first
        if total <= 0.0:
            return 0.0
        decay = lam ** (t - prev)
        # v M^d = total * pi + decay * (v - total * pi), then lost: diag(p, 1)
        vg = p * (total * (1.0 - pi_b) + decay * (vg - total * (1.0 - pi_b)))
        vb = total * pi_b + decay * (vb - total * pi_b)
        log_scale += math.log(vg + vb)
        vg, vb = vg / (vg + vb), vb / (vg + vb)
    return math.exp(log_scale) * (vg + vb)


def _link_distances_m(
    pos_m: dict[str, np.ndarray], nodes: tuple[str, ...], src: np.ndarray, dst: np.ndarray
) -> np.ndarray:
    """(L,) ``|pos_src - pos_dst|`` per link, ``inf`` where an end is missing from ``pos_m``.

    Each equals ``float(np.linalg.norm(pos_m[a] - pos_m[b]))`` (the same difference, squared and
    summed left to right: ``inspection.vectors.row_norms``)."""
    if not src.size:
        return np.empty(0)
    present = np.array([n in pos_m for n in nodes])
    table = np.zeros((len(nodes), 3))
    for i, n in enumerate(nodes):
        if present[i]:
            table[i] = pos_m[n]
    dist = row_norms(table[src] - table[dst])
    dist[~(present[src] & present[dst])] = math.inf
    return dist
