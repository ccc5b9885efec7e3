"""The ground's recording: reports received, fused ``H``, and the detector's series."""

from __future__ import annotations

from comms.viz import Recorder


class GroundRecorder(Recorder):
    """Series ``fdir/reports/agent-<i>`` (H_i at each report received) and ``metrics/H_ground``."""

    def consume(self, telemetry: list[tuple]) -> None:
        """``("report", t_ns, agent, h_i)``, ``("h_ground", t_ns, H)``, ``("series", t_ns, path, v)``."""
        for record in telemetry:
            kind, t_ns = record[0], record[1]
            if kind == "report":
                self.scalar(f"fdir/reports/agent-{record[2]}", t_ns, record[3])
            elif kind == "h_ground":
                self.scalar("metrics/H_ground", t_ns, record[2])
            elif kind == "series":
                self.scalar(record[2], t_ns, record[3])
