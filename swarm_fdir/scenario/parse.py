"""Reading a scenario file: TOML -> validated :class:`Scenario` (one-line errors naming the key)."""

from __future__ import annotations

import copy
import difflib
import math
import os
import re
import stat
import tomllib
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final

from swarm_fdir.inspection.orbits import Pro
from swarm_fdir.inspection.pointing import TARGET_SWITCH_RATIO_DEFAULT
from swarm_fdir.scenario.faults import FAULT_BY_NAME, FAULTS
from swarm_fdir.scenario.model import (
    _MISSING,
    _NAME_RE,
    _SEED_MAX,
    _TICK_TOL,
    BUILTIN_MESHES,
    CLAIM_PROOFS,
    DRIFT_TESTS,
    DYNAMICS,
    EVIDENCE,
    FAULT_TYPES,
    GROUND_POSITIONS,
    IMPORTANCE_MODELS,
    IMPROVED_TESTS,
    PLANNING_OBJECTIVES,
    PLANNING_PROS,
    PLANNING_STARTS,
    REPLAN_STARTS,
    THRESHOLD_RULES,
    UNSEEABLE_POI_POLICIES,
    AgentsConfig,
    CommsConfig,
    FaultSpec,
    FdirConfig,
    OrbitConfig,
    PlanningConfig,
    RecoveryConfig,
    Scenario,
    ScenarioError,
    SensorConfig,
    TargetConfig,
    TimeConfig,
    _is_multiple,
)

# --------------------------------------------------------------------------------------------
# reading helpers: one line per error, dotted keys


def _fmt(value: object) -> str:
    """One-line, bounded rendering of a value for an error message."""
    if isinstance(value, str):
        text = '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    elif isinstance(value, dict):
        text = "{" + ", ".join(str(k) for k in value) + "}"
    elif isinstance(value, list | tuple):
        text = f"[{len(value)} items]" if value and isinstance(value[0], dict) else repr(value)
    else:
        text = repr(value)
    text = text.encode("unicode_escape").decode("ascii")
    return text if len(text) <= 80 else text[:77] + "..."


def _is_number(value: object) -> bool:
    """True for an int or float that is not a bool."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    """``in (0, 90)`` / ``> 0`` / ``>= 0`` (to follow "must be")."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return ""


_MESSAGE_CHARS: Final = 300
"""An unknown key's message lists every allowed key if it stays this short, else the closest."""


def _allowed_hint(name: str, path: str, allowed: tuple[str, ...]) -> str:
    """The allowed keys of a table, or, for a long list, the closest ones (one short line)."""
    where = path or "the top level"
    listed = ", ".join(allowed)
    if len(f"{path}.{name}: unknown key; allowed in {where}: {listed}") < _MESSAGE_CHARS:
        return f"allowed in {where}: {listed}"
    close = difflib.get_close_matches(name, allowed, n=4, cutoff=0.5)
    near = f"did you mean {', '.join(close)}? " if close else ""
    return f"{near}{len(allowed)} keys allowed in {where} (docs/scenario.md)"


class _Table:
    """A TOML table being read: tracks its dotted path and rejects unknown keys up front."""

    def __init__(self, data: object, path: str, allowed: tuple[str, ...]) -> None:
        if not isinstance(data, Mapping):
            where = f" ([{path}])" if path and "[" not in path else ""
            raise ScenarioError(f"{path} = {_fmt(data)}: must be a table{where}", key=path)
        self.data: Mapping[str, object] = data
        self.path = path
        for k in data:
            if k not in allowed:
                key = self.key(str(k))
                raise ScenarioError(
                    f"{key}: unknown key; {_allowed_hint(str(k), path, allowed)}", key=key
                )

    def key(self, name: str) -> str:
        """Dotted key of ``name`` in this table."""
        return f"{self.path}.{name}" if self.path else name

    def raw(self, name: str, default: object = _MISSING) -> object:
        """The value of ``name``, ``default`` if absent, or a 'missing required key' error."""
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            raise ScenarioError(f"{self.key(name)}: missing required key", key=self.key(name))
        return default

    def fail(self, name: str, value: object, what: str) -> ScenarioError:
        """The one-line error for ``name = value``."""
        key = self.key(name)
        return ScenarioError(f"{key} = {_fmt(value)}: {what}", key=key)

    def number(
        self,
        name: str,
        *,
        default: float | object = _MISSING,
        lo: float | None = None,
        hi: float | None = None,
        lo_open: bool = False,
        hi_open: bool = False,
        allow_inf: bool = False,
        unit: str = "",
    ) -> float:
        """A finite (or, if allowed, ``+inf``) number within the given bounds, as float.

        ``unit`` (e.g. ``"deg"``) is appended to the error message in parentheses.
        """
        value = self.raw(name, default)
        rng = _range_text(lo, hi, lo_open, hi_open)
        suffix = f" ({unit})" if unit else ""
        if not _is_number(value):
            raise self.fail(name, value, f"must be a number {rng}{suffix}")
        x = float(value)  # type: ignore[arg-type]
        if math.isnan(x) or (math.isinf(x) and not (allow_inf and x > 0)):
            finite = "a finite number or inf" if allow_inf else "a finite number"
            raise self.fail(name, value, f"must be {finite} {rng}{suffix}")
        too_low = lo is not None and (x <= lo if lo_open else x < lo)
        too_high = hi is not None and (x >= hi if hi_open else x > hi)
        if too_low or too_high:
            raise self.fail(name, value, f"must be {rng}{suffix}")
        return x

    def integer(
        self,
        name: str,
        *,
        default: int | object = _MISSING,
        lo: int | None = None,
        hi: int | None = None,
    ) -> int:
        """An integer (not a bool, not a float) within ``[lo, hi]``."""
        value = self.raw(name, default)
        if lo is not None and hi is not None:
            rng = f"in {lo}..{hi}"
        elif lo is not None:
            rng = f">= {lo}"
        else:
            rng = f"<= {hi}" if hi is not None else ""
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, value, f"must be an integer {rng}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.fail(name, value, f"must be an integer {rng}")
        return value

    def choice(self, name: str, allowed: tuple[str, ...], *, default: object = _MISSING) -> str:
        """A string among ``allowed``."""
        value = self.raw(name, default)
        if not isinstance(value, str) or value not in allowed:
            raise self.fail(name, value, "must be one of " + " | ".join(f'"{a}"' for a in allowed))
        return value

    def string(self, name: str, *, default: object = _MISSING) -> str:
        """Any non-empty string."""
        value = self.raw(name, default)
        if not isinstance(value, str) or not value:
            raise self.fail(name, value, "must be a non-empty string")
        return value

    def table(self, name: str, allowed: tuple[str, ...]) -> _Table:
        """A required sub-table."""
        if name not in self.data:
            raise ScenarioError(
                f"{self.key(name)}: missing required section [{self.key(name)}]",
                key=self.key(name),
            )
        return _Table(self.data[name], self.key(name), allowed)

    def array_of_tables(self, name: str, allowed: tuple[str, ...]) -> list[_Table] | None:
        """An optional ``[[name]]`` array of tables (``None`` when absent)."""
        if name not in self.data:
            return None
        value = self.data[name]
        key = self.key(name)
        if not isinstance(value, list | tuple) or not all(isinstance(v, Mapping) for v in value):
            raise ScenarioError(
                f"{key} = {_fmt(value)}: must be an array of tables ([[{key}]])", key=key
            )
        return [_Table(v, f"{key}[{i}]", allowed) for i, v in enumerate(value)]


# --------------------------------------------------------------------------------------------
# parsing


_TOP_KEYS: Final = (
    "name",
    "seed",
    "orbit",
    "target",
    "sensor",
    "time",
    "comms",
    "fdir",
    "agents",
    "faults",
    "recovery",
    "planning",
)
_ORBIT_KEYS: Final = ("altitude_km", "inclination_deg", "dynamics")
_TARGET_KEYS: Final = ("mesh", "n_pois", "prior_variance", "importance", "unseeable_pois")
_SENSOR_KEYS: Final = (
    "fov_half_angle_deg",
    "max_range_m",
    "max_incidence_deg",
    "variance_coeff",
    "nav_noise_m",
    "slew_rate_deg_s",
    "attitude_noise_deg",
    "sigma_calibration_noise",
    "nav_gm_sigma_m",
    "nav_gm_tau_s",
    "target_switch_ratio",
    "actuation_latency_s",
)
_TIME_KEYS: Final = ("dt_s", "duration_s", "duration_orbits")
_COMMS_KEYS: Final = (
    "radius_m",
    "ground_position",
    "drop_probability",
    "burst_p_enter",
    "burst_p_exit",
    "latency_s",
)
_FDIR_KEYS: Final = (
    "report_interval_s",
    "consensus_interval_s",
    "epsilon_deg",
    "threshold_samples",
    "persistence",
    "threshold_rule",
    "global_threshold",
    "false_alarm_probability",
    "report_retries",
    "claim_proofs",
    "evidence",
    "drift_test",
    "improved_test",
)
_AGENTS_KEYS: Final = ("count", "pro")
_RECOVERY_KEYS: Final = (
    "enabled",
    "replan",
    "replan_lead_s",
    "replan_attempts",
    "replan_start",
    "check_passivation",
    "bias_windows",
    "avoid_collisions",
)
_PLANNING_KEYS: Final = (
    "pros",
    "horizon_s",
    "fuel_weight",
    "keep_out_m",
    "min_separation_m",
    "start",
    "start_offset_m",
    "plan_start_s",
    "transfer_orbits",
    "impulses",
    "candidates",
    "dv_magnitude_sigma",
    "dv_direction_sigma_deg",
    "margin_m",
    "completion_fraction",
    "station_keeping_s",
    "station_keeping_tolerance_m",
    "station_keeping_orbits",
    "station_keeping_impulses",
    "objective",
)
_PRO_KEYS: Final = ("rho_x_m", "rho_y_m", "rho_z_m", "alpha_deg", "beta_deg")
_FAULT_KEYS: Final = (
    "agent",
    "type",
    "start_s",
    "duration_s",
    "magnitude",
    "mode",
    "ramp_s",
    "colluding_with",
)

ATTITUDE_NOISE_DEFAULT_DEG: Final[float] = 0.01
"""Default ``sensor.attitude_noise_deg``: 36 arcsec 1-sigma per axis, a small-satellite star
tracker's cross-boresight knowledge after attitude estimation (typically 5-40 arcsec)."""

SIGMA_CALIBRATION_DEFAULT: Final[float] = 0.05
"""Default ``sensor.sigma_calibration_noise``: 5 % 1-sigma error of the camera's own variance
estimate (radiometric/flat-field calibration of a visible-band camera: 2-5 %)."""

REPORT_RETRIES_DEFAULT: Final[int] = 4
"""Default ``fdir.report_retries``: five tries per report window, so a window's report is lost
only if all five are (``p^5``: 3 % at a 50 % loss rate; docs/protocol.md, `report`)."""

FALSE_ALARM_DEFAULT: Final[float] = 1e-3
"""Default ``fdir.false_alarm_probability`` per healthy agent and report window."""

TABLE_KEYS: Final[Mapping[str, tuple[str, ...]]] = MappingProxyType(
    {
        "orbit": _ORBIT_KEYS,
        "target": _TARGET_KEYS,
        "sensor": _SENSOR_KEYS,
        "time": _TIME_KEYS,
        "comms": _COMMS_KEYS,
        "fdir": _FDIR_KEYS,
        "recovery": _RECOVERY_KEYS,
        "planning": _PLANNING_KEYS,
    }
)
"""The plain tables of a scenario file and their keys (``agents`` and ``faults`` have nested
tables of their own); the one list the campaign loader and the docs test use."""

GLOBAL_THRESHOLD_DEFAULT_FRACTION: Final[float] = 0.01
"""Default ``fdir.global_threshold`` as a fraction of the initial cost ``H(0) = n_pois * w``."""


def _check_seed(value: object, key: str = "seed") -> int:
    """A seed for ``numpy.random.SeedSequence``: an integer in ``[0, 2**63)``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= _SEED_MAX:
        raise ScenarioError(f"{key} = {_fmt(value)}: must be an integer in [0, 2**63)", key=key)
    return value


def _parse_orbit(t: _Table) -> OrbitConfig:
    """``[orbit]``."""
    altitude_km = t.number("altitude_km", lo=100.0, hi=50000.0, lo_open=True)
    inclination_deg = t.number("inclination_deg", lo=0.0, hi=180.0)
    return OrbitConfig(
        altitude_m=altitude_km * 1000.0,
        inclination_rad=math.radians(inclination_deg),
        dynamics=t.choice("dynamics", DYNAMICS, default="j2"),  # type: ignore[arg-type]
    )


def _resolve_mesh(t: _Table, base_dir: Path) -> str:
    """``target.mesh``: a builtin name, or a readable file relative to ``base_dir``."""
    mesh = t.string("mesh")
    if mesh.startswith("builtin:"):
        if mesh not in BUILTIN_MESHES:
            raise t.fail(
                "mesh", mesh, "unknown builtin mesh; allowed: " + ", ".join(BUILTIN_MESHES)
            )
        return mesh
    path = Path(mesh).expanduser()
    if not path.is_absolute():
        path = base_dir / path
    path = path.resolve()
    if path.exists() and not path.is_file():
        raise t.fail("mesh", mesh, f"not a regular file ({path}: a directory, device or FIFO)")
    if not path.is_file():
        raise t.fail("mesh", mesh, f"no such mesh file ({path}); or use builtin:satellite")
    if not os.access(path, os.R_OK):
        raise t.fail("mesh", mesh, f"mesh file is not readable ({path})")
    return str(path)


def _parse_target(t: _Table, base_dir: Path) -> TargetConfig:
    """``[target]``."""
    return TargetConfig(
        mesh=_resolve_mesh(t, base_dir),
        n_pois=t.integer("n_pois", lo=1, hi=10_000_000),
        prior_variance=t.number("prior_variance", default=1.0, lo=0.0, lo_open=True),
        importance=t.choice("importance", IMPORTANCE_MODELS, default="uniform"),
        unseeable_pois=t.choice("unseeable_pois", UNSEEABLE_POI_POLICIES, default="exclude"),
    )


def _parse_sensor(t: _Table, time: TimeConfig) -> SensorConfig:
    """``[sensor]``."""
    latency_s, latency_ticks = _interval(t, "actuation_latency_s", time, default=0.0, zero_ok=True)
    return SensorConfig(
        fov_half_angle_rad=math.radians(
            t.number("fov_half_angle_deg", lo=0.0, hi=90.0, lo_open=True, hi_open=True)
        ),
        max_range_m=t.number("max_range_m", lo=0.0, lo_open=True),
        max_incidence_rad=math.radians(
            t.number("max_incidence_deg", lo=0.0, hi=90.0, lo_open=True)
        ),
        variance_coeff=t.number("variance_coeff", lo=0.0, lo_open=True),
        nav_noise_m=t.number("nav_noise_m", default=0.2, lo=0.0),
        slew_rate_rad_s=math.radians(
            t.number("slew_rate_deg_s", default=3.0, lo=0.0, hi=360.0, lo_open=True)
        ),
        attitude_noise_rad=math.radians(
            t.number("attitude_noise_deg", default=ATTITUDE_NOISE_DEFAULT_DEG, lo=0.0, hi=10.0)
        ),
        sigma_calibration_noise=t.number(
            "sigma_calibration_noise", default=SIGMA_CALIBRATION_DEFAULT, lo=0.0, hi=1.0
        ),
        nav_gm_sigma_m=t.number("nav_gm_sigma_m", default=0.0, lo=0.0, hi=1e4),
        nav_gm_tau_s=t.number("nav_gm_tau_s", default=600.0, lo=0.0, lo_open=True, hi=1e7),
        target_switch_ratio=t.number(
            "target_switch_ratio", default=TARGET_SWITCH_RATIO_DEFAULT, lo=1.0, hi=100.0
        ),
        actuation_latency_s=latency_s,
        actuation_latency_ticks=latency_ticks,
    )


MAX_TICKS = 1_000_000
"""Most ticks a run may have (the default scenario has a few thousand; at about a thousand
ticks a second this is a quarter-hour run, and its per-tick telemetry hundreds of MB)."""


def _parse_time(t: _Table, orbit: OrbitConfig) -> TimeConfig:
    """``[time]``; ``duration_orbits`` is converted with the orbit period."""
    dt_s = t.number("dt_s", lo=0.0, hi=3600.0, lo_open=True)
    dt_ns = dt_s * 1e9
    if dt_ns < 1.0 or abs(dt_ns - round(dt_ns)) > 1e-3:
        raise t.fail("dt_s", dt_s, "must be a whole number of nanoseconds (>= 1e-9)")
    has_s, has_orbits = "duration_s" in t.data, "duration_orbits" in t.data
    if has_s and has_orbits:
        raise t.fail(
            "duration_orbits",
            t.data["duration_orbits"],
            "give either time.duration_s or time.duration_orbits, not both",
        )
    if has_orbits:
        orbits = t.number("duration_orbits", lo=0.0, lo_open=True, hi=1000.0)
        duration_s = orbits * orbit.period_s
        name, shown = "duration_orbits", orbits
    elif has_s:
        duration_s = t.number("duration_s", lo=0.0, lo_open=True, hi=1e8)
        name, shown = "duration_s", duration_s
    else:
        raise ScenarioError(
            "time.duration_s: missing required key (give time.duration_s or time.duration_orbits)",
            key="time.duration_s",
        )
    if duration_s / dt_s < 1.0 - _TICK_TOL:
        raise t.fail(name, shown, f"the run must last at least one tick (time.dt_s = {dt_s:g})")
    if duration_s / dt_s > MAX_TICKS + _TICK_TOL:
        raise t.fail(
            "dt_s",
            dt_s,
            f"the run would have {duration_s / dt_s:.3g} ticks (> {MAX_TICKS:,}: every tick is "
            "a lockstep round of every node, so the run would not end in any useful time and its "
            "per-tick records would not fit in memory); raise time.dt_s or shorten the run",
        )
    return TimeConfig(dt_s=dt_s, duration_s=duration_s)


def _interval(
    t: _Table, name: str, time: TimeConfig, *, default: object = _MISSING, zero_ok: bool = False
) -> tuple[float, int]:
    """A time interval that is a whole number of ticks and not longer than the run."""
    value = t.number(name, default=default, lo=0.0, lo_open=not zero_ok, hi=time.duration_s)
    if not _is_multiple(value, time.dt_s):
        raise t.fail(name, value, f"must be a multiple of time.dt_s = {time.dt_s:g}")
    return value, time.ticks(value)


def _parse_comms(t: _Table, time: TimeConfig) -> CommsConfig:
    """``[comms]``."""
    latency_s, latency_ticks = _interval(t, "latency_s", time, default=0.0, zero_ok=True)
    return CommsConfig(
        radius_m=t.number("radius_m", lo=0.0, lo_open=True, allow_inf=True),
        ground_position=t.choice("ground_position", GROUND_POSITIONS, default="target"),
        drop_probability=t.number("drop_probability", default=0.0, lo=0.0, hi=1.0),
        burst_p_enter=t.number("burst_p_enter", default=0.0, lo=0.0, hi=1.0),
        burst_p_exit=t.number("burst_p_exit", default=1.0, lo=0.0, hi=1.0),
        latency_s=latency_s,
        latency_ticks=latency_ticks,
    )


def _parse_fdir(t: _Table, time: TimeConfig, target: TargetConfig) -> FdirConfig:
    """``[fdir]``."""
    report_s, report_ticks = _interval(t, "report_interval_s", time)
    retries = t.integer("report_retries", default=REPORT_RETRIES_DEFAULT, lo=0, hi=1000)
    consensus_s, consensus_ticks = _interval(t, "consensus_interval_s", time)
    h0 = target.n_pois * target.prior_variance
    return FdirConfig(
        report_interval_s=report_s,
        consensus_interval_s=consensus_s,
        epsilon_rad=math.radians(
            t.number("epsilon_deg", default=5.0, lo=0.0, hi=90.0, lo_open=True, hi_open=True)
        ),
        threshold_samples=t.integer("threshold_samples", default=10, lo=1, hi=100_000),
        persistence=t.integer("persistence", default=2, lo=1, hi=1_000_000),
        threshold_rule=t.choice("threshold_rule", THRESHOLD_RULES, default="calibrated"),  # type: ignore[arg-type]
        global_threshold=t.number(
            "global_threshold", default=GLOBAL_THRESHOLD_DEFAULT_FRACTION * h0, lo=0.0
        ),
        report_interval_ticks=report_ticks,
        consensus_interval_ticks=consensus_ticks,
        false_alarm_probability=t.number(
            "false_alarm_probability",
            default=FALSE_ALARM_DEFAULT,
            lo=0.0,
            hi=0.5,
            lo_open=True,
            hi_open=True,
        ),
        report_retries=retries,
        claim_proofs=t.choice("claim_proofs", CLAIM_PROOFS, default="geometry"),  # type: ignore[arg-type]
        evidence=t.choice("evidence", EVIDENCE, default="full"),  # type: ignore[arg-type]
        drift_test=t.choice("drift_test", DRIFT_TESTS, default="kinematic"),  # type: ignore[arg-type]
        improved_test=t.choice("improved_test", IMPROVED_TESTS, default="sequential"),  # type: ignore[arg-type]
    )


def _parse_planning(t: _Table, time: TimeConfig) -> PlanningConfig:
    """``[planning]`` (optional: the defaults fly the scenario's fixed PROs)."""
    d = PlanningConfig()
    pros = t.choice("pros", PLANNING_PROS, default=d.pros)
    # the plan's start must fall inside the run only where a plan is flown: a run shorter than
    # the default start with fixed PROs is valid (nothing is planned)
    end_s = time.duration_s if pros == "informative" or "plan_start_s" in t.data else None
    plan_start_s = t.number("plan_start_s", default=d.plan_start_s, lo=0.0, hi=end_s)
    if not _is_multiple(plan_start_s, time.dt_s):
        raise t.fail(
            "plan_start_s", plan_start_s, f"must be a multiple of time.dt_s = {time.dt_s:g}"
        )
    start = t.choice("start", PLANNING_STARTS, default=d.start)
    if pros == "assigned" and start != "on_pro":
        raise t.fail(
            "start",
            start,
            'with pros = "assigned" the swarm starts on its assigned PROs; drop the key, or '
            'use pros = "informative" to fly insertions from a deployment',
        )
    return PlanningConfig(
        pros=pros,
        horizon_s=t.number("horizon_s", default=d.horizon_s, lo=0.0),
        fuel_weight=t.number("fuel_weight", default=d.fuel_weight, lo=0.0),
        keep_out_m=t.number("keep_out_m", default=d.keep_out_m, lo=0.0),
        min_separation_m=t.number("min_separation_m", default=d.min_separation_m, lo=0.0),
        start=start,
        start_offset_m=t.number("start_offset_m", default=d.start_offset_m, lo=0.0, lo_open=True),
        plan_start_s=plan_start_s,
        transfer_orbits=t.number("transfer_orbits", default=d.transfer_orbits, lo=0.01, hi=10.0),
        n_impulses=t.integer("impulses", default=d.n_impulses, lo=2, hi=64),
        n_candidates=t.integer("candidates", default=d.n_candidates, lo=1, hi=10_000),
        dv_magnitude_sigma=t.number(
            "dv_magnitude_sigma", default=d.dv_magnitude_sigma, lo=0.0, hi=1.0
        ),
        dv_direction_sigma_rad=math.radians(
            t.number(
                "dv_direction_sigma_deg",
                default=math.degrees(d.dv_direction_sigma_rad),
                lo=0.0,
                hi=90.0,
            )
        ),
        margin_m=t.number("margin_m", default=d.margin_m, lo=0.0),
        completion_fraction=t.number(
            "completion_fraction", default=d.completion_fraction, lo=0.0, hi=1.0, lo_open=True
        ),
        station_keeping_s=_station_keeping_s(t, time, d.station_keeping_s),
        station_keeping_tolerance_m=t.number(
            "station_keeping_tolerance_m", default=d.station_keeping_tolerance_m, lo=0.0
        ),
        station_keeping_orbits=t.number(
            "station_keeping_orbits", default=d.station_keeping_orbits, lo=0.01, hi=0.45
        ),
        station_keeping_impulses=t.integer(
            "station_keeping_impulses", default=d.station_keeping_impulses, lo=2, hi=16
        ),
        objective=t.choice("objective", PLANNING_OBJECTIVES, default=d.objective),
    )


def _station_keeping_s(t: _Table, time: TimeConfig, default: float) -> float:
    """``station_keeping_s``: 0 (off) or a positive multiple of ``time.dt_s``."""
    value = t.number("station_keeping_s", default=default, lo=0.0)
    if not _is_multiple(value, time.dt_s):
        raise t.fail("station_keeping_s", value, f"must be a multiple of time.dt_s = {time.dt_s:g}")
    return value


def _parse_agents(t: _Table) -> AgentsConfig:
    """``[agents]`` and its optional ``[[agents.pro]]`` tables."""
    count = t.integer("count", lo=1, hi=1000)
    tables = t.array_of_tables("pro", _PRO_KEYS)
    if tables is None:
        from swarm_fdir.inspection import orbits  # lazily: default_pros lives with the PRO geometry

        return AgentsConfig(count=count, pros=tuple(orbits.default_pros(count)))
    if len(tables) != count:
        raise t.fail(
            "pro",
            t.data["pro"],
            f"must give exactly agents.count = {count} [[agents.pro]] tables (one per agent, "
            "in id order), or none",
        )
    pros = []
    for p in tables:
        rho = [p.number(k, lo=-1e6, hi=1e6) for k in ("rho_x_m", "rho_y_m", "rho_z_m")]
        alpha_deg = p.number("alpha_deg", lo=-360.0, hi=360.0)
        beta_deg = p.number("beta_deg", lo=-360.0, hi=360.0)
        if not any(rho):
            raise p.fail("rho_x_m", p.data["rho_x_m"], "the PRO sits on the target (all rho = 0)")
        pros.append(
            Pro(
                rho_x_m=rho[0],
                rho_y_m=rho[1],
                rho_z_m=rho[2],
                alpha_rad=math.radians(alpha_deg),
                beta_rad=math.radians(beta_deg),
            )
        )
    return AgentsConfig(count=count, pros=tuple(pros))


def _parse_fault(t: _Table, agents: AgentsConfig, time: TimeConfig) -> FaultSpec:
    """One ``[[faults]]`` table."""
    agent = t.integer("agent")
    if not 0 <= agent < agents.count:
        raise t.fail("agent", agent, f"must be an agent id in 0..{agents.count - 1}")
    kind = t.choice("type", FAULT_TYPES)
    start_s = t.number("start_s", lo=0.0, hi=time.duration_s, hi_open=True)
    duration_s = t.number("duration_s", default=math.inf, lo=0.0, lo_open=True, allow_inf=True)
    spec = FAULT_BY_NAME[kind]
    if "mode" in t.data and not spec.takes_mode:
        moded = " or ".join(k.name for k in FAULTS if k.takes_mode)
        raise t.fail("mode", t.data["mode"], f"allowed only for a {moded}, not {kind}")
    mode = spec.mode(t.choice("mode", spec.mode_names, default=spec.modes[0].name))
    if "magnitude" in t.data:
        magnitude = spec.to_si(
            t.number("magnitude", **spec.bounds(), unit=f"{kind}: {spec.file_unit}")
        )
    else:
        magnitude = mode.nominal_si
    ramp_s = t.number("ramp_s", default=0.0, lo=0.0, allow_inf=False)
    if ramp_s > 0.0 and not mode.ramps:
        raise t.fail("ramp_s", ramp_s, f"a {kind} (mode {mode.name}) has no magnitude to ramp")
    colluding_with = t.integer("colluding_with", default=-1, lo=-1, hi=agents.count - 1)
    if colluding_with >= 0 and kind != "spurious_report":
        raise t.fail("colluding_with", colluding_with, "allowed only for a spurious_report")
    if colluding_with == agent:
        raise t.fail("colluding_with", colluding_with, "an agent cannot collude with itself")
    return FaultSpec(
        agent=agent,
        type=kind,  # type: ignore[arg-type]
        start_s=start_s,
        duration_s=duration_s,
        magnitude=magnitude,
        mode=mode.name,  # type: ignore[arg-type]
        ramp_s=ramp_s,
        colluding_with=colluding_with,
    )


def _check_collusion(faults: tuple[FaultSpec, ...]) -> None:
    """Colluding liars come in pairs: each names the other, both lie alike (mode, magnitude)."""
    for i, f in enumerate(faults):
        if f.colluding_with < 0:
            continue
        partners = [
            g
            for g in faults
            if g.agent == f.colluding_with
            and g.type == "spurious_report"
            and g.colluding_with == f.agent
        ]
        if not partners:
            raise ScenarioError(
                f"faults[{i}].colluding_with = {f.colluding_with}: agent {f.colluding_with} needs "
                f"its own spurious_report with colluding_with = {f.agent}",
                key=f"faults[{i}].colluding_with",
            )
        g = partners[0]
        if (g.mode, g.magnitude) != (f.mode, f.magnitude):
            raise ScenarioError(
                f"faults[{i}].colluding_with = {f.colluding_with}: colluding liars tell the same "
                f"lie; give both the same mode and magnitude",
                key=f"faults[{i}].colluding_with",
            )


def parse_scenario(data: Mapping[str, Any], *, base_dir: Path) -> Scenario:
    """Validate a scenario already read from TOML into a :class:`Scenario`.

    Args:
        data: the document, as ``tomllib.load`` returns it.
        base_dir: directory that relative mesh paths are resolved against (the scenario file's).

    Raises:
        ScenarioError: on the first problem found (one line naming the dotted key).
    """
    top = _Table(data, "", _TOP_KEYS)
    name = top.raw("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise top.fail(
            "name",
            name,
            "must be 1-64 characters of letters, digits, '.', '_' or '-'"
            " starting with a letter or digit",
        )
    seed = _check_seed(top.raw("seed"))
    orbit = _parse_orbit(top.table("orbit", _ORBIT_KEYS))
    target = _parse_target(top.table("target", _TARGET_KEYS), Path(base_dir))
    time = _parse_time(top.table("time", _TIME_KEYS), orbit)
    sensor = _parse_sensor(top.table("sensor", _SENSOR_KEYS), time)
    comms = _parse_comms(top.table("comms", _COMMS_KEYS), time)
    fdir = _parse_fdir(top.table("fdir", _FDIR_KEYS), time, target)
    agents = _parse_agents(top.table("agents", _AGENTS_KEYS))
    recovery = _parse_recovery(_Table(top.raw("recovery", {}), "recovery", _RECOVERY_KEYS))
    fault_tables = top.array_of_tables("faults", _FAULT_KEYS) or []
    faults = tuple(_parse_fault(f, agents, time) for f in fault_tables)
    planning = _parse_planning(
        _Table(top.data.get("planning", {}), "planning", _PLANNING_KEYS), time
    )
    _check_collusion(faults)
    return Scenario(
        planning=planning,
        name=name,
        seed=seed,
        orbit=orbit,
        target=target,
        sensor=sensor,
        time=time,
        comms=comms,
        fdir=fdir,
        agents=agents,
        faults=faults,
        recovery=recovery,
    )


def _parse_recovery(t: _Table) -> RecoveryConfig:
    """The optional ``[recovery]`` table (docs/scenario.md)."""
    d = RecoveryConfig()
    flags = {}
    for name in ("enabled", "replan", "check_passivation", "avoid_collisions"):
        value = t.raw(name, getattr(d, name))
        if not isinstance(value, bool):
            raise t.fail(name, value, "must be true or false")
        flags[name] = value
    return RecoveryConfig(
        **flags,
        replan_lead_s=t.number("replan_lead_s", default=d.replan_lead_s, lo=0.0, lo_open=True),
        replan_attempts=t.integer("replan_attempts", default=d.replan_attempts, lo=0, hi=100),
        replan_start=t.choice("replan_start", REPLAN_STARTS, default=d.replan_start),
        bias_windows=t.integer("bias_windows", default=d.bias_windows, lo=1, hi=1000),
    )


_TOML_LOC_RE: Final = re.compile(r"\(at line (\d+), column \d+\)|\(at end of document\)")
_TOML_DECLARE_RE: Final = re.compile(r"Cannot declare \(([^)]*)\) twice")


def _toml_error(path: Path, text: str, exc: tomllib.TOMLDecodeError) -> ScenarioError:
    """Turn a ``TOMLDecodeError`` into one line, naming the duplicated key where possible."""
    msg = str(exc)
    declared = _TOML_DECLARE_RE.search(msg)
    loc = _TOML_LOC_RE.search(msg)
    lines = text.splitlines()
    lineno = int(loc.group(1)) if loc and loc.group(1) else len(lines)
    where = f"line {lineno}"
    if declared:
        parts = [p.strip().strip("'\"") for p in declared.group(1).split(",") if p.strip()]
        key = ".".join(parts)
        return ScenarioError(f"{path}: {key}: duplicate table or key ({where})", key=key)
    if msg.startswith("Cannot overwrite a value"):
        # the key is on the offending line; its table is the last header above it
        body = lines[lineno - 1] if 0 < lineno <= len(lines) else ""
        if loc and not loc.group(1):  # end of document: last non-empty line
            body = next((ln for ln in reversed(lines) if ln.strip()), "")
            lineno = len(lines) - [ln.strip() for ln in reversed(lines)].index(body.strip())
        table = ""
        for ln in reversed(lines[: max(lineno - 1, 0)]):
            header = re.match(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?", ln)
            if header:
                table = header.group(1)
                break
        name = body.split("=", 1)[0].strip()
        key = f"{table}.{name}" if table and name else name
        return ScenarioError(f"{path}: {key}: duplicate key (line {lineno})", key=key)
    return ScenarioError(f"{path}: invalid TOML: {msg}")


def set_dotted(doc: dict[str, Any], key: str, value: object) -> None:
    """Set ``doc["a"]["b"]["c"] = value`` for ``key = "a.b.c"`` (creating tables on the way)."""
    *path, leaf = key.split(".")
    table = doc
    for part in path:
        if not isinstance(table.get(part), dict):
            table[part] = {}  # the scenario check names what is missing or wrong
        table = table[part]
    table[leaf] = value
    if path == ["time"] and leaf in ("duration_s", "duration_orbits"):
        table.pop("duration_orbits" if leaf == "duration_s" else "duration_s", None)


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, object]) -> dict[str, Any]:
    """A deep copy of a scenario document with dotted ``overrides`` set, in file units
    (``{"comms.drop_probability": 0.3, "time.duration_s": 600.0}``); ``faults`` replaces the
    whole fault plan (a list of fault tables, ``[]`` for none)."""
    doc = copy.deepcopy(dict(data))
    for key, value in overrides.items():
        if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
            raise ScenarioError(f"override {key!r}: must be a dotted key such as comms.radius_m")
        set_dotted(doc, key, value)
    return doc


MAX_SCENARIO_BYTES = 4 * 2**20
"""Largest scenario file read (the shipped ones are a few kB)."""


def check_scenario_file(p: Path) -> None:
    """Raise ``ScenarioError`` unless ``p`` is a regular file of a scenario's size (checked
    before reading: ``/dev/zero`` would be read forever, a FIFO would block)."""
    try:
        info = p.stat()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read scenario file: {exc}") from None
    if not stat.S_ISREG(info.st_mode):
        raise ScenarioError(f"{p}: not a regular file (a directory, device or FIFO)")
    if info.st_size > MAX_SCENARIO_BYTES:
        raise ScenarioError(
            f"{p}: scenario file too large ({info.st_size} bytes > {MAX_SCENARIO_BYTES})"
        )


def read_scenario_document(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The raw document of a scenario file (TOML), before validation."""
    p = Path(path)
    check_scenario_file(p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read scenario file: {exc}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _toml_error(p, text, exc) from None
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise ScenarioError(
            f"{p}: arrays or inline tables nested too deeply (no scenario key nests more "
            "than a few levels)"
        ) from None
