"""Recovery on vs off on the generalization suite (issue 34), from two ``bench/fdir_gate.py``
runs of the same cases: one with ``--recovery off``, one with ``--recovery on`` (or
``replan``). Every case seed is one geometry, so the two runs of a (case, fault) are a pair
with common random numbers, and the case's fault-free run is each faulty run's twin.

    python bench/fdir_gate.py --first-seed S --count N --faults F --json off.json
    python bench/fdir_gate.py --first-seed S --count N --faults F --recovery on --json on.json
    python bench/recovery_suite.py off.json on.json

Prints the campaign report's paired table (``studies.campaign_report.recovery_lines``: belief
error against the truth and against the fault-free twin's ground map, the ground's optimism,
paired ``T_off - T_on``) per fault class and the suite's drop (rounded to 0.1), the same
medians per class over every drop (:func:`class_lines`, docs/fdir.md "Measured: recovery on the
generalization suite"), then the checks of the issue's targets that a suite can make:

* fault-free runs: recovery on gives the very alarms of off and no recovery action;
* detection: the first alarm of every faulty run's faulty agent (time and type) is the same
  on and off (recovery acts after it; a later alarm may differ: that is the recovery);
* the safe set in the truth with recovery on (planned runs: ``--planning``; a fixed PRO
  table's separations are listed as measured, the suite's PROs are not held to a safe set);
* liars: the runs whose final belief against the twin is above 1 % with recovery on.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from swarm_fdir.studies.campaign_report import (
    belief_optimism,
    belief_vs_fault_free,
    fault_free_ground,
    recovery_lines,
)

LIAR_TARGET = 0.01  # issue 34: the liars' final belief error with recovery


def _load(path: Path, enabled: bool) -> list[dict[str, Any]]:
    """The gate's per-run results, marked with the recovery switch and the rounded drop (so
    that the report's table groups a suite's many drops into a few)."""
    results = json.loads(path.read_text())["results"]
    for r in results:
        r["recovery_enabled"] = enabled
        r["drop_probability"] = round(float(r.get("drop_probability") or 0.0), 1)
        r["seed"] = r["case"]  # one case, one geometry: the pair's key
        variant = str(r.get("fault") or "")
        if r.get("faults") and variant != r["faults"][0]["type"]:  # a suite variant, a ramp:
            # its own row (colluders' first fault is a plain consistent liar's)
            name, _, ramp = variant.partition("@")
            tail = " ".join(x for x in (name.partition(":")[2], "ramp" if ramp else "") if x)
            r["fault_modes"] = [tail] * len(r["faults"])
    return results


def _first_alarm(r: Mapping[str, Any]) -> tuple | None:
    """(t_s, type) of the faulty agent's first alarm, or None."""
    if not r.get("faults"):
        return None
    alarms = (r.get("alarms") or {}).get(str(r["faults"][0]["agent"])) or []
    return (alarms[0]["t_s"], alarms[0]["type"]) if alarms else None


def checks(off: list[dict], on: list[dict]) -> list[str]:
    """The target checks (module docstring), one line each."""
    by_key = {r["key"]: r for r in off if r.get("status") == "ok"}
    pairs = [(by_key[r["key"]], r) for r in on if r.get("status") == "ok" and r["key"] in by_key]
    lines = [f"pairs: {len(pairs)} (off {len(off)} runs, on {len(on)} runs)"]
    free = [(a, b) for a, b in pairs if not a.get("faults")]
    moved = [b["key"] for a, b in free if a.get("alarms") != b.get("alarms")]
    acted = [b["key"] for a, b in free if b.get("recovery_actions")]
    lines.append(
        f"fault-free: {len(free)} pairs, alarms differ in {moved or 'none'}, "
        f"recovery actions in {acted or 'none'}"
    )
    faulty = [(a, b) for a, b in pairs if a.get("faults")]
    first = [b["key"] for a, b in faulty if _first_alarm(a) != _first_alarm(b)]
    lines.append(f"faulty: {len(faulty)} pairs, first alarm differs in {first or 'none'}")
    acted_on = sum(1 for _, b in faulty if b.get("recovery_actions"))
    lines.append(f"faulty runs with a recovery action (on): {acted_on}")
    missions = [b.get("mission") or {} for _, b in pairs]
    planned = [m for m in missions if m.get("pros") not in (None, "fixed")]
    violations = sum(int(m.get("safe_set_violations") or 0) for m in planned)
    seps = [m["min_separation_m"] for m in missions if m.get("min_separation_m") is not None]
    lines.append(
        f"safe set (on): {violations} violations in the truth over {len(planned)} planned runs"
        + (f"; smallest separation of every run {min(seps):.2f} m" if seps else "")
    )
    twins = fault_free_ground([*off, *on])
    liars = [(a, b) for a, b in faulty if a["faults"][0]["type"] == "spurious_report"]
    over = []
    for a, b in liars:
        e_off, e_on = belief_vs_fault_free(a, twins), belief_vs_fault_free(b, twins)
        if e_on is not None and e_on > LIAR_TARGET:
            over.append(f"{b['key']} ({e_off:.2%} -> {e_on:.2%})")
    lines.append(
        f"liars: {len(liars)} pairs; belief vs the fault-free twin above "
        f"{LIAR_TARGET:.0%} with recovery: {over or 'none'}"
    )
    return lines


def _median(values: list[float | None]) -> float:
    kept = sorted(v for v in values if v is not None)
    return statistics.median(kept) if kept else math.nan


def _completion(r: Mapping[str, Any], key: str = "time_to_complete_s") -> float | None:
    t = (r.get("mission") or {}).get(key)
    return float(t) if isinstance(t, int | float) else None


def class_lines(off: list[dict], on: list[dict]) -> list[str]:
    """One row per fault class over every drop (the suite's drops are its cases' own): the
    medians of the belief against the fault-free twin and of the ground's optimism, off and on,
    the paired ``T_off - T_on`` medians (truth, ground; the pairs that complete both ways) and
    the runs that complete more than 5 % later on (or only off)."""
    twins = fault_free_ground([*off, *on])
    by_key = {r["key"]: r for r in on if r.get("status") == "ok"}
    classes: dict[str, list[tuple[dict, dict]]] = {}
    for a in off:
        if a.get("status") == "ok" and a["key"] in by_key:
            classes.setdefault(str(a.get("fault")), []).append((a, by_key[a["key"]]))
    lines = [
        "| class | pairs | belief vs twin off | on | optimism off | on "
        "| T_off - T_on truth [s] (pairs) | ground's [s] (pairs) | on > 5 % later |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, pairs in classes.items():
        cells = [
            f"{_median([figure(r) for r in side]):.2%}"
            for figure in (lambda r: belief_vs_fault_free(r, twins), belief_optimism)
            for side in ([a for a, _ in pairs], [b for _, b in pairs])
        ]
        times = []
        for key in ("time_to_complete_s", "time_to_complete_ground_s"):
            dt = [
                t_off - t_on
                for a, b in pairs
                if (t_off := _completion(a, key)) is not None
                and (t_on := _completion(b, key)) is not None
            ]
            times.append(f"{_median(list(dt)):.0f} ({len(dt)})")
        later = sum(
            1
            for a, b in pairs
            if (t_off := _completion(a)) is not None
            and ((t_on := _completion(b)) is None or t_on > 1.05 * t_off)
        )
        lines.append(
            f"| {name} | {len(pairs)} | {' | '.join(cells)} | {' | '.join(times)} | {later} |"
        )
    return lines


def main() -> int:
    """Print the paired table per class and drop, the table per class, and the checks."""
    if len(sys.argv) != 3:
        print(__doc__)
        return 2
    off, on = _load(Path(sys.argv[1]), False), _load(Path(sys.argv[2]), True)
    print("\n".join(recovery_lines([*off, *on])))
    print()
    print("\n".join(class_lines(off, on)))
    print()
    print("\n".join(checks(off, on)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
