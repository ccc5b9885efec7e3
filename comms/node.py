"""Shell shared by the non-sim nodes (agents, comms proxy, ground): join, handshake, loop."""

from __future__ import annotations

import sys
from pathlib import Path

from comms import keys
from comms.bus import Bus
from comms.runtime import PartWriter, node_loop

HANDSHAKE_TIMEOUT_S = 120.0


def publish_topics(core) -> list[tuple]:
    """The topics a core publishes on (declared so the handshake can wait for subscribers)."""
    return list(getattr(core, "publishes", lambda: [])())


def run_node(core, node: str, run_id: str, bus: Bus, out_dir: Path, *, viz=None) -> int:
    """Subscribe, wait for subscribers on every published key, declare the token, run the loop."""
    for topic in core.subscriptions():
        bus.subscribe(keys.topic_key(run_id, topic))
    bus.watch_liveliness(keys.alive(run_id, keys.SIM))  # the sim gone: stop (see node_loop)
    for topic in publish_topics(core):
        if not bus.wait_for_subscribers(keys.topic_key(run_id, topic), HANDSHAKE_TIMEOUT_S):
            print(
                f"[{node}] nobody subscribes to {topic} after {HANDSHAKE_TIMEOUT_S:.0f} s",
                file=sys.stderr,
            )
            return 2
    bus.declare_token(keys.alive(run_id, node))
    return node_loop(core, bus, run_id, PartWriter(out_dir, node), viz)
