"""Scoring of campaign runs, offline: the first alarm of a rule on the stored report windows, a run's
outcome, aggregates and ROC points (shared by the campaign report and ``bench/fdir_quality.py``).

The ground's detector writes every report window it evaluated (``[t_s, H_m, tau, anchored,
tau_paper]``, ``ground.state.trace_row``); offline rules re-score the same windows
(:func:`first_alarm`) at any threshold scale, so ROC curves come from the same runs without
re-running.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

DETECTORS: tuple[str, ...] = ("project", "paper", "fixed", "cusum")
"""Detector variants: the project's detector as it ran, and offline rules on the same windows."""

OFFLINE_RULES: tuple[str, ...] = ("project", "paper", "fixed", "cusum")
"""Rules :func:`first_alarm` re-scores (``project``: ``H_m > s * tau`` with the run's threshold)."""

DEFAULT_SCALES: tuple[float, ...] = (0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0, 5.6, 8.0)
"""Default threshold scales of the ROC sweep."""

FIXED_LIMIT = 0.2  # fixed rule: H_m > 0.2
CUSUM_DRIFT = 0.1  # CUSUM: S = max(0, S + H_m - 0.1)
CUSUM_LIMIT = 1.0  # alarm at S > 1
METRIC_CAP = 1e6  # an infinite H_m (progress where none was expected) counts as this


# ----------------------------------------------------------------------------------- scoring


Window = tuple[float, float | None, float, float, float]
"""``(t_s, H_m or None, tau, anchored, tau_paper)`` of one report window."""


def _num(x: object) -> float:
    return math.inf if x is None else float(x)  # type: ignore[arg-type]


def decode_trace(rows: Iterable[Sequence[Any]]) -> list[Window]:
    """Windows from ``ground.state.trace_row`` rows (``"inf"`` strings, ``None`` thresholds)."""
    return [
        (float(t), None if m is None else float(m), _num(tau), float(anch), _num(tp))
        for t, m, tau, anch, tp in rows
    ]


def first_alarm(
    windows: Iterable[Window], rule: str, persistence: int, scale: float = 1.0
) -> float | None:
    """Time of the first alarm an offline rule raises on one agent's windows, or ``None``.

    Rules (``s`` = ``scale``; unanchored and no-information windows are skipped):

    * ``project``: ``H_m > s * tau`` (the run's own threshold) in ``persistence`` windows;
    * ``paper``: ``H_m > s * tau_paper`` (minimal non-zero sampled deviation), same persistence;
    * ``fixed``: ``H_m > s * 0.2``, same persistence;
    * ``cusum``: ``S = max(0, S + H_m - 0.1)``, alarm at ``S > s * 1``.
    """
    run, cusum = 0, 0.0
    for t_s, metric, tau, anchored, tau_paper in windows:
        if metric is None or not anchored:
            continue
        m = min(metric, METRIC_CAP)
        if rule == "cusum":
            cusum = max(0.0, cusum + m - CUSUM_DRIFT)
            if cusum > CUSUM_LIMIT * scale:
                return t_s
            continue
        limit = {"project": tau, "paper": tau_paper, "fixed": FIXED_LIMIT}[rule] * scale
        run = run + 1 if m > limit else 0
        if run >= persistence:
            return t_s
    return None


@dataclass(frozen=True)
class Outcome:
    """How one detector did on one run.

    Attributes:
        detected: the faulty agent's first alarm came at or after the fault start (``None``
            for a fault-free run).
        delay_s: that alarm's time minus the fault start.
        false_alarms: agents whose first alarm is false (a healthy agent, or the faulty one
            before the fault started); at most one per agent.
        identified: type of the faulty agent's first alarm (the project's detector only).
        first_agent: agent of the earliest first alarm at or after the fault start (any time in
            a fault-free run), ``None`` without one.
    """

    detected: bool | None
    delay_s: float | None
    false_alarms: int
    identified: str | None
    first_agent: int | None


def outcome(result: Mapping[str, Any], rule: str | None = None, scale: float = 1.0) -> Outcome:
    """Score one run: ``rule=None`` for the project's detector as it ran, else an offline rule.

    The run's first fault is its label; an alarm is counted at the ground's decision time
    (project) or at its report window's time (offline rules). An alarm on the agent of another
    fault of the run, from that fault's start on, is no false alarm.
    """
    fault = result["faults"][0] if result["faults"] else None
    start = fault["start_s"] if fault else -math.inf
    # the other faults' agents (colluding liars, simultaneous faults): their alarms after
    # their own fault's start are not false
    also_faulty = {int(f["agent"]): f["start_s"] for f in result["faults"][1:]}
    agents = sorted({*result["alarms"], *result["trace"]}, key=int)
    detected: bool | None = None
    delay: float | None = None
    identified: str | None = None
    false_alarms = 0
    firsts: list[tuple[float, int]] = []
    for agent in agents:
        if rule is None:
            alarms = result["alarms"].get(agent, [])
            t_first, kind = (alarms[0]["t_s"], alarms[0]["type"]) if alarms else (None, None)
        else:
            windows = decode_trace(result["trace"].get(agent, []))
            t_first, kind = first_alarm(windows, rule, result["persistence"], scale), None
        faulty = fault is not None and int(agent) == fault["agent"]
        if t_first is not None and t_first >= start:
            firsts.append((t_first, int(agent)))
        if faulty:
            detected = t_first is not None and t_first >= start
            if t_first is not None and detected:
                delay, identified = t_first - start, kind
            elif t_first is not None:
                false_alarms += 1
        elif t_first is not None and not t_first >= also_faulty.get(int(agent), math.inf):
            false_alarms += 1
    return Outcome(
        detected=detected if fault else None,
        delay_s=delay,
        false_alarms=false_alarms,
        identified=identified,
        first_agent=min(firsts)[1] if firsts else None,
    )


def aggregate(
    results: Sequence[Mapping[str, Any]], rule: str | None = None, scale: float = 1.0
) -> dict[str, Any]:
    """Detection rate, false alarms per orbit, delays and identification over ``ok`` runs.

    Delays are in report intervals (``delay_s / report_interval_s``) and in seconds.
    """
    ok = [r for r in results if r.get("status") == "ok"]
    faulty = detected = correct = false_alarms = 0
    orbits = 0.0
    delays: list[float] = []
    delays_s: list[float] = []
    for r in ok:
        o = outcome(r, rule, scale)
        orbits += r["orbits"]
        false_alarms += o.false_alarms
        if o.detected is not None:
            faulty += 1
        if o.detected:
            detected += 1
            delay_s = float(o.delay_s or 0.0)
            delays.append(delay_s / r["report_interval_s"])
            delays_s.append(delay_s)
            correct += o.identified == r["faults"][0]["type"]
    nan = math.nan
    return {
        "runs": len(ok),
        "faulty_runs": faulty,
        "detected": detected,
        "detection_rate": detected / faulty if faulty else nan,
        "false_alarms": false_alarms,
        "orbits": orbits,
        "false_alarms_per_orbit": false_alarms / orbits if orbits else nan,
        "median_delay_intervals": statistics.median(delays) if delays else nan,
        "worst_delay_intervals": max(delays) if delays else nan,
        "median_delay_s": statistics.median(delays_s) if delays_s else nan,
        "delays_intervals": delays,
        "identified_correct": correct if rule is None else None,
        "identification_accuracy": (correct / detected if detected else nan)
        if rule is None
        else None,
    }


def quality_lines(
    groups: Mapping[float, Sequence[Mapping[str, Any]]], rules: Sequence[str]
) -> list[str]:
    """The markdown table: per detector and drop probability (``groups``: drop -> results)."""
    lines = [
        "| detector | drop | detection | false alarms / orbit | median delay | worst delay | type correct |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in rules:
        for drop in sorted(groups):
            a = aggregate(groups[drop], None if name == "project" else name)
            ident = (
                f"{a['identification_accuracy']:.0%}"
                if name == "project" and a["detected"]
                else "-"
            )
            lines.append(
                f"| {name} | {drop:.1f} | {_cell(a['detection_rate'], '.0%')} ({a['detected']}/{a['faulty_runs']}) | "
                f"{_cell(a['false_alarms_per_orbit'], '.2f')} | {_cell(a['median_delay_intervals'], '.1f')} | "
                f"{_cell(a['worst_delay_intervals'], '.1f')} | {ident} |"
            )
    return lines


def _cell(x: float | None, spec: str) -> str:
    """A table cell: ``-`` where there is nothing to measure (no detection: no delay)."""
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def by_drop(results: Iterable[Mapping[str, Any]]) -> dict[float, list[Mapping[str, Any]]]:
    """``ok`` results grouped by the run's ``comms.drop_probability``."""
    groups: dict[float, list[Mapping[str, Any]]] = {}
    for r in results:
        if r.get("status") == "ok":
            groups.setdefault(r["drop_probability"], []).append(r)
    return dict(sorted(groups.items()))


def roc(
    results: Sequence[Mapping[str, Any]], rule: str, scales: Sequence[float]
) -> list[tuple[float, float, float]]:
    """``(scale, false alarms per orbit, detection rate)`` of an offline rule over the scales."""
    out = []
    for s in scales:
        a = aggregate(results, rule, s)
        out.append((s, a["false_alarms_per_orbit"], a["detection_rate"]))
    return out
