"""End-to-end runs: real processes over loopback Zenoh (scouting off, free ports)."""

from __future__ import annotations

import subprocess
import threading

import pytest

from swarm_fdir.app.outputs import comparable, comparable_results
from tests.e2e_util import (
    ROOT,
    SHORT,
    fdir,
    read_run,
    run_and_kill,
    start_router,
    variant,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """One multi-process run of the short scenario, shared by several tests."""
    out = tmp_path_factory.mktemp("short") / "run"
    proc = fdir("run", str(SHORT), "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


def test_multi_process_run_writes_every_output(short_run) -> None:
    events, summary = read_run(short_run)
    assert summary["complete"] and summary["mode"] == "processes"
    assert summary["ticks"] == 300 and summary["sim_time_s"] == 300.0
    assert {a["status"] for a in summary["agents"]} == {"nominal"}
    assert all(a["reports_received"] > 0 for a in summary["agents"])
    c = summary["comms"]
    assert (
        c["sent"]
        == c["delivered"]
        + c["dropped_range"]
        + c["dropped_random"]
        + c["dropped_burst"]
        + c["in_flight"]
    )
    assert c["dropped_range"] > 0  # the short scenario has links going down
    kinds = {e["kind"] for e in events}
    assert {"link_down", "report_received", "run_complete"} <= kinds
    assert all(events[i]["t_ns"] <= events[i + 1]["t_ns"] for i in range(len(events) - 1))


def test_recording_verifies_and_holds_the_entities(short_run) -> None:
    rrd = short_run / "recording.rrd"
    verify = subprocess.run(
        [
            str(ROOT / ".venv" / "bin" / "rerun")
            if (ROOT / ".venv" / "bin" / "rerun").exists()
            else "rerun",
            "rrd",
            "verify",
            str(rrd),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert verify.returncode == 0, verify.stderr
    import rerun.chunk as chunk

    reader = chunk.RrdReader(str(rrd))
    recordings = reader.recordings()
    assert len(recordings) == 1  # one recording id merged from every process
    assert len(reader.blueprints()) == 1  # the sim's blueprint survives the merge
    paths = set(reader.store().schema().entity_paths())
    expected = {"/world/target", "/world/pois", "/world/trails", "/world/plan", "/legend"}
    expected |= {"/world/links/in_range", "/world/links/out_of_range", "/fdir/status"}
    expected |= {"/metrics/H", "/metrics/H_ground", "/metrics/H_nom", "/events/truth"}
    expected |= {f"/metrics/log10_H/{w}" for w in ("truth", "ground", "nom")}
    for i in range(5):
        expected |= {f"/world/agents/agent-{i}", f"/world/agents/agent-{i}/camera"}
        expected |= {f"/metrics/H_i/agent-{i}", f"/fdir/reports/agent-{i}"}
        expected |= {f"/fdir/predicted/agent-{i}", f"/fdir/metric/agent-{i}/H_m"}
        expected |= {f"/fdir/metric/agent-{i}/tau"}
    assert expected <= paths, expected - paths
    assert any(p.startswith("/links/up/") for p in paths)
    assert any(p.startswith("/links/delivered/") for p in paths)


def test_recording_samples_match_the_run(short_run) -> None:
    """One H and one H_i sample per agent per tick; one metric sample per report received."""
    from swarm_fdir.sim.viz import read_poses, read_scalars

    _, summary = read_run(short_run)
    rrd = short_run / "recording.rrd"
    series = read_scalars(rrd)
    ticks, dt = summary["ticks"], summary["scenario_resolved"]["time"]["dt_s"]
    t_h, _ = series["/metrics/H"]
    assert len(t_h) == ticks and t_h[0] == 0.0 and t_h[-1] == (ticks - 1) * dt
    for agent in summary["agents"]:
        i = agent["id"]
        t_i, h_i = series[f"/metrics/H_i/agent-{i}"]
        assert len(t_i) == ticks and t_i[-1] == (ticks - 1) * dt
        assert h_i[-1] == agent["h_i_final"]
        n_reports = agent["reports_received"]
        assert len(series[f"/fdir/metric/agent-{i}/H_m"][0]) == n_reports
        assert len(series[f"/fdir/reports/agent-{i}"][0]) == n_reports
        t_p, pos, fwd = read_poses(rrd, i)
        assert len(t_p) == len(range(0, ticks, 5))  # a pose every 5 ticks
        # the camera looks at the target (at the origin): forward points against the position
        assert ((fwd * -pos).sum(axis=1) > 0.0).all()


def test_report_writes_every_figure_and_the_index(short_run) -> None:
    from swarm_fdir.studies.run_report import FIGURES

    proc = fdir("report", str(short_run))
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = short_run / "report"
    for name in FIGURES:
        png = (report / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000, name
    page = (report / "index.html").read_text()
    assert all(name in page for name in FIGURES)
    assert "agent-4" in page and "nominal" in page


def test_in_process_equals_multi_process(short_run, tmp_path) -> None:
    out = tmp_path / "inproc"
    proc = fdir("run", str(SHORT), "--out", str(out), "--quiet", "--in-process", "--no-viz")
    assert proc.returncode == 0, proc.stderr[-2000:]
    ev_a, sum_a = read_run(short_run)
    ev_b, sum_b = read_run(out)
    assert ev_a == ev_b
    assert comparable(sum_a) == comparable(sum_b)


def test_determinism_same_seed_same_results_other_seed_other_drops(tmp_path) -> None:
    scn = variant(tmp_path, "lossy", drop_probability=0.3)
    outs = []
    for name, seed in (("a", "11"), ("b", "11"), ("c", "12")):
        out = tmp_path / name
        proc = fdir("run", str(scn), "--out", str(out), "--quiet", "--seed", seed, "--no-viz")
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs.append(read_run(out))
    (ev_a, s_a), (ev_b, s_b), (ev_c, s_c) = outs
    assert ev_a == ev_b and comparable(s_a) == comparable(s_b)
    assert s_a["comms"]["dropped_random"] > 0
    assert s_a["comms_per_link"] != s_c["comms_per_link"]


def test_two_runs_at_once_through_one_router_do_not_interfere(tmp_path) -> None:
    """Both runs' processes join one Zenoh router; keys are namespaced by run id."""
    from swarm_fdir.wire.bus import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = start_router(endpoint)
    try:
        results = {}

        def one(name: str) -> None:
            results[name] = fdir(
                "run",
                str(SHORT),
                "--out",
                str(tmp_path / name),
                "--quiet",
                "--no-viz",
                "--router",
                endpoint,
            )

        threads = [threading.Thread(target=one, args=(n,)) for n in ("x", "y")]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for name in ("x", "y"):
            assert results[name].returncode == 0, results[name].stderr[-2000:]
        ev_x, s_x = read_run(tmp_path / "x")
        ev_y, s_y = read_run(tmp_path / "y")
        assert s_x["run_id"] != s_y["run_id"]
        strip = comparable_results
        assert ev_x == ev_y and strip(s_x) == strip(s_y)
        # nothing from the other run leaked in: the only rejections allowed are a node's own
        # re-sends after a liveliness flap under load (idempotent: duplicate / stale)
        for s in (s_x, s_y):
            reasons = {r for counts in s["rejected"].values() for r in counts}
            assert reasons <= {"duplicate", "stale"}, s["rejected"]
    finally:
        router.stop()


def test_killed_agent_does_not_hang_the_run(tmp_path) -> None:
    """SIGKILL an agent mid-run: the run completes, the agent is reported lost, exit code 0."""
    out = tmp_path / "kill"
    code, err = run_and_kill(out, "agent-2", "--no-viz")
    assert code == 0, err[-2000:]
    events, summary = read_run(out)
    agent2 = summary["agents"][2]
    assert agent2["status"] == "lost"
    assert any(e["kind"] == "process_lost" and e["node"] == "agent-2" for e in events)
    assert summary["complete"] and summary["ticks"] == 300
    assert [a["status"] for i, a in enumerate(summary["agents"]) if i != 2] == ["nominal"] * 4


def test_killed_ground_ends_the_run_with_an_error_and_partial_outputs(tmp_path) -> None:
    """SIGKILL the ground mid-run: the sim aborts, exit code 1, summary and events still written."""
    out = tmp_path / "kill_ground"
    code, err = run_and_kill(out, "ground")
    assert code == 1, err[-2000:]
    events, summary = read_run(out)
    assert not summary["complete"] and "ground lost" in (summary["aborted"] or "")
    assert 0 < summary["ticks"] < 300
    assert any(e["kind"] == "process_lost" and e["node"] == "ground" for e in events)
    assert (out / "recording.rrd").exists()


def test_bad_scenario_fails_before_any_process(tmp_path) -> None:
    bad = variant(tmp_path, "bad", fov_half_angle_deg=190.0)
    out = tmp_path / "never"
    proc = fdir("run", str(bad), "--out", str(out))
    assert proc.returncode == 2
    line = proc.stderr.strip().splitlines()[-1]
    assert "sensor.fov_half_angle_deg" in line and len(proc.stderr.strip().splitlines()) == 1
    assert not (out / "parts").exists()
