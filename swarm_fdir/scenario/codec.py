"""The resolved scenario as a JSON-able dict and back (summary.json, shipping to workers), and TOML."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Final

from swarm_fdir.inspection.orbits import Pro
from swarm_fdir.jsonsafe import to_jsonable
from swarm_fdir.scenario.model import (
    CLAIM_PROOFS,
    DRIFT_TESTS,
    DYNAMICS,
    EVIDENCE,
    FAULT_MODES,
    FAULT_TYPES,
    IMPROVED_TESTS,
    LIAR_MODES,
    SCHEMA_VERSION,
    THRESHOLD_RULES,
    AgentsConfig,
    CommsConfig,
    FaultSpec,
    FdirConfig,
    OrbitConfig,
    PlanningConfig,
    RecoveryConfig,
    Scenario,
    SensorConfig,
    TargetConfig,
    TimeConfig,
)
from swarm_fdir.scenario.parse import (
    _TOP_KEYS,
    _check_seed,
    _is_number,
    _Table,
)

# --------------------------------------------------------------------------------------------
# to / from a JSON-able dict (summary.json, shipping the resolved scenario)


def _to_plain(value: object) -> object:
    """Dataclasses -> dicts, tuples -> lists, ``inf`` -> ``"inf"`` (:mod:`swarm_fdir.jsonsafe`)."""
    return to_jsonable(value, non_finite="string")


_OFF_BY_DEFAULT: Final[Mapping[str, Mapping[str, object]]] = MappingProxyType(
    {
        "sensor": MappingProxyType({"nav_gm_sigma_m": 0.0, "nav_gm_tau_s": 600.0}),
        "fdir": MappingProxyType(
            {"evidence": "full"}  # claim_proofs, drift_test, improved_test: always written
            # (their file defaults changed on 2026-12-24; a summary without them ran "share",
            # "trend", "window")
        ),
        "faults": MappingProxyType({"ramp_s": 0.0, "colluding_with": -1}),
        "recovery": MappingProxyType(
            {
                "replan": False,
                "replan_lead_s": 30.0,
                "replan_attempts": 3,
                "replan_start": "report",
                "bias_windows": 1,
            }
        ),
        "planning": MappingProxyType(
            {
                "station_keeping_s": 0.0,
                "station_keeping_tolerance_m": 0.0,
                "station_keeping_orbits": 0.1,
                "station_keeping_impulses": 3,
                "objective": "time",
            }
        ),
    }
)
"""Keys written only when they differ from their default (issue 36's additions, all off by
default): a scenario that does not use them resolves to the same dict, and so the same summary
digest, as before they existed; :func:`scenario_from_dict` fills them back in."""


_RECOVERY_AS_WRITTEN: Final[Mapping[str, object]] = MappingProxyType(
    {"enabled": False, "check_passivation": False, "avoid_collisions": False}
)
"""What a resolved dict without these ``recovery`` keys ran: until 2026-12-24 recovery was off by
default and the section (then ``check_passivation``) was written only when set; collision
avoidance came that evening. Their defaults are now on, so a dict written since always carries
them, and an older one reads as it ran."""


def _drop_defaults(table: dict[str, Any], defaults: Mapping[str, object]) -> dict[str, Any]:
    """``table`` without the keys of ``defaults`` that hold their default value."""
    return {k: v for k, v in table.items() if k not in defaults or v != defaults[k]}


def scenario_to_dict(scenario: Scenario) -> dict[str, Any]:
    """The resolved scenario as a JSON-able dict (SI units, ``inf`` as ``"inf"``).

    Layout: ``{"schema_version": 1, "name", "seed", "orbit": {...}, ..., "agents": {"count",
    "pros": [{...}]}, "faults": [{...}]}``, field names as in the dataclasses.
    :func:`scenario_from_dict` is the exact inverse.
    """
    out = _to_plain(scenario)
    assert isinstance(out, dict)
    # always written since recovery became the default (``_RECOVERY_AS_WRITTEN``): ``enabled``
    # and ``check_passivation`` always, issue 33/34's re-plan keys only when set
    out["recovery"] = _drop_defaults(out["recovery"], _OFF_BY_DEFAULT["recovery"])
    if scenario.planning == PlanningConfig():  # a scenario without [planning] reads as before
        del out["planning"]
    else:  # the station-keeping keys only when set: a planning run resolves as before
        out["planning"] = _drop_defaults(out["planning"], _OFF_BY_DEFAULT["planning"])
    out["sensor"] = _drop_defaults(out["sensor"], _OFF_BY_DEFAULT["sensor"])
    out["fdir"] = _drop_defaults(out["fdir"], _OFF_BY_DEFAULT["fdir"])
    out["faults"] = [_drop_defaults(f, _OFF_BY_DEFAULT["faults"]) for f in out["faults"]]
    return {"schema_version": SCHEMA_VERSION, **out}


_SECTIONS: Final[Mapping[str, type]] = MappingProxyType(
    {
        "orbit": OrbitConfig,
        "target": TargetConfig,
        "sensor": SensorConfig,
        "time": TimeConfig,
        "comms": CommsConfig,
        "fdir": FdirConfig,
    }
)


_CHOICES: Final[Mapping[str, tuple[str, ...]]] = MappingProxyType(
    {
        "Dynamics": DYNAMICS,
        "FaultType": FAULT_TYPES,
        "ThresholdRule": THRESHOLD_RULES,
        "LiarMode": LIAR_MODES,
        "FaultModeName": FAULT_MODES,
        "ClaimProofs": CLAIM_PROOFS,
        "Evidence": EVIDENCE,
        "DriftTest": DRIFT_TESTS,
        "ImprovedTest": IMPROVED_TESTS,
    }
)


def _plain_fields(cls: type, obj: object, path: str) -> dict[str, Any]:
    """Read the scalar fields of ``cls`` from ``obj`` (a dict from :func:`scenario_to_dict`)."""
    names = tuple(f.name for f in dataclasses.fields(cls))
    t = _Table(obj, path, names)
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in t.data and f.default is not dataclasses.MISSING:
            out[f.name] = f.default  # a key added later: older summaries still read
            continue
        value = t.raw(f.name)
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        if kind in _CHOICES:
            out[f.name] = t.choice(f.name, _CHOICES[kind])
        elif kind == "int":
            out[f.name] = t.integer(f.name)
        elif kind == "bool":
            if not isinstance(value, bool):
                raise t.fail(f.name, value, "must be true or false")
            out[f.name] = value
        elif kind == "float":
            if value == "inf":
                value = math.inf
            elif value == "-inf":
                value = -math.inf
            if not _is_number(value) or math.isnan(float(value)):  # type: ignore[arg-type]
                raise t.fail(f.name, value, 'must be a number or "inf"')
            out[f.name] = float(value)  # type: ignore[arg-type]
        else:
            if not isinstance(value, str):
                raise t.fail(f.name, value, "must be a string")
            out[f.name] = value
    return out


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Rebuild a :class:`Scenario` from :func:`scenario_to_dict` output (exact inverse).

    The dict is checked for structure (keys, types, schema version) and the cross-section
    invariants; value ranges were validated when the scenario was first parsed. The mesh path is
    not re-checked (a child process on another host may mount it elsewhere).

    Raises:
        ScenarioError: wrong layout or version.
    """
    top = _Table(data, "", ("schema_version", *_TOP_KEYS))
    version = top.raw("schema_version")
    if version != SCHEMA_VERSION:
        raise top.fail("schema_version", version, f"must be {SCHEMA_VERSION}")
    name = top.raw("name")
    if not isinstance(name, str):
        raise top.fail("name", name, "must be a string")
    sections = {key: cls(**_plain_fields(cls, top.raw(key), key)) for key, cls in _SECTIONS.items()}
    agents_t = _Table(top.raw("agents"), "agents", ("count", "pros"))
    pros_raw = agents_t.raw("pros")
    if not isinstance(pros_raw, list):
        raise agents_t.fail("pros", pros_raw, "must be a list of PRO objects")
    agents = AgentsConfig(
        count=agents_t.integer("count", lo=1),
        pros=tuple(
            Pro(**_plain_fields(Pro, p, f"agents.pros[{i}]")) for i, p in enumerate(pros_raw)
        ),
    )
    faults_raw = top.raw("faults")
    if not isinstance(faults_raw, list):
        raise top.fail("faults", faults_raw, "must be a list of fault objects")
    faults = tuple(
        FaultSpec(**_plain_fields(FaultSpec, f, f"faults[{i}]")) for i, f in enumerate(faults_raw)
    )
    recovery_raw = top.raw("recovery", {})
    if isinstance(recovery_raw, Mapping):  # the keys an older dict left out, as it ran
        recovery_raw = {**_RECOVERY_AS_WRITTEN, **recovery_raw}
    planning_raw = data.get("planning")
    planning = (
        PlanningConfig()
        if planning_raw is None
        else PlanningConfig(**_plain_fields(PlanningConfig, planning_raw, "planning"))
    )
    return Scenario(
        name=name,
        seed=_check_seed(top.raw("seed")),
        planning=planning,
        agents=agents,
        faults=faults,
        recovery=RecoveryConfig(**_plain_fields(RecoveryConfig, recovery_raw, "recovery")),
        **sections,
    )
