"""The agent's handlers of the recovery commands (``wire.recovery_commands``; registered in
``agents/commands.py``'s handler table on import), and a passivated agent's on-board
keep-out guard (``planning.escape``: its escape burns). Pure: no transport.
"""

from __future__ import annotations

import numpy as np

from swarm_fdir.agents.commands import CommandTarget, register_handler
from swarm_fdir.inspection.world import World
from swarm_fdir.planning.escape import Declined, Escape, KeepOutGuard
from swarm_fdir.planning.navfit import NavNoise
from swarm_fdir.scenario import Scenario
from swarm_fdir.scenario.views import safe_set
from swarm_fdir.wire.commands import CommandArgs, FlyPlan
from swarm_fdir.wire.events import RunEvent
from swarm_fdir.wire.recovery_commands import NavCorrection, Passivate, QuarantineSource, Replan


@register_handler(QuarantineSource.KIND)
def _quarantine(target: CommandTarget, args: CommandArgs, tick: int) -> None:
    """Quarantine a source in the agent's map (exact retraction) or release it."""
    assert isinstance(args, QuarantineSource)
    infomap = target.map  # type: ignore[attr-defined]  # AgentCore's InformationMap
    if not infomap.keep_history or args.source == target.agent_id:
        return  # recovery off in this agent's scenario, or its own row: nothing to retract
    if args.on:
        infomap.quarantine(args.source, args.since_t_ns, args.weight)
    else:
        infomap.release(args.source)


@register_handler(Passivate.KIND)
def _passivate(target: CommandTarget, args: CommandArgs, tick: int) -> None:
    """Thrusters off (or on again): the next ``AgentStep`` says so to the sim."""
    assert isinstance(args, Passivate)
    target.passivated = args.on  # type: ignore[attr-defined]


@register_handler(NavCorrection.KIND)
def _nav_correction(target: CommandTarget, args: CommandArgs, tick: int) -> None:
    """Subtract the ground's bias estimate from the navigation position from now on."""
    assert isinstance(args, NavCorrection)
    target.nav_correction_m = args.bias_lvlh_m  # type: ignore[attr-defined]


@register_handler(Replan.KIND)
def _replan(target: CommandTarget, args: CommandArgs, tick: int) -> None:
    """Take a re-plan (``wire.recovery_commands.Replan``): the plan in force up to
    ``from_tick``, the new impulses from it. Refused (``ValueError``) when it comes too late to
    be flown from ``from_tick`` (the step of tick ``k`` fires at ``k + lead``) or when the plan
    in force is not the one it was made on (a newer one came first)."""
    assert isinstance(args, Replan)
    lead = getattr(target, "burn_lead_ticks", 1)
    if args.from_tick < tick + lead:
        raise ValueError(
            f"replan arrived at tick {tick}, too late to fly it from tick {args.from_tick}"
        )
    version = getattr(target, "plan_version", 0)
    if version != args.base:
        raise ValueError(f"replan made on plan {args.base}, plan {version} is in force")
    old: FlyPlan | None = getattr(target, "plan", None)
    keep = (
        [
            (t, dv)
            for t, dv in zip(old.burn_ticks, old.dv_lvlh_mps, strict=True)
            if t < args.from_tick
        ]
        if old is not None
        else []
    )
    target.plan = FlyPlan(  # type: ignore[attr-defined]  # AgentCore holds it
        pro=args.pro,
        burn_ticks=tuple(t for t, _ in keep) + args.burn_ticks,
        dv_lvlh_mps=tuple(dv for _, dv in keep) + args.dv_lvlh_mps,
    )
    target.plan_version = args.version  # type: ignore[attr-defined]


class EscapeBurnDecided(RunEvent, kind="escape_burn"):
    """Passivated agent ``agent``'s on-board keep-out guard (``planning.escape.KeepOutGuard``)
    decided an escape burn: the 3-sigma tube of its coast (fitted to its own navigation
    states) came ``approach_m`` from the target at ``t_approach_s`` (trigger ``trigger_m``);
    the burn ``dv_lvlh_mps`` (``delta_v_mps``) fired at ``fire_tick`` keeps ``clear_m``
    (``after_m`` predicted); ``separation_kept``: the others' planned paths kept too."""

    agent: int
    fire_tick: int
    dv_lvlh_mps: tuple[float, float, float]
    delta_v_mps: float
    approach_m: float
    t_approach_s: float
    trigger_m: float
    clear_m: float
    after_m: float
    separation_kept: bool


class EscapeDeclined(RunEvent, kind="escape_declined"):
    """Passivated ``agent``'s coast's 3-sigma tube comes ``approach_m`` from the target at
    ``t_approach_s`` (trigger ``trigger_m``) and no escape burn can keep it out (``why``).
    Once per approach."""

    agent: int
    approach_m: float
    t_approach_s: float
    trigger_m: float
    why: str


def build_guard(scenario: Scenario, world: World, agent_id: int) -> KeepOutGuard | None:
    """The on-board keep-out guard of a passivated agent (with ``[recovery] enabled`` and
    ``check_passivation``; None otherwise): the safe set's keep-out and separation
    (``scenario.views.safe_set``), the planner's margin, the navigation error of ``[sensor]``,
    the agent's actuation lead, and the others' planned paths from its copy of the plan."""
    rec = scenario.recovery
    if not (rec.enabled and rec.check_passivation):
        return None
    safe = safe_set(scenario, world)
    sensor = scenario.sensor
    others = [i for i in range(scenario.agents.count) if i != agent_id]

    def planned(t_s: np.ndarray) -> np.ndarray | None:
        if not others:
            return None
        rows = np.stack([world.planned_positions_lvlh_m(float(t)) for t in t_s], axis=1)
        return rows[others]

    return KeepOutGuard(
        n_rad_s=world.n_rad_s,
        dt_s=scenario.time.dt_s,
        keep_out_m=safe.keep_out_radius_m,
        margin_m=scenario.planning.margin_m,
        separation_m=safe.min_separation_m,
        noise=NavNoise(
            white_m=sensor.nav_noise_m,
            gm_sigma_m=sensor.nav_gm_sigma_m,
            gm_tau_s=sensor.nav_gm_tau_s,
        ),
        burn_lead_ticks=1 + sensor.actuation_latency_ticks,
        planned=planned,
        own_plan=lambda t_s: np.stack(
            [world.planned_positions_lvlh_m(float(t))[agent_id] for t in t_s]
        ),
    )


def guard_step(
    guard: KeepOutGuard, agent_id: int, passivated: bool, state: np.ndarray, tick: int, t_ns: int
) -> tuple[tuple[int, tuple[float, float, float]] | None, list[RunEvent]]:
    """One tick of the guard: ``(escape to fire (tick, dv) or None, events)``. A passivation
    just executed starts it (the coast from the first tick the step's thrusters are off); an
    undone one stops it."""
    if not passivated:
        if guard.since_tick is not None:
            guard.stop()
        return None, []
    if guard.since_tick is None:
        guard.restart(tick + guard.burn_lead_ticks)
    decision = guard.observe(state, tick)
    if isinstance(decision, Escape):
        x, y, z = (float(c) for c in decision.dv_lvlh_mps)
        dv = (x, y, z)
        fire = tick + guard.burn_lead_ticks
        event = EscapeBurnDecided(
            t_ns=t_ns,
            agent=agent_id,
            fire_tick=fire,
            dv_lvlh_mps=dv,
            delta_v_mps=float(np.linalg.norm(decision.dv_lvlh_mps)),
            approach_m=decision.before.distance_m,
            t_approach_s=decision.before.t_s,
            trigger_m=guard.trigger_m,
            clear_m=decision.clear_m,
            after_m=decision.after_m,
            separation_kept=decision.separation_kept,
        )
        return (fire, dv), [event]
    if isinstance(decision, Declined):
        declined = EscapeDeclined(
            t_ns=t_ns,
            agent=agent_id,
            approach_m=decision.before.distance_m,
            t_approach_s=decision.before.t_s,
            trigger_m=guard.trigger_m,
            why=decision.why,
        )
        return None, [declined]
    return None, []
