"""One definition per idea (issue 32): the shared bases and views serve every user the same way.

Fast, no run: the run-event base, the command events, the stop handling, the core outputs, the
radio payload base, the step model, the fault labels, the failure exit and the sim's ``ready``.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

import pytest

from swarm_fdir.agents.commands import CommandDelivered, CommandRefused
from swarm_fdir.comms.core import CommsCore, LinkUp
from swarm_fdir.ground.alarms import FdirEvent
from swarm_fdir.ground.commands import CommandSent
from swarm_fdir.ground.core import GroundCore, ReportLate, ReportReceived
from swarm_fdir.ground.globalcheck import GLOBAL_ALARM, GlobalCheck
from swarm_fdir.scenario import load_scenario
from swarm_fdir.scenario.faults import FAULTS, NAV_SENSOR, label_of
from swarm_fdir.scenario.views import step_model
from swarm_fdir.sim.core import SimCore
from swarm_fdir.sim.faults import ActiveFault, FaultPlan
from swarm_fdir.sim.node import build_core as build_sim
from swarm_fdir.wire import keys
from swarm_fdir.wire.events import CommandEvent, RunEvent
from swarm_fdir.wire.exitcodes import ExitCode
from swarm_fdir.wire.lockstep import accept_stop
from swarm_fdir.wire.ports import CoreOutputs
from swarm_fdir.wire.schema import PAYLOAD_KINDS, AgentStep, RadioPayload, Stop
from swarm_fdir.wire.shell import BadInput, failure_exit

ROOT = Path(__file__).resolve().parents[1]


def test_an_event_names_its_kind_in_the_class_line_and_stays_a_frozen_keyword_record() -> None:
    assert (LinkUp.KIND, ReportReceived.KIND, ReportLate.KIND) == (
        "link_up",
        "report_received",
        "report_late",
    )
    late = ReportLate(t_ns=5, agent=1, seq=2, h_i=0.5, report_t_ns=3)
    assert list(late.as_dict().items()) == [
        ("t_ns", 5),
        ("kind", "report_late"),
        ("agent", 1),
        ("seq", 2),
        ("h_i", 0.5),
        ("report_t_ns", 3),
    ]
    with pytest.raises(dataclasses.FrozenInstanceError):
        late.agent = 2  # type: ignore[misc]
    with pytest.raises(TypeError):
        ReportReceived(5, 1, 2, 0.5, 3)  # type: ignore[misc]  # keyword-only
    assert FdirEvent.KIND == "" and issubclass(FdirEvent, RunEvent)


def test_the_command_events_write_their_shared_fields_first() -> None:
    sent = CommandSent(t_ns=1, agent=2, command_id=3, command="ping", attempt=1)
    assert list(sent.as_dict()) == ["t_ns", "kind", "agent", "command_id", "command", "attempt"]
    refused = CommandRefused(t_ns=1, agent=2, command_id=3, command="x", reason="unknown_kind")
    assert list(refused.as_dict())[-1] == "reason"
    for cls in (CommandSent, CommandRefused, CommandDelivered):
        assert issubclass(cls, CommandEvent)


class _Core(CoreOutputs):
    def __init__(self, tick: int, n_ticks: int) -> None:
        super().__init__()
        self.tick, self.n_ticks, self.stopped = tick, n_ticks, False


def test_one_stop_rule_for_every_core() -> None:
    core = _Core(tick=5, n_ticks=10)
    accept_stop(core, Stop(src=keys.SIM, tick=20, reason="complete"))
    assert not core.stopped and core.rejected == {"bad_stop": 1}
    accept_stop(core, Stop(src=keys.SIM, tick=7, reason="abort"))  # one beyond the window
    assert not core.stopped and core.rejected == {"bad_stop": 2}
    accept_stop(core, Stop(src=keys.SIM, tick=7, reason="abort"), behind=1)  # the ground's lag
    assert core.stopped and core.rejected == {"bad_stop": 2}
    for cls in (SimCore, CommsCore, GroundCore):
        assert issubclass(cls, CoreOutputs) and "reject" not in vars(cls)


def test_every_radio_payload_names_its_agent_in_the_shared_base() -> None:
    for cls in PAYLOAD_KINDS:
        assert issubclass(cls, RadioPayload)
        assert [f.name for f in dataclasses.fields(cls)][:4] == ["src", "seq", "t_ns", "agent"]
    assert typing.get_type_hints(GlobalCheck.step)["return"] == FdirEvent | None
    assert GLOBAL_ALARM == "global_alarm"


def test_the_step_model_reads_the_scenario_once_for_its_users() -> None:
    s = load_scenario(ROOT / "scenarios" / "short.toml")
    m = step_model(s)
    assert m.dt_s == s.time.dt_s and m.n_agents == s.agents.count
    assert m.report_every == round(s.fdir.report_interval_s / s.time.dt_s) > 0
    assert m.max_slew_rad == s.sensor.slew_rate_rad_s * s.time.dt_s
    assert (m.variance_coeff, m.radius_m) == (s.sensor.variance_coeff, s.comms.radius_m)


def test_the_sims_active_fault_is_the_scenarios_fault_spec() -> None:
    import numpy as np

    s = load_scenario(ROOT / "scenarios" / "demo_fault.toml")
    assert s.faults
    plan = FaultPlan(s.faults, np.random.SeedSequence(1), s.time.dt_s)
    assert [dataclasses.asdict(f) for f in plan.faults] == [dataclasses.asdict(f) for f in s.faults]
    for active, spec in zip(plan.faults, s.faults, strict=True):
        assert isinstance(active, ActiveFault) and active.end_s == spec.start_s + spec.duration_s


def test_each_fault_type_has_a_label_and_an_unknown_type_keeps_its_name() -> None:
    labels = [k.label for k in FAULTS]
    assert all(labels) and len(set(labels)) == len(labels)
    assert all(label != k.name for label, k in zip(labels, FAULTS, strict=True))
    assert label_of(NAV_SENSOR.name) == "navigation bias"
    assert label_of("a_type_from_elsewhere") == "a_type_from_elsewhere"


def test_one_failure_exit_for_the_node_processes(capsys: pytest.CaptureFixture[str]) -> None:
    assert failure_exit("agent-1", BadInput("target.n_pois: too many")) == ExitCode.BAD_INPUT
    assert capsys.readouterr().err == "fdir: target.n_pois: too many\n"
    assert failure_exit(keys.SIM, OSError(28, "No space left on device")) == ExitCode.FAILED
    assert (
        capsys.readouterr().err == "fdir: sim: cannot write its outputs: No space left on device\n"
    )


def test_the_sims_ready_is_a_query_and_its_step_closes_the_frame() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "short.toml", overrides={"target.n_pois": 100})
    sim = build_sim(scenario)
    assert sim.ready()
    sim.step()  # tick 0: the sensor frames; the barrier of tick 0 is open
    assert not sim.ready()
    for i in range(scenario.agents.count):
        step = AgentStep(
            src=keys.agent_node(i),
            seq=0,
            tick=0,
            agent=i,
            boresight_cmd_lvlh=(1.0, 0.0, 0.0),
            target_poi=-1,
            sensor_digest=sim._sensor_digests[(0, i)],  # it answers the frame the sim sent
        )
        sim.accept(step)
    before = (sim._closed_tick, len(sim._held_frames), sim._mail_due)
    for _ in range(3):
        assert sim.ready()  # the frame can close: ready, and nothing changed by asking
    assert (sim._closed_tick, len(sim._held_frames), sim._mail_due) == before
    sim.step()
    assert sim._closed_tick == 0


def test_an_event_written_the_older_way_still_works_beside_the_new_ones() -> None:
    """Events of other modules may keep their own decorator and ``KIND`` (merges, plug-ins)."""
    from typing import ClassVar

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class OldStyle(CommandEvent):
        KIND: ClassVar[str] = "old_style"
        attempt: int

    e = OldStyle(t_ns=1, agent=2, command_id=3, command="ping", attempt=4)
    assert list(e.as_dict().items())[:2] == [("t_ns", 1), ("kind", "old_style")]
    assert list(e.as_dict())[-1] == "attempt"
    with pytest.raises(dataclasses.FrozenInstanceError):
        e.attempt = 5  # type: ignore[misc]
