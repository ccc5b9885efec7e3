"""An agent's recording: its contribution ``H_i`` and what it reports."""

from __future__ import annotations

from comms.viz import Recorder


class AgentRecorder(Recorder):
    """Series ``metrics/H_i/<node>`` (onboard) and ``metrics/H_i_reported/<node>``."""

    def consume(self, telemetry: list[tuple]) -> None:
        """``("h_i", t_ns, h_i, reported_h_i)``."""
        for kind, t_ns, h_i, reported in telemetry:
            if kind == "h_i":
                self.scalar(f"metrics/H_i/{self.node}", t_ns, h_i)
                self.scalar(f"metrics/H_i_reported/{self.node}", t_ns, reported)
