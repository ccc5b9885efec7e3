"""The smallest fault the detector sees (issue 14, item 8): grid bookkeeping and statistics.

For each fault type, the magnitude at which detection within ``DETECT_WINDOWS`` report windows
reaches 90 %, against the drop probability. ``bench/min_fault.py`` runs the grid; this module is
its pure part (standard library only, plus :mod:`swarm_fdir.studies.scoring` for the outcome of
a run):

* :func:`magnitude` -- a grid fraction of the nominal fault in the type's own unit (additive
  types scale the nominal magnitude, multiplier types scale the excess over 1, transmitter loss
  has no magnitude and is sized by its outage length in report windows);
* :func:`detection_origin_s` -- where the detection clock starts: the first report window whose
  report the ground could receive (the planned range within the comm radius), as in the issue;
* :func:`wilson` and :func:`clopper_pearson` -- intervals on a detection rate;
* :func:`crossing` -- the 90 % crossing of a rate-vs-magnitude curve, interpolated linearly in
  log magnitude;
* :func:`record` / :func:`load_records` / :func:`pending` -- the resumable JSONL of results.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_fdir.scenario.faults import FAULTS, Sizing
from swarm_fdir.studies.scoring import outcome

DETECT_WINDOWS = 10
"""Detection counts within this many report windows of the detection origin."""

TARGET_RATE = 0.9
"""The detection rate whose crossing is the "smallest fault it can see"."""

MULTIPLIER_TYPES = frozenset(k.name for k in FAULTS if k.sizing is Sizing.MULTIPLIER)
"""Types whose magnitude is a multiplier (healthy = 1): a fraction scales the excess over 1."""

DURATION_TYPES = frozenset(k.name for k in FAULTS if k.sizing is Sizing.DURATION)
"""Types with no magnitude: sized by the outage length, in report windows (nominal: forever)."""


def magnitude(fault_type: str, fraction: float, nominal: float) -> float:
    """The fault magnitude (SI, the scenario's internal unit) at ``fraction`` of ``nominal``.

    Additive types (orbit actuator sigma, pointing sigma, navigation bias): ``fraction *
    nominal``. Multiplier types: ``1 + fraction * (nominal - 1)`` (so 0 is healthy and 1 is
    nominal). Duration types: 0 (no magnitude; see :func:`outage_s`).
    """
    if not math.isfinite(fraction) or fraction < 0:
        raise ValueError(f"fraction: must be finite and >= 0, got {fraction!r}")
    if fault_type in DURATION_TYPES:
        return 0.0
    if fault_type in MULTIPLIER_TYPES:
        return 1.0 + fraction * (nominal - 1.0)
    return fraction * nominal


def outage_s(fault_type: str, size: float, report_interval_s: float) -> float:
    """The fault's ``duration_s``: ``size`` report windows for duration types, else ``inf``.

    ``size = inf`` is the nominal (permanent) transmitter loss.
    """
    if fault_type not in DURATION_TYPES:
        return math.inf
    if not size > 0:
        raise ValueError(f"size: an outage lasts > 0 report windows, got {size!r}")
    return size * report_interval_s


def detection_origin_s(
    start_s: float,
    report_interval_s: float,
    in_range: Callable[[float], bool],
    horizon_s: float,
) -> float | None:
    """Start of the first report window whose report the ground could receive.

    Report ticks are multiples of ``report_interval_s``. The first tick ``t_k > start_s`` at
    which ``in_range(t_k)`` (the plan puts the agent within the comm radius) closes the window
    ``(t_k - interval, t_k]``; the origin is ``max(start_s, t_k - interval)``. ``None`` when no
    tick up to ``horizon_s`` is in range.
    """
    if not report_interval_s > 0:
        raise ValueError(f"report_interval_s: must be > 0, got {report_interval_s!r}")
    k = math.floor(start_s / report_interval_s + 1e-9) + 1
    while (t := k * report_interval_s) <= horizon_s + 1e-9:
        if in_range(t):
            return max(start_s, t - report_interval_s)
        k += 1
    return None


# ----------------------------------------------------------------------------------- intervals


def _z(confidence: float) -> float:
    from statistics import NormalDist

    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a rate with ``k`` successes in ``n`` trials (``(nan, nan)`` at n=0)."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"k: must be in 0..{n}, got {k}")
    z = _z(confidence)
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if k == 0 else max(0.0, mid - half)  # exact ends (no rounding residue)
    hi = 1.0 if k == n else min(1.0, mid + half)
    return (lo, hi)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval of a rate with ``k`` successes in ``n`` trials."""
    if n <= 0:
        return (math.nan, math.nan)
    if not 0 <= k <= n:
        raise ValueError(f"k: must be in 0..{n}, got {k}")
    from scipy.stats import beta

    a = (1.0 - confidence) / 2.0
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k))
    return (lo, hi)


# ----------------------------------------------------------------------------------- crossing


@dataclass(frozen=True)
class Crossing:
    """Where a detection-rate curve reaches the target.

    Attributes:
        value: the interpolated magnitude (grid units); the grid's end for ``below``/``above``.
        kind: ``"interpolated"``; ``"below"`` (the smallest grid point already reaches it: the
            crossing is at most ``value``); ``"above"`` (no grid point from which the rate stays
            at the target: more than ``value``); ``"none"`` (no data).
    """

    value: float
    kind: str

    def text(self, fmt: str = "{:.2g}") -> str:
        """``"0.31"``, ``"<= 0.1"``, ``"> 1.5"`` or ``"-"``."""
        v = fmt.format(self.value)
        return {"interpolated": v, "below": f"<= {v}", "above": f"> {v}"}.get(self.kind, "-")


def crossing(
    sizes: Sequence[float], rates: Sequence[float], target: float = TARGET_RATE
) -> Crossing:
    """The size at which the rate reaches ``target`` and stays there, log-linear interpolation.

    ``sizes`` ascending and positive (``inf`` allowed last: an open-ended nominal, never an
    interpolation end); ``nan`` rates (no runs) are dropped. The crossing is read at the
    smallest grid size from which every larger measured size reaches ``target`` (a noisy
    non-monotone curve thus gives the conservative answer), interpolated in ``log(size)``
    between that point and the measured point before it.
    """
    pts = [(s, r) for s, r in zip(sizes, rates, strict=True) if not math.isnan(r)]
    if any(b[0] <= a[0] for a, b in zip(pts, pts[1:], strict=False)):
        raise ValueError("sizes: must be strictly ascending")
    if any(not s > 0 for s, _ in pts):
        raise ValueError("sizes: must be > 0 (log scale)")
    if not pts:
        return Crossing(math.nan, "none")
    i = len(pts)
    while i > 0 and pts[i - 1][1] >= target:
        i -= 1
    if i == len(pts):
        last = (
            max(s for s, _ in pts if math.isfinite(s))
            if any(math.isfinite(s) for s, _ in pts)
            else math.inf
        )
        return Crossing(last, "above")
    if i == 0:
        return Crossing(pts[0][0], "below")
    (s0, r0), (s1, r1) = pts[i - 1], pts[i]
    if not math.isfinite(s1):
        return Crossing(s0, "above")
    w = (target - r0) / (r1 - r0)
    return Crossing(math.exp(math.log(s0) + w * (math.log(s1) - math.log(s0))), "interpolated")


# ----------------------------------------------------------------------------------- one run


def score_run(
    result: Mapping[str, Any], origin_s: float | None, healthy_agents: int
) -> dict[str, Any]:
    """What the grid keeps of one run (``swarm_fdir.app.campaign.execute_run``'s result).

    ``detected``: the faulty agent's first alarm came at or after the fault start and within
    ``DETECT_WINDOWS`` report windows of ``origin_s`` (a run whose fault the ground could never
    receive counts as not detected); ``false_alarms``: :func:`scoring.outcome`'s count (first
    alarms on healthy agents, or on the faulty one before its fault); ``healthy_agent_orbits``:
    the healthy agents' orbits plus the faulty agent's orbits before its fault.
    """
    o = outcome(result)
    fault = result["faults"][0]
    interval = float(result["report_interval_s"])
    delay_windows = None
    if o.detected and origin_s is not None:
        t_alarm = fault["start_s"] + float(o.delay_s or 0.0)
        delay_windows = max(0.0, t_alarm - origin_s) / interval
    period = result["sim_time_s"] / result["orbits"] if result["orbits"] else math.nan
    false = [
        {"agent": a, "t_s": v[0]["t_s"], "type": v[0]["type"]}
        for a, v in result["alarms"].items()
        if v and (int(a) != fault["agent"] or v[0]["t_s"] < fault["start_s"])
    ]
    return {
        "detected": delay_windows is not None and delay_windows <= DETECT_WINDOWS,
        "detected_any": bool(o.detected),
        "delay_windows": delay_windows,
        "identified": o.identified,
        "false_alarms": o.false_alarms,
        "false_alarm_list": false,
        "healthy_agent_orbits": healthy_agents * result["orbits"] + fault["start_s"] / period,
    }


# ----------------------------------------------------------------------------------- bookkeeping


def point_key(fault_type: str, size: float, drop: float, seed: int) -> str:
    """The key of one grid run (stable text: ``type/size/drop/seed``)."""
    return f"{fault_type}/{size:g}/{drop:g}/{seed}"


def load_records(path: Path) -> list[dict[str, Any]]:
    """The records of a results JSONL; a torn last line (an interrupted write) is ignored."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def record(path: Path, rec: Mapping[str, Any]) -> None:
    """Append one record to the results JSONL (one line, flushed)."""
    with path.open("a") as f:
        f.write(json.dumps(rec, default=str) + "\n")
        f.flush()


def pending(keys: Iterable[str], records: Iterable[Mapping[str, Any]]) -> list[str]:
    """``keys`` not done yet (a record with that key and status ``ok``), in order."""
    done = {r["key"] for r in records if r.get("status") == "ok"}
    return [k for k in keys if k not in done]


@dataclass(frozen=True)
class Point:
    """Aggregate of one (type, drop, size) point."""

    runs: int
    detected: int
    rate: float
    lo: float
    hi: float
    median_delay_windows: float
    false_alarms: int
    healthy_agent_orbits: float


def summarize(records: Iterable[Mapping[str, Any]]) -> dict[tuple[str, float, float], Point]:
    """``(type, drop, size) -> Point`` over the ``ok`` records (Wilson 95 % intervals); a key
    seen twice counts once (the last record)."""
    last: dict[str, Mapping[str, Any]] = {}
    for r in records:
        if r.get("status") == "ok":
            last[r["key"]] = r
    groups: dict[tuple[str, float, float], list[Mapping[str, Any]]] = {}
    for r in last.values():
        groups.setdefault((r["type"], float(r["drop"]), float(r["size"])), []).append(r)
    out = {}
    for key, rs in sorted(groups.items()):
        n = len(rs)
        k = sum(bool(r["detected"]) for r in rs)
        lo, hi = wilson(k, n)
        delays = sorted(r["delay_windows"] for r in rs if r["detected"])
        out[key] = Point(
            runs=n,
            detected=k,
            rate=k / n,
            lo=lo,
            hi=hi,
            median_delay_windows=delays[len(delays) // 2] if delays else math.nan,
            false_alarms=sum(int(r["false_alarms"]) for r in rs),
            healthy_agent_orbits=sum(float(r["healthy_agent_orbits"]) for r in rs),
        )
    return out


def active_sizes(
    sizes: Sequence[float], counts: Mapping[float, tuple[int, int]], min_runs: int = 1
) -> list[float]:
    """The sizes of one (type, drop) curve still worth another seed (the bracket of the crossing).

    ``counts``: size -> (detected, runs) so far. Assuming detection grows with size, a size
    above the smallest measured size from which every measured size has detected all its runs,
    or below the largest measured size up to which every measured size has missed all its runs,
    adds nothing to the 90 % crossing: the bracket keeps those two end points and every size
    between (measured or not). Only sizes with ``min_runs`` runs are "measured"; with none, the
    whole grid is active.
    """
    grid = sorted(sizes)
    measured = [s for s in grid if counts.get(s, (0, 0))[1] >= min_runs]
    if not measured:
        return grid
    hit = [counts[s][0] == counts[s][1] for s in measured]
    miss = [counts[s][0] == 0 for s in measured]
    hi = len(measured) - 1
    if hit[hi]:
        while hi > 0 and hit[hi - 1]:
            hi -= 1
    lo = 0
    while lo < hi and miss[lo] and miss[lo + 1]:
        lo += 1
    lo_value = measured[lo] if miss[0] else grid[0]
    hi_value = measured[hi] if hit[-1] else grid[-1]
    return [s for s in grid if lo_value <= s <= hi_value]


def saturated(counts: Mapping[float, tuple[int, int]], runs: int = 2) -> bool:
    """The curve's ``runs`` largest measured sizes detected in every run (seed 0 stops there)."""
    top = sorted(s for s, (_, n) in counts.items() if n > 0)[-runs:]
    return len(top) == runs and all(counts[s][0] == counts[s][1] for s in top)
