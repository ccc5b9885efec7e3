"""Telemetry: what a core hands its shell for the recording (never sent on the wire).

Frozen, keyword-only records with units and frames in their names, one type per kind (the h11
``_events.py`` style). The cores build them; each package's ``viz.py`` maps them to Rerun entity
paths, which are defined there and nowhere else. Arrays are copies owned by the record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


@dataclass(frozen=True, kw_only=True, slots=True)
class FdirWindow:
    """One report window evaluated by the detector for ``agent`` (recorded at the report time).

    ``metric`` is the fault metric ``H_m`` and ``threshold_used`` the threshold it was compared
    with (non-finite values recorded as 0 for plotting); ``h_i_predicted`` is the prediction of
    the reported ``H_i``.
    """

    t_ns: int
    agent: int
    metric: float
    threshold_used: float
    h_i_predicted: float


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
