"""The one JSON sanitiser of the project (summary.json, events.jsonl, campaign files, the
resolved scenario).

Strict JSON has no NaN or infinity, and a run's numbers do hold them (an unbounded
communication radius, a metric of ``inf`` where nothing was expected). Two policies, chosen by
the caller, because the two kinds of file mean different things by them:

* ``non_finite="null"`` (outputs: ``summary.json``, ``events.jsonl``): a non-finite *result* is
  "no value" -> ``null``.
* ``non_finite="string"`` (configuration: the resolved scenario, campaign axes): ``inf`` is a
  *setting* that must read back -> ``"inf"`` / ``"-inf"`` (and ``"nan"``), which
  :func:`swarm_fdir.scenario.scenario_from_dict` and the campaign loader accept.

Dataclasses become dicts, tuples lists, mapping keys strings. Bottom layer: standard library only.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

NonFinite = Literal["null", "string"]


def _non_finite(x: float, policy: NonFinite) -> str | None:
    if policy == "null":
        return None
    if math.isnan(x):
        return "nan"
    return "inf" if x > 0 else "-inf"


def to_jsonable(value: Any, *, non_finite: NonFinite = "null") -> Any:
    """``value`` as plain JSON data (recursively), non-finite floats per ``non_finite``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else _non_finite(value, non_finite)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: to_jsonable(getattr(value, f.name), non_finite=non_finite)
            for f in dataclasses.fields(value)
        }
    if isinstance(value, dict):
        return {str(k): to_jsonable(v, non_finite=non_finite) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v, non_finite=non_finite) for v in value]
    return value
