"""The agent's handlers of the recovery commands (``wire.recovery_commands``; registered in
``agents/commands.py``'s handler table on import). Pure: no transport.
"""

from __future__ import annotations

from swarm_fdir.agents.commands import CommandTarget, register_handler
from swarm_fdir.wire.commands import CommandArgs, FlyPlan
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
