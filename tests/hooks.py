"""Test hooks: things a run can be made to do that no scenario key offers (issue 34).

:func:`forced_false_alarm` makes the ground's detector raise an alarm on a healthy agent and
clear it later -- the cost of a false alarm with recovery on (docs/fdir.md, "Recovery"). Used
by ``tests/test_recovery.py`` and ``bench/bench_replan.py --false-alarm``.
"""

from __future__ import annotations

from collections.abc import Callable

from swarm_fdir.ground.alarms import event as alarm_event
from swarm_fdir.ground.view import Detected
from swarm_fdir.wire import keys


def forced_false_alarm(
    agent: int, raise_s: float, clear_s: float, fault_type: str = "orbit_actuator"
) -> Callable[[dict], None]:
    """A harness ``prepare`` hook: the ground's detector raises a ``fault_type`` alarm on
    ``agent`` at its first report at or after ``raise_s`` (evidence: that report) and clears
    it at its first report at or after ``clear_s`` (``math.inf``: never); everything else the
    detector says is kept."""

    def prepare(cores: dict) -> None:
        det = cores[keys.GROUND].detector
        real = det.on_report
        phase = {"raised": False, "cleared": False}

        def on_report(a, report, view):  # type: ignore[no-untyped-def]
            out = real(a, report, view)
            t_s = report.t_ns / 1e9
            if a != agent or t_s < raise_s or phase["cleared"]:
                return out
            if not phase["raised"]:
                kind = "alarm_raised"
            elif t_s >= clear_s:
                kind = "alarm_cleared"
            else:
                return out
            phase["raised" if kind == "alarm_raised" else "cleared"] = True
            ev = alarm_event(kind, report.t_ns, agent, fault_type, evidence_t_s=t_s)
            return Detected(events=(*out.events, ev), telemetry=out.telemetry)

        det.on_report = on_report

    return prepare


def kick_before_passivation(agent: int, after_s: float, aim_s: float) -> Callable[[dict], None]:
    """A harness ``prepare`` hook: at the first tick after ``after_s`` at which the sim has not
    yet switched ``agent``'s thrusters off, its true velocity is set to head straight for the
    target (reached in about ``aim_s`` seconds) -- the faulty thrusters' last kick between a
    passivation's check and its execution (suite case 21139). ``hook.kicked`` holds the time."""
    state: dict = {"kicked": None}

    def prepare(cores: dict) -> None:
        sim = cores[keys.SIM]
        real = sim._inject

        def inject(t_s: float, t_ns: int) -> None:
            real(t_s, t_ns)
            if state["kicked"] is None and t_s > after_s and agent not in sim.passivated:
                rel = sim.truth.rel_states_lvlh()[agent]
                sim.truth.apply_delta_v_lvlh(agent, -rel[:3] / aim_s - rel[3:])
                state["kicked"] = t_s

        sim._inject = inject

    prepare.state = state  # type: ignore[attr-defined]
    return prepare
