"""The ground's recording: what FDIR knows (reports, predictions, metric, threshold, alarms).

Series (sim time = the report's time, except alarm markers at the ground's decision time):

* ``fdir/reports/agent-<i>``: ``H_i`` in each report received;
* ``fdir/predicted/agent-<i>``: the ground's prediction of that ``H_i`` (previous report + the
  shadow's predicted increment over the window: the quantity the metric compares against);
* ``fdir/predicted/agent-<i>/lo`` and ``.../hi``: the visibility band's edges around that
  prediction (only in windows with a band: a POI at the edge of visibility);
* ``fdir/nav_estimate/agent-<i>/norm`` and ``.../sigma``: the ground's estimate of the agent's
  time-correlated navigation error (``ground.nav_error``: where its shadow aims from) and its
  1-sigma per axis, after each report; only in runs that model that error, "full" evidence;
* ``fdir/metric/agent-<i>/H_m`` and ``.../tau``: the fault metric (paper eq. 12) and the adaptive
  threshold; ``.../H_m_band``: the metric from the band's nearest prediction (and, with task
  evidence, the ensemble members'), the one a window's exceedance is decided on -- ``H_m`` above
  ``tau`` with this below it is an explained window; ``.../alarm``: big markers at alarms
  raised, identified or revised (value = metric);
* ``metrics/H_ground``, ``metrics/H_nom`` and their ``log10`` (``metrics/log10_H/...``);
* ``fdir/fired/agent-<i>/<test>/statistic`` and ``.../threshold``: the test an alarm's type rests
  on (``wire.telemetry.SIGNATURE_TESTS``: the pointing error for a pointing alarm, the velocity
  and position residuals for an orbit one, ...) against its own threshold in its own units, from
  the first window of the run: logged back to 0 s when an alarm first names it, then every
  window (no threshold sample while it is not armed); empty until an alarm names a test, and for
  types with no window statistic (``transmitter_loss``, ``unknown``: the metric panel is theirs);
* ``events/decisions``: FDIR decisions only (raised, identified, revised, cleared) with the
  evidence time, the decision time and the delay between them; ``fdir/status``: a large-type
  summary of who is flagged at the time cursor; ``world/agents/agent-<i>/flag``: a red shell and
  label around a flagged agent from the alarm until it is cleared.

Entity paths come from ``wire.viz`` (the one definition).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import rerun as rr

from swarm_fdir.scenario.faults import FAULT_BY_NAME
from swarm_fdir.wire.telemetry import (
    SIGNATURE_TESTS,
    FdirWindow,
    GroundCost,
    NominalCost,
    ReportPoint,
    Telemetry,
    WindowTest,
)
from swarm_fdir.wire.viz import (
    DECISIONS,
    FDIR_STATUS,
    H_GROUND,
    H_NOM,
    Recorder,
    agent_color,
    fired_entity,
    flag_entity,
    log_h_entity,
    metric_entity,
    nav_estimate_entity,
    predicted_entity,
    report_entity,
)

ALARM_KINDS = ("alarm_raised", "fault_identified", "fault_revised")
DECISION_KINDS = (*ALARM_KINDS, "alarm_cleared")
DECISION_COLOUR = {
    "alarm_raised": (235, 40, 40),
    "fault_identified": (255, 140, 0),
    "fault_revised": (255, 140, 0),
    "alarm_cleared": (60, 180, 90),
}
DECISION_LEVEL = {
    "alarm_raised": "ERROR",
    "fault_identified": "WARN",
    "fault_revised": "WARN",
    "alarm_cleared": "INFO",
}
FLAG_RGB = (230, 30, 30)
FLAG_HALF_SIZE_M = 9.0
FLAG_LINE_RADIUS = -2.5  # negative radii are UI points (rr.Radius.ui_points)
ALARM_MARKER_SIZE = 14.0
COST_COLOURS = {"ground": (40, 40, 40), "nom": (150, 150, 150)}
THRESHOLD_RGB = (90, 90, 90)
BAND_RGB = (70, 130, 180)  # the visibility band and the metric measured from it
TEST_LABELS: dict[WindowTest, tuple[str, str]] = {
    WindowTest.POSITION: ("position residual [m]", "its threshold"),
    WindowTest.VELOCITY: ("velocity residual [m/s]", "its threshold"),
    WindowTest.SENSOR: ("|log sensor ratio|", "its threshold"),
    WindowTest.POINTING: ("pointing error [rad]", "its threshold"),
    WindowTest.PSI: ("psi ratio", "its threshold"),
    WindowTest.RANGE: ("claimed image range [m]", "range floor (fires below)"),
    WindowTest.SHARE: ("share check: claim", "its bound"),
}
"""Series names of each test's statistic and threshold in the fired-test panel."""


def fired_tests(fault_type: str) -> tuple[WindowTest, ...]:
    """The window tests an alarm of ``fault_type`` rests on (none for ``unknown`` or a type
    identified without a window statistic)."""
    kind = FAULT_BY_NAME.get(fault_type)
    return () if kind is None else SIGNATURE_TESTS[kind.signature]


def decision_line(ev: dict) -> str:
    """One line per FDIR decision: what, whom, type, evidence and decision times, delay, metric."""
    t_s = ev["t_ns"] * 1e-9
    what = ev["kind"].replace("_", " ").upper()
    line = f"agent-{ev['agent']} {what}: {ev.get('type', '?')}"
    evidence = ev.get("evidence_t_s")
    if evidence is not None:
        line += f" | evidence {evidence:.0f} s, decided {t_s:.0f} s, delay {t_s - evidence:.0f} s"
    else:
        line += f" | decided {t_s:.0f} s"
    metric, threshold = ev.get("metric"), ev.get("threshold")
    if metric is not None and threshold is not None:
        line += f" | H_m {metric:.3g} vs tau {threshold:.3g}"
    return line


RECOVERY_KINDS = (
    "recovery_action",
    "command_queued",
    "command_acked",
    "replan",
    "replan_adopted",
    "replan_failed",
    "replan_declined",
    "passivation_check",
    "station_keeping",
    "station_keeping_adopted",
    "station_keeping_refused",
    "collision_avoidance",
    "collision_avoidance_adopted",
    "collision_avoidance_declined",
)
"""Recovery decisions and their commands' fate, in the decisions log too (``ground.recovery``)."""


def _t(t_s: float) -> str:
    """A forecast completion time (-1: never within the horizon)."""
    return "never" if t_s < 0 else f"{t_s:.0f} s"


_REPLAN_KINDS = {
    "replan": lambda e: (
        f"agent-{e['agent']} REPLAN ({e['reason']}): agents "
        f"{', '.join(str(a) for a in e['agents'])} from tick {e['from_tick']}, "
        f"{e['delta_v_mps']:.3f} m/s planned"
    ),
    "replan_adopted": lambda e: (
        f"agent-{e['agent']} REPLAN ADOPTED: plan {e['version']}, {e['delta_v_mps']:.3f} m/s"
    ),
    "replan_failed": lambda e: (
        f"agent-{e['agent']} REPLAN {e['reason'].upper()}: command {e['command_id']}"
        + (" | re-timed" if e["retimed"] else " | given up")
    ),
    "replan_declined": lambda e: (
        f"agent-{e['agent']} REPLAN ({e['reason']}) NOT SENT: {e['why']}"
        + (
            f" | predicted T {_t(e['new_time_to_complete_s'])} vs "
            f"{_t(e['keep_time_to_complete_s'])} kept, H {e['new_h_final']:.3g} vs "
            f"{e['keep_h_final']:.3g} kept"
            if isinstance(e.get("new_h_final"), float | int)
            and isinstance(e.get("keep_h_final"), float | int)
            and math.isfinite(e["new_h_final"])
            else ""  # declined before any forecast (unsafe): the events file has null there
        )
    ),
    "station_keeping": lambda e: (
        f"agent-{e['agent']} STATION KEEPING: predicted {e['deviation_m']:.2f} m off its PRO "
        f"(tolerance {e['tolerance_m']:.2f} m), {1000 * e['delta_v_mps']:.2f} mm/s "
        f"from tick {e['from_tick']}"
    ),
    "station_keeping_adopted": lambda e: (
        f"agent-{e['agent']} STATION KEEPING ADOPTED: plan {e['version']}"
    ),
    "station_keeping_refused": lambda e: (
        f"agent-{e['agent']} STATION KEEPING REFUSED: command {e['command_id']}"
    ),
    "collision_avoidance": lambda e: (
        f"agent-{e['agent']} DETOUR around agent-{e['threat']}: closest "
        f"{e['miss_before_m']:.1f} m -> {e['miss_after_m']:.1f} m (bound {e['trigger_m']:.1f} m) "
        f"at {e['t_closest_s']:.0f} s, {1000 * e['delta_v_mps']:.1f} mm/s from tick "
        f"{e['from_tick']}"
    ),
    "collision_avoidance_adopted": lambda e: (
        f"agent-{e['agent']} DETOUR ADOPTED: plan {e['version']}"
    ),
    "collision_avoidance_declined": lambda e: (
        f"agent-{e['agent']} DETOUR around agent-{e['threat']} NOT FLOWN: closest "
        f"{e['miss_before_m']:.1f} m (bound {e['trigger_m']:.1f} m) at {e['t_closest_s']:.0f} s; "
        f"{1000 * e['delta_v_mps']:.1f} mm/s would buy {e['gain_m']:.1f} m for a "
        f"{e['drift_m']:.1f} m drift of its own execution error"
    ),
    "passivation_check": lambda e: (
        f"agent-{e['agent']} PASSIVATION "
        + (
            (
                "SAFE"
                if e["worst_m"] >= e["limit_m"]
                else f"SENT: its coast comes {e['worst_m']:.1f} m from the target (keep-out "
                f"{e['limit_m']:.1f} m): left to its on-board escape burn"
            )
            if e["action"] == "passivate"
            else f"DEFERRED: {e['violation']} {e['worst_m']:.1f} m < {e['limit_m']:.1f} m "
            f"at {e['t_worst_s']:.0f} s"
        )
    ),
}
"""The decisions-log line of each re-plan event (``ground.replan``, ``ground.recovery``)."""


def recovery_line(ev: dict) -> str:
    """One line per recovery action or recovery command: what, whom, when, how it went."""
    t_s = ev["t_ns"] * 1e-9
    if ev["kind"] == "recovery_action":
        line = (
            f"agent-{ev['agent']} RECOVERY {ev['action'].upper()}: {ev['policy']} "
            f"({ev['type']}) | decided {t_s:.0f} s"
        )
        if ev["policy"] == "quarantine" and ev["action"] != "undo" and "weight" in ev:
            line += f" | later information x{ev['weight']:.2f}"  # its worth (1 / ratio)
            since, evidence = ev.get("since_t_s"), ev.get("evidence_t_s")
            if (  # a liar found late: retracted from the evidence's onset
                isinstance(since, float | int)
                and isinstance(evidence, float | int)
                and since < evidence
            ):
                line += f" | retracted from {since:.0f} s"
        if ev.get("command_ids"):
            line += f" | commands {', '.join(str(c) for c in ev['command_ids'])}"
        if not ev.get("executed", True):
            line += " | not executed (needs a re-plan)"
        return line
    if ev["kind"] in _REPLAN_KINDS:
        return _REPLAN_KINDS[ev["kind"]](ev) + f" | {t_s:.0f} s"
    what = "QUEUED" if ev["kind"] == "command_queued" else "ACKED"
    line = f"agent-{ev['agent']} COMMAND {ev['command_id']} {what}: {ev['command']} | {t_s:.0f} s"
    if ev["kind"] == "command_acked":
        line += f" | after {ev['attempts']} cop{'y' if ev['attempts'] == 1 else 'ies'}"
        line += " | REFUSED" if ev.get("refused") else ""
    return line


def status_markdown(flagged: dict[int, str], t_s: float) -> str:
    """Large-type markdown of who is flagged (shown at the time cursor)."""
    if not flagged:
        return f"# FDIR: no alarm\n\nat {t_s:.0f} s"
    lines = [f"# ALARM: agent-{a} ({kind})" for a, kind in sorted(flagged.items())]
    return (
        "\n\n".join(lines) + f"\n\nsince the decision at {t_s:.0f} s (see the FDIR decisions log)"
    )


class GroundRecorder(Recorder):
    """The ground's side of the recording."""

    def __init__(
        self, path: Path, recording_id: str, node: str, n_agents: int, live_url: str | None = None
    ) -> None:
        super().__init__(path, recording_id, node, live_url)
        for entity, which, name in ((H_GROUND, "ground", "H_ground"), (H_NOM, "nom", "H_nom")):
            colour = COST_COLOURS[which]
            self.log(entity, rr.SeriesLines(colors=[colour], names=[name]), static=True)
            self.log(
                log_h_entity(which),
                rr.SeriesLines(colors=[colour], names=[f"log10 {name}"], widths=[1.5]),
                static=True,
            )
        for i in range(n_agents):
            base = metric_entity(i)
            agent_rgb = agent_color(i)
            self.log(f"{base}/H_m", rr.SeriesLines(colors=[agent_rgb], names=["H_m"]), static=True)
            self.log(
                f"{base}/H_m_band",
                rr.SeriesLines(
                    colors=[BAND_RGB], names=["H_m from the band (decides)"], widths=[1.0]
                ),
                static=True,
            )
            self.log(
                f"{base}/tau", rr.SeriesLines(colors=[(90, 90, 90)], names=["tau"]), static=True
            )
            self.log(
                f"{base}/alarm",
                rr.SeriesPoints(
                    colors=[FLAG_RGB],
                    markers=["diamond"],
                    marker_sizes=[ALARM_MARKER_SIZE],
                    names=["ALARM"],
                ),
                static=True,
            )
            self.log(
                report_entity(i),
                rr.SeriesPoints(colors=[agent_rgb], markers=["circle"], names=["reported H_i"]),
                static=True,
            )
            self.log(
                predicted_entity(i),
                rr.SeriesPoints(
                    colors=[(90, 90, 90)], markers=["diamond"], names=["predicted H_i"]
                ),
                static=True,
            )
            nav = nav_estimate_entity(i)
            self.log(
                f"{nav}/norm",
                rr.SeriesLines(colors=[agent_rgb], names=["|estimate| [m]"]),
                static=True,
            )
            self.log(
                f"{nav}/sigma",
                rr.SeriesLines(colors=[THRESHOLD_RGB], names=["1-sigma per axis [m]"]),
                static=True,
            )
            for edge in ("lo", "hi"):
                self.log(
                    f"{predicted_entity(i)}/{edge}",
                    rr.SeriesPoints(
                        colors=[BAND_RGB],
                        markers=["down" if edge == "lo" else "up"],
                        marker_sizes=[2.0],
                        names=[f"band {edge}"],
                    ),
                    static=True,
                )
        self.at(0)
        self.log(FDIR_STATUS, rr.TextDocument(status_markdown({}, 0.0), media_type="text/markdown"))
        self._flagged: dict[int, str] = {}
        # per agent, every window's (t_ns, statistic, threshold) of each test, and the tests an
        # alarm has named (drawn in the agent's fired-test panel from then on)
        self._history: dict[tuple[int, WindowTest], list[tuple[int, float, float]]] = defaultdict(
            list
        )
        self._fired: set[tuple[int, WindowTest]] = set()

    def consume(self, telemetry: Sequence[Telemetry]) -> None:
        """Reports received, ``H_ground`` and ``H_nom`` (also as log10), each evaluated FDIR window."""
        for rec in telemetry:
            if isinstance(rec, ReportPoint):
                self.scalar(report_entity(rec.agent), rec.t_ns, rec.h_i)
            elif isinstance(rec, GroundCost):
                self.scalar(H_GROUND, rec.t_ns, rec.h_ground)
                if rec.h_ground > 0:
                    self.scalar(log_h_entity("ground"), rec.t_ns, math.log10(rec.h_ground))
            elif isinstance(rec, NominalCost):
                self.scalar(H_NOM, rec.t_ns, rec.h_nom)
                if rec.h_nom > 0:
                    self.scalar(log_h_entity("nom"), rec.t_ns, math.log10(rec.h_nom))
            elif isinstance(rec, FdirWindow):
                self.scalar(f"{metric_entity(rec.agent)}/H_m", rec.t_ns, rec.metric)
                self.scalar(f"{metric_entity(rec.agent)}/H_m_band", rec.t_ns, rec.band_metric)
                self.scalar(predicted_entity(rec.agent), rec.t_ns, rec.h_i_predicted)
                if rec.nav_error_sigma_m > 0.0:  # the ground estimates a Gauss-Markov error
                    nav = nav_estimate_entity(rec.agent)
                    self.scalar(f"{nav}/norm", rec.t_ns, rec.nav_error_est_m)
                    self.scalar(f"{nav}/sigma", rec.t_ns, rec.nav_error_sigma_m)
                if rec.h_i_predicted_lo != rec.h_i_predicted_hi:  # only where there is a band
                    self.scalar(f"{predicted_entity(rec.agent)}/lo", rec.t_ns, rec.h_i_predicted_lo)
                    self.scalar(f"{predicted_entity(rec.agent)}/hi", rec.t_ns, rec.h_i_predicted_hi)
                if rec.threshold_used > 0:  # 0 stands for an infinite tau: the metric test is
                    # not armed yet, and a line at 0 read as "metric above its threshold"
                    self.scalar(f"{metric_entity(rec.agent)}/tau", rec.t_ns, rec.threshold_used)
                for stat in rec.tests:
                    key = (rec.agent, stat.test)
                    self._history[key].append((rec.t_ns, stat.statistic, stat.threshold))
                    if key in self._fired:
                        self._log_test(
                            rec.agent, stat.test, rec.t_ns, stat.statistic, stat.threshold
                        )

    def _show_fired(self, agent: int, fault_type: str) -> None:
        """Draw the tests an alarm of ``fault_type`` rests on in the agent's fired-test panel:
        their series' styles, then every window so far (later windows follow as they come)."""
        for test in fired_tests(fault_type):
            key = (agent, test)
            if key in self._fired:
                continue
            self._fired.add(key)
            base = f"{fired_entity(agent)}/{test.value}"
            stat_name, thr_name = TEST_LABELS[test]
            self.log(
                f"{base}/statistic",
                rr.SeriesLines(colors=[agent_color(agent)], names=[stat_name], widths=[2.0]),
                static=True,
            )
            self.log(
                f"{base}/threshold",
                rr.SeriesLines(
                    colors=[THRESHOLD_RGB], names=[thr_name], interpolation_mode="StepBefore"
                ),
                static=True,
            )
            for t_ns, value, threshold in self._history[key]:
                self._log_test(agent, test, t_ns, value, threshold)

    def _log_test(
        self, agent: int, test: WindowTest, t_ns: int, value: float, threshold: float
    ) -> None:
        """One window of a fired test: its statistic, and its threshold where it is armed."""
        base = f"{fired_entity(agent)}/{test.value}"
        self.scalar(f"{base}/statistic", t_ns, value)
        if math.isfinite(threshold):
            self.scalar(f"{base}/threshold", t_ns, threshold)

    def events(self, events: list[dict]) -> None:
        """Text log, the decisions log, alarm markers, the status and the 3D flag."""
        super().events(events)
        for ev in events:
            if "agent" in ev and ev["kind"] in RECOVERY_KINDS:
                self.at(ev["t_ns"])
                self.log(DECISIONS, rr.TextLog(recovery_line(ev), level="INFO"))
                continue
            if "agent" not in ev or ev["kind"] not in DECISION_KINDS:
                continue
            agent = ev["agent"]
            self.at(ev["t_ns"])
            self.log(
                DECISIONS,
                rr.TextLog(
                    decision_line(ev),
                    level=DECISION_LEVEL[ev["kind"]],
                    color=DECISION_COLOUR[ev["kind"]],
                ),
            )
            if ev["kind"] in ALARM_KINDS:
                metric = ev.get("metric")
                value = metric if metric is not None else ev.get("threshold") or 0.0
                self.scalar(f"{metric_entity(agent)}/alarm", ev["t_ns"], value)
                self._flagged[agent] = str(ev.get("type", "unknown"))
                self._flag(agent, self._flagged[agent])
                self._show_fired(agent, self._flagged[agent])
            else:
                self._flagged.pop(agent, None)
                self.log(flag_entity(agent), rr.Clear(recursive=False))
            self.log(
                FDIR_STATUS,
                rr.TextDocument(
                    status_markdown(self._flagged, ev["t_ns"] * 1e-9), media_type="text/markdown"
                ),
            )

    def _flag(self, agent: int, kind: str) -> None:
        self.log(
            flag_entity(agent),
            rr.Ellipsoids3D(
                half_sizes=[[FLAG_HALF_SIZE_M] * 3],
                colors=[FLAG_RGB],
                line_radii=[FLAG_LINE_RADIUS],
                # a see-through shell around the marker and its label (a plain "wireframe" is
                # not a FillMode name: Rerun warned on every alarm and drew a solid blob)
                fill_mode=rr.components.FillMode.MajorWireframe,
                labels=[f"FLAGGED agent-{agent}: {kind}"],
                show_labels=True,
            ),
        )
