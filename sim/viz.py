"""The sim's recording: target mesh and POIs (static), truth poses, boresights, trails, true ``H``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from comms.viz import Recorder
from inspection.world import World

POSE_EVERY_TICKS = 5
TRAIL_TICKS = 600


class SimRecorder(Recorder):
    """Truth side of the recording (LVLH frame, target at the origin)."""

    def __init__(self, path: Path, recording_id: str, world: World, n_agents: int) -> None:
        super().__init__(path, recording_id, "sim")
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.log(
            "world/target",
            rr.Mesh3D(
                vertex_positions=world.mesh.vertices,
                triangle_indices=world.mesh.faces,
                albedo_factor=[0.7, 0.7, 0.75],
            ),
            static=True,
        )
        self.log("world/pois", rr.Points3D(world.pois.pos_body_m, radii=0.05), static=True)
        self.labels = [f"agent-{i}" for i in range(n_agents)]
        self.trail: list[np.ndarray] = []

    def consume(self, telemetry: list[tuple]) -> None:
        """``("truth", t_ns, pos (N,3), actual boresight, commanded, H, live)``."""
        for kind, t_ns, pos, actual, command, h, _live in telemetry:
            if kind != "truth":
                continue
            self.scalar("metrics/H", t_ns, h)
            self.trail.append(pos)
            tick = len(self.trail) - 1
            if tick % POSE_EVERY_TICKS:
                continue
            self.at(t_ns)
            self.log("world/agents", rr.Points3D(pos, radii=1.0, labels=self.labels))
            self.log("world/boresight", rr.Arrows3D(origins=pos, vectors=actual * 20.0))
            self.log("world/boresight_cmd", rr.Arrows3D(origins=pos, vectors=command * 20.0))
            recent = np.array(self.trail[-TRAIL_TICKS::POSE_EVERY_TICKS])
            self.log("world/trails", rr.LineStrips3D([recent[:, i] for i in range(pos.shape[0])]))
