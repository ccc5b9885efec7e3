"""The in-process harness on shipped scenarios: comm model end to end, store-and-forward, outputs."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from swarm_fdir.app.harness import deliver
from swarm_fdir.scenario import load_scenario, report_retry_offsets
from swarm_fdir.wire.schema import Frame, Stop, encode
from tests.e2e_util import run_inprocess as _run

ROOT = Path(__file__).resolve().parents[1]


def _short(**comms):
    s = load_scenario(ROOT / "scenarios" / "short.toml")
    return dataclasses.replace(s, comms=dataclasses.replace(s.comms, **comms)) if comms else s


def test_radius_smaller_than_every_distance_delivers_nothing(tmp_path) -> None:
    _, summary = _run(_short(radius_m=1.0), tmp_path)
    c = summary["comms"]
    assert c["sent"] > 0 and c["delivered"] == 0 and c["dropped_range"] == c["sent"]
    assert all(a["reports_received"] == 0 for a in summary["agents"])


def test_delivered_fraction_matches_drop_probability(tmp_path) -> None:
    p = 0.3
    _, summary = _run(_short(radius_m=math.inf, drop_probability=p), tmp_path)
    c = summary["comms"]
    n = c["sent"] - c["in_flight"]
    assert c["dropped_range"] == 0 and c["dropped_burst"] == 0
    sd = math.sqrt(n * p * (1 - p))
    assert abs(c["dropped_random"] - n * p) < 4 * sd
    assert c["sent"] == c["delivered"] + c["dropped_random"] + c["in_flight"]


def test_bursts_drop_in_runs(tmp_path) -> None:
    _, summary = _run(_short(radius_m=math.inf, burst_p_enter=0.05, burst_p_exit=0.2), tmp_path)
    c = summary["comms"]
    assert c["dropped_burst"] > 0 and c["dropped_random"] == 0


def _with_retries(s, retries: int):
    return dataclasses.replace(s, fdir=dataclasses.replace(s.fdir, report_retries=retries))


def test_report_retry_offsets_clear_the_round_trip_and_stay_in_the_window() -> None:
    assert report_retry_offsets(30, 4, 0) == (2, 4, 6, 8)
    assert report_retry_offsets(30, 4, 5) == (12, 24)  # the round trip is 12 ticks
    assert report_retry_offsets(6, 4, 0) == (2, 4)
    assert report_retry_offsets(2, 4, 0) == ()  # no room for a retry before the next report
    assert report_retry_offsets(60, 0, 0) == ()


@pytest.mark.parametrize("latency_ticks", [0, 5])
def test_retries_send_nothing_more_on_a_lossless_link(tmp_path, latency_ticks: int) -> None:
    """The ack of a delivered report always arrives before the first retry: with every link up
    and lossless the agents transmit exactly what they would without retries."""
    s = _short(radius_m=math.inf, latency_s=float(latency_ticks), latency_ticks=latency_ticks)
    _, with_retries = _run(_with_retries(s, 4), tmp_path / "a")
    _, without = _run(_with_retries(s, 0), tmp_path / "b")
    assert with_retries["comms_per_link"] == without["comms_per_link"]
    assert with_retries["comms"]["dropped_random"] == 0


def _in_window_fraction(events: list[dict], report_s: float) -> float:
    """Fraction of the reports received that reached the ground before the next report time."""
    got = [e for e in events if e["kind"] == "report_received"]
    return sum(e["t_ns"] - e["report_t_ns"] < report_s * 1e9 for e in got) / max(len(got), 1)


def test_retries_deliver_a_lossy_window_report_within_its_window(tmp_path) -> None:
    """At 50 % loss a report reaches the ground in its own window about half the time with one
    try; with four retries (five tries) all but ~3 % do."""
    s = _short(radius_m=math.inf, drop_probability=0.5)
    events4, summary4 = _run(_with_retries(s, 4), tmp_path / "a")
    events0, _ = _run(_with_retries(s, 0), tmp_path / "b")
    reports_s = s.fdir.report_interval_s
    filed = sum(a["reports_sent"] for a in summary4["agents"])
    on_time4 = sum(
        e["kind"] == "report_received" and e["t_ns"] - e["report_t_ns"] < reports_s * 1e9
        for e in events4
    )
    assert on_time4 >= 0.85 * filed
    assert _in_window_fraction(events0, reports_s) < _in_window_fraction(events4, reports_s)
    assert all(not a["alarms"] for a in summary4["agents"])


def test_store_and_forward_delivers_reports_filed_out_of_range(tmp_path) -> None:
    """In the default scenario agent 2 leaves the ground's range at t ~ 1155 s and is back at
    ~1808 s: the reports it filed meanwhile arrive when the link is back (store-and-forward), so
    the ground ends up with every report."""
    s = load_scenario(ROOT / "scenarios" / "default.toml")
    s = dataclasses.replace(
        s,
        time=dataclasses.replace(s.time, duration_s=2400.0),
        target=dataclasses.replace(s.target, n_pois=200),
    )
    events, summary = _run(s, tmp_path)
    downs = [e for e in events if e["kind"] == "link_down" and e["link"] == "agent-2->ground"]
    ups = [e for e in events if e["kind"] == "link_up" and e["link"] == "agent-2->ground"]
    assert downs and ups and ups[0]["t_ns"] > downs[0]["t_ns"]
    late = [
        e
        for e in events
        if e["node"] == "ground"
        and e.get("agent") == 2
        and e["kind"].startswith("report")
        and e["t_ns"] - e["report_t_ns"] > 120e9
    ]
    assert late, "reports filed out of range should arrive later"
    for agent in summary["agents"]:
        assert (
            agent["reports_received"] >= agent["reports_sent"] - 1
        )  # the last one may be in flight
    assert all(not a["alarms"] for a in summary["agents"])


@pytest.mark.parametrize("seed", [7, 8])
def test_short_run_outputs(tmp_path, seed: int) -> None:
    s = dataclasses.replace(_short(), seed=seed)
    events, summary = _run(s, tmp_path)
    assert summary["ticks"] == 300 and summary["complete"]
    assert summary["global"]["H_final"] < s.target.n_pois * s.target.prior_variance
    assert [a["status"] for a in summary["agents"]] == ["nominal"] * 5
    assert events[-1]["kind"] in ("run_complete", "report_received", "link_up", "link_down")


def test_latency_delays_delivery_by_whole_ticks(tmp_path) -> None:
    events0, _ = _run(_short(radius_m=math.inf), tmp_path / "a")
    events5, summary = _run(
        _short(radius_m=math.inf, latency_s=5.0, latency_ticks=5), tmp_path / "b"
    )

    def delays(events):
        return sorted(
            (e["t_ns"] - e["report_t_ns"]) / 1e9 for e in events if e["kind"] == "report_received"
        )

    d0, d5 = delays(events0), delays(events5)
    assert d0 and set(d0) == {1.0}  # sent at tick k, received at tick k + 1
    assert set(d5) == {6.0}
    assert summary["comms"]["sent"] == summary["comms"]["delivered"] + summary["comms"]["in_flight"]


def test_deliver_decodes_once_and_rejects_like_a_receiving_shell() -> None:
    """The harness hands every reader the same decoded record (frozen, read-only arrays), and a
    message that does not decode is counted by every reader."""

    class Reader:
        def __init__(self) -> None:
            self.got: list = []
            self.rejected: dict[str, int] = {}

        def accept(self, msg) -> None:
            self.got.append(msg)

        def reject(self, reason: str) -> None:
            self.rejected[reason] = self.rejected.get(reason, 0) + 1

    comms, agent = Reader(), Reader()
    readers = [("comms", comms), ("agent-0", agent)]
    deliver(encode(Stop(src="sim", seq=3, t_ns=3, tick=3, reason="complete")), readers)
    assert comms.got[0] is agent.got[0]  # one decode, one record
    frame = Frame(src="sim", seq=1, t_ns=1, tick=1, agent_ids=(0,), pos_lvlh_m=np.zeros((1, 3)))
    deliver(encode(frame), readers)
    assert comms.got[-1].pos_lvlh_m.flags.writeable is False  # what comms reads is read-only
    assert comms.got[-1] is agent.got[-1] and not comms.rejected
    deliver(b"\xc1", readers)  # not msgpack at all
    assert comms.rejected == {"not_msgpack": 1} and agent.rejected == {"not_msgpack": 1}


def test_share_retries_bring_the_ground_its_copy_of_lost_shares(tmp_path) -> None:
    """At 50 % loss about half the ground's copies of the agents' shares are lost with one try;
    re-sent at the epoch's retry ticks until acked, nearly all arrive (each taken once)."""
    from swarm_fdir.app.harness import run_in_process
    from swarm_fdir.wire import keys

    s = _short(radius_m=math.inf, drop_probability=0.5)
    got = {}
    for retries in (0, 4):
        res = run_in_process(_with_retries(s, retries), tmp_path / str(retries))
        det = res.cores[keys.GROUND].detector
        got[retries] = sum(len(st.own_share_epochs) for st in det.state)
        records = res.cores[keys.GROUND].records
        assert all(r.last_share_seq >= 1 for r in records)
    epochs = s.agents.count * (s.time.n_ticks // s.fdir.consensus_interval_ticks - 1)
    assert got[0] <= 0.75 * epochs
    assert got[4] >= 0.9 * epochs and got[4] > got[0]


def test_records_without_the_bytes_are_the_decoded_messages(tmp_path) -> None:
    """``wire_record`` gives what ``decode(encode(msg))`` gives (values, dtypes, frozen float
    arrays, Python scalars, packets), and a run handing records over gives the very events and
    summary of one routing every message through its bytes (lossy, latency, a fault acting)."""
    from swarm_fdir.wire.schema import (
        InfoShare,
        Packet,
        SensorFrame,
        TxBundle,
        decode,
        wire_record,
    )

    gains = np.arange(6.0).reshape(2, 3)
    share = InfoShare(src="agent-1", agent=np.int64(1), sources=(0, 1), gains=gains)
    bundle = TxBundle(
        src="agent-1", tick=4, packets=(Packet(src="agent-1", dst="*", payload=share),)
    )
    sensor = SensorFrame(
        src="sim",
        tick=3,
        agent=0,
        dt_s=np.float64(1.0),
        nav_pos_lvlh_m=(1.0, 2.0, 3.0),
        nav_vel_lvlh_mps=(0.0, 0.0, 0.0),
        boresight_lvlh=(1.0, 0.0, 0.0),
        poi_idx=np.array([2, 5], dtype=np.int32),
        sigma=np.array([1.0, 2.0]),
        range_m=np.array([50.0, 60.0]),
    )
    for msg in (bundle, sensor):
        record, wire = wire_record(msg), decode(encode(msg))
        assert encode(record) == encode(wire)
        assert type(record.t_ns) is type(wire.t_ns)
    rec = wire_record(sensor)
    assert rec.poi_idx.dtype == np.int64 and type(rec.dt_s) is float
    assert not rec.sigma.flags.writeable and rec.sigma.base is None  # the publisher's is free
    held = wire_record(bundle)
    gains[0, 0] = 99.0  # the publisher changes its array afterwards: the record does not
    assert held.packets[0].payload.gains[0, 0] == 0.0
    frame = Frame(src="sim", tick=0, agent_ids=(0,), pos_lvlh_m=np.zeros((1, 3)))
    assert wire_record(Stop(src="sim", tick=1, reason="complete")) is not None
    assert encode(wire_record(frame)) == encode(frame)
    assert rec is not sensor and sensor.sigma.flags.writeable  # a new record, the old intact
    # the records are built without ``__init__`` (``schema._with_fields``): right only while no
    # message class has a ``__post_init__``
    from swarm_fdir.wire.schema import MESSAGE_TYPES

    classes = (*MESSAGE_TYPES.values(), Packet)
    assert len(classes) > 5 and not any(hasattr(cls, "__post_init__") for cls in classes)

    import tomllib

    from swarm_fdir.scenario import parse_scenario

    data = tomllib.loads((ROOT / "scenarios" / "short.toml").read_text())
    data["faults"] = [{"agent": 1, "type": "pointing_actuator", "start_s": 60.0, "magnitude": 30.0}]
    data["comms"] = {**data.get("comms", {}), "latency_s": 2.0, "drop_probability": 0.3}
    s = parse_scenario(data, base_dir=ROOT / "scenarios")
    records = _run(s, tmp_path / "records")
    wire_run = _run(s, tmp_path / "bytes", codec=True)
    assert records[0] == wire_run[0] and records[1] == wire_run[1]
