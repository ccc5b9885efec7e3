"""The one JSON sanitiser: outputs write non-finite numbers as null, configuration as strings
that read back."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

from swarm_fdir.jsonsafe import to_jsonable
from swarm_fdir.scenario import load_scenario, scenario_from_dict, scenario_to_dict


@dataclass(frozen=True)
class _Rec:
    x: float
    v: tuple[float, ...]


def test_outputs_policy_is_strict_json_with_null() -> None:
    data = {"a": math.inf, 1: [math.nan, -math.inf, 2.5], "r": _Rec(math.inf, (1.0, math.nan))}
    out = to_jsonable(data)
    assert out == {"a": None, "1": [None, None, 2.5], "r": {"x": None, "v": [1.0, None]}}
    json.dumps(out, allow_nan=False)  # raises on NaN/inf


def test_configuration_policy_reads_back() -> None:
    out = to_jsonable({"radius_m": math.inf, "lo": -math.inf, "n": math.nan}, non_finite="string")
    assert out == {"radius_m": "inf", "lo": "-inf", "n": "nan"}


def test_resolved_scenario_with_infinite_radius_round_trips(tmp_path) -> None:
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    s = load_scenario(root / "scenarios" / "short.toml", overrides={"comms.radius_m": math.inf})
    d = scenario_to_dict(s)
    assert d["comms"]["radius_m"] == "inf"
    assert scenario_from_dict(json.loads(json.dumps(d, allow_nan=False))) == s
