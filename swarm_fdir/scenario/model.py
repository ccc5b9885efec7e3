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
import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Final, Literal, get_args

from swarm_fdir.inspection.orbits import Pro, mean_motion_rad_s, orbital_period_s
from swarm_fdir.scenario.faults import FAULTS, STUDIED

__all__ = [
    "DYNAMICS",
    "FAULT_TYPES",
    "STUDIED_FAULT_TYPES",
    "GROUND_POSITIONS",
    "IMPORTANCE_MODELS",
    "CLAIM_PROOFS",
    "EVIDENCE",
    "DRIFT_TESTS",
    "IMPROVED_TESTS",
    "FAULT_MODES",
    "LIAR_MODES",
    "UNSEEABLE_POI_POLICIES",
    "MAGNITUDE_UNIT",
    "NOMINAL_MAGNITUDE",
    "SCHEMA_VERSION",
    "THRESHOLD_RULES",
    "AgentsConfig",
    "CommsConfig",
    "FaultSpec",
    "FdirConfig",
    "RecoveryConfig",
    "OrbitConfig",
    "PLANNING_PROS",
    "REPLAN_STARTS",
    "PLANNING_OBJECTIVES",
    "PLANNING_STARTS",
    "PlanningConfig",
    "Scenario",
    "ScenarioError",
    "SensorConfig",
    "TargetConfig",
    "TimeConfig",
    "report_retry_offsets",
    "report_retry_ticks",
    "share_retry_ticks",
]

Dynamics = Literal["hcw", "two_body", "j2"]
FaultType = Literal[  # the names of scenario.faults.FAULTS (a test keeps them equal)
    "orbit_actuator",
    "pointing_actuator",
    "inspection_sensor",
    "nav_sensor",
    "spurious_report",
    "transmitter_loss",
    "invalid_messages",
]
ThresholdRule = Literal["calibrated", "robust", "paper"]
ClaimProofs = Literal["share", "geometry"]
Evidence = Literal["full", "task"]
DriftTest = Literal["trend", "kinematic"]
ImprovedTest = Literal["window", "sequential"]
LiarMode = Literal["scaled", "consistent"]
FaultModeName = Literal["scaled", "consistent", "counts", "bias", "stuck"]

DYNAMICS: Final[tuple[str, ...]] = get_args(Dynamics)
"""Allowed ``orbit.dynamics`` (truth propagation only; agents and ground predict with HCW)."""

FAULT_TYPES: Final[tuple[str, ...]] = tuple(k.name for k in FAULTS)
"""Allowed ``faults[].type``, in the registry's order (``scenario.faults``; ``FaultType`` is
its static mirror, checked equal by the tests)."""

STUDIED_FAULT_TYPES: Final[tuple[str, ...]] = tuple(k.name for k in STUDIED)
"""The types the studies' random suites and default grids draw (``FaultKind.studied``)."""

THRESHOLD_RULES: Final[tuple[str, ...]] = get_args(ThresholdRule)
"""Allowed ``fdir.threshold_rule``."""

EVIDENCE: Final[tuple[str, ...]] = get_args(Evidence)
"""Allowed ``fdir.evidence``: ``full`` (every report field, as before) or ``task`` (the ground
decides from what the paper's agents send: cumulative ``H_i`` and the consensus shares)."""

DRIFT_TESTS: Final[tuple[str, ...]] = get_args(DriftTest)
"""Allowed ``fdir.drift_test``: ``trend`` (the navigation position residual from its fitted
healthy trend only) or ``kinematic`` (a file's default: also the drift of the reported position
against the integral of the reported velocity, ``ground.features.kinematic_drift``: an
incipient navigation bias, which the trend absorbs)."""

IMPROVED_TESTS: Final[tuple[str, ...]] = get_args(ImprovedTest)
"""Allowed ``fdir.improved_test`` (full evidence): ``window`` (the single-window H test alone
decides that a window gained more than predicted) or ``sequential`` (a file's default: also a
CUSUM of the healthy pool's tail p-values on that side, ``FdirDetector._gain_sequential``: a liar
whose ``H_m`` stays in the pool's tail without crossing the threshold). Task evidence always runs
its own two-sided sequential test."""

CLAIM_PROOFS: Final[tuple[str, ...]] = get_args(ClaimProofs)
"""Allowed ``fdir.claim_proofs``: ``share`` (the exact share check only) or ``geometry`` (a
file's default: also the window's image cap and range-sum bounds from the pose, and the per-POI
information cap, ``ground.sharecheck``)."""

LIAR_MODES: Final[tuple[str, ...]] = get_args(LiarMode)
"""Allowed ``faults[].mode`` of a ``spurious_report``: ``scaled`` (only the reported ``H_i``
increments are multiplied) or ``consistent`` (the information the agent books -- its map, its
shares, its reported gains, ``H_i`` through its own ``psi`` -- is multiplied, with ranges booked
as if each image were taken at ``d / sqrt(magnitude)``, so every reported ratio stays healthy)."""

FAULT_MODES: Final[tuple[str, ...]] = get_args(FaultModeName)
"""Every ``faults[].mode`` of any type (each type allows its own, ``FaultKind.mode_names``):
``LIAR_MODES`` and ``counts`` for a spurious report, ``bias`` for an orbit actuator, ``stuck``
for a pointing actuator."""

GROUND_POSITIONS: Final[tuple[str, ...]] = ("target",)
"""Allowed ``comms.ground_position`` (the ground antenna is co-located with the target)."""

IMPORTANCE_MODELS: Final[tuple[str, ...]] = ("uniform",)
UNSEEABLE_POI_POLICIES: Final[tuple[str, ...]] = ("exclude", "keep")
"""``target.unseeable_pois``: POIs no camera position can see are left out of H, or kept."""
"""Allowed ``target.importance`` (POI importance ``phi(s)``; uniform means 1 everywhere)."""

BUILTIN_MESHES: Final[tuple[str, ...]] = ("builtin:satellite",)
"""Mesh names that need no file."""

SCHEMA_VERSION: Final[int] = 1
"""Version of the :func:`scenario_to_dict` layout."""

NOMINAL_MAGNITUDE: Final[Mapping[str, float]] = MappingProxyType(
    {k.name: k.nominal_si for k in FAULTS}
)
"""Nominal fault magnitude per type, in SI (the value used when a fault gives no magnitude;
``scenario.faults`` defines them)."""

MAGNITUDE_UNIT: Final[Mapping[str, str]] = MappingProxyType({k.name: k.si_unit for k in FAULTS})
"""Unit of ``faults[].magnitude`` per type (SI, as stored)."""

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
        unseeable_pois: ``"exclude"`` (default) leaves POIs that no camera position within range
            can see (buried or hidden faces) out of H; ``"keep"`` keeps them (H cannot reach 0).
    """

    mesh: str
    n_pois: int
    prior_variance: float
    importance: str
    unseeable_pois: str = "exclude"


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
        attitude_noise_rad: 1-sigma attitude-knowledge noise of the measured boresight, per axis
            perpendicular to it, white per tick [rad] (star-tracker class knowledge).
        sigma_calibration_noise: 1-sigma relative (log-scale) error of the variance the camera
            reports for its own measurements: a per-agent calibration bias plus the same size of
            white per-image noise [-].
        nav_gm_sigma_m: steady-state 1-sigma (per axis) of a time-correlated navigation position
            error, a first-order Gauss-Markov process on top of the white ``nav_noise_m`` [m];
            0 (the default): white noise only.
        nav_gm_tau_s: its correlation time [s].
        target_switch_ratio: pointing hysteresis, >= 1: a new target must score ``phi V`` this
            many times the held one's to replace it (``inspection.pointing.select_target_poi``;
            1 = the plain argmax) [-].
        actuation_latency_s: extra delay before the attitude actuator applies a command [s], a
            multiple of ``time.dt_s``; 0 (the default): the command an agent computes from the
            sensors of tick ``k`` drives the slew from ``k`` to ``k + 1`` (the paper's
            discrete-time model, the results of every earlier release); ``L`` ticks: the slew
            from ``k + L`` to ``k + L + 1`` (``inspection.pointing.CommandDelay``).
        actuation_latency_ticks: ``actuation_latency_s / time.dt_s`` (derived, kept consistent
            by :class:`Scenario`).
    """

    fov_half_angle_rad: float
    max_range_m: float
    max_incidence_rad: float
    variance_coeff: float
    nav_noise_m: float
    slew_rate_rad_s: float
    attitude_noise_rad: float = 0.0
    sigma_calibration_noise: float = 0.0
    nav_gm_sigma_m: float = 0.0
    nav_gm_tau_s: float = 600.0
    target_switch_ratio: float = 1.0
    actuation_latency_s: float = 0.0
    actuation_latency_ticks: int = 0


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
        threshold_rule: ``"calibrated"`` (default: every threshold from the scenario's noise
            for ``false_alarm_probability``, docs/fdir.md), ``"paper"`` (the paper's minimal
            non-zero sampled deviation, as is) or ``"robust"`` (the former rule: median of the
            sampled deviations with a 0.5 floor).
        false_alarm_probability: per-window probability that a healthy agent's window exceeds
            some test's threshold (shared among the tests), ``(0, 0.5)``.
        global_threshold: the paper's ``Delta H_threshold`` for the global check
            ``integral(H - H_nom) dt >= Delta H_threshold * t`` [units of H].
        report_interval_ticks: ``report_interval_s / time.dt_s`` (derived).
        consensus_interval_ticks: ``consensus_interval_s / time.dt_s`` (derived).
        report_retries: how often, at most, an agent retransmits its unacknowledged reports
            within a report window, and the ground's copy of its latest share within a
            consensus interval (automatic repeat request; 0: reports only at report ticks and
            on re-entering range, shares once, the former protocol); the retry ticks are
            :func:`report_retry_ticks` and :func:`share_retry_ticks`.
        claim_proofs: which proofs of an impossible claim the ground runs (:data:`CLAIM_PROOFS`).
        evidence: what the ground's detector may read of the reports (:data:`EVIDENCE`).
        drift_test: how the position's drift is judged (:data:`DRIFT_TESTS`).
        improved_test: how more progress than predicted is judged with full evidence
            (:data:`IMPROVED_TESTS`).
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
    false_alarm_probability: float = 1e-3
    report_retries: int = 0  # a file's default is 4 (parse); 0 reads summaries written before it
    # a file's defaults are "geometry" and "kinematic" (parse, 2026-12-24); these read the
    # summaries written before those keys existed, when neither test ran
    claim_proofs: ClaimProofs = "share"
    evidence: Evidence = "full"
    drift_test: DriftTest = "trend"
    improved_test: ImprovedTest = "window"  # a file's default is "sequential" (2026-12-24)


def report_retry_offsets(report_ticks: int, retries: int, latency_ticks: int) -> tuple[int, ...]:
    """Ticks after a report tick at which unacknowledged reports are sent again.

    ``s = 2 (1 + latency_ticks)`` apart, ``(s, 2 s, ...)``, at most ``retries`` of them and all
    before the next report tick. ``s`` is the round trip of the lockstep (a report sent at tick
    ``k`` reaches the ground at ``k + 1 + L``, whose ack reaches the agent at ``k + 2 + 2 L``,
    before that tick's transmissions), so on a lossless link the ack always arrives before the
    first retry and nothing is sent twice; no longer, so that the window's last try -- after
    which the ground can count a lost window (``ground.fdir``, transmitter loss) -- comes as
    early as the round trip allows. Independent drops lose all ``1 + retries`` tries with
    ``p^(1 + retries)``; a burst longer than the tries' span loses them all, which the ground's
    loss-after-loss estimate measures. A window too short gets fewer retries.
    """
    if retries <= 0:
        return ()
    spacing = 2 * (1 + latency_ticks)
    return tuple(j * spacing for j in range(1, retries + 1) if j * spacing < report_ticks)


def report_retry_ticks(scenario: Scenario) -> tuple[int, ...]:
    """The scenario's retry offsets (:func:`report_retry_offsets`), one rule for agent and ground."""
    return report_retry_offsets(
        scenario.fdir.report_interval_ticks,
        scenario.fdir.report_retries,
        scenario.comms.latency_ticks,
    )


def share_retry_ticks(scenario: Scenario) -> tuple[int, ...]:
    """Ticks after a consensus epoch at which an agent re-sends the ground's copy of its share
    while unacked: the same rule within the consensus interval (:func:`report_retry_offsets`)."""
    return report_retry_offsets(
        scenario.fdir.consensus_interval_ticks,
        scenario.fdir.report_retries,
        scenario.comms.latency_ticks,
    )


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


PLANNING_PROS: Final = ("fixed", "informative", "assigned")
REPLAN_STARTS: Final = ("report", "plan")
"""Where a re-plan starts each agent (``[recovery] replan_start``): ``report``, its newest
reported navigation state propagated to the re-plan's start; ``plan``, its planned state."""
PLANNING_STARTS: Final = ("on_pro", "deployment")
PLANNING_OBJECTIVES: Final = ("horizon", "time")


@dataclass(frozen=True, kw_only=True)
class PlanningConfig:
    """``[planning]``: the orbit assignment phase and the maneuvers flown (docs/planning.md).

    Attributes:
        pros: ``fixed`` (the scenario's PROs, nobody thrusts: every published result),
            ``informative`` (the ground assigns PROs at tick 0 and commands the insertions) or
            ``assigned`` (the orbit assignment happens before the run and the swarm is deployed
            on the assigned PROs at t = 0: nobody thrusts; ``scenario.views.assigned_pros``).
        horizon_s: information horizon of the assignment [s]; 0: the run, at most 2 orbits.
        fuel_weight: lambda, in units of the prior cost ``H0`` per m/s.
        keep_out_m: keep-out radius around the target centre [m]; 0: bounding radius + 5 m.
        min_separation_m: minimum distance between two agents [m].
        start: ``on_pro`` (each agent on its scenario PRO at t = 0) or ``deployment`` (at rest
            on the V-bar behind the target, agent i at ``y = -(start_offset_m + 2 i d_min)``).
        start_offset_m: the deployment train's distance behind the target [m].
        plan_start_s: the insertion's first impulse [s]: the plan must reach the agents before.
        transfer_orbits: insertion time of flight [orbits].
        n_impulses: allowed impulse times of the insertion.
        n_candidates: candidate PROs.
        dv_magnitude_sigma: execution error, 1-sigma fraction of each impulse's magnitude.
        dv_direction_sigma_rad: execution error, 1-sigma pointing error of each impulse [rad].
        margin_m: the plan keeps this much farther from the keep-out sphere and from the other
            agents than the bounds the truth is checked against (room for the execution error).
        completion_fraction: the mission is complete when the true H reaches this fraction of
            ``H0`` (``mission.time_to_complete_s``).
        station_keeping_s: the ground checks each planned agent's predicted deviation from its
            PRO every this many seconds and commands a correction when it would leave the
            tolerance (``planning.station_keeping``); 0 (the default): no station keeping.
        station_keeping_tolerance_m: the tolerance [m]; 0 (the default): ``margin_m / 2``.
        station_keeping_orbits: a correction's time of flight [orbits].
        station_keeping_impulses: a correction's allowed impulse times (both ends included).
        objective: what the orbit assignment minimises: ``horizon`` (the predicted H at the
            horizon's end, plus fuel) or ``time`` (the predicted time until H reaches the
            completion level, plus fuel; H at the horizon where no assignment reaches it:
            ``planning.assignment.fastest_assign``).
    """

    pros: str = "fixed"
    horizon_s: float = 0.0
    fuel_weight: float = 1.0
    keep_out_m: float = 0.0
    min_separation_m: float = 10.0
    start: str = "on_pro"
    start_offset_m: float = 60.0
    plan_start_s: float = 120.0
    transfer_orbits: float = 0.75
    n_impulses: int = 7
    n_candidates: int = 60
    dv_magnitude_sigma: float = 0.01
    dv_direction_sigma_rad: float = 0.008726646259971648  # 0.5 deg
    margin_m: float = 2.0
    completion_fraction: float = 0.001
    station_keeping_s: float = 0.0
    station_keeping_tolerance_m: float = 0.0
    station_keeping_orbits: float = 0.1
    station_keeping_impulses: int = 3
    objective: str = "time"

    @property
    def tolerance_m(self) -> float:
        """The station-keeping tolerance [m] (``planning.station_keeping.default_tolerance_m``:
        half the margin, when not given)."""
        return self.station_keeping_tolerance_m or 0.5 * self.margin_m

    @property
    def informative(self) -> bool:
        """The swarm flies a plan."""
        return self.pros == "informative"


@dataclass(frozen=True, kw_only=True)
class FaultSpec:
    """One planned fault (a truth label; only the sim sees these).

    Attributes:
        agent: faulty agent id.
        type: one of :data:`FAULT_TYPES`.
        start_s: sim time at which the fault starts acting [s], ``0 <= start_s < duration``.
        duration_s: how long it acts [s]; ``inf`` (the default) means to the end of the run.
        magnitude: size of the fault in SI (see :data:`MAGNITUDE_UNIT`).
        mode: how the fault acts (:data:`FAULT_MODES`, allowed per type by the registry);
            ``scaled`` (every type's original behaviour) by default.
        ramp_s: an incipient fault: the magnitude grows linearly from healthy (0, or 1 for a
            multiplier) to ``magnitude`` over this many seconds from ``start_s`` [s]; 0 (the
            default): at full size from the start.
        colluding_with: a spurious report's accomplice, an agent id whose own spurious report
            names this agent back (two liars telling the same lie); -1 (the default): none.
    """

    agent: int
    type: FaultType
    start_s: float
    duration_s: float
    magnitude: float
    mode: FaultModeName = "scaled"
    ramp_s: float = 0.0
    colluding_with: int = -1

    @property
    def end_s(self) -> float:
        """Time at which the fault stops acting [s] (``inf`` for a permanent fault)."""
        return self.start_s + self.duration_s

    def active_at(self, t_s: float) -> bool:
        """True while the fault acts at ``t_s`` (start inclusive, end exclusive)."""
        return self.start_s <= t_s < self.end_s


@dataclass(frozen=True, kw_only=True)
class RecoveryConfig:
    """What the ground does after an identification (``[recovery]``, docs/fdir.md "Recovery").

    Attributes:
        enabled: apply each identified type's recovery policy (``scenario.faults.Recovery``)
            and undo it when the alarm clears (the default since 2026-12-24, measured on the
            held-out suite: docs/fdir.md, "The default"); off: detection only.
        replan: with ``enabled``, a passivation, re-task or re-plan-around re-plans the
            remaining agents (``planning.replan``) and flies the new plan over the command
            channel (a refused or late plan is re-timed); off: those are recorded only.
        replan_lead_s: how far ahead of the decision the new plan starts [s] (its acks must
            come before; a plan not acked by then is late).
        replan_attempts: re-timings of one agent's refused or late plan before the ground
            gives up (and records it).
        replan_start: where a re-plan starts each agent at ``F``: ``report`` (the default),
            its newest reported navigation state propagated to ``F`` through the impulses it
            flies until then (the J2 drift and the execution error so far are corrected);
            ``plan``, its planned (HCW) state, as before.
        check_passivation: before passivating an agent, check that its coasting trajectory
            keeps the safe set with the others over the planning horizon; if not, the
            passivation is deferred (re-checked at each new report) and the reason recorded
            (on by default, as measured).
        bias_windows: the navigation-bias estimate the ground uplinks is the position residual
            averaged over the alarm's newest this many report windows from its evidence time
            (1: the newest window's alone, as before).
        avoid_collisions: with ``enabled`` and a flown plan (``[planning] pros`` not
            ``fixed``): each healthy agent whose coast comes within the separation bound plus
            the station-keeping tolerance of an agent identified with an orbit-actuator fault
            (its coast from its newest report) is sent a detour back onto its own PRO, flown
            only if its own execution error would drift less than it buys, then checked once
            and corrected (``planning.avoidance``, docs/fdir.md "Collision avoidance"). A
            resolved dict without the key (written before 2026-12-24, evening) ran without.
    """

    enabled: bool = True
    replan: bool = False
    replan_lead_s: float = 30.0
    replan_attempts: int = 3
    replan_start: str = "report"
    check_passivation: bool = True
    bias_windows: int = 1
    avoid_collisions: bool = True


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """A complete, validated scenario.

    Attributes:
        name: short identifier (letters, digits, ``.``, ``_``, ``-``; at most 64 characters).
        seed: root of every random stream (``numpy.random.SeedSequence(seed)``), 0 <= seed < 2**63.
        orbit, target, sensor, time, comms, fdir, agents: the sections.
        faults: the fault plan (empty in :meth:`public`).
        recovery: the ``[recovery]`` section (optional; its defaults leave it out of the
            scenario's dict, ``codec.scenario_to_dict``).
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
    recovery: RecoveryConfig = RecoveryConfig()
    planning: PlanningConfig = PlanningConfig()

    def __post_init__(self) -> None:
        """Check the cross-section invariants (catches ``dataclasses.replace`` slips)."""
        t = self.time
        derived = (
            ("comms.latency_ticks", self.comms.latency_ticks, self.comms.latency_s),
            (
                "sensor.actuation_latency_ticks",
                self.sensor.actuation_latency_ticks,
                self.sensor.actuation_latency_s,
            ),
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


def _is_multiple(value_s: float, dt_s: float) -> bool:
    """True if ``value_s`` is a whole number (>= 0) of ``dt_s`` steps, to rounding error."""
    ratio = value_s / dt_s
    return math.isfinite(ratio) and abs(ratio - round(ratio)) <= _TICK_TOL * max(1.0, ratio)
