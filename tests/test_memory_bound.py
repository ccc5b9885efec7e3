"""Issue 35 #3: what the comms proxy holds ahead of its tick is bounded in megabytes per sender
(``comms.core.sender_budget_bytes``) and in total (that times the senders), under the flood of
the issue: 216 forged 15 MB bundles inside the look-ahead window (before: 18 ticks x 4 copies x
16 MiB per sender, 136 MB -> 3.3 GB and an abort)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from swarm_fdir.comms import node as comms_node
from swarm_fdir.comms.core import SENDER_BUDGET_MIN_BYTES, sender_budget_bytes
from swarm_fdir.scenario import load_scenario
from tests.e2e_util import SHORT

_BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_flood_memory.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_flood_memory", _BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_flood_is_held_within_the_budget() -> None:
    core = comms_node.build_core(load_scenario(SHORT))
    assert core.budget_bytes == SENDER_BUDGET_MIN_BYTES == 16 * 2**20
    n = _bench().flood(core, 216, gains=400_000)  # 3.2 MB each (the bench: 15 MB), faster
    assert n == 216
    assert 0 < core.peak_held_bytes <= core.budget_bytes * (core.n_agents + 1)
    assert all(b <= core.budget_bytes for b in core._held_bytes.values())
    assert core.rejected["over_budget"] > 100  # counted, never held


def test_the_budget_grows_with_the_largest_honest_share() -> None:
    assert sender_budget_bytes(5, 200) == SENDER_BUDGET_MIN_BYTES
    big = sender_budget_bytes(100, 100_000)  # a share row per agent and POI: 80 MB
    assert big == 4 * (8 * 100 * 100_000 + 4096)


def test_the_grounds_inbox_is_bounded_in_bytes_not_one_message_per_slot() -> None:
    """Forged mails and 3.2 MB receive bundles for every tick of the ground's window (plain
    mode): before the slot's byte budget the ground held one per tick; now each is refused
    ``over_budget`` and counted, and no bundle is held."""
    from swarm_fdir.ground import node as ground_node
    from swarm_fdir.wire.lockstep import GROUND_WINDOW_TICKS, rx_budget_bytes

    scenario = load_scenario(SHORT)
    core = ground_node.build_core(scenario)
    budget = rx_budget_bytes(scenario.agents.count, core.world.pois.count)
    assert core._rx.budgets == {"rx": budget}
    assert budget < 3.2e6
    assert _bench().flood_ground(core, gains=400_000) < budget  # the mails' overheads only
    assert core.rejected["over_budget"] == GROUND_WINDOW_TICKS - 1
    lifted = ground_node.build_core(scenario)
    lifted._rx.budgets = {}
    assert _bench().flood_ground(lifted, gains=400_000) > 10 * budget  # what it held before


def test_the_inbox_budgets_cover_every_honest_message() -> None:
    """The budgets rest on what an honest sender can put in one bundle: a full outbox of
    reports (the agents' own constant) and shares of one row per agent and POI."""
    from swarm_fdir.agents.core import MAX_OUTBOX
    from swarm_fdir.wire.lockstep import (
        INBOX_BUDGET_MIN_BYTES,
        REPORTS_PER_SENDER,
        TickInbox,
        rx_budget_bytes,
        sensor_budget_bytes,
    )
    from swarm_fdir.wire.schema import Stop

    assert REPORTS_PER_SENDER == MAX_OUTBOX
    assert rx_budget_bytes(1, 1) == sensor_budget_bytes(1) == INBOX_BUDGET_MIN_BYTES
    assert rx_budget_bytes(20, 100_000) > 2 * 20 * 2 * 8 * 20 * 100_000
    assert sensor_budget_bytes(1_000_000) > 3 * 8 * 1_000_000
    inbox = TickInbox(budgets={"a": 100})
    stop = Stop(src="sim", seq=0, t_ns=0, tick=0, reason="complete")
    assert inbox.offer(stop, 0, "b", 0) is None  # no budget named: held
    assert inbox.offer(stop, 0, "a", 0) == "over_budget"  # 512 bytes of overhead > 100
