"""A roster that a later frame contradicts is reported (plain mode cannot prevent its use).

The sim sends ``Roster(t)`` only when it drops an agent; its live set only shrinks, so every later
frame lists a subset of the roster's agents. A forged roster dropping a live agent makes the
comms proxy step one tick without that agent's packets; the next frame still lists the agent, and
the proxy reports the roster as a ``message_conflict`` and waits for the agent again.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from swarm_fdir.comms.node import build_core
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire import keys
from swarm_fdir.wire.lockstep import MessageConflict
from swarm_fdir.wire.schema import Frame, Roster, TxBundle, digest

ROOT = Path(__file__).resolve().parents[1]


def _frame(tick: int, ids: tuple[int, ...], dt_ns: int) -> Frame:
    return Frame(
        src=keys.SIM,
        seq=tick,
        t_ns=tick * dt_ns,
        tick=tick,
        agent_ids=ids,
        pos_lvlh_m=np.full((len(ids), 3), 50.0),
        tx_agents=ids,  # every agent transmitted: comms waits for each one's bundle
        tx_digests=tuple(digest(_bundle(i, tick, dt_ns)) for i in ids),
    )


def _bundle(agent: int, tick: int, dt_ns: int) -> TxBundle:
    return TxBundle(src=keys.agent_node(agent), seq=tick, t_ns=tick * dt_ns, tick=tick, packets=())


def _steps(core, tick: int, ids, dt_ns: int) -> None:
    for i in ids:
        core.accept(_bundle(i, tick, dt_ns))
    core.accept(TxBundle(src=keys.GROUND, seq=tick, t_ns=tick * dt_ns, tick=tick, packets=()))


def _core():
    s = load_scenario(ROOT / "scenarios" / "short.toml", overrides={"target.n_pois": 100})
    return build_core(s), s.agents.count, round(s.time.dt_s * 1e9)


def _conflicts(core) -> list[dict]:
    return [e.as_dict() for e in core.events if isinstance(e, MessageConflict)]


def test_a_forged_roster_is_reported_when_the_next_frame_still_lists_the_agent() -> None:
    core, n, dt_ns = _core()
    everyone = tuple(range(n))
    core.accept(_frame(0, everyone, dt_ns))
    core.step()  # tick 0
    _steps(core, 0, everyone[1:], dt_ns)  # agent 0's step of tick 0 is still on its way
    assert not core.ready()
    core.accept(Roster(src=keys.SIM, seq=0, t_ns=0, tick=0, agent_ids=everyone[1:]))  # forged
    assert core.ready()  # the forgery is used: comms no longer waits for agent 0
    core.step()  # tick 1
    assert not _conflicts(core)
    core.accept(_frame(1, everyone, dt_ns))  # the sim never dropped agent 0
    (conflict,) = _conflicts(core)
    assert conflict["message"] == "roster" and conflict["tick"] == 0
    assert core.rejected.get("conflict") == 1
    _steps(core, 1, everyone[1:], dt_ns)
    assert not core.ready()  # agent 0 is waited for again
    _steps(core, 1, everyone[:1], dt_ns)
    assert core.ready()
    core.accept(_frame(1, everyone, dt_ns))  # the same frame again: no second report
    assert len(_conflicts(core)) == 1


def test_a_real_roster_and_the_frames_after_it_raise_nothing() -> None:
    core, n, dt_ns = _core()
    everyone, kept = tuple(range(n)), tuple(range(1, n))
    core.accept(_frame(0, everyone, dt_ns))
    core.step()
    _steps(core, 0, kept, dt_ns)
    core.accept(Roster(src=keys.SIM, seq=0, t_ns=0, tick=0, agent_ids=kept))
    core.step()
    core.accept(_frame(1, kept, dt_ns))  # the sim dropped agent 0: the frame agrees
    _steps(core, 1, kept, dt_ns)
    assert core.ready()
    core.step()
    core.accept(_frame(2, kept, dt_ns))
    assert not _conflicts(core) and "conflict" not in core.rejected
