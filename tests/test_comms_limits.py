"""The comms proxy checks information shares against the world's POI count, not ``target.n_pois``.

The POI check (``target.unseeable_pois = "exclude"``) can leave fewer POIs than the scenario asks
for; with ``n_pois`` as the limit the proxy rejected every share as ``wrong_shape``, so no agent
and no ground ever fused one (the ground's shadows were never re-anchored).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm_fdir.comms.node import build_core
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire.schema import InfoShare, payload_problem
from swarm_fdir.wire.worldcache import world_for

ROOT = Path(__file__).resolve().parents[1]


def test_share_of_the_worlds_shape_passes_the_proxy() -> None:
    s = load_scenario(ROOT / "scenarios" / "default.toml", seed=7, overrides={"target.n_pois": 400})
    world = world_for(s)
    assert world.pois.count < s.target.n_pois  # the POI check excluded one (the bug's trigger)
    n = s.agents.count
    share = InfoShare(
        src="agent-0",
        seq=1,
        t_ns=0,
        agent=0,
        sources=tuple(range(n)),
        gains=np.zeros((n, world.pois.count)),
    )
    for core in (build_core(s, world), build_core(s)):
        assert core.limits.n_pois == world.pois.count
        assert payload_problem(share, core.limits) is None
