"""The one schema module: every wire message as a typed, frozen record, and its msgpack codec.

Every message carries ``v`` (schema version), ``kind``, ``src`` (sending node), ``seq`` (the
sender's sequence number for that kind) and ``t_ns`` (integer-nanosecond sim time). ``encode``
turns a message into bytes; ``decode`` validates everything (types, shapes, ranges, finite numbers)
and raises ``SchemaError`` -- the one error type -- whose ``reason`` is a short stable tag used to
count rejected messages. Frames and units are in the field names (LVLH = target-centred Hill frame,
x radial, y along-track, z cross-track). ``docs/protocol.md`` documents every kind here.

Arrays travel as ``{"s": shape, "d": little-endian bytes}`` (float64 or int32).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields
from typing import Annotated, Any, ClassVar, get_args, get_origin, get_type_hints

import msgpack
import numpy as np

SCHEMA_VERSION = 2  # 2: the lockstep with look-ahead (agents' packets on their own key)
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
MAX_ARRAY_ELEMENTS = 4_000_000
MAX_PACKETS = 4096
MAX_ID = 1_000_000
MAX_IMPULSE_MPS = 10.0  # per axis: far above any planned insertion impulse (mm/s to cm/s)


class SchemaError(ValueError):
    """A message that cannot be decoded or fails validation. ``reason`` is a short tag."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class _F64:
    """Marker: float64 array field."""


class _I32:
    """Marker: int32 array field (non-negative indices)."""


class _Vec3:
    """Marker: 3-vector of finite floats."""


FloatArray = Annotated[np.ndarray, _F64]
IntArray = Annotated[np.ndarray, _I32]
Vec3 = Annotated[tuple[float, float, float], _Vec3]


def vec3(v: Any) -> tuple[float, float, float]:
    """A (3,) array or sequence as a ``Vec3`` field value (three Python floats)."""
    if type(v) is np.ndarray and v.shape == (3,) and v.dtype == np.float64:
        x, y, z = v.tolist()  # the same floats as float(c), without a generator
    else:
        x, y, z = (float(c) for c in v)
    return (x, y, z)


@dataclass(frozen=True, kw_only=True)
class Message:
    """Common header of every message."""

    KIND: ClassVar[str] = ""
    src: str
    seq: int = 0
    t_ns: int = 0


@dataclass(frozen=True, kw_only=True)
class TickedMessage(Message):
    """A message of one lockstep tick: every message but the radio payloads (``Report``,
    ``InfoShare``, ``Ack``, ``Command``, ``CommandAck``), which travel inside bundles of the tick they are sent at."""

    tick: int


@dataclass(frozen=True, kw_only=True)
class RadioPayload(Message):
    """A radio payload (``Packet.payload``: ``PAYLOAD_KINDS``): ``agent`` is the agent it comes
    from (``Report``, ``InfoShare``, ``CommandAck``) or is addressed to (``Ack``, ``Command``)."""

    agent: int


@dataclass(frozen=True, kw_only=True)
class SensorFrame(TickedMessage):
    """Sim -> agent: the agent's own sensors at ``tick`` (onboard, not over the radio).

    ``poi_idx``/``sigma``/``range_m`` is the camera measurement over ``[t, t + dt]``: the POIs
    seen, the variance *rate* achieved for each (``sigma = k d^2`` nominally, in s per unit
    information) and the measured range. ``nav_*`` is the navigation solution; ``boresight_lvlh``
    the attitude determination (unit vector). ``report_gain``, ``booked_gain`` and
    ``tx_enabled`` are the fault-injection harness for onboard-software faults (nominal 1.0, 1.0
    and true): ``report_gain`` multiplies the reported ``H_i`` increments, ``booked_gain`` the
    information the agent books (a consistent liar, ``sim/faults.py``), ``count_gain`` how many
    times it books each image (a liar inflating its observation counts; nominal 1.0),
    ``report_valid`` false: its reports carry ``H_i = NaN`` (invalid messages; nominal true).
    ``prev_digest`` chains the frames: an agent refuses a frame that does not name the one it
    answered last (``replayed``: a frame of another run), and its step names this one
    (``AgentStep.sensor_digest``).
    """

    KIND: ClassVar[str] = "sensor"
    agent: int
    dt_s: float
    nav_pos_lvlh_m: Vec3
    nav_vel_lvlh_mps: Vec3
    boresight_lvlh: Vec3
    poi_idx: IntArray
    sigma: FloatArray
    range_m: FloatArray
    report_gain: float = 1.0
    tx_enabled: bool = True
    booked_gain: float = 1.0
    rx_due: bool = False  # lockstep: an rx bundle for this tick comes from the comms proxy
    count_gain: float = 1.0
    report_valid: bool = True
    prev_digest: int = 0  # ``digest`` of the sim's frame of ``tick - 1`` (tick 0: the anchor)


@dataclass(frozen=True, kw_only=True)
class Frame(TickedMessage):
    """Sim -> comms: the truth of ``tick`` (the comms proxy's clock and link geometry).

    Sent once the barrier of ``tick`` is in (the agents' steps say who transmitted), and held by
    the sim until the comms proxy is needed (the next mail tick: the lockstep's look-ahead,
    docs/protocol.md): the frames of the quiet ticks in between go in one burst. ``tx_agents``:
    whose ``TxBundle(tick)`` the comms proxy waits for (the agents that said they transmitted),
    ``tx_digests`` and ``ground_digest`` which copy of each bundle it uses (:func:`digest`):
    since comms holds bundles up to a burst ahead, a forged bundle that came first must not be
    taken for the real one -- only the frame chain decides, as the sim's inputs do.

    ``agent_ids``/``pos_lvlh_m``: the true positions (LVLH, m) of the agents still in the
    barrier. Each of those agents gets its own ``SensorFrame`` of the tick on its own key
    (``keys.sensor``), published in the same step: an agent receives its own sensors and
    nothing else, and the bytes the sim sends per tick grow as ``N``, not ``N^2`` (one frame
    carrying every agent's part reached every agent: 0.53 MB per tick to each of 21 readers at
    20 agents and 4,000 POIs).
    """

    KIND: ClassVar[str] = "frame"
    agent_ids: tuple[int, ...]
    pos_lvlh_m: FloatArray  # (N, 3)
    tx_agents: tuple[int, ...] = ()  # the agents that transmitted at ``tick`` (their TxBundle)
    tx_digests: tuple[int, ...] = ()  # each one's ``AgentStep.tx_digest``: the bundle comms uses
    ground_digest: int = 0  # ``digest`` of the ground's TxBundle of ``tick`` (0: none)
    mail_next: bool = False  # ``tick + 1`` is a mail tick: the sim waits for its ``Mail``


@dataclass(frozen=True, kw_only=True)
class Report(RadioPayload):
    """Agent -> ground (radio): cumulative task progress; ``seq`` is the report number.

    Cumulative values make a lost report cost only resolution. ``h_i`` is the agent's cumulative
    contribution (paper eq. "decomposed_cost"); ``n_obs`` the cumulative number of POI
    observations, ``gain_sum`` the cumulative information gained, ``range_sum_m`` the cumulative
    sum of measured ranges over observations, ``nav_range_sum_m`` the same ranges computed from
    the navigation position (a navigation-consistency statistic), ``inv_range_sq_sum`` the sum of
    ``1/d^2`` over observations (with ``dt/k`` it gives the information a nominal camera would
    have gained), ``pointing_err_sum_rad`` the cumulative per-tick angle between the attitude and the
    previous attitude slewed towards the previous command under the slew-rate limit (the
    actuator's tracking error); the rest is the state at report time. ``fused_shares``:
    the neighbours' shares the agent fused into its map since its own last share, as flat
    ``(sender, epoch tick)`` pairs, so the ground's shadow of it can fuse the same rows (its
    pointing follows that map).
    """

    KIND: ClassVar[str] = "report"
    h_i: float
    n_obs: int
    gain_sum: float
    range_sum_m: float
    nav_range_sum_m: float
    inv_range_sq_sum: float
    pointing_err_sum_rad: float
    nav_pos_lvlh_m: Vec3
    nav_vel_lvlh_mps: Vec3
    boresight_lvlh: Vec3
    target_poi: int
    epoch: int
    fused_shares: tuple[int, ...] = ()


@dataclass(frozen=True, kw_only=True)
class InfoShare(RadioPayload):
    """Agent -> neighbours and ground (radio): cumulative information gains per source agent.

    ``gains[j]`` is the cumulative information agent ``sources[j]`` added to each POI, as known to
    the sender (its own row and relayed rows). Fusion takes the elementwise maximum per source, so
    duplicated, late or reordered shares change nothing.
    """

    KIND: ClassVar[str] = "info_share"
    sources: tuple[int, ...]
    gains: FloatArray  # (S, M)


@dataclass(frozen=True, kw_only=True)
class Ack(RadioPayload):
    """Ground -> agent (radio): report sequence numbers received (store-and-forward pruning),
    and the information-share sequence numbers received (the agent stops re-sending them)."""

    KIND: ClassVar[str] = "ack"
    acked: tuple[int, ...]
    shares: tuple[int, ...] = ()


@dataclass(frozen=True, kw_only=True)
class Command(RadioPayload):
    """Ground -> agent (radio): one command, re-sent by the ground until the agent acks it.

    ``command_id`` (>= 1) is unique in the run: the agent executes each id once and acks every
    copy it receives (:class:`CommandAck`). ``command`` names the kind in the registry
    (``wire.commands.COMMAND_KINDS``), whose arguments class reads ``ints`` and ``floats``."""

    KIND: ClassVar[str] = "command"
    command_id: int
    command: str
    ints: tuple[int, ...] = ()
    floats: tuple[float, ...] = ()


@dataclass(frozen=True, kw_only=True)
class CommandAck(RadioPayload):
    """Agent -> ground (radio): the command ids the agent received (executed now or before, or
    refused: ``refused`` lists those); the ground stops re-sending them."""

    KIND: ClassVar[str] = "command_ack"
    command_ids: tuple[int, ...]
    refused: tuple[int, ...] = ()


PAYLOAD_KINDS: tuple[type[RadioPayload], ...] = (Report, InfoShare, Ack, Command, CommandAck)


@dataclass(frozen=True, kw_only=True)
class Packet:
    """One radio message: from node ``src`` to node ``dst`` (``"*"``: every other agent)."""

    src: str
    dst: str
    payload: RadioPayload


@dataclass(frozen=True, kw_only=True)
class TxBundle(TickedMessage):
    """Node -> comms: everything the node transmitted during ``tick`` (possibly nothing).

    An agent publishes one only at a tick it transmits (its ``AgentStep.n_packets`` says so).
    The ground's bundle is also its barrier signal to the sim (the sim subscribes to it)."""

    KIND: ClassVar[str] = "tx_bundle"
    packets: tuple[Packet, ...] = field(default=())


@dataclass(frozen=True, kw_only=True)
class AgentStep(TickedMessage):
    """Agent -> sim: the agent's output for ``tick`` (its barrier signal).

    The pointing command for the next tick (``boresight_cmd_lvlh``, unit vector, LVLH;
    ``target_poi``, -1 if none) and how many radio packets it transmitted at the tick
    (``n_packets``): those go to the comms proxy in a ``TxBundle`` on the agent's own
    ``agent/<i>/tx`` key, only at a tick with packets, and the sim lists the agent in its
    ``Frame.tx_agents`` so that the comms proxy waits for exactly those bundles.
    ``passivated``: the agent's thrusters are switched off (recovery of an orbit actuator,
    ``ground.recovery``): the sim applies no impulse to it from the tick its command drives.
    ``sensor_digest``: the ``digest`` of the ``SensorFrame`` it answers (the sim refuses a step
    that names another: a step of another run, replayed, is ``replayed``)."""

    KIND: ClassVar[str] = "agent_step"
    agent: int
    boresight_cmd_lvlh: Vec3
    target_poi: int
    n_packets: int = 0
    tx_digest: int = 0  # ``digest`` of its TxBundle of ``tick`` (0 when ``n_packets`` is 0)
    passivated: bool = False
    # the planned impulse the orbit actuator fires with this step's pointing command (LVLH,
    # m/s; zero: none): a maneuver of the ground's plan (``wire.commands.FlyPlan``)
    dv_cmd_lvlh_mps: Vec3 = (0.0, 0.0, 0.0)
    sensor_digest: int = 0


@dataclass(frozen=True, kw_only=True)
class Mail(TickedMessage):
    """Comms -> sim and ground: the nodes that receive an ``RxBundle`` at ``tick`` (sorted
    node names: agents, and ``ground`` when it gets one).

    The comms proxy sends a receive bundle to an agent only when it carries packets, to the
    ground also at its sync ticks; the sim sets ``SensorFrame.rx_due`` for these agents in its
    frame of ``tick``, so an agent waits for a bundle exactly when one comes, and waits for the
    ground's ``TxBundle(tick)`` only if the ground is listed; the ground steps its tick on it.
    Also the comms proxy's barrier signal to the sim, which waits for it only at mail ticks
    (``lockstep.mail_tick``, ``Frame.mail_next``); the mails of the other ticks (empty) go to the
    ground only, on ``comms/clock``, in the burst before the next mail tick: the ground's clock
    (docs/protocol.md, look-ahead)."""

    KIND: ClassVar[str] = "mail"
    dst: tuple[str, ...] = field(default=())
    lost: tuple[str, ...] = field(default=())  # senders whose named bundle of tick-1 was refused


@dataclass(frozen=True, kw_only=True)
class Roster(TickedMessage):
    """Sim -> comms: the agents still in the barrier at ``tick``, sent when the sim drops one.

    The comms proxy then stops waiting for the dropped agents' ``AgentStep`` of ``tick`` (the
    sim cannot send its next frame, which would say so, before the comms proxy's ``Mail``)."""

    KIND: ClassVar[str] = "roster"
    agent_ids: tuple[int, ...]


@dataclass(frozen=True, kw_only=True)
class RxBundle(TickedMessage):
    """Comms -> node: everything delivered to ``dst`` at the start of ``tick``."""

    KIND: ClassVar[str] = "rx_bundle"
    dst: str
    packets: tuple[Packet, ...] = field(default=())


@dataclass(frozen=True, kw_only=True)
class Stop(TickedMessage):
    """Sim -> every node: the run is over at ``tick`` (``reason``: ``complete`` or an error).

    A receiver checks the tick against its own (``stop_problem``) and, in the process shells,
    believes a stop only once the sim's liveliness token has gone (``docs/protocol.md``)."""

    KIND: ClassVar[str] = "stop"
    reason: str


BATCH_TOPICS = ("sensor", "step")


@dataclass(frozen=True, kw_only=True)
class Batch(TickedMessage):
    """Several samples of per-agent keys in one publication, between the sim and a process
    hosting several agents (``fdir agent --id 0-4``): the sim's ``sensor`` frames of the host's
    agents, or the host's ``agent_step`` messages, at ``tick``.

    ``parts[j]`` is the encoded message of agent ``agents[j]``'s own key (``topic``), byte for
    byte what would be published there; the receiving shell takes each part as a sample of that
    key (decoded and checked against the key's contract like any other: an agent's step must
    come from that agent), and only for agents of the host its key names. One publication per
    host and tick instead of one per agent, the same messages inside (docs/protocol.md)."""

    KIND: ClassVar[str] = "batch"
    topic: str  # ``BATCH_TOPICS``: "sensor" (sim -> host) or "step" (host -> sim)
    agents: tuple[int, ...]
    parts: tuple[bytes, ...]


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.KIND: cls
    for cls in (
        Frame,
        SensorFrame,
        AgentStep,
        Mail,
        Roster,
        Report,
        InfoShare,
        Ack,
        Command,
        CommandAck,
        TxBundle,
        RxBundle,
        Stop,
        Batch,
    )
}


# ---------------------------------------------------------------------------------------- encode
#
# Both directions use per-class codecs compiled once from the dataclass type hints (``_codec``):
# a list of ``(field name, qualified name, decoder, optional)`` and the allowed key set, so a
# message costs one dict pass and one call per field, not a dispatch on a type tag per value.
# Plain finite numbers take a fast path; everything else falls through to the full checks, whose
# reasons and messages are the wire contract (docs/protocol.md).

_PLAIN = (str, int, float, bool)


def _encode_value(value: Any) -> Any:
    kind = type(value)
    if kind in _PLAIN:
        return value
    if kind is tuple:
        if all(type(v) in _PLAIN for v in value):
            return list(value)
        return [_encode_value(v) for v in value]
    if kind is np.ndarray:
        arr = value.astype("<f8") if value.dtype.kind == "f" else value.astype("<i4")
        return {"s": list(arr.shape), "d": arr.tobytes()}
    if kind is Packet:
        return {"src": value.src, "dst": value.dst, "p": _to_dict(value.payload)}
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def _to_dict(msg: Message) -> dict[str, Any]:
    out: dict[str, Any] = {"v": SCHEMA_VERSION, "kind": msg.KIND}
    plain = _PLAIN
    for name in _codec(type(msg)).names:
        value = getattr(msg, name)
        out[name] = value if type(value) in plain else _encode_value(value)
    return out


# The wire identity a message carries in its instance dict (not a field: no ``__eq__``, no
# codec, no ``dataclasses.replace`` sees it). Messages are frozen and no one writes into their
# arrays, so a message's bytes never change once it is built:
# * ``_SENT``: the bytes :func:`digest` encoded our own message to; :func:`encode` (the shell
#   publishing it, the harness's codec path) returns them instead of encoding it a second time;
# * ``_FP``: the :func:`digest`, set by :func:`digest` and, for the kinds in :data:`DIGESTED`
#   (the ones a receiver digests: the sensor-frame chain, the bundles comms and the sim name by
#   digest), by :func:`decode` from the bytes received, so no receiver re-encodes a message to
#   fingerprint it. Bytes our ``encode`` wrote decode and re-encode to the same bytes (canonical
#   msgpack: the chain of every run depends on it, tested), so the two digests are equal.
# ``wire_record`` carries both into the record it makes (it has the same encoding: tested).
_SENT = "_wire_sent"
_FP = "_wire_fp"


def encode(msg: Message) -> bytes:
    """Serialise a message to msgpack bytes (the ones :func:`digest` made, if it did)."""
    sent = msg.__dict__.get(_SENT)
    if sent is not None:
        return sent
    return msgpack.packb(_to_dict(msg), use_bin_type=True)


def wire_record(msg: Message) -> Message:
    """``msg`` as ``decode(encode(msg))`` gives it, without the bytes.

    Float arrays become read-only float64 copies, int arrays fresh int64 ones, numpy scalars
    Python numbers, and packets' payloads the same, so a reader in the same process (the
    in-process harness) holds a record its publisher can no longer change, with the values and
    types a process receiving the bytes would hold (tested equal, ``tests/test_inprocess.py``).
    A message that needs no change is returned as it is. Our own messages only: nothing is
    validated (``decode`` does that for whatever comes over a wire). A record keeps its
    message's wire identity (``_SENT``, ``_FP``): it encodes to the same bytes."""
    changes = {}
    for name in _codec(type(msg)).names:
        value = getattr(msg, name)
        if type(value) not in _PLAIN:
            new = _wire_value(value)
            if new is not value:
                changes[name] = new
    return _with_fields(msg, changes) if changes else msg


def _with_fields(msg: Any, changes: dict[str, Any]) -> Any:
    """``dataclasses.replace(msg, **changes)`` for the frozen message classes, which have no
    ``__post_init__`` (so ``__init__`` only sets the fields): a copy of the instance dict,
    without the keyword call through ``__init__`` (a third of ``replace``'s time)."""
    new = object.__new__(type(msg))
    new.__dict__.update(msg.__dict__)
    new.__dict__.update(changes)
    return new


def replaced(msg: Any, **changes: Any) -> Any:
    """``dataclasses.replace(msg, **changes)`` of a message without the call through its
    ``__init__`` (``_with_fields``); the copy has fields of its own, so it drops the wire
    identity ``msg`` may carry (``_SENT``, ``_FP``). Field names are checked."""
    unknown = set(changes) - set(_codec(type(msg)).names)
    if unknown:
        raise TypeError(f"{type(msg).__name__} has no fields {sorted(unknown)}")
    new = _with_fields(msg, changes)
    new.__dict__.pop(_SENT, None)
    new.__dict__.pop(_FP, None)
    return new


def _wire_value(value: Any) -> Any:
    """One field of :func:`wire_record` (the inverse path of ``_encode_value``)."""
    kind = type(value)
    if kind is tuple:
        if all(type(v) in _PLAIN for v in value):  # the common case: nothing to change
            return value
        items = tuple(_wire_value(v) for v in value)
        return value if all(a is b for a, b in zip(items, value, strict=True)) else items
    if kind is np.ndarray:
        if value.dtype.kind == "f":
            arr = np.array(value, dtype=np.float64)
            arr.flags.writeable = False
            return arr
        return np.array(value, dtype=np.int64)
    if kind is Packet:
        payload = wire_record(value.payload)
        return value if payload is value.payload else _with_fields(value, {"payload": payload})
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


# ---------------------------------------------------------------------------------------- decode

_Decoder = Callable[[str, Any], Any]


@dataclass(frozen=True)
class _Codec:
    """A message class's compiled field list (see the section comment above)."""

    names: tuple[str, ...]
    fields: tuple[tuple[str, str, _Decoder, bool], ...]
    allowed: frozenset[str]
    build: Callable[[dict], Any]  # raw dict -> message, see ``_compile_build``


def _codec(cls: type) -> _Codec:
    """The cached codec of a message class, compiled from its type hints on first use."""
    cached = _CODECS.get(cls)
    if cached is None:
        hints = get_type_hints(cls, include_extras=True)
        entries = tuple(
            (
                f.name,
                f"{getattr(cls, 'KIND', cls.__name__)}.{f.name}",
                _DECODERS[_tag(hints[f.name])],
                f.default is not MISSING or f.default_factory is not MISSING,
            )
            for f in fields(cls)
        )
        names = tuple(name for name, _, _, _ in entries)
        cached = _Codec(
            names=names,
            fields=entries,
            allowed=frozenset((*names, "v", "kind")),
            build=_compile_build(cls, entries),
        )
        _CODECS[cls] = cached
    return cached


_CODECS: dict[type, _Codec] = {}


def _num(name: str, value: Any, kind: type) -> Any:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SchemaError("wrong_type", f"{name} must be a number")
    if kind is int:
        if not isinstance(value, int):
            raise SchemaError("wrong_type", f"{name} must be an integer")
        if not -(2**63) <= value < 2**63:
            raise SchemaError("out_of_range", f"{name} too large")
        return value
    value = float(value)
    if not math.isfinite(value) or abs(value) > 1e300:
        raise SchemaError("non_finite", f"{name} is NaN, inf or huge")
    return value


def _float(name: str, value: Any) -> float:
    """A finite float field: a plain in-range float passes at once (NaN fails the comparison)."""
    if type(value) is float and -1e300 <= value <= 1e300:
        return value
    return _num(name, value, float)


def _int(name: str, value: Any) -> int:
    """A 64-bit integer field (``bool`` is refused by ``_num``)."""
    if type(value) is int and -(2**63) <= value < 2**63:
        return value
    return _num(name, value, int)


def _vec3(name: str, value: Any) -> tuple[float, float, float]:
    if type(value) is not list or len(value) != 3:
        raise SchemaError("wrong_type", f"{name} must be a 3-vector")
    x, y, z = value
    return (_float(name, x), _float(name, y), _float(name, z))


_F8 = np.dtype("<f8")
_I4 = np.dtype("<i4")


def _array(name: str, value: Any, marker: type) -> np.ndarray:
    """Validate and decode an array field.

    A float64 array is a read-only view of the message bytes (no copy; messages are frozen and
    no consumer writes into them); an int32 array is widened to a fresh int64 array.
    """
    if type(value) is not dict or len(value) != 2 or "s" not in value or "d" not in value:
        raise SchemaError("wrong_type", f"{name} must be an array")
    shape, data = value["s"], value["d"]
    if type(shape) is not list or not all(type(s) is int and s >= 0 for s in shape):
        raise SchemaError("wrong_type", f"{name} has a bad shape")
    if type(data) is not bytes:
        raise SchemaError("wrong_type", f"{name} data must be bytes")
    count = math.prod(shape)
    if len(shape) > 3 or count > MAX_ARRAY_ELEMENTS:
        raise SchemaError("oversized", f"{name} too large")
    f64 = marker is _F64
    if len(data) != count * (8 if f64 else 4):
        raise SchemaError("truncated", f"{name} data length does not match its shape")
    if f64:
        arr = np.frombuffer(data, dtype=_F8).reshape(shape)
        if not np.isfinite(arr).all():
            raise SchemaError("non_finite", f"{name} contains NaN or inf")
        return arr
    arr_i = np.frombuffer(data, dtype=_I4).astype(np.int64).reshape(shape)
    if arr_i.size and arr_i.min() < 0:
        raise SchemaError("out_of_range", f"{name} has negative indices")
    return arr_i


def _bool(name: str, value: Any) -> bool:
    if type(value) is not bool:
        raise SchemaError("wrong_type", f"{name} must be a boolean")
    return value


def _bytes(name: str, value: Any) -> bytes:
    if type(value) is not bytes:
        raise SchemaError("wrong_type", f"{name} must be bytes")
    return value


def _str(name: str, value: Any) -> str:
    if type(value) is not str or len(value) > 256:
        raise SchemaError("wrong_type", f"{name} must be a short string")
    return value


def _list(name: str, value: Any, limit: int = MAX_PACKETS * 16) -> list:
    if type(value) is not list or len(value) > limit:
        raise SchemaError("wrong_type", f"{name} must be a list")
    return value


def _tuple_of(item: _Decoder) -> _Decoder:
    def decode_tuple(name: str, value: Any) -> tuple:
        return tuple(item(name, v) for v in _list(name, value))

    return decode_tuple


def _packets(name: str, value: Any) -> tuple[Packet, ...]:
    if len(_list(name, value)) > MAX_PACKETS:
        raise SchemaError("oversized", f"{name} has too many packets")
    return tuple(_packet(name, v) for v in value)


def _tag(hint: Any) -> str:
    """The decoder tag of a field type hint (computed once per field)."""
    if get_origin(hint) is Annotated:
        marker = get_args(hint)[1]
        return {_Vec3: "vec3", _F64: "f64", _I32: "i32"}[marker]
    if hint in (bool, int, float, str):
        return hint.__name__
    if get_origin(hint) is tuple:
        item = get_args(hint)[0]
        return "packets" if item is Packet else f"tuple_{item.__name__}"
    raise TypeError(f"unsupported field type {hint!r}")  # pragma: no cover


_DECODERS: dict[str, _Decoder] = {
    "float": _float,
    "int": _int,
    "bool": _bool,
    "str": _str,
    "vec3": _vec3,
    "f64": lambda name, value: _array(name, value, _F64),
    "i32": lambda name, value: _array(name, value, _I32),
    "packets": _packets,
    "tuple_int": _tuple_of(_int),
    "tuple_float": _tuple_of(_float),
    "tuple_str": _tuple_of(_str),
    "tuple_bytes": _tuple_of(_bytes),
}


def _packet(name: str, value: Any) -> Packet:
    if type(value) is not dict or value.keys() != {"src", "dst", "p"}:
        raise SchemaError("wrong_shape", f"{name} item is not a packet")
    payload = _from_dict(value["p"])
    if not isinstance(payload, PAYLOAD_KINDS):
        raise SchemaError("wrong_kind", f"{name}: {payload.KIND} cannot travel by radio")
    src = _str("packet.src", value["src"])
    if src != payload.src:
        raise SchemaError("forged_source", f"packet src {src!r} != payload src {payload.src!r}")
    return Packet(src=src, dst=_str("packet.dst", value["dst"]), payload=payload)


def _from_dict(raw: Any) -> Message:
    if type(raw) is not dict:
        raise SchemaError("wrong_shape", "message is not a map")
    if raw.get("v") != SCHEMA_VERSION:
        raise SchemaError("wrong_version", f"schema version {raw.get('v')!r} != {SCHEMA_VERSION}")
    cls = MESSAGE_TYPES.get(raw.get("kind"))  # type: ignore[arg-type]
    if cls is None:
        raise SchemaError("unknown_kind", f"kind {raw.get('kind')!r}")
    codec = _codec(cls)
    if not raw.keys() <= codec.allowed:
        extra = set(raw) - codec.allowed
        raise SchemaError("wrong_shape", f"{cls.KIND}: unknown fields {sorted(map(str, extra))}")
    msg = codec.build(raw)
    _check_ranges(msg)
    return msg


def _compile_build(cls: type, entries: tuple[tuple[str, str, _Decoder, bool], ...]) -> Any:
    """``raw dict -> cls(...)``: the field loop unrolled into generated code, once per class.

    Field by field in declaration order, like a loop over ``entries`` would: a missing required
    field raises ``wrong_shape``, a missing optional one takes its default, every present value
    goes through its decoder (plain in-range floats and ints are accepted inline, exactly the
    decoders' own fast paths); the first failure raises. Same checks, same errors, fewer calls.
    """
    env: dict[str, Any] = {"cls": cls, "ABSENT": _ABSENT, "SchemaError": SchemaError}
    lines = ["def build(raw):", "    get = raw.get"]
    kwargs = []
    defaults = {f.name: f for f in fields(cls)}
    for i, (name, qualified, decoder, optional) in enumerate(entries):
        env[f"D{i}"], env[f"Q{i}"] = decoder, qualified
        lines.append(f"    v = get({name!r}, ABSENT)")
        lines.append("    if v is ABSENT:")
        if optional:
            f = defaults[name]
            if f.default is not MISSING:
                env[f"F{i}"] = f.default
                lines.append(f"        x{i} = F{i}")
            else:
                env[f"F{i}"] = f.default_factory
                lines.append(f"        x{i} = F{i}()")
        else:
            missing = f"{getattr(cls, 'KIND', cls.__name__)}: missing field {name}"
            lines.append(f"        raise SchemaError('wrong_shape', {missing!r})")
        if decoder is _float:
            lines.append("    elif type(v) is float and -1e300 <= v <= 1e300:")
            lines.append(f"        x{i} = v")
        elif decoder is _int:
            lines.append(
                "    elif type(v) is int and -9223372036854775808 <= v < 9223372036854775808:"
            )
            lines.append(f"        x{i} = v")
        lines.append("    else:")
        lines.append(f"        x{i} = D{i}(Q{i}, v)")
        kwargs.append(f"{name}=x{i}")
    lines.append(f"    return cls({', '.join(kwargs)})")
    exec("\n".join(lines), env)  # noqa: S102 - source built above from the dataclass fields only
    return env["build"]


_ABSENT = object()


def _check_ranges(msg: Message) -> None:
    if msg.seq < 0 or msg.t_ns < 0:
        raise SchemaError("out_of_range", f"{msg.KIND}: negative seq or t_ns")
    tick = msg.tick if isinstance(msg, TickedMessage) else 0
    for name, value in (("tick", tick), ("agent", getattr(msg, "agent", 0))):
        if not 0 <= value <= 10**12 or (name == "agent" and value > MAX_ID):
            raise SchemaError("out_of_range", f"{msg.KIND}.{name} = {value}")
    if isinstance(msg, SensorFrame) and not (
        msg.poi_idx.shape == msg.sigma.shape == msg.range_m.shape and msg.poi_idx.ndim == 1
    ):
        raise SchemaError("wrong_shape", "sensor: poi_idx, sigma and range_m differ in shape")
    if isinstance(msg, SensorFrame) and msg.sigma.size and msg.sigma.min() <= 0:
        raise SchemaError("out_of_range", "sensor.sigma must be > 0")
    if isinstance(msg, Report) and (
        len(msg.fused_shares) % 2 or any(v < 0 for v in msg.fused_shares)
    ):
        raise SchemaError("wrong_shape", "report: fused_shares must be (sender, tick) pairs")
    if isinstance(msg, InfoShare) and (
        msg.gains.ndim != 2 or msg.gains.shape[0] != len(msg.sources)
    ):
        raise SchemaError("wrong_shape", "info_share: gains rows != sources")
    if isinstance(msg, Frame) and msg.pos_lvlh_m.shape != (len(msg.agent_ids), 3):
        raise SchemaError("wrong_shape", "frame: pos_lvlh_m shape != (len(agent_ids), 3)")
    if isinstance(msg, Frame) and not set(msg.tx_agents) <= set(msg.agent_ids):
        raise SchemaError("wrong_shape", "frame: tx_agents not among agent_ids")
    if isinstance(msg, Frame) and len(msg.tx_digests) != len(msg.tx_agents):
        raise SchemaError("wrong_shape", "frame: tx_digests and tx_agents differ in length")
    if isinstance(msg, Batch) and (
        msg.topic not in BATCH_TOPICS
        or len(msg.agents) != len(msg.parts)
        or len(set(msg.agents)) != len(msg.agents)
        or any(not 0 <= a <= MAX_ID for a in msg.agents)
    ):
        raise SchemaError(
            "wrong_shape", "batch: topic, or agents and parts (distinct ids, one part each)"
        )
    if isinstance(msg, AgentStep) and not 0 <= msg.n_packets <= 10**6:
        raise SchemaError("out_of_range", f"agent_step.n_packets = {msg.n_packets}")
    if isinstance(msg, AgentStep) and any(abs(c) > MAX_IMPULSE_MPS for c in msg.dv_cmd_lvlh_mps):
        raise SchemaError("out_of_range", "agent_step.dv_cmd_lvlh_mps beyond the thruster's reach")


# ------------------------------------------------------------------- checks against the scenario
#
# ``decode`` knows nothing of the run; these functions check a decoded message against the
# scenario's sizes (agents, POIs) and the roles (who may publish which kind about whom). The cores
# call them in ``accept`` (counted by reason, never raised: a core never raises on a message).


@dataclass(frozen=True)
class Limits:
    """The sizes a message is checked against: agent count and POI count of the scenario, and
    (``wire.claims.claim_limits``; infinite: unchecked) the physics bounds on what an agent may
    claim -- the information one agent can add to one POI per second at the closest range the
    geometry allows (``max_gain_rate``), ``max(phi psi)`` (``max_h_per_gain``: ``H_i`` is at most
    that times the information gained), ``1 / d_min^2`` and one tick of slack (``dt_s``)."""

    n_agents: int
    n_pois: int
    max_gain_rate: float = math.inf
    max_h_per_gain: float = math.inf
    max_inv_range_sq: float = math.inf
    dt_s: float = 0.0


CLAIM_RTOL = 1e-6
"""Relative rounding slack of the claim bounds (every bound is orders of magnitude loose)."""


def claim_problem(payload: Report | InfoShare, limits: Limits) -> str | None:
    """Why an agent's report or share claims what no sensor can physically give (a reason tag),
    or None: negative cumulative sums (``out_of_range``); more information than ``max_gain_rate``
    for the time elapsed, ``H_i`` above ``max_h_per_gain`` times the information gained, more
    ``1/d^2`` than the closest range allows, more observations than POIs x ticks
    (``impossible_claim``). The one check of the ground and of every neighbour (docs/fdir.md,
    "Physics bounds on claims"). Unchecked with the default (infinite) limits: the comms proxy
    carries claims to the ground, which judges them (and counts them as evidence)."""
    if math.isinf(limits.max_gain_rate):
        return None
    elapsed_s = max(payload.t_ns, 0) * 1e-9 + limits.dt_s
    cap = limits.max_gain_rate * elapsed_s * (1.0 + CLAIM_RTOL)
    if isinstance(payload, InfoShare):
        if payload.gains.size and float(payload.gains.max()) > cap:
            return "impossible_claim"
        return None
    sums = (
        payload.h_i,
        payload.gain_sum,
        payload.range_sum_m,
        payload.nav_range_sum_m,
        payload.inv_range_sq_sum,
        payload.pointing_err_sum_rad,
    )
    if min(sums) < 0.0:
        return "out_of_range"
    if payload.gain_sum > limits.n_pois * cap:
        return "impossible_claim"
    if payload.h_i > limits.max_h_per_gain * payload.gain_sum * (1.0 + CLAIM_RTOL) + 1e-300:
        return "impossible_claim"
    if payload.inv_range_sq_sum > limits.max_inv_range_sq * payload.n_obs * (1.0 + CLAIM_RTOL):
        return "impossible_claim"
    if limits.dt_s > 0 and payload.n_obs > limits.n_pois * (elapsed_s / limits.dt_s + 1.0):
        return "impossible_claim"
    return None


def _agent_ok(agent: int, limits: Limits) -> bool:
    return 0 <= agent < limits.n_agents


def payload_problem(payload: RadioPayload, limits: Limits) -> str | None:
    """Why a radio payload does not fit the scenario (a reason tag), or None."""
    if not _agent_ok(payload.agent, limits):
        return "agent_out_of_range"
    if isinstance(payload, Report):
        if not -1 <= payload.target_poi < limits.n_pois:
            return "poi_index_out_of_range"
        if payload.n_obs < 0 or payload.epoch < 0:
            return "out_of_range"
        if payload.src != f"agent-{payload.agent}":
            return "forged_source"  # an agent reports only about itself
        return claim_problem(payload, limits)
    if isinstance(payload, InfoShare):
        if payload.src != f"agent-{payload.agent}":
            return "forged_source"  # a share is sent by the agent it names
        if payload.gains.shape != (len(payload.sources), limits.n_pois):
            return "wrong_shape"
        if len(set(payload.sources)) != len(payload.sources) or not all(
            _agent_ok(s, limits) for s in payload.sources
        ):
            return "agent_out_of_range"
        if payload.gains.size and payload.gains.min() < 0:
            return "out_of_range"
        return claim_problem(payload, limits)
    if isinstance(payload, Ack):
        if payload.src != "ground":
            return "forged_source"  # only the ground acks
        if any(seq < 1 for seq in payload.acked) or any(seq < 1 for seq in payload.shares):
            return "out_of_range"
        return None
    if isinstance(payload, Command):
        if payload.src != "ground":
            return "forged_source"  # only the ground commands
        if payload.command_id < 1:
            return "out_of_range"
        return None
    if isinstance(payload, CommandAck):
        if payload.src != f"agent-{payload.agent}":
            return "forged_source"  # an agent acks only its own commands
        if any(i < 1 for i in (*payload.command_ids, *payload.refused)):
            return "out_of_range"
        return None
    return "wrong_kind"  # pragma: no cover - decode admits only the payload kinds


def packet_problem(packet: Packet, sender: str, limits: Limits) -> str | None:
    """Why a packet transmitted by node ``sender`` is not allowed (a reason tag), or None.

    Who may send what about whom: an agent sends its own reports (to the ground) and its own
    information shares (to ``*`` or the ground) and its command acks (to the ground); only the
    ground sends acks and commands, each to its agent.
    """
    payload = packet.payload
    if packet.src != sender or payload.src != sender:
        return "forged_source"
    problem = payload_problem(payload, limits)
    if problem is not None:
        return problem
    agents = {f"agent-{i}" for i in range(limits.n_agents)}
    if isinstance(payload, Ack | Command):
        return None if packet.dst == f"agent-{payload.agent}" else "bad_destination"
    if sender not in agents:
        return "forged_source"
    if isinstance(payload, Report | CommandAck) and packet.dst != "ground":
        return "bad_destination"
    if packet.dst not in ("*", "ground", *agents) or packet.dst == sender:
        return "bad_destination"
    return None


def message_problem(msg: Message, limits: Limits) -> str | None:
    """Why a top-level message does not fit the scenario (a reason tag), or None.

    Bundles are checked packet by packet with :func:`packet_problem` by their receivers (a bad
    packet is dropped and counted, its bundle kept: the lockstep goes on).
    """
    if isinstance(msg, Frame | Roster):
        ids = msg.agent_ids
        if len(set(ids)) != len(ids) or not all(_agent_ok(a, limits) for a in ids):
            return "agent_out_of_range"
        if isinstance(msg, Frame) and len(set(msg.tx_agents)) != len(msg.tx_agents):
            return "agent_out_of_range"
    elif isinstance(msg, Mail):
        nodes = {f"agent-{i}" for i in range(limits.n_agents)} | {"ground"}
        if len(set(msg.dst)) != len(msg.dst) or not set(msg.dst) <= nodes:
            return "bad_destination"
    elif isinstance(msg, SensorFrame):
        if not _agent_ok(msg.agent, limits):
            return "agent_out_of_range"
        if msg.poi_idx.size and msg.poi_idx.max() >= limits.n_pois:
            return "poi_index_out_of_range"
        if not msg.dt_s > 0 or (msg.range_m.size and msg.range_m.min() <= 0):
            return "out_of_range"
    elif isinstance(msg, AgentStep):
        if not _agent_ok(msg.agent, limits):
            return "agent_out_of_range"
        if not -1 <= msg.target_poi < limits.n_pois:
            return "poi_index_out_of_range"
    return None


def digest(msg: Message) -> int:
    """A 63-bit fingerprint of a message's wire bytes (BLAKE2b, 8 bytes, top bit dropped: a
    msgpack int64), never 0. A step and a frame name the bundle they vouch for by it, so that
    a receiver holding several copies of a slot takes the one the chain of its clock names.

    Computed once per message: a decoded message of a :data:`DIGESTED` kind has it from the
    bytes it came in (:func:`decode`), our own keeps the bytes it was encoded to, which
    :func:`encode` then returns (see ``_SENT``)."""
    state = msg.__dict__
    value = state.get(_FP)
    if value is None:
        data = msgpack.packb(_to_dict(msg), use_bin_type=True)
        state[_SENT] = data
        value = state[_FP] = fingerprint(data)
    return value


def fingerprint(data: bytes) -> int:
    """:func:`digest` of a message's wire bytes, valid or not (a refused bundle is named by it)."""
    value = int.from_bytes(hashlib.blake2b(data, digest_size=8).digest(), "big") >> 1
    return value or 1


def raw_tick(data: bytes) -> int | None:
    """The ``tick`` field of msgpack bytes that failed validation, if it has a plain one."""
    if len(data) > MAX_MESSAGE_BYTES:
        return None
    try:
        raw = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True)
    except Exception:  # garbage: no tick
        return None
    tick = raw.get("tick") if type(raw) is dict else None
    return tick if type(tick) is int and 0 <= tick < 2**63 else None


PACKET_OVERHEAD_BYTES = 512
"""Held-memory estimate of one packet besides its arrays and tuples (its fixed fields)."""

TUPLE_ITEM_BYTES = 32
"""Held-memory estimate of one item of a decoded tuple (a pointer and a Python int or float
object): a command's ``ints`` / ``floats`` are tuples, up to ``MAX_MESSAGE_BYTES`` of them."""


def _tuple_bytes(value: tuple) -> int:
    """``TUPLE_ITEM_BYTES`` per item of ``value``, nested tuples counted the same way."""
    total = TUPLE_ITEM_BYTES * len(value)
    for v in value:
        if type(v) is tuple:
            total += _tuple_bytes(v)
    return total


def _held_names(cls: type) -> tuple[str, ...]:
    """The fields of ``cls`` that can hold memory (:func:`held_bytes`): arrays, tuples and
    packets; a plain number, string or flag field counts 0 bytes there (cached per class)."""
    names = _HELD_NAMES.get(cls)
    if names is None:
        hints = get_type_hints(cls, include_extras=True)
        plain = ("int", "float", "str", "bool")
        names = tuple(n for n in _codec(cls).names if _tag(hints[n]) not in plain)
        _HELD_NAMES[cls] = names
    return names


_HELD_NAMES: dict[type, tuple[str, ...]] = {}


def held_bytes(msg: Message) -> int:
    """An upper estimate of the memory a decoded message holds [bytes]: its float/int arrays
    (decoded arrays are views of the received bytes, which they keep alive) plus
    ``PACKET_OVERHEAD_BYTES`` per packet and for the message itself, ``TUPLE_ITEM_BYTES`` per
    item of its tuples (look-ahead budgets). Only the fields that can hold any are visited
    (``_held_names``: a decoded message's plain fields are plain values)."""
    total = PACKET_OVERHEAD_BYTES
    for name in _held_names(type(msg)):
        value = getattr(msg, name)
        if isinstance(value, np.ndarray):
            total += value.nbytes
        elif type(value) is tuple and value and isinstance(value[0], Packet):
            total += sum(held_bytes(p.payload) + PACKET_OVERHEAD_BYTES for p in value)
        elif type(value) is tuple:
            total += _tuple_bytes(value)
    return total


def same_message(a: Message, b: Message) -> bool:
    """Whether two messages are the same on the wire (a re-sent duplicate, not a conflict)."""
    return a is b or encode(a) == encode(b)


def decode(data: bytes) -> Message:
    """Parse and validate msgpack bytes into a message; raise ``SchemaError`` on anything wrong."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise SchemaError("wrong_type", "payload is not bytes")
    if len(data) > MAX_MESSAGE_BYTES:
        raise SchemaError("oversized", f"{len(data)} bytes")
    data = bytes(data)
    try:
        raw = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types for garbage
        raise SchemaError("not_msgpack", type(exc).__name__) from None
    try:
        msg = _from_dict(raw)
    except SchemaError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        raise SchemaError("wrong_shape", str(exc)[:120]) from None
    if type(msg) in DIGESTED:  # its receiver digests it: from these bytes (see ``_FP``)
        msg.__dict__[_FP] = fingerprint(data)
    return msg


DIGESTED: frozenset[type[Message]] = frozenset({SensorFrame, TxBundle})
"""The kinds whose receivers take their :func:`digest` (the agent its sensor frame, comms and
the sim the bundles): :func:`decode` fingerprints their bytes as it decodes them."""


def kinds() -> tuple[str, ...]:
    """Every message kind in this schema (checked against docs/protocol.md by a test)."""
    return tuple(MESSAGE_TYPES)
