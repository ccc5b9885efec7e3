"""``fdir plan SCENARIO``: the paper's orbit assignment phase without running the simulation
(docs/planning.md): the assigned PROs, each agent's predicted H contribution, the insertion
transfers and their delta-v, the safe-set check; printed, and with ``--out FILE`` written as JSON.

The planning parameters are options (the scenario has no ``[planning]`` table yet), each with a
default derived from the scenario:

- ``--horizon-s``: the run's duration, at most 2 orbits (the paper predicts 2 orbits);
- ``--grid-step-s``: horizon / 20, at most 60 s;
- ``--keep-out-m``: the target's bounding radius + 5 m;
- ``--min-separation-m``: 10 m;
- reach: ``[sensor] max_range_m``;
- ``--fuel-weight``: 1.0, in units of the prior cost ``H0`` per m/s (lambda = weight x H0);
- ``--candidates``: 60 (the scenario's own PROs first, where safe); ``--seed``: the scenario's;
- start: each agent on its scenario PRO at t = 0 (today's start; staying costs 0 m/s), or with
  ``--start-offset-m D`` a deployment train at rest on the V-bar behind the target, agent i at
  ``y = -(D + 2 i d_min)`` (an HCW equilibrium), inserted in ``--transfer-orbits`` (0.75) orbits
  with ``--impulses`` (7) allowed impulse times;
- ``--objective``: ``time`` (the default: the predicted time until H reaches ``[planning]
  completion_fraction`` of ``H0``, + fuel; docs/planning.md) or ``horizon`` (H at the horizon +
  fuel);
- ``--without ID`` (repeatable): re-plan for the swarm that lost these agents (the others start
  on their scenario PROs; ``h_scenario_pros`` is then what the survivors' PROs alone give).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

HELP = "plan informative PROs and minimum-fuel insertions (no simulation)"


def add_parser(sub: Any) -> None:
    """Register ``fdir plan`` on the ``fdir`` subparsers."""
    p = sub.add_parser("plan", help=HELP, description=__doc__.split("\n\n")[0])
    p.add_argument("scenario", type=Path, help="scenario TOML file")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="also write JSON here")
    p.add_argument("--horizon-s", type=float, default=None, help="information horizon [s]")
    p.add_argument("--grid-step-s", type=float, default=None, help="prediction grid step [s]")
    p.add_argument("--fuel-weight", type=float, default=1.0, help="lambda in H0 per m/s (1.0)")
    p.add_argument("--keep-out-m", type=float, default=None, help="keep-out radius [m]")
    p.add_argument("--min-separation-m", type=float, default=10.0, help="between agents (10)")
    p.add_argument("--candidates", type=int, default=60, help="candidate PROs (60)")
    p.add_argument("--seed", type=int, default=None, help="candidate seed (the scenario's)")
    p.add_argument(
        "--start-offset-m",
        type=float,
        default=None,
        metavar="D",
        help="start in a V-bar deployment train D m behind the target (default: on the PROs)",
    )
    p.add_argument(
        "--without",
        type=int,
        action="append",
        metavar="ID",
        help="re-plan the swarm without this (lost) agent; its PRO stays a candidate (repeatable)",
    )
    p.add_argument("--transfer-orbits", type=float, default=0.75, help="insertion time (0.75)")
    p.add_argument(
        "--objective",
        choices=("horizon", "time"),
        default="time",
        help="minimise the predicted time to complete (default) or H at the horizon",
    )
    p.add_argument("--impulses", type=int, default=7, help="allowed impulse times (7)")


def run_plan(args: argparse.Namespace) -> int:
    """Run ``fdir plan``; 0 on success, 2 on bad input."""
    from swarm_fdir.scenario.load import load_scenario
    from swarm_fdir.scenario.model import ScenarioError
    from swarm_fdir.wire.exitcodes import ExitCode

    try:
        scenario = load_scenario(args.scenario)
        report = plan_report(scenario, args)
    except (ScenarioError, ValueError) as exc:
        print(f"fdir: {exc}", file=sys.stderr)
        return ExitCode.BAD_INPUT
    print(format_report(report))
    if args.out is not None:
        from swarm_fdir.jsonsafe import to_jsonable

        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(to_jsonable(report), indent=2) + "\n")
        print(f"fdir: plan written to {args.out}", file=sys.stderr)
    return 0


def plan_report(scenario: Any, args: argparse.Namespace) -> dict[str, Any]:
    """The plan of ``scenario`` under the options in ``args``, as a JSON-ready dict."""
    import numpy as np  # not at import: ``fdir`` sets the BLAS threads before numpy loads

    from swarm_fdir.inspection.orbits import orbital_period_s, pro_state_lvlh
    from swarm_fdir.inspection.world import build_world
    from swarm_fdir.planning.mission import (
        PlanningOptions,
        plan_mission,
        predicted_completion_s,
        predicted_h,
    )
    from swarm_fdir.planning.safe_set import SafeSet
    from swarm_fdir.scenario.views import completion_h, prior_cost, target_model, world_spec

    world = build_world(world_spec(scenario))
    n = world.n_rad_s
    period = orbital_period_s(n)
    horizon = args.horizon_s or min(scenario.time.duration_s, 2.0 * period)
    radius = float(np.linalg.norm(np.asarray(world.mesh.vertices), axis=1).max())
    safe = SafeSet(
        keep_out_radius_m=args.keep_out_m if args.keep_out_m is not None else radius + 5.0,
        min_separation_m=args.min_separation_m,
        max_range_m=scenario.sensor.max_range_m,
    )
    h0 = prior_cost(scenario, world)
    options = PlanningOptions(
        safe=safe,
        horizon_s=horizon,
        grid_step_s=args.grid_step_s or min(60.0, horizon / 20.0),
        fuel_weight=args.fuel_weight * h0,
        n_candidates=args.candidates,
        seed=scenario.seed if args.seed is None else args.seed,
        transfer_orbits=args.transfer_orbits,
        n_impulses=args.impulses,
        objective=args.objective,
        completion_h=completion_h(scenario, world),
    )
    lost = set(args.without or ())
    if not lost < set(range(scenario.agents.count)):
        raise ValueError(f"--without {sorted(lost)}: agents are 0..{scenario.agents.count - 1}")
    ids = [i for i in range(scenario.agents.count) if i not in lost]
    count = len(ids)
    own = tuple(world.pros[i] for i in ids)
    if args.start_offset_m is None:
        starts = np.stack([pro_state_lvlh(p, n, 0.0) for p in own])
        start = "on the scenario's PROs"
    else:
        starts = np.zeros((count, 6))
        starts[:, 1] = -(args.start_offset_m + 2.0 * safe.min_separation_m * np.arange(count))
        start = f"V-bar deployment train from {args.start_offset_m} m behind the target"
    if lost:
        start += f", without agent(s) {', '.join(map(str, sorted(lost)))}"
    target = target_model(scenario, world)
    plan = plan_mission(target, scenario.target.prior_variance, starts, options, include=world.pros)
    h_fixed = predicted_h(target, scenario.target.prior_variance, own, options)
    w = scenario.target.prior_variance
    t_planned = predicted_completion_s(target, w, plan.pros, options)
    t_fixed = predicted_completion_s(target, w, own, options)
    agents = []
    for k, (i, pro) in enumerate(zip(ids, plan.pros, strict=True)):
        impulses = []
        if plan.transfers is not None:
            for t, dv in zip(
                plan.transfers.impulse_times_s, plan.transfers.delta_v_lvlh_mps[k], strict=True
            ):
                if np.linalg.norm(dv) > 1e-9:
                    impulses.append({"t_s": float(t), "dv_lvlh_mps": [float(v) for v in dv]})
        agents.append(
            {
                "id": i,
                "pro": {
                    "rho_x_m": pro.rho_x_m,
                    "rho_y_m": pro.rho_y_m,
                    "rho_z_m": pro.rho_z_m,
                    "alpha_deg": math.degrees(pro.alpha_rad),
                    "beta_deg": math.degrees(pro.beta_rad),
                },
                "scenario_pro": pro == world.pros[i],
                "h_reduction": plan.assignment.h_reduction[k],
                "delta_v_mps": plan.delta_v_mps[k],
                "impulses": impulses,
            }
        )
    return {
        "scenario": scenario.name,
        "start": start,
        "options": {
            "horizon_s": horizon,
            "grid_step_s": options.grid_step_s,
            "fuel_weight_per_mps": options.fuel_weight,
            "keep_out_radius_m": safe.keep_out_radius_m,
            "min_separation_m": safe.min_separation_m,
            "max_range_m": safe.max_range_m,
            "candidates": len(plan.candidates),
            "seed": options.seed,
            "transfer_s": plan.transfer_end_s - plan.transfer_start_s,
            "objective": options.objective,
            "completion_h": options.completion_h,
        },
        "h_prior": plan.h_prior,
        "h_planned": plan.assignment.h,
        "h_scenario_pros": h_fixed,
        "time_to_complete_planned_s": t_planned,
        "time_to_complete_scenario_pros_s": t_fixed,
        "cost": plan.assignment.cost,
        "delta_v_total_mps": float(sum(plan.delta_v_mps)),
        "agents": agents,
        "safe_set_violations": [v.__dict__ for v in plan.violations],
    }


def format_report(report: dict[str, Any]) -> str:
    """The human-readable table of a :func:`plan_report`."""
    o = report["options"]
    lines = [
        f"plan of {report['scenario']!r}: start {report['start']}",
        f"  horizon {o['horizon_s']:.0f} s (grid {o['grid_step_s']:.0f} s), {o['candidates']} "
        f"candidates, keep-out {o['keep_out_radius_m']:.1f} m, separation "
        f"{o['min_separation_m']:.1f} m, reach {o['max_range_m']:.0f} m",
        f"  H: prior {report['h_prior']:.4g}, planned {report['h_planned']:.4g}, "
        f"scenario PROs {report['h_scenario_pros']:.4g} (objective {o['objective']})",
        f"  predicted time to complete (H <= {o['completion_h']:.4g}): planned "
        f"{_seconds(report['time_to_complete_planned_s'])}, scenario PROs "
        f"{_seconds(report['time_to_complete_scenario_pros_s'])} (PROs flown from the start)",
        "  agent  rho_x_m  rho_y_m  rho_z_m  alpha_deg  beta_deg  H_reduction  delta_v_mps",
    ]
    for a in report["agents"]:
        p = a["pro"]
        mark = " (scenario)" if a["scenario_pro"] else ""
        lines.append(
            f"  {a['id']:5d}  {p['rho_x_m']:7.1f}  {p['rho_y_m']:7.1f}  {p['rho_z_m']:7.1f}  "
            f"{p['alpha_deg']:9.1f}  {p['beta_deg']:8.1f}  {a['h_reduction']:11.4g}  "
            f"{a['delta_v_mps']:11.4f}{mark}"
        )
    lines.append(
        f"  total delta-v {report['delta_v_total_mps']:.4f} m/s; safe-set violations: "
        f"{len(report['safe_set_violations'])}"
    )
    return "\n".join(lines)


def _seconds(t: float | None) -> str:
    """``t`` in whole seconds, or "not within the horizon"."""
    return "not within the horizon" if t is None else f"{t:.0f} s"
