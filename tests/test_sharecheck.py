"""The exact share-consistency test (``ground.sharecheck``): an honest agent's reports can never
exceed the bound its own shares imply -- with lost, duplicated and reordered shares, lost reports,
neighbours' rows fused at random ticks -- and a liar that scales its reported increments is
caught. The agent side is the agent core's own bookkeeping (``InformationMap``,
``ContributionTracker``) driven in the core's order (fuse, epoch, measure, report)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from swarm_fdir.ground.sharecheck import ShareLedger, max_weighted_fill
from swarm_fdir.inspection.infomap import ContributionTracker, InformationMap


def test_max_weighted_fill_is_the_fractional_knapsack_optimum() -> None:
    w = np.array([0.5, 3.0, 1.0, 2.0])
    caps = np.array([1.0, 0.5, 2.0, 1.0])
    # largest weights first: 0.5 at 3, 1 at 2, then 1 at 1 -> 1.5 + 2 + 1 = 4.5
    assert max_weighted_fill(w, caps, 2.5) == pytest.approx(4.5)
    assert max_weighted_fill(w, caps, 0.0) == 0.0
    assert max_weighted_fill(w, None, 2.0) == pytest.approx(6.0)
    # beyond the caps (rounding): the rest at the largest weight, still an upper bound
    assert max_weighted_fill(w, caps, 5.0) == pytest.approx(float(w @ caps) + 3.0 * 0.5)
    # against brute force over vertices of the feasible set on a grid of random cases
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = rng.uniform(0, 1, 5)
        caps = rng.uniform(0, 1, 5)
        total = rng.uniform(0, caps.sum())
        best = 0.0
        for perm in itertools.permutations(range(5)):
            left, val = total, 0.0
            for k in perm:
                y = min(caps[k], left)
                val += w[k] * y
                left -= y
            best = max(best, val)
        assert max_weighted_fill(w, caps, total) == pytest.approx(best, rel=1e-12)


def _mission(seed: int, liar: float = 1.0, liar_from: int = 10**9, *, n_pois: int = 60):
    """An agent's bookkeeping over a random mission, as the agent core does it.

    Returns its shares ``(epoch_tick, sources, rows)`` and reports ``(tick, h_i, gain_sum)``.
    The gains are random (bursty visibility, a few POIs per tick, sometimes none), neighbours'
    rows arrive at random ticks; a liar multiplies its reported increments from ``liar_from``.
    """
    rng = np.random.default_rng(seed)
    n_agents, me = 4, 1
    report_every = int(rng.integers(3, 9))
    consensus_every = report_every * int(rng.integers(2, 6))
    phi = rng.uniform(0.2, 2.0, n_pois)
    amap = InformationMap(phi, 1.0, n_agents)
    tracker = ContributionTracker(phi, amap.information)
    neighbours = np.zeros((n_agents, n_pois))
    reported, gain_sum = 0.0, 0.0
    shares, reports = [], []
    for k in range(consensus_every * 12):
        # 1. radio: neighbours' cumulative rows (max-fused), at random ticks
        if rng.random() < 0.2:
            neighbours[[j for j in range(n_agents) if j != me]] += rng.exponential(
                0.5, (n_agents - 1, n_pois)
            ) * (rng.random((n_agents - 1, n_pois)) < 0.1)
            src = tuple(j for j in range(n_agents) if j != me)
            amap.fuse(src, neighbours[list(src)])
        # 2. epoch: psi frozen on the map the share carries (before this tick's measurement)
        if k % consensus_every == 0 and k > 0:
            tracker.new_epoch(amap.information)
            shares.append((k, tuple(range(n_agents)), amap.gains.copy()))
        # 3. measurement: a few POIs, rates spanning decades (near and far images)
        delta = np.zeros(n_pois)
        if rng.random() < 0.8:
            seen = rng.choice(n_pois, size=int(rng.integers(1, 8)), replace=False)
            delta[seen] = 10 ** rng.uniform(-2, 2, seen.size)
        amap.add(me, delta)
        inc = tracker.add(delta)
        reported += (liar if k >= liar_from else 1.0) * inc
        gain_sum += float(delta.sum())
        # 5. report
        if k % report_every == 0 and k > 0:
            reports.append((k, reported, gain_sum))
    return (phi, shares, reports), consensus_every


def _run_ledger(seed, mission, *, keep_share=0.5, keep_report=0.7, shuffle=True):
    """Feed a ledger what a lossy, reordering link delivers; return every verdict on the way."""
    phi, shares, reports = mission
    rng = np.random.default_rng(seed + 1000)
    ledger = ShareLedger(phi, 1.0, agent=1, n_ops=6 * 10_000 + phi.size + 16)
    held: list[tuple[int, float, float]] = []
    arrivals = [("share", s) for s in shares if rng.random() < keep_share]
    arrivals += [("share", s) for s in shares if rng.random() < 0.1]  # duplicates
    arrivals += [("report", r) for r in reports if rng.random() < keep_report]
    arrivals.sort(key=lambda a: a[1][0] + (rng.integers(0, 40) if shuffle else 0))
    verdicts = []
    for kind, item in arrivals:
        if kind == "share":
            ledger.add(*item)
        else:
            held = sorted({*held, item})
        v = ledger.check(held)
        if v is not None:
            verdicts.append(v)
    return verdicts


@pytest.mark.parametrize("seed", range(12))
def test_an_honest_agent_never_exceeds_its_share_bound(seed) -> None:
    """Every delivery pattern (loss, duplicates, reordering, late reports), all shares and all
    reports too: the claim stays at or below the bound (and the bound is not vacuous: the
    tightest pair is within a few per cent of it)."""
    mission, _ = _mission(seed)
    for keep_share, keep_report, shuffle in ((1.0, 1.0, False), (0.5, 0.7, True), (0.3, 0.5, True)):
        verdicts = _run_ledger(
            seed, mission, keep_share=keep_share, keep_report=keep_report, shuffle=shuffle
        )
        assert verdicts
        assert all(v.excess <= 0 for v in verdicts), max(v.excess for v in verdicts)
    full = _run_ledger(seed, mission, keep_share=1.0, keep_report=1.0, shuffle=False)
    assert max(v.claim / v.bound for v in full if v.bound > 0) > 0.95


@pytest.mark.parametrize("seed", range(6))
def test_a_liar_scaling_its_increments_is_caught(seed) -> None:
    """A 1.3x liar from the middle of the mission, all shares and reports delivered."""
    mission, consensus_every = _mission(seed, liar=1.3, liar_from=consensus_every_for(seed) * 5)
    verdicts = _run_ledger(seed, mission, keep_share=1.0, keep_report=1.0, shuffle=False)
    assert any(v.excess > 0 for v in verdicts)
    caught = next(v for v in verdicts if v.excess > 0)
    assert caught.end_tick >= consensus_every * 5


def consensus_every_for(seed: int) -> int:
    """The consensus interval ``_mission`` draws for ``seed`` (its first two draws)."""
    rng = np.random.default_rng(seed)
    report_every = int(rng.integers(3, 9))
    return report_every * int(rng.integers(2, 6))


def test_the_rounding_margin_is_numerical() -> None:
    """``8 N eps`` for an orbit of 1 s ticks with 12 agents and 3,000 POIs: far below 1e-6."""
    ledger = ShareLedger(np.ones(3000), 1.0, agent=0, n_ops=14 * 5700 + 3000 + 16)
    assert ledger.rel_margin < 2e-10


# --------------------------------------------------------------------------- transmitter loss
def test_silence_confirmed_reduces_to_the_ground_rule_and_adds_neighbour_evidence() -> None:
    from swarm_fdir.ground.silence import silence_confirmed, silence_run_needed

    for p in (0.05, 0.3, 0.5):
        n = silence_run_needed(p, 2)
        assert silence_confirmed(n, p, 0, 0.5, 2) and not silence_confirmed(n - 1, p, 0, 0.5, 2)
    # at 50 % loss on both: 14 misses of any kind (0.5^14 < 1e-4 < 0.5^13)
    assert silence_confirmed(7, 0.5, 7, 0.5, 2) and not silence_confirmed(7, 0.5, 6, 0.5, 2)
    # the budget shared with 3 neighbour trials per window: 1e-4 / 4 needs 16 (0.5^16 < 2.5e-5)
    assert silence_confirmed(8, 0.5, 8, 0.5, 2, 3.0)
    assert not silence_confirmed(8, 0.5, 7, 0.5, 2, 3.0)
    assert not silence_confirmed(0, 0.5, 1, 1e-9, 2)  # never below the persistence


def test_silence_confirmed_follows_burst_correlated_windows() -> None:
    """Bursts: a window after a lost window is lost with ``q > p``; the run needs
    ``p q^(n-1) < 1e-4`` -- at p = 0.05, q = 0.5: 10 windows instead of 4."""
    from swarm_fdir.ground.silence import silence_confirmed, silence_run_needed

    assert silence_run_needed(0.05, 2) == 4
    assert silence_confirmed(4, 0.05, 0, 0.5, 2, p_ground_after_miss=0.05)  # independent
    assert silence_confirmed(4, 0.05, 0, 0.5, 2, p_ground_after_miss=0.01)  # never below p
    assert not silence_confirmed(9, 0.05, 0, 0.5, 2, p_ground_after_miss=0.5)
    assert silence_confirmed(10, 0.05, 0, 0.5, 2, p_ground_after_miss=0.5)


def test_loss_after_loss_is_learnt_from_closed_runs_only() -> None:
    """An open run (maybe a dead transmitter) never raises ``q``; a run a report closed does:
    a run of L lost windows gives L windows after a loss, L - 1 of them lost."""
    from scipy.special import betaincinv

    from swarm_fdir.ground.silence import SilenceMonitor
    from swarm_fdir.ground.state import AgentFdirState

    det = SilenceMonitor.__new__(SilenceMonitor)
    det.after_miss = [0, 0]
    det.state = [AgentFdirState(opportunities=100, misses=5) for _ in range(3)]
    p = det.ground_loss_rate()
    assert det.ground_loss_after_miss() == pytest.approx(p)  # the independent prior
    det.state[0].open_loss_run = 6
    assert det.ground_loss_after_miss() == pytest.approx(p)  # open: not evidence
    det.close_loss_run(det.state[0])
    assert det.after_miss == [5, 6] and det.state[0].open_loss_run == 0
    # the 95 % Jeffreys bound: above the posterior mean (5 + 0.5) / 7, below 1
    q = det.ground_loss_after_miss()
    assert (5 + 0.5) / 7 < q < 1.0
    assert q == pytest.approx(float(betaincinv(5.5, 1.5, 0.95)))


def _detector_with_shadow(ticks: int):
    from pathlib import Path

    from swarm_fdir.ground import node as ground_node
    from swarm_fdir.scenario import load_scenario

    root = Path(__file__).resolve().parents[1]
    s = load_scenario(
        root / "scenarios" / "short.toml",
        overrides={"target.n_pois": 100, "time.duration_s": 1200.0, "comms.radius_m": 2000.0},
    )
    det = ground_node.build_core(s).detector
    for _ in range(ticks):
        det.shadow.step()
    return det


def _epochs_of_shares(det, gains, senders) -> list:
    """Drive ``det``'s silence monitor through the consensus epochs of 1000 ticks: at epoch
    ``e`` every agent ``j`` with ``gains(e, j)`` gains 1 on every POI, then each of
    ``senders(e)`` (in that order) delivers its share of the swarm's rows; the events raised."""
    c = det.shadow.consensus_every
    rows = np.zeros((det.n, det.world.pois.count))
    events = []
    for e in range(1, 1000 // c):
        for j in range(det.n):
            if gains(e, j):
                rows[j] += 1.0
        for sender in senders(e):
            events += det.silence.neighbour_evidence(
                sender, e * c, tuple(range(det.n)), rows.copy(), 0
            )
    return events


def test_neighbour_shares_show_a_dead_transmitter_and_never_a_live_one() -> None:
    """Neighbours' shares of each epoch carry every live agent's newer row; a dead agent's row
    stays frozen, which the evidence counts until the loss the other links show cannot explain
    it; live agents are never flagged."""
    det = _detector_with_shadow(1000)
    n = det.n
    # agent 1's transmitter dies after epoch 3: its row freezes and it sends nothing more
    events = _epochs_of_shares(
        det,
        gains=lambda e, j: j != 1 or e < 4,
        senders=lambda e: [j for j in range(n) if j != 1 or e < 4],
    )
    raised = [ev for ev in events if ev.kind == "alarm_raised"]
    assert [(ev.agent, ev.type) for ev in raised] == [(1, "transmitter_loss")]
    st = det.state[1]
    assert st.alarms[0]["features"]["stale_neighbour_shares"] >= 2
    assert all(not det.state[i].alarms for i in range(n) if i != 1)
    assert all(det.state[i].neighbour_stale == 0 for i in range(n) if i != 1)


def test_the_shadow_fuses_the_shares_a_report_names_and_only_the_grounds_copies() -> None:
    """Isolation: a report's ``fused_shares`` pulls the ground's own copy of each named
    neighbour share into the reporter's shadow (max per source, its own row untouched); a
    share the ground does not hold, or one named twice, changes nothing more."""
    import dataclasses

    from tests.test_schema import _report

    det = _detector_with_shadow(ticks=3)
    m = det.shadow.m
    rows = np.vstack([np.full(m, 0.25), np.full(m, 2.0), np.zeros((det.n - 2, m))])
    det._hold_share(1, 300, tuple(range(det.n)), rows)
    before = det.shadow.gains[0].copy()
    # agent 2's share of 600 never reached the ground
    report = _report(src="agent-0", agent=0, fused_shares=(1, 300, 2, 600))
    det._fuse_named_shares(0, report)
    after = det.shadow.gains[0]
    assert np.array_equal(after[0], before[0])  # its own row stays its own
    assert np.all(after[1] == np.maximum(before[1], 2.0))
    assert np.array_equal(after[2:], before[2:])
    assert det.fused_into[0] == {(1, 300)}
    det._fuse_named_shares(0, dataclasses.replace(report, fused_shares=(1, 300)))
    assert np.array_equal(det.shadow.gains[0], after)


def test_silence_confirmed_takes_the_link_models_run_probability() -> None:
    """Given the link model's probability of the ground's run, the measured ``p_g q^(n-1)``
    is not used: a run the model finds likely (a burst) is no silence however small ``p_g``."""
    from swarm_fdir.ground.silence import silence_confirmed

    assert silence_confirmed(2, 0.0088, 0, 0.5, 2)  # measured only: 0.0088^2 < 1e-4
    assert not silence_confirmed(2, 0.0088, 0, 0.5, 2, p_ground_run=3e-3)
    assert silence_confirmed(2, 0.5, 0, 0.5, 2, p_ground_run=6e-6)
    assert not silence_confirmed(1, 0.5, 0, 0.5, 2, p_ground_run=1e-9)  # the persistence
    assert silence_confirmed(1, 0.5, 1, 0.5, 2, 1.0, p_ground_run=1e-9)  # with a neighbour


def test_the_link_models_budget_is_per_agent_orbit() -> None:
    """``link_model_budget``: ``1e-5`` per agent-orbit spread over its report windows (5.3e-8
    per window at 30 s windows in a 95-min orbit), the measured rule keeps its own ``1e-4`` per window."""
    from swarm_fdir.ground.silence import (
        SILENCE_FALSE_ALARM_PER_ORBIT,
        link_model_budget,
    )

    assert link_model_budget(5700.0, 30.0) == pytest.approx(SILENCE_FALSE_ALARM_PER_ORBIT / 190)
    assert link_model_budget(5700.0, 120.0) == pytest.approx(4 * link_model_budget(5700.0, 30.0))
    assert link_model_budget(5700.0, 30.0) == pytest.approx(1e-5 / 190)
    assert link_model_budget(5700.0, 5700.0) == pytest.approx(SILENCE_FALSE_ALARM_PER_ORBIT)


def test_a_live_agent_whose_row_stalls_is_never_convicted_by_late_neighbour_evidence() -> None:
    """Agent 1 sends its own share every epoch (a proof of life at the epoch tick) but gains
    nothing, so every neighbour holds its row stale. Each neighbour trial is dated at the previous
    epoch, before that proof of life: it joins no silence run (``AgentFdirState.miss``) and agent 1
    is never flagged, however many neighbours report it stale (held-out case 13403). The stale
    rows still count as link trials."""
    det = _detector_with_shadow(1000)
    n = det.n
    # agent 1 gains nothing; its share comes first: the proof of life at e * c precedes the
    # neighbours' trials
    events = _epochs_of_shares(
        det, gains=lambda e, j: j != 1, senders=lambda e: [1, *(j for j in range(n) if j != 1)]
    )
    assert not [ev for ev in events if ev.kind == "alarm_raised"]
    st = det.state[1]
    assert st.neighbour_stale > 0 and st.neighbour_run == 0 and not st.alarms


def test_a_miss_dated_before_the_last_proof_of_life_is_not_added() -> None:
    """``AgentFdirState.miss``: a miss at or before the newest ``alive_at`` tick is refused; a
    later one joins the run; a later proof of life removes it."""
    from swarm_fdir.ground.state import AgentFdirState

    st = AgentFdirState()
    assert st.miss(30, neighbour=False) and st.silence_run == 1
    st.alive_at(60)
    assert st.silence_run == 0
    assert not st.miss(60, neighbour=True) and not st.miss(30, neighbour=False)
    assert st.miss(90, neighbour=True) and st.neighbour_run == 1
    st.alive_at(45)  # an old proof of life: the later miss stays, the newest proof is kept
    assert st.neighbour_run == 1 and st.last_alive_tick == 60
