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
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarm_fdir.inspection.world import World
from swarm_fdir.wire import viz as paths
from swarm_fdir.wire.telemetry import ManeuverSample, Telemetry, TruthSample
from swarm_fdir.wire.viz import TIMELINE, Recorder, agent_color, agent_entity, pro_points

POSE_EVERY_TICKS = 5
TRAIL_EVERY_TICKS = 30
POI_COLOUR_EVERY_TICKS = 30
TRAIL_TICKS = 600
FRUSTUM_DEPTH_M = 25.0
BODY_HALF_SIZE_M = 1.0
COMMAND_SHOWN_ABOVE_RAD = math.radians(1.0)
VARIANCE_DECADES = 6.0  # POI colour scale: prior variance down to prior * 10**-6
# viridis, 5 stops: dark purple = well inspected (low variance) ... yellow = uninspected
_STOPS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=float
)
LEGEND_MD = f"""**POI colour** (target close-up): true variance on a log scale, from the prior
down to {VARIANCE_DECADES:.0f} decades below (viridis).

- yellow: uninspected (prior variance)
- green / teal: partly inspected
- dark purple: {VARIANCE_DECADES:.0f} decades or more below the prior

**Planned orbits**: faint loops in each agent's colour (the HCW PRO); the view frames them all.
**Links**: thick green = within the communication radius; faint thin red = out of range.
**Observers**: boxes with a labelled marker and trails, camera frustum along the actual
boresight; a thin arrow is the commanded boresight when it differs by more than 1 deg; a red
labelled shell marks an agent the ground has flagged (from the alarm until it is cleared).

**Plots**: cost on a log10 scale (truth, as fused on the ground, nominal plan); per agent the
fault metric H_m (agent colour) against the adaptive threshold tau (grey; no tau while the test
is not armed), red diamonds at FDIR decisions. The tab "agent-i panel" adds below it the test
the agent's alarm fired on (e.g. the pointing error) against its own threshold, over the whole
run (empty while no alarm names a test), then its comms strip: messages sent (grey), delivered
(green) and dropped (red; orange: the part dropped out of range) per report window over every
link to or from it. Decision times are the ground's: an agent out of its range reports in a batch when it
comes back, so the decision can lag the evidence (both are in the FDIR decisions log).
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
    up = (0.0, 0.0, 1.0) if abs(fwd[2]) < 0.95 else (1.0, 0.0, 0.0)
    right = np.array(_cross(fwd.tolist(), up))
    right /= np.linalg.norm(right)
    down = _cross(fwd.tolist(), right.tolist())
    return np.array([[right[j], down[j], fwd[j]] for j in range(3)])


def _cross(a: list[float] | tuple[float, ...], b: list[float] | tuple[float, ...]) -> tuple:
    """``np.cross`` of two 3-vectors in floats: its products and differences, in its order
    (``a1 b2 - a2 b1``, ``a2 b0 - a0 b2``, ``a0 b1 - a1 b0``), so the same bits without its
    array set-up (it was most of a camera pose's cost in the recording)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


VIEW_FOV_Y_RAD = math.radians(50.0)
"""Field of view the framing fills: below the 3D eye's vertical field of view, so it is safe."""
EYE_DIRECTION = (-0.55, -0.70, 0.45)
"""From the scene's centre towards the eye (LVLH): behind-left, above the orbit plane."""
FRAME_MARGIN = 1.08
TARGET_VIEW_FOV_RAD = math.radians(34.0)
"""Bounding radius x this: room for the truth's drift from the HCW plan (J2, navigation)."""
MARKER_RADIUS = rr.Radius.ui_points(6.0)
POI_RADIUS_M = 0.07
PLAN_ALPHA = 110


def frame_points(
    points: np.ndarray,
    *,
    direction: tuple[float, float, float] | np.ndarray = EYE_DIRECTION,
    fov_y_rad: float = VIEW_FOV_Y_RAD,
    margin: float = FRAME_MARGIN,
) -> tuple[np.ndarray, np.ndarray]:
    """``(eye position, look target)`` whose view cone of half-angle ``fov_y_rad / 2`` holds
    every point (pure; the 3D view's framing).

    The look target is the centre of the points' bounding box; the eye is on ``direction`` at the
    distance where the bounding sphere (radius x ``margin``) is tangent to the cone.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    radius = max(float(np.max(np.linalg.norm(pts - centre, axis=1))), 1e-3) * margin
    unit = np.asarray(direction, dtype=float)
    unit = unit / np.linalg.norm(unit)
    distance = radius / math.sin(0.5 * fov_y_rad)
    return centre + distance * unit, centre


def in_view(
    points: np.ndarray, eye: np.ndarray, target: np.ndarray, fov_y_rad: float = VIEW_FOV_Y_RAD
) -> np.ndarray:
    """(K,) True where a point is inside the cone of half-angle ``fov_y_rad / 2`` from ``eye``."""
    axis = (target - eye) / np.linalg.norm(target - eye)
    rel = np.asarray(points, dtype=float).reshape(-1, 3) - eye
    cos = (rel @ axis) / np.maximum(np.linalg.norm(rel, axis=1), 1e-12)
    return cos >= math.cos(0.5 * fov_y_rad)


Point = tuple[float, float, float]
"""A point of the LVLH frame [m]."""


@dataclass(frozen=True)
class Framing:
    """Eye and look target of the two 3D views (the whole swarm, and the target close up)."""

    swarm_eye: Point = (-120.0, -160.0, 110.0)
    swarm_target: Point = (0.0, 0.0, 0.0)
    target_eye: Point = (-12.0, -16.0, 10.0)
    target_target: Point = (0.0, 0.0, 0.0)


def framing_of(world: World) -> Framing:
    """The views' framing from the PRO extents and the mesh's extents."""
    eye, target = frame_points(pro_points(world.pros))
    lo, hi = world.mesh.bounds
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    # the close-up is a narrow (portrait) view: frame for its horizontal field of view
    t_eye, t_target = frame_points(corners, fov_y_rad=TARGET_VIEW_FOV_RAD, margin=1.0)
    return Framing(
        swarm_eye=tuple(map(float, eye)),  # type: ignore[arg-type]
        swarm_target=tuple(map(float, target)),  # type: ignore[arg-type]
        target_eye=tuple(map(float, t_eye)),  # type: ignore[arg-type]
        target_target=tuple(map(float, t_target)),  # type: ignore[arg-type]
    )


MANEUVER_M_PER_MPS = 100.0  # a maneuver's arrow: 100 m per m/s of delta-v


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
        nav_estimate: bool = False,
    ) -> None:
        super().__init__(path, recording_id, "sim", live_url)
        self.n = n_agents
        self.prior = prior_variance
        self.stream.send_blueprint(
            build_blueprint(n_agents, duration_s, framing_of(world), nav_estimate=nav_estimate),
            make_active=True,
            make_default=True,
        )
        self.log(paths.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.log(paths.LEGEND, rr.TextDocument(LEGEND_MD, media_type="text/markdown"), static=True)
        flat = world.mesh.copy()
        flat.unmerge_vertices()  # flat shading: one normal per face, so edges read clearly
        self.log(
            paths.TARGET,
            rr.Mesh3D(
                vertex_positions=flat.vertices,
                triangle_indices=flat.faces,
                vertex_normals=flat.vertex_normals,
                albedo_factor=[0.78, 0.78, 0.82],
            ),
            static=True,
        )
        self.log(paths.POIS, rr.Points3D(world.pois.pos_body_m, radii=POI_RADIUS_M), static=True)
        self.log(
            paths.H_TRUTH, rr.SeriesLines(colors=[(31, 119, 180)], names=["H (truth)"]), static=True
        )
        self.log(
            paths.log_h_entity("truth"),
            rr.SeriesLines(colors=[(31, 119, 180)], names=["log10 H (truth)"], widths=[2.5]),
            static=True,
        )
        plan = pro_points(world.pros)[1:].reshape(len(world.pros), -1, 3)
        self.log(
            paths.PLAN,
            rr.LineStrips3D(
                [np.vstack([p, p[:1]]) for p in plan],
                colors=[(*agent_color(i), PLAN_ALPHA) for i in range(len(plan))],
                radii=0.12,
            ),
            static=True,
        )
        fov = 2.0 * world.camera.fov_half_angle_rad
        for i in range(n_agents):
            ent = agent_entity(i)
            colour = agent_color(i)
            self.log(
                f"{ent}/body",
                rr.Boxes3D(half_sizes=[[BODY_HALF_SIZE_M] * 3], colors=[colour], fill_mode="solid"),
                static=True,
            )
            self.log(
                f"{ent}/marker",
                rr.Points3D(
                    [[0.0, 0.0, 0.0]],
                    radii=MARKER_RADIUS,
                    colors=[colour],
                    labels=[f"agent-{i}"],
                    show_labels=True,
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
            if isinstance(rec, ManeuverSample):  # an arrow at the burn, 100 m per m/s
                self.at(rec.t_ns)
                self.log(
                    f"world/maneuvers/agent-{rec.agent}",
                    rr.Arrows3D(
                        origins=[rec.pos_lvlh_m],
                        vectors=[[MANEUVER_M_PER_MPS * c for c in rec.dv_lvlh_mps]],
                        colors=[agent_color(rec.agent)],
                        radii=0.15,
                    ),
                )
                continue
            if not isinstance(rec, TruthSample):
                continue
            t_ns, pos, h, variance = rec.t_ns, rec.pos_lvlh_m, rec.h_true, rec.variance
            actual, command = rec.boresight_lvlh, rec.boresight_cmd_lvlh
            self.scalar(paths.H_TRUTH, t_ns, h)
            if h > 0:
                self.scalar(paths.log_h_entity("truth"), t_ns, math.log10(h))
            self.trail.append(pos)
            tick = self.ticks
            self.ticks += 1
            if tick % POI_COLOUR_EVERY_TICKS == 0:
                self.at(t_ns)
                colours = variance_colours(variance, self.prior)
                self.log(paths.POIS, rr.Points3D.from_fields(colors=colours))
            if tick % POSE_EVERY_TICKS:
                continue
            self._log_poses(t_ns, pos, actual, command)
            if tick % TRAIL_EVERY_TICKS:
                continue
            recent = np.array(self.trail)[::POSE_EVERY_TICKS]
            self.at(t_ns)
            self.log(
                paths.TRAILS,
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


CUSTOM_VIEW_NAMES = {
    "swarm": "Swarm, LVLH (whole run framed; target at the origin)",
    "target": "Target close-up: POIs by variance",
    "cost": "log10 H: truth (blue), ground (black), nominal (grey)  [y: log10 cost, x: sim time]",
    "decisions": "FDIR decisions (raised / identified / revised / cleared)",
    "status": "FDIR status",
}


LINK_VIEWS = (
    (
        "link to the ground per agent (row i: high = in range, low = out of range)",
        paths.LINKS_TO_GROUND,
    ),
    ("links up (1) / out of range (0), every pair", paths.LINKS_UP),
    ("delivered per link", paths.LINKS_DELIVERED),
    ("dropped per link", paths.LINKS_DROPPED),
)
"""The link tabs of the blueprint: ``(view name, origin)``, one time series view each."""


@dataclass(frozen=True)
class _WholeRun:
    """The time range and axis every plot shares: the whole run, not the time cursor's window."""

    time_ranges: rrb.VisibleTimeRange
    axis_x: rrb.TimeAxis

    @classmethod
    def of(cls, duration_s: float) -> _WholeRun:
        """Every plot over ``0..duration_s`` of sim time, each with its own x axis."""
        return cls(
            time_ranges=rrb.VisibleTimeRange(
                TIMELINE,
                start=rrb.TimeRangeBoundary.infinite(),
                end=rrb.TimeRangeBoundary.infinite(),
            ),
            axis_x=rrb.TimeAxis(
                link="Independent",
                view_range=rrb.TimeRange(
                    start=rrb.TimeRangeBoundary.absolute(seconds=0.0),
                    end=rrb.TimeRangeBoundary.absolute(seconds=duration_s),
                ),
            ),
        )

    def series(
        self,
        name: str,
        legend: rrb.PlotLegend,
        *,
        origin: str = "/",
        contents: str | list[str] = "$origin/**",
    ) -> rrb.TimeSeriesView:
        """A time series view over the whole run (``TimeSeriesView``'s defaults otherwise)."""
        return rrb.TimeSeriesView(
            name=name,
            origin=origin,
            contents=contents,
            time_ranges=self.time_ranges,
            axis_x=self.axis_x,
            plot_legend=legend,
        )


def build_blueprint(
    n_agents: int,
    duration_s: float,
    framing: Framing | None = None,
    *,
    panel_agent: int | None = None,
    nav_estimate: bool = False,
) -> rrb.Blueprint:
    """The run's layout. Left: the swarm framed for the whole run, the target close up, the FDIR
    decisions and status; right: log10 of the cost, the per-agent fault metric against its
    threshold (alarm diamonds) with a tab per agent for its panel (metric, fired test, comms
    strip), and tabs with ``H_i``, links and the other logs.

    Every plot shows the whole run (``0..duration_s``) rather than following the time cursor.
    ``panel_agent`` opens on that agent's panel tab instead of the metric grid (screenshots);
    ``nav_estimate`` adds to each agent's panel the ground's estimate of its time-correlated
    navigation error (runs with ``sensor.nav_gm_sigma_m > 0`` and "full" evidence).
    """
    framing = framing or Framing()
    agents = [f"agent-{i}" for i in range(n_agents)]
    whole = _WholeRun.of(duration_s)
    no_legend = rrb.PlotLegend(visible=False)
    swarm, target = _scene_views(framing)
    status = rrb.TextDocumentView(name=CUSTOM_VIEW_NAMES["status"], origin=paths.FDIR_STATUS)
    cost = whole.series(
        CUSTOM_VIEW_NAMES["cost"], rrb.PlotLegend(corner="RightTop"), origin=paths.LOG_H
    )
    links = [whole.series(name, no_legend, origin=origin) for name, origin in LINK_VIEWS]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Horizontal(swarm, target, column_shares=[3, 2]),
                rrb.Horizontal(_log_tabs(), status, column_shares=[3, 1]),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                cost,
                rrb.Tabs(
                    _metric_grid(agents, whole, no_legend),
                    *_agent_panels(agents, whole, no_legend, nav_estimate=nav_estimate),
                    active_tab=0 if panel_agent is None else 1 + panel_agent,
                ),
                rrb.Tabs(*links, *_share_views(agents, whole)),
                row_shares=[2, 4, 2],
            ),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed"),
        auto_views=False,
    )


def _scene_views(framing: Framing) -> tuple[rrb.Spatial3DView, rrb.Spatial3DView]:
    """The 3D views: the whole swarm (POIs left out) and the target close up with its POIs."""

    def view(key: str, contents: list[str], eye: Point, look: Point) -> rrb.Spatial3DView:
        return rrb.Spatial3DView(
            name=CUSTOM_VIEW_NAMES[key],
            origin=paths.WORLD,
            contents=contents,
            eye_controls=rrb.EyeControls3D(position=eye, look_target=look, eye_up=[0.0, 0.0, 1.0]),
            background=(250, 250, 252),
        )

    return (
        view("swarm", ["$origin/**", f"- {paths.POIS}"], framing.swarm_eye, framing.swarm_target),
        view("target", [paths.TARGET, paths.POIS], framing.target_eye, framing.target_target),
    )


def _log_tabs() -> rrb.Tabs:
    """The event logs: the FDIR decisions first (the message column only), then the others."""
    decisions = rrb.TextLogView(
        name=CUSTOM_VIEW_NAMES["decisions"],
        origin=paths.DECISIONS,
        columns=rrb.archetypes.TextLogColumns(
            text_log_columns=[
                rrb.encodings.TextLogColumn("EntityPath", visible=False),
                rrb.encodings.TextLogColumn("LogLevel", visible=False),
                rrb.encodings.TextLogColumn("Body", visible=True),
            ]
        ),
    )
    return rrb.Tabs(
        decisions,
        rrb.TextLogView(name="FDIR log (ground)", origin=paths.FDIR_EVENTS),
        rrb.TextLogView(name="Truth (sim)", origin=paths.TRUTH_EVENTS),
        rrb.TextLogView(name="All events", origin=paths.EVENTS),
        rrb.TextDocumentView(name="Legend", origin=paths.LEGEND),
    )


def _metric_grid(agents: list[str], whole: _WholeRun, legend: rrb.PlotLegend) -> rrb.Grid:
    """One ``H_m`` against ``tau`` plot per agent, two columns from three agents on."""
    return rrb.Grid(
        *[
            whole.series(f"{a}: H_m vs tau", legend, origin=paths.metric_entity(i))
            for i, a in enumerate(agents)
        ],
        grid_columns=2 if len(agents) > 2 else 1,
        name="H_m vs tau, every agent",
    )


def _agent_panels(
    agents: list[str], whole: _WholeRun, legend: rrb.PlotLegend, *, nav_estimate: bool = False
) -> list[rrb.Vertical]:
    """Per agent a panel (a tab beside the metric grid): its ``H_m`` against ``tau``, the test
    its alarm fired on against that test's own threshold (``ground.viz``: empty until an alarm
    names a test), its comms strip (messages sent, delivered and dropped per window over its
    links, ``comms.viz``) and, with ``nav_estimate``, the ground's estimate of its navigation
    error."""
    with_legend = rrb.PlotLegend(corner="LeftTop")
    panels = []
    for i, a in enumerate(agents):
        rows = [
            whole.series(f"{a}: H_m vs tau", legend, origin=paths.metric_entity(i)),
            whole.series(
                f"{a}: fired test vs its threshold", with_legend, origin=paths.fired_entity(i)
            ),
            whole.series(
                f"{a}: messages per window (sent, delivered, dropped, of which out of range)",
                with_legend,
                origin=paths.comms_strip_entity(i),
            ),
        ]
        if nav_estimate:
            rows.append(
                whole.series(
                    f"{a}: the ground's estimate of its navigation error [m]",
                    with_legend,
                    origin=paths.nav_estimate_entity(i),
                )
            )
        shares = [2, 2, 1, 1][: len(rows)]
        panels.append(rrb.Vertical(*rows, row_shares=shares, name=f"{a} panel"))
    return panels


def _share_views(agents: list[str], whole: _WholeRun) -> list[rrb.TimeSeriesView]:
    """Per agent: its ``H_i``, the reports the ground received and the ground's prediction."""
    return [
        whole.series(
            f"H_i {a} (cumulative first-order cost decrease)",
            rrb.PlotLegend(corner="LeftTop"),
            contents=[
                paths.h_i_entity(a),
                paths.report_entity(i),
                f"{paths.predicted_entity(i)}/**",  # the prediction and its band's edges
            ],
        )
        for i, a in enumerate(agents)
    ]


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
