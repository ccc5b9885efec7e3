"""An agent's recording: its contribution ``H_i`` and what it reports."""

from __future__ import annotations

from pathlib import Path

import rerun as rr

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

    def consume(self, telemetry: list[tuple]) -> None:
        """``("h_i", t_ns, h_i, reported_h_i)``."""
        for kind, t_ns, h_i, reported in telemetry:
            if kind == "h_i":
                self.scalar(f"metrics/H_i/{self.node}", t_ns, h_i)
                if reported != self._reported:
                    self.scalar(f"metrics/H_i_reported/{self.node}", t_ns, reported)
                    self._reported = reported
