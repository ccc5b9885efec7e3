"""The viewer's per-agent panels: the test an alarm fired on against its own threshold over the
whole run, and a comms strip (messages sent / delivered / dropped per window over the agent's
links), read back from the recording of a short run (``ground.viz``, ``comms.viz``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.comms.viz import agent_link_totals
from swarm_fdir.ground.state import Window, window_statistics
from swarm_fdir.ground.viz import fired_tests
from swarm_fdir.wire import viz as paths
from swarm_fdir.wire.telemetry import WindowTest
from tests.e2e_util import SHORT, fdir, read_run

FAULTY = 1
ONSET_S = 60.0


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """short.toml, agent 1's pointing attacked from 60 s under 20 % random loss."""
    tmp = tmp_path_factory.mktemp("panels")
    text = SHORT.read_text().replace("drop_probability = 0.0", "drop_probability = 0.2")
    text += (
        f'\n[[faults]]\nagent = {FAULTY}\ntype = "pointing_actuator"\nstart_s = {ONSET_S}\n'
        "magnitude = 30.0\n"
    )
    (tmp / "f.toml").write_text(text)
    out = tmp / "run"
    result = fdir("run", str(tmp / "f.toml"), "--out", str(out), "--in-process", "--quiet")
    assert result.returncode == 0, result.stderr
    return out


def test_the_fired_test_is_drawn_against_its_threshold_from_the_runs_start(run_dir) -> None:
    from swarm_fdir.sim.viz import read_scalars

    _, summary = read_run(run_dir)
    alarm = summary["agents"][FAULTY]["alarms"][0]
    assert alarm["type"] == "pointing_actuator"
    series = read_scalars(run_dir / "recording.rrd", "/fdir/fired/**")
    base = f"/{paths.fired_entity(FAULTY)}/{WindowTest.POINTING.value}"
    t, err = series[f"{base}/statistic"]
    t_thr, thr = series[f"{base}/threshold"]
    # every window of the run, logged back from before the onset when the alarm named the test
    assert t[0] <= 30.0 + 1e-6 and t[-1] >= 270.0 and np.all(np.diff(t) > 0)
    thr_at = np.interp(t, t_thr, thr)
    before, after = t < ONSET_S, t > ONSET_S + 30.0
    assert np.all(err[before] < thr_at[before])  # healthy pointing under its threshold
    assert np.all(err[after] > thr_at[after])  # the 30 deg attack far above it
    assert np.all(np.isfinite(thr)) and np.all(thr > 0)
    # only agents whose alarm names a test with a window statistic have a fired-test panel
    alarmed = {
        i
        for i, a in enumerate(summary["agents"])
        if any(fired_tests(al["type"]) for al in a["alarms"])
    }
    drawn = {int(k.split("/")[3].split("-")[1]) for k in series}
    assert drawn == alarmed and FAULTY in drawn


def test_each_agent_has_a_comms_strip_per_report_window(run_dir) -> None:
    from swarm_fdir.sim.viz import read_scalars

    series = read_scalars(run_dir / "recording.rrd", "/links/**")
    n_agents = 5
    for i in range(n_agents):
        base = f"/{paths.comms_strip_entity(i)}"
        t, sent = series[f"{base}/sent"]
        _, delivered = series[f"{base}/delivered"]
        _, dropped = series[f"{base}/dropped"]
        _, out_of_range = series[f"{base}/out_of_range"]
        assert np.all(out_of_range <= dropped)
        assert np.allclose(
            np.diff(t)[:-1], 30.0
        )  # one sample per report window (the last: the end)
        assert sent.sum() > 0 and dropped.sum() > 0  # 20 % random loss
        assert np.all(delivered + dropped <= sent + 2 * n_agents)  # in flight across a window end
        # the strip sums to the per-link counters over every link to or from the agent
        name = f"agent-{i}"
        cum_delivered = sum(
            v[-1]
            for k, (_, v) in series.items()
            if k.startswith("/links/delivered/") and name in k.rsplit("/", 1)[1].split("_to_")
        )
        assert delivered.sum() == pytest.approx(cum_delivered)


def test_strip_totals_count_every_link_of_the_agent_once() -> None:
    counters = {
        "agent-0->ground": {
            "sent": 5,
            "delivered": 3,
            "dropped_range": 1,
            "dropped_random": 1,
            "dropped_burst": 0,
        },
        "ground->agent-0": {
            "sent": 2,
            "delivered": 2,
            "dropped_range": 0,
            "dropped_random": 0,
            "dropped_burst": 0,
        },
        "agent-0->agent-1": {
            "sent": 4,
            "delivered": 1,
            "dropped_range": 0,
            "dropped_random": 0,
            "dropped_burst": 3,
        },
    }
    totals = agent_link_totals(counters)
    assert totals["agent-0"] == {"sent": 11, "delivered": 6, "dropped": 5, "out_of_range": 1}
    assert totals["agent-1"] == {"sent": 4, "delivered": 1, "dropped": 3, "out_of_range": 0}
    assert "ground" not in totals


def test_window_statistics_follow_the_candidate_tests() -> None:
    features = {
        "pos_dev_m": 0.3,
        "pos_thr_m": 1.0,
        "vel_dev_mps": 1e-3,
        "vel_thr_mps": 2e-3,
        "pointing_err_rad": 0.4,
        "pointing_thr_rad": 0.1,
        "sensor_ratio": math.e**-2,
        "sensor_valid": 1.0,
        "sensor_log_thr": 0.5,
        "psi_ratio": 1.0,
        "psi_valid": 0.0,  # not valid: left out
        "range_claim_m": math.inf,  # no image: left out
        "range_floor_m": 20.0,
    }
    w = Window(
        t_ns=1, metric=0.1, threshold=math.inf, performance="", features=features, candidates=()
    )
    stats = {s.test: (s.statistic, s.threshold) for s in window_statistics(w)}
    assert set(stats) == {
        WindowTest.POSITION,
        WindowTest.VELOCITY,
        WindowTest.POINTING,
        WindowTest.SENSOR,
    }
    assert stats[WindowTest.SENSOR] == pytest.approx((2.0, 0.5))  # |log ratio|
    assert stats[WindowTest.POINTING] == (0.4, 0.1)
    assert fired_tests("pointing_actuator") == (WindowTest.POINTING,)
    assert fired_tests("orbit_actuator") == (WindowTest.VELOCITY, WindowTest.POSITION)
    assert fired_tests("unknown") == () and fired_tests("transmitter_loss") == ()


def test_each_window_test_is_a_column_pair_of_the_windows_table() -> None:
    from swarm_fdir.studies.tables import TESTS

    assert {(t.value, t.threshold_key) for t in WindowTest} <= set(TESTS)


def test_every_fault_type_has_its_window_tests_and_the_story_reads_the_same_table() -> None:
    from swarm_fdir.scenario.faults import FAULTS, Signature
    from swarm_fdir.studies.story import EXTRA_TESTS, FIRED_TEST, story_test
    from swarm_fdir.wire.telemetry import SIGNATURE_TESTS

    assert set(SIGNATURE_TESTS) == set(Signature)  # a new signature without a row fails here
    assert fired_tests("invalid_messages") == ()  # refused messages: no window statistic
    for kind in FAULTS:
        tests = SIGNATURE_TESTS[kind.signature]
        assert FIRED_TEST.get(kind.name) == (story_test(tests[0]) if tests else None)
        assert EXTRA_TESTS.get(kind.name, ()) == tuple(story_test(t) for t in tests[1:])
    assert FIRED_TEST["nav_sensor"][:2] == ("pos_dev_m", "pos_thr_m")
    assert story_test(WindowTest.RANGE)[:2] == ("range_floor_m", "range_claim_m")  # fires below
