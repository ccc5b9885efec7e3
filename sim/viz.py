"""The sim's recording (truth side), the run's blueprint, the recorder factory, and reading back.

The sim logs, in the LVLH frame with the target at the origin: the target mesh and POI positions
(static), POI colours by true variance (log scale), each observer as a body with its trail, its
camera frustum along the *actual* boresight, the commanded boresight when it differs, and the true
``H``. The blueprint (:func:`build_blueprint`, saved into the recording by the sim) lays out the 3D
scene, the cost plots, one metric-vs-threshold plot per agent, link counters and the event logs.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarm_fdir.comms.telemetry import Telemetry, TruthSample
from swarm_fdir.comms.viz import TIMELINE, Recorder, agent_color
from swarm_fdir.inspection.world import World

POSE_EVERY_TICKS = 5
TRAIL_EVERY_TICKS = 30
POI_COLOUR_EVERY_TICKS = 30
TRAIL_TICKS = 600
FRUSTUM_DEPTH_M = 25.0
BODY_HALF_SIZE_M = 1.0
COMMAND_SHOWN_ABOVE_RAD = math.radians(1.0)
VARIANCE_DECADES = 4.0  # POI colour scale: prior variance down to prior * 10**-4
# viridis, 5 stops: dark purple = well inspected (low variance) ... yellow = uninspected
_STOPS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=float
)
LEGEND_MD = f"""**POI colour**: true variance on a log scale, from the prior down to
{VARIANCE_DECADES:.0f} decades below (viridis).

- yellow: uninspected (prior variance)
- green / teal: partly inspected
- dark purple: {VARIANCE_DECADES:.0f} decades or more below the prior

**Links**: green = within the communication radius, red = out of range.
**Observers**: boxes with trails, camera frustum along the actual boresight; a thin arrow is the
commanded boresight when it differs by more than 1 deg; a red shell marks an agent the ground
has flagged (from the alarm until it is cleared).
"""


def variance_colours(variance: np.ndarray, prior: float) -> np.ndarray:
    """(M, 3) uint8 colours for POI variances (log scale, ``VARIANCE_DECADES`` below the prior)."""
    x = 1.0 + np.log10(np.maximum(variance, 1e-300) / prior) / VARIANCE_DECADES
    x = np.clip(x, 0.0, 1.0) * (len(_STOPS) - 1)
    lo = np.minimum(np.floor(x).astype(int), len(_STOPS) - 2)
    frac = (x - lo)[:, None]
    return (_STOPS[lo] * (1 - frac) + _STOPS[lo + 1] * frac).astype(np.uint8)


def camera_rotation(boresight: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose columns are the camera's right, down, forward (RDF) axes in LVLH.

    Forward is the boresight; "down" is chosen against LVLH +z (or +x when the boresight is
    along z), so the frustum keeps a steady roll.
    """
    fwd = boresight / np.linalg.norm(boresight)
    up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.95 else np.array([1.0, 0.0, 0.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    return np.column_stack([right, down, fwd])


def agent_entity(i: int) -> str:
    """Entity of agent ``i``'s body (its transform is the truth position)."""
    return f"world/agents/agent-{i}"


class SimRecorder(Recorder):
    """Truth side of the recording (LVLH frame, target at the origin)."""

    def __init__(
        self,
        path: Path,
        recording_id: str,
        world: World,
        n_agents: int,
        *,
        prior_variance: float = 1.0,
        duration_s: float = 0.0,
        live_url: str | None = None,
    ) -> None:
        super().__init__(path, recording_id, "sim", live_url)
        self.n = n_agents
        self.prior = prior_variance
        self.stream.send_blueprint(
            build_blueprint(n_agents, duration_s), make_active=True, make_default=True
        )
        self.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.log("legend", rr.TextDocument(LEGEND_MD, media_type="text/markdown"), static=True)
        self.log(
            "world/target",
            rr.Mesh3D(
                vertex_positions=world.mesh.vertices,
                triangle_indices=world.mesh.faces,
                albedo_factor=[0.7, 0.7, 0.75],
            ),
            static=True,
        )
        self.log("world/pois", rr.Points3D(world.pois.pos_body_m, radii=0.06), static=True)
        self.log(
            "metrics/H", rr.SeriesLines(colors=[(31, 119, 180)], names=["H (truth)"]), static=True
        )
        fov = 2.0 * world.camera.fov_half_angle_rad
        for i in range(n_agents):
            ent = agent_entity(i)
            colour = agent_color(i)
            self.log(
                f"{ent}/body",
                rr.Boxes3D(
                    half_sizes=[[BODY_HALF_SIZE_M] * 3],
                    colors=[colour],
                    labels=[f"agent-{i}"],
                    fill_mode="solid",
                ),
                static=True,
            )
            self.log(
                f"{ent}/camera",
                rr.Pinhole(
                    fov_y=fov,
                    aspect_ratio=1.0,
                    image_plane_distance=FRUSTUM_DEPTH_M,
                    color=colour,
                    line_width=0.08,
                ),
                static=True,
            )
            self.log(
                f"{ent}/boresight_cmd",
                rr.Arrows3D.from_fields(colors=[colour], radii=0.08),
                static=True,
            )
            self.log(f"{ent}/camera", rr.TransformAxes3D(0.0), static=True)
        self.trail: deque[np.ndarray] = deque(maxlen=TRAIL_TICKS)
        self.ticks = 0
        self._cmd_shown = [False] * n_agents

    def consume(self, telemetry: Sequence[Telemetry]) -> None:
        """:class:`TruthSample` records: ``H``, poses, frustums, trails and POI colours."""
        for rec in telemetry:
            if not isinstance(rec, TruthSample):
                continue
            t_ns, pos, h, variance = rec.t_ns, rec.pos_lvlh_m, rec.h_true, rec.variance
            actual, command = rec.boresight_lvlh, rec.boresight_cmd_lvlh
            self.scalar("metrics/H", t_ns, h)
            self.trail.append(pos)
            tick = self.ticks
            self.ticks += 1
            if tick % POI_COLOUR_EVERY_TICKS == 0:
                self.at(t_ns)
                colours = variance_colours(variance, self.prior)
                self.log("world/pois", rr.Points3D.from_fields(colors=colours))
            if tick % POSE_EVERY_TICKS:
                continue
            self._log_poses(t_ns, pos, actual, command)
            if tick % TRAIL_EVERY_TICKS:
                continue
            recent = np.array(self.trail)[::POSE_EVERY_TICKS]
            self.at(t_ns)
            self.log(
                "world/trails",
                rr.LineStrips3D(
                    [recent[:, i] for i in range(pos.shape[0])],
                    colors=[agent_color(i) for i in range(pos.shape[0])],
                    radii=0.1,
                ),
            )

    def _log_poses(
        self, t_ns: int, pos: np.ndarray, actual: np.ndarray, command: np.ndarray
    ) -> None:
        """Buffered body translations and camera rotations; commanded arrows when they differ."""
        for i in range(pos.shape[0]):
            ent = agent_entity(i)
            self.pose(ent, t_ns, pos[i])
            self.pose(f"{ent}/camera", t_ns, camera_rotation(actual[i]))
            off = math.acos(float(np.clip(np.dot(actual[i], command[i]), -1.0, 1.0)))
            show = off > COMMAND_SHOWN_ABOVE_RAD
            if show:
                self.at(t_ns)
                self.log(
                    f"{ent}/boresight_cmd",
                    rr.Arrows3D.from_fields(vectors=[command[i] * FRUSTUM_DEPTH_M]),
                )
            elif self._cmd_shown[i]:
                self.at(t_ns)
                self.log(f"{ent}/boresight_cmd", rr.Arrows3D.from_fields(vectors=np.zeros((0, 3))))
            self._cmd_shown[i] = show


def build_blueprint(n_agents: int, duration_s: float) -> rrb.Blueprint:
    """The run's layout: 3D scene + events on the left, cost, H_i, FDIR and links on the right.

    Every plot shows the whole run (``0..duration_s``) rather than following the time cursor.
    """
    agents = [f"agent-{i}" for i in range(n_agents)]
    whole = rrb.VisibleTimeRange(
        "sim_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite()
    )
    axis = rrb.TimeAxis(
        link="Independent",
        view_range=rrb.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=0.0),
            end=rrb.TimeRangeBoundary.absolute(seconds=duration_s),
        ),
    )
    scene = rrb.Spatial3DView(
        name="LVLH scene (target at origin)",
        origin="world",
        eye_controls=rrb.EyeControls3D(
            position=[-120.0, -160.0, 110.0], look_target=[0.0, 0.0, 0.0], eye_up=[0.0, 0.0, 1.0]
        ),
    )
    logs = rrb.Tabs(
        rrb.TextLogView(name="FDIR (ground)", origin="events/fdir"),
        rrb.TextLogView(name="Truth (sim)", origin="events/truth"),
        rrb.TextLogView(name="All events", origin="events"),
        rrb.TextDocumentView(name="Legend", origin="legend"),
    )
    cost = rrb.TimeSeriesView(
        name="H (truth), H_ground, H_nom",
        contents=["metrics/H", "metrics/H_ground", "metrics/H_nom"],
        time_ranges=whole,
        axis_x=axis,
    )
    shares = rrb.Tabs(
        *[
            rrb.TimeSeriesView(
                name=f"H_i {a}",
                contents=[f"metrics/H_i/{a}", f"fdir/reports/{a}", f"fdir/predicted/{a}"],
                time_ranges=whole,
                axis_x=axis,
            )
            for a in agents
        ]
    )
    metrics = rrb.Grid(
        *[
            rrb.TimeSeriesView(
                name=f"H_m vs tau {a}", origin=f"fdir/metric/{a}", time_ranges=whole, axis_x=axis
            )
            for a in agents
        ]
    )
    links = rrb.Tabs(
        rrb.TimeSeriesView(
            name="delivered per link", origin="links/delivered", time_ranges=whole, axis_x=axis
        ),
        rrb.TimeSeriesView(
            name="dropped per link", origin="links/dropped", time_ranges=whole, axis_x=axis
        ),
        rrb.TimeSeriesView(name="links up", origin="links/up", time_ranges=whole, axis_x=axis),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(scene, logs, row_shares=[3, 1]),
            rrb.Vertical(cost, shares, metrics, links, row_shares=[1, 1, 2, 1]),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        auto_views=False,
    )


# ---------------------------------------------------------------------------- reading back
def read_scalars(rrd: Path, content: str = "/**") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every scalar series under ``content`` in a recording: ``{entity: (t_s, values)}``.

    Uses Rerun 0.41's ``rerun.chunk.RrdReader``; series are sorted by time (chunks of one entity
    from several flushes are concatenated).
    """
    import rerun.chunk as chunk

    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    stream = chunk.RrdReader(str(rrd)).stream()
    for ch in stream.filter(content=content, components="Scalars:scalars").to_chunks():
        batch = ch.to_record_batch()
        if TIMELINE not in batch.schema.names:
            continue
        t_s = batch.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False) * 1e-9
        values = batch.column("Scalars:scalars").flatten().to_numpy(zero_copy_only=False)
        parts.setdefault(ch.entity_path, []).append((t_s, values))
    out = {}
    for entity, pieces in parts.items():
        t_s = np.concatenate([p[0] for p in pieces])
        values = np.concatenate([p[1] for p in pieces])
        order = np.argsort(t_s, kind="stable")
        out[entity] = (t_s[order], values[order])
    return out


def read_poses(rrd: Path, agent: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Agent ``agent``'s logged truth poses: ``(t_s (K,), position_lvlh_m (K, 3), boresight (K, 3))``."""
    import rerun.chunk as chunk

    ent = "/" + agent_entity(agent)
    found: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"pos": [], "rot": []}
    stream = chunk.RrdReader(str(rrd)).stream()
    for ch in stream.filter(content=[ent, f"{ent}/camera"], is_static=False).to_chunks():
        batch = ch.to_record_batch()
        names = batch.schema.names
        t_s = batch.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False) * 1e-9
        if "Transform3D:translation" in names:
            col = batch.column("Transform3D:translation").to_pylist()
            found["pos"].append((t_s, np.array(col, dtype=float).reshape(-1, 3)))
        if "Transform3D:mat3x3" in names:
            col = batch.column("Transform3D:mat3x3").to_pylist()
            # Rerun stores Mat3x3 column-major: the third column (the forward axis) is [6:9]
            found["rot"].append((t_s, np.array(col, dtype=float).reshape(-1, 9)[:, 6:9]))
    if not found["pos"] or not found["rot"]:
        raise ValueError(f"no poses of agent {agent} in {rrd}")
    t_p = np.concatenate([p[0] for p in found["pos"]])
    pos = np.concatenate([p[1] for p in found["pos"]])
    t_r = np.concatenate([p[0] for p in found["rot"]])
    fwd = np.concatenate([p[1] for p in found["rot"]])
    op, orr = np.argsort(t_p, kind="stable"), np.argsort(t_r, kind="stable")
    if not np.array_equal(t_p[op], t_r[orr]):
        raise ValueError(f"agent {agent}: position and camera samples are not aligned in {rrd}")
    return t_p[op], pos[op], fwd[orr]
