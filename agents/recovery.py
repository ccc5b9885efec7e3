"""The agent's handlers of the recovery commands (``wire.recovery_commands``; registered in
``agents/commands.py``'s handler table on import). Pure: no transport.
"""

from __future__ import annotations

from swarm_fdir.agents.commands import CommandTarget, register_handler
from swarm_fdir.wire.commands import CommandArgs
from swarm_fdir.wire.recovery_commands import NavCorrection, Passivate, QuarantineSource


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
