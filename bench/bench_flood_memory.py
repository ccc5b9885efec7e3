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

    .venv/bin/python bench/bench_flood_memory.py [--bundles 216] [--no-budget]
"""

from __future__ import annotations

import argparse
import resource

import numpy as np

from swarm_fdir.comms import node as comms_node
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.lockstep import COMMS_WINDOW_TICKS
from swarm_fdir.wire.runtime import accept_sample
from swarm_fdir.wire.schema import InfoShare, Packet, TxBundle, encode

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bundles", type=int, default=216)
    ap.add_argument("--no-budget", action="store_true", help="lift the budget (old behaviour)")
    args = ap.parse_args()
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
