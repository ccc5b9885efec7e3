"""Loading a scenario file: a TOML scenario (:mod:`.parse`) or a resolved one (``.json``,
:mod:`.codec`), with dotted overrides and the ``--seed`` override."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path

from swarm_fdir.scenario.codec import scenario_from_dict
from swarm_fdir.scenario.model import Scenario, ScenarioError
from swarm_fdir.scenario.parse import (
    _check_seed,
    apply_overrides,
    check_scenario_file,
    parse_scenario,
    read_scenario_document,
)


def load_scenario(
    path: str | os.PathLike[str],
    *,
    seed: int | None = None,
    overrides: Mapping[str, object] | None = None,
) -> Scenario:
    """Read and validate a scenario file.

    Args:
        path: the TOML file; a relative ``target.mesh`` is resolved against its directory.
            A ``.json`` file holds a *resolved* scenario (:func:`scenario_to_dict`, SI units), as
            the launcher ships a scenario built in Python to its child processes.
        seed: if given, overrides the file's ``seed`` (``fdir run --seed N``).
        overrides: dotted keys in file units set before validation (:func:`apply_overrides`);
            errors name the key as if it were in the file. Not for ``.json`` files.

    Raises:
        ScenarioError: unreadable file, TOML syntax error or invalid content (one line).
    """
    p = Path(path)
    if p.suffix == ".json":
        check_scenario_file(p)
        try:
            scenario = scenario_from_dict(json.loads(p.read_text(encoding="utf-8")))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ScenarioError(f"{p}: cannot read resolved scenario: {exc}") from None
        if overrides:
            raise ScenarioError(f"{p}: overrides apply to TOML scenario files only")
    else:
        data = read_scenario_document(p)
        if overrides:
            data = apply_overrides(data, overrides)
        scenario = parse_scenario(data, base_dir=p.resolve().parent)
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=_check_seed(seed, "seed (--seed)"))
    return scenario
