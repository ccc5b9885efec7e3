"""What every node of a run must agree on, as one short digest per scenario section.

Nodes started by hand (``fdir sim``, ``fdir agent --id 3``, ... on one host or several) each read
their own scenario file. Two files that differ in anything but the fault plan make a run whose
results are nobody's scenario -- an agent planning with another slew rate, a ground with another
report interval or seed -- and nothing in the messages shows it. So each node announces these
digests at start-up (``comms.keys.scenario_token``) and the sim starts tick 0 only if every node's
digests equal its own, naming the sections that differ otherwise (``sim.node``).

Decisions:

* the digests cover the *public* scenario (:meth:`Scenario.public`): the fault plan is the sim's
  alone, so it never differs by design; the ``name`` is a label and is left out too;
* the mesh counts by its content, not its path: the resolved scenario holds an absolute path,
  which differs from host to host for the same file (and the same path may hold another file);
  a ``builtin:`` mesh is its name;
* each section is BLAKE2b (8 bytes) of its canonical JSON (sorted keys, the resolved SI values of
  :func:`scenario_to_dict`), so "differs" means a value differs after resolution: ``60.0`` and
  ``60`` are the same, ``orbits`` and the ``duration_s`` it resolves to are the same.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path

from swarm_fdir.scenario.codec import scenario_to_dict
from swarm_fdir.scenario.model import Scenario

LEFT_OUT = ("name", "faults")
"""Top-level entries no two nodes need to agree on (see the module doc)."""

BUILTIN_PREFIX = "builtin:"


def _digest(data: bytes) -> str:
    return hashlib.blake2b(data, digest_size=8).hexdigest()


def mesh_digest(mesh: str) -> str:
    """A mesh's identity: a ``builtin:`` mesh by its name, a file by its bytes' digest.

    A file that cannot be read digests as ``unreadable`` (its node fails on it anyway, before
    it joins the run: ``comms.shell.load_checked``)."""
    if mesh.startswith(BUILTIN_PREFIX):
        return mesh
    try:
        return "file-" + _digest(Path(mesh).read_bytes())
    except OSError:
        return "unreadable"


def scenario_digests(scenario: Scenario) -> dict[str, str]:
    """``{section: digest}`` of the public scenario: ``schema_version``, ``seed``, ``orbit``,
    ``target`` (the mesh by content), ``sensor``, ``time``, ``comms``, ``fdir``, ``agents``.

    Keys and digests are lowercase letters, digits and ``_`` only (they travel in a Zenoh key).
    """
    plain = scenario_to_dict(scenario.public())
    out: dict[str, str] = {}
    for section, value in plain.items():
        if section in LEFT_OUT:
            continue
        if section == "target":
            value = {**value, "mesh": mesh_digest(value["mesh"])}
        text = json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)
        out[section] = _digest(text.encode())
    return out


def differing_sections(mine: Mapping[str, str], theirs: Mapping[str, str]) -> list[str]:
    """The sections whose digests differ, or that only one side has (sorted)."""
    return sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
