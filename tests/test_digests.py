"""Same scenario, same seed, same results: events and summaries of the shipped scenarios are
identical to stored digests (made before the package restructuring, in-process).

A change of these digests is a change of behaviour: it must be deliberate, explained in the
commit, and the digests regenerated with ``python tests/test_digests.py --update``. The runs go
through the public Python API (``swarm_fdir.run``), so this also tests that it runs a scenario.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import pytest

import swarm_fdir
from swarm_fdir.app.outputs import comparable

ROOT = Path(__file__).resolve().parents[1]
DIGESTS = Path(__file__).parent / "data" / "digests.json"
SCENARIOS = ("short", "default", "paper_actuator_attack_1", "paper_actuator_attack_2")


def _canon(obj: object) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()


def digest(result: swarm_fdir.RunResult) -> dict:
    """Digests of a run's events and of its summary without wall-clock and identity fields."""
    summary = comparable(result.summary)
    return {
        "events": hashlib.sha256(_canon(result.events)).hexdigest(),
        "summary": hashlib.sha256(_canon(summary)).hexdigest(),
        "n_events": len(result.events),
        "H_final": summary["global"]["H_final"],
    }


def _run(name: str, out: Path) -> swarm_fdir.RunResult:
    return swarm_fdir.run(
        ROOT / "scenarios" / f"{name}.toml", out=out, in_process=True, no_viz=True
    )


@pytest.mark.parametrize("name", SCENARIOS)
def test_shipped_scenario_matches_stored_digest(name: str, tmp_path: Path) -> None:
    result = _run(name, tmp_path)
    assert result.ok and result.paths.recording is None
    assert json.loads(result.paths.summary.read_text())["ticks"] == result.summary["ticks"]
    stored = json.loads(DIGESTS.read_text())[name]
    got = digest(result)
    assert got["n_events"] == stored["n_events"]
    assert got["H_final"] == stored["H_final"]
    assert got == stored


if __name__ == "__main__" and "--update" in sys.argv:  # pragma: no cover
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        table = {n: digest(_run(n, Path(tmp) / n)) for n in SCENARIOS}
    DIGESTS.write_text(json.dumps(table, indent=2, sort_keys=True) + "\n")
    print(f"wrote {DIGESTS}")
