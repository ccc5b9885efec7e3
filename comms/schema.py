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

import math
from dataclasses import MISSING, dataclass, field, fields
from typing import Annotated, Any, ClassVar, get_args, get_origin, get_type_hints

import msgpack
import numpy as np

SCHEMA_VERSION = 1
MAX_MESSAGE_BYTES = 16 * 1024 * 1024
MAX_ARRAY_ELEMENTS = 4_000_000
MAX_PACKETS = 4096
MAX_ID = 1_000_000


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


@dataclass(frozen=True, kw_only=True)
class Message:
    """Common header of every message."""

    KIND: ClassVar[str] = ""
    src: str
    seq: int = 0
    t_ns: int = 0


@dataclass(frozen=True, kw_only=True)
class Truth(Message):
    """Sim -> comms: true positions of the live agents at ``tick``, LVLH, m (also the proxy's clock:
    ``agent_ids`` are the agents still in the barrier)."""

    KIND: ClassVar[str] = "truth"
    tick: int
    agent_ids: tuple[int, ...]
    pos_lvlh_m: FloatArray  # (N, 3)


@dataclass(frozen=True, kw_only=True)
class SensorFrame(Message):
    """Sim -> agent: the agent's own sensors at ``tick`` (onboard, not over the radio).

    ``poi_idx``/``sigma``/``range_m`` is the camera measurement over ``[t, t + dt]``: the POIs
    seen, the variance *rate* achieved for each (``sigma = k d^2`` nominally, in s per unit
    information) and the measured range. ``nav_*`` is the navigation solution; ``boresight_lvlh``
    the attitude determination (unit vector). ``report_gain`` and ``tx_enabled`` are the
    fault-injection harness for onboard-software faults (nominal 1.0 and true).
    """

    KIND: ClassVar[str] = "sensor"
    tick: int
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


@dataclass(frozen=True, kw_only=True)
class Actuation(Message):
    """Agent -> sim: pointing command for the next tick; also the agent's barrier signal."""

    KIND: ClassVar[str] = "actuation"
    tick: int
    agent: int
    boresight_cmd_lvlh: Vec3
    target_poi: int


@dataclass(frozen=True, kw_only=True)
class Report(Message):
    """Agent -> ground (radio): cumulative task progress; ``seq`` is the report number.

    Cumulative values make a lost report cost only resolution. ``h_i`` is the agent's cumulative
    contribution (paper eq. "decomposed_cost"); ``n_obs`` the cumulative number of POI
    observations, ``gain_sum`` the cumulative information gained, ``range_sum_m`` the cumulative
    sum of measured ranges over observations, ``nav_range_sum_m`` the same ranges computed from
    the navigation position (a navigation-consistency statistic), ``inv_range_sq_sum`` the sum of
    ``1/d^2`` over observations (with ``dt/k`` it gives the information a nominal camera would
    have gained), ``pointing_err_sum_rad`` the cumulative per-tick angle between the attitude and the
    previous attitude slewed towards the previous command under the slew-rate limit (the
    actuator's tracking error); the rest is the state at report time.
    """

    KIND: ClassVar[str] = "report"
    agent: int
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


@dataclass(frozen=True, kw_only=True)
class InfoShare(Message):
    """Agent -> neighbours and ground (radio): cumulative information gains per source agent.

    ``gains[j]`` is the cumulative information agent ``sources[j]`` added to each POI, as known to
    the sender (its own row and relayed rows). Fusion takes the elementwise maximum per source, so
    duplicated, late or reordered shares change nothing.
    """

    KIND: ClassVar[str] = "info_share"
    agent: int
    sources: tuple[int, ...]
    gains: FloatArray  # (S, M)


@dataclass(frozen=True, kw_only=True)
class Ack(Message):
    """Ground -> agent (radio): report sequence numbers received (store-and-forward pruning)."""

    KIND: ClassVar[str] = "ack"
    agent: int
    acked: tuple[int, ...]


PAYLOAD_KINDS: tuple[type[Message], ...] = (Report, InfoShare, Ack)


@dataclass(frozen=True, kw_only=True)
class Packet:
    """One radio message: from node ``src`` to node ``dst`` (``"*"``: every other agent)."""

    src: str
    dst: str
    payload: Message


@dataclass(frozen=True, kw_only=True)
class TxBundle(Message):
    """Node -> comms: everything the node transmitted during ``tick`` (possibly nothing).

    The ground's bundle is also its barrier signal to the sim (the sim subscribes to it)."""

    KIND: ClassVar[str] = "tx_bundle"
    tick: int
    packets: tuple[Packet, ...] = field(default=())


@dataclass(frozen=True, kw_only=True)
class RxBundle(Message):
    """Comms -> node: everything delivered to ``dst`` at the start of ``tick``."""

    KIND: ClassVar[str] = "rx_bundle"
    tick: int
    dst: str
    packets: tuple[Packet, ...] = field(default=())


@dataclass(frozen=True, kw_only=True)
class Stop(Message):
    """Sim -> every node: the run is over (``reason``: ``complete`` or an error)."""

    KIND: ClassVar[str] = "stop"
    reason: str


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.KIND: cls
    for cls in (Truth, SensorFrame, Actuation, Report, InfoShare, Ack, TxBundle, RxBundle, Stop)
}


# ---------------------------------------------------------------------------------------- encode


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
    for name, _, _ in _specs(type(msg))[0]:
        out[name] = _encode_value(getattr(msg, name))
    return out


def encode(msg: Message) -> bytes:
    """Serialise a message to msgpack bytes."""
    return msgpack.packb(_to_dict(msg), use_bin_type=True)


# ---------------------------------------------------------------------------------------- decode


def _specs(cls: type) -> tuple[list[tuple[str, str, bool]], set[str]]:
    """Cached ``(name, decoder tag, optional)`` per field of a message class."""
    cached = _SPECS.get(cls)
    if cached is None:
        hints = get_type_hints(cls, include_extras=True)
        specs = [
            (
                f.name,
                _tag(hints[f.name]),
                f.default is not MISSING or f.default_factory is not MISSING,
            )
            for f in fields(cls)
        ]
        cached = (specs, {name for name, _, _ in specs})
        _SPECS[cls] = cached
    return cached


_SPECS: dict[type, tuple[list[tuple[str, str, bool]], set[str]]] = {}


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


def _array(name: str, value: Any, marker: type) -> np.ndarray:
    if not isinstance(value, dict) or set(value) != {"s", "d"}:
        raise SchemaError("wrong_type", f"{name} must be an array")
    shape, data = value["s"], value["d"]
    if not isinstance(shape, list) or not all(
        isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape
    ):
        raise SchemaError("wrong_type", f"{name} has a bad shape")
    if not isinstance(data, bytes):
        raise SchemaError("wrong_type", f"{name} data must be bytes")
    count = math.prod(shape)
    if len(shape) > 3 or count > MAX_ARRAY_ELEMENTS:
        raise SchemaError("oversized", f"{name} too large")
    dtype = "<f8" if marker is _F64 else "<i4"
    if len(data) != count * np.dtype(dtype).itemsize:
        raise SchemaError("truncated", f"{name} data length does not match its shape")
    arr = (
        np.frombuffer(data, dtype=dtype)
        .reshape(shape)
        .astype(np.float64 if marker is _F64 else np.int64)
    )
    if marker is _F64 and not np.all(np.isfinite(arr)):
        raise SchemaError("non_finite", f"{name} contains NaN or inf")
    if marker is _I32 and arr.size and (arr.min() < 0):
        raise SchemaError("out_of_range", f"{name} has negative indices")
    return arr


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


def _decode_value(name: str, value: Any, tag: str) -> Any:
    if tag == "float" or tag == "int":
        return _num(name, value, float if tag == "float" else int)
    if tag == "vec3":
        if not isinstance(value, list) or len(value) != 3:
            raise SchemaError("wrong_type", f"{name} must be a 3-vector")
        return tuple(_num(name, v, float) for v in value)
    if tag == "f64":
        return _array(name, value, _F64)
    if tag == "i32":
        return _array(name, value, _I32)
    if tag == "bool":
        if not isinstance(value, bool):
            raise SchemaError("wrong_type", f"{name} must be a boolean")
        return value
    if tag == "str":
        if not isinstance(value, str) or len(value) > 256:
            raise SchemaError("wrong_type", f"{name} must be a short string")
        return value
    if not isinstance(value, list) or len(value) > MAX_PACKETS * 16:
        raise SchemaError("wrong_type", f"{name} must be a list")
    if tag == "packets":
        if len(value) > MAX_PACKETS:
            raise SchemaError("oversized", f"{name} has too many packets")
        return tuple(_packet(name, v) for v in value)
    return tuple(_decode_value(name, v, tag[6:]) for v in value)


def _packet(name: str, value: Any) -> Packet:
    if not isinstance(value, dict) or set(value) != {"src", "dst", "p"}:
        raise SchemaError("wrong_shape", f"{name} item is not a packet")
    payload = _from_dict(value["p"])
    if not isinstance(payload, PAYLOAD_KINDS):
        raise SchemaError("wrong_kind", f"{name}: {payload.KIND} cannot travel by radio")
    src = _decode_value("packet.src", value["src"], "str")
    if src != payload.src:
        raise SchemaError("forged_source", f"packet src {src!r} != payload src {payload.src!r}")
    return Packet(src=src, dst=_decode_value("packet.dst", value["dst"], "str"), payload=payload)


def _from_dict(raw: Any) -> Message:
    if not isinstance(raw, dict):
        raise SchemaError("wrong_shape", "message is not a map")
    if raw.get("v") != SCHEMA_VERSION:
        raise SchemaError("wrong_version", f"schema version {raw.get('v')!r} != {SCHEMA_VERSION}")
    cls = MESSAGE_TYPES.get(raw.get("kind"))  # type: ignore[arg-type]
    if cls is None:
        raise SchemaError("unknown_kind", f"kind {raw.get('kind')!r}")
    specs, names = _specs(cls)
    if len(raw) > len(names) + 2 or not set(raw) <= names | {"v", "kind"}:
        extra = set(raw) - names - {"v", "kind"}
        raise SchemaError("wrong_shape", f"{cls.KIND}: unknown fields {sorted(map(str, extra))}")
    values: dict[str, Any] = {}
    for name, hint, optional in specs:
        if name not in raw:
            if optional:
                continue
            raise SchemaError("wrong_shape", f"{cls.KIND}: missing field {name}")
        values[name] = _decode_value(f"{cls.KIND}.{name}", raw[name], hint)
    msg = cls(**values)
    _check_ranges(msg)
    return msg


def _check_ranges(msg: Message) -> None:
    if msg.seq < 0 or msg.t_ns < 0:
        raise SchemaError("out_of_range", f"{msg.KIND}: negative seq or t_ns")
    for name in ("tick", "agent"):
        value = getattr(msg, name, 0)
        if not 0 <= value <= 10**12 or (name == "agent" and value > MAX_ID):
            raise SchemaError("out_of_range", f"{msg.KIND}.{name} = {value}")
    if isinstance(msg, SensorFrame) and not (
        msg.poi_idx.shape == msg.sigma.shape == msg.range_m.shape and msg.poi_idx.ndim == 1
    ):
        raise SchemaError("wrong_shape", "sensor: poi_idx, sigma and range_m differ in shape")
    if isinstance(msg, SensorFrame) and msg.sigma.size and msg.sigma.min() <= 0:
        raise SchemaError("out_of_range", "sensor.sigma must be > 0")
    if isinstance(msg, InfoShare) and (
        msg.gains.ndim != 2 or msg.gains.shape[0] != len(msg.sources)
    ):
        raise SchemaError("wrong_shape", "info_share: gains rows != sources")
    if isinstance(msg, Truth) and msg.pos_lvlh_m.shape != (len(msg.agent_ids), 3):
        raise SchemaError("wrong_shape", "truth: pos_lvlh_m shape != (len(agent_ids), 3)")


def decode(data: bytes) -> Message:
    """Parse and validate msgpack bytes into a message; raise ``SchemaError`` on anything wrong."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise SchemaError("wrong_type", "payload is not bytes")
    if len(data) > MAX_MESSAGE_BYTES:
        raise SchemaError("oversized", f"{len(data)} bytes")
    try:
        raw = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types for garbage
        raise SchemaError("not_msgpack", type(exc).__name__) from None
    try:
        return _from_dict(raw)
    except SchemaError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        raise SchemaError("wrong_shape", str(exc)[:120]) from None


def kinds() -> tuple[str, ...]:
    """Every message kind in this schema (checked against docs/protocol.md by a test)."""
    return tuple(MESSAGE_TYPES)
