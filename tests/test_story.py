"""The story figure explains each decision: unarmed periods are not a threshold of 0, the test
that fired is drawn against its own threshold, persistence is counted, and each agent has its
comms strip (``studies.story``); the viewer draws no tau while the test is not armed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.studies.story import (
    delivery_class,
    exceedance_runs,
    in_range_drops,
    plot_story,
    ratio,
    unarmed_periods,
)
from tests.e2e_util import SHORT, fdir, read_run


def test_an_infinite_threshold_is_unarmed_not_zero() -> None:
    rows = [
        {"t_s": 30.0, "tau": math.inf},
        {"t_s": 60.0, "tau": math.inf},
        {"t_s": 90.0, "tau": 0.4},
    ]
    rows += [{"t_s": 120.0, "tau": None}, {"t_s": 150.0, "tau": 0.5}]
    assert unarmed_periods(rows) == [(0.0, 60.0), (90.0, 120.0)]
    assert ratio(0.8, math.inf) is None and ratio(0.8, 0.0) is None and ratio(None, 1.0) is None
    assert ratio(0.8, 0.4) == pytest.approx(2.0) and ratio(
        -0.3, 0.1, absolute=True
    ) == pytest.approx(3.0)


def test_persistence_counts_runs_and_delivery_is_classed() -> None:
    assert exceedance_runs([False, True, False, True, True, True]) == [0, 1, 0, 1, 2, 3]
    assert delivery_class(1.0, "delivered", 0.0, 1.0) == "first try"
    assert delivery_class(3.0, "delivered", 0.0, 1.0) == "retried"  # one round trip later
    assert delivery_class(61.0, "delivered", 0.0, 1.0) == "stored"  # re-sent back in range
    assert delivery_class(2.0, "late", 0.0, 1.0) == "late"


def test_drops_while_out_of_range_are_not_counted_as_losses() -> None:
    series = {
        "/links/dropped/agent-2_to_ground": (
            np.array([10.0, 20.0, 30.0, 40.0]),
            np.array([1.0, 1.0, 4.0, 5.0]),
        ),
        "/links/up/agent-2--ground": (np.array([0.0, 25.0, 35.0]), np.array([1.0, 0.0, 1.0])),
    }
    t, n = in_range_drops(series, 2)
    assert t.tolist() == [10.0, 40.0] and n.tolist() == [1.0, 1.0]  # the 3 at 30 s: out of range


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory):
    """short.toml, agent 1's pointing attacked from 60 s under 20 % loss, with its recording."""
    tmp = tmp_path_factory.mktemp("story")
    text = SHORT.read_text().replace("drop_probability = 0.0", "drop_probability = 0.2")
    text += (
        '\n[[faults]]\nagent = 1\ntype = "pointing_actuator"\nstart_s = 60.0\nmagnitude = 30.0\n'
    )
    (tmp / "f.toml").write_text(text)
    out = tmp / "run"
    result = fdir("run", str(tmp / "f.toml"), "--out", str(out), "--in-process", "--quiet")
    assert result.returncode == 0, result.stderr
    assert "RerunWarning" not in result.stderr  # the flagged shell on the alarm warns nothing
    return out


def test_the_report_tells_the_story_of_the_alarm(faulty_run) -> None:
    from swarm_fdir.sim.viz import read_scalars
    from swarm_fdir.studies.run_report import run_windows

    _, summary = read_run(faulty_run)
    assert summary["agents"][1]["alarms"][0]["type"] == "pointing_actuator"
    series = read_scalars(faulty_run / "recording.rrd")
    drawn = plot_story(series, summary, run_windows(faulty_run), faulty_run / "story.png")
    assert (faulty_run / "story.png").stat().st_size > 10_000
    # 300 s: the metric test is never armed -- one unarmed span from 0 to each agent's last
    # window, and no H_m / tau drawn (it was drawn as a threshold of 0)
    windows = run_windows(faulty_run)
    for i, row in enumerate(drawn):
        last = max(w["t_s"] for w in windows if w["agent"] == i and w["status"] == "delivered")
        assert row["unarmed"] == [(0.0, last)]
        assert "H_m / tau (metric test)" not in row["tests"]
    # the alarmed agent: the pointing test that fired, against its own threshold, persisting
    fired = drawn[1]["tests"]["pointing error / its threshold"]
    assert np.nanmax(fired["ratios"]) > 1.0 and fired["exceeding"] >= 2
    healthy = drawn[0]["tests"]
    assert "pointing error / its threshold" not in healthy  # only the test that fired is drawn
    # the viewer: no tau point while the test is not armed (it was drawn as 0)
    assert "/fdir/metric/agent-1/tau" not in series
    # and fdir report writes it as fault_signal.png
    result = fdir("report", str(faulty_run))
    assert result.returncode == 0, result.stderr
    assert (faulty_run / "report" / "fault_signal.png").is_file()
    assert "not armed" in (faulty_run / "report" / "index.html").read_text()
