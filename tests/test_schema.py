"""The schema: round trips, validation of every kind of bad input, docs coverage."""

from __future__ import annotations

from pathlib import Path

import msgpack
import numpy as np
import pytest

from swarm_fdir.wire import keys
from swarm_fdir.wire.keys import Topic
from swarm_fdir.wire.schema import (
    Ack,
    AgentStep,
    Frame,
    InfoShare,
    Limits,
    Mail,
    Packet,
    Report,
    SchemaError,
    SensorFrame,
    Stop,
    TxBundle,
    decode,
    encode,
    kinds,
    message_problem,
)

ROOT = Path(__file__).resolve().parents[1]


def _sensor(**kw) -> SensorFrame:
    base = dict(
        src="sim",
        seq=1,
        t_ns=10,
        tick=1,
        agent=2,
        dt_s=1.0,
        nav_pos_lvlh_m=(1.0, 2.0, 3.0),
        nav_vel_lvlh_mps=(0.0, 0.1, 0.0),
        boresight_lvlh=(1.0, 0.0, 0.0),
        poi_idx=np.array([3, 5]),
        sigma=np.array([0.2, 0.3]),
        range_m=np.array([40.0, 50.0]),
    )
    return SensorFrame(**{**base, **kw})


def _report(**kw) -> Report:
    base = dict(
        src="agent-1",
        seq=4,
        t_ns=60_000_000_000,
        agent=1,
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
    return Report(**{**base, **kw})


def test_round_trips() -> None:
    s = decode(encode(_sensor()))
    assert (
        isinstance(s, SensorFrame)
        and s.poi_idx.tolist() == [3, 5]
        and s.nav_pos_lvlh_m == (1.0, 2.0, 3.0)
    )
    share = InfoShare(src="agent-0", seq=1, t_ns=0, agent=0, sources=(0, 1), gains=np.ones((2, 4)))
    tx = TxBundle(
        src="agent-0",
        tick=3,
        packets=(
            Packet(src="agent-0", dst="*", payload=share),
            Packet(src="agent-0", dst="ground", payload=_report(src="agent-0", agent=0)),
        ),
    )
    back = decode(encode(tx))
    assert back.packets[0].payload.gains.shape == (2, 4)
    assert back.packets[1].payload == _report(src="agent-0", agent=0)
    assert decode(encode(Ack(src="ground", agent=1, acked=(1, 2)))).acked == (1, 2)


def _raw(msg) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda d: d.update(v=99), "wrong_version"),
        (lambda d: d.update(kind="nope"), "unknown_kind"),
        (lambda d: d.pop("tick"), "wrong_shape"),
        (lambda d: d.update(extra=1), "wrong_shape"),
        (lambda d: d.update(tick="3"), "wrong_type"),
        (lambda d: d.update(tick=True), "wrong_type"),
        (lambda d: d.update(dt_s=float("nan")), "non_finite"),
        (lambda d: d.update(dt_s=float("inf")), "non_finite"),
        (lambda d: d.update(dt_s=1e301), "non_finite"),
        (lambda d: d.update(t_ns=-5), "out_of_range"),
        (lambda d: d.update(nav_pos_lvlh_m=[1.0, 2.0]), "wrong_type"),
        (lambda d: d["sigma"].update(d=d["sigma"]["d"][:-3]), "truncated"),
        (lambda d: d["sigma"].update(d=np.array([np.nan, 1.0]).tobytes()), "non_finite"),
        (lambda d: d["poi_idx"].update(d=np.array([-1, 2], dtype="<i4").tobytes()), "out_of_range"),
        (
            lambda d: d["poi_idx"].update(s=[3], d=np.array([1, 2, 3], dtype="<i4").tobytes()),
            "wrong_shape",
        ),
    ],
)
def test_bad_messages_rejected_with_reason(mutate, reason: str) -> None:
    raw = _raw(_sensor())
    mutate(raw)
    with pytest.raises(SchemaError) as err:
        decode(msgpack.packb(raw, use_bin_type=True))
    assert err.value.reason == reason


@pytest.mark.parametrize(
    "data", [b"", b"\xc1", b"garbage!!", msgpack.packb([1, 2, 3]), msgpack.packb(7)]
)
def test_garbage_rejected(data: bytes) -> None:
    with pytest.raises(SchemaError):
        decode(data)


def test_truncated_msgpack_rejected() -> None:
    data = encode(_sensor())
    for cut in (1, len(data) // 2, len(data) - 1):
        with pytest.raises(SchemaError):
            decode(data[:cut])


def test_forged_packet_source_rejected() -> None:
    tx = TxBundle(
        src="agent-2", tick=1, packets=(Packet(src="agent-2", dst="ground", payload=_report()),)
    )
    with pytest.raises(SchemaError) as err:
        decode(encode(tx))
    assert err.value.reason == "forged_source"


def test_non_radio_payload_rejected() -> None:
    tx = TxBundle(
        src="agent-1",
        tick=1,
        packets=(Packet(src="sim", dst="ground", payload=Stop(src="sim", tick=0, reason="x")),),
    )
    with pytest.raises(SchemaError) as err:
        decode(encode(tx))
    assert err.value.reason == "wrong_kind"


def test_oversized_rejected() -> None:
    with pytest.raises(SchemaError) as err:
        decode(b"\x00" * (17 * 1024 * 1024))
    assert err.value.reason == "oversized"


def test_every_kind_documented_in_protocol_md() -> None:
    doc = (ROOT / "docs" / "protocol.md").read_text()
    for kind in kinds():
        assert f"`{kind}`" in doc, kind


def test_keys_namespaced_by_run_id() -> None:
    assert keys.agent_step("a", 1) != keys.agent_step("b", 1)
    assert keys.topic_key("r1", Topic("rx", "ground")) == "fdir/r1/rx/ground"
    with pytest.raises(ValueError):
        keys.check_run_id("bad/id")


def test_each_agent_has_its_own_sensor_key_and_the_frame_is_truth_only() -> None:
    """Issue 16: the sim's truth goes to the comms proxy on ``sim/frame``, each agent's sensors
    on ``sim/sensor/<i>`` (bytes per tick grow as N, not N^2); both keys are the sim's only."""
    from swarm_fdir.wire.runtime import check_contract

    key = keys.topic_key("r1", Topic("sensor", 2))
    assert key == "fdir/r1/sim/sensor/2" and keys.contract(key) == ("sim", "sensor")
    assert keys.contract("fdir/r1/sim/sensor/x") is None
    mine = _sensor(agent=2, tick=7, rx_due=True)
    assert encode(check_contract(key, decode(encode(mine)))) == encode(mine)
    for msg, reason in [
        (_sensor(agent=2, tick=7, src="agent-0"), "forged_source"),
        (Stop(src="sim", tick=7, reason="x"), "wrong_kind"),
    ]:
        with pytest.raises(SchemaError) as err:
            check_contract(key, decode(encode(msg)))
        assert err.value.reason == reason
    frame = Frame(src="sim", tick=7, agent_ids=(0, 2), pos_lvlh_m=np.ones((2, 3)))
    assert decode(encode(frame)).agent_ids == (0, 2)
    raw = _raw(frame)
    raw["sensors"] = [encode(mine)]  # the old frame carried every agent's part: not any more
    with pytest.raises(SchemaError) as err:
        decode(msgpack.packb(raw, use_bin_type=True))
    assert err.value.reason == "wrong_shape"


def test_agent_step_and_mail_round_trip_and_scenario_checks() -> None:
    limits = Limits(n_agents=3, n_pois=10)
    step = AgentStep(
        src="agent-1", tick=4, agent=1, boresight_cmd_lvlh=(0.0, 0.6, 0.8), target_poi=9
    )
    assert encode(decode(encode(step))) == encode(step)
    assert message_problem(step, limits) is None
    assert message_problem(AgentStep(**{**step.__dict__, "target_poi": 10}), limits) == (
        "poi_index_out_of_range"
    )
    mail = Mail(src="comms", tick=4, dst=("agent-0", "agent-2"))
    assert decode(encode(mail)) == mail and message_problem(mail, limits) is None
    ground_too = Mail(src="comms", tick=4, dst=("agent-0", "ground"))  # the ground got one
    assert message_problem(ground_too, limits) is None
    for bad in [("agent-3",), ("sim",), ("ground", "ground"), ("agent-0", "agent-0")]:
        assert message_problem(Mail(src="comms", tick=4, dst=bad), limits) == "bad_destination"


def test_a_report_names_fused_shares_as_pairs() -> None:
    assert decode(encode(_report(fused_shares=(1, 300, 2, 300)))).fused_shares == (1, 300, 2, 300)
    assert decode(encode(_report())).fused_shares == ()
    for bad in [(1, 300, 2), (1, -5)]:
        with pytest.raises(SchemaError) as err:
            decode(encode(_report(fused_shares=bad)))
        assert err.value.reason == "wrong_shape"
