"""A message's wire identity is computed once (issue 38): ``digest`` of a decoded frame or bundle
comes from the bytes it arrived as, ``encode`` after ``digest`` returns the bytes the digest was
taken of, a record keeps both, and ``held_bytes`` visits only the fields that can hold memory --
each equal to what recomputing from scratch gives."""

from __future__ import annotations

import dataclasses

import msgpack
import numpy as np
import pytest

from swarm_fdir.wire.schema import (
    PACKET_OVERHEAD_BYTES,
    Ack,
    AgentStep,
    Command,
    InfoShare,
    Message,
    Packet,
    Report,
    RxBundle,
    SensorFrame,
    TxBundle,
    _codec,
    _to_dict,
    decode,
    digest,
    encode,
    fingerprint,
    held_bytes,
    replaced,
    wire_record,
)


def _fresh_encode(msg: Message) -> bytes:
    """The bytes of ``msg`` from its fields alone (no cached identity)."""
    return msgpack.packb(_to_dict(msg), use_bin_type=True)


def _frame(seed: int = 0) -> SensorFrame:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 60))
    return SensorFrame(
        src="sim",
        seq=3,
        t_ns=3_000_000_000,
        tick=3,
        agent=1,
        dt_s=1.0,
        nav_pos_lvlh_m=tuple(rng.normal(size=3).tolist()),
        nav_vel_lvlh_mps=tuple(rng.normal(size=3).tolist()),
        boresight_lvlh=(1.0, 0.0, 0.0),
        poi_idx=np.sort(rng.choice(1000, size=n, replace=False)),
        sigma=rng.random(n) + 0.1,
        range_m=rng.random(n) * 50 + 10,
        prev_digest=12345,
    )


def _bundle() -> TxBundle:
    share = InfoShare(src="agent-0", seq=1, t_ns=0, agent=0, sources=(0, 1), gains=np.ones((2, 4)))
    report = Report(
        src="agent-0",
        seq=4,
        t_ns=60_000_000_000,
        agent=0,
        h_i=12.5,
        n_obs=40,
        gain_sum=3.0,
        range_sum_m=2000.0,
        nav_range_sum_m=2001.0,
        inv_range_sq_sum=0.02,
        pointing_err_sum_rad=0.5,
        nav_pos_lvlh_m=(1.0, 2.0, 3.0),
        nav_vel_lvlh_mps=(0.0, 0.0, 0.0),
        boresight_lvlh=(0.0, 1.0, 0.0),
        target_poi=7,
        epoch=1,
    )
    return TxBundle(
        src="agent-0",
        tick=3,
        packets=(
            Packet(src="agent-0", dst="*", payload=share),
            Packet(src="agent-0", dst="ground", payload=report),
        ),
    )


def test_digest_of_received_bytes_equals_the_senders_and_the_re_encoded_one() -> None:
    for msg in [*(_frame(s) for s in range(20)), _bundle()]:
        sent = _fresh_encode(msg)
        assert digest(msg) == fingerprint(sent)  # the sender's
        assert encode(msg) == sent  # the bytes the digest was taken of, not new ones
        received = decode(sent)
        assert digest(received) == fingerprint(_fresh_encode(received)) == digest(msg)
        record = wire_record(msg)  # the in-process path carries it
        assert digest(record) == digest(msg) and encode(record) == sent
        assert _fresh_encode(record) == sent  # and the record really has that encoding


def test_a_record_of_an_undigested_message_digests_from_its_fields() -> None:
    frame = _frame(7)
    record = wire_record(frame)
    assert digest(record) == fingerprint(_fresh_encode(frame))


def test_a_changed_copy_does_not_keep_the_identity() -> None:
    frame = _frame(3)
    digest(frame)
    changed = dataclasses.replace(frame, prev_digest=999)  # as the sim chains its frames
    assert decode(encode(changed)).prev_digest == 999
    assert digest(changed) == fingerprint(_fresh_encode(changed)) != digest(frame)


def _reference_held_bytes(msg: Message) -> int:
    """``held_bytes`` as it was: every field visited, nested tuples by a generator sum."""

    def tuple_bytes(value: tuple) -> int:
        return sum(32 + (tuple_bytes(v) if type(v) is tuple else 0) for v in value)

    total = PACKET_OVERHEAD_BYTES
    for name in _codec(type(msg)).names:
        value = getattr(msg, name)
        if isinstance(value, np.ndarray):
            total += value.nbytes
        elif type(value) is tuple and value and isinstance(value[0], Packet):
            total += sum(_reference_held_bytes(p.payload) + PACKET_OVERHEAD_BYTES for p in value)
        elif type(value) is tuple:
            total += tuple_bytes(value)
    return total


def test_held_bytes_equals_the_every_field_walk() -> None:
    command = Command(
        src="ground",
        seq=1,
        t_ns=0,
        agent=2,
        command_id=1,
        command="fly_plan",
        ints=(1, 2, 3),
        floats=(0.5, 0.25),
    )
    bundle = _bundle()
    msgs: list[Message] = [
        *(_frame(s) for s in range(5)),
        bundle,
        decode(encode(bundle)),
        RxBundle(src="comms", tick=3, dst="agent-1", packets=bundle.packets),
        AgentStep(src="agent-1", tick=3, agent=1, boresight_cmd_lvlh=(1.0, 0.0, 0.0), target_poi=4),
        Ack(src="ground", agent=1, acked=(1, 2)),
        command,
        decode(
            encode(
                TxBundle(
                    src="ground",
                    tick=1,
                    packets=(Packet(src="ground", dst="agent-2", payload=command),),
                )
            )
        ),
    ]
    for msg in msgs:
        assert held_bytes(msg) == _reference_held_bytes(msg), type(msg).__name__


def test_replaced_is_dataclasses_replace_without_the_identity() -> None:
    frame = _frame(5)
    digest(frame)
    fast = replaced(frame, rx_due=True, prev_digest=42)
    slow = dataclasses.replace(frame, rx_due=True, prev_digest=42)
    assert _fresh_encode(fast) == _fresh_encode(slow) and encode(fast) == encode(slow)
    assert digest(fast) == digest(slow) != digest(frame)
    assert frame.prev_digest == 12345 and not frame.rx_due  # the original is left as it was
    with pytest.raises(TypeError, match="no fields"):
        replaced(frame, not_a_field=1)
