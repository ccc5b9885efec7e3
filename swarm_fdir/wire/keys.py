"""Every Zenoh key expression of the co-simulation, namespaced by run id (docs/design.md#layers).

Layout (``<run>`` is the run id, ``<i>`` an agent id):

==============================  ===========  ===========================  ======================
key                             publisher    subscriber(s)                message kind(s)
==============================  ===========  ===========================  ======================
fdir/<run>/sim/frame            sim          comms                        frame
fdir/<run>/sim/sensor/<i>       sim          agent i                      sensor
fdir/<run>/sim/roster           sim          comms                        roster
fdir/<run>/agent/<i>/step       agent i      sim                          agent_step
fdir/<run>/agent/<i>/tx         agent i      comms (ticks with packets)   tx_bundle
fdir/<run>/sim/sensors/<host>   sim          agent host <host>            batch (sensor frames)
fdir/<run>/host/<host>/steps    host <host>  sim                          batch (agent steps)
fdir/<run>/comms/mail           comms        sim, ground (its clock)      mail (at mail ticks)
fdir/<run>/comms/clock          comms        ground (its clock)           mail (the other ticks)
fdir/<run>/ground/tx            ground       comms, sim (barrier)         tx_bundle
fdir/<run>/rx/<node>            comms        the node (agent i, ground)   rx_bundle
fdir/<run>/control              sim          every node                   stop
fdir/<run>/alive/<node>         every node   sim; nodes watch the sim's     -
fdir/<run>/alive/<node>/        every node   sim (queried at start-up)    - (its scenario's
  scenario/<section>.<digest>/..                                          digests in the key)
==============================  ===========  ===========================  ======================

Radio payloads ride inside the bundles: the ground's ``ground/tx`` carries ``ack`` and ``command``
packets (ground -> agent, docs/protocol.md), an agent's ``agent/<i>/tx`` its ``report``,
``info_share`` and ``command_ack`` packets; the comms proxy passes each through the link model
and delivers it in the receiver's ``rx/<node>`` bundle. So a command has no key of its own: only
the ground publishes on ``ground/tx`` (with ``--secure``, the router's access control), so only
the ground can command.

Agents publish only on their own ``agent/<i>/...`` keys; only the comms proxy publishes ``rx/...``:
the comms proxy is the one bridge between what is transmitted and what is received. A process
hosting several agents (``<host>``: ``agents-0-4``, :func:`host_node`) sends its agents' steps in
one ``batch`` on its ``host/<host>/steps`` key and gets their sensor frames in one on
``sim/sensors/<host>`` (when the sim knows the host), each part the message of the agent's own key.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Literal

_RUN_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")

SIM = "sim"
COMMS = "comms"
GROUND = "ground"


def agent_node(agent_id: int) -> str:
    """Node name of agent ``agent_id``: ``agent-<i>`` (used in keys, events and part files)."""
    return f"agent-{agent_id}"


def agent_id(node: str) -> int:
    """Agent id of node name ``agent-<i>`` (inverse of :func:`agent_node`; ValueError otherwise)."""
    prefix, sep, rest = node.partition("-")
    if prefix != "agent" or not sep or not rest.isdigit():
        raise ValueError(f"not an agent node name: {node!r}")
    return int(rest)


def format_ids(ids: Iterable[int]) -> str:
    """The shortest text for agent ids (runs of consecutive ids as ``a-b``, joined by ``,``)."""
    runs: list[list[int]] = []
    for i in sorted(ids):
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ",".join(f"{a}-{b}" if b > a else str(a) for a, b in runs)


def host_node(ids: Iterable[int]) -> str:
    """The name of the process hosting agents ``ids``: ``agent-3`` for one, ``agents-0-4`` (or
    ``agents-0_2-3`` for 0, 2, 3) for several."""
    ordered = sorted(ids)
    if len(ordered) == 1:
        return agent_node(ordered[0])
    return "agents-" + format_ids(ordered).replace(",", "_")


_HOST = re.compile(r"^agents-\d+(-\d+)?(_\d+(-\d+)?)*$")


MAX_HOSTED = 4096
"""Most agents one host name may name: a name on the bus is untrusted input, so parsing one
(every batch sample, ``contract``) stays cheap whatever a forger writes."""


def parse_ids(text: str, limit: int | None = None) -> tuple[int, ...]:
    """``"3"``, ``"0,2,5"`` or ``"0-4"`` (and mixes: ``"0-2,7"``) as sorted, distinct ids
    (``fdir agent --id``; a host name's ids with ``_`` for ``,``).

    Raises ``ValueError`` with the fix for anything else (a negative id, an empty range, more
    than ``limit`` ids)."""
    ids: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(
                f"{text!r}: give agent ids as 3, 0,2,5 or 0-4 (non-negative integers)"
            ) from None
        if a < 0 or b < a:
            raise ValueError(
                f"{text!r}: {part.strip()!r} is not a range of ids (low-high, low <= high)"
            )
        if limit is not None and len(ids) + (b - a) >= limit:
            raise ValueError(f"{text!r}: more than {limit} ids")
        ids.update(range(a, b + 1))
    return tuple(sorted(ids))


@functools.lru_cache(maxsize=256)  # parsed per batch sample: a host's name repeats every tick
def host_ids(host: str) -> tuple[int, ...] | None:
    """The agent ids of a host name made by :func:`host_node` (two to ``MAX_HOSTED``), or None."""
    if len(host) > 200 or not _HOST.match(host):
        return None
    try:
        ids = parse_ids(host[len("agents-") :].replace("_", ","), limit=MAX_HOSTED)
    except ValueError:
        return None
    return ids if len(ids) > 1 else None


def check_run_id(run_id: str) -> str:
    """Return ``run_id`` if it is a safe key chunk (letters, digits, ``_``, ``-``), else raise."""
    if not _RUN_ID.match(run_id):
        raise ValueError(f"run id {run_id!r}: use 1-64 letters, digits, '_' or '-'")
    return run_id


def _root(run_id: str) -> str:
    return f"fdir/{check_run_id(run_id)}"


def frame(run_id: str) -> str:
    """The sim's per-tick truth: the live agents' positions (the comms proxy's clock)."""
    return f"{_root(run_id)}/sim/frame"


def sensor(run_id: str, agent_id: int) -> str:
    """Agent ``agent_id``'s own sensors of a tick (from the sim; its lockstep clock too)."""
    return f"{_root(run_id)}/sim/sensor/{agent_id}"


def roster(run_id: str) -> str:
    """The agents still in the barrier, from the sim to the comms proxy when one is dropped."""
    return f"{_root(run_id)}/sim/roster"


def agent_step(run_id: str, agent_id: int) -> str:
    """Agent ``agent_id``'s output of a tick to the sim: pointing command, how many packets it
    transmitted; its barrier signal too."""
    return f"{_root(run_id)}/agent/{agent_id}/step"


def agent_tx(run_id: str, agent_id: int) -> str:
    """Agent ``agent_id``'s radio transmissions of a tick (to the comms proxy), published only at
    a tick with packets (its ``AgentStep.n_packets`` tells the sim, whose frame tells comms)."""
    return f"{_root(run_id)}/agent/{agent_id}/tx"


def sensors(run_id: str, host: str) -> str:
    """The sensor frames of the agents of ``host`` in one ``batch`` (from the sim)."""
    return f"{_root(run_id)}/sim/sensors/{host}"


def host_steps(run_id: str, host: str) -> str:
    """The steps of the agents of ``host`` in one ``batch`` (to the sim)."""
    return f"{_root(run_id)}/host/{host}/steps"


def host_steps_all(run_id: str) -> str:
    """Key expression matching every host's step batches (the sim subscribes to it)."""
    return f"{_root(run_id)}/host/*/steps"


def batch_host(key: str) -> tuple[str, BatchTopic] | None:
    """``(host, topic inside)`` of a concrete batch key, or None for any other key."""
    parts = key.split("/")
    match parts[2:]:
        case ["sim", "sensors", host] if host_ids(host):
            return host, "sensor"
        case ["host", host, "steps"] if host_ids(host):
            return host, "step"
    return None


def mail(run_id: str) -> str:
    """Which agents receive a radio bundle at a tick (comms proxy to the sim)."""
    return f"{_root(run_id)}/comms/mail"


def clock(run_id: str) -> str:
    """The comms proxy's mails of the quiet ticks (the ground's clock; the sim does not wait for
    them, so they are not sent to it): published in the burst before the next mail tick."""
    return f"{_root(run_id)}/comms/clock"


def ground_tx(run_id: str) -> str:
    """What the ground transmits (to the comms proxy)."""
    return f"{_root(run_id)}/ground/tx"


def rx(run_id: str, node: str) -> str:
    """What ``node`` receives over the radio (published by the comms proxy only)."""
    return f"{_root(run_id)}/rx/{node}"


def control(run_id: str) -> str:
    """Run control from the sim to every node (stop)."""
    return f"{_root(run_id)}/control"


def alive(run_id: str, node: str) -> str:
    """Liveliness token of ``node`` (infrastructure only: FDIR never sees it)."""
    return f"{_root(run_id)}/alive/{node}"


def alive_all(run_id: str) -> str:
    """Key expression matching every node's liveliness token."""
    return f"{_root(run_id)}/alive/*"


def node_from_alive_key(key: str) -> str:
    """The node name at the end of a liveliness key."""
    return key.rsplit("/", 1)[-1]


_DIGEST_CHUNK = re.compile(r"^([a-z0-9_]{1,32})\.([0-9a-f]{1,32})$")


def scenario_token(run_id: str, node: str, digests: dict[str, str]) -> str:
    """The liveliness token that announces ``node``'s scenario digests
    (``scenario.digest.scenario_digests``) in its key: ``alive/<node>/scenario/<s>.<d>/...``.

    A token, not a message: the sim queries the tokens alive when it starts, so a node that
    started first is seen as well as one that started later (a put before the sim subscribed
    would be lost). ``alive/*`` watchers do not match it (one chunk only)."""
    chunks = []
    for section, value in sorted(digests.items()):
        chunk = f"{section}.{value}"
        if not _DIGEST_CHUNK.match(chunk):
            raise ValueError(f"scenario digest {section!r}: {value!r} is not a key chunk")
        chunks.append(chunk)
    return f"{_root(run_id)}/alive/{node}/scenario/" + "/".join(chunks)


def scenario_tokens_all(run_id: str) -> str:
    """Key expression matching every node's :func:`scenario_token`."""
    return f"{_root(run_id)}/alive/*/scenario/**"


def parse_scenario_token(run_id: str, key: str) -> tuple[str, dict[str, str]] | None:
    """``(node, digests)`` of a :func:`scenario_token` of this run, or None if it is not one."""
    prefix = f"{_root(run_id)}/alive/"
    if not key.startswith(prefix):
        return None
    node, sep, rest = key[len(prefix) :].partition("/scenario/")
    if not sep or not node or "/" in node:
        return None
    digests = {}
    for chunk in rest.split("/"):
        match = _DIGEST_CHUNK.match(chunk)
        if match is None:
            return None
        digests[match.group(1)] = match.group(2)
    return node, digests


TopicName = Literal[
    "frame",
    "sensor",
    "roster",
    "step",
    "agent_tx",
    "mail",
    "clock",
    "ground_tx",
    "rx",
    "control",
    "sensors",
    "steps",
]
BatchTopic = Literal["sensor", "step"]  # the per-agent topics a host's batches carry


@dataclass(frozen=True)
class Topic:
    """A core's logical topic (transport-free): a name and, for a per-node topic, its agent id
    (``Topic("step", 3)``) or node name (``Topic("rx", "ground")``, ``Topic("sensors", host)``).

    Cores speak in topics; the process shells and the in-process harness map them to keys (or
    route them directly) with one table, :func:`topic_key`.
    """

    name: TopicName
    arg: int | str | None = None


def topic_key(run_id: str, topic: Topic) -> str:
    """The key of a core's logical topic, e.g. ``Topic("step", 3)`` -> ``fdir/<run>/agent/3/step``."""
    args = () if topic.arg is None else (topic.arg,)
    builders: dict[str, Callable[..., str]] = {
        "frame": frame,
        "sensor": sensor,
        "roster": roster,
        "step": agent_step,
        "agent_tx": agent_tx,
        "mail": mail,
        "clock": clock,
        "ground_tx": ground_tx,
        "rx": rx,
        "control": control,
        "sensors": sensors,
        "steps": host_steps,
    }
    if topic.name not in builders:
        raise ValueError(f"unknown topic {topic!r}")
    key: str = builders[topic.name](run_id, *args)
    return key


def contract(key: str) -> tuple[str, str] | None:
    """``(publisher node, message kind)`` allowed on a concrete key of any run, or None.

    The receiving shell rejects a message whose ``kind`` or ``src`` does not match its key's
    contract (``wrong_kind``, ``forged_source``), so a process can only speak for the node whose
    keys it publishes on (and, with access control, only its own keys: ``docs/security.md``).
    """
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != "fdir":
        return None
    rest = parts[2:]
    match rest:
        case ["sim", "frame"]:
            return SIM, "frame"
        case ["sim", "sensor", i] if i.isdigit():
            return SIM, "sensor"
        case ["sim", "roster"]:
            return SIM, "roster"
        case ["agent", i, "step"] if i.isdigit():
            return agent_node(int(i)), "agent_step"
        case ["agent", i, "tx"] if i.isdigit():
            return agent_node(int(i)), "tx_bundle"
        case ["comms", "mail"] | ["comms", "clock"]:
            return COMMS, "mail"
        case ["ground", "tx"]:
            return GROUND, "tx_bundle"
        case ["rx", _]:
            return COMMS, "rx_bundle"
        case ["control"]:
            return SIM, "stop"
        case ["sim", "sensors", host] if host_ids(host):
            return SIM, "batch"
        case ["host", host, "steps"] if host_ids(host):
            return host, "batch"
    return None
