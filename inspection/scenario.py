"""The scenario file: TOML in, validated frozen dataclasses out (docs/scenario.md is the reference).

One scenario file drives the launcher, every process and the in-process tests. It is read with
``tomllib`` and validated completely before anything starts; any problem raises one
:class:`ScenarioError` whose message is a single line naming the dotted key, the bad value and
what is allowed, e.g. ``sensor.fov_half_angle_deg = 190.0: must be in (0, 90)``.

Units: the file uses degrees (``*_deg``) and kilometres (``orbit.altitude_km``) where humans
think in them; inside, everything is SI with radians, and every field name carries its unit
(``fov_half_angle_rad``, ``altitude_m``). Fault magnitudes are stored in SI as well (the
pointing-actuator magnitude is written in degrees and stored in radians), see
:data:`NOMINAL_MAGNITUDE` and :data:`MAGNITUDE_UNIT`.

Who sees what: only the sim reads the fault plan. Agents and the ground receive
:meth:`Scenario.public` (the same scenario with ``faults=()``), so no truth label can leak into
onboard or ground software.

Shipping: :func:`scenario_to_dict` gives a JSON-able dict of the *resolved* scenario (SI units,
PROs resolved, mesh path absolute, ``inf`` written as the string ``"inf"``);
:func:`scenario_from_dict` is its exact inverse.

Pure: standard library plus :mod:`inspection.orbits` (``Pro``, mean motion, period and
``default_pros``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final, Literal, get_args

from inspection.orbits import Pro, mean_motion_rad_s, orbital_period_s

__all__ = [
    "DYNAMICS",
    "FAULT_TYPES",
    "GROUND_POSITIONS",
    "IMPORTANCE_MODELS",
    "MAGNITUDE_UNIT",
    "NOMINAL_MAGNITUDE",
    "SCHEMA_VERSION",
    "THRESHOLD_RULES",
    "AgentsConfig",
    "CommsConfig",
    "FaultSpec",
    "FdirConfig",
    "OrbitConfig",
    "Scenario",
    "ScenarioError",
    "SensorConfig",
    "TargetConfig",
    "TimeConfig",
    "load_scenario",
    "parse_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
]

Dynamics = Literal["hcw", "two_body", "j2"]
FaultType = Literal[
    "orbit_actuator",
    "pointing_actuator",
    "inspection_sensor",
    "nav_sensor",
    "spurious_report",
    "transmitter_loss",
]
ThresholdRule = Literal["robust", "paper"]

DYNAMICS: Final[tuple[str, ...]] = get_args(Dynamics)
"""Allowed ``orbit.dynamics`` (truth propagation only; agents and ground predict with HCW)."""

FAULT_TYPES: Final[tuple[str, ...]] = get_args(FaultType)
"""Allowed ``faults[].type``."""

THRESHOLD_RULES: Final[tuple[str, ...]] = get_args(ThresholdRule)
"""Allowed ``fdir.threshold_rule``."""

GROUND_POSITIONS: Final[tuple[str, ...]] = ("target",)
"""Allowed ``comms.ground_position`` (the ground antenna is co-located with the target)."""

IMPORTANCE_MODELS: Final[tuple[str, ...]] = ("uniform",)
"""Allowed ``target.importance`` (POI importance ``phi(s)``; uniform means 1 everywhere)."""

BUILTIN_MESHES: Final[tuple[str, ...]] = ("builtin:satellite",)
"""Mesh names that need no file."""

SCHEMA_VERSION: Final[int] = 1
"""Version of the :func:`scenario_to_dict` layout."""

NOMINAL_MAGNITUDE: Final[Mapping[str, float]] = MappingProxyType(
    {
        "orbit_actuator": 0.05,  # m/s, 1-sigma of one random velocity impulse every 60 s
        "pointing_actuator": math.radians(15.0),  # rad (15 deg in the file), 1-sigma, per tick
        "inspection_sensor": 4.0,  # variance multiplier (a quarter of the information)
        "nav_sensor": 10.0,  # m, navigation position bias along a fixed random direction
        "spurious_report": 3.0,  # multiplier on the reported H_i increments
        "transmitter_loss": 0.0,  # no magnitude: nothing leaves the agent
    }
)
"""Nominal fault magnitude per type, in SI (the value used when a fault gives no magnitude)."""

MAGNITUDE_UNIT: Final[Mapping[str, str]] = MappingProxyType(
    {
        "orbit_actuator": "m/s",
        "pointing_actuator": "deg in the file, rad inside",
        "inspection_sensor": "variance multiplier",
        "nav_sensor": "m",
        "spurious_report": "multiplier on H_i increments",
        "transmitter_loss": "none (must be 0)",
    }
)
"""Unit of ``faults[].magnitude`` per type."""

_NAME_RE: Final = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
_SEED_MAX: Final[int] = 2**63 - 1
_TICK_TOL: Final[float] = 1e-9  # relative tolerance for "is a multiple of dt"
_MISSING: Final = object()


class ScenarioError(ValueError):
    """A scenario that cannot be run; the message is one line naming the key and the fix.

    Attributes:
        key: the dotted key at fault (``"sensor.fov_half_angle_deg"``, ``"faults[2].agent"``),
            or ``""`` for file-level problems (unreadable file, TOML syntax).
    """

    def __init__(self, message: str, *, key: str = "") -> None:
        super().__init__(" ".join(message.split()))
        self.key = key


# --------------------------------------------------------------------------------------------
# the dataclasses


@dataclass(frozen=True, kw_only=True)
class OrbitConfig:
    """The target's (chief's) circular orbit and the truth dynamics.

    Attributes:
        altitude_m: circular-orbit altitude above ``R_EARTH_M`` [m].
        inclination_rad: orbit inclination [rad].
        dynamics: truth propagation, ``"hcw" | "two_body" | "j2"``; agents and ground always
            predict with HCW.
    """

    altitude_m: float
    inclination_rad: float
    dynamics: Dynamics

    @property
    def mean_motion_rad_s(self) -> float:
        """Mean motion ``n`` of the chief orbit [rad/s] (500 km: 1.1068e-3)."""
        return mean_motion_rad_s(self.altitude_m)

    @property
    def period_s(self) -> float:
        """Orbital period ``2 pi / n`` [s] (500 km: 5677 s)."""
        return orbital_period_s(self.mean_motion_rad_s)


@dataclass(frozen=True, kw_only=True)
class TargetConfig:
    """The inspected spacecraft and its points of interest.

    Attributes:
        mesh: ``"builtin:satellite"`` or the absolute path of a mesh file trimesh can load.
        n_pois: number of POIs sampled evenly on the surface, >= 1.
        prior_variance: prior variance ``w`` of every POI (information starts at ``1/w``).
        importance: POI importance model; ``"uniform"`` (``phi = 1``).
    """

    mesh: str
    n_pois: int
    prior_variance: float
    importance: str


@dataclass(frozen=True, kw_only=True)
class SensorConfig:
    """Camera, navigation and attitude limits shared by every observer.

    Attributes:
        fov_half_angle_rad: half-angle of the cone field of view [rad], in (0, pi/2).
        max_range_m: maximum observation range [m].
        max_incidence_rad: maximum angle between POI normal and line of sight [rad], (0, pi/2].
        variance_coeff: ``k`` in ``sigma = k d^2`` per second of observation [1/(m^2 s)].
        nav_noise_m: 1-sigma noise of each agent's own position solution (per axis) [m].
        slew_rate_rad_s: attitude slew-rate limit [rad/s].
    """

    fov_half_angle_rad: float
    max_range_m: float
    max_incidence_rad: float
    variance_coeff: float
    nav_noise_m: float
    slew_rate_rad_s: float


@dataclass(frozen=True, kw_only=True)
class TimeConfig:
    """The simulation clock.

    The sim advances ``n_ticks`` steps of ``dt_s``; tick ``k`` is at ``t = k * dt_s`` and the run
    ends at ``n_ticks * dt_s <= duration_s``.

    Attributes:
        dt_s: tick length [s] (a whole number of nanoseconds).
        duration_s: run length [s] (the file may give ``duration_orbits`` instead).
    """

    dt_s: float
    duration_s: float

    @property
    def dt_ns(self) -> int:
        """Tick length in integer nanoseconds."""
        return round(self.dt_s * 1e9)

    @property
    def n_ticks(self) -> int:
        """Number of ticks in the run, ``floor(duration_s / dt_s)``."""
        return math.floor(self.duration_s / self.dt_s + _TICK_TOL)

    def ticks(self, interval_s: float) -> int:
        """Whole number of ticks in ``interval_s`` (validated intervals are exact multiples)."""
        return round(interval_s / self.dt_s)


@dataclass(frozen=True, kw_only=True)
class CommsConfig:
    """The comm model applied by the comms proxy to every message.

    Attributes:
        radius_m: communication radius [m]; longer links are down (``inf``: never out of range).
        ground_position: where the ground antenna is; ``"target"`` (co-located, a relay).
        drop_probability: independent loss probability per message on an up link.
        burst_p_enter: Gilbert-Elliott P(good -> bad) per tick (bad drops everything).
        burst_p_exit: Gilbert-Elliott P(bad -> good) per tick.
        latency_s: delivery latency [s], a multiple of ``time.dt_s``.
        latency_ticks: ``latency_s / time.dt_s`` (derived, kept consistent by :class:`Scenario`).
    """

    radius_m: float
    ground_position: str
    drop_probability: float
    burst_p_enter: float
    burst_p_exit: float
    latency_s: float
    latency_ticks: int


@dataclass(frozen=True, kw_only=True)
class FdirConfig:
    """Reporting, consensus and detection parameters.

    Attributes:
        report_interval_s: every agent reports its cumulative ``H_i`` this often [s].
        consensus_interval_s: information-sharing epoch among agents in range [s].
        epsilon_rad: half-angle of the pointing neighbourhood sampled for the threshold [rad].
        threshold_samples: pointing samples drawn in that neighbourhood per window.
        persistence: consecutive windows over threshold before an alarm.
        threshold_rule: ``"paper"`` (the paper's minimal non-zero sampled deviation, as is) or
            ``"robust"`` (default: the project's improved rule, see docs/scenario.md).
        global_threshold: the paper's ``Delta H_threshold`` for the global check
            ``integral(H - H_nom) dt >= Delta H_threshold * t`` [units of H].
        report_interval_ticks: ``report_interval_s / time.dt_s`` (derived).
        consensus_interval_ticks: ``consensus_interval_s / time.dt_s`` (derived).
    """

    report_interval_s: float
    consensus_interval_s: float
    epsilon_rad: float
    threshold_samples: int
    persistence: int
    threshold_rule: ThresholdRule
    global_threshold: float
    report_interval_ticks: int
    consensus_interval_ticks: int


@dataclass(frozen=True, kw_only=True)
class AgentsConfig:
    """The observers: numbered ``0 .. count-1``, each on its assigned PRO.

    Attributes:
        count: number of agents, >= 1.
        pros: one :class:`inspection.orbits.Pro` per agent, in id order (always resolved: from
            the file's ``[[agents.pro]]`` tables or from ``inspection.orbits.default_pros``).
    """

    count: int
    pros: tuple[Pro, ...]


@dataclass(frozen=True, kw_only=True)
class FaultSpec:
    """One planned fault (a truth label; only the sim sees these).

    Attributes:
        agent: faulty agent id.
        type: one of :data:`FAULT_TYPES`.
        start_s: sim time at which the fault starts acting [s], ``0 <= start_s < duration``.
        duration_s: how long it acts [s]; ``inf`` (the default) means to the end of the run.
        magnitude: size of the fault in SI (see :data:`MAGNITUDE_UNIT`).
    """

    agent: int
    type: FaultType
    start_s: float
    duration_s: float
    magnitude: float

    @property
    def end_s(self) -> float:
        """Time at which the fault stops acting [s] (``inf`` for a permanent fault)."""
        return self.start_s + self.duration_s

    def active_at(self, t_s: float) -> bool:
        """True while the fault acts at ``t_s`` (start inclusive, end exclusive)."""
        return self.start_s <= t_s < self.end_s


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A complete, validated scenario.

    Attributes:
        name: short identifier (letters, digits, ``.``, ``_``, ``-``; at most 64 characters).
        seed: root of every random stream (``numpy.random.SeedSequence(seed)``), 0 <= seed < 2**63.
        orbit, target, sensor, time, comms, fdir, agents: the sections.
        faults: the fault plan (empty in :meth:`public`).
    """

    name: str
    seed: int
    orbit: OrbitConfig
    target: TargetConfig
    sensor: SensorConfig
    time: TimeConfig
    comms: CommsConfig
    fdir: FdirConfig
    agents: AgentsConfig
    faults: tuple[FaultSpec, ...]

    def __post_init__(self) -> None:
        """Check the cross-section invariants (catches ``dataclasses.replace`` slips)."""
        t = self.time
        derived = (
            ("comms.latency_ticks", self.comms.latency_ticks, self.comms.latency_s),
            (
                "fdir.report_interval_ticks",
                self.fdir.report_interval_ticks,
                self.fdir.report_interval_s,
            ),
            (
                "fdir.consensus_interval_ticks",
                self.fdir.consensus_interval_ticks,
                self.fdir.consensus_interval_s,
            ),
        )
        for key, ticks, seconds in derived:
            if not _is_multiple(seconds, t.dt_s) or ticks != t.ticks(seconds):
                raise ScenarioError(
                    f"{key} = {ticks!r}: must equal {key.removesuffix('_ticks')}_s / time.dt_s "
                    f"({seconds!r} / {t.dt_s!r}), a whole number",
                    key=key,
                )
        if len(self.agents.pros) != self.agents.count:
            raise ScenarioError(
                f"agents.pros = [{len(self.agents.pros)} PROs]: must hold exactly "
                f"agents.count = {self.agents.count}",
                key="agents.pros",
            )
        for i, fault in enumerate(self.faults):
            if not 0 <= fault.agent < self.agents.count:
                raise ScenarioError(
                    f"faults[{i}].agent = {fault.agent!r}: must be an agent id in "
                    f"0..{self.agents.count - 1}",
                    key=f"faults[{i}].agent",
                )

    @property
    def n_agents(self) -> int:
        """Number of agents (``agents.count``)."""
        return self.agents.count

    def public(self) -> Scenario:
        """The scenario without its fault plan: what agents and the ground receive."""
        return dataclasses.replace(self, faults=())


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


def _is_multiple(value_s: float, dt_s: float) -> bool:
    """True if ``value_s`` is a whole number (>= 0) of ``dt_s`` steps, to rounding error."""
    ratio = value_s / dt_s
    return math.isfinite(ratio) and abs(ratio - round(ratio)) <= _TICK_TOL * max(1.0, ratio)


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    """``in (0, 90)`` / ``> 0`` / ``>= 0`` (to follow "must be")."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return ""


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
                    f"{key}: unknown key; allowed in {path or 'the top level'}: "
                    + ", ".join(allowed),
                    key=key,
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
)
_ORBIT_KEYS: Final = ("altitude_km", "inclination_deg", "dynamics")
_TARGET_KEYS: Final = ("mesh", "n_pois", "prior_variance", "importance")
_SENSOR_KEYS: Final = (
    "fov_half_angle_deg",
    "max_range_m",
    "max_incidence_deg",
    "variance_coeff",
    "nav_noise_m",
    "slew_rate_deg_s",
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
)
_AGENTS_KEYS: Final = ("count", "pro")
_PRO_KEYS: Final = ("rho_x_m", "rho_y_m", "rho_z_m", "alpha_deg", "beta_deg")
_FAULT_KEYS: Final = ("agent", "type", "start_s", "duration_s", "magnitude")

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
    )


def _parse_sensor(t: _Table) -> SensorConfig:
    """``[sensor]``."""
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
    )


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
        threshold_rule=t.choice("threshold_rule", THRESHOLD_RULES, default="robust"),  # type: ignore[arg-type]
        global_threshold=t.number(
            "global_threshold", default=GLOBAL_THRESHOLD_DEFAULT_FRACTION * h0, lo=0.0
        ),
        report_interval_ticks=report_ticks,
        consensus_interval_ticks=consensus_ticks,
    )


def _parse_agents(t: _Table) -> AgentsConfig:
    """``[agents]`` and its optional ``[[agents.pro]]`` tables."""
    count = t.integer("count", lo=1, hi=1000)
    tables = t.array_of_tables("pro", _PRO_KEYS)
    if tables is None:
        from inspection import orbits  # lazily: default_pros lives with the PRO geometry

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


_MAGNITUDE_FILE_UNIT: Final[Mapping[str, str]] = MappingProxyType(
    {
        "orbit_actuator": "m/s, 1-sigma impulse every 60 s",
        "pointing_actuator": "deg, 1-sigma",
        "inspection_sensor": "variance multiplier",
        "nav_sensor": "m",
        "spurious_report": "multiplier",
        "transmitter_loss": "no magnitude",
    }
)

_MAGNITUDE_RULES: Final[Mapping[str, tuple[dict[str, Any], Callable[[float], float]]]] = {
    "orbit_actuator": ({"lo": 0.0, "hi": 100.0}, float),
    "pointing_actuator": ({"lo": 0.0, "hi": 90.0, "hi_open": True}, math.radians),
    "inspection_sensor": ({"lo": 0.0, "lo_open": True, "hi": 1e6}, float),
    "nav_sensor": ({"lo": 0.0, "hi": 1e6}, float),
    "spurious_report": ({"lo": 0.0, "hi": 1e6}, float),
    "transmitter_loss": ({"lo": 0.0, "hi": 0.0}, float),
}
"""Per fault type: allowed magnitude range in file units, and the file -> SI conversion."""


def _parse_fault(t: _Table, agents: AgentsConfig, time: TimeConfig) -> FaultSpec:
    """One ``[[faults]]`` table."""
    agent = t.integer("agent")
    if not 0 <= agent < agents.count:
        raise t.fail("agent", agent, f"must be an agent id in 0..{agents.count - 1}")
    kind = t.choice("type", FAULT_TYPES)
    start_s = t.number("start_s", lo=0.0, hi=time.duration_s, hi_open=True)
    duration_s = t.number("duration_s", default=math.inf, lo=0.0, lo_open=True, allow_inf=True)
    bounds, to_si = _MAGNITUDE_RULES[kind]
    if "magnitude" in t.data:
        magnitude = to_si(
            t.number("magnitude", **bounds, unit=f"{kind}: {_MAGNITUDE_FILE_UNIT[kind]}")
        )
    else:
        magnitude = NOMINAL_MAGNITUDE[kind]
    return FaultSpec(
        agent=agent,
        type=kind,  # type: ignore[arg-type]
        start_s=start_s,
        duration_s=duration_s,
        magnitude=magnitude,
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
    sensor = _parse_sensor(top.table("sensor", _SENSOR_KEYS))
    time = _parse_time(top.table("time", _TIME_KEYS), orbit)
    comms = _parse_comms(top.table("comms", _COMMS_KEYS), time)
    fdir = _parse_fdir(top.table("fdir", _FDIR_KEYS), time, target)
    agents = _parse_agents(top.table("agents", _AGENTS_KEYS))
    fault_tables = top.array_of_tables("faults", _FAULT_KEYS) or []
    faults = tuple(_parse_fault(f, agents, time) for f in fault_tables)
    return Scenario(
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


def load_scenario(path: str | os.PathLike[str], *, seed: int | None = None) -> Scenario:
    """Read and validate a scenario file.

    Args:
        path: the TOML file; a relative ``target.mesh`` is resolved against its directory.
        seed: if given, overrides the file's ``seed`` (``fdir run --seed N``).

    Raises:
        ScenarioError: unreadable file, TOML syntax error or invalid content (one line).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read scenario file: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _toml_error(p, text, exc) from None
    scenario = parse_scenario(data, base_dir=p.resolve().parent)
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=_check_seed(seed, "seed (--seed)"))
    return scenario


# --------------------------------------------------------------------------------------------
# to / from a JSON-able dict (summary.json, shipping the resolved scenario)


def _to_plain(value: object) -> object:
    """Dataclasses -> dicts, tuples -> lists, ``inf`` -> ``"inf"``."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [_to_plain(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The resolved scenario as a JSON-able dict (SI units, ``inf`` as ``"inf"``).

    Layout: ``{"schema_version": 1, "name", "seed", "orbit": {...}, ..., "agents": {"count",
    "pros": [{...}]}, "faults": [{...}]}``, field names as in the dataclasses.
    :func:`scenario_from_dict` is the exact inverse.
    """
    out = _to_plain(scenario)
    assert isinstance(out, dict)
    return {"schema_version": SCHEMA_VERSION, **out}


_SECTIONS: Final[Mapping[str, type]] = MappingProxyType(
    {
        "orbit": OrbitConfig,
        "target": TargetConfig,
        "sensor": SensorConfig,
        "time": TimeConfig,
        "comms": CommsConfig,
        "fdir": FdirConfig,
    }
)


_CHOICES: Final[Mapping[str, tuple[str, ...]]] = MappingProxyType(
    {"Dynamics": DYNAMICS, "FaultType": FAULT_TYPES, "ThresholdRule": THRESHOLD_RULES}
)


def _plain_fields(cls: type, obj: object, path: str) -> dict[str, Any]:
    """Read the scalar fields of ``cls`` from ``obj`` (a dict from :func:`scenario_to_dict`)."""
    names = tuple(f.name for f in dataclasses.fields(cls))
    t = _Table(obj, path, names)
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        value = t.raw(f.name)
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        if kind in _CHOICES:
            out[f.name] = t.choice(f.name, _CHOICES[kind])
        elif kind == "int":
            out[f.name] = t.integer(f.name)
        elif kind == "float":
            if value == "inf":
                value = math.inf
            elif value == "-inf":
                value = -math.inf
            if not _is_number(value) or math.isnan(float(value)):
                raise t.fail(f.name, value, 'must be a number or "inf"')
            out[f.name] = float(value)
        else:
            if not isinstance(value, str):
                raise t.fail(f.name, value, "must be a string")
            out[f.name] = value
    return out


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Rebuild a :class:`Scenario` from :func:`scenario_to_dict` output (exact inverse).

    The dict is checked for structure (keys, types, schema version) and the cross-section
    invariants; value ranges were validated when the scenario was first parsed. The mesh path is
    not re-checked (a child process on another host may mount it elsewhere).

    Raises:
        ScenarioError: wrong layout or version.
    """
    top = _Table(data, "", ("schema_version", *_TOP_KEYS))
    version = top.raw("schema_version")
    if version != SCHEMA_VERSION:
        raise top.fail("schema_version", version, f"must be {SCHEMA_VERSION}")
    name = top.raw("name")
    if not isinstance(name, str):
        raise top.fail("name", name, "must be a string")
    sections = {key: cls(**_plain_fields(cls, top.raw(key), key)) for key, cls in _SECTIONS.items()}
    agents_t = _Table(top.raw("agents"), "agents", ("count", "pros"))
    pros_raw = agents_t.raw("pros")
    if not isinstance(pros_raw, list):
        raise agents_t.fail("pros", pros_raw, "must be a list of PRO objects")
    agents = AgentsConfig(
        count=agents_t.integer("count", lo=1),
        pros=tuple(
            Pro(**_plain_fields(Pro, p, f"agents.pros[{i}]")) for i, p in enumerate(pros_raw)
        ),
    )
    faults_raw = top.raw("faults")
    if not isinstance(faults_raw, list):
        raise top.fail("faults", faults_raw, "must be a list of fault objects")
    faults = tuple(
        FaultSpec(**_plain_fields(FaultSpec, f, f"faults[{i}]")) for i, f in enumerate(faults_raw)
    )
    return Scenario(
        name=name,
        seed=_check_seed(top.raw("seed")),
        agents=agents,
        faults=faults,
        **sections,
    )
