"""The public Python API: run a scenario from a notebook or a script, get its results back.

::

    import swarm_fdir

    s = swarm_fdir.load_scenario("scenarios/short.toml", overrides={"comms.drop_probability": 0.3})
    s = swarm_fdir.override(s, {"time.duration_s": 120.0})      # SI field names, re-validated
    r = swarm_fdir.run(s, out="runs/x", in_process=True)
    r.ok, r.summary["global"]["H_final"], [e for e in r.events if e["kind"] == "alarm_raised"]

Errors are exceptions, never ``SystemExit``: a bad scenario raises
:class:`swarm_fdir.ScenarioError` (one line naming the key and the fix), other bad input
(an unwritable ``out``, no viewer at ``viewer``, an ``out`` holding a previous run: pass
``force=True`` to overwrite it) :class:`swarm_fdir.wire.shell.BadInput`, worded with the
keyword arguments of :func:`run` (``force=True``, not the command line's ``--force``); both are
``ValueError`` and nothing has started when they are raised.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_fdir.app.options import RunOptions
from swarm_fdir.scenario import Scenario, ScenarioError
from swarm_fdir.scenario import load_scenario as _load_scenario
from swarm_fdir.wire.exitcodes import ExitCode
from swarm_fdir.wire.shell import BadInput

__all__ = ["RunPaths", "RunResult", "load_scenario", "override", "run"]


@dataclass(frozen=True)
class RunPaths:
    """Where a run's outputs are."""

    out: Path
    summary: Path
    events: Path
    recording: Path | None  # None with ``no_viz=True``


@dataclass(frozen=True)
class RunResult:
    """A finished run: exit code, the summary and events (as ``summary.json`` and
    ``events.jsonl`` hold them) and the paths of the outputs."""

    code: ExitCode
    summary: dict[str, Any]
    events: list[dict[str, Any]]
    paths: RunPaths

    @property
    def ok(self) -> bool:
        """The run completed (exit code 0)."""
        return self.code == ExitCode.OK


def load_scenario(
    path: str | os.PathLike[str],
    *,
    seed: int | None = None,
    overrides: Mapping[str, object] | None = None,
) -> Scenario:
    """Read and validate a scenario file; ``overrides`` are dotted keys in the file's own units
    (``{"sensor.fov_half_angle_deg": 15, "agents.count": 3}``), checked like the file itself."""
    return _load_scenario(path, seed=seed, overrides=overrides)


def override(scenario: Scenario, changes: Mapping[str, object]) -> Scenario:
    """A copy of ``scenario`` with dotted *field* names replaced (SI, as the dataclasses hold
    them: ``{"comms.drop_probability": 0.3, "seed": 3}``), via ``dataclasses.replace``.

    Derived fields follow their source: setting ``time.duration_s`` is all it takes; cross-section
    rules are checked again (:class:`ScenarioError` names the key). Keys in file units (degrees,
    kilometres) belong to :func:`load_scenario`'s ``overrides``.
    """
    result: Any = scenario
    for key, value in changes.items():
        result = _replace_path(result, key.split("."), value, key)
    assert isinstance(result, Scenario)
    return result


def _replace_path(obj: Any, path: list[str], value: object, key: str) -> Any:
    head, rest = path[0], path[1:]
    if not dataclasses.is_dataclass(obj) or head not in {f.name for f in dataclasses.fields(obj)}:
        raise ScenarioError(f"override {key}: no field {head!r} here", key=key)
    new = value if not rest else _replace_path(getattr(obj, head), rest, value, key)
    try:
        return dataclasses.replace(obj, **{head: new})  # type: ignore[type-var]
    except TypeError as exc:
        raise ScenarioError(f"override {key} = {value!r}: {exc}", key=key) from None


def run(
    scenario_or_path: Scenario | str | os.PathLike[str],
    *,
    out: str | os.PathLike[str] | None = None,
    seed: int | None = None,
    in_process: bool = False,
    overrides: Mapping[str, object] | None = None,
    no_viz: bool = False,
    quiet: bool = True,
    **options: Any,
) -> RunResult:
    """Run a scenario end to end and return its results.

    Args:
        scenario_or_path: a :class:`Scenario` or a scenario file.
        out: output directory (default: a new ``fdir-run-*`` directory under the system's
            temporary directory, kept).
        seed: overrides the scenario's seed.
        in_process: every core in this process, without Zenoh (same results); the default is
            the real thing: every node a process over Zenoh on loopback.
        overrides: dotted file keys (only with a path; see :func:`load_scenario`).
        no_viz: write no Rerun recording.
        quiet: decile progress lines instead of a bar.
        options: any other :class:`~swarm_fdir.app.options.RunOptions` field
            (``force=True``: overwrite a previous run in ``out``, its outputs only;
            ``realtime_factor``, ``barrier_timeout_s``, ``viewer``, ``router``, ``secure``, ...).

    Raises:
        ScenarioError, BadInput: before anything starts, in the words of these arguments.
    """
    from swarm_fdir.app.launcher import execute

    if isinstance(scenario_or_path, Scenario):
        if overrides:
            raise ScenarioError("overrides: give a file path, or use swarm_fdir.override()")
        scenario = scenario_or_path
        path = Path(".")
        if seed is not None:
            scenario = dataclasses.replace(scenario, seed=seed)
    else:
        path = Path(scenario_or_path)
        scenario = _load_scenario(path, seed=seed, overrides=overrides)
    out_dir = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="fdir-run-"))
    opts = RunOptions(
        scenario=path,
        out=out_dir,
        seed=None,
        in_process=in_process,
        no_viz=no_viz,
        quiet=quiet,
        **options,
    )
    try:
        result = execute(opts, scenario)
    except BadInput as exc:  # the launcher's words are the command line's: say them as arguments
        raise BadInput(api_words(str(exc))) from None
    events_path = out_dir / "events.jsonl"
    events = [json.loads(line) for line in events_path.read_text().splitlines() if line]
    recording = out_dir / "recording.rrd"
    return RunResult(
        code=ExitCode(result.code),
        summary=result.summary or {},
        events=events,
        paths=RunPaths(
            out=out_dir,
            summary=out_dir / "summary.json",
            events=events_path,
            recording=recording if recording.exists() else None,
        ),
    )


_FLAG = re.compile(r"--([a-z][a-z-]*)( |\b)")


def api_words(message: str) -> str:
    """A launcher message in the words of :func:`run`: each ``--flag`` that is a
    :class:`RunOptions` field becomes the keyword argument (``--out X`` -> ``out=X``, a
    switch ``--force`` -> ``force=True``); other text is left as it is."""
    fields = {f.name: f for f in dataclasses.fields(RunOptions)}

    def replace(match: re.Match[str]) -> str:
        name = match.group(1).replace("-", "_")
        field = fields.get(name) or fields.get(f"{name}_s")
        if field is None:
            return match.group(0)
        if field.type in ("bool", bool):
            return f"{field.name}=True{match.group(2)}"
        return f"{field.name}="

    return _FLAG.sub(replace, message)
