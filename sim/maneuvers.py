"""The truth side of flying a plan: impulses with execution error, fuel, the safe set, the
mission metric (issue 33; docs/planning.md, "Flying the plan").

* An agent's step carries the impulse its plan fires (``AgentStep.dv_cmd_lvlh_mps``); the sim
  applies it to the truth at the tick its pointing command drives, with an honest execution
  error: the magnitude scaled by ``1 + s_m xi`` and the direction turned by an angle ``s_d eta``
  about a uniformly drawn axis perpendicular to it (``xi, eta ~ N(0, 1)``; ``[planning]
  dv_magnitude_sigma``, ``dv_direction_sigma_deg``), from a seeded stream of its own per agent.
* Fuel: the applied delta-v per agent (commanded impulses only: an orbit-actuator fault's
  thrust is the fault's, not the plan's).
* The safe set in the truth, every tick: each live agent's distance to the target centre
  against the keep-out radius, each pair's against the minimum separation; a violation is
  reported as an event when it starts (one per violated interval) and counted.
* The mission metric: the first time the true ``H`` reaches the completion level.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from swarm_fdir.wire.events import RunEvent


class ManeuverApplied(RunEvent, kind="maneuver_applied"):
    """``agent`` fired a planned impulse: commanded and applied (with the execution error)."""

    agent: int
    dv_cmd_lvlh_mps: tuple[float, float, float]
    dv_applied_lvlh_mps: tuple[float, float, float]


class SafeSetViolation(RunEvent, kind="safe_set_violation"):
    """A keep-out (``agents`` one id) or separation (two ids) violation started in the truth."""

    violation: str  # "keep_out" or "separation"
    agents: tuple[int, ...]
    distance_m: float
    bound_m: float


def perturbed_impulse(
    dv: np.ndarray, rng: np.random.Generator, magnitude_sigma: float, direction_sigma_rad: float
) -> np.ndarray:
    """``dv`` with the execution error (module doc); three normal draws per impulse."""
    xi, eta, phi = rng.normal(size=3)
    size = float(np.linalg.norm(dv))
    if size == 0.0:
        return dv.copy()
    u = dv / size
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    axis = math.cos(math.pi * phi) * e1 + math.sin(math.pi * phi) * e2  # phi: any angle
    angle = direction_sigma_rad * eta
    # Rodrigues: u turned by ``angle`` about ``axis`` (perpendicular to u)
    turned = u * math.cos(angle) + np.cross(axis, u) * math.sin(angle)
    return turned * size * (1.0 + magnitude_sigma * xi)


@dataclass
class MissionTruth:
    """Fuel, safe set and completion, accounted in the truth (module doc)."""

    n_agents: int
    keep_out_m: float
    min_separation_m: float
    completion_h: float
    report_events: bool  # events only when flying a plan (fixed-PRO runs keep their events)
    delta_v_mps: list[float] = field(default_factory=list)
    min_separation_seen_m: float = math.inf
    min_target_distance_m: float = math.inf
    violations: int = 0
    time_to_complete_s: float | None = None
    h_series: list[tuple[float, float]] = field(default_factory=list)  # (t, H) every 10 s
    _active: set[tuple[str, tuple[int, ...]]] = field(default_factory=set)
    starts: list[tuple[float, str, tuple[int, ...]]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.delta_v_mps = [0.0] * self.n_agents

    def burned(self, agent: int, dv_applied: np.ndarray) -> None:
        """Account an applied impulse."""
        self.delta_v_mps[agent] += float(np.linalg.norm(dv_applied))

    def check(
        self, t_s: float, t_ns: int, live: list[int], pos: np.ndarray, h: float
    ) -> list[RunEvent]:
        """The safe set and the completion at one tick (``pos``: (N, 3), rows of ``live`` used)."""
        if self.time_to_complete_s is None and h <= self.completion_h:
            self.time_to_complete_s = t_s
        if not self.h_series or t_s >= self.h_series[-1][0] + 10.0:
            self.h_series.append((t_s, h))
        events: list[RunEvent] = []
        now: set[tuple[str, tuple[int, ...]]] = set()
        p = pos[live]
        dist = np.linalg.norm(p, axis=1)
        if len(live):
            self.min_target_distance_m = min(self.min_target_distance_m, float(dist.min()))
        for j in np.flatnonzero(dist < self.keep_out_m).tolist():
            a = live[j]
            now.add(("keep_out", (a,)))
            if ("keep_out", (a,)) not in self._active:
                events.append(
                    SafeSetViolation(
                        t_ns=t_ns,
                        violation="keep_out",
                        agents=(a,),
                        distance_m=float(dist[j]),
                        bound_m=self.keep_out_m,
                    )
                )
        if len(live) > 1:
            first, second = _pairs(len(live))  # the upper triangle, row by row
            sep = np.linalg.norm(p[first] - p[second], axis=1)  # the same sums as the full matrix
            self.min_separation_seen_m = min(self.min_separation_seen_m, float(sep.min()))
            for q in np.flatnonzero(sep < self.min_separation_m).tolist():
                key = ("separation", (live[first[q]], live[second[q]]))
                now.add(key)
                if key not in self._active:
                    events.append(
                        SafeSetViolation(
                            t_ns=t_ns,
                            violation="separation",
                            agents=key[1],
                            distance_m=float(sep[q]),
                            bound_m=self.min_separation_m,
                        )
                    )
        self.violations += len(now - self._active)
        self.starts += [(t_s, kind, agents) for kind, agents in sorted(now - self._active)]
        self._active = now
        return events if self.report_events else []

    def summary(self) -> dict:
        """The truth's part of the summary's ``mission`` block."""
        return {
            "time_to_complete_s": self.time_to_complete_s,
            "completion_h": self.completion_h,
            "delta_v_mps": list(self.delta_v_mps),
            "delta_v_total_mps": float(sum(self.delta_v_mps)),
            "min_separation_m": _finite(self.min_separation_seen_m),
            "min_target_distance_m": _finite(self.min_target_distance_m),
            "keep_out_m": self.keep_out_m,
            "separation_bound_m": self.min_separation_m,
            "safe_set_violations": self.violations,
            # when each started, and of whom (flown plans only: the fixed-PRO summaries stay)
            **(
                {"violation_starts": [[t, k, list(a)] for t, k, a in self.starts]}
                if self.report_events
                else {}
            ),
        }


@functools.cache
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The pairs ``j < k`` of ``n`` rows, row by row (``np.triu_indices(n, 1)``, formed once)."""
    first, second = np.triu_indices(n, 1)
    return first, second


def _finite(value: float) -> float | None:
    """``value``, or None for ``inf`` (nothing measured: one agent, or none live)."""
    return value if math.isfinite(value) else None
