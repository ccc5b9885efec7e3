"""The evidence switch (``fdir.evidence = "task"``) and the task-aware sequential test
(``ground.sequential``), issue 36."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarm_fdir.app.harness import run_in_process
from swarm_fdir.ground.ensemble import calibration_allowance, window_p_value
from swarm_fdir.ground.sequential import DRIFT, LIMIT, Cusum, tail_p_value
from swarm_fdir.ground.thresholds import z_upper
from swarm_fdir.scenario import FaultSpec, load_scenario
from tests.e2e_util import SHORT


def test_tail_p_value_is_conservative_and_never_zero() -> None:
    pool = sorted([0.1, 0.2, 0.3, 0.4])
    assert tail_p_value(pool, 0.05) == 1.0
    assert tail_p_value(pool, 0.3) == pytest.approx(3 / 5)
    assert tail_p_value(pool, 9.0) == pytest.approx(1 / 5)


def test_cusum_holds_on_uniform_p_values_and_crosses_on_small_ones() -> None:
    rng = np.random.default_rng(4)
    c = Cusum()
    assert not any(
        c.step(float(p), int(d))
        for p, d in zip(rng.uniform(size=20_000), rng.choice([-1, 1], size=20_000), strict=True)
    )
    c.reset()
    steps = [c.step(1 / 200, -1) for _ in range(10)]
    first = steps.index(True) + 1
    assert first == math.floor(LIMIT / (math.log(200) - DRIFT)) + 1
    assert not c.step(1 / 200, 1) or c.s[1] > LIMIT  # the other side starts from 0


def _alarms(fault: FaultSpec | None, evidence: str, tmp_path) -> list[tuple[int, str]]:
    s = load_scenario(SHORT, overrides={"fdir.evidence": evidence, "time.duration_s": 300.0})
    s = dataclasses.replace(s, faults=(fault,) if fault else ())
    r = run_in_process(s, tmp_path)
    det = r.cores["ground"].detector  # type: ignore[attr-defined]
    assert det.task_mode == (evidence == "task")
    return [(i, a["type"]) for i, st in enumerate(det.state) for a in st.alarms]


def test_task_evidence_still_proves_a_scaled_liar_from_h_and_shares_alone(tmp_path) -> None:
    liar = FaultSpec(
        agent=0, type="spurious_report", start_s=60.0, duration_s=math.inf, magnitude=3.0
    )
    assert _alarms(liar, "task", tmp_path / "a") == [(0, "spurious_report")]


def test_task_evidence_does_not_see_a_nav_bias_that_full_evidence_does(tmp_path) -> None:
    bias = FaultSpec(agent=0, type="nav_sensor", start_s=60.0, duration_s=math.inf, magnitude=10.0)
    assert _alarms(bias, "full", tmp_path / "a") == [(0, "nav_sensor")]
    assert _alarms(bias, "task", tmp_path / "b") == []


def test_window_p_value_allows_the_calibration_bias_and_rejects_lost_progress() -> None:
    members = np.array([1.0, 1.02, 0.98, 1.01, 0.99, 1.0, 1.03, 0.97])
    band = (1.0, 1.0)
    r, p = window_p_value(1.1, 1.0, members, band, allowance=0.2)
    mu = float(np.log(members).mean())  # < 0 here: beyond the nearer centre, the nominal
    assert mu < 0 and r == pytest.approx(math.log(1.1), abs=1e-12)
    assert p == 1.0  # inside the calibration dead zone
    r, p = window_p_value(0.25, 1.0, members, band, allowance=0.2)
    assert r < 0 and p < 1e-6
    # no progress where every member made some: that event's rank among K = 8 members, not a
    # proof (the model has no mass at 0); a member with none too: no evidence at all
    assert window_p_value(0.0, 1.0, members, band, allowance=0.2) == (-math.inf, 1.0 / 9.0)
    assert window_p_value(0.0, 1.0, np.r_[members[:7], 0.0], band, 0.2) == (0.0, 1.0)
    # inside the visibility band: the band's nearest point is the reference
    assert window_p_value(5.0, 1.0, members, (0.5, 6.0), allowance=0.0)[1] > 0.1
    # a wider ensemble gives a larger p for the same report
    wide = members**8
    assert (
        window_p_value(0.5, 1.0, wide, band, 0.2)[1]
        > window_p_value(0.5, 1.0, members, band, 0.2)[1]
    )


def test_a_report_between_the_shadow_and_the_ensembles_centre_is_no_evidence() -> None:
    """Either centre is a healthy outcome (held-out fault-free case 16524: a healthy agent at
    its shadow's prediction while every member predicted 2.4-2.9x, tightly): a report between
    them, or inside the band, gives ``r = 0, p = 1``; beyond either side, the distance from the
    nearer centre."""
    high = np.exp(1.0 + 0.01 * np.arange(-4, 4))  # members ~2.7x the shadow's prediction
    mu = float(np.log(high).mean())
    for dh in (1.0, 1.05, 2.0, math.exp(mu)):  # at the shadow, between, at the members' centre
        assert window_p_value(dh, 1.0, high, (1.0, 1.0), allowance=0.0) == (0.0, 1.0)
    assert window_p_value(1.5, 1.0, high, (0.5, 3.0), allowance=0.0) == (0.0, 1.0)  # in band
    r, p = window_p_value(0.5, 1.0, high, (1.0, 1.0), allowance=0.0)  # below both
    assert r == pytest.approx(math.log(0.5), abs=1e-12) and p < 1e-3
    r, p = window_p_value(8.0, 1.0, high, (1.0, 1.0), allowance=0.0)  # above both
    assert r == pytest.approx(math.log(8.0) - mu, abs=1e-12) and p < 1e-3
    # members below the shadow: the interval runs the other way
    low = 1.0 / high
    assert window_p_value(0.5, 1.0, low, (1.0, 1.0), allowance=0.0) == (0.0, 1.0)
    r, _ = window_p_value(0.2, 1.0, low, (1.0, 1.0), allowance=0.0)
    assert r == pytest.approx(math.log(0.2) + mu, abs=1e-12)
    r, _ = window_p_value(1.5, 1.0, low, (1.0, 1.0), allowance=0.0)
    assert r == pytest.approx(math.log(1.5), abs=1e-12)


def test_calibration_allowance_is_the_sensor_tests_per_run_budget() -> None:
    p = 1e-3 / 6
    assert calibration_allowance(0.05, p, 10.0) == pytest.approx(0.05 * z_upper(p / 20.0))
    assert calibration_allowance(0.0, p, 10.0) == 0.0


def _task_detector(fault: FaultSpec | None, tmp_path):
    s = load_scenario(SHORT, overrides={"fdir.evidence": "task", "time.duration_s": 300.0})
    s = dataclasses.replace(s, faults=(fault,) if fault else ())
    return run_in_process(s, tmp_path).cores["ground"].detector  # type: ignore[attr-defined]


def test_the_ensemble_detects_a_sensor_fault_in_the_first_windows_on_short(tmp_path) -> None:
    """Before the ensemble the task-aware test waited for the healthy pool (8 windows of every
    agent): on short.toml this x4 sensor fault at 60 s was not detected within 300 s (nor
    within 1200 s of the same scenario run longer); now its second anchored window alarms."""
    fault = FaultSpec(
        agent=0, type="inspection_sensor", start_s=60.0, duration_s=math.inf, magnitude=4.0
    )
    det = _task_detector(fault, tmp_path / "a")
    alarms = [(i, a["t_s"], a["type"]) for i, st in enumerate(det.state) for a in st.alarms]
    assert alarms == [(0, 151.0, "inspection_sensor")]
    faulty = [w.features for w in det.state[0].windows if w.t_ns / 1e9 > 60.0]
    # (1e-6 before the members drew their held targets: a wider spread, 1.0e-6 at 210 s now)
    assert all(f["ens_p"] < 1e-5 for f in faulty if f["anchored"] and f["ens_r"] < -1.0)
    assert math.isinf(det.state[0].windows[3].threshold)  # the pool's test is still unarmed


def test_the_ensemble_raises_nothing_on_healthy_agents_and_is_deterministic(tmp_path) -> None:
    runs = [_task_detector(None, tmp_path / name) for name in ("a", "b")]
    for det in runs:
        assert [a for st in det.state for a in st.alarms] == []
        p = [w.features["ens_p"] for st in det.state for w in st.windows if "ens_p" in w.features]
        assert len(p) >= 40 and min(p) > 1e-3
    a, b = (np.array(det.ensemble.cum) for det in runs)
    assert a.shape == (300, 8, 5) and np.array_equal(a, b)


def _ensemble_detectors(*comms: dict[str, float]):
    """Task-mode detectors of short.toml with these [comms] keys (one world: comms is not in it)."""
    from swarm_fdir.ground.fdir import build_detector
    from swarm_fdir.wire.worldcache import world_for

    out, world = [], None
    for keys in comms:
        overrides = {"fdir.evidence": "task", **{f"comms.{k}": v for k, v in keys.items()}}
        s = load_scenario(SHORT, overrides=overrides)
        world = world or world_for(s)
        out.append(build_detector(s, world))
    return out


def test_ensemble_members_fuse_a_neighbour_share_as_often_as_the_link_delivers_it() -> None:
    """A healthy agent fuses every neighbour share its radio receives (its pointing follows);
    the members draw that per share with the link model's delivery probability and the range
    gate, and the agent's own anchor drops what its shadow's map then holds."""
    det, lossy, bursty, silent = _ensemble_detectors(
        {"drop_probability": 0.0, "radius_m": math.inf},
        {"drop_probability": 0.5, "radius_m": math.inf},
        {"drop_probability": 0.5, "burst_p_enter": 0.01, "burst_p_exit": 0.09},
        {"drop_probability": 1.0},
    )
    ens, n, m = det.ensemble, det.n, det.shadow.m
    assert ens.delivery == 1.0 and lossy.ensemble.delivery == 0.5
    assert bursty.ensemble.delivery == pytest.approx(0.5 * 0.9)  # bad state 10 % of the time
    rows = np.full((n, m), 2.0)
    ens.note_share(1, 0, tuple(range(n)), rows)
    extra = ens.fused_extra  # (K, N, M): information above each member's shadow map
    assert np.all(extra[:, 1] == 0.0)  # the sender does not fuse its own share
    # every other agent, every member: the n - 1 rows not its own (its own row stays its own)
    assert np.allclose(extra[:, [0, 2, 3, 4]], 2.0 * (n - 1))
    for epoch in range(200):
        lossy.ensemble.note_share(1, 0, tuple(range(n)), rows * (1 + epoch))
    fused = [received.mean() for _, _, received, _ in lossy.ensemble.fused[0]]
    assert abs(np.mean(fused) - 0.5) < 0.05  # one try, half lost
    det.shadow.anchored_epochs[0].add(det.shadow.consensus_every)  # agent 0's next own share
    ens.note_share(0, det.shadow.consensus_every, tuple(range(n)), rows)
    assert ens.fused[0] == [] and np.all(ens.fused_extra[:, 0] == 0.0)
    silent.ensemble.note_share(1, 0, tuple(range(n)), rows)
    assert np.all(silent.ensemble.fused_extra == 0.0)


def test_ensemble_members_draw_the_gauss_markov_navigation_error() -> None:
    """With ``sensor.nav_gm_sigma_m > 0`` each member points from its own first-order
    Gauss-Markov navigation error (the sim's model): stationary at sigma, lag-one correlation
    ``exp(-dt / tau)``; without it nothing is drawn (the runs stay bit-identical)."""
    from swarm_fdir.ground.fdir import build_detector
    from swarm_fdir.wire.worldcache import world_for

    s = load_scenario(
        SHORT,
        overrides={
            "fdir.evidence": "task",
            "sensor.nav_gm_sigma_m": 0.5,
            "sensor.nav_gm_tau_s": 60.0,
        },
    )
    ens = build_detector(s, world_for(s)).ensemble
    a = math.exp(-s.time.dt_s / 60.0)
    assert ens.gm_a == pytest.approx(a)
    track = []
    for _ in range(400):  # the update ``step`` applies, alone
        ens.gm_m = ens.gm_a * ens.gm_m + ens.gm_drive_m * ens.rng.normal(size=ens.gm_m.shape)
        track.append(ens.gm_m.copy())
    x = np.array(track).reshape(400, -1)
    assert np.std(x) == pytest.approx(0.5, rel=0.1)
    lag = np.mean(x[1:] * x[:-1]) / np.mean(x * x)
    assert lag == pytest.approx(a, abs=0.03)
    off = load_scenario(SHORT, overrides={"fdir.evidence": "task"})
    quiet = build_detector(off, world_for(off)).ensemble
    assert quiet.gm_drive_m == 0.0 and not quiet.gm_m.any()


def _suite_case_task_gm(seed: int, tmp_path):
    """Suite case ``seed`` fault-free for one orbit, task evidence, the 0.5 m / 600 s
    Gauss-Markov navigation error (the held-out slices' healthy noise)."""
    from pathlib import Path

    from swarm_fdir.scenario import apply_overrides, parse_scenario
    from swarm_fdir.studies import suite

    doc = suite.scenario_doc(suite.case(seed, "none", duration_orbits=1.0))
    over = {"fdir.evidence": "task", "sensor.nav_gm_sigma_m": 0.5, "sensor.nav_gm_tau_s": 600.0}
    s = parse_scenario(apply_overrides(doc, over), base_dir=Path("."))
    return s, run_in_process(s, tmp_path).cores["ground"].detector  # type: ignore[attr-defined]


def test_members_aim_from_their_own_navigation_and_no_progress_is_not_a_proof(tmp_path) -> None:
    """Held-out fault-free case 2083 (4 agents, 5 s ticks, drop 0.2) raised four false alarms
    with task evidence and the Gauss-Markov error: agent 0's navigation error made an occluded,
    never-imaged POI (worth ~300 x a window's prediction) look visible, it aimed there and
    gained 0-0.1x the prediction for ten windows; the members, aiming from the plan's
    candidates, never did, and a window of no progress was a proof (p = 0). Now each member
    aims from its own navigation position's candidates and images from its own position's
    (``ShadowEnsemble._own_candidates``), and no progress is that event's rank among them."""
    s, det = _suite_case_task_gm(2083, tmp_path)
    assert [a for st in det.state for a in st.alarms] == []
    ens = det.ensemble
    assert ens.seen is not None and ens.seen.shape == (8, s.agents.count, ens.m)
    assert (ens.aimable != ens.seen).any()  # the navigation error moves some candidates
    # the zero-progress windows: the aim band from the prior (``spread_aim_from_prior``) now
    # reaches no progress there (its tail misaim misses the target at these ranges), so the
    # band explains them; before it each was that event's rank among the members (p = 1/9,
    # the rank rule itself is tested in the p-value test above)
    zero = [
        w.features
        for st in det.state
        for w in st.windows
        if w.features.get("dH", 1.0) <= 0.0 < w.features["dH_pred"] and "ens_p" in w.features
    ]
    assert zero and all(f["dH_lo"] <= 0.0 and f["ens_p"] == 1.0 for f in zero)


def _task_suite_detector(seed: int):  # noqa: ANN202
    """Fault-free suite case ``seed`` with task evidence and the Gauss-Markov error."""
    import tempfile
    from pathlib import Path

    from tests.e2e_util import GAUSS_MARKOV_NAV, suite_detector

    overrides = {**GAUSS_MARKOV_NAV, "fdir.evidence": "task"}
    s, det = suite_detector(seed, "none", Path(tempfile.mkdtemp()), overrides)
    assert det.task_mode and s.sensor.nav_gm_sigma_m > 0 and not s.faults
    return s, det


@pytest.mark.gate
def test_a_healthy_agent_at_its_shadows_prediction_while_the_members_predict_more() -> None:
    """Held-out fault-free case 16524 (6 agents, 2.5 s ticks): agent 5 gained 1.0-1.1x its
    shadow's prediction for eight windows while every member predicted ~2.7x (the old
    ``r = x - mu`` read lost progress at ``p = 3e-6``: a false alarm at 3,452 s), then 6.7x and
    8.6x with the members higher still (``H_m`` against the collapsed band: a second one at
    3,752 s). Both centres and the members' widened band explain it: quiet."""
    s, det = _task_suite_detector(16524)
    wins = [w.features for w in det.state[5].windows if 3240.0 <= w.t_ns / 1e9 <= 3760.0]
    between = [f for f in wins if f.get("ens_hi", 0.0) > 2.0 * f["dH_pred"] >= f["dH"]]
    assert len(between) >= 3 and all(f["ens_p"] == 1.0 for f in between)
    assert [st.alarms for st in det.state] == [[]] * s.agents.count


@pytest.mark.gate
def test_h_m_beyond_the_point_but_inside_the_band_types_nothing() -> None:
    """Held-out fault-free case 16572 (4 agents, 2 s ticks): agent 0 gained 1.8-3.0x its point
    prediction inside a visibility band reaching 7e5x (a first view); ``H_m`` above the
    threshold against the point alone, paired with the ensemble's side, typed two windows in a
    row ``spurious_report`` (a false alarm at 1,412 s). The typing now needs an exceedance
    beyond every healthy prediction: quiet."""
    s, det = _task_suite_detector(16572)
    wins = [w for w in det.state[0].windows if 1250.0 <= w.t_ns / 1e9 <= 1420.0]
    inside = [w for w in wins if w.metric > w.threshold >= w.features["band_metric"]]
    assert inside and not any(w.candidates for w in inside)
    assert [st.alarms for st in det.state] == [[]] * s.agents.count
