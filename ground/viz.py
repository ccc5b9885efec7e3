"""The ground's recording: what FDIR knows (reports, predictions, metric, threshold, alarms).

Series (sim time = the report's time, except alarm markers at the ground's decision time):

* ``fdir/reports/agent-<i>``: ``H_i`` in each report received;
* ``fdir/predicted/agent-<i>``: the ground's prediction of that ``H_i`` (previous report + the
  shadow's predicted increment over the window: the quantity the metric compares against);
* ``fdir/metric/agent-<i>/H_m`` and ``.../tau``: the fault metric (paper eq. 12) and the adaptive
  threshold; ``.../alarm``: markers at alarms raised, identified or revised (value = metric);
* ``metrics/H_ground`` and ``metrics/H_nom``; ``world/agents/agent-<i>/flag``: a red shell around
  a flagged agent from the alarm until it is cleared.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import rerun as rr

from swarm_fdir.comms.telemetry import FdirWindow, GroundCost, NominalCost, ReportPoint, Telemetry
from swarm_fdir.comms.viz import Recorder, agent_color

ALARM_KINDS = ("alarm_raised", "fault_identified", "fault_revised")
FLAG_RGB = (230, 30, 30)
FLAG_HALF_SIZE_M = 4.0


class GroundRecorder(Recorder):
    """The ground's side of the recording."""

    def __init__(
        self, path: Path, recording_id: str, node: str, n_agents: int, live_url: str | None = None
    ) -> None:
        super().__init__(path, recording_id, node, live_url)
        for name, colour in (("H_ground", (40, 40, 40)), ("H_nom", (150, 150, 150))):
            self.log(f"metrics/{name}", rr.SeriesLines(colors=[colour], names=[name]), static=True)
        for i in range(n_agents):
            base = f"fdir/metric/agent-{i}"
            agent_rgb = agent_color(i)
            self.log(f"{base}/H_m", rr.SeriesLines(colors=[agent_rgb], names=["H_m"]), static=True)
            self.log(
                f"{base}/tau", rr.SeriesLines(colors=[(90, 90, 90)], names=["tau"]), static=True
            )
            self.log(
                f"{base}/alarm",
                rr.SeriesPoints(
                    colors=[FLAG_RGB], markers=["cross"], marker_sizes=[6.0], names=["alarm"]
                ),
                static=True,
            )
            self.log(
                f"fdir/reports/agent-{i}",
                rr.SeriesPoints(colors=[agent_rgb], markers=["circle"], names=["reported H_i"]),
                static=True,
            )
            self.log(
                f"fdir/predicted/agent-{i}",
                rr.SeriesPoints(
                    colors=[(90, 90, 90)], markers=["diamond"], names=["predicted H_i"]
                ),
                static=True,
            )

    def consume(self, telemetry: Sequence[Telemetry]) -> None:
        """Reports received, ``H_ground``, ``H_nom`` and each evaluated FDIR window."""
        for rec in telemetry:
            if isinstance(rec, ReportPoint):
                self.scalar(f"fdir/reports/agent-{rec.agent}", rec.t_ns, rec.h_i)
            elif isinstance(rec, GroundCost):
                self.scalar("metrics/H_ground", rec.t_ns, rec.h_ground)
            elif isinstance(rec, NominalCost):
                self.scalar("metrics/H_nom", rec.t_ns, rec.h_nom)
            elif isinstance(rec, FdirWindow):
                self.scalar(f"fdir/metric/agent-{rec.agent}/H_m", rec.t_ns, rec.metric)
                self.scalar(f"fdir/predicted/agent-{rec.agent}", rec.t_ns, rec.h_i_predicted)
                self.scalar(f"fdir/metric/agent-{rec.agent}/tau", rec.t_ns, rec.threshold_used)

    def events(self, events: list[dict]) -> None:
        """Text log, plus alarm markers and the 3D flag of a flagged agent."""
        super().events(events)
        for ev in events:
            if "agent" not in ev:
                continue
            agent = ev["agent"]
            if ev["kind"] in ALARM_KINDS:
                metric = ev.get("metric")
                value = metric if metric is not None else ev.get("threshold") or 0.0
                self.scalar(f"fdir/metric/agent-{agent}/alarm", ev["t_ns"], value)
            if ev["kind"] == "alarm_raised":
                self.at(ev["t_ns"])
                self.log(
                    f"world/agents/agent-{agent}/flag",
                    rr.Ellipsoids3D(
                        half_sizes=[[FLAG_HALF_SIZE_M] * 3],
                        colors=[FLAG_RGB],
                        fill_mode="wireframe",  # type: ignore[arg-type]  # accepted case-insensitively
                        labels=[f"FLAGGED {ev.get('type', '')}"],
                    ),
                )
            elif ev["kind"] == "alarm_cleared":
                self.at(ev["t_ns"])
                self.log(f"world/agents/agent-{agent}/flag", rr.Clear(recursive=False))
