"""The radio link model: range gate, Bernoulli loss, Gilbert-Elliott bursts, counters, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.comms.linkmodel import LinkModel
from swarm_fdir.inspection.world import _SEED_CHILDREN, component_seed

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
            out.append(model.transmit("agent-0", "ground"))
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
                if src != dst and model.transmit(src, dst) == "delivered":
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
            assert model.transmit(nodes[src], nodes[dst]) == ref.transmit(nodes[src], nodes[dst])
    assert n_changes > 20
    assert model.range_m[("agent-0", "agent-1")] == float(
        np.linalg.norm(pos["agent-0"] - pos["agent-1"])
    )
