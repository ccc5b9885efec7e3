"""The radio link model: range gate, Bernoulli loss, Gilbert-Elliott bursts, counters, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.inspection.world import _SEED_CHILDREN, component_seed
from swarm_fdir.wire.linkmodel import LinkModel, LinkOutcome, link_loss_probability

NODES = ("agent-0", "agent-1", "ground")


def _model(**kw) -> LinkModel:
    base = dict(
        radius_m=100.0,
        drop_probability=0.0,
        burst_p_enter=0.0,
        burst_p_exit=1.0,
        latency_ticks=0,
        seed=np.random.SeedSequence(3),
    )
    return LinkModel(NODES, **{**base, **kw})


POS = {"agent-0": np.array([50.0, 0, 0]), "agent-1": np.array([0.0, 60, 0]), "ground": np.zeros(3)}


def _send(model: LinkModel, ticks: int, per_tick: int = 1) -> list[str]:
    out = []
    for _ in range(ticks):
        model.step(POS)
        for _ in range(per_tick):
            out.append(model.transmit("agent-0", "ground").value)
    return out


def test_radius_smaller_than_every_distance_delivers_nothing() -> None:
    model = _model(radius_m=10.0)
    outcomes = _send(model, 200)
    assert set(outcomes) == {"dropped_range"}
    assert model.totals()["dropped_range"] == 200 and model.totals()["in_flight"] == 0


def test_in_range_lossless_delivers_everything() -> None:
    model = _model()
    assert set(_send(model, 100)) == {"delivered"}


@pytest.mark.parametrize("p", [0.1, 0.3, 0.5])
def test_drop_probability_within_binomial_bound(p: float) -> None:
    n = 4000
    model = _model(drop_probability=p)
    delivered = _send(model, n).count("delivered")
    sd = math.sqrt(n * p * (1 - p))
    assert abs(delivered - n * (1 - p)) < 4.5 * sd


def test_counters_add_up() -> None:
    model = _model(drop_probability=0.3, burst_p_enter=0.05, burst_p_exit=0.3)
    rng = np.random.default_rng(0)
    for _ in range(500):
        pos = {k: v * rng.uniform(0.5, 2.5) for k, v in POS.items()}
        model.step(pos)
        for src in NODES:
            for dst in NODES:
                if src != dst and model.transmit(src, dst) is LinkOutcome.DELIVERED:
                    model.delivered(src, dst)
    for c in [*model.per_link().values(), model.totals()]:
        assert (
            c["sent"]
            == c["delivered"]
            + c["dropped_range"]
            + c["dropped_random"]
            + c["dropped_burst"]
            + c["in_flight"]
        )
    t = model.totals()
    assert t["dropped_range"] > 0 and t["dropped_random"] > 0 and t["dropped_burst"] > 0


def test_gilbert_elliott_burst_fraction() -> None:
    """Stationary bad-state fraction is p_enter / (p_enter + p_exit); bursts last ~1/p_exit."""
    enter, exit_ = 0.02, 0.1
    model = _model(burst_p_enter=enter, burst_p_exit=exit_)
    outcomes = _send(model, 20000)
    frac = outcomes.count("dropped_burst") / len(outcomes)
    assert frac == pytest.approx(enter / (enter + exit_), abs=0.04)
    runs, current = [], 0
    for o in outcomes:
        if o == "dropped_burst":
            current += 1
        elif current:
            runs.append(current)
            current = 0
    assert np.mean(runs) == pytest.approx(1 / exit_, rel=0.25)


def test_same_seed_same_pattern_other_seed_differs() -> None:
    a = _send(_model(drop_probability=0.4), 300)
    b = _send(_model(drop_probability=0.4), 300)
    c = _send(_model(drop_probability=0.4, seed=np.random.SeedSequence(4)), 300)
    assert a == b and a != c


def test_link_changes_reported() -> None:
    model = _model()
    model.step(POS)
    far = {**POS, "agent-0": np.array([500.0, 0, 0])}
    changes = model.step(far)
    assert (("agent-0", "ground"), False) in changes
    assert (("agent-0", "agent-1"), False) in changes
    assert (("agent-0", "ground"), True) in model.step(POS)


def test_component_seed_is_the_spawned_child() -> None:
    """``component_seed`` builds the child directly: the same state and grandchildren as
    ``SeedSequence(seed).spawn(...)[index]``, so every random stream is unchanged."""
    for seed in (0, 7, 2**40 + 3):
        spawned = np.random.SeedSequence(seed).spawn(_SEED_CHILDREN)
        for index in (0, 1, 4, _SEED_CHILDREN - 1):
            got, want = component_seed(seed, index), spawned[index]
            assert np.array_equal(got.generate_state(8), want.generate_state(8))
            assert got.spawn_key == want.spawn_key and got.pool_size == want.pool_size
            kids = zip(got.spawn(3), want.spawn(3), strict=True)
            assert all(np.array_equal(a.generate_state(4), b.generate_state(4)) for a, b in kids)
    with pytest.raises(IndexError):
        component_seed(0, _SEED_CHILDREN)


class _ScalarReference:
    """The link model drawn one uniform at a time (the definition the arrays must reproduce)."""

    def __init__(self, nodes: tuple[str, ...], seed: np.random.SeedSequence, **kw) -> None:
        self.kw = kw
        pairs = [(a, b) for a in nodes for b in nodes if a != b]
        self.rng = {
            p: np.random.default_rng(s) for p, s in zip(pairs, seed.spawn(len(pairs)), strict=True)
        }
        self.bad = dict.fromkeys(pairs, False)
        self.up: dict = dict.fromkeys(pairs)

    def step(self, pos: dict) -> list:
        changes = []
        for (a, b), rng in self.rng.items():
            d = float(np.linalg.norm(pos[a] - pos[b])) if a in pos and b in pos else math.inf
            up = d <= self.kw["radius_m"]
            if self.up[(a, b)] is not None and up != self.up[(a, b)]:
                changes.append(((a, b), up))
            self.up[(a, b)] = up
            u = rng.random()
            enter, exit_ = self.kw["burst_p_enter"], self.kw["burst_p_exit"]
            self.bad[(a, b)] = (u >= exit_) if self.bad[(a, b)] else (u < enter)
        return changes

    def transmit(self, src: str, dst: str) -> str:
        u = self.rng[(src, dst)].random()
        if not self.up[(src, dst)]:
            return "dropped_range"
        if self.bad[(src, dst)]:
            return "dropped_burst"
        return "dropped_random" if u < self.kw["drop_probability"] else "delivered"


def test_array_model_draws_exactly_the_scalar_stream() -> None:
    """Thousands of ticks of bursty, lossy traffic at uneven rates per link (so the pre-drawn
    blocks of the links run out at different ticks), nodes lost and back, ranges crossing the
    radius: every outcome and every range change equals the one-draw-at-a-time definition."""
    nodes = tuple(f"agent-{i}" for i in range(6)) + ("ground",)
    kw = dict(radius_m=120.0, drop_probability=0.3, burst_p_enter=0.05, burst_p_exit=0.2)
    model = LinkModel(nodes, latency_ticks=0, seed=np.random.SeedSequence(11), **kw)
    ref = _ScalarReference(nodes, np.random.SeedSequence(11), **kw)
    rng = np.random.default_rng(5)
    base = {n: rng.uniform(-80, 80, size=3) for n in nodes}
    n_changes = 0
    for k in range(3000):
        pos = {n: p * (1 + 0.6 * math.sin(k / 50 + i)) for i, (n, p) in enumerate(base.items())}
        if 500 <= k < 700:
            pos.pop("agent-2")  # lost for a while, then back
        got, want = model.step(pos), ref.step(pos)
        assert got == want
        n_changes += len(got)
        for _ in range(int(rng.integers(0, 4))):
            src, dst = rng.choice(len(nodes), size=2, replace=False)
            assert model.transmit(nodes[src], nodes[dst]).value == ref.transmit(
                nodes[src], nodes[dst]
            )
    assert n_changes > 20
    assert model.range_m[("agent-0", "agent-1")] == float(
        np.linalg.norm(pos["agent-0"] - pos["agent-1"])
    )


# ------------------------------------------------------------ the closed form of a live link
def _enumerated_loss_probability(ticks, p: float, a: float, b: float) -> float:
    """``P(every try lost)`` by summing over every state path of the Gilbert-Elliott chain."""
    import itertools

    pi_b = a / (a + b)
    span = max(ticks) - min(ticks) + 1
    total = 0.0
    for path in itertools.product((0, 1), repeat=span):  # 0 good, 1 bad
        prob = pi_b if path[0] else 1.0 - pi_b
        for prev, nxt in itertools.pairwise(path):
            stay = 1.0 - (b if prev else a)
            prob *= stay if prev == nxt else 1.0 - stay
        for t in ticks:
            prob *= 1.0 if path[t - min(ticks)] else p
        total += prob
    return total


@pytest.mark.parametrize(
    ("ticks", "p", "a", "b"),
    [((0, 2, 4), 0.2, 0.005, 0.21), ((3, 4, 7, 11), 0.3, 0.05, 0.3), ((0, 9), 0.0, 0.2, 0.1)],
)
def test_link_loss_probability_is_the_chains_path_sum(ticks, p, a, b) -> None:
    """The forward recursion equals the sum over every state path of the chain."""
    exact = _enumerated_loss_probability(ticks, p, a, b)
    assert link_loss_probability(ticks, p, a, b) == pytest.approx(exact, rel=1e-12)


def test_link_loss_probability_limits_and_bursts() -> None:
    """No bursts: independent tries, ``p^n``; a burst-prone link makes a second lost window far
    likelier than the first window's loss squared (held-out case 9210's link), and tries far
    apart decorrelate towards that product."""
    loss = link_loss_probability
    assert loss((0, 2, 4), 0.2, 0.0, 1.0) == pytest.approx(0.008)
    assert loss((), 0.2, 0.01, 0.2) == 1.0
    assert loss((0, 5), 0.2, 0.01, 0.0) == 1.0  # a link that never leaves the bad state
    one = loss((0, 2, 4), 0.2, 0.005, 0.21)
    two = loss((0, 2, 4, 6, 8, 10), 0.2, 0.005, 0.21)
    assert two > 5 * one**2
    apart = loss((0, 2, 4, 1000, 1002, 1004), 0.2, 0.005, 0.21)
    assert apart == pytest.approx(one**2, rel=1e-6)


def _monte_carlo_all_lost(ticks, p: float, a: float, b: float, seed: int) -> tuple[float, int]:
    """(share of trials that lost every try at ``ticks``, trials) on :class:`LinkModel` itself.

    Every directed link of a 40-node model is one trial stream (in range, its own generator):
    after a burn-in of ``BURN_IN`` ticks (the chains near their stationary law, the closed
    form's start) each link sends one message at ``ticks`` shifted by ``t0``, for ``TRIALS``
    starts ``t0`` spaced ``SPACING`` ticks apart.
    """
    nodes = tuple(f"agent-{i}" for i in range(40))
    model = LinkModel(
        nodes,
        radius_m=math.inf,
        drop_probability=p,
        burst_p_enter=a,
        burst_p_exit=b,
        latency_ticks=0,
        seed=np.random.SeedSequence(seed),
    )
    pos = {n: np.zeros(3) for n in nodes}
    for _ in range(BURN_IN):
        model.step(pos)
    offsets = set(ticks)
    lost_all = 0
    for _ in range(TRIALS):
        lost = dict.fromkeys(model.pairs, True)
        for k in range(SPACING):
            model.step(pos)
            if k in offsets:
                for pair in model.pairs:
                    lost[pair] &= model.transmit(*pair) is not LinkOutcome.DELIVERED
        lost_all += sum(lost.values())
    n = TRIALS * len(model.pairs)
    return lost_all / n, n


BURN_IN = 200
TRIALS = 20
SPACING = 16


@pytest.mark.parametrize(
    ("ticks", "p", "a", "b"),
    [((0, 2, 4), 0.3, 0.05, 0.3), ((0, 1, 5, 9), 0.4, 0.1, 0.2), ((0, 3), 0.4, 0.0, 1.0)],
)
def test_link_loss_probability_is_the_link_models_loss(ticks, p, a, b) -> None:
    """The closed form against :class:`LinkModel` (Monte Carlo, seeded, ``n`` = 31,200 trials):
    within 4 binomial standard errors, inflated by 1.5 for the correlation of one link's trials
    (16 ticks apart, ``|1 - a - b|^7 < 0.05``). The tolerance is under 12 % of the value, and
    on the bursty links it rejects the independent-tries approximation ``q^n`` (``q`` the
    stationary loss per try), so the test sees the bursts."""
    exact = link_loss_probability(ticks, p, a, b)
    share, n = _monte_carlo_all_lost(ticks, p, a, b, seed=41)
    tolerance = 4.0 * 1.5 * math.sqrt(exact * (1.0 - exact) / n)
    assert abs(share - exact) < tolerance < 0.12 * exact
    q = a / (a + b) + b / (a + b) * p  # stationary loss of one try
    if a > 0:
        assert abs(share - q ** len(ticks)) > tolerance


def test_commands_draw_from_their_own_stream() -> None:
    """Common random numbers: a run that also carries commands and their acks (the recovery's
    traffic) draws the same fate for every other message -- random loss and the burst chains,
    which step on the links' regular streams -- as the run without them; the commands are lost
    at the drop probability."""
    kw = dict(drop_probability=0.3, burst_p_enter=0.05, burst_p_exit=0.3)
    plain, mixed = _model(**kw), _model(**kw)
    regular, regular_mixed, commands = [], [], []
    for k in range(3000):
        plain.step(POS)
        mixed.step(POS)
        regular.append(plain.transmit("agent-0", "ground"))
        if k % 3 == 0:  # a command and its ack, interleaved with the regular traffic
            commands.append(mixed.transmit("ground", "agent-0", command=True))
            commands.append(mixed.transmit("agent-0", "ground", command=True))
        regular_mixed.append(mixed.transmit("agent-0", "ground"))
    assert regular_mixed == regular
    assert LinkOutcome.DROPPED_BURST in regular
    random_lost = commands.count(LinkOutcome.DROPPED_RANDOM)
    live = len(commands) - commands.count(LinkOutcome.DROPPED_BURST)
    assert abs(random_lost / live - 0.3) < 4.5 * math.sqrt(0.3 * 0.7 / live)


def test_a_run_without_commands_draws_as_before() -> None:
    """The regular streams are the comms seed's first children, as before the command streams
    existed (so every run that sends no command keeps its drop pattern)."""
    seed = np.random.SeedSequence(3)
    model = _model(drop_probability=0.5)
    model.step(POS)
    pairs = model.pairs
    link = pairs.index(("agent-0", "ground"))
    expected = np.random.default_rng(np.random.SeedSequence(3).spawn(len(pairs))[link]).random(2)
    u_drop = model.transmit("agent-0", "ground") is LinkOutcome.DROPPED_RANDOM
    assert u_drop == (expected[1] < 0.5)  # draw 0 stepped the burst chain, draw 1 the message
    assert seed.n_children_spawned == 0
