"""Monte Carlo campaigns: ``fdir campaign CAMPAIGN --out DIR`` (docs/campaigns.md is the guide).

A campaign file (TOML) names a base scenario, fixed overrides (``[set]``) and axes to sweep
(``[axes]``, dotted scenario keys in file units, plus ``fault.type|agent|start_s|duration_s|
magnitude`` for the one injected fault). The grid is the product of the axes, in the order the
file lists them (the first axis varies slowest), with ``seeds`` runs per grid point (innermost).
Grid points with ``fault.type = "none"`` ignore the other ``fault.*`` axes and are listed once.

Seeding: with ``n`` runs in that order, run ``i`` gets the scenario seed drawn from
``numpy.random.SeedSequence(campaign_seed).spawn(n)[i]`` (:func:`run_seed`), so a campaign is
reproducible run by run.

Every grid point's scenario is validated before any run starts (:func:`load_campaign` raises one
:class:`CampaignError` line naming the key and the fix). Runs execute in-process (a worker pool
running :func:`sim.harness.run_in_process`), as real ``fdir run`` process trees on one shared
loopback ``fdir router``, or on a Dask distributed cluster; all give the same results. Each
finished run writes ``DIR/runs/<run_key>/result.json`` atomically; a re-run skips runs whose
result is ``ok`` for the same resolved scenario and retries failed ones. ``DIR/runs.parquet`` and
``DIR/runs.csv`` hold one row per run (:func:`results_table`).

Scoring (shared with ``bench/fdir_quality.py``): the ground's detector writes every report window
it evaluated (``[t_s, H_m, tau, anchored, tau_paper]``, ``ground.fdir.trace_row``); offline rules
re-score the same windows (:func:`first_alarm`) at any threshold scale, so ROC curves come from
the same runs without re-running.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import dataclasses
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comms.runtime import write_json_atomic
from inspection.scenario import (
    FAULT_TYPES,
    ScenarioError,
    parse_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

# ----------------------------------------------------------------------------------- constants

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

FAULT_AXES: tuple[str, ...] = ("type", "agent", "start_s", "duration_s", "magnitude")
SCENARIO_SECTIONS: tuple[str, ...] = ("orbit", "target", "sensor", "time", "comms", "fdir")
CAMPAIGN_KEYS: tuple[str, ...] = (
    "name",
    "base",
    "seed",
    "seeds",
    "detectors",
    "threshold_scales",
    "set",
    "axes",
)
MODES: tuple[str, ...] = ("in-process", "processes")
SEED_MAX = 2**63 - 1
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class CampaignError(ValueError):
    """A campaign that cannot run; the message is one line naming the key and the fix."""

    def __init__(self, message: str, *, key: str = "") -> None:
        super().__init__(" ".join(message.split()))
        self.key = key


# ----------------------------------------------------------------------------------- the file


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign.

    Attributes:
        index: position in the documented run order (grid order, seeds innermost).
        key: ``DIR/runs/<key>``: ``NNNN-<digest>``, the digest of the resolved scenario.
        point: axis -> value (file units; ``None`` for ``fault.*`` of a ``"none"`` point).
        seed_index: 0..seeds-1 within the grid point.
        seed: the scenario seed (from ``SeedSequence(campaign_seed).spawn(n)[index]``).
        scenario: ``scenario_to_dict`` of the run's resolved scenario (what workers run).
        toml: the run's scenario as a TOML document (what ``--mode processes`` runs).
        digest: SHA-256 of the resolved scenario (the identity a re-run checks).
    """

    index: int
    key: str
    point: dict[str, Any]
    seed_index: int
    seed: int
    scenario: dict[str, Any]
    toml: str
    digest: str


@dataclass(frozen=True)
class Campaign:
    """A validated campaign and its runs (in run order)."""

    path: Path
    name: str
    base: Path
    seed: int
    seeds: int
    detectors: tuple[str, ...]
    threshold_scales: tuple[float, ...]
    fixed: dict[str, Any]
    axes: dict[str, tuple[Any, ...]]
    runs: tuple[RunSpec, ...] = field(repr=False)


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"comms": {"radius_m": 1}}`` and ``{"comms.radius_m": 1}`` alike -> dotted keys."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


def _check_key(where: str, key: str) -> None:
    """A dotted key must name a scenario section key or a ``fault.*`` field."""
    section, _, leaf = key.partition(".")
    ok = (section == "fault" and leaf in FAULT_AXES) or (
        section in SCENARIO_SECTIONS and leaf and "." not in leaf
    )
    if not ok:
        raise CampaignError(
            f'{where}."{key}": not a scenario key; use "section.key" with section one of '
            f"{', '.join(SCENARIO_SECTIONS)} (docs/scenario.md), or "
            f"fault.{'|'.join(FAULT_AXES)}",
            key=f"{where}.{key}",
        )


def _is_scalar(v: object) -> bool:
    return isinstance(v, str | int | float | bool)


def run_seed(campaign_seed: int, n_runs: int) -> list[int]:
    """The scenario seeds of runs ``0..n-1``: ``SeedSequence(campaign_seed).spawn(n)``.

    Each child's first 64-bit word, shifted right by one bit (a scenario seed is < 2**63).
    """
    children = np.random.SeedSequence(campaign_seed).spawn(n_runs)
    return [int(c.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1)) for c in children]


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            raise ValueError("nan has no place in a scenario")
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string (JSON escapes are valid TOML escapes)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml_key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def _is_table_array(v: object) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


def to_toml(data: Mapping[str, Any], prefix: str = "") -> str:
    """A TOML document for ``data`` (tables, arrays of tables, scalars and scalar arrays)."""
    lines = [
        f"{_toml_key(k)} = {_toml_value(v)}"
        for k, v in data.items()
        if not isinstance(v, Mapping) and not _is_table_array(v)
    ]
    for k, v in data.items():
        name = f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k)
        if isinstance(v, Mapping):
            lines += ["", f"[{name}]", to_toml(v, name)]
        elif _is_table_array(v):
            for item in v:
                lines += ["", f"[[{name}]]", to_toml(item, name)]
    return "\n".join(line for line in lines if line is not None).strip("\n") + "\n"


def _apply(data: dict[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """The base document with dotted ``values`` set; ``fault.*`` replaces the fault plan."""
    doc = json.loads(json.dumps(data, allow_nan=True))  # deep copy (inf survives)
    fault = {k.split(".", 1)[1]: v for k, v in values.items() if k.startswith("fault.")}
    for key, value in values.items():
        section, _, leaf = key.partition(".")
        if section == "fault":
            continue
        if not isinstance(doc.get(section), dict):
            doc[section] = {}  # the scenario check names what is missing
        doc[section][leaf] = value
        if section == "time" and leaf in ("duration_s", "duration_orbits"):
            other = "duration_orbits" if leaf == "duration_s" else "duration_s"
            doc[section].pop(other, None)
    if fault:
        doc.pop("faults", None)
        if fault.get("type") != "none":
            doc["faults"] = [{k: v for k, v in fault.items() if v is not None}]
    return doc


def _digest(scenario_dict: Mapping[str, Any]) -> str:
    text = json.dumps(scenario_dict, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _where(exc: ScenarioError, axes: Mapping[str, Any], fixed: Mapping[str, Any]) -> str:
    """Which campaign entry a scenario error comes from."""
    key = exc.key.replace("faults[0].", "fault.")
    if key in axes:
        return f'axes."{key}"'
    if key in fixed:
        return f'set."{key}"'
    return "base"


def _list_of(
    path: Path, key: str, value: object, check: Callable[[object], bool], what: str
) -> tuple:
    if not isinstance(value, list) or not value or not all(check(v) for v in value):
        raise CampaignError(
            f"{path}: {key} = {value!r}: must be a non-empty list of {what}", key=key
        )
    if len(set(map(repr, value))) != len(value):
        raise CampaignError(f"{path}: {key}: a value is listed twice; list each once", key=key)
    return tuple(value)


def _grid(axes: Mapping[str, tuple]) -> list[dict[str, Any]]:
    """The grid points in run order (first axis slowest); ``"none"`` points listed once."""
    names = list(axes)
    points, seen = [], set()
    for combo in itertools.product(*(axes[n] for n in names)):
        point = dict(zip(names, combo, strict=True))
        if point.get("fault.type") == "none":
            point = {
                k: (None if k.startswith("fault.") and k != "fault.type" else v)
                for k, v in point.items()
            }
        ident = json.dumps(point, sort_keys=True, allow_nan=True)
        if ident not in seen:
            seen.add(ident)
            points.append(point)
    return points


def _read_base(p: Path, data: Mapping[str, Any]) -> tuple[Path, dict[str, Any]]:
    """The base scenario's path and raw TOML document."""
    base_raw = data.get("base")
    if not isinstance(base_raw, str) or not base_raw:
        raise CampaignError(
            f"{p}: base: missing or not a string; give the base scenario, "
            'e.g. base = "../default.toml"',
            key="base",
        )
    base = Path(base_raw) if Path(base_raw).is_absolute() else (p.resolve().parent / base_raw)
    try:
        return base, tomllib.loads(base.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        why = getattr(exc, "strerror", None) or exc
        raise CampaignError(
            f"{p}: base = {base_raw!r}: cannot read {base} ({why}); "
            "give a scenario path relative to the campaign file or absolute",
            key="base",
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{p}: base = {base_raw!r}: invalid TOML: {exc}", key="base") from None


def _int_key(p: Path, key: str, value: object, lo: int, hi: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CampaignError(f"{p}: {key} = {value!r}: must be an integer in {what}", key=key)
    return value


def _sweep_tables(p: Path, data: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, tuple]]:
    """``[set]`` (key -> value) and ``[axes]`` (key -> values), dotted keys checked."""
    tables = {}
    for section in ("set", "axes"):
        raw = data.get(section, {})
        if not isinstance(raw, Mapping):
            raise CampaignError(f"{p}: {section}: must be a table [{section}]", key=section)
        tables[section] = _flatten(raw)
        for key in tables[section]:
            _check_key(f"{p}: {section}", key)
    fixed = tables["set"]
    for key, value in fixed.items():
        if not _is_scalar(value):
            raise CampaignError(
                f'{p}: set."{key}" = {value!r}: must be a single value (sweep it in [axes])',
                key=f"set.{key}",
            )
    axes = {}
    for key, values in tables["axes"].items():
        if key in fixed:
            raise CampaignError(
                f'{p}: axes."{key}": also given in [set]; keep it in one of them', key=f"axes.{key}"
            )
        axes[key] = _list_of(p, f'axes."{key}"', values, _is_scalar, "values")
    return fixed, axes


def _check_fault_keys(p: Path, fixed: Mapping[str, Any], axes: Mapping[str, tuple]) -> None:
    """``fault.type`` values are known; a real fault has an agent and a start."""
    given = {**fixed, **{k: v[0] for k, v in axes.items()}}
    if not any(k.startswith("fault.") for k in given):
        return
    types = axes.get("fault.type", (fixed.get("fault.type"),))
    allowed = (*FAULT_TYPES, "none")
    for t in types:
        if t not in allowed:
            raise CampaignError(
                f"{p}: fault.type = {t!r}: must be one of " + " | ".join(f'"{x}"' for x in allowed),
                key="fault.type",
            )
    if any(t != "none" for t in types):
        for need in ("fault.agent", "fault.start_s"):
            if need not in given:
                raise CampaignError(
                    f'{p}: {need}: missing; a fault.type other than "none" needs '
                    f"{need} in [axes] or [set]",
                    key=need,
                )


def load_campaign(path: str | os.PathLike[str], *, seeds: int | None = None) -> Campaign:
    """Read a campaign file and validate every run's scenario.

    Args:
        path: the campaign TOML; ``base`` is resolved against its directory.
        seeds: if given, overrides the file's ``seeds`` (runs per grid point).

    Raises:
        CampaignError: one line naming the key and the fix (nothing has run).
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(f"{p}: cannot read campaign file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{p}: invalid TOML: {exc}") from None
    for k in data:
        if k not in CAMPAIGN_KEYS:
            raise CampaignError(
                f"{p}: {k}: unknown key; allowed: {', '.join(CAMPAIGN_KEYS)}", key=str(k)
            )
    base, base_data = _read_base(p, data)
    seed = _int_key(p, "seed", data.get("seed"), 0, SEED_MAX, "0..2**63-1")
    n_seeds = _int_key(
        p,
        "seeds",
        data.get("seeds") if seeds is None else seeds,
        1,
        100_000,
        "1..100000 (runs per grid point)",
    )
    name = data.get("name", p.stem)
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{p}: name = {name!r}: must be a non-empty string", key="name")
    detectors = _list_of(
        p,
        "detectors",
        data.get("detectors", list(DETECTORS)),
        lambda v: v in DETECTORS,
        "detector names among " + ", ".join(f'"{d}"' for d in DETECTORS),
    )
    scales = _list_of(
        p,
        "threshold_scales",
        data.get("threshold_scales", list(DEFAULT_SCALES)),
        lambda v: not isinstance(v, bool) and isinstance(v, int | float) and 0 < v < math.inf,
        "positive finite numbers",
    )
    fixed, axes = _sweep_tables(p, data)
    _check_fault_keys(p, fixed, axes)
    points = _grid(axes)
    n_runs = len(points) * n_seeds
    run_seeds = run_seed(seed, n_runs)
    base_dir = base.resolve().parent
    mesh = (
        base_data.get("target", {}).get("mesh")
        if isinstance(base_data.get("target"), Mapping)
        else None
    )
    if isinstance(mesh, str) and not mesh.startswith("builtin:") and not Path(mesh).is_absolute():
        base_data["target"]["mesh"] = str(base_dir / mesh)
    runs = []
    for gi, point in enumerate(points):
        doc = _apply(base_data, {**fixed, **point})
        try:
            scenario = parse_scenario(doc, base_dir=base_dir)
        except ScenarioError as exc:
            shown = {k: v for k, v in point.items() if v is not None}
            raise CampaignError(
                f"{p}: {_where(exc, axes, fixed)} (grid point {gi}: {shown}): {exc}", key=exc.key
            ) from None
        for si in range(n_seeds):
            index = gi * n_seeds + si
            resolved = scenario_to_dict(dataclasses.replace(scenario, seed=run_seeds[index]))
            digest = _digest(resolved)
            runs.append(
                RunSpec(
                    index=index,
                    key=f"{index:04d}-{digest[:10]}",
                    point=point,
                    seed_index=si,
                    seed=run_seeds[index],
                    scenario=resolved,
                    toml=to_toml({**doc, "seed": run_seeds[index]}),
                    digest=digest,
                )
            )
    _check_meshes({r.scenario["target"]["mesh"] for r in runs}, p)
    _check_toml(runs[::n_seeds], base_dir)  # one per grid point: seeds change only the seed
    return Campaign(
        path=p,
        name=name,
        base=base,
        seed=seed,
        seeds=n_seeds,
        detectors=detectors,
        threshold_scales=tuple(float(s) for s in scales),
        fixed=fixed,
        axes=axes,
        runs=tuple(runs),
    )


def _check_meshes(meshes: Iterable[str], path: Path) -> None:
    """Load each distinct mesh once (a bad mesh fails before any run)."""
    from inspection.target import TargetError, load_mesh

    for mesh in meshes:
        try:
            load_mesh(mesh)
        except (TargetError, OSError) as exc:
            raise CampaignError(
                f"{path}: target.mesh = {mesh!r}: {exc}", key="target.mesh"
            ) from None


def _check_toml(runs: Sequence[RunSpec], base_dir: Path) -> None:
    """The TOML written for ``--mode processes`` must read back as the same scenario."""
    for run in runs:
        again = scenario_to_dict(parse_scenario(tomllib.loads(run.toml), base_dir=base_dir))
        if again != run.scenario:  # pragma: no cover - a bug in to_toml
            raise CampaignError(f"run {run.key}: the scenario TOML does not read back the same")


# ----------------------------------------------------------------------------------- one run


def _agent_alarms(summary: Mapping[str, Any]) -> dict[str, list[dict]]:
    return {
        str(a["id"]): [
            {"t_s": al["t_s"], "type": al["type"], "evidence_t_s": al.get("evidence_t_s")}
            for al in a["alarms"]
        ]
        for a in summary["agents"]
    }


def collect(out: Path, summary: Mapping[str, Any], scenario) -> dict[str, Any]:
    """What a campaign keeps of a finished run: truth, alarms, the ground's windows, comms."""
    ground_part = out / "parts" / "ground.summary.json"
    ground = json.loads(ground_part.read_text()) if ground_part.exists() else {}
    return {
        "complete": bool(summary["complete"]),
        "ticks": summary["ticks"],
        "sim_time_s": summary["sim_time_s"],
        "orbits": summary["sim_time_s"] / scenario.orbit.period_s,
        "report_interval_s": scenario.fdir.report_interval_s,
        "persistence": scenario.fdir.persistence,
        "drop_probability": scenario.comms.drop_probability,
        "faults": [
            {"agent": f.agent, "type": f.type, "start_s": f.start_s, "magnitude": f.magnitude}
            for f in scenario.faults
        ],
        "comms": dict(summary["comms"]),
        "alarms": _agent_alarms(summary),
        "trace": ground.get("detector", {}).get("trace", {}),
        "process_errors": dict(summary.get("process_errors") or {}),
        "aborted": summary.get("aborted"),
    }


def _clear(out: Path) -> None:
    import shutil

    for name in ("parts", "events.jsonl", "summary.json"):
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def _in_process(job: Mapping[str, Any], out: Path) -> dict:
    from sim.harness import run_in_process
    from sim.outputs import build_summary, merge_events

    scenario = scenario_from_dict(job["scenario"])
    _clear(out)
    t0 = time.monotonic()
    result = run_in_process(scenario, out)
    merge_events(out, scenario.agents.count)
    return build_summary(
        out,
        scenario,
        job["run_id"],
        wall_time_s=time.monotonic() - t0,
        mode="in_process",
        process_errors={"sim": result.aborted} if result.aborted else {},
    )


def _tail(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return lines[-1][-300:] if lines else ""


def _processes(job: Mapping[str, Any], out: Path) -> dict:
    scenario_path = out / "scenario.toml"
    out.mkdir(parents=True, exist_ok=True)
    scenario_path.write_text(job["toml"])
    cmd = [sys.executable, "-m", "sim.cli", "run", str(scenario_path), "--out", str(out)]
    cmd += ["--router", job["router"], "--run-id", job["run_id"], "--no-viz", "--quiet"]
    proc = subprocess.run(
        cmd, capture_output=True, text=True, timeout=job.get("timeout_s"), check=False
    )
    if not (out / "summary.json").exists():
        raise RuntimeError(f"fdir run exited {proc.returncode}: {_tail(proc.stderr)}")
    summary = json.loads((out / "summary.json").read_text())
    if proc.returncode != 0:
        summary["process_errors"].setdefault(
            "fdir run", f"exit code {proc.returncode}: {_tail(proc.stderr)}"
        )
    return summary


class _RunDir:
    """The run's output directory, or a temporary one (cluster workers share no disk)."""

    def __init__(self, path: str | None) -> None:
        self.path = path
        self.tmp: tempfile.TemporaryDirectory | None = None

    def __enter__(self) -> Path:
        if self.path:
            Path(self.path).mkdir(parents=True, exist_ok=True)
            return Path(self.path)
        self.tmp = tempfile.TemporaryDirectory(prefix="fdir-campaign-")
        return Path(self.tmp.name)

    def __exit__(self, *exc: object) -> None:
        if self.tmp is not None:
            self.tmp.cleanup()


def execute_run(job: Mapping[str, Any]) -> dict[str, Any]:
    """Run one campaign run; never raises (a failure comes back as ``status = "failed"``).

    Args:
        job: ``key``, ``scenario`` (``scenario_to_dict``), ``toml``, ``mode`` (one of
            :data:`MODES`), ``run_id``, ``out_dir`` (``None``: a temporary directory), and for
            ``processes`` the ``router`` endpoint and an optional ``timeout_s``.

    Returns:
        ``key``, ``status`` (``ok``/``failed``), ``error``, ``wall_s``, ``mode`` and, when the run
        got far enough, what :func:`collect` keeps.
    """
    t0 = time.monotonic()
    raw: dict[str, Any] = {}
    try:
        with _RunDir(job.get("out_dir")) as out:
            summary = (_processes if job["mode"] == "processes" else _in_process)(job, out)
            raw = collect(out, summary, scenario_from_dict(job["scenario"]))
        problems = dict(raw["process_errors"])
        if not raw["complete"]:
            problems.setdefault("sim", f"incomplete run (aborted: {raw['aborted']})")
        error = "; ".join(f"{k}: {v}" for k, v in sorted(problems.items())) or None
    except Exception as exc:  # a failed run is recorded, never raised
        error = f"{type(exc).__name__}: {exc} [{_tail(traceback.format_exc())}]"
    return {
        "key": job["key"],
        "status": "ok" if error is None else "failed",
        "error": error,
        "wall_s": time.monotonic() - t0,
        "mode": job["mode"],
        **raw,
    }


# ----------------------------------------------------------------------------------- scoring


Window = tuple[float, float | None, float, float, float]
"""``(t_s, H_m or None, tau, anchored, tau_paper)`` of one report window."""


def _num(x: object) -> float:
    return math.inf if x is None else float(x)  # type: ignore[arg-type]


def decode_trace(rows: Iterable[Sequence[Any]]) -> list[Window]:
    """Windows from ``ground.fdir.trace_row`` rows (``"inf"`` strings, ``None`` thresholds)."""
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
    (project) or at its report window's time (offline rules).
    """
    fault = result["faults"][0] if result["faults"] else None
    start = fault["start_s"] if fault else -math.inf
    agents = sorted({*result["alarms"], *result["trace"]}, key=int)
    detected, delay, identified, false_alarms = None, None, None, 0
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
            if detected:
                delay, identified = t_first - start, kind
            elif t_first is not None:
                false_alarms += 1
        elif t_first is not None:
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
    orbits, delays, delays_s = 0.0, [], []
    for r in ok:
        o = outcome(r, rule, scale)
        orbits += r["orbits"]
        false_alarms += o.false_alarms
        if o.detected is not None:
            faulty += 1
        if o.detected:
            detected += 1
            delays.append(o.delay_s / r["report_interval_s"])
            delays_s.append(o.delay_s)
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
                f"| {name} | {drop:.1f} | {a['detection_rate']:.0%} ({a['detected']}/{a['faulty_runs']}) | "
                f"{a['false_alarms_per_orbit']:.2f} | {a['median_delay_intervals']:.1f} | "
                f"{a['worst_delay_intervals']:.1f} | {ident} |"
            )
    return lines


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


# ----------------------------------------------------------------------------------- the campaign


def _plain(value: Any) -> Any:
    """JSON-able with ``inf`` as ``"inf"`` (axis values such as ``comms.radius_m = inf``)."""
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def result_path(out: Path, spec: RunSpec) -> Path:
    """``DIR/runs/<run_key>/result.json``."""
    return out / "runs" / spec.key / "result.json"


def load_done(out: Path, spec: RunSpec) -> dict[str, Any] | None:
    """The stored result of ``spec`` if it finished ``ok`` for the same resolved scenario."""
    path = result_path(out, spec)
    try:
        stored = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if stored.get("status") == "ok" and stored.get("digest") == spec.digest:
        return stored
    return None


class Progress:
    """One line per finished run on stderr: done / total, failures, elapsed and ETA."""

    def __init__(self, total: int, skipped: int, stream=None) -> None:
        self.total, self.skipped = total, skipped
        self.done = self.failed = 0
        self.t0 = time.monotonic()
        self.stream = stream if stream is not None else sys.stderr

    def __call__(self, result: Mapping[str, Any]) -> None:
        """Count ``result`` and print the progress line."""
        self.done += 1
        self.failed += result["status"] != "ok"
        elapsed = time.monotonic() - self.t0
        left = self.total - self.skipped - self.done
        eta = elapsed / self.done * left
        status = "ok" if result["status"] == "ok" else f"FAILED: {result['error']}"
        print(
            f"campaign: {self.skipped + self.done}/{self.total} runs ({self.skipped} skipped, "
            f"{self.failed} failed) {elapsed:6.0f} s elapsed, ETA {eta:6.0f} s | "
            f"{result['key']} {result['wall_s']:.1f} s {status}",
            file=self.stream,
            flush=True,
        )


def _wait_port(port: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise RuntimeError(f"fdir router on 127.0.0.1:{port} did not come up in {timeout_s:.0f} s")


class Router:
    """``fdir router`` on a free loopback port for ``--mode processes`` (a context manager)."""

    def __init__(self, log_path: Path) -> None:
        from comms.bus import free_tcp_port

        self.port = free_tcp_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> Router:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, "w")  # noqa: SIM115 - owned by the child
        cmd = [sys.executable, "-m", "sim.cli", "router", "--listen", self.endpoint]
        self.proc = subprocess.Popen(cmd, stdout=log, stderr=log, start_new_session=True)
        log.close()
        try:
            _wait_port(self.port)
        except RuntimeError:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _job(spec: RunSpec, out: Path | None, mode: str, router: str | None) -> dict[str, Any]:
    return {
        "key": spec.key,
        "scenario": spec.scenario,
        "toml": spec.toml,
        "mode": mode,
        "run_id": f"c{spec.digest[:16]}-{os.urandom(4).hex()}",
        "out_dir": None if out is None else str(out / "runs" / spec.key / "run"),
        "router": router,
    }


def _failed(spec: RunSpec, mode: str, exc: BaseException) -> dict[str, Any]:
    return {
        "key": spec.key,
        "status": "failed",
        "error": f"worker: {type(exc).__name__}: {exc}",
        "wall_s": 0.0,
        "mode": mode,
    }


def _execute(
    todo: Sequence[RunSpec],
    out: Path,
    *,
    mode: str,
    workers: int,
    cluster: str | None,
    router: str | None,
    runner: Callable[[Mapping[str, Any]], dict],
    done: Callable[[RunSpec, dict], None],
) -> None:
    """Run ``todo`` inline, on a local pool or on a Dask cluster; ``done`` gets each result."""
    if cluster is not None:
        from distributed import Client, as_completed

        try:
            client = Client(cluster, timeout=30)
        except (OSError, TimeoutError) as exc:
            raise CampaignError(
                f"--cluster {cluster}: cannot reach the Dask scheduler ({exc}); "
                "start one with `dask scheduler` or check the address"
            ) from None
        with client:
            futures = {
                client.submit(
                    runner,
                    _job(s, None, mode, router),
                    pure=False,
                    key=f"fdir-{s.key}-{os.urandom(4).hex()}",
                ): s
                for s in todo
            }
            for fut in as_completed(futures):
                spec = futures[fut]
                try:
                    done(spec, fut.result())
                except Exception as exc:
                    done(spec, _failed(spec, mode, exc))
        return
    if workers <= 1:
        for spec in todo:
            try:
                result = runner(_job(spec, out, mode, router))
            except Exception as exc:
                result = _failed(spec, mode, exc)
            done(spec, result)
        return
    pool: cf.Executor
    if mode == "processes":  # the work happens in the fdir run process trees
        pool = cf.ThreadPoolExecutor(max_workers=workers)
    else:
        pool = cf.ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn")
        )
    with pool:
        futures = {pool.submit(runner, _job(s, out, mode, router)): s for s in todo}
        try:
            for fut in cf.as_completed(futures):
                spec = futures[fut]
                try:
                    done(spec, fut.result())
                except Exception as exc:
                    done(spec, _failed(spec, mode, exc))
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise


def run_campaign(
    campaign: Campaign,
    out: Path,
    *,
    mode: str = "in-process",
    workers: int = 1,
    cluster: str | None = None,
    runner: Callable[[Mapping[str, Any]], dict] = execute_run,
    stream=None,
) -> list[dict[str, Any]]:
    """Run every unfinished run of ``campaign`` and write the results table.

    Args:
        campaign: from :func:`load_campaign`.
        out: the campaign directory (``runs/``, ``runs.parquet``, ``runs.csv``, ``campaign.json``).
        mode: ``in-process`` or ``processes`` (one loopback ``fdir router`` for all runs).
        workers: runs at a time on this machine (1: one after the other, in this process).
        cluster: a Dask scheduler address (``tcp://HOST:PORT``); in-process runs only.
        runner: the function that executes one job (:func:`execute_run`; tests wrap it).
        stream: where progress goes (stderr).

    Returns:
        The results in run order (stored ones for skipped runs).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "campaign.json", campaign_manifest(campaign))
    results: dict[str, dict] = {}
    todo = []
    for spec in campaign.runs:
        stored = load_done(out, spec)
        if stored is None:
            todo.append(spec)
        else:
            results[spec.key] = stored
    progress = Progress(len(campaign.runs), len(campaign.runs) - len(todo), stream)
    print(
        f"campaign {campaign.name}: {len(campaign.runs)} runs, {len(todo)} to run "
        f"({mode}, {cluster or f'{workers} worker(s)'})",
        file=progress.stream,
        flush=True,
    )

    def done(spec: RunSpec, result: dict) -> None:
        record = {
            **result,
            "key": spec.key,
            "index": spec.index,
            "digest": spec.digest,
            "point": _plain(spec.point),
            "seed_index": spec.seed_index,
            "seed": spec.seed,
        }
        write_json_atomic(result_path(out, spec), record)
        results[spec.key] = json.loads(result_path(out, spec).read_text())
        progress(record)

    try:
        router = Router(out / "router.log") if todo and mode == "processes" else None
        with router or contextlib.nullcontext():
            _execute(
                todo,
                out,
                mode=mode,
                workers=workers,
                cluster=cluster,
                router=router.endpoint if router else None,
                runner=runner,
                done=done,
            )
    finally:
        ordered = [results[s.key] for s in campaign.runs if s.key in results]
        write_tables(out, results_table(campaign, results))
    return ordered


def campaign_manifest(campaign: Campaign) -> dict[str, Any]:
    """``DIR/campaign.json``: the campaign as loaded and its runs in order."""
    return {
        "name": campaign.name,
        "file": str(campaign.path.resolve()),
        "base": str(campaign.base.resolve()),
        "seed": campaign.seed,
        "seeds": campaign.seeds,
        "detectors": list(campaign.detectors),
        "threshold_scales": list(campaign.threshold_scales),
        "set": _plain(campaign.fixed),
        "axes": _plain({k: list(v) for k, v in campaign.axes.items()}),
        "runs": [
            {"index": r.index, "key": r.key, "point": _plain(r.point), "seed": r.seed}
            for r in campaign.runs
        ],
    }


COMMS_COLUMNS = ("sent", "delivered", "dropped_range", "dropped_random", "dropped_burst")


def results_table(campaign: Campaign, results: Mapping[str, Mapping[str, Any]]) -> list[dict]:
    """One row per run in run order: axes, seed, outcome, messages dropped, wall time, status.

    A run with no result yet has ``status = "missing"``.
    """
    rows = []
    for spec in campaign.runs:
        r = results.get(spec.key) or {"status": "missing"}
        fault = (r.get("faults") or [None])[0]
        row: dict[str, Any] = {"index": spec.index, "run_key": spec.key}
        row.update(spec.point)
        row.update(
            {
                "seed_index": spec.seed_index,
                "seed": spec.seed,
                "status": r["status"],
                "error": r.get("error"),
                "wall_s": r.get("wall_s"),
                "mode": r.get("mode"),
                "fault_type": fault["type"] if fault else ("none" if r["status"] == "ok" else None),
                "fault_agent": fault["agent"] if fault else None,
                "fault_start_s": fault["start_s"] if fault else None,
                "drop_probability": r.get("drop_probability"),
            }
        )
        ok = r["status"] == "ok"
        o = outcome(r) if ok else None
        row.update(
            {
                "detected": o.detected if o else None,
                "detection_t_s": (fault["start_s"] + o.delay_s) if o and o.detected else None,
                "detection_delay_s": o.delay_s if o else None,
                "identified_type": o.identified if o else None,
                "identified_correct": (o.identified == fault["type"]) if o and o.detected else None,
                "false_alarms": o.false_alarms if o else None,
                "first_alarm_agent": o.first_agent if o else None,
            }
        )
        for name in campaign.detectors:
            if name == "project":
                continue
            od = outcome(r, name) if ok else None
            row[f"{name}_detected"] = od.detected if od else None
            row[f"{name}_delay_s"] = od.delay_s if od else None
            row[f"{name}_false_alarms"] = od.false_alarms if od else None
        comms = r.get("comms") or {}
        for c in COMMS_COLUMNS:
            row[f"msgs_{c}"] = comms.get(c)
        row["sim_time_s"] = r.get("sim_time_s")
        row["orbits"] = r.get("orbits")
        rows.append(row)
    return rows


def write_tables(out: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """``DIR/runs.parquet`` (pyarrow) and ``DIR/runs.csv``, each written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    if not rows:
        return
    columns = list(rows[0])
    table = pa.Table.from_pylist([dict(r) for r in rows])
    tmp = out / ".runs.parquet.tmp"
    pq.write_table(table, tmp)
    os.chmod(tmp, 0o644)
    tmp.replace(out / "runs.parquet")
    tmp = out / ".runs.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: "" if v is None else v for k, v in r.items()})
    os.chmod(tmp, 0o644)
    tmp.replace(out / "runs.csv")


def stored_results(out: Path, campaign: Campaign) -> list[dict[str, Any]]:
    """Every stored result of ``campaign``'s runs (ok or failed), in run order."""
    rows = []
    for spec in campaign.runs:
        try:
            stored = json.loads(result_path(out, spec).read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if stored.get("digest") == spec.digest:
            rows.append(stored)
    return rows


def main_campaign(args) -> int:
    """``fdir campaign CAMPAIGN --out DIR``: validate everything, run, write tables and report.

    Returns 0 when every run is ok, 1 when some failed (they are recorded; re-run to retry).

    Raises:
        CampaignError: bad campaign or options (the CLI exits 2; nothing has run).
    """
    if args.workers < 1:
        raise CampaignError(f"--workers {args.workers}: must be at least 1", key="--workers")
    if args.cluster is not None and args.mode == "processes":
        raise CampaignError(
            "--cluster: runs on a cluster are in-process; drop --mode processes", key="--cluster"
        )
    if args.cluster is not None and not args.cluster.startswith(("tcp://", "tls://", "inproc://")):
        raise CampaignError(
            f"--cluster {args.cluster}: give a Dask scheduler address such as tcp://HOST:8786",
            key="--cluster",
        )
    campaign = load_campaign(args.campaign, seeds=args.seeds)
    out = Path(args.out)
    from sim.launcher import _check_out_dir

    _check_out_dir(out)  # one line and exit 2 if it cannot be written
    t0 = time.monotonic()
    try:
        results = run_campaign(
            campaign, out, mode=args.mode, workers=args.workers, cluster=args.cluster
        )
    except KeyboardInterrupt:
        print("fdir: campaign interrupted; re-run the same command to resume", file=sys.stderr)
        return 130
    failed = [r for r in results if r["status"] != "ok"]
    if not args.no_report:
        from sim.campaign_report import headline_lines, write_report

        index = write_report(out, campaign)
        print("\n".join(headline_lines(by_drop(results))), file=sys.stderr)
        print(f"fdir: report written to {index}", file=sys.stderr)
    print(
        f"fdir: campaign {campaign.name}: {len(results) - len(failed)}/{len(campaign.runs)} runs "
        f"ok, {len(failed)} failed, {time.monotonic() - t0:.0f} s wall; results in "
        f"{out / 'runs.parquet'} and {out / 'runs.csv'}",
        file=sys.stderr,
    )
    return EXIT_OK if not failed else EXIT_FAILED
