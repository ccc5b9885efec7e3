"""An agent's recording: its contribution ``H_i`` and what it reports.

``H_i`` is the agent's cumulative first-order decrease of the cost since the start (paper eq.
"decomposed_cost": ``sum_s phi psi dI`` with ``psi = V^2`` frozen at each consensus epoch), in the
cost's units; it is a progress score, not a share of ``H`` (1e5 at the end of a default run while
``H`` is about 0.04).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from swarm_fdir.inspection.orbits import Pro
from swarm_fdir.wire.telemetry import AgentCost, PlannedPro, Telemetry
from swarm_fdir.wire.viz import (
    DECISIONS,
    Recorder,
    agent_color,
    h_i_entity,
    h_i_reported_entity,
    pro_points,
)

ESCAPE_LINES = {
    "escape_burn": lambda e: (
        f"agent-{e['agent']} ESCAPE BURN (on board, passivated): coast {e['approach_m']:.1f} m "
        f"from the target at {e['t_approach_s']:.0f} s (bound {e['trigger_m']:.1f} m) -> "
        f"{e['after_m']:.1f} m, {1000 * e['delta_v_mps']:.1f} mm/s at tick {e['fire_tick']}"
        + ("" if e["separation_kept"] else " | keep-out only")
    ),
    "escape_declined": lambda e: (
        f"agent-{e['agent']} ESCAPE NOT POSSIBLE: coast {e['approach_m']:.1f} m from the "
        f"target at {e['t_approach_s']:.0f} s (bound {e['trigger_m']:.1f} m): {e['why']}"
    ),
}
"""The decisions-log line of each keep-out guard event (``agents.recovery``)."""


class AgentRecorder(Recorder):
    """Series ``metrics/H_i/<node>`` (onboard, every tick) and ``metrics/H_i_reported/<node>``.

    The reported value is a step (it changes at report ticks): logged when it changes, drawn with
    step interpolation.
    """

    def __init__(
        self, path: Path, recording_id: str, node: str, live_url: str | None = None
    ) -> None:
        super().__init__(path, recording_id, node, live_url)
        colour = agent_color(int(node.split("-", 1)[1]))
        self.log(
            h_i_entity(node),
            rr.SeriesLines(colors=[colour], names=[f"H_i {node}"]),
            static=True,
        )
        self.log(
            h_i_reported_entity(node),
            rr.SeriesLines(colors=[colour], names=["reported"], interpolation_mode="StepAfter"),
            static=True,
        )
        self._reported: float | None = None

    def events(self, events: list[dict]) -> None:
        """Every event as a text line, and the keep-out guard's decisions in the FDIR
        decisions log (``events/decisions``, beside the ground's recovery actions)."""
        super().events(events)
        for ev in events:
            if ev["kind"] in ESCAPE_LINES:
                self.at(ev["t_ns"])
                self.log(DECISIONS, rr.TextLog(ESCAPE_LINES[ev["kind"]](ev), level="WARN"))

    def consume(self, telemetry: Sequence[Telemetry]) -> None:
        """:class:`AgentCost` records: ``H_i`` every tick, the reported value when it changes."""
        for rec in telemetry:
            if isinstance(rec, PlannedPro):  # the PRO its plan assigns it, from then on
                pro = Pro(
                    rho_x_m=rec.pro[0],
                    rho_y_m=rec.pro[1],
                    rho_z_m=rec.pro[2],
                    alpha_rad=rec.pro[3],
                    beta_rad=rec.pro[4],
                )
                pts = pro_points([pro])[1:]
                self.at(rec.t_ns)
                self.log(
                    f"world/planned/{self.node}",
                    rr.LineStrips3D(
                        [np.vstack([pts, pts[:1]])], colors=[agent_color(rec.agent)], radii=0.2
                    ),
                )
            if isinstance(rec, AgentCost):
                self.scalar(h_i_entity(self.node), rec.t_ns, rec.h_i)
                if rec.h_i_reported != self._reported:
                    self.scalar(h_i_reported_entity(self.node), rec.t_ns, rec.h_i_reported)
                    self._reported = rec.h_i_reported
