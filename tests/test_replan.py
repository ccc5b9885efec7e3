"""Re-plans after a recovery (issues 33/34): the replan command, the ground's adoption rule
(a refused or late plan is re-timed, never followed), the passivation's safe-set check on an
analytic HCW case, and end-to-end runs on the short scenario (docs/fdir.md "Recovery",
docs/planning.md "Re-planning after a recovery")."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.agents import recovery as _handlers  # noqa: F401  (registers the handlers)
from swarm_fdir.agents.commands import CommandLog
from swarm_fdir.ground.replan import MixCheck, ReplanManager
from swarm_fdir.inspection.flight import AgentFlight
from swarm_fdir.inspection.orbits import Pro, hcw_stm, mean_motion_rad_s, pro_state_lvlh
from swarm_fdir.planning.replan import (
    AgentReplan,
    Replan,
    coast_positions_lvlh_m,
    flight_on_pros,
    mixed_adoption_violations,
    passivation_violations,
    worse_than_plan,
)
from swarm_fdir.planning.safe_set import SafeSet
from swarm_fdir.scenario import FaultSpec, RecoveryConfig, load_scenario
from swarm_fdir.wire.commands import FlyPlan, parse_args
from swarm_fdir.wire.recovery_commands import Replan as ReplanArgs
from swarm_fdir.wire.schema import Command

ROOT = Path(__file__).resolve().parents[1]
N_RAD_S = 0.0011
DT = 1.0


# ---------------------------------------------------------------------------- the command
def _args(**kw) -> ReplanArgs:
    base = dict(
        from_tick=100,
        base=0,
        version=1,
        pro=(30.0, 0.0, 10.0, 0.1, 0.2),
        burn_ticks=(100, 150),
        dv_lvlh_mps=((0.01, 0.0, 0.0), (0.0, -0.02, 0.003)),
    )
    base.update(kw)
    return ReplanArgs(**base)  # type: ignore[arg-type]


def test_replan_round_trips_the_wire_and_rejects_bad_arguments() -> None:
    args = _args()
    ints, floats = args.to_wire()
    assert parse_args("replan", ints, floats) == args
    with pytest.raises(ValueError, match="at or after from_tick"):
        ReplanArgs.from_wire((100, 0, 1, 99), floats[:8])
    with pytest.raises(ValueError, match="base < version"):
        ReplanArgs.from_wire((100, 1, 1), floats[:5])
    with pytest.raises(ValueError, match="floats"):
        ReplanArgs.from_wire((100, 0, 1, 120), floats[:5])


class _Agent:
    """What the replan handler acts on (``AgentCore``'s plan, version and actuation lead)."""

    def __init__(self, plan: FlyPlan | None = None, lead: int = 1) -> None:
        self.agent_id = 2
        self.plan = plan
        self.plan_version = 0
        self.burn_lead_ticks = lead


def _command(cid: int, args: ReplanArgs) -> Command:
    ints, floats = args.to_wire()
    return Command(
        src="ground",
        seq=cid,
        t_ns=0,
        agent=2,
        command_id=cid,
        command="replan",
        ints=ints,
        floats=floats,
    )


def test_an_agent_keeps_its_old_burns_before_the_replan_and_refuses_late_or_stale_ones() -> None:
    old = FlyPlan(
        pro=(50.0, 0.0, 20.0, 0.0, 0.0),
        burn_ticks=(40, 90, 130),
        dv_lvlh_mps=((0.1, 0.0, 0.0), (0.2, 0.0, 0.0), (0.3, 0.0, 0.0)),
    )
    agent, log = _Agent(old), CommandLog(2)
    events = log.receive(_command(1, _args()), agent, tick=50, t_ns=0)
    assert [e.KIND for e in events] == ["command_delivered", "command_executed"]
    assert agent.plan is not None and agent.plan_version == 1
    # the old impulses before tick 100 stay, the later one (130) is replaced by the new ones
    assert agent.plan.burn_ticks == (40, 90, 100, 150)
    assert agent.plan.dv_lvlh_mps[:2] == old.dv_lvlh_mps[:2]
    # made on plan 0, but plan 1 is in force now: refused (the ground learns which is flown)
    stale = log.receive(
        _command(2, _args(version=2, from_tick=120, burn_ticks=(), dv_lvlh_mps=())), agent, 60, 0
    )
    assert stale[-1].KIND == "command_refused" and "in force" in stale[-1].reason
    # too late to fly it from its start (the step of tick k fires at k + lead)
    late_agent = _Agent(lead=3)
    late = log.receive(
        _command(3, _args(from_tick=52, burn_ticks=(), dv_lvlh_mps=())), late_agent, 50, 0
    )
    assert late[-1].KIND == "command_refused" and "too late" in late[-1].reason
    assert late_agent.plan is None and late_agent.plan_version == 0


def test_a_replanned_flight_keeps_the_past_and_takes_the_new_impulses() -> None:
    pro = Pro(rho_x_m=30.0, rho_y_m=0.0, rho_z_m=10.0, alpha_rad=0.3, beta_rad=0.1)
    start = tuple(float(v) for v in pro_state_lvlh(pro, N_RAD_S, 0.0))
    old = AgentFlight(
        start_lvlh=start, burn_times_s=(10.0, 200.0), burn_dv_lvlh_mps=((0.01, 0, 0),) * 2
    )
    new = old.replanned(100.0, (100.0, 150.0), ((0.0, 0.02, 0.0), (0.0, -0.02, 0.0)))
    assert new.burn_times_s == (10.0, 100.0, 150.0)
    np.testing.assert_array_equal(new.state_lvlh(N_RAD_S, 99.0), old.state_lvlh(N_RAD_S, 99.0))
    assert not np.allclose(new.state_lvlh(N_RAD_S, 160.0), old.state_lvlh(N_RAD_S, 160.0))
    flight = flight_on_pros((pro, pro), N_RAD_S)
    flight.adopt(1, new)
    assert flight.agents[1] is new and flight.agents[0] is not new


# ---------------------------------------------------------------------------- the ground's rule
PROS = tuple(
    Pro(rho_x_m=40.0 + 10 * i, rho_y_m=0.0, rho_z_m=20.0, alpha_rad=i, beta_rad=i) for i in range(3)
)


def _fake_planner(calls: list):
    """A planner that moves each agent with one impulse at the start tick."""

    def plan(agents, pros, from_tick, obstacles):
        calls.append((agents, from_tick, obstacles))
        parts = tuple(
            AgentReplan(
                agent=a, pro=p, burn_ticks=(from_tick,), burn_dv_lvlh_mps=((0.0, 0.01 * a, 0.0),)
            )
            for a, p in zip(agents, pros, strict=True)
        )
        return Replan(from_tick=from_tick, agents=parts, mission=_NoMission())  # type: ignore[arg-type]

    return plan


class _NoMission:
    violations: list = []


def _manager(calls: list) -> tuple[ReplanManager, list]:
    sent: list = []

    def send(agent, args) -> int:
        sent.append((agent, args))
        return len(sent)

    m = ReplanManager(
        flight=flight_on_pros(PROS, N_RAD_S),
        pros=list(PROS),
        planner=_fake_planner(calls),
        lead_ticks=20,
        dt_s=DT,
        max_attempts=2,
    )
    m.send = send  # type: ignore[attr-defined]
    return m, sent


def test_the_ground_follows_a_replan_only_once_acked_and_retimes_refused_and_late_ones() -> None:
    calls: list = []
    m, sent = _manager(calls)
    before = [a for a in m.flight.agents]
    events = m.exclude(1, "flies", tick=100, t_ns=0, send=m.send)  # type: ignore[attr-defined]
    (issued,) = [e for e in events if e.KIND == "replan"]
    assert issued.agents == (0, 2) and issued.from_tick == 120 and issued.excluded == (1,)
    assert calls[0][2] is not None  # the excluded agent is an obstacle
    assert [a for a, _ in sent] == [0, 2]
    # agent 0 acks: the ground's flight follows its new plan; agent 2's is not followed yet
    (adopted,) = m.on_ack(1, False, 105, 0, m.send)  # type: ignore[attr-defined]
    assert adopted.KIND == "replan_adopted" and m.versions == [1, 0, 0]
    assert m.flight.agents[0].burn_times_s == (120.0,) and m.flight.agents[2] is before[2]
    # agent 2 refuses: re-timed alone from a new start, the others as obstacles
    failed = m.on_ack(2, True, 110, 0, m.send)  # type: ignore[attr-defined]
    assert [e.KIND for e in failed] == ["replan_failed", "replan"]
    assert failed[0].reason == "refused" and failed[0].retimed
    assert failed[1].agents == (2,) and failed[1].from_tick == 130
    assert m.flight.agents[2] is before[2]  # never followed a plan the agent did not take
    # the re-timed plan gets no ack by its start: late, re-timed once more (attempt 2)
    late = m.on_tick(130, 0, m.send)  # type: ignore[attr-defined]
    assert [e.KIND for e in late] == ["replan_failed", "replan"] and late[0].reason == "late"
    # ... and then the late plan's ack comes after all: it was flown, the ground takes it
    # (its successor, made on the older plan, will be refused by the agent: nothing more)
    (took,) = m.on_ack(3, False, 131, 0, m.send)  # type: ignore[attr-defined]
    assert took.KIND == "replan_adopted" and m.versions[2] == 2
    (last,) = m.on_ack(4, True, 133, 0, m.send)  # type: ignore[attr-defined]
    assert last.KIND == "replan_failed" and not last.retimed
    assert m.flight.agents[2].burn_times_s == (130.0,)


def _judged(new_t, new_h, keep_t, keep_h):
    """A manager whose judge forecasts ``(T, H)`` for the re-plan and for the kept flights."""
    from swarm_fdir.planning.replan import MissionForecast

    calls: list = []
    m, sent = _manager(calls)
    forecasts = (
        MissionForecast(time_to_complete_s=new_t, h_final=new_h),
        MissionForecast(time_to_complete_s=keep_t, h_final=keep_h),
    )
    m.judge = lambda agents, plan, observers: forecasts
    return m, sent


@pytest.mark.parametrize(
    ("new", "keep", "why"),
    [
        ((552.0, 0.09), (450.0, 0.12), "completes_later"),  # lower H, but later: refused
        ((None, 0.05), (450.0, 0.12), "never_completes"),
        ((None, 0.20), (None, 0.15), "higher_final_h"),
        ((335.7, 0.078), (335.7, 0.077), "higher_final_h"),  # the same time: on final H
    ],
)
def test_a_replan_predicted_worse_than_keeping_the_plan_is_not_sent(new, keep, why) -> None:
    m, sent = _judged(*new, *keep)
    (declined,) = m.exclude(1, "flies", tick=100, t_ns=0, send=m.send)  # type: ignore[attr-defined]
    assert declined.KIND == "replan_declined" and not declined.executed and declined.why == why
    assert declined.agents == (0, 2) and declined.from_tick == 120 and m.declined
    assert declined.new_h_final == new[1] and declined.keep_h_final == keep[1]
    assert declined.keep_time_to_complete_s == (-1.0 if keep[0] is None else keep[0])
    assert sent == [] and m.pending == {} and m.versions == [0, 0, 0]
    assert m.on_tick(200, 0, m.send) == []  # nothing pending: nothing late, nothing re-timed


@pytest.mark.parametrize(
    ("new", "keep"),
    [((300.0, 0.2), (450.0, 0.1)), ((None, 0.1), (None, 0.15)), ((450.0, 0.1), (450.0, 0.1))],
)
def test_a_replan_predicted_no_worse_is_sent(new, keep) -> None:
    m, sent = _judged(*new, *keep)
    (issued,) = m.exclude(1, "flies", tick=100, t_ns=0, send=m.send)  # type: ignore[attr-defined]
    assert issued.KIND == "replan" and [a for a, _ in sent] == [0, 2] and not m.declined


def test_a_replan_predicted_to_leave_the_safe_set_is_not_sent() -> None:
    """Its own planned trajectories violate the safe set: declined (``unsafe``), the flights in
    force kept -- before, such a plan was sent and recorded with its count (suite case 2322:
    a predicted keep-out violation flown into the truth at 4,824 s)."""

    class _Unsafe:
        violations = ["keep_out", "separation"]

    calls: list = []
    m, sent = _manager(calls)
    planner = m.planner
    m.planner = lambda *a: dataclasses.replace(planner(*a), mission=_Unsafe())  # type: ignore[assignment]
    (declined,) = m.exclude(1, "flies", tick=100, t_ns=0, send=m.send)  # type: ignore[attr-defined]
    assert declined.KIND == "replan_declined" and not declined.executed
    assert declined.why == "unsafe: 2 safe-set violations predicted" and m.declined
    assert declined.new_time_to_complete_s == -1.0 and math.isnan(declined.keep_h_final)
    assert sent == [] and m.pending == {} and m.versions == [0, 0, 0]


def test_the_forecast_counts_only_the_agents_flying_and_finds_the_completion_time() -> None:
    from swarm_fdir.planning.replan import forecast_flight
    from swarm_fdir.wire.worldcache import world_for

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    w = world_for(s)
    flight = flight_on_pros(w.pros, w.n_rad_s)
    info = np.full(w.pois.count, 1.0 / s.target.prior_variance)
    t = np.arange(5.0, 600.0, 10.0)
    h0 = float(np.sum(w.pois.importance)) * s.target.prior_variance

    def fc(agents, level):
        args = (w.visibility, w.pois.importance, info, s.sensor.variance_coeff, flight)
        return forecast_flight(*args, agents, t, 10.0, level)

    none, one, all_ = fc((), 0.5 * h0), fc((0,), 0.5 * h0), fc(tuple(range(len(w.pros))), 0.5 * h0)
    assert none.h_final == pytest.approx(h0) and none.time_to_complete_s is None
    assert all_.h_final < one.h_final < h0
    assert all_.time_to_complete_s is not None and all_.time_to_complete_s in t
    assert fc(tuple(range(len(w.pros))), 1e-9 * h0).time_to_complete_s is None


def test_attempts_are_bounded() -> None:
    calls: list = []
    m, _ = _manager(calls)
    m.exclude(0, "coast", 0, 0, m.send, coast_state=(np.zeros(6), 0.0))  # type: ignore[attr-defined]
    cid = 2  # agent 2's plan
    retimes = 0
    for _ in range(5):
        out = m.on_ack(cid, True, 0, 0, m.send)  # type: ignore[attr-defined]
        if not out or not out[0].retimed:
            break
        retimes += 1
        cid = out[1].command_ids[0]
    assert retimes == 2  # max_attempts


# ---------------------------------------------------------------------------- a round's mixes
def _collision_kick(flight, a: int, b: int, t0_s: float, t_hit_s: float) -> np.ndarray:
    """(3,) the impulse at ``t0_s`` that brings agent ``b`` onto agent ``a``'s planned position
    at ``t_hit_s`` (HCW is linear: the relative state ``d`` evolves by ``Phi``, so
    ``Phi_rr d_r + Phi_rv (d_v + dv) = 0``; Vallado eq. 6-66)."""
    d = flight.state_lvlh(b, t0_s) - flight.state_lvlh(a, t0_s)
    phi = hcw_stm(N_RAD_S, t_hit_s - t0_s)
    return np.linalg.solve(phi[:3, 3:], -phi[:3, :3] @ d[:3]) - d[3:]


def test_mixed_adoption_is_checked_pair_by_pair_and_the_geometry_is_not_the_rounds() -> None:
    t = np.linspace(0.0, 100.0, 101)
    ramp = np.stack([np.zeros(101), 0.5 * t, np.zeros(101)], axis=1)  # 0 -> 50 m along y
    at_50 = np.zeros((101, 3)) + [0.0, 50.0, 0.0]
    # spacecraft 0 stays at the origin or moves onto 1's old place; 1 stays or moves on alike
    alts = [np.stack([np.zeros((101, 3)), ramp]), np.stack([at_50, at_50 + ramp])]
    found = mixed_adoption_violations(alts, t, 5.0, frozenset({0, 1}))
    # old/old and new/new: 50 m apart all along; 0 new and 1 old: they meet at 100 s
    assert {v.agents for v in found} == {(0, 1)} and len(found) == 1
    assert found[0].worst_m == pytest.approx(0.0) and found[0].t_worst_s == pytest.approx(100.0)
    # the same mix when the flights in force already come as close: the geometry's
    assert mixed_adoption_violations([alts[0][[1, 1]], alts[1]], t, 5.0, frozenset({0, 1})) == []
    # pairs of spacecraft outside the round are not the round's
    assert mixed_adoption_violations(alts, t, 5.0, frozenset()) == []


def test_a_round_that_a_partial_adoption_makes_unsafe_is_not_sent() -> None:
    """Agents 0 and 2 re-planned with the same impulse: together their relative motion is the
    plan's (safe), but agent 2 taking its plan while agent 0 refuses (or takes it late) brings
    2 onto 0 at 1,000 s -- the partial adoption that broke the safe set on suite case 2307.
    Declined (``unsafe_mix``), nothing sent; without the check the round goes out."""
    flight = flight_on_pros(PROS, N_RAD_S)
    t0 = 120 * DT
    kick = tuple(float(v) for v in _collision_kick(flight, 0, 2, t0, t0 + 1000.0))

    def plan(agents, pros, from_tick, obstacles):
        parts = tuple(
            AgentReplan(agent=a, pro=p, burn_ticks=(from_tick,), burn_dv_lvlh_mps=(kick,))
            for a, p in zip(agents, pros, strict=True)
        )
        return Replan(from_tick=from_tick, agents=parts, mission=_NoMission())  # type: ignore[arg-type]

    for mix, sent_agents in (
        (MixCheck(separation_m=5.0, span_s=2000.0, samples=2001), []),
        (None, [0, 2]),
    ):
        calls: list = []
        m, sent = _manager(calls)
        m.planner, m.mix = plan, mix  # type: ignore[assignment]
        (event,) = m.exclude(1, "flies", tick=100, t_ns=0, send=m.send)  # type: ignore[attr-defined]
        assert [a for a, _ in sent] == sent_agents
        if mix is not None:
            assert event.KIND == "replan_declined" and not event.executed and m.declined
            assert event.why.startswith("unsafe_mix: 1 pairs within 5.00 m")
            assert "agents 0 and 2" in event.why and m.pending == {}
        else:
            assert event.KIND == "replan"


def test_a_retiming_keeps_clear_of_the_plans_others_have_not_acked() -> None:
    """A re-timing's obstacles are the others' flights in force and, with the mix check, every
    plan they were sent and have not acked yet (one row each): they may still take it."""
    calls: list = []
    m, sent = _manager(calls)
    m.mix = MixCheck(separation_m=1.0, span_s=100.0, samples=11)
    m.exclude(1, "flies", tick=100, t_ns=0, send=m.send)  # type: ignore[attr-defined]
    m.on_ack(2, True, 110, 0, m.send)  # type: ignore[attr-defined]  # agent 2 refuses: re-timed
    obstacles = calls[-1][2]
    t = np.array([130.0, 500.0])
    rows = obstacles(t)
    # agent 0 (in force + its unacked plan), agent 1 (excluded: flies its plan)
    assert rows.shape == (3, 2, 3)
    pending = m.flight.agents[0].replanned(120.0, (120.0,), ((0.0, 0.0, 0.0),))
    assert np.allclose(rows[0], [m.flight.state_lvlh(0, x)[:3] for x in t])
    assert np.allclose(rows[1], pending.positions_lvlh_m(N_RAD_S, t))


# ---------------------------------------------------------------------------- the safe-set check
SAFE = SafeSet(keep_out_radius_m=12.0, min_separation_m=10.0, max_range_m=500.0)


@pytest.mark.parametrize(("rho_x", "violates"), [(8.0, True), (12.0, False)])
def test_passivation_check_finds_the_analytic_closest_approach(
    rho_x: float, violates: bool
) -> None:
    """HCW: an agent at rest on the V-bar at y0 is an equilibrium, so passivated it stays; a
    neighbour on the 2:1 PRO centred there (rho_y = y0, rho_z = 0) is at
    ``rho_x sqrt(sin^2 + 4 cos^2) >= rho_x`` from it, closest (= rho_x) at nt + alpha = pi/2."""
    n = mean_motion_rad_s(500e3)
    y0, alpha = 60.0, 0.4
    state = np.array([0.0, y0, 0.0, 0.0, 0.0, 0.0])
    neighbour = Pro(rho_x_m=rho_x, rho_y_m=y0, rho_z_m=0.0, alpha_rad=alpha, beta_rad=alpha)
    period = 2 * math.pi / n
    t = np.linspace(0.0, period, 3601)
    coast = coast_positions_lvlh_m(state, 0.0, n, t)
    np.testing.assert_allclose(coast, np.tile([0.0, y0, 0.0], (t.size, 1)), atol=1e-9)

    def others(ts: np.ndarray) -> np.ndarray:
        return np.stack([[pro_state_lvlh(neighbour, n, float(x))[:3] for x in ts]])

    found = passivation_violations(
        lambda ts: coast_positions_lvlh_m(state, 0.0, n, ts), others, t, SAFE
    )
    assert bool(found) == violates
    if violates:
        assert len(found) == 2  # the ellipse passes closest twice a period
        for k, v in enumerate(found):
            assert v.kind == "separation" and v.agents == (0, 1)
            assert v.worst_m == pytest.approx(rho_x, abs=1e-4)
            t_closest = ((math.pi / 2 - alpha) % math.pi + k * math.pi) / n
            assert v.t_worst_s == pytest.approx(t_closest, abs=2 * period / 3600)


def test_passivation_check_finds_a_coast_through_the_keep_out() -> None:
    """An agent on a PRO with ``rho_x = 5 m`` centred on the target coasts to 5 m of it."""
    n = mean_motion_rad_s(500e3)
    pro = Pro(rho_x_m=5.0, rho_y_m=0.0, rho_z_m=0.0, alpha_rad=0.0, beta_rad=0.0)
    state = pro_state_lvlh(pro, n, 0.0)
    t = np.linspace(0.0, 2 * math.pi / n, 3601)
    far = lambda ts: np.full((1, ts.size, 3), 200.0)  # noqa: E731
    found = passivation_violations(
        lambda ts: coast_positions_lvlh_m(state, 0.0, n, ts), far, t, SAFE
    )
    assert [v.kind for v in found] == ["keep_out"] * len(found) and found
    assert min(v.worst_m for v in found) == pytest.approx(5.0, abs=1e-3)


def test_a_passivation_is_deferred_only_for_what_it_makes_worse_than_the_plan() -> None:
    """The V-bar case with the neighbour's 2:1 PRO 8 m from the agent's rest point (bound
    10 m): the agent's own plan (at rest) already comes to 8 m, so a coast that stays there is
    no worse (a PRO table that breaks the safe set defers nothing); a coast 3 m above it,
    drifting along the V-bar, comes closer than the plan does: deferred for that."""
    n = mean_motion_rad_s(500e3)
    y0, alpha = 60.0, 0.4
    neighbour = Pro(rho_x_m=8.0, rho_y_m=y0, rho_z_m=0.0, alpha_rad=alpha, beta_rad=alpha)
    t = np.linspace(0.0, 2 * math.pi / n, 3601)

    def others(ts: np.ndarray) -> np.ndarray:
        return np.stack([[pro_state_lvlh(neighbour, n, float(x))[:3] for x in ts]])

    rest = np.array([0.0, y0, 0.0, 0.0, 0.0, 0.0])
    plan = passivation_violations(
        lambda ts: coast_positions_lvlh_m(rest, 0.0, n, ts), others, t, SAFE
    )
    assert plan and worse_than_plan(plan, plan) == []
    closer = np.array([3.0, y0, 0.0, 0.0, -1.5 * n * 3.0, 0.0])  # a circular orbit 3 m up
    coast = passivation_violations(
        lambda ts: coast_positions_lvlh_m(closer, 0.0, n, ts), others, t, SAFE
    )
    worse = worse_than_plan(coast, plan)
    assert worse and all(v.worst_m < 8.0 - 1.0 for v in worse)
    assert worse_than_plan(coast, []) == coast  # a plan that keeps the set: every violation


# ---------------------------------------------------------------------------- end to end
def _run(tmp_path, tag: str, *, replan=True, check=False, faults=(), prepare=None, **planning):
    from swarm_fdir.app.harness import InProcessRun
    from swarm_fdir.app.outputs import build_summary, merge_events

    s = load_scenario(ROOT / "scenarios" / "short.toml")
    s = dataclasses.replace(
        s,
        faults=faults,
        recovery=RecoveryConfig(enabled=True, replan=replan, check_passivation=check),
        time=dataclasses.replace(s.time, duration_s=planning.pop("duration_s", 600.0)),
        planning=dataclasses.replace(  # the objective issue 34's re-plans were measured with
            s.planning, transfer_orbits=0.03, fuel_weight=3e-4, objective="horizon", **planning
        ),
    )
    cores: dict = {}

    def prep(c) -> None:
        cores.update(c)
        if prepare is not None:
            prepare(c)

    out = tmp_path / tag
    run = InProcessRun(s, prepare=prep)
    run.open_outputs(out, None)
    run.advance()
    run.finish()
    summary = build_summary(out, s, "test", wall_time_s=0.0, mode="in_process")
    return merge_events(out, s.agents.count), summary, cores


KICK = FaultSpec(
    agent=1, type="orbit_actuator", start_s=60.0, duration_s=math.inf, magnitude=0.05, mode="scaled"
)


def test_a_passivated_agent_is_replanned_around_and_the_others_fly_it(tmp_path) -> None:
    from swarm_fdir.wire import keys

    events, summary, cores = _run(tmp_path, "replan", faults=(KICK,))
    (action,) = [e for e in events if e["kind"] == "recovery_action"]
    assert (action["agent"], action["policy"], action["executed"]) == (1, "passivate", True)
    (issued,) = [e for e in events if e["kind"] == "replan"]
    assert issued["agents"] == [0, 2, 3, 4] and issued["excluded"] == [1]
    assert issued["delta_v_mps"] > 0 and issued["safe_set_violations"] == 0
    assert set(issued["command_ids"]) <= set(action["command_ids"])
    adopted = {e["agent"] for e in events if e["kind"] == "replan_adopted"}
    assert adopted == {0, 2, 3, 4}
    movers = [a for a, dv in zip(issued["agents"], issued["agent_delta_v_mps"], strict=True) if dv]
    burns = [e for e in events if e["kind"] == "maneuver_applied"]
    assert movers and {e["agent"] for e in burns} == set(movers)
    assert min(e["t_s"] for e in burns) >= issued["from_tick"] * 1.0  # flown from its start
    # the truth flew the plan: fuel as planned (to the execution error), safe set held
    mission = summary["mission"]
    assert mission["delta_v_total_mps"] == pytest.approx(issued["delta_v_mps"], rel=0.05)
    assert mission["safe_set_violations"] == 0
    # the ground's flight followed it: each re-planned agent is where the ground expects it
    ground, sim = cores[keys.GROUND], cores[keys.SIM]
    truth = sim.truth.rel_states_lvlh()
    t_end = (ground.tick - 1) * 1.0
    for a in movers:
        planned = ground.world.flight.state_lvlh(a, t_end)[:3]
        assert np.linalg.norm(truth[a, :3] - planned) < 5.0  # J2 and execution error only
    # no alarm on an agent that flew the re-plan; the true H keeps decreasing
    alarmed = {e["agent"] for e in events if e["kind"] == "alarm_raised"}
    assert alarmed == {1}
    h = [v for _, v in sim.mission.h_series]
    assert all(b <= a + 1e-12 for a, b in zip(h, h[1:], strict=False))
    assert summary["recovery"]["replan"]["excluded"] == [1]


def test_a_plan_the_agent_refuses_is_retimed_and_never_followed(tmp_path) -> None:
    """Agent 2 is made to refuse every re-plan (its actuation lead made longer than the plan's
    lead): the ground re-times its plan up to ``replan_attempts`` times, then gives up; its
    shadow keeps following the plan it flies (no alarm on it), the others fly theirs."""
    from swarm_fdir.wire import keys

    def prepare(cores) -> None:
        cores[keys.agent_node(2)].burn_lead_ticks = 10_000

    events, _, cores = _run(tmp_path, "refuse", faults=(KICK,), prepare=prepare)
    failed = [e for e in events if e["kind"] == "replan_failed" and e["agent"] == 2]
    assert [e["reason"] for e in failed] == ["refused"] * 4
    assert [e["retimed"] for e in failed] == [True, True, True, False]  # replan_attempts = 3
    retimes = [e for e in events if e["kind"] == "replan" and e["reason"] == "refused"]
    assert len(retimes) == 3 and all(e["agents"] == [2] for e in retimes)
    assert 2 not in {e["agent"] for e in events if e["kind"] == "replan_adopted"}
    ground = cores[keys.GROUND]
    assert ground.world.flight.agents[2].burn_times_s == ()  # still its original flight
    assert ground.replanner.versions[2] == 0
    assert 2 not in {e["agent"] for e in events if e["kind"] == "maneuver_applied"}
    assert {e["agent"] for e in events if e["kind"] == "alarm_raised"} == {1}


def test_an_unsafe_passivation_is_deferred_and_recorded(tmp_path) -> None:
    """With a separation bound wider than the swarm (200 m), agent 1's coast is never clear of
    the others, and comes closer to one of them than its plan does: the passivation is deferred
    at every report and never sent."""
    events, summary, _ = _run(
        tmp_path,
        "defer",
        replan=False,
        check=True,
        faults=(KICK,),
        min_separation_m=200.0,
        duration_s=240.0,
    )
    checks = [e for e in events if e["kind"] == "passivation_check"]
    assert checks and all(e["action"] == "defer" and e["agent"] == 1 for e in checks)
    assert checks[0]["violation"] == "separation" and checks[0]["limit_m"] == 200.0
    assert checks[0]["worst_m"] < 200.0 and checks[0]["other"] in (0, 2, 3, 4)
    assert not [e for e in events if e["kind"] == "command_queued"]
    (action,) = summary["recovery"]["actions"]
    assert action["executed"] is False and action["command_ids"] == []


def test_a_coast_into_the_keep_out_is_passivated_and_left_to_the_guard(tmp_path) -> None:
    """With a keep-out wider than the swarm (150 m) agent 1's coast is inside it from the
    start: the passivation is not deferred for it (a deferral leaves the faulty thrusters
    kicking; the keep-out is the passivated agent's own guard's, ``planning.escape``), it is
    sent and executed; the guard fires nothing either: the agent's own PRO is as deep inside
    (the table's, not the passivation's doing)."""
    events, summary, _ = _run(
        tmp_path, "keepout", replan=False, check=True, faults=(KICK,), keep_out_m=150.0
    )
    checks = [e for e in events if e["kind"] == "passivation_check"]
    assert [e["action"] for e in checks] == ["passivate"]
    assert checks[0]["worst_m"] < checks[0]["limit_m"] == 150.0  # the coast is inside
    executed = [(e["agent"], e["command"]) for e in events if e["kind"] == "command_executed"]
    assert executed == [(1, "passivate")]
    assert not [e for e in events if e["kind"] in ("escape_burn", "escape_declined")]


def test_a_deferred_passivation_sent_later_is_a_second_executed_action(tmp_path) -> None:
    """The check says unsafe at the alarm and safe at the next report (the ground's check made
    to answer so): the first ``apply`` is recorded not executed, the second, at that report,
    carries the ``passivate`` command, which the agent executes once."""
    from swarm_fdir.wire import keys

    def prepare(cores) -> None:
        ground = cores[keys.GROUND]
        calls, check = [], ground._passivation_safe

        def first_unsafe(agent: int) -> bool:
            calls.append(agent)
            return len(calls) > 1 and check(agent)

        ground._passivation_safe = first_unsafe

    events, summary, _ = _run(
        tmp_path, "later", replan=False, check=True, faults=(KICK,), prepare=prepare
    )
    first, second = summary["recovery"]["actions"]
    assert (first["action"], first["executed"], first["command_ids"]) == ("apply", False, [])
    assert (second["action"], second["policy"], second["executed"]) == ("apply", "passivate", True)
    assert second["t_ns"] > first["t_ns"] and len(second["command_ids"]) == 1
    assert second["delivered"] is True
    executed = [e for e in events if e["kind"] == "command_executed"]
    assert [(e["agent"], e["command"]) for e in executed] == [(1, "passivate")]


def test_a_safe_passivation_goes_out_after_its_check(tmp_path) -> None:
    events, _, cores = _run(
        tmp_path, "safe", replan=False, check=True, faults=(KICK,), duration_s=240.0
    )
    (check,) = [e for e in events if e["kind"] == "passivation_check"]
    assert check["action"] == "passivate" and check["violation"] == ""
    assert check["worst_m"] > check["limit_m"]
    executed = [e["command"] for e in events if e["kind"] == "command_executed"]
    assert executed == ["passivate"]


def test_replan_events_are_lines_in_the_decisions_log() -> None:
    from swarm_fdir.ground.viz import recovery_line

    base = {"t_ns": 91 * 10**9, "agent": 1}
    line = recovery_line(
        {
            **base,
            "kind": "replan",
            "reason": "exclude",
            "agents": [0, 2],
            "from_tick": 121,
            "delta_v_mps": 0.5,
        }
    )
    assert "REPLAN (exclude): agents 0, 2 from tick 121, 0.500 m/s" in line and "91 s" in line
    failed = {**base, "kind": "replan_failed", "reason": "late", "command_id": 4, "retimed": False}
    assert "REPLAN LATE: command 4 | given up" in recovery_line(failed)
    declined = {
        **base,
        "kind": "replan_declined",
        "reason": "exclude",
        "why": "completes_later",
        "new_time_to_complete_s": 556.0,
        "keep_time_to_complete_s": -1.0,
        "new_h_final": 0.103,
        "keep_h_final": 0.135,
    }
    line = recovery_line(declined)
    assert "REPLAN (exclude) NOT SENT: completes_later" in line and "556 s vs never kept" in line
    unsafe = {**declined, "why": "unsafe: 1 safe-set violations predicted"}
    unsafe |= {"new_time_to_complete_s": -1.0, "new_h_final": None, "keep_h_final": None}
    assert recovery_line(unsafe).startswith(  # no forecast (null in events.jsonl)
        "agent-1 REPLAN (exclude) NOT SENT: unsafe: 1 safe-set violations predicted |"
    )
    check = {
        **base,
        "kind": "passivation_check",
        "action": "defer",
        "violation": "separation",
        "worst_m": 8.0,
        "limit_m": 10.0,
        "t_worst_s": 300.0,
    }
    assert "PASSIVATION DEFERRED: separation 8.0 m < 10.0 m at 300 s" in recovery_line(check)
    safe = {**check, "action": "passivate", "violation": "", "worst_m": 21.6}  # keep-out 10
    assert recovery_line(safe).startswith("agent-1 PASSIVATION SAFE |")


def test_the_bias_estimate_averages_the_newest_run_of_like_windows() -> None:
    from swarm_fdir.ground.fdir import build_detector
    from swarm_fdir.wire.worldcache import world_for

    s = load_scenario(ROOT / "scenarios" / "short.toml").public()
    det = build_detector(s, world_for(s))
    st = det.state[1]
    healthy, bias = np.array([0.3, -0.2, 0.1]), np.array([-5.0, 5.0, 7.0])
    st.resid_history = [(270, healthy), (300, bias + 0.4), (330, bias - 0.2)]
    st.last_resid_m = st.resid_history[-1][1]
    evidence_ns = 330 * 10**9
    assert det.position_residual_m(1) == tuple(bias - 0.2)  # the newest window alone
    # two windows show the bias (the healthy one before them is left out): their mean
    np.testing.assert_allclose(det.position_residual_m(1, evidence_ns, 4), bias + 0.1)
    np.testing.assert_allclose(det.position_residual_m(1, evidence_ns, 1), bias - 0.2)


@pytest.mark.parametrize("replan", [True, False])
def test_a_refused_first_plan_is_not_followed(tmp_path, replan: bool) -> None:
    """Informative PROs from a deployment start; agent 2 refuses every plan (its actuation lead
    made longer than any plan's): with ``replan`` the ground's flight of agent 2 becomes its
    coast at the refusal, its insertion is re-timed ``replan_attempts`` times, and no alarm is
    raised; without, the ground keeps following the insertion agent 2 never flew, and raises a
    false orbit-actuator alarm on it."""
    from swarm_fdir.wire import keys

    def prepare(cores) -> None:
        cores[keys.agent_node(2)].burn_lead_ticks = 10_000

    events, _, cores = _run(
        tmp_path,
        f"first-{replan}",
        replan=replan,
        prepare=prepare,
        duration_s=400.0,
        pros="informative",
        start="deployment",
        start_offset_m=60.0,
    )
    refused = [e for e in events if e["kind"] == "command_refused" and e["agent"] == 2]
    assert refused and refused[0]["command"] == "fly_plan"
    flight = cores[keys.GROUND].world.flight.agents[2]
    alarmed = {e["agent"] for e in events if e["kind"] == "alarm_raised"}
    if replan:
        failed = [e for e in events if e["kind"] == "replan_failed"]
        assert [e["retimed"] for e in failed] == [True, True, True, False]
        assert flight.burn_times_s == ()  # it coasts from its start, as the agent does
        assert alarmed == set()
    else:
        assert flight.burn_times_s  # the insertion it never flew
        assert 2 in alarmed


@pytest.mark.slow
def test_processes_equal_in_process_with_replans(tmp_path) -> None:
    """One real multi-process run: a passivation checked, the others re-planned and flying it."""
    from swarm_fdir.app.outputs import comparable
    from tests.e2e_util import SHORT, run_both_ways

    scn = tmp_path / "replan.toml"
    text = SHORT.read_text().replace("duration_s = 300.0", "duration_s = 400.0")
    scn.write_text(
        text
        + "\n[recovery]\nenabled = true\nreplan = true\ncheck_passivation = true\n"
        + "\n[planning]\ntransfer_orbits = 0.03\nfuel_weight = 3e-4\n"
        + '\n[[faults]]\nagent = 1\ntype = "orbit_actuator"\nstart_s = 60.0\n'
        + 'magnitude = 0.05\nmode = "scaled"\n'
    )
    (ev_a, s_a), (ev_b, s_b) = run_both_ways(scn, tmp_path)
    assert sum(e["kind"] == "replan_adopted" for e in ev_a) == 4
    assert any(e["kind"] == "maneuver_applied" for e in ev_a)
    assert ev_a == ev_b and comparable(s_a) == comparable(s_b)


def test_a_forced_false_alarm_with_replans_is_undone_by_its_clear(tmp_path) -> None:
    """Test hook (``tests.hooks``): an orbit-actuator alarm forced on healthy agent 2 at 90 s
    and cleared at 180 s. The ground passivates it and judges a round without it; the clear
    switches its thrusters on and judges a round with it back in: afterwards it is in the plan
    again, nothing is pending, and every round is either sent or recorded as declined."""
    from swarm_fdir.wire import keys
    from tests.hooks import forced_false_alarm

    events, summary, cores = _run(tmp_path, "false", prepare=forced_false_alarm(2, 90.0, 180.0))
    actions = [(a["action"], a["policy"], a["agent"]) for a in summary["recovery"]["actions"]]
    assert actions == [("apply", "passivate", 2), ("undo", "passivate", 2)]
    rounds = [e for e in events if e["kind"] in ("replan", "replan_declined")]
    assert [(e["reason"], e["agent"]) for e in rounds] == [("exclude", 2), ("include", 2)]
    assert rounds[0]["agents"] == [0, 1, 3, 4] and rounds[1]["agents"] == [0, 1, 2, 3, 4]
    for e in rounds:  # both forecasts recorded, the rule applied as documented
        new = (
            math.inf if e["new_time_to_complete_s"] < 0 else e["new_time_to_complete_s"],
            e["new_h_final"],
        )
        keep = (
            math.inf if e["keep_time_to_complete_s"] < 0 else e["keep_time_to_complete_s"],
            e["keep_h_final"],
        )
        assert (e["kind"] == "replan") == (new <= keep)
    assert not cores[keys.agent_node(2)].passivated
    replan = summary["recovery"]["replan"]
    assert replan["excluded"] == [] and replan["pending"] == 0
    assert {e["agent"] for e in events if e["kind"] == "alarm_raised"} == {2}
