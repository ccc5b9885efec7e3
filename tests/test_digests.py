"""Same scenario, same seed, same results: events and summaries of the shipped scenarios are
those stored in ``tests/data/`` (in-process runs).

A change here is a change of behaviour: it must be deliberate, explained in the commit, and the
references regenerated with ``python tests/test_digests.py --update``. The runs go through the
public Python API (``swarm_fdir.run``), so this also tests that it runs a scenario.

Two levels, because floating point is not the same on every CPU:

* **bit-identical** (``digests.json``: sha256 of the canonical JSON of the events and of the
  summary without wall-clock and identity fields). On the machine that stored them, every
  refactoring that claims "identical results" is held to this; a match passes at once.
* **the same behaviour** (``reference/<name>.json.gz``: the events and summary themselves). On
  another CPU (seen: the digests of 2026-12-15 failed on an AMD EPYC host on 2026-12-17 with
  ``H_final`` equal to 1e-11 relative, e.g. 0.4325829901785009 vs 0.4325829901777899) the last
  bits of numpy's vectorised maths and of embree differ. Then every event and summary field must
  match exactly in structure, keys, strings, booleans and integers (every alarm, its agent, type
  and tick; every count), and every float to ``REL_TOL`` relative: far above the 1e-11
  reordering noise, far below any change of behaviour the FDIR could show.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import sys
from pathlib import Path

import pytest

import swarm_fdir
from swarm_fdir.app.outputs import comparable

ROOT = Path(__file__).resolve().parents[1]
DIGESTS = Path(__file__).parent / "data" / "digests.json"
REFERENCE = Path(__file__).parent / "data" / "reference"
SCENARIOS = ("short", "default", "paper_actuator_attack_1", "paper_actuator_attack_2")
REL_TOL = 1e-6
ABS_TOL = 1e-9


def _canon(obj: object) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def _stored(summary: dict) -> dict:
    """The comparable summary without the ``mission`` block (issue 33: an output added after
    the references were stored; ``tests/test_flight.py`` checks it against the rest)."""
    return {k: v for k, v in comparable(summary).items() if k != "mission"}


def content(result: swarm_fdir.RunResult) -> dict:
    """What the references hold: the run's events and its comparable summary."""
    return {"events": result.events, "summary": _stored(result.summary)}


def digest(result: swarm_fdir.RunResult) -> dict:
    """Digests of a run's events and of its summary without wall-clock and identity fields."""
    summary = _stored(result.summary)
    return {
        "events": hashlib.sha256(_canon(result.events)).hexdigest(),
        "summary": hashlib.sha256(_canon(summary)).hexdigest(),
        "n_events": len(result.events),
        "H_final": summary["global"]["H_final"],
    }


def differences(got: object, want: object, path: str = "$") -> list[str]:
    """Where ``got`` differs from ``want``: floats within REL_TOL, everything else exactly."""
    if isinstance(want, float) or isinstance(got, float):
        if isinstance(got, bool) or isinstance(want, bool):
            return [] if got is want else [f"{path}: {got!r} != {want!r}"]
        if not isinstance(got, (int, float)) or not isinstance(want, (int, float)):
            return [f"{path}: {got!r} != {want!r}"]
        if math.isclose(got, want, rel_tol=REL_TOL, abs_tol=ABS_TOL):
            return []
        return [f"{path}: {got!r} != {want!r} (beyond {REL_TOL:g} relative)"]
    if isinstance(want, dict) and isinstance(got, dict):
        if set(got) != set(want):
            return [f"{path}: keys {sorted(set(got) ^ set(want))} differ"]
        return [d for k in sorted(want) for d in differences(got[k], want[k], f"{path}.{k}")]
    if isinstance(want, list) and isinstance(got, list):
        if len(got) != len(want):
            return [f"{path}: {len(got)} items != {len(want)}"]
        return [
            d
            for i, (g, w) in enumerate(zip(got, want, strict=True))
            for d in differences(g, w, f"{path}[{i}]")
        ]
    return [] if got == want and type(got) is type(want) else [f"{path}: {got!r} != {want!r}"]


def test_differences_hold_floats_to_a_tolerance_and_the_rest_exactly() -> None:
    want = {"kind": "fdir_alarm", "agent": 3, "t_ns": 10, "h": 0.4325829901777899, "ok": True}
    assert differences({**want, "h": 0.4325829901785009}, want) == []
    assert differences({**want, "h": 0.4326}, want)  # a real change of a float
    assert differences({**want, "agent": 2}, want)  # another agent
    assert differences({**want, "t_ns": 11}, want)  # another tick
    assert differences({**want, "ok": 1}, want)  # a bool is not an int
    assert differences({**want, "kind": "fdir_clear"}, want)
    assert differences([want], [want, want])  # an event more or less
    assert differences({k: v for k, v in want.items() if k != "ok"}, want)


def _run(name: str, out: Path) -> swarm_fdir.RunResult:
    return swarm_fdir.run(
        ROOT / "scenarios" / f"{name}.toml", out=out, in_process=True, no_viz=True
    )


def _reference(name: str) -> dict:
    with gzip.open(REFERENCE / f"{name}.json.gz", "rt") as fh:
        return json.load(fh)


@pytest.mark.parametrize(
    "name",
    [
        n if not n.startswith("paper") else pytest.param(n, marks=pytest.mark.gate)
        for n in SCENARIOS
    ],
)
def test_shipped_scenario_matches_stored_results(name: str, tmp_path: Path) -> None:
    result = _run(name, tmp_path)
    assert result.ok and result.paths.recording is None
    assert json.loads(result.paths.summary.read_text())["ticks"] == result.summary["ticks"]
    stored = json.loads(DIGESTS.read_text())[name]
    got = digest(result)
    assert got["n_events"] == stored["n_events"]
    # Always against the reference (so it cannot go stale beside the digests); the JSON round
    # trip because the reference was stored as JSON (tuples are lists there).
    found = differences(json.loads(json.dumps(content(result))), _reference(name))
    assert not found, f"{len(found)} differences, first: {found[:5]}"
    if got != stored:  # the same behaviour, not the same bits: another CPU's floating point
        print(f"{name}: equal to the reference within {REL_TOL:g}, not bit-identical")


if __name__ == "__main__" and "--update" in sys.argv:  # pragma: no cover
    import tempfile

    REFERENCE.mkdir(parents=True, exist_ok=True)
    table = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in SCENARIOS:
            result = _run(n, Path(tmp) / n)
            table[n] = digest(result)
            with gzip.GzipFile(REFERENCE / f"{n}.json.gz", "wb", mtime=0) as fh:
                fh.write(json.dumps(content(result), sort_keys=True).encode())
    DIGESTS.write_text(json.dumps(table, indent=2, sort_keys=True) + "\n")
    print(f"wrote {DIGESTS} and {REFERENCE}/")
