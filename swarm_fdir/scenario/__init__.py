"""The scenario: frozen dataclasses (:mod:`.model`), the TOML reader (:mod:`.parse`) and the
JSON-able dict codec (:mod:`.codec`). docs/scenario.md is the reference of every key.

Configuration, not model: it sits below the wire contract and node shells, above the pure model
(``inspection``), whose ``orbits.Pro`` it uses; the cores receive the dataclasses and never import
the reader.
"""

from swarm_fdir.scenario.codec import scenario_from_dict, scenario_to_dict
from swarm_fdir.scenario.load import load_scenario
from swarm_fdir.scenario.model import *  # noqa: F403
from swarm_fdir.scenario.model import __all__ as _model_all
from swarm_fdir.scenario.parse import apply_overrides, parse_scenario

__all__ = [
    *_model_all,
    "apply_overrides",
    "load_scenario",
    "parse_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
]
