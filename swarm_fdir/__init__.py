"""swarm-fdir: task-aware FDIR co-simulation for multi-spacecraft inspection.

The one import namespace of the distribution. The process packages (``agents``, ``ground``,
``sim``, ``comms``) and the pure model (``inspection``) are its sub-packages; the composition root
is :mod:`swarm_fdir.app`. The public Python API (loaded on first use, so importing a core does
not pull in the launcher)::

    import swarm_fdir

    scenario = swarm_fdir.load_scenario("scenarios/short.toml", overrides={"comms.drop_probability": 0.3})
    result = swarm_fdir.run(scenario, out="runs/x", in_process=True)
    result.summary["global"]["H_final"], result.events[:3], result.paths.recording
    swarm_fdir.run(scenario, out="runs/x", in_process=True, force=True)  # overwrite that run
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__all__ = ["RunResult", "Scenario", "ScenarioError", "load_scenario", "override", "run"]

if TYPE_CHECKING:  # pragma: no cover
    from swarm_fdir.app.api import RunResult, load_scenario, override, run
    from swarm_fdir.scenario import Scenario, ScenarioError


def __getattr__(name: str) -> Any:
    """Lazy public API (PEP 562)."""
    if name in ("RunResult", "load_scenario", "override", "run"):
        from swarm_fdir.app import api

        return getattr(api, name)
    if name in ("Scenario", "ScenarioError"):
        from swarm_fdir import scenario

        return getattr(scenario, name)
    raise AttributeError(f"module 'swarm_fdir' has no attribute {name!r}")


def __dir__() -> list[str]:
    """The module's names and the lazy public API (``dir(swarm_fdir)`` lists ``run``)."""
    return sorted({*globals(), *__all__})
