"""Benchmark of the planning package (issue 33, the paper's Problem 1; docs/planning.md).

Prints:
* orbit assignment time (predicted information of every candidate, lazy greedy, swap local
  search) and safe-transfer time for N = 3, 5, 8, 12 agents and M = 200, 500, 1000 POIs
  (60 candidates, the built-in target, a V-bar deployment train start);
* greedy (and greedy + swaps) against exhaustive search on small instances (10 candidates,
  N = 2 and 3, several seeds and fuel weights): the fraction of the optimal improvement reached;
* transfer delta-v on 20 random PRO-to-PRO instances: the convex optimum (7 impulse times) against
  the two-impulse closed form (never above) and an independent reference (scipy SLSQP on a
  smoothed norm, same impulse times; within 2 %);
* the assignment's coarse predictor against the project's nominal predictor (pointing policy,
  1 s ticks) on 22 PRO sets, and the planned PROs against the scenario's and random safe sets;
* the terminal miss of the HCW plans flown in the truth dynamics (``sim.dynamics``, J2), i.e.
  how far the plan is from the truth it is flown in.

Usage: ``python bench/bench_planning.py [--quick]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
from scipy.optimize import minimize
from scipy.stats import spearmanr

from swarm_fdir.inspection.orbits import (
    circular_chief_state_eci,
    orbital_period_s,
    pro_state_lvlh,
)
from swarm_fdir.inspection.prediction import NominalSwarm
from swarm_fdir.inspection.world import build_world
from swarm_fdir.planning.assignment import (
    AssignmentProblem,
    exhaustive_assign,
    gain_matrix,
    greedy_assign,
    improve_by_swaps,
)
from swarm_fdir.planning.family import candidate_pros, period_grid_s, pro_positions_grid_m
from swarm_fdir.planning.mission import (
    PlanningOptions,
    TargetModel,
    plan_mission,
    predicted_gains,
    predicted_h,
)
from swarm_fdir.planning.safe_set import SafeSet, min_pairwise_separation_m
from swarm_fdir.planning.transfer import (
    impulse_response,
    min_fuel_transfers,
    two_impulse_delta_v_mps,
)
from swarm_fdir.scenario.load import load_scenario
from swarm_fdir.scenario.views import world_spec
from swarm_fdir.sim.dynamics import TruthPropagator

SHORT = Path(__file__).resolve().parents[1] / "scenarios" / "short.toml"
SAFE = SafeSet(keep_out_radius_m=12.1, min_separation_m=10.0, max_range_m=250.0)


def bench_scaling(agent_counts: list[int], poi_counts: list[int]) -> None:
    """Assignment and transfer wall time vs N and M (the steps of ``plan_mission``, timed)."""
    print("assignment and safe insertion: 60 candidates, horizon 2 orbits (grid 60 s), V-bar start")
    print(
        f"  {'N':>3} {'M':>5}  {'assign_s':>8}  {'transfer_s':>10}  {'SCP_it':>6}  {'dv_total_mps':>12}"
    )
    for m in poi_counts:
        scenario = load_scenario(SHORT, overrides={"target.n_pois": m})
        world = build_world(world_spec(scenario))
        n = world.n_rad_s
        tof = 0.75 * orbital_period_s(n)
        options = PlanningOptions(safe=SAFE, horizon_s=2 * orbital_period_s(n), fuel_weight=200.0)
        for count in agent_counts:
            starts = np.zeros((count, 6))
            starts[:, 1] = -(60.0 + 2.0 * SAFE.min_separation_m * np.arange(count))
            t0 = time.perf_counter()
            cands = candidate_pros(
                60, n, seed=0, keep_out_radius_m=SAFE.keep_out_radius_m, reach_m=SAFE.max_range_m
            )
            gains = predicted_gains(world.visibility, cands, 1e-4, n, options)
            xf = np.stack([pro_state_lvlh(p, n, tof) for p in cands])
            sep = min_pairwise_separation_m(pro_positions_grid_m(cands, n, period_grid_s(n)))
            problem = AssignmentProblem(
                gains=gains,
                prior_information=np.ones(gains.shape[1]),
                importance=world.pois.importance,
                fuel_mps=two_impulse_delta_v_mps(starts[:, None], xf[None], n, tof),
                fuel_weight=200.0,
                compatible=sep >= SAFE.min_separation_m,
            )
            best = improve_by_swaps(problem, greedy_assign(problem))
            t_assign = time.perf_counter() - t0
            t0 = time.perf_counter()
            plan = min_fuel_transfers(
                starts,
                xf[list(best.candidates)],
                n,
                t0_s=0.0,
                tf_s=tof,
                impulse_times_s=np.linspace(0.0, tof, 7),
                path_times_s=np.linspace(0.0, tof, 61),
                keep_out_radius_m=SAFE.keep_out_radius_m,
                min_separation_m=SAFE.min_separation_m,
            )
            t_transfer = time.perf_counter() - t0
            print(
                f"  {count:3d} {world.pois.count:5d}  {t_assign:8.2f}  {t_transfer:10.2f}  "
                f"{plan.iterations:6d}  {plan.delta_v_total_mps:12.4f}"
            )


def bench_gap(seeds: int) -> None:
    """Greedy and greedy + swaps against exhaustive search."""
    world = build_world(world_spec(load_scenario(SHORT)))
    n = world.n_rad_s
    tof = 0.75 * orbital_period_s(n)
    ratios: dict[str, list[float]] = {"greedy": [], "greedy+swaps": []}
    optimal = {"greedy": 0, "greedy+swaps": 0}
    t_greedy = t_exh = 0.0
    for seed in range(seeds):
        cands = candidate_pros(10, n, seed=seed, keep_out_radius_m=15.0, reach_m=250.0)
        for horizon in (300.0, 1000.0):
            grid = (np.arange(20) + 0.5) * horizon / 20
            gains = gain_matrix(
                world.visibility, pro_positions_grid_m(cands, n, grid), horizon / 20, 1e-4
            )
            sep = min_pairwise_separation_m(pro_positions_grid_m(cands, n, period_grid_s(n)))
            xf = np.stack([pro_state_lvlh(p, n, tof) for p in cands])
            for count in (2, 3):
                starts = candidate_pros(
                    count, n, seed=100 + seed, keep_out_radius_m=15.0, reach_m=250.0
                )
                x0 = np.stack([pro_state_lvlh(p, n, 0.0) for p in starts])
                fuel = two_impulse_delta_v_mps(x0[:, None], xf[None], n, tof)
                for weight in (0.0, 20.0, 200.0):
                    problem = AssignmentProblem(
                        gains=gains,
                        prior_information=np.ones(gains.shape[1]),
                        importance=world.pois.importance,
                        fuel_mps=fuel,
                        fuel_weight=weight,
                        compatible=sep >= 10.0,
                    )
                    t0 = time.perf_counter()
                    g = greedy_assign(problem)
                    s = improve_by_swaps(problem, g)
                    t_greedy += time.perf_counter() - t0
                    t0 = time.perf_counter()
                    opt = exhaustive_assign(problem)
                    t_exh += time.perf_counter() - t0
                    j0 = problem.h(())
                    for name, a in (("greedy", g), ("greedy+swaps", s)):
                        ratios[name].append((j0 - a.cost) / (j0 - opt.cost))
                        optimal[name] += a.cost <= opt.cost + 1e-12
    total = len(ratios["greedy"])
    print(
        f"greedy vs exhaustive: {total} instances (10 candidates, N = 2, 3; horizons 300, 1000 s;"
    )
    print(
        "  fuel weight 0, 20, 200 H per m/s); fraction of the optimal improvement (J0 - J)/(J0 - J*)"
    )
    for name, r in ratios.items():
        print(
            f"  {name:13s} min {min(r):.4f}  mean {np.mean(r):.4f}  optimal in "
            f"{optimal[name]}/{total}"
        )
    print(
        f"  time: greedy+swaps {t_greedy * 1e3 / total:.2f} ms, exhaustive {t_exh * 1e3 / total:.2f} ms per instance"
    )


def _slsqp_reference(
    x0: np.ndarray, xf: np.ndarray, n: float, times: np.ndarray, tof: float
) -> float:
    """Total delta-v of the same problem by scipy SLSQP on ``sum sqrt(|dv|^2 + eps^2)``."""
    g = impulse_response(n, np.array([tof]), times)[0] * 1e-3  # per mm/s
    from swarm_fdir.inspection.orbits import hcw_propagate

    b = xf - hcw_propagate(x0, n, tof)
    u0 = np.linalg.lstsq(g, b, rcond=None)[0]
    eps = 1e-6

    def cost(u: np.ndarray) -> float:
        return float(np.sqrt((u.reshape(-1, 3) ** 2).sum(axis=1) + eps**2).sum())

    res = minimize(
        cost,
        u0,
        method="SLSQP",
        constraints=[{"type": "eq", "fun": lambda u: g @ u - b, "jac": lambda u: g}],
        options={"maxiter": 1000, "ftol": 1e-12},
    )
    u = res.x
    return float(np.linalg.norm(u.reshape(-1, 3), axis=1).sum()) * 1e-3


def bench_transfers(instances: int) -> list[tuple]:
    """Convex optimum vs two-impulse closed form and SLSQP; returns the instances for J2."""
    world_n = build_world(world_spec(load_scenario(SHORT))).n_rad_s
    n = world_n
    tof = 0.75 * orbital_period_s(n)
    times = np.linspace(0.0, tof, 7)
    pros = candidate_pros(2 * instances, n, seed=42, keep_out_radius_m=15.0, reach_m=250.0)
    rows = []
    worst_ref = 0.0
    never_above = True
    savings = []
    t_solve = 0.0
    for i in range(instances):
        x0 = pro_state_lvlh(pros[2 * i], n, 0.0)
        xf = pro_state_lvlh(pros[2 * i + 1], n, tof)
        closed = float(two_impulse_delta_v_mps(x0, xf, n, tof))
        t0 = time.perf_counter()
        plan = min_fuel_transfers(x0, xf, n, t0_s=0.0, tf_s=tof, impulse_times_s=times)
        t_solve += time.perf_counter() - t0
        ref = _slsqp_reference(x0, xf, n, times, tof)
        dv = plan.delta_v_total_mps
        never_above &= dv <= closed * (1 + 1e-7)
        worst_ref = max(worst_ref, abs(dv - ref) / ref)
        savings.append(1 - dv / closed)
        rows.append((x0, xf, plan))
    print(f"transfers: {instances} random PRO-to-PRO instances, 0.75 orbit, 7 impulse times")
    print(
        f"  convex never above the two-impulse closed form: {never_above}; saving vs closed form "
        f"min {min(savings):.1%} mean {np.mean(savings):.1%} max {max(savings):.1%}"
    )
    print(f"  worst relative difference to the SLSQP reference: {worst_ref:.2e} (target < 2e-2)")
    print(f"  solve time {t_solve * 1e3 / instances:.1f} ms per transfer (cvxpy + Clarabel)")
    return rows


def bench_j2_miss(rows: list[tuple]) -> None:
    """Fly the HCW plans in the truth dynamics (impulses applied at their times) and report the
    terminal miss against the target PRO state."""
    scenario = load_scenario(SHORT)
    chief = circular_chief_state_eci(scenario.orbit.altitude_m, scenario.orbit.inclination_rad)
    n = build_world(world_spec(scenario)).n_rad_s
    tof = 0.75 * orbital_period_s(n)
    for model in ("hcw", "two_body", "j2"):
        miss_pos, miss_vel = [], []
        for x0, xf, plan in rows:
            tp = TruthPropagator(model, chief, x0[None, :])
            for t, dv in zip(plan.impulse_times_s, plan.delta_v_lvlh_mps[0], strict=True):
                tp.advance_to(float(t))
                tp.apply_delta_v_lvlh(0, dv)
            tp.advance_to(tof)
            end = tp.rel_states_lvlh()[0]
            miss_pos.append(np.linalg.norm(end[:3] - xf[:3]))
            miss_vel.append(np.linalg.norm(end[3:] - xf[3:]))
        print(
            f"  flown in {model:8s}: terminal miss mean {np.mean(miss_pos):.3f} m, max "
            f"{max(miss_pos):.3f} m; velocity max {max(miss_vel) * 1e3:.3f} mm/s "
            f"(after {tof / 60:.0f} min)"
        )


def _nominal_h(world, scenario, pros: tuple, steps: int) -> float:
    """``H`` after ``steps`` ticks of the project's nominal predictor (pointing policy, 1 s
    ticks, ``inspection.prediction.NominalSwarm``) with the agents on ``pros``."""
    w = dataclasses.replace(world, pros=tuple(pros))
    model = NominalSwarm(
        w,
        prior_variance=scenario.target.prior_variance,
        variance_coeff=scenario.sensor.variance_coeff,
        dt_s=scenario.time.dt_s,
        slew_rate_rad_s=scenario.sensor.slew_rate_rad_s,
        consensus_every=max(1, round(scenario.fdir.consensus_interval_s / scenario.time.dt_s)),
        switch_ratio=scenario.sensor.target_switch_ratio,
    )
    for _ in range(steps):
        model.step()
    return model.map.cost()


def bench_predictor(random_sets: int) -> None:
    """The assignment's coarse predictor against the nominal predictor, and planned PROs against
    the scenario's and random safe sets, on scenarios/short.toml (300 s)."""
    scenario = load_scenario(SHORT)
    world = build_world(world_spec(scenario))
    n = world.n_rad_s
    horizon = scenario.time.duration_s
    options = PlanningOptions(safe=SAFE, horizon_s=horizon, grid_step_s=15.0, fuel_weight=0.0)
    starts = np.stack([pro_state_lvlh(p, n, 0.0) for p in world.pros])
    target = TargetModel(world.visibility, world.pois.importance, 1e-4, n)
    planned = plan_mission(target, 1.0, starts, options, include=world.pros).pros
    pool = candidate_pros(200, n, seed=99, keep_out_radius_m=SAFE.keep_out_radius_m, reach_m=250.0)
    sep = min_pairwise_separation_m(pro_positions_grid_m(pool, n, period_grid_s(n)))
    rng = np.random.default_rng(5)
    sets: list[tuple[str, tuple]] = [("scenario", world.pros), ("planned", planned)]
    while len(sets) < 2 + random_sets:
        pick = rng.choice(len(pool), size=len(world.pros), replace=False)
        if all(sep[a, b] >= SAFE.min_separation_m for a in pick for b in pick if a != b):
            sets.append((f"random {len(sets) - 1}", tuple(pool[i] for i in pick)))
    coarse, nominal = [], []
    for _, pros in sets:
        coarse.append(predicted_h(target, 1.0, pros, options))
        nominal.append(_nominal_h(world, scenario, pros, round(horizon / scenario.time.dt_s)))
    rho = spearmanr(coarse, nominal).statistic
    print(
        f"predictors on {scenario.name!r}, {horizon:.0f} s: H by the assignment's coarse grid "
        f"(15 s, camera at the centre) vs the nominal predictor (1 s, pointing policy)"
    )
    for (name, _), c, m in list(zip(sets, coarse, nominal, strict=True))[:4]:
        print(f"  {name:10s} coarse {c:8.4f}  nominal {m:8.4f}")
    best_random = min(nominal[2:])
    print(f"  Spearman rank correlation over {len(sets)} PRO sets: {rho:.3f}")
    print(
        f"  nominal H: planned {nominal[1]:.4f}, scenario {nominal[0]:.4f}, best of "
        f"{random_sets} random safe sets {best_random:.4f} (fuel free, from the scenario's PROs)"
    )


def main() -> None:
    """Run and print."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and seeds")
    args = parser.parse_args()
    if args.quick:
        bench_scaling([3, 5], [200])
    else:
        bench_scaling([3, 5, 8, 12], [200, 500, 1000])
    for name, run in (
        ("predictor", lambda: bench_predictor(5 if args.quick else 20)),
        ("gap", lambda: bench_gap(2 if args.quick else 10)),
        ("transfers", lambda: bench_transfers(20)),
    ):
        t0 = time.perf_counter()
        rows = run()
        print(f"  ({name}: {time.perf_counter() - t0:.1f} s)")
    print("HCW plans flown in the truth dynamics (sim.dynamics), 20 instances:")
    t0 = time.perf_counter()
    bench_j2_miss(rows)
    print(f"  (truth: {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
