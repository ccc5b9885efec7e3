"""Memory of the comms proxy under a flood of forged 15 MB bundles (issue 35 #3).

The attack of issue 35: 216 forged bundles of about 15 MB each (one information share of 1.9
million float64 gains; the wire limit is 16 MiB) on the five agents' transmit keys, for every
tick inside comms' look-ahead window (``COMMS_WINDOW_TICKS``), up to ``MAX_COPIES`` different
copies per slot, delivered through the real shell path (``runtime.accept_sample``: decode, key
contract, the core). Before the per-sender budget the core held them all (18 ticks x 4 copies x
15 MB per sender: 3.3 GB in comms and an abort); with it, each sender's held bundles stay under
``comms.core.sender_budget_bytes``.

Prints the core's peak held bytes, the budget and the process's peak RSS (``ru_maxrss``) before
and after. ``--no-budget`` shows the old behaviour (the budget lifted): careful, gigabytes.

``--ground``: the same flood at the ground's inbox instead (plain mode: anyone may publish on
the comms proxy's keys): forged mails announcing a bundle for each of the
``GROUND_WINDOW_TICKS`` ticks, then one forged 15 MB receive bundle per tick. Before the slot's
byte budget (``lockstep.rx_budget_bytes``) the ground held one per tick (18 x 15 MB); with it,
each is refused ``over_budget``.

    .venv/bin/python bench/bench_flood_memory.py [--bundles 216] [--no-budget] [--ground]
"""

from __future__ import annotations

import argparse
import resource

import numpy as np

from swarm_fdir.comms import node as comms_node
from swarm_fdir.ground import node as ground_node
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.lockstep import COMMS_WINDOW_TICKS, GROUND_WINDOW_TICKS
from swarm_fdir.wire.runtime import accept_sample
from swarm_fdir.wire.schema import InfoShare, Mail, Packet, RxBundle, TxBundle, encode, held_bytes

RUN = "flood"
GAINS = 1_900_000  # float64 elements: about 15 MB on the wire


def rss_mb() -> float:
    """Peak resident set size of this process [MiB] (Linux: ru_maxrss is in KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def flood(core, n_bundles: int, gains: int = GAINS) -> int:
    """Deliver ``n_bundles`` forged, all different bundles to ``core``; returns how many."""
    row = np.ones((1, gains))
    sent = 0
    for j in range(n_bundles):
        agent = j % core.n_agents
        tick = (j // core.n_agents) % COMMS_WINDOW_TICKS
        node = keys.agent_node(agent)
        share = InfoShare(src=node, seq=j + 1, t_ns=0, agent=agent, sources=(agent,), gains=row)
        bundle = TxBundle(
            src=node, seq=j, t_ns=0, tick=tick, packets=(Packet(src=node, dst="*", payload=share),)
        )
        key = keys.topic_key(RUN, Topic("agent_tx", agent))
        accept_sample(core, key, encode(bundle), lambda *a: None)
        sent += 1
    return sent


def flood_ground(core, gains: int = GAINS) -> int:
    """Forged mails for ticks ``1 .. GROUND_WINDOW_TICKS`` naming the ground, then one forged
    bundle of ``gains`` float64 per tick, delivered to the ground ``core``; returns the
    bytes the inbox holds after (``held_bytes``)."""
    row = np.ones((1, gains))
    node = keys.agent_node(0)
    share = InfoShare(src=node, seq=1, t_ns=0, agent=0, sources=(0,), gains=row)
    clock = keys.topic_key(RUN, Topic("mail"))
    for tick in range(1, GROUND_WINDOW_TICKS + 1):
        mail = Mail(src=keys.COMMS, seq=tick, t_ns=0, tick=tick, dst=(keys.GROUND,))
        accept_sample(core, clock, encode(mail), lambda *a: None)
        bundle = RxBundle(
            src=keys.COMMS,
            seq=tick,
            t_ns=0,
            tick=tick,
            dst=keys.GROUND,
            packets=(Packet(src=node, dst=keys.GROUND, payload=share),),
        )
        key = keys.topic_key(RUN, Topic("rx", keys.GROUND))
        accept_sample(core, key, encode(bundle), lambda *a: None)
    held = core._rx._held.values()  # noqa: SLF001 (a bench reads the inbox it floods)
    return sum(held_bytes(m) for m in held)


def main_ground(no_budget: bool) -> None:
    """The ``--ground`` flood: the ground's inbox under forged 15 MB receive bundles."""
    scenario = load_scenario("scenarios/short.toml")
    core = ground_node.build_core(scenario)
    if no_budget:
        core._rx.budgets = {}  # noqa: SLF001 (the old behaviour, one message per slot)
    before = rss_mb()
    held = flood_ground(core)
    budget = core._rx.budgets.get("rx")  # noqa: SLF001
    print(f"bundles delivered       {GROUND_WINDOW_TICKS} (about {GAINS * 8 / 1e6:.0f} MB each)")
    print(f"budget per rx bundle    {budget / 2**20:.1f} MiB" if budget else "budget: none")
    print(f"held by the ground      {held / 2**20:.1f} MiB")
    print(f"refused                 {dict(sorted(core.rejected.items()))}")
    print(f"peak RSS before / after {before:.0f} / {rss_mb():.0f} MiB")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundles", type=int, default=216)
    ap.add_argument("--no-budget", action="store_true", help="lift the budget (old behaviour)")
    ap.add_argument("--ground", action="store_true", help="flood the ground's inbox instead")
    args = ap.parse_args()
    if args.ground:
        main_ground(args.no_budget)
        return
    scenario = load_scenario("scenarios/short.toml")
    core = comms_node.build_core(scenario)
    if args.no_budget:
        core.budget_bytes = 2**62
    before = rss_mb()
    n = flood(core, args.bundles)
    total_budget = core.budget_bytes * (core.n_agents + 1)
    print(f"bundles delivered       {n} (about {GAINS * 8 / 1e6:.0f} MB each)")
    print(f"budget per sender       {core.budget_bytes / 2**20:.0f} MiB")
    print(f"budget total            {total_budget / 2**20:.0f} MiB ({core.n_agents + 1} senders)")
    print(f"held by comms (peak)    {core.peak_held_bytes / 2**20:.1f} MiB")
    print(f"refused                 {dict(sorted(core.rejected.items()))}")
    print(f"peak RSS before / after {before:.0f} / {rss_mb():.0f} MiB")


if __name__ == "__main__":
    main()
