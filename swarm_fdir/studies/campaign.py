"""Monte Carlo campaigns: ``fdir campaign CAMPAIGN --out DIR`` (docs/campaigns.md is the guide).

A campaign file (TOML) names a base scenario, fixed overrides (``[set]``) and axes to sweep
(``[axes]``, dotted scenario keys in file units, plus ``fault.type|agent|start_s|duration_s|
magnitude`` for the one injected fault). The grid is the product of the axes, in the order the
file lists them (the first axis varies slowest), with ``seeds`` runs per grid point (innermost).
Grid points with ``fault.type = "none"`` ignore the other ``fault.*`` axes and are listed once.

Seeding: with ``n`` runs in that order, run ``i`` gets the scenario seed drawn from
``numpy.random.SeedSequence(campaign_seed).spawn(n)[i]`` (:func:`run_seed`), so a campaign is
reproducible run by run. With ``seeding = "common"`` (common random numbers) the run with seed
index ``s`` of *every* grid point gets ``SeedSequence(campaign_seed).spawn(seeds)[s]``: the same
geometry, noise and POIs at every point, so a difference between two points (drop
probabilities, fault types) is theirs and not the seeds' -- the paired comparison of Monte Carlo
practice, with less variance for the same number of runs; and seeds no longer shift when an
axis value is added.

Every grid point's scenario is validated before any run starts (:func:`load_campaign` raises one
:class:`CampaignError` line naming the key and the fix). Runs execute in-process (a worker pool
running :func:`swarm_fdir.app.harness.run_in_process`), as real ``fdir run`` process trees on one shared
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

import dataclasses
import hashlib
import itertools
import json
import math
import os
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from swarm_fdir.jsonsafe import to_jsonable
from swarm_fdir.scenario import (
    FAULT_TYPES,
    STUDIED_FAULT_TYPES,
    ScenarioError,
    apply_overrides,
    parse_scenario,
    scenario_to_dict,
)
from swarm_fdir.scenario.parse import TABLE_KEYS
from swarm_fdir.studies.scoring import DEFAULT_SCALES, DETECTORS

FAULT_AXES: tuple[str, ...] = ("type", "agent", "start_s", "duration_s", "magnitude", "mode")
SCENARIO_SECTIONS: tuple[str, ...] = tuple(TABLE_KEYS)  # the scenario schema's plain tables
CAMPAIGN_KEYS: tuple[str, ...] = (
    "name",
    "base",
    "seed",
    "seeds",
    "seeding",
    "detectors",
    "threshold_scales",
    "set",
    "axes",
    "suite",
)
SUITE_KEYS: tuple[str, ...] = ("first_seed", "count", "faults", "duration_orbits", "max_cost")
MODES: tuple[str, ...] = ("in-process", "processes")
SEED_MAX = 2**63 - 1
SEEDINGS: tuple[str, ...] = ("per_run", "common")
"""``seeding``: a seed of its own per run (the default), or one per seed index (module doc)."""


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
        seed: the scenario seed (``SeedSequence(campaign_seed).spawn(n)[index]``, or
            ``.spawn(seeds)[seed_index]`` with ``seeding = "common"``).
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
    seeding: str = "per_run"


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


def to_toml(data: Mapping[str, Any]) -> str:
    """A scenario document as TOML text (``tomli-w``; ``inf`` stays ``inf``)."""
    return tomli_w.dumps(dict(data))


def _apply(data: dict[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """The base document with dotted ``values`` set; ``fault.*`` replaces the fault plan."""
    fault = {k.split(".", 1)[1]: v for k, v in values.items() if k.startswith("fault.")}
    doc = apply_overrides(data, {k: v for k, v in values.items() if not k.startswith("fault.")})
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
    data = _read_campaign_file(p)
    seeding = _seeding(p, data)
    if "suite" in data:
        return _suite_campaign(p, data)
    base, base_data = _read_base(p, data)
    seed, n_seeds, name = _grid_header(p, data, seeds)
    detectors, scales = _detector_keys(p, data)
    fixed, axes = _sweep_tables(p, data)
    _check_fault_keys(p, fixed, axes)
    points = _grid(axes)
    base_dir = base.resolve().parent
    _mesh_from(base_data, base_dir)
    seeds_by_point = _grid_seeds(seed, n_seeds, len(points), seeding)
    runs = _grid_runs(p, base_data, base_dir, fixed, axes, points, seeds_by_point)
    _check_meshes({r.scenario["target"]["mesh"] for r in runs}, p)
    _check_toml(runs[::n_seeds], base_dir)  # one per grid point: seeds change only the seed
    return Campaign(
        path=p,
        name=name,
        base=base,
        seed=seed,
        seeds=n_seeds,
        detectors=detectors,
        threshold_scales=scales,
        fixed=fixed,
        axes=axes,
        runs=tuple(runs),
        seeding=seeding,
    )


def _grid_header(p: Path, data: Mapping[str, Any], seeds: int | None) -> tuple[int, int, str]:
    """A grid campaign's ``seed``, ``seeds`` (or the ``seeds`` override) and ``name``."""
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
    return seed, n_seeds, name


def _read_campaign_file(p: Path) -> dict[str, Any]:
    """The campaign file's TOML tables, its top-level keys checked against ``CAMPAIGN_KEYS``."""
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
    return data


def _seeding(p: Path, data: Mapping[str, Any]) -> str:
    """``seeding`` (``"per_run"`` by default, or ``"common"``); a suite campaign takes none."""
    seeding = data.get("seeding", "per_run")
    if seeding not in SEEDINGS:
        raise CampaignError(
            f'{p}: seeding = {seeding!r}: must be "per_run" (a seed per run) or "common" '
            "(one per seed index, shared by every grid point)",
            key="seeding",
        )
    if "suite" in data and "seeding" in data:
        raise CampaignError(
            f"{p}: seeding: a suite campaign's runs are its cases' own seeds; drop it",
            key="seeding",
        )
    return str(seeding)


def _detector_keys(p: Path, data: Mapping[str, Any]) -> tuple[tuple[str, ...], tuple[float, ...]]:
    """``detectors`` (the variants compared) and ``threshold_scales`` (the ROC sweep)."""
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
    return detectors, tuple(float(s) for s in scales)


def _grid_seeds(seed: int, n_seeds: int, n_points: int, seeding: str) -> list[list[int]]:
    """Each grid point's run seeds, by seed index (``docs/campaigns.md``, "Runs, order and seeds")."""
    if seeding == "common":  # the run of seed index s of every point: the s-th seed
        return [run_seed(seed, n_seeds)] * n_points
    every = run_seed(seed, n_points * n_seeds)
    return [every[g * n_seeds : (g + 1) * n_seeds] for g in range(n_points)]


def _mesh_from(base_data: dict[str, Any], base_dir: Path) -> None:
    """Make the base scenario's relative mesh path absolute (relative to the base's folder)."""
    mesh = (
        base_data.get("target", {}).get("mesh")
        if isinstance(base_data.get("target"), Mapping)
        else None
    )
    if isinstance(mesh, str) and not mesh.startswith("builtin:") and not Path(mesh).is_absolute():
        base_data["target"]["mesh"] = str(base_dir / mesh)


def _grid_runs(
    p: Path,
    base_data: dict[str, Any],
    base_dir: Path,
    fixed: Mapping[str, Any],
    axes: Mapping[str, Any],
    points: Sequence[dict[str, Any]],
    seeds_by_point: Sequence[Sequence[int]],
) -> list[RunSpec]:
    """Every run of the grid in run order: each point's scenario, validated once, at its seeds."""
    runs: list[RunSpec] = []
    for gi, (point, run_seeds) in enumerate(zip(points, seeds_by_point, strict=True)):
        doc = _apply(base_data, {**fixed, **point})
        try:
            scenario = parse_scenario(doc, base_dir=base_dir)
        except ScenarioError as exc:
            shown = {k: v for k, v in point.items() if v is not None}
            raise CampaignError(
                f"{p}: {_where(exc, axes, fixed)} (grid point {gi}: {shown}): {exc}", key=exc.key
            ) from None
        for si, seed in enumerate(run_seeds):
            resolved = scenario_to_dict(dataclasses.replace(scenario, seed=seed))
            toml = to_toml({**doc, "seed": seed})
            runs.append(_run_spec(len(runs), point, si, seed, resolved, toml))
    return runs


def _run_spec(
    index: int,
    point: dict[str, Any],
    seed_index: int,
    seed: int,
    resolved: dict[str, Any],
    toml: str,
) -> RunSpec:
    """A run, keyed ``NNNN-<digest>`` by its index and its resolved scenario's digest."""
    digest = _digest(resolved)
    return RunSpec(
        index=index,
        key=f"{index:04d}-{digest[:10]}",
        point=point,
        seed_index=seed_index,
        seed=seed,
        scenario=resolved,
        toml=toml,
        digest=digest,
    )


def _suite_campaign(p: Path, data: Mapping[str, Any]) -> Campaign:
    """A campaign over the generalization suite (``[suite]``, :mod:`swarm_fdir.studies.suite`).

    ``first_seed``, ``count`` (cases), ``faults`` (``"each"``: fault-free plus every type per
    case; ``"drawn"``: the case's own draw; or a list of types), ``duration_orbits`` (2) and
    ``max_cost`` (skip cases above this agent-tick count; the next seeds fill in). The
    procedural meshes are written under the system's temporary directory (named by content).
    """

    from swarm_fdir.studies import suite

    raw = data["suite"]
    if not isinstance(raw, Mapping):
        raise CampaignError(f"{p}: suite: must be a table [suite]", key="suite")
    for k in raw:
        if k not in SUITE_KEYS:
            raise CampaignError(
                f"{p}: suite.{k}: unknown key; allowed: {', '.join(SUITE_KEYS)}", key=f"suite.{k}"
            )
    first = _int_key(p, "suite.first_seed", raw.get("first_seed", 0), 0, SEED_MAX, "0..2**63-1")
    count = _int_key(p, "suite.count", raw.get("count"), 1, 100_000, "1..100000")
    faults_raw = raw.get("faults", "each")
    if faults_raw == "each":
        faults: tuple[str | None, ...] = ("none", *STUDIED_FAULT_TYPES)
    elif faults_raw == "drawn":
        faults = (None,)
    else:
        faults = _list_of(
            p,
            "suite.faults",
            faults_raw,
            lambda v: v in ("none", *FAULT_TYPES),
            '"each", "drawn" or a list of fault types and "none"',
        )
    orbits = raw.get("duration_orbits", 2.0)
    if isinstance(orbits, bool) or not isinstance(orbits, int | float) or not 0 < orbits <= 100:
        raise CampaignError(
            f"{p}: suite.duration_orbits = {orbits!r}: must be a number in (0, 100]",
            key="suite.duration_orbits",
        )
    max_cost = raw.get("max_cost", math.inf)
    if isinstance(max_cost, bool) or not isinstance(max_cost, int | float) or max_cost <= 0:
        raise CampaignError(
            f"{p}: suite.max_cost = {max_cost!r}: must be a positive number", key="suite.max_cost"
        )
    try:
        seeds = suite.seeds_within(
            first, count, max_cost, duration_orbits=float(orbits), probe=faults[0]
        )
    except ValueError:
        raise CampaignError(
            f"{p}: suite.max_cost = {max_cost!r}: too few cases are that cheap",
            key="suite.max_cost",
        ) from None
    runs: list[RunSpec] = []
    for case_seed in seeds:
        for fault in faults:
            c = suite.case(case_seed, fault, duration_orbits=float(orbits))
            doc = suite.scenario_doc(c)
            try:
                scenario = parse_scenario(doc, base_dir=p.resolve().parent)
            except ScenarioError as exc:  # a generator bug: say which case
                raise CampaignError(f"{p}: suite case {case_seed} ({fault}): {exc}") from None
            point = {"suite.case": case_seed, "fault.type": c.fault}
            resolved = scenario_to_dict(scenario)
            runs.append(_run_spec(len(runs), point, 0, scenario.seed, resolved, to_toml(doc)))
    name = data.get("name", p.stem)
    return Campaign(
        path=p,
        name=str(name),
        base=p,
        seed=first,
        seeds=1,
        detectors=tuple(data.get("detectors", DETECTORS)),
        threshold_scales=tuple(float(x) for x in data.get("threshold_scales", DEFAULT_SCALES)),
        fixed={f"suite.{k}": v for k, v in raw.items() if _is_scalar(v)},
        axes={"fault.type": tuple(f or "drawn" for f in faults)},
        runs=tuple(runs),
    )


def _check_meshes(meshes: Iterable[str], path: Path) -> None:
    """Load each distinct mesh once (a bad mesh fails before any run)."""
    from swarm_fdir.inspection.target import TargetError, load_mesh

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


# ----------------------------------------------------------------------------------- stored results


def _plain(value: Any) -> Any:
    """JSON-able with ``inf`` as ``"inf"`` (axis values such as ``comms.radius_m = inf``)."""
    return to_jsonable(value, non_finite="string")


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
