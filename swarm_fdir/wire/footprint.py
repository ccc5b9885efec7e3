"""How much memory a run needs, estimated from the scenario alone (no I/O; the node shells
(``wire.shell.check_resources``) compare it with what the machine has).

What each process holds per POI (``M`` POIs, ``N`` agents, ``S`` threshold samples, float64):

* every process: the interpreter and libraries (``BASE_BYTES``) and its copy of the world (POI
  positions, normals, weights and the visibility model's per-POI data, ``WORLD_BYTES_PER_POI``);
* sim: the truth information map and one tick's visibility (range and mask per agent and POI);
* agent: its information map (``N`` rows), contribution tracker, the share snapshot, and at a
  consensus epoch the ``N - 1`` shares it receives (``N`` rows each), decoded and raw;
* comms: at an epoch every agent's share (``N`` rows), decoded and raw, and the receive bundles
  it builds from them (each receiver gets up to ``N`` shares);
* ground: the shadows (``N x N`` rows), ``psi`` and the epoch gains (``2 N``), its own map, the
  shares of an epoch (decoded and raw) and the threshold samples' working arrays
  (``3 N (S + 1)`` rows).

Measured on the short scenario (5 agents, 10 samples): peak RSS per process 169-181 MB at 20,000
POIs, and at 100,000 POIs agents 189-201 MB, comms 235 MB, ground 334 MB, sim 171 MB; the
estimate is above every one of these (``tests/test_outcomes.py``).

The largest message is the ground's receive bundle at a consensus epoch: up to ``N`` shares of
``N x M`` float64 (:func:`largest_message_bytes`), bounded by the wire's message limit.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarm_fdir.scenario import Scenario

F64 = 8
BASE_BYTES = 200 * 1024 * 1024
WORLD_BYTES_PER_POI = 200


@dataclass(frozen=True)
class Footprint:
    """Estimated peak bytes per process kind, and for the whole run."""

    sim: int
    agent: int
    comms: int
    ground: int
    n_agents: int

    @property
    def processes(self) -> int:
        """Every process of a multi-process run (``N`` agents)."""
        return self.sim + self.n_agents * self.agent + self.comms + self.ground

    @property
    def in_process(self) -> int:
        """One process running every core (one interpreter instead of ``N + 3``)."""
        return self.processes - (self.n_agents + 2) * BASE_BYTES

    def of(self, node: str) -> int:
        """The estimate for one node name (``sim``, ``comms``, ``ground``, ``agent-<i>``)."""
        if node.startswith("agent-"):
            return self.agent
        return {"sim": self.sim, "comms": self.comms, "ground": self.ground}[node]


def estimate(scenario: Scenario) -> Footprint:
    """The :class:`Footprint` of a validated scenario."""
    m = int(scenario.target.n_pois)
    n = int(scenario.agents.count)
    s = int(scenario.fdir.threshold_samples)
    base = BASE_BYTES + WORLD_BYTES_PER_POI * m
    return Footprint(
        sim=base + m * (F64 + 9 * n),
        agent=base + m * F64 * (2 * n + 4 + 2 * n * (n - 1)),
        comms=base + m * F64 * (3 * n * n + (n + 1) * n),
        ground=base + m * F64 * (n * n + 3 * n + 2 * n * n + 3 * n * (s + 1)),
        n_agents=n,
    )


def largest_message_bytes(scenario: Scenario) -> int:
    """Bytes of the largest message of a run: an epoch's receive bundle with ``N`` shares of
    ``N x M`` float64 (plus a little framing per share)."""
    m = int(scenario.target.n_pois)
    n = int(scenario.agents.count)
    return n * (n * m * F64 + 512)


def max_pois_for_message_limit(n_agents: int, limit_bytes: int) -> int:
    """The most POIs whose largest message fits ``limit_bytes`` with ``n_agents`` agents."""
    per_share = limit_bytes // max(n_agents, 1) - 512
    return max(per_share // (max(n_agents, 1) * F64), 0)
