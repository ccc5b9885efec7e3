"""Scenario file: shipped files load, the schema rejects bad input in one line, round trips."""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_fdir.inspection.orbits import Pro, default_pros
from swarm_fdir.scenario import (
    FAULT_TYPES,
    NOMINAL_MAGNITUDE,
    Scenario,
    ScenarioError,
    load_scenario,
    parse_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
SHIPPED = sorted(SCENARIOS.glob("*.toml"))
DEFAULT = SCENARIOS / "default.toml"
RADIUS_M = 150.0
DELETE = object()


def default_data() -> dict[str, Any]:
    """The default scenario document, as tomllib reads it."""
    with DEFAULT.open("rb") as f:
        return tomllib.load(f)


def with_fault(**overrides: Any) -> dict[str, Any]:
    """The default document plus one valid fault (fields overridable)."""
    data = default_data()
    fault = {"agent": 3, "type": "pointing_actuator", "start_s": 3000.0, "magnitude": 15.0}
    fault.update(overrides)
    data["faults"] = [fault]
    return data


def mutate(data: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """Set (or, with ``DELETE``, remove) the dotted ``path`` (``a.b[2].c``) in a copy of data."""
    data = copy.deepcopy(data)
    node: Any = data
    parts = path.split(".")
    for part in parts[:-1]:
        m = re.fullmatch(r"(\w+)\[(\d+)\]", part)
        node = node[m.group(1)][int(m.group(2))] if m else node.setdefault(part, {})
    last = parts[-1]
    m = re.fullmatch(r"(\w+)\[(\d+)\]", last)
    if m:
        node, last = node[m.group(1)], int(m.group(2))
    if value is DELETE:
        del node[last]
    else:
        node[last] = value
    return data


def parse(data: dict[str, Any]) -> Scenario:
    return parse_scenario(data, base_dir=SCENARIOS)


# ------------------------------------------------------------------------------------------
# shipped files


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_scenarios_load_and_round_trip(path: Path) -> None:
    s = load_scenario(path)
    stretched = path.stem.startswith("stretched")  # fewer observers on purpose (issue 34)
    assert s.agents.count == len(s.agents.pros) == (3 if stretched else 5)
    d = scenario_to_dict(s)
    text = json.dumps(d, allow_nan=False)  # strict JSON: inf is spelled "inf"
    assert scenario_from_dict(json.loads(text)) == s
    assert s.public().faults == ()
    assert s.public() == dataclasses.replace(s, faults=())


def test_shipped_set_is_complete() -> None:
    names = {p.stem for p in SHIPPED}
    assert {"default", "short", "paper_actuator_attack_1", "paper_actuator_attack_2"} <= names


def test_default_values_are_the_issue_example() -> None:
    s = load_scenario(DEFAULT)
    assert s.orbit.altitude_m == 500e3
    assert s.orbit.inclination_rad == pytest.approx(math.radians(45.0))
    assert s.orbit.dynamics == "j2"
    assert s.target.mesh == "builtin:satellite" and s.target.n_pois == 1000
    assert s.target.prior_variance == 1.0 and s.target.importance == "uniform"
    assert s.sensor.fov_half_angle_rad == pytest.approx(math.radians(10.0))
    assert s.sensor.max_range_m == 250.0
    assert s.sensor.max_incidence_rad == pytest.approx(math.radians(75.0))
    assert s.sensor.variance_coeff == 1e-4 and s.sensor.nav_noise_m == 0.2
    assert s.sensor.slew_rate_rad_s == pytest.approx(math.radians(3.0))
    assert s.time.dt_s == 1.0 and s.time.dt_ns == 1_000_000_000
    assert s.time.duration_s == pytest.approx(2 * s.orbit.period_s)
    assert s.orbit.period_s == pytest.approx(5677.0, abs=1.0)
    assert s.time.n_ticks == math.floor(2 * s.orbit.period_s)
    assert s.comms.radius_m == RADIUS_M and s.comms.ground_position == "target"
    assert (s.comms.drop_probability, s.comms.burst_p_enter, s.comms.burst_p_exit) == (0, 0, 1)
    assert s.comms.latency_s == 0.0 and s.comms.latency_ticks == 0
    assert s.fdir.report_interval_s == 60.0 and s.fdir.report_interval_ticks == 60
    assert s.fdir.consensus_interval_s == 300.0 and s.fdir.consensus_interval_ticks == 300
    assert s.fdir.epsilon_rad == pytest.approx(math.radians(5.0))
    assert (s.fdir.threshold_samples, s.fdir.persistence) == (10, 2)
    assert s.fdir.threshold_rule == "calibrated" and s.fdir.false_alarm_probability == 1e-3
    assert s.sensor.attitude_noise_rad == pytest.approx(math.radians(0.01))
    assert s.sensor.sigma_calibration_noise == 0.05
    assert s.fdir.global_threshold == pytest.approx(0.01 * 1000 * 1.0)
    assert s.faults == ()


def test_paper_attacks() -> None:
    a1 = load_scenario(SCENARIOS / "paper_actuator_attack_1.toml")
    (f1,) = a1.faults
    assert (f1.agent, f1.type, f1.magnitude) == (4, "orbit_actuator", 0.05)
    assert f1.start_s == pytest.approx(a1.time.duration_s / 3, abs=10.0)
    assert math.isinf(f1.duration_s) and math.isinf(f1.end_s)
    a2 = load_scenario(SCENARIOS / "paper_actuator_attack_2.toml")
    (f2,) = a2.faults
    assert (f2.agent, f2.type, f2.start_s) == (3, "pointing_actuator", 3000.0)
    assert f2.magnitude == pytest.approx(math.radians(15.0))
    assert not f2.active_at(2999.0) and f2.active_at(3000.0) and f2.active_at(1e9)
    base = load_scenario(DEFAULT)
    for a in (a1, a2):  # the attacks are the default plus a fault (and the calibrated rule,
        # which the default scenario does not use yet: docs/fdir.md)
        fdir = dataclasses.replace(a.fdir, threshold_rule=base.fdir.threshold_rule)
        assert dataclasses.replace(a.public(), name="default", fdir=fdir) == base


def test_short_scenario() -> None:
    s = load_scenario(SCENARIOS / "short.toml")
    assert s.time.n_ticks == 300 and s.target.n_pois == 200
    assert (s.fdir.report_interval_ticks, s.fdir.consensus_interval_ticks) == (30, 60)


# ------------------------------------------------------------------------------------------
# intermittent comms of the shipped PROs (HCW PRO formula, independent of inspection.orbits)


def pro_positions(pros: tuple[Pro, ...], n_rad_s: float, t_s: np.ndarray) -> np.ndarray:
    """(T, N, 3) LVLH positions: x = rx sin(nt+a), y = ry + 2 rx cos(nt+a), z = rz sin(nt+b)."""
    out = []
    for p in pros:
        th = n_rad_s * t_s + p.alpha_rad
        out.append(
            np.stack(
                [
                    p.rho_x_m * np.sin(th),
                    p.rho_y_m + 2 * p.rho_x_m * np.cos(th),
                    p.rho_z_m * np.sin(n_rad_s * t_s + p.beta_rad),
                ],
                axis=-1,
            )
        )
    return np.stack(out, axis=1)


def link_changes(dist_m: np.ndarray) -> tuple[int, int]:
    """(number of up->down, number of down->up) transitions of a link at ``RADIUS_M``."""
    up = dist_m <= RADIUS_M
    return int(np.sum(up[:-1] & ~up[1:])), int(np.sum(~up[:-1] & up[1:]))


def links(s: Scenario) -> tuple[dict[int, np.ndarray], dict[tuple[int, int], np.ndarray]]:
    """Distances over the run: agent-to-ground (antenna at the target) and agent-to-agent."""
    t = np.arange(s.time.n_ticks + 1) * s.time.dt_s
    pos = pro_positions(s.agents.pros, s.orbit.mean_motion_rad_s, t)
    ground = {i: np.linalg.norm(pos[:, i], axis=-1) for i in range(s.agents.count)}
    pairs = {
        (i, j): np.linalg.norm(pos[:, i] - pos[:, j], axis=-1)
        for i, j in itertools.combinations(range(s.agents.count), 2)
    }
    return ground, pairs


def test_default_scenario_has_intermittent_comms() -> None:
    s = load_scenario(DEFAULT)
    ground, pairs = links(s)
    for d in ground.values():  # always within sensor reach, never too close to the ~14 m target
        assert d.min() >= 40.0 and d.max() <= 220.0
        assert d[0] <= RADIUS_M - 10.0  # every agent starts in contact with the ground
    # ground links that go out and come back, with margin against HCW/J2 mismatch (a few m)
    crossing = [i for i, d in ground.items() if min(link_changes(d)) >= 1]
    assert len(crossing) >= 1
    for i in crossing:
        assert ground[i].max() >= RADIUS_M + 10.0 and ground[i].min() <= RADIUS_M - 10.0
    for i in set(ground) - set(crossing):
        assert ground[i].max() <= RADIUS_M - 10.0
    # several agent-to-agent links go down and come back
    flapping = [k for k, d in pairs.items() if min(link_changes(d)) >= 1]
    assert len(flapping) >= 3
    for k in flapping:
        assert pairs[k].max() >= RADIUS_M + 10.0 and pairs[k].min() <= RADIUS_M - 10.0
    assert min(d.min() for d in pairs.values()) >= 50.0  # no close approaches between agents
    # the figures quoted in scenarios/default.toml and the closing note
    assert crossing == [2, 3]
    assert link_changes(ground[2]) == (4, 4) and link_changes(ground[3]) == (2, 2)
    assert len(flapping) == 8


def test_short_scenario_has_comm_changes() -> None:
    ground, pairs = links(load_scenario(SCENARIOS / "short.toml"))
    assert any(sum(link_changes(d)) >= 1 for d in ground.values())
    assert sum(sum(link_changes(d)) >= 1 for d in pairs.values()) >= 2


# ------------------------------------------------------------------------------------------
# the schema: table-driven bad values

NAN, INF = float("nan"), float("inf")

BAD_CASES: list[tuple[str, Any, str | None]] = [
    # (dotted path, value or DELETE, expected key in the message if not the path itself)
    ("name", 5, None),
    ("name", "two words", None),
    ("seed", -1, None),
    ("seed", 1.5, None),
    ("seed", True, None),
    ("orbit", 5, None),
    ("orbit", DELETE, None),
    ("target", 5, None),
    ("sensor", "x", None),
    ("time", True, None),
    ("comms", 1.0, None),
    ("fdir", "on", None),
    ("agents", [1], None),
    ("orbit.altitude_km", "500", None),
    ("orbit.altitude_km", True, None),
    ("orbit.altitude_km", NAN, None),
    ("orbit.altitude_km", -5.0, None),
    ("orbit.altitude_km", DELETE, None),
    ("orbit.inclination_deg", 200.0, None),
    ("orbit.dynamics", "rk4", None),
    ("target.n_pois", 0, None),
    ("target.n_pois", 10.0, None),
    ("target.prior_variance", 0.0, None),
    ("target.importance", "gaussian", None),
    ("target.unseeable_pois", "drop", None),
    ("target.mesh", "no_such_mesh.stl", None),
    ("target.mesh", "builtin:cube", None),
    ("sensor.fov_half_angle_deg", 190.0, None),
    ("sensor.fov_half_angle_deg", 90.0, None),
    ("sensor.fov_half_angle_deg", 0.0, None),
    ("sensor.max_incidence_deg", 0.0, None),
    ("sensor.max_incidence_deg", 91.0, None),
    ("sensor.max_range_m", INF, None),
    ("sensor.max_range_m", DELETE, None),
    ("sensor.variance_coeff", -1e-4, None),
    ("sensor.nav_noise_m", -0.1, None),
    ("sensor.attitude_noise_deg", -1.0, None),
    ("sensor.attitude_noise_deg", 20.0, None),
    ("sensor.sigma_calibration_noise", -0.1, None),
    ("sensor.sigma_calibration_noise", 2.0, None),
    ("fdir.claim_proofs", "exact", None),
    ("fdir.evidence", "some", None),
    ("fdir.drift_test", "linear", None),
    ("fdir.improved_test", "cusum", None),
    ("sensor.nav_gm_sigma_m", -1.0, None),
    ("sensor.nav_gm_tau_s", 0.0, None),
    ("sensor.target_switch_ratio", 0.99, None),
    ("sensor.target_switch_ratio", "1.25", None),
    ("sensor.slew_rate_deg_s", 0.0, None),
    ("sensor.actuation_latency_s", 0.5, None),  # not a multiple of dt
    ("sensor.actuation_latency_s", -1.0, None),
    ("sensor.actuation_latency_s", 1e6, None),  # longer than the run
    ("sensor.fov_deg", 10.0, None),  # unknown key
    ("time.dt_s", 0.0, None),
    ("time.dt_s", -1.0, None),
    ("time.duration_orbits", -2.0, None),
    ("time.duration_orbits", INF, None),
    ("time.duration_orbits", DELETE, "time.duration_s"),
    ("time.duration_s", 300.0, "time.duration_orbits"),  # both given
    ("comms.radius_m", 0.0, None),
    ("comms.drop_probability", 1.5, None),
    ("comms.burst_p_enter", -0.1, None),
    ("comms.burst_p_exit", NAN, None),
    ("comms.latency_s", 0.5, None),  # not a multiple of dt
    ("comms.latency_s", -1.0, None),
    ("comms.ground_position", "earth", None),
    ("fdir.report_interval_s", 0.0, None),
    ("fdir.report_interval_s", -60.0, None),
    ("fdir.report_interval_s", 60.5, None),
    ("fdir.report_interval_s", 1e6, None),  # longer than the run
    ("fdir.consensus_interval_s", 299.5, None),
    ("fdir.epsilon_deg", 0.0, None),
    ("fdir.threshold_samples", 0, None),
    ("fdir.persistence", 1.5, None),
    ("fdir.threshold_rule", "magic", None),
    ("fdir.false_alarm_probability", 0.0, None),
    ("fdir.false_alarm_probability", 0.6, None),
    ("fdir.report_retries", -1, None),
    ("fdir.report_retries", 1.5, None),
    ("fdir.global_threshold", -1.0, None),
    ("agents.count", 0, None),
    ("agents.count", "5", None),
    ("agents.pro[4]", DELETE, "agents.pro"),  # 4 tables for 5 agents
    ("agents.pro", {"rho_x_m": 1.0}, None),
    ("agents.pro[2].alpha_deg", NAN, None),
    ("agents.pro[2].beta_deg", DELETE, None),
    ("agents.pro[2].beta_deg", "90", None),
    ("agents.pro[1].rho_x_m", "x", None),
    ("agents.pro[1].rho_y_m", INF, None),
    ("agents.pro[1].rho_z_m", "20", None),
    ("agents.pro[0].rho_w_m", 1.0, None),  # unknown key
    ("extra_section", {}, None),  # unknown top-level key
    ("faults[0].agent", 7, None),
    ("faults[0].agent", -1, None),
    ("faults[0].agent", DELETE, None),
    ("faults[0].type", "cosmic_ray", None),
    ("faults[0].start_s", -1.0, None),
    ("faults[0].start_s", 1e6, None),  # beyond the run
    ("faults[0].duration_s", 0.0, None),
    ("faults[0].duration_s", NAN, None),
    ("faults[0].magnitude", 120.0, None),  # pointing error in deg, must be < 90
    ("faults[0].magnitude", INF, None),
    ("faults[0].severity", 1.0, None),  # unknown key
    ("faults[0].mode", "consistent", None),  # a mode on a pointing fault
    ("faults[0].mode", 3, None),
    ("faults[0].ramp_s", -1.0, None),
    ("faults[0].ramp_s", "inf", None),
    ("faults[0].colluding_with", 1, None),  # not a spurious report
    ("faults[0].colluding_with", 3, None),  # itself
    ("faults", {"agent": 1}, None),
    ("planning", 3, None),
    ("recovery", 3, None),
    ("recovery.enabled", 1, None),
    ("recovery.replan", "yes", None),
    ("recovery.check_passivation", 0, None),
    ("recovery.avoid_collisions", "yes", None),
    ("recovery.replan_lead_s", 0.0, None),
    ("recovery.replan_attempts", -1, None),
    ("recovery.bias_windows", 0, None),
    ("recovery.replan_start", "nav", None),
    ("planning.pros", "best", None),
    ("planning.horizon_s", -1.0, None),
    ("planning.fuel_weight", -0.1, None),
    ("planning.keep_out_m", "10", None),
    ("planning.min_separation_m", NAN, None),
    ("planning.start", "orbit", None),
    ("planning.start_offset_m", 0.0, None),
    ("planning.plan_start_s", 0.5, None),  # not a multiple of dt
    ("planning.plan_start_s", 1e7, None),  # beyond the run
    ("planning.transfer_orbits", 0.0, None),
    ("planning.impulses", 1, None),
    ("planning.candidates", 0, None),
    ("planning.dv_magnitude_sigma", 2.0, None),
    ("planning.dv_direction_sigma_deg", 91.0, None),
    ("planning.completion_fraction", 0.0, None),
    ("planning.objective", "fastest", None),
    ("planning.margin_m", -1.0, None),
    ("planning.station_keeping", 1, None),  # unknown key
    ("planning.station_keeping_s", -1.0, None),
    ("planning.station_keeping_s", 0.5, None),  # not a multiple of dt
    ("planning.station_keeping_tolerance_m", -0.1, None),
    ("planning.station_keeping_orbits", 0.5, None),  # half an orbit: singular
    ("planning.station_keeping_impulses", 1, None),
]


@pytest.mark.parametrize(
    ("path", "value", "key"),
    BAD_CASES,
    ids=[f"{p}={'DELETE' if v is DELETE else v!r}" for p, v, _ in BAD_CASES],
)
def test_bad_value_rejected_in_one_line_naming_the_key(path: str, value: Any, key: str) -> None:
    data = mutate(with_fault(), path, value)
    with pytest.raises(ScenarioError) as info:
        parse(data)
    msg = str(info.value)
    expected = key or path
    assert "\n" not in msg and len(msg) < 300
    assert msg.startswith(expected), msg
    assert info.value.key == expected
    assert isinstance(info.value, ValueError)


def test_error_message_format() -> None:
    with pytest.raises(ScenarioError) as info:
        parse(mutate(default_data(), "sensor.fov_half_angle_deg", 190.0))
    assert str(info.value) == "sensor.fov_half_angle_deg = 190.0: must be in (0, 90)"


def test_unknown_key_lists_allowed_keys() -> None:
    with pytest.raises(ScenarioError) as info:
        parse(mutate(default_data(), "sensor.fov_deg", 10.0))
    msg = str(info.value)
    assert msg.startswith("sensor.fov_deg: unknown key")
    for allowed in ("fov_half_angle_deg", "max_range_m", "slew_rate_deg_s"):
        assert allowed in msg


def test_missing_section_named() -> None:
    with pytest.raises(ScenarioError, match=r"^fdir: missing required section \[fdir\]$"):
        parse(mutate(default_data(), "fdir", DELETE))


@pytest.mark.parametrize("kind", FAULT_TYPES)
def test_fault_types_accept_their_nominal_magnitude(kind: str) -> None:
    data = with_fault(type=kind)
    del data["faults"][0]["magnitude"]
    (fault,) = parse(data).faults
    assert fault.magnitude == NOMINAL_MAGNITUDE[kind]
    assert math.isinf(fault.duration_s)


def test_fault_magnitudes_in_file_units() -> None:
    assert parse(with_fault(magnitude=15.0)).faults[0].magnitude == pytest.approx(math.radians(15))
    f = parse(with_fault(type="nav_sensor", magnitude=10.0, duration_s=600.0)).faults[0]
    assert (f.magnitude, f.end_s) == (10.0, 3600.0)
    with pytest.raises(ScenarioError, match=r"^faults\[0\]\.magnitude = 1\.0"):
        parse(with_fault(type="transmitter_loss", magnitude=1.0))
    assert NOMINAL_MAGNITUDE["pointing_actuator"] == pytest.approx(math.radians(15.0))
    assert set(NOMINAL_MAGNITUDE) == set(FAULT_TYPES)


# ------------------------------------------------------------------------------------------
# resolution: defaults, durations, mesh paths, seed


def test_defaults_for_optional_keys() -> None:
    data = default_data()
    for path in (
        "orbit.dynamics",
        "sensor.nav_noise_m",
        "comms.latency_s",
        "fdir.persistence",
        "fdir.threshold_rule",
        "target.importance",
        "agents.pro",
    ):
        data = mutate(data, path, DELETE)
    s = parse(data)
    assert s.orbit.dynamics == "j2" and s.sensor.nav_noise_m == 0.2
    assert s.comms.latency_ticks == 0 and s.fdir.persistence == 2
    assert s.fdir.threshold_rule == "calibrated" and s.target.importance == "uniform"
    assert s.fdir.false_alarm_probability == 1e-3 and s.sensor.sigma_calibration_noise == 0.05
    assert s.target.unseeable_pois == "exclude"
    assert s.agents.pros == tuple(default_pros(5))


def test_duration_s_and_paper_rule() -> None:
    data = mutate(default_data(), "time.duration_orbits", DELETE)
    data = mutate(data, "time.duration_s", 600.0)
    data = mutate(data, "fdir.threshold_rule", "paper")
    data = mutate(data, "comms.radius_m", INF)
    data = mutate(data, "comms.latency_s", 2)
    s = parse(data)
    assert (s.time.duration_s, s.time.n_ticks, s.fdir.threshold_rule) == (600.0, 600, "paper")
    assert math.isinf(s.comms.radius_m) and s.comms.latency_ticks == 2
    assert scenario_from_dict(json.loads(json.dumps(scenario_to_dict(s)))) == s


def test_fractional_dt() -> None:
    data = mutate(default_data(), "time.dt_s", 0.1)
    data = mutate(data, "fdir.report_interval_s", 0.3)
    s = parse(data)
    assert s.time.dt_ns == 100_000_000 and s.fdir.report_interval_ticks == 3


def test_mesh_path_relative_to_scenario_file(tmp_path: Path) -> None:
    (tmp_path / "meshes").mkdir()
    mesh = tmp_path / "meshes" / "target.stl"
    mesh.write_bytes(b"solid x\nendsolid x\n")  # content is not checked here
    text = DEFAULT.read_text().replace('"builtin:satellite"', '"meshes/target.stl"')
    (tmp_path / "s.toml").write_text(text)
    s = load_scenario(tmp_path / "s.toml")
    assert s.target.mesh == str(mesh.resolve())
    mesh.unlink()
    with pytest.raises(ScenarioError, match=r"^target\.mesh = \"meshes/target\.stl\": no such"):
        load_scenario(tmp_path / "s.toml")


def test_seed_override() -> None:
    assert load_scenario(DEFAULT).seed == 7
    s = load_scenario(DEFAULT, seed=123)
    assert s.seed == 123 and dataclasses.replace(s, seed=7) == load_scenario(DEFAULT)
    with pytest.raises(ScenarioError, match=r"^seed \(--seed\) = -3"):
        load_scenario(DEFAULT, seed=-3)


def test_public_strips_faults_only() -> None:
    s = load_scenario(SCENARIOS / "paper_actuator_attack_2.toml")
    assert len(s.faults) == 1
    p = s.public()
    assert p.faults == () and dataclasses.replace(p, faults=s.faults) == s


def test_inconsistent_replace_is_caught() -> None:
    s = load_scenario(DEFAULT)
    with pytest.raises(ScenarioError, match=r"^comms\.latency_ticks"):
        dataclasses.replace(s, comms=dataclasses.replace(s.comms, latency_s=2.0))
    bad_fault = dataclasses.replace(parse(with_fault()).faults[0], agent=9)
    with pytest.raises(ScenarioError, match=r"^faults\[0\]\.agent"):
        dataclasses.replace(s, faults=(bad_fault,))


# ------------------------------------------------------------------------------------------
# file-level errors


def test_duplicate_table_and_key(tmp_path: Path) -> None:
    text = DEFAULT.read_text()
    dup_table = tmp_path / "dup_table.toml"
    dup_table.write_text(text + "\n[orbit]\naltitude_km = 600.0\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(dup_table)
    assert info.value.key == "orbit" and "duplicate" in str(info.value)
    dup_key = tmp_path / "dup_key.toml"
    dup_key.write_text(
        text.replace("max_range_m = 250.0", "max_range_m = 250.0\nmax_range_m = 1.0")
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(dup_key)
    assert info.value.key == "sensor.max_range_m" and "\n" not in str(info.value)


def test_unreadable_and_invalid_files(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match="invalid TOML") as info:
        load_scenario(bad)
    assert "\n" not in str(info.value)


def test_from_dict_rejects_wrong_layout() -> None:
    d = scenario_to_dict(load_scenario(DEFAULT))
    with pytest.raises(ScenarioError, match="^schema_version"):
        scenario_from_dict({**d, "schema_version": 99})
    with pytest.raises(ScenarioError, match=r"^sensor\.fov_half_angle_deg: unknown key"):
        scenario_from_dict({**d, "sensor": {**d["sensor"], "fov_half_angle_deg": 10.0}})
    with pytest.raises(ScenarioError, match=r"^orbit\.dynamics"):
        scenario_from_dict({**d, "orbit": {**d["orbit"], "dynamics": "rk4"}})


# ------------------------------------------------------------------------------------------
# property: the FOV bound is exactly (0, 90) deg, and accepted values round trip


@settings(max_examples=60, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, width=64))
def test_fov_bound_property(fov_deg: float) -> None:
    data = mutate(default_data(), "sensor.fov_half_angle_deg", fov_deg)
    if 0.0 < fov_deg < 90.0:
        s = parse(data)
        assert s.sensor.fov_half_angle_rad == math.radians(fov_deg)
        assert scenario_from_dict(json.loads(json.dumps(scenario_to_dict(s)))) == s
    else:
        with pytest.raises(ScenarioError) as info:
            parse(data)
        assert info.value.key == "sensor.fov_half_angle_deg"
        assert "\n" not in str(info.value)


def _schema_keys() -> set[str]:
    """Every key the scenario schema accepts, dotted (``agents.pro.rho_x_m``, ``faults.agent``)."""
    import swarm_fdir.scenario.parse as sc

    sections = {
        "orbit": sc._ORBIT_KEYS,
        "target": sc._TARGET_KEYS,
        "sensor": sc._SENSOR_KEYS,
        "time": sc._TIME_KEYS,
        "comms": sc._COMMS_KEYS,
        "fdir": sc._FDIR_KEYS,
        "agents": sc._AGENTS_KEYS,
        "agents.pro": sc._PRO_KEYS,
        "faults": sc._FAULT_KEYS,
        "planning": sc._PLANNING_KEYS,
        "recovery": sc._RECOVERY_KEYS,
    }
    out = set(sc._TOP_KEYS)
    for section, names in sections.items():
        out |= {f"{section}.{name}" for name in names}
    return out


def test_every_schema_key_has_a_wrong_value_case() -> None:
    """The table above covers every key of the schema with at least one wrong value."""
    covered = {re.sub(r"\[\d+\]", "", p) for p, v, _ in BAD_CASES if v is not DELETE}
    assert _schema_keys() <= covered, sorted(_schema_keys() - covered)


@pytest.mark.parametrize(
    ("path", "value", "key"),
    [c for c in BAD_CASES if c[1] is not DELETE],
    ids=[f"{p}={v!r}" for p, v, _ in BAD_CASES if v is not DELETE],
)
def test_bad_value_message_names_value_and_what_is_allowed(path: str, value: Any, key) -> None:
    msg = str(pytest.raises(ScenarioError, parse, mutate(with_fault(), path, value)).value)
    allowed = ("must ", "allowed", "give either", "or use builtin:")
    assert any(word in msg for word in allowed), msg
    if "unknown key" not in msg and key is None:  # the value as the file spells it
        shown = msg.split(" = ", 1)[1].split(": ", 1)[0]
        assert shown in (json.dumps(value), str(value), repr(value)) or shown.startswith(
            ("{", "[")
        ), msg


BAD_FILES = [
    ("mesh missing", {"mesh": "nothere.stl"}, None, 'target.mesh = "nothere.stl"'),
    ("mesh garbage", {"mesh": "garbage.stl"}, "not a mesh\n", "garbage.stl"),
    ("mesh empty", {"mesh": "empty.stl"}, "", "empty.stl"),
    ("mesh is a directory", {"mesh": "dir.stl"}, "DIR", "dir.stl"),
    ("out under a file", {}, None, "--out"),
    ("out on /proc", {}, None, "--out /proc"),
]


@pytest.mark.parametrize("command", ["run", "agent"])
@pytest.mark.parametrize(
    ("case", "target", "content", "needle"), BAD_FILES, ids=[c[0] for c in BAD_FILES]
)
def test_bad_files_exit_2_before_any_process(
    tmp_path: Path, monkeypatch, capsys, command: str, case: str, target, content, needle: str
) -> None:
    """Missing / unreadable mesh, unwritable output directory: one line, exit 2, nothing started."""
    import subprocess

    from swarm_fdir.app import cli

    text = (SCENARIOS / "short.toml").read_text()
    for key, value in target.items():
        text = re.sub(rf"(?m)^{key}\s*=.*$", f"{key} = {json.dumps(value)}", text)
        if content == "DIR":
            (tmp_path / value).mkdir()
        elif content is not None:
            (tmp_path / value).write_text(content)
    scenario = tmp_path / "s.toml"
    scenario.write_text(text)
    (tmp_path / "afile").write_text("x")
    out = {"out under a file": tmp_path / "afile" / "run", "out on /proc": Path("/proc/fdir-run")}
    out_dir = out.get(case, tmp_path / "run")

    def no_process(*args, **kw):
        raise AssertionError("a process was started")

    monkeypatch.setattr(subprocess, "Popen", no_process)
    argv = ["run", str(scenario)] if command == "run" else ["agent", "--id", "0"]
    argv += ["--scenario", str(scenario)] if command == "agent" else []
    argv += ["--out", str(out_dir)]
    argv += ["--run-id", "r", "--connect", "tcp/127.0.0.1:1"] if command == "agent" else []
    with pytest.raises(SystemExit) as exit_info:
        raise SystemExit(cli.main(argv))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and err[0].startswith("fdir: "), err
    assert not (out_dir / "parts").exists()


def test_spurious_report_mode() -> None:
    """``faults[].mode``: ``scaled`` by default, ``consistent`` for a spurious report, else an error."""
    plain = parse(with_fault(type="spurious_report", magnitude=3.0))
    assert plain.faults[0].mode == "scaled"
    liar = parse(with_fault(type="spurious_report", magnitude=3.0, mode="consistent"))
    assert liar.faults[0].mode == "consistent"
    assert scenario_from_dict(scenario_to_dict(liar)).faults[0].mode == "consistent"
    with pytest.raises(ScenarioError, match=r"^faults\[0\]\.mode = \"honest\": must be one of"):
        parse(with_fault(type="spurious_report", magnitude=3.0, mode="honest"))


def test_a_run_shorter_than_the_default_plan_start_is_valid_with_fixed_pros() -> None:
    """The plan's start is bounded by the run only where a plan is flown (``pros`` informative,
    or the key given): a 60 s run with fixed PROs parses, with informative PROs it is refused."""
    short = mutate(with_fault(), "time.duration_orbits", DELETE)
    short = mutate(short, "time.duration_s", 60.0)
    short = mutate(short, "fdir.consensus_interval_s", 30.0)
    short = mutate(short, "fdir.report_interval_s", 10.0)
    short = mutate(short, "faults", [])
    scenario = parse(short)
    assert scenario.planning.pros == "fixed"
    informative = mutate(short, "planning.pros", "informative")
    with pytest.raises(ScenarioError) as info:
        parse(informative)
    assert info.value.key == "planning.plan_start_s"
