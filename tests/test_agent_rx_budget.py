"""Issue 35: the agent's receive bundle has a byte budget derived from the scenario
(``wire.lockstep.agent_rx_budget_bytes``: the neighbours' shares, the ground's ack, at most
``COMMANDS_PER_BUNDLE`` of the largest plan the run's horizon allows). An honest planned run
with re-plans refuses nothing; a bundle above the budget is refused (``over_budget``) and
counted, never held (docs/protocol.md, "Memory bound")."""

from __future__ import annotations

import dataclasses

from swarm_fdir.agents import node as agent_node
from swarm_fdir.app.harness import world_for
from swarm_fdir.ground.commands import CommandSender
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.commands import MAX_IMPULSES, FlyPlan
from swarm_fdir.wire.lockstep import (
    COMMANDS_PER_BUNDLE,
    INBOX_BUDGET_MIN_BYTES,
    agent_rx_budget_bytes,
    command_bytes,
)
from swarm_fdir.wire.schema import MAX_MESSAGE_BYTES, Command, Packet, RxBundle, held_bytes
from tests.e2e_util import SHORT
from tests.test_replan import KICK, _run


def _plan_command(n: int, cid: int = 1) -> Command:
    args = FlyPlan(
        pro=(10.0, 10.0, 10.0, 0.0, 0.0),
        burn_ticks=tuple(range(n)),
        dv_lvlh_mps=((0.01, 0.0, 0.0),) * n,
    )
    ints, floats = args.to_wire()
    return Command(
        src=keys.GROUND,
        seq=cid,
        t_ns=0,
        agent=0,
        command_id=cid,
        command=args.KIND,
        ints=ints,
        floats=floats,
    )


def test_the_budget_covers_the_largest_plan_and_counts_its_tuples() -> None:
    """held_bytes counts a command's tuples, so the largest honest plan is within
    ``command_bytes`` and the budget holds ``COMMANDS_PER_BUNDLE`` of them."""
    cmd = _plan_command(MAX_IMPULSES)
    packet = held_bytes(cmd) + 512
    assert packet <= command_bytes(10_000)
    assert held_bytes(cmd) > 32 * 4 * MAX_IMPULSES  # the tuples are counted, not 512 bytes
    budget = agent_rx_budget_bytes(5, 200, 300)
    assert budget >= 2 * COMMANDS_PER_BUNDLE * packet
    assert agent_rx_budget_bytes(1, 1, 1) == INBOX_BUDGET_MIN_BYTES
    assert budget < MAX_MESSAGE_BYTES  # tighter than the schema's cap (before: 16 MiB held)


def test_the_ground_sends_at_most_the_budgeted_commands_per_agent() -> None:
    sender = CommandSender(resend_ticks=2)
    for _ in range(COMMANDS_PER_BUNDLE + 3):
        sender.queue(0, FlyPlan(pro=(1.0, 1.0, 1.0, 0.0, 0.0), burn_ticks=(), dv_lvlh_mps=()), 0)
    sender.queue(1, FlyPlan(pro=(1.0, 1.0, 1.0, 0.0, 0.0), burn_ticks=(), dv_lvlh_mps=()), 0)
    first, _ = sender.transmit(0, 0, lambda _a: True)
    assert sum(p.dst == "agent-0" for p in first) == COMMANDS_PER_BUNDLE
    assert sum(p.dst == "agent-1" for p in first) == 1
    second, _ = sender.transmit(1, 0, lambda _a: True)  # the rest at the next transmit tick
    assert sum(p.dst == "agent-0" for p in second) == 3


def test_an_oversized_rx_bundle_is_refused_and_counted() -> None:
    """A bundle of commands whose tuples (~2.7 MiB of msgpack floats, within the schema's cap)
    would hold far more than the budget: refused ``over_budget``, never held; the honest-sized
    one next to it is held."""
    scenario = load_scenario(SHORT)
    core = agent_node.build_core(scenario, 0, world_for(scenario))
    budget = agent_rx_budget_bytes(
        scenario.agents.count, core.world.pois.count, scenario.time.n_ticks
    )
    big = Command(
        src=keys.GROUND,
        seq=1,
        t_ns=0,
        agent=0,
        command_id=1,
        command="fly_plan",
        ints=(),
        floats=(0.5,) * 300_000,
    )
    oversized = RxBundle(
        src=keys.COMMS,
        seq=1,
        t_ns=0,
        tick=1,
        dst="agent-0",
        packets=(Packet(src=keys.GROUND, dst="agent-0", payload=big),),
    )
    assert held_bytes(oversized) > budget
    core.accept(oversized)
    assert core.rejected.get("over_budget") == 1
    assert not core._inputs.has(1, "rx")
    honest = dataclasses.replace(
        oversized,
        packets=(Packet(src=keys.GROUND, dst="agent-0", payload=_plan_command(MAX_IMPULSES)),),
    )
    core.accept(honest)
    assert core._inputs.has(1, "rx") and core.rejected.get("over_budget") == 1


def test_an_honest_planned_run_with_replans_refuses_nothing(tmp_path) -> None:
    """Informative PROs (the ground's flight plans) and a passivation re-planned around: every
    plan and re-plan reaches its agent, nothing is refused for its size."""
    events, summary, _ = _run(tmp_path, "budget", faults=(KICK,), pros="informative")
    assert {e["agent"] for e in events if e["kind"] == "replan_adopted"}
    assert any(e["kind"] == "command_acked" and e["command"] == "fly_plan" for e in events)
    over = {n: c["over_budget"] for n, c in summary["rejected"].items() if "over_budget" in c}
    assert not over, over
