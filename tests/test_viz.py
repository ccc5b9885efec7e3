"""Recording helpers: POI colour scale, camera frames, poses read back, the report's choices."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_fdir.sim.viz import camera_rotation, read_poses, read_scalars, variance_colours
from swarm_fdir.studies.run_report import ReportError, choose_agent, choose_time, load_run


def test_variance_colours_span_the_scale_and_are_monotone() -> None:
    from swarm_fdir.sim.viz import VARIANCE_DECADES

    prior = 2.0
    decades = int(VARIANCE_DECADES)
    var = prior * 10.0 ** np.linspace(-(decades + 2.0), 0.0, 10 * (decades + 2) + 1)
    rgb = variance_colours(var, prior).astype(int)
    assert rgb.shape == (len(var), 3) and rgb.dtype == int
    assert (rgb[0] == [68, 1, 84]).all()  # VARIANCE_DECADES or more below the prior: darkest
    assert (rgb[-1] == [253, 231, 37]).all()  # the prior: yellow
    assert (rgb[:20] == rgb[0]).all()  # clipped below VARIANCE_DECADES
    green = rgb[:, 1]
    assert (np.diff(green[20:]) >= 0).all()  # brighter as variance grows (viridis green rises)


@pytest.mark.parametrize(
    "boresight", [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.3, -0.4, 0.866], [0.0, 1e-3, 1.0]]
)
def test_camera_rotation_is_proper_and_looks_along_the_boresight(boresight) -> None:
    b = np.asarray(boresight) / np.linalg.norm(boresight)
    r = camera_rotation(np.asarray(boresight))
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(r[:, 2], b)  # RDF: forward is the third column


def test_camera_rotation_is_the_numpy_cross_form_bit_for_bit() -> None:
    """The recording's camera poses are the ones ``np.cross`` gave (issue 38: the same products
    in floats), on both branches of the "down" reference."""

    def with_np_cross(boresight: np.ndarray) -> np.ndarray:
        fwd = boresight / np.linalg.norm(boresight)
        up = np.array([0.0, 0.0, 1.0]) if abs(fwd[2]) < 0.95 else np.array([1.0, 0.0, 0.0])
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        return np.column_stack([right, np.cross(fwd, right), fwd])

    rng = np.random.default_rng(38)
    vectors = rng.normal(size=(2000, 3))
    vectors[:200, 2] = 40.0  # along z: the +x reference
    for v in vectors:
        r = camera_rotation(v)
        assert r.dtype == np.float64 and r.shape == (3, 3)
        assert r.tobytes() == with_np_cross(v).tobytes()


def test_poses_and_scalars_read_back_from_a_recording(tmp_path) -> None:
    from swarm_fdir.wire.viz import Recorder

    rec = Recorder(tmp_path / "x.rrd", "rid", "sim")
    pos = np.array([[10.0, -5.0, 2.0], [11.0, -5.5, 2.5]])
    fwd = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    for k in range(2):
        t_ns = k * 5_000_000_000
        rec.pose("world/agents/agent-0", t_ns, pos[k])
        rec.pose("world/agents/agent-0/camera", t_ns, camera_rotation(fwd[k]))
        rec.scalar("metrics/H", t_ns, 10.0 - k)
    rec.close()
    t, p, f = read_poses(tmp_path / "x.rrd", 0)
    assert np.allclose(t, [0.0, 5.0]) and np.allclose(p, pos) and np.allclose(f, fwd, atol=1e-6)
    series = read_scalars(tmp_path / "x.rrd")
    assert np.allclose(series["/metrics/H"][1], [10.0, 9.0])
    with pytest.raises(ValueError, match="no poses of agent 3"):
        read_poses(tmp_path / "x.rrd", 3)


def test_report_refuses_what_is_not_a_run(tmp_path) -> None:
    with pytest.raises(ReportError, match="not a run directory"):
        load_run(tmp_path)
    (tmp_path / "summary.json").write_text("{")
    with pytest.raises(ReportError, match="not valid JSON"):
        load_run(tmp_path)
    (tmp_path / "summary.json").write_text('{"scenario_resolved": {}, "agents": []}')
    with pytest.raises(ReportError, match="--no-viz"):
        load_run(tmp_path)
    with pytest.raises(ReportError, match="not a directory"):
        load_run(tmp_path / "missing")


def test_report_cli_fails_clearly_on_a_non_run(tmp_path) -> None:
    from tests.e2e_util import fdir

    proc = fdir("report", str(tmp_path))
    assert proc.returncode == 2
    assert "not a run directory" in proc.stderr and "Traceback" not in proc.stderr


def test_report_picks_the_alarmed_agent_and_its_first_alarm() -> None:
    summary = {
        "sim_time_s": 1000.0,
        "faults_injected": [{"agent": 2, "start_s": 300.0}],
        "agents": [{"id": i, "alarms": []} for i in range(4)],
    }
    assert choose_agent(summary, None) == 2  # no alarm: the truly faulty agent
    assert choose_time(summary, 2, None) == 500.0  # no alarm: mid-run
    summary["agents"][3]["alarms"] = [{"t_s": 420.0, "type": "nav_sensor"}]
    assert choose_agent(summary, None) == 3
    assert choose_time(summary, 3, None) == 420.0
    assert choose_agent(summary, 1) == 1
    with pytest.raises(ReportError, match="--agent 9"):
        choose_agent(summary, 9)


def test_report_writes_faults_in_the_files_units_and_finds_link_down_periods() -> None:
    import math

    from swarm_fdir.studies.run_report import fault_in_file_units, link_down_periods

    line = fault_in_file_units(
        {
            "agent": 3,
            "type": "pointing_actuator",
            "start_s": 3000.0,
            "duration_s": None,
            "magnitude": math.radians(15.0),
        }
    )
    assert line == "agent-3: pointing_actuator, 15 deg 1-sigma, from 3000 s to the end"
    series = {
        "/links/up/agent-3--ground": (
            np.array([0.0, 2640.0, 4205.0, 9000.0, 11353.0]),
            np.array([1.0, 0.0, 1.0, 0.0, 0.0]),
        )
    }
    assert link_down_periods(series, 3, 11353.0) == [(2640.0, 4205.0), (9000.0, 11353.0)]
    assert link_down_periods(series, 1, 11353.0) == []


def test_the_ground_records_the_band_metric_and_the_bands_edges(tmp_path) -> None:
    """``H_m_band`` every window (the statistic the threshold decides on); the band's edges
    around the prediction only in windows with a band; the navigation-error estimate only in
    windows that carry one."""
    from swarm_fdir.ground.viz import GroundRecorder
    from swarm_fdir.wire.telemetry import FdirWindow

    rec = GroundRecorder(tmp_path / "g.rrd", "rid", "ground", 1)
    band = dict(band_metric=0.0, h_i_predicted_lo=9.5, h_i_predicted_hi=11.0)
    point = dict(
        band_metric=0.4,
        h_i_predicted_lo=10.0,
        h_i_predicted_hi=10.0,
        nav_error_est_m=0.7,
        nav_error_sigma_m=0.3,
    )
    for k, extra in enumerate((band, point)):
        w = FdirWindow(
            t_ns=(k + 1) * 30_000_000_000,
            agent=0,
            metric=0.4 + k,
            threshold_used=0.3,
            h_i_predicted=10.0,
            **extra,
        )
        rec.consume([w])
    rec.close()
    series = read_scalars(tmp_path / "g.rrd")
    assert np.allclose(series["/fdir/metric/agent-0/H_m_band"][1], [0.0, 0.4])
    assert np.allclose(series["/fdir/metric/agent-0/H_m"][1], [0.4, 1.4])
    assert np.allclose(series["/fdir/predicted/agent-0/lo"][0], [30.0])  # the band's window only
    assert np.allclose(series["/fdir/predicted/agent-0/hi"][1], [11.0])
    # the navigation-error estimate where the ground keeps one (sigma > 0) only
    assert np.allclose(series["/fdir/nav_estimate/agent-0/norm"][0], [60.0])
    assert np.allclose(series["/fdir/nav_estimate/agent-0/sigma"][1], [0.3])
