"""The coast test (``ground.features.coast_innovation``, docs/fdir.md "The coast test"): the
velocity deviation from the plan carried by HCW across a report window, analytic cases, its
limit against the noise model, and the drop sweep's false alarm it removes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_fdir.ground.features import coast_innovation
from swarm_fdir.ground.thresholds import (
    chi3_upper,
    coast_innovation_threshold_mps,
    j2_differential_mps,
)
from swarm_fdir.inspection.orbits import hcw_stm, mean_motion_rad_s

N = mean_motion_rad_s(500e3)
DT = 1.0


@pytest.mark.parametrize("span_s", [60.0, 600.0, 2400.0])
def test_a_deviation_that_coasts_by_hcw_has_no_innovation(span_s: float) -> None:
    """Any deviation the HCW model carries exactly -- an along-track drift, a cross-track
    oscillation, an energy mismatch -- leaves nothing, however long the window."""
    dev_a = np.array([0.7, -2.0, 0.4, 1e-3, -4e-4, 2e-4])
    dev_b = hcw_stm(N, span_s) @ dev_a
    assert coast_innovation((0, dev_a), (round(span_s / DT), dev_b), DT, N) < 1e-15
    assert coast_innovation(None, (10, dev_b), DT, N) is None


def test_an_impulse_in_the_window_is_its_delta_v_carried_to_the_end() -> None:
    dev_a = np.array([0.3, 1.0, -0.2, 2e-4, 1e-4, 0.0])
    dv = np.array([0.004, -0.003, 0.002])
    t_kick, span = 25.0, 60.0
    mid = hcw_stm(N, t_kick) @ dev_a + np.concatenate([np.zeros(3), dv])
    dev_b = hcw_stm(N, span - t_kick) @ mid
    want = np.linalg.norm(hcw_stm(N, span - t_kick)[3:, 3:] @ dv)
    assert coast_innovation((0, dev_a), (60, dev_b), DT, N) == pytest.approx(want, rel=1e-9)
    assert want == pytest.approx(np.linalg.norm(dv), rel=1e-2)  # short window: about |dv|


@pytest.mark.parametrize(("span_s", "gm_sigma_m"), [(60.0, 0.0), (600.0, 0.0), (120.0, 0.5)])
def test_the_limit_holds_its_false_alarm_probability_on_the_noise_model(
    span_s: float, gm_sigma_m: float
) -> None:
    """White navigation noise (``sigma`` in position, ``sigma n`` in velocity) and at most the
    Gauss-Markov ``sigma_g`` in position at both ends of a coasting window: the innovation
    exceeds the limit (without its model term) at most at the stated probability."""
    rng = np.random.default_rng(7)
    sigma, p, k = 0.2, 1e-2, 40_000
    limit = coast_innovation_threshold_mps(sigma, gm_sigma_m, N, span_s, p, 0.0)
    spread = np.array([math.hypot(sigma, gm_sigma_m)] * 3 + [sigma * N] * 3)
    true_a = np.array([0.5, -1.0, 0.2, 1e-4, 2e-4, -1e-4])
    true_b = hcw_stm(N, span_s) @ true_a
    ticks = round(span_s / DT)
    exceed = 0
    for noise_a, noise_b in zip(
        rng.normal(size=(k, 6)) * spread, rng.normal(size=(k, 6)) * spread, strict=True
    ):
        got = coast_innovation((0, true_a + noise_a), (ticks, true_b + noise_b), DT, N)
        exceed += got > limit
    assert exceed / k <= p  # a bound: the per-axis maximum of the covariance is used
    assert exceed / k >= p / 20  # and not a vacuous one
    assert limit > chi3_upper(p) * sigma * N  # at least the velocity noise's own


def test_the_j2_margin_grows_with_range_and_window() -> None:
    one = j2_differential_mps(N, 500e3, 100.0, 60.0)
    assert j2_differential_mps(N, 500e3, 200.0, 60.0) == pytest.approx(2 * one)
    assert j2_differential_mps(N, 500e3, 100.0, 600.0) == pytest.approx(10 * one)
    assert 1e-5 < one < 1e-3  # a 100 m, 60 s window: tens of micrometres per second


def _sweep_run(fault: str):
    """The published drop sweep's run of seed index 6 at 50 % loss (``fault``: a type, or
    ``none``): a 600 s report gap of agent 3 at 9,000-9,600 s."""
    from pathlib import Path

    from swarm_fdir.scenario import scenario_from_dict
    from swarm_fdir.studies.campaign import load_campaign

    root = Path(__file__).resolve().parents[1]
    c = load_campaign(root / "scenarios" / "campaigns" / "drop_sweep.toml")
    runs = [
        r
        for r in c.runs
        if r.scenario["comms"]["drop_probability"] == 0.5
        and [f["type"] for f in r.scenario["faults"]] == ([] if fault == "none" else [fault])
    ]
    return scenario_from_dict(runs[6].scenario)


@pytest.mark.gate
@pytest.mark.parametrize("fault", ["none", "orbit_actuator"])
def test_the_drop_sweeps_false_alarm_after_a_long_gap_is_gone(fault: str, tmp_path) -> None:
    """Before the coast test, healthy agent 3 of this run was typed ``orbit_actuator`` at
    9,870 s in all seven runs of its seed: after its 600 s report gap the straight-line trend
    no longer followed the J2 drift, the velocity test flagged every window and the trend,
    fitted only on unflagged ones, locked out. Its windows coast (HCW carries the deviation
    across the gap to 1 mm/s), so the trend follows them: no alarm on a healthy agent, and the
    orbit fault of agent 1 in the same run is still found and typed within 3 windows."""
    from tests.e2e_util import run_inprocess

    s = _sweep_run(fault)
    _, summary = run_inprocess(s, tmp_path / "run")
    alarmed = {a["id"]: [x["type"] for x in a["alarms"]] for a in summary["agents"] if a["alarms"]}
    if fault == "none":
        assert alarmed == {}
        return
    assert alarmed == {1: ["orbit_actuator"]}
    (alarm,) = summary["agents"][1]["alarms"]
    start = s.faults[0].start_s
    assert start <= alarm["t_s"] <= start + 3 * s.fdir.report_interval_s
