"""An agent's recording: its contribution ``H_i`` and what it reports."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import rerun as rr

from swarm_fdir.comms.telemetry import AgentCost, Telemetry
from swarm_fdir.comms.viz import Recorder, agent_color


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
            f"metrics/H_i/{node}",
            rr.SeriesLines(colors=[colour], names=[f"H_i {node}"]),
            static=True,
        )
        self.log(
            f"metrics/H_i_reported/{node}",
            rr.SeriesLines(colors=[colour], names=["reported"], interpolation_mode="StepAfter"),
            static=True,
        )
        self._reported: float | None = None

    def consume(self, telemetry: Sequence[Telemetry]) -> None:
        """:class:`AgentCost` records: ``H_i`` every tick, the reported value when it changes."""
        for rec in telemetry:
            if isinstance(rec, AgentCost):
                self.scalar(f"metrics/H_i/{self.node}", rec.t_ns, rec.h_i)
                if rec.h_i_reported != self._reported:
                    self.scalar(f"metrics/H_i_reported/{self.node}", rec.t_ns, rec.h_i_reported)
                    self._reported = rec.h_i_reported
