"""The run's blueprint (log-scale cost view, FDIR-decisions view) and the 3D views' framing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.sim.viz import (
    VIEW_FOV_Y_RAD,
    build_blueprint,
    frame_points,
    framing_of,
    in_view,
    pro_points,
)
from swarm_fdir.wire import viz as paths


def _views(node):
    """Every view below a blueprint container (depth first)."""
    if getattr(node, "class_identifier", None) is not None:  # a view (containers have none)
        yield node
        return
    if hasattr(node, "root_container"):
        yield from _views(node.root_container)
        return
    for child in getattr(node, "contents", None) or []:
        yield from _views(child)


def _origin(view) -> str:
    return str(view.origin).lstrip("/")


def test_blueprint_holds_the_log_scale_cost_and_the_fdir_decisions() -> None:
    views = list(_views(build_blueprint(5, 11353.0)))
    by_origin = {(v.class_identifier, _origin(v)) for v in views}
    assert ("TimeSeries", paths.LOG_H) in by_origin  # H on a log10 scale
    assert ("TextLog", paths.DECISIONS) in by_origin  # FDIR decisions only
    assert ("TextDocument", paths.FDIR_STATUS) in by_origin
    assert sum(v.class_identifier == "3D" for v in views) == 2  # the swarm and the target
    for i in range(5):  # each agent's panel: metric, the test that fired, its comms strip
        assert ("TimeSeries", paths.metric_entity(i)) in by_origin
        assert ("TimeSeries", paths.fired_entity(i)) in by_origin
        assert ("TimeSeries", paths.comms_strip_entity(i)) in by_origin
    # the routine report lines are not in the FDIR log's subtree
    assert not paths.REPORT_EVENTS.startswith(paths.FDIR_EVENTS)
    assert paths.event_entity("ground", "report_received").startswith(paths.REPORT_EVENTS)
    assert paths.event_entity("ground", "alarm_raised") == paths.FDIR_EVENTS


def test_the_navigation_estimate_row_only_where_the_ground_keeps_one() -> None:
    plain = {_origin(v) for v in _views(build_blueprint(3, 300.0))}
    gm = {_origin(v) for v in _views(build_blueprint(3, 300.0, nav_estimate=True))}
    rows = {paths.nav_estimate_entity(i) for i in range(3)}
    assert not rows & plain and rows <= gm
    assert gm - plain == rows


def test_log_lines_round_numbers() -> None:
    line = paths.event_line(
        {"t_ns": 1, "kind": "report_received", "h_i": 151149.43395118308, "report_t_ns": 8.4e12}
    )
    assert line == "report_received: h_i=1.511e+05, report_t_s=8400.0"


@pytest.mark.parametrize("scenario_file", ["default.toml", "paper_actuator_attack_2.toml"])
def test_framing_contains_every_agents_whole_truth_trail(scenario_file) -> None:
    """The swarm view's eye and look target hold every agent's J2 truth trail for the whole run."""
    from pathlib import Path

    from swarm_fdir.inspection.orbits import circular_chief_state_eci, pro_state_lvlh
    from swarm_fdir.scenario import load_scenario
    from swarm_fdir.sim.dynamics import TruthPropagator
    from swarm_fdir.wire.worldcache import world_for

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / scenario_file)
    world = world_for(scenario)
    framing = framing_of(world)
    eye, target = np.array(framing.swarm_eye), np.array(framing.swarm_target)
    chief = circular_chief_state_eci(scenario.orbit.altitude_m, scenario.orbit.inclination_rad)
    rel0 = np.array([pro_state_lvlh(p, world.n_rad_s, 0.0) for p in world.pros])
    truth = TruthPropagator("j2", chief, rel0)
    trail = []
    for t in np.arange(0.0, scenario.time.duration_s + 1.0, 60.0):
        truth.advance_to(float(t))
        trail.append(truth.rel_states_lvlh()[:, :3])
    trail = np.concatenate(trail)
    assert in_view(trail, eye, target).all()
    assert in_view(np.zeros((1, 3)), eye, target).all()  # the target
    # and not absurdly far: the trail fills at least a third of the cone
    axis = (target - eye) / np.linalg.norm(target - eye)
    rel = trail - eye
    off = np.arccos(np.clip(rel @ axis / np.linalg.norm(rel, axis=1), -1, 1))
    assert off.max() > VIEW_FOV_Y_RAD / 6


def test_frame_points_is_pure_and_tangent() -> None:
    pts = pro_points([])  # just the origin
    eye, target = frame_points(np.array([[-1.0, 0, 0], [1.0, 0, 0]]), margin=1.0)
    assert np.allclose(target, 0.0)
    assert math.isclose(np.linalg.norm(eye), 1.0 / math.sin(VIEW_FOV_Y_RAD / 2))
    assert pts.shape == (1, 3)


def test_the_blueprint_can_open_on_an_agents_panel(tmp_path) -> None:
    """``panel_agent``: that agent's panel tab is active (Rerun checks the tab exists on save)."""
    build_blueprint(5, 300.0, panel_agent=4).save(paths.APP_ID, str(tmp_path / "b.rbl"))
    build_blueprint(5, 300.0).save(paths.APP_ID, str(tmp_path / "a.rbl"))
    with pytest.raises(ValueError, match="Active tab"):
        build_blueprint(5, 300.0, panel_agent=5).save(paths.APP_ID, str(tmp_path / "c.rbl"))
