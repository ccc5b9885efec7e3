"""Telemetry: what a core hands its shell for the recording (never sent on the wire).

Frozen, keyword-only records with units and frames in their names, one type per kind (the h11
``_events.py`` style). The cores build them; each package's ``viz.py`` maps them to Rerun entity
paths, which are defined there and nowhere else. Arrays are copies owned by the record.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Final

import numpy as np

from swarm_fdir.scenario.faults import Signature


@dataclass(frozen=True, kw_only=True, slots=True)
class TruthSample:
    """The sim's truth at one tick (LVLH frame, target at the origin)."""

    t_ns: int
    pos_lvlh_m: np.ndarray  # (N, 3) every agent, live or not
    boresight_lvlh: np.ndarray  # (N, 3) actual (after any pointing fault)
    boresight_cmd_lvlh: np.ndarray  # (N, 3) commanded
    h_true: float  # the true information cost H (paper eq. 5)
    live: tuple[int, ...]  # agents still in the run
    variance: np.ndarray  # (M,) true POI variance


@dataclass(frozen=True, kw_only=True, slots=True)
class AgentCost:
    """An agent's contribution ``H_i`` onboard, and the value it last reported."""

    t_ns: int
    h_i: float
    h_i_reported: float


@dataclass(frozen=True, kw_only=True, slots=True)
class LinkState:
    """The comm model at one tick: ranges, positions, and (every few ticks) per-link counters."""

    t_ns: int
    range_m: dict[tuple[str, str], float]  # (src, dst) -> distance
    pos_lvlh_m: dict[str, np.ndarray]  # node -> (3,)
    counters: dict[str, dict[str, int]] | None  # "src->dst" -> counter name -> count


@dataclass(frozen=True, kw_only=True, slots=True)
class GroundCost:
    """The cost ``H`` as fused on the ground from the shares it received."""

    t_ns: int
    h_ground: float


@dataclass(frozen=True, kw_only=True, slots=True)
class ReportPoint:
    """A report received by the ground: agent ``agent`` said ``h_i`` at ``t_ns``."""

    t_ns: int
    agent: int
    h_i: float


class WindowTest(enum.Enum):
    """A detector test evaluated on a report window (docs/fdir.md, "Identification"); the value
    is its statistic's column in the windows table (``studies.tables.TESTS``)."""

    POSITION = "pos_dev_m"  # position residual from the trend, against pos_thr_m
    VELOCITY = "vel_dev_mps"  # velocity residual, against vel_thr_mps
    SENSOR = "sensor_log_ratio"  # |log sensor ratio|, against sensor_log_thr
    POINTING = "pointing_err_rad"  # mean pointing error, against pointing_thr_rad
    PSI = "psi_ratio"  # information per booked gain over the shadow's, against psi_thr
    RANGE = "range_claim_m"  # claimed image range: fires BELOW range_floor_m
    SHARE = "share_claim"  # share check's claim, against its bound (only where it fired)

    @property
    def threshold_key(self) -> str:
        """The window feature (and windows-table column) holding this test's threshold."""
        return _THRESHOLD_KEYS[self]


_THRESHOLD_KEYS: Final[Mapping[WindowTest, str]] = MappingProxyType(
    {
        WindowTest.POSITION: "pos_thr_m",
        WindowTest.VELOCITY: "vel_thr_mps",
        WindowTest.SENSOR: "sensor_log_thr",
        WindowTest.POINTING: "pointing_thr_rad",
        WindowTest.PSI: "psi_thr",
        WindowTest.RANGE: "range_floor_m",
        WindowTest.SHARE: "share_bound",
    }
)


SIGNATURE_TESTS: Final[Mapping[Signature, tuple[WindowTest, ...]]] = MappingProxyType(
    {
        Signature.SENSOR_RATIO: (WindowTest.SENSOR,),
        Signature.MOVING_OFFSET: (WindowTest.VELOCITY, WindowTest.POSITION),
        Signature.STILL_OFFSET: (WindowTest.POSITION,),
        Signature.POINTING: (WindowTest.POINTING,),
        Signature.INFLATED_CLAIM: (WindowTest.PSI, WindowTest.SHARE, WindowTest.RANGE),
        Signature.SILENCE: (),  # missing reports: no window statistic (ground.silence)
        Signature.REFUSED: (),  # refused messages: no window statistic (ground.alarms)
    }
)
"""The window tests behind each detector signature (``ground.candidates``): the statistics an
alarm of that signature's fault type rests on, the one that fires first (the viewer's fired-test
panel and the story figure, ``studies.story``); every signature has its row."""


@dataclass(frozen=True, kw_only=True, slots=True)
class WindowStatistic:
    """One test's statistic in one window and the threshold it was compared with (``inf``: the
    test is not armed yet, it cannot fire), in the test's own units."""

    test: WindowTest
    statistic: float
    threshold: float


@dataclass(frozen=True, kw_only=True, slots=True)
class FdirWindow:
    """One report window evaluated by the detector for ``agent`` (recorded at the report time).

    ``metric`` is the fault metric ``H_m`` and ``threshold_used`` the threshold it was compared
    with (non-finite values recorded as 0 for plotting); ``band_metric`` is ``H_m`` from the
    nearest healthy prediction -- the visibility band's and, with task evidence, the ensemble
    members' (``ground.features.band_metric``): a window exceeds only where *it* is above the
    threshold, so ``H_m`` above ``tau`` with ``band_metric`` below it is an explained window;
    ``h_i_predicted`` is the prediction of the reported ``H_i`` and ``h_i_predicted_lo`` /
    ``_hi`` the band's edges (equal to it where no POI is at the edge of visibility);
    ``nav_error_est_m`` and ``nav_error_sigma_m`` the norm of the ground's estimate of the
    agent's time-correlated navigation error after this report, LVLH, and its 1-sigma per axis
    (``ground.nav_error``: where the shadow aims from; both 0 when the scenario has no
    Gauss-Markov error or the evidence is ``"task"``); ``tests`` each identification test's
    statistic in the window (a test without a statistic there, e.g. no valid sensor ratio, is
    left out).
    """

    t_ns: int
    agent: int
    metric: float
    threshold_used: float
    h_i_predicted: float
    band_metric: float = 0.0
    h_i_predicted_lo: float = 0.0
    h_i_predicted_hi: float = 0.0
    nav_error_est_m: float = 0.0
    nav_error_sigma_m: float = 0.0
    tests: tuple[WindowStatistic, ...] = ()


@dataclass(frozen=True, kw_only=True, slots=True)
class NominalCost:
    """The ground's expected (nominal) global cost ``H_nom``."""

    t_ns: int
    h_nom: float


@dataclass(frozen=True, kw_only=True, slots=True)
class ManeuverSample:
    """A planned impulse the sim applied to ``agent`` (truth: where, and the applied delta-v)."""

    t_ns: int
    agent: int
    pos_lvlh_m: tuple[float, float, float]
    dv_lvlh_mps: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True, slots=True)
class PlannedPro:
    """The PRO an agent's plan assigns it (``rho_x, rho_y, rho_z [m], alpha, beta [rad]``)."""

    t_ns: int
    agent: int
    pro: tuple[float, float, float, float, float]


Telemetry = (
    TruthSample
    | AgentCost
    | LinkState
    | GroundCost
    | ReportPoint
    | FdirWindow
    | NominalCost
    | ManeuverSample
    | PlannedPro
)
"""Any telemetry record."""
