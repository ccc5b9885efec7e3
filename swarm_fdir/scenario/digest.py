"""What every node of a run must agree on, as one short digest per scenario section.

Nodes started by hand (``fdir sim``, ``fdir agent --id 3``, ... on one host or several) each read
their own scenario file. Two files that differ in anything but the fault plan make a run whose
results are nobody's scenario -- an agent planning with another slew rate, a ground with another
report interval or seed -- and nothing in the messages shows it. So each node announces these
digests at start-up (``wire.keys.scenario_token``) and the sim starts tick 0 only if every node's
digests equal its own, naming the sections that differ otherwise (``sim.node``).

Decisions:

* the digests cover the *public* scenario (:meth:`Scenario.public`): the fault plan is the sim's
  alone, so it never differs by design; the ``name`` is a label and is left out too;
* the mesh counts by its content, not its path: the resolved scenario holds an absolute path,
  which differs from host to host for the same file (and the same path may hold another file);
  a ``builtin:`` mesh is its name;
* each section is BLAKE2b (8 bytes) of its canonical JSON (sorted keys, the resolved SI values of
  :func:`scenario_to_dict`), so "differs" means a value differs after resolution: ``60.0`` and
  ``60`` are the same, ``orbits`` and the ``duration_s`` it resolves to are the same;
* one more entry, ``software``, is the digest of this package's source files and of the numpy,
  scipy, trimesh and embreex versions (:func:`software_digest`): nodes of another release, or
  on another numerical stack, could compute other numbers from the same scenario, and the run
  would no longer be the in-process run's (its determinism across hosts).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from collections.abc import Mapping
from importlib import metadata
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
    it joins the run: ``wire.shell.load_checked``)."""
    if mesh.startswith(BUILTIN_PREFIX):
        return mesh
    try:
        return "file-" + _digest(Path(mesh).read_bytes())
    except OSError:
        return "unreadable"


SOFTWARE_PACKAGES = ("numpy", "scipy", "trimesh", "embreex")
"""The libraries whose versions count with the code (:func:`software_digest`)."""


def tree_digest(root: Path, versions: Mapping[str, str]) -> str:
    """BLAKE2b (8 bytes) of every ``.py`` file under ``root`` (relative path and bytes, in path
    order; symlinked folders followed, ``__pycache__`` skipped) and of ``versions``."""
    files = []
    for folder, dirs, names in os.walk(root, followlinks=True):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        files += [Path(folder) / n for n in names if n.endswith(".py")]
    h = hashlib.blake2b(digest_size=8)
    for path in sorted(files, key=lambda p: p.relative_to(root).as_posix()):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    for name, version in sorted(versions.items()):
        h.update(f"{name}=={version}\0".encode())
    return h.hexdigest()


@functools.cache
def software_digest() -> str:
    """:func:`tree_digest` of the ``swarm_fdir`` package with :data:`SOFTWARE_PACKAGES`'
    versions (``unknown`` for one that is not installed as a distribution)."""
    versions = {}
    for name in SOFTWARE_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "unknown"
    package = Path(__file__).resolve().parent.parent  # swarm_fdir/ (this is scenario/digest.py)
    return tree_digest(package, versions)


def scenario_digests(scenario: Scenario) -> dict[str, str]:
    """``{section: digest}`` of the public scenario: ``schema_version``, ``seed``, ``orbit``,
    ``target`` (the mesh by content), ``sensor``, ``time``, ``comms``, ``fdir``, ``agents``,
    and ``software`` (:func:`software_digest`).

    Keys and digests are lowercase letters, digits and ``_`` only (they travel in a Zenoh key).
    """
    out = scenario_digests_public(scenario)
    out["software"] = software_digest()
    return out


def scenario_digests_public(scenario: Scenario) -> dict[str, str]:
    """:func:`scenario_digests` without ``software``: the public scenario's sections only."""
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


def chain_anchor(scenario: Scenario) -> int:
    """The run's anchor of the sensor-frame chain (``SensorFrame.prev_digest`` at tick 0): a
    63-bit digest of the public scenario's sections (as :func:`scenario_digests`, without the
    software), never 0. The sim and every agent compute it from their own scenario; a frame of
    a run of another public scenario -- another seed -- does not continue this run's chain."""
    sections = scenario_digests_public(scenario)
    text = json.dumps(sections, sort_keys=True, separators=(",", ":"))
    value = int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "big") >> 1
    return value or 1


def differing_sections(mine: Mapping[str, str], theirs: Mapping[str, str]) -> list[str]:
    """The sections whose digests differ, or that only one side has (sorted)."""
    return sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
