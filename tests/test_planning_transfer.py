"""Minimum-fuel HCW transfers (planning.transfer): the convex optimum against closed forms, and the
safe set enforced by sequential convex programming."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_fdir.inspection.orbits import Pro, mean_motion_rad_s, orbital_period_s, pro_state_lvlh
from swarm_fdir.planning.family import candidate_pros
from swarm_fdir.planning.safe_set import SafeSet, check_trajectories
from swarm_fdir.planning.transfer import (
    min_fuel_transfers,
    propagate_with_impulses,
    two_impulse_delta_v_mps,
    two_impulse_transfer,
)

N = mean_motion_rad_s(500e3)
T = orbital_period_s(N)


def _pairs(count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    pros = candidate_pros(2 * count, N, seed=seed, keep_out_radius_m=15.0, reach_m=250.0)
    tof = 0.75 * T
    return [
        (pro_state_lvlh(pros[2 * i], N, 0.0), pro_state_lvlh(pros[2 * i + 1], N, tof))
        for i in range(count)
    ]


def test_two_impulse_closed_form_is_the_convex_optimum_with_two_times_and_never_beaten_down():
    """With impulses allowed only at departure and arrival the terminal constraint fixes them: the
    convex optimum equals the closed form; more allowed times (a superset) never cost more, and
    on these PRO-to-PRO transfers they cost strictly less."""
    tof = 0.75 * T
    for x0, xf in _pairs(5, seed=3):
        closed = np.linalg.norm(two_impulse_transfer(x0, xf, N, tof), axis=1).sum()
        assert two_impulse_delta_v_mps(x0, xf, N, tof) == pytest.approx(closed, rel=1e-12)
        two = min_fuel_transfers(x0, xf, N, t0_s=0.0, tf_s=tof, impulse_times_s=np.array([0, tof]))
        assert two.delta_v_total_mps == pytest.approx(closed, rel=1e-6)
        many = min_fuel_transfers(
            x0, xf, N, t0_s=0.0, tf_s=tof, impulse_times_s=np.linspace(0.0, tof, 13)
        )
        assert many.delta_v_total_mps <= closed * (1 + 1e-7)
        # the plan reaches the terminal state
        end = propagate_with_impulses(
            x0, N, 0.0, many.impulse_times_s, many.delta_v_lvlh_mps[0], np.array([tof])
        )[0]
        assert np.allclose(end, xf, atol=1e-5)
    assert many.delta_v_total_mps < 0.99 * closed


def test_cross_track_amplitude_change_costs_n_times_the_amplitude_change():
    """Same in-plane motion, cross-track amplitude A -> B at the same phase: one impulse at a node
    crossing changes ``vz`` by ``n (B - A)``, and no plan can do with less (the amplitude
    ``hypot(z, vz/n)`` moves by at most ``|dv|/n`` per impulse)."""
    a = Pro(rho_x_m=40.0, rho_y_m=0.0, rho_z_m=20.0, alpha_rad=0.4, beta_rad=0.0)
    b = Pro(rho_x_m=40.0, rho_y_m=0.0, rho_z_m=65.0, alpha_rad=0.4, beta_rad=0.0)
    tof = T  # the nodes are at n t = 0, pi, 2 pi
    times = np.linspace(0.0, tof, 9)  # includes n t = pi
    plan = min_fuel_transfers(
        pro_state_lvlh(a, N, 0.0),
        pro_state_lvlh(b, N, tof),
        N,
        t0_s=0.0,
        tf_s=tof,
        impulse_times_s=times,
    )
    assert plan.delta_v_total_mps == pytest.approx(N * 45.0, rel=1e-5)
    assert np.allclose(plan.delta_v_lvlh_mps[0][:, :2], 0.0, atol=1e-8)  # nothing in-plane


def test_keep_out_holds_on_a_transfer_that_would_cut_through_the_target():
    """A V-bar hop from y = -60 m to +60 m in half an orbit peaks at x = 30 m: inside a 45 m
    keep-out sphere. With the keep-out enforced (61 path samples) the flown HCW trajectory stays
    outside on a 10x finer grid (the chord margin covers the gaps), at a higher delta-v."""
    tof = 0.5 * T
    x0 = np.array([0.0, -60.0, 0.0, 0.0, 0.0, 0.0])
    xf = np.array([0.0, 60.0, 0.0, 0.0, 0.0, 0.0])
    times = np.linspace(0.0, tof, 7)
    fine = np.linspace(0.0, tof, 601)
    free = min_fuel_transfers(x0, xf, N, t0_s=0.0, tf_s=tof, impulse_times_s=times)
    path = propagate_with_impulses(x0, N, 0.0, times, free.delta_v_lvlh_mps[0], fine)
    assert np.linalg.norm(path[:, :3], axis=1).min() < 31.0
    safe = min_fuel_transfers(
        x0,
        xf,
        N,
        t0_s=0.0,
        tf_s=tof,
        impulse_times_s=times,
        path_times_s=np.linspace(0.0, tof, 61),
        keep_out_radius_m=45.0,
    )
    assert safe.max_slack_m < 1e-6 and safe.iterations >= 1
    path = propagate_with_impulses(x0, N, 0.0, times, safe.delta_v_lvlh_mps[0], fine)
    assert np.linalg.norm(path[:, :3], axis=1).min() >= 45.0 * (1 - 1e-6)
    assert np.allclose(path[-1], xf, atol=1e-5)
    assert safe.delta_v_total_mps > free.delta_v_total_mps
    violations = check_trajectories(
        path[None, :, :3],
        fine,
        SafeSet(keep_out_radius_m=44.9, min_separation_m=0.0, max_range_m=250.0),
    )
    assert violations == []


def test_separation_holds_between_two_transfers_that_would_collide():
    """Two agents hop along the V-bar swapping their cross-track offsets (+-8 m): the fuel optimum
    alone puts both at the same point half-way. With a 12 m separation enforced they stay apart."""
    tof = 0.5 * T
    x0 = np.array([[0.0, -60.0, 8.0, 0, 0, 0], [0.0, -60.0, -8.0, 0, 0, 0]])
    xf = np.array([[0.0, 60.0, -8.0, 0, 0, 0], [0.0, 60.0, 8.0, 0, 0, 0]])
    times = np.linspace(0.0, tof, 7)
    fine = np.linspace(0.0, tof, 601)

    def separation(plan) -> float:
        a, b = (
            propagate_with_impulses(x0[i], N, 0.0, times, plan.delta_v_lvlh_mps[i], fine)[:, :3]
            for i in range(2)
        )
        return float(np.linalg.norm(a - b, axis=1).min())

    free = min_fuel_transfers(x0, xf, N, t0_s=0.0, tf_s=tof, impulse_times_s=times)
    assert separation(free) < 1.0
    safe = min_fuel_transfers(
        x0,
        xf,
        N,
        t0_s=0.0,
        tf_s=tof,
        impulse_times_s=times,
        path_times_s=np.linspace(0.0, tof, 61),
        min_separation_m=12.0,
        max_iterations=8,
    )
    assert safe.max_slack_m < 1e-6
    assert separation(safe) >= 12.0 * (1 - 1e-6)


def test_safe_set_checker_reports_intervals_with_times():
    t = np.arange(10.0)
    a = np.zeros((10, 3))
    a[:, 0] = [50, 50, 10, 9, 50, 50, 50, 50, 50, 300]
    b = a.copy()
    b[:, 1] = [30, 30, 30, 30, 30, 2, 1, 30, 30, 30]
    v = check_trajectories(
        np.stack([a, b]),
        t,
        SafeSet(keep_out_radius_m=20.0, min_separation_m=5.0, max_range_m=250.0),
    )
    keep = [x for x in v if x.kind == "keep_out"]
    assert [
        (x.agents, x.t_start_s, x.t_end_s, x.t_worst_s, x.worst_m) for x in keep if x.agents == (0,)
    ] == [((0,), 2.0, 3.0, 3.0, 9.0)]
    assert [(x.t_start_s, x.t_end_s) for x in v if x.kind == "range" and x.agents == (0,)] == [
        (9.0, 9.0)
    ]
    sep = [x for x in v if x.kind == "separation"]
    assert [(x.agents, x.t_start_s, x.t_end_s, x.worst_m) for x in sep] == [((0, 1), 5.0, 6.0, 1.0)]


def test_candidates_stay_in_the_safe_set_for_all_time():
    from swarm_fdir.planning.family import pro_range_extremes_m

    pros = candidate_pros(40, N, seed=1, keep_out_radius_m=20.0, reach_m=120.0)
    assert len(pros) == 40 and len(set(pros)) == 40
    lo, hi = pro_range_extremes_m(pros, N)
    assert lo.min() > 20.0 and hi.max() <= 120.0
    assert candidate_pros(40, N, seed=1, keep_out_radius_m=20.0, reach_m=120.0) == pros
    with pytest.raises(ValueError):
        candidate_pros(3, N, seed=1, keep_out_radius_m=20.0, reach_m=10.0)


def test_a_moving_agent_keeps_its_distance_from_one_that_stays():
    """The V-bar hop peaks at (30, 0, 0) m half-way; a spacecraft holding there (an obstacle, as
    an agent staying on its PRO during a reconfiguration) is passed at 12 m or more."""
    tof = 0.5 * T
    x0 = np.array([0.0, -60.0, 0.0, 0.0, 0.0, 0.0])
    xf = np.array([0.0, 60.0, 0.0, 0.0, 0.0, 0.0])
    times = np.linspace(0.0, tof, 7)
    path_t = np.linspace(0.0, tof, 61)
    fine = np.linspace(0.0, tof, 601)
    obstacle = np.tile([30.0, 0.0, 0.0], (61, 1))
    plan = min_fuel_transfers(
        x0,
        xf,
        N,
        t0_s=0.0,
        tf_s=tof,
        impulse_times_s=times,
        path_times_s=path_t,
        min_separation_m=12.0,
        obstacles_lvlh_m=obstacle[None],
    )
    path = propagate_with_impulses(x0, N, 0.0, times, plan.delta_v_lvlh_mps[0], fine)
    assert plan.max_slack_m < 1e-6
    assert np.linalg.norm(path[:, :3] - [30.0, 0.0, 0.0], axis=1).min() >= 12.0 * (1 - 1e-6)
    assert np.allclose(path[-1], xf, atol=1e-5)
