"""Wire fuzzing: garbage on every key every process subscribes to, during a real multi-process run.

One paced run of the short scenario (module fixture); a fuzzer session joins its Zenoh network and,
once every node has joined, publishes on every subscribed key: random bytes, truncated msgpack,
msgpack of the wrong shape, wrong types, a wrong schema version, an unknown kind, NaN / inf /
huge numbers, truncated and oversized arrays and payloads, a valid message with a forged source
id, a valid message of the wrong kind, a replay of an old valid message (old tick and sequence
number), valid messages on another run's keys, stray liveliness tokens and duplicates of every
real node's token (Zenoh reports a token gone only when its last holder goes). Every process must
keep running, the results must equal a clean run's, every rejection must be counted by process
and reason in ``summary.json``, and each (key, reason) logged exactly once, without tracebacks.
"""

from __future__ import annotations

import random
import re
import struct
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

import msgpack
import pytest

from swarm_fdir.agents.node import build_core as make_agent
from swarm_fdir.app.outputs import comparable_results
from swarm_fdir.comms.node import build_core as make_comms
from swarm_fdir.ground.node import build_core as make_ground
from swarm_fdir.scenario import load_scenario
from swarm_fdir.sim.node import expected_nodes
from swarm_fdir.wire import keys
from swarm_fdir.wire.bus import open_bus, peer_config
from swarm_fdir.wire.runtime import check_contract
from swarm_fdir.wire.schema import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    Roster,
    SchemaError,
    Stop,
    decode,
    encode,
)
from tests.e2e_util import ROOT, SHORT, read_run, run_inprocess, wait_for_child

pytestmark = pytest.mark.slow

RUN_ID = "fuzz-run"
OTHER_RUN = "other-run"
ROUNDS = 3
STRAY_TOKENS = ("agent-x", "intruder", "agent-99")


def subscribers(scenario) -> dict[str, list[str]]:
    """Every concrete key some process of the run subscribes to -> those processes."""
    n = scenario.agents.count
    cores = {keys.COMMS: make_comms(scenario), keys.GROUND: make_ground(scenario)}
    cores |= {
        keys.agent_node(i): make_agent(scenario, i, cores[keys.GROUND].world) for i in range(n)
    }
    subs: dict[str, list[str]] = defaultdict(list)
    for node, core in cores.items():
        for topic in core.subscriptions():
            subs[keys.topic_key(RUN_ID, topic)].append(node)
    for i in range(n):  # the sim's subscriptions (SimCore.subscriptions(), without the world)
        subs[keys.agent_step(RUN_ID, i)].append(keys.SIM)
    subs[keys.ground_tx(RUN_ID)].append(keys.SIM)
    subs[keys.mail(RUN_ID)].append(keys.SIM)
    return dict(subs)


def _f64(x: float) -> bytes:
    return struct.pack("<d", x)


def _bad_numbers(raw: dict, bad: float) -> dict:
    """``raw`` with its first float replaced by ``bad`` (a float array's first element too)."""
    out = dict(raw)
    for name, value in raw.items():
        if isinstance(value, float):
            out[name] = bad
            return out
        if isinstance(value, list) and value and isinstance(value[0], float):
            out[name] = [bad, *value[1:]]
            return out
        is_array = isinstance(value, dict) and set(value) == {"s", "d"}
        if is_array and name != "poi_idx" and len(value["d"]) >= 8:  # a float64 array
            out[name] = {"s": value["s"], "d": _f64(bad) + value["d"][8:]}
            return out
    # no float at top level (bundles, stop): a NaN-carrying report inside, or a float id
    if "packets" in raw:
        report = {
            **REPORT_RAW,
            "src": raw["src"],
            "agent": int(raw["src"].split("-")[1]) if raw["src"].startswith("agent-") else 0,
            "h_i": bad,
        }
        out["packets"] = [{"src": raw["src"], "dst": keys.GROUND, "p": report}]
    else:
        out["seq"] = bad
    return out


REPORT_RAW = {
    "v": SCHEMA_VERSION,
    "kind": "report",
    "src": "agent-0",
    "seq": 1,
    "t_ns": 0,
    "agent": 0,
    "h_i": 1.0,
    "n_obs": 1,
    "gain_sum": 1.0,
    "range_sum_m": 1.0,
    "nav_range_sum_m": 1.0,
    "inv_range_sq_sum": 1.0,
    "pointing_err_sum_rad": 0.0,
    "nav_pos_lvlh_m": [1.0, 0.0, 0.0],
    "nav_vel_lvlh_mps": [0.0, 0.0, 0.0],
    "boresight_lvlh": [-1.0, 0.0, 0.0],
    "target_poi": 0,
    "epoch": 0,
}


def attacks(key: str, raw: dict, other: dict, rng: random.Random, first_round: bool) -> list[bytes]:
    """Malformed, forged and misdirected payloads for ``key`` from a valid raw message ``raw``."""
    pack = msgpack.packb
    publisher, _ = keys.contract(key)
    valid = pack(raw, use_bin_type=True)
    array = next((n for n, v in raw.items() if isinstance(v, dict) and set(v) == {"s", "d"}), None)
    required = next(n for n in raw if n not in ("v", "kind", "src", "seq", "t_ns"))
    out = [
        rng.randbytes(rng.randrange(1, 200)),  # random bytes
        bytes([0xC1]) + rng.randbytes(16),  # never-used msgpack byte
        valid[: len(valid) // 2],  # truncated msgpack
        valid[:-1],
        pack([1, 2, 3]),  # valid msgpack, wrong shape
        pack({k: v for k, v in raw.items() if k != required}),  # a field missing
        pack({**raw, "extra": 1}),  # an unknown field
        pack({**raw, "seq": "7"}),  # wrong type
        pack({**raw, "v": SCHEMA_VERSION + 1}),  # wrong schema version
        pack({k: v for k, v in raw.items() if k != "v"}),
        pack({**raw, "kind": "bogus"}),  # unknown kind
        pack(_bad_numbers(raw, float("nan"))),  # NaN / inf / huge
        pack(_bad_numbers(raw, float("inf"))),
        pack(_bad_numbers(raw, 1e308)),
        pack({**raw, "t_ns": 2**64 - 1}),
        pack({**raw, "seq": -1}),
        pack({**raw, "src": "x" * 1000}),
        pack({**raw, "src": keys.agent_node(3) if publisher != keys.agent_node(3) else "ground"}),
        pack({**other, "src": publisher}),  # a valid message of the wrong kind for this key
    ]
    if array is not None:
        arr = raw[array]
        out.append(pack({**raw, array: {"s": arr["s"], "d": arr["d"][:-1]}}))  # truncated array
        out.append(pack({**raw, array: {"s": [10**7, 3], "d": b""}}))  # oversized array
    if first_round:
        out.append(b"\x00" * (MAX_MESSAGE_BYTES + 1))  # oversized payload
    return out


def expected_reason(key: str, payload: bytes) -> str:
    """The reason the receiving process must give for ``payload`` on ``key`` (locally decoded)."""
    try:
        check_contract(key, decode(payload))
    except SchemaError as exc:
        return exc.reason
    return "stale"  # the only valid messages sent are replays of old ticks


def fuzz(endpoint: str, subs: dict[str, list[str]], nodes: set[str]) -> list[tuple[str, bytes]]:
    """Join the run, wait for every node, then attack every key. Returns what was sent."""
    rng = random.Random(6)
    sent: list[tuple[str, bytes]] = []
    with open_bus(peer_config(connect=(endpoint,))) as bus:
        bus.watch_liveliness(keys.alive_all(RUN_ID))
        alive: set[str] = set()
        deadline = time.monotonic() + 90
        while not nodes <= alive and time.monotonic() < deadline:
            ev = bus.get(1.0)
            if ev is not None and ev.kind == "alive":
                alive.add(keys.node_from_alive_key(ev.key))
        assert nodes <= alive, f"only {sorted(alive)} joined"
        for name in (*STRAY_TOKENS, *sorted(nodes), keys.SIM):  # strays and duplicates of real
            bus.declare_token(keys.alive(RUN_ID, name))  # ones: all vanish when the fuzzer leaves
        bus.subscribe(f"fdir/{RUN_ID}/**")
        captured: dict[str, dict] = {}
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and len(captured) < len(subs) - 2:
            ev = bus.get(1.0)
            if ev is not None and ev.kind == "sample" and ev.key in subs:
                captured.setdefault(ev.key, msgpack.unpackb(ev.payload))
        stop = Stop(src=keys.SIM, seq=0, t_ns=0, tick=0, reason="complete")
        captured.setdefault(keys.control(RUN_ID), msgpack.unpackb(encode(stop)))
        roster = Roster(src=keys.SIM, tick=0, agent_ids=(0,))  # sent only when an agent is lost
        captured.setdefault(keys.roster(RUN_ID), msgpack.unpackb(encode(roster)))
        assert set(captured) == set(subs), set(subs) - set(captured)
        for key in subs:
            assert bus.wait_for_subscribers(key, 10.0)
        kinds = sorted(captured, key=lambda k: captured[k]["kind"])
        time.sleep(0.5)  # the captured messages are now several ticks old: replays are stale

        def put(key: str, payload: bytes) -> None:
            bus.put(key, payload)
            sent.append((key, payload))

        for r in range(ROUNDS):
            for key, raw in captured.items():
                other = next(
                    captured[k] for k in kinds if captured[k]["kind"] != raw["kind"] and k != key
                )
                for payload in attacks(key, raw, other, rng, first_round=r == 0):
                    put(key, payload)
                if raw["kind"] != "stop":
                    put(key, msgpack.packb(raw))  # replay: an old valid message, old seq
                    bus.put(key.replace(RUN_ID, OTHER_RUN), msgpack.packb(raw))  # another run
            time.sleep(0.2)
        time.sleep(0.5)
    return sent


def fuzzed_run(out: Path):
    """(exit code, stderr, messages sent, subscribers per key) of a fuzzed run into ``out``."""
    scenario = load_scenario(SHORT)
    subs = subscribers(scenario.public())
    cmd = [sys.executable, "-m", "swarm_fdir", "run", str(SHORT), "--out", str(out), "--quiet"]
    # 10x real time (30 s for the 300 s scenario): the fuzzer's rounds must all arrive while every
    # node still runs, also on a loaded machine (at 25x a slow start cut them to one round).
    cmd += ["--no-viz", "--run-id", RUN_ID, "--realtime-factor", "10"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        sim = wait_for_child(out, "sim", timeout=60)
        args = Path(f"/proc/{sim}/cmdline").read_bytes().decode().split("\0")
        endpoint = args[args.index("--listen") + 1]
        sent = fuzz(endpoint, subs, set(expected_nodes(scenario.agents.count)))
        assert proc.poll() is None, "the run ended before the fuzzer did: lower --realtime-factor"
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err, sent, subs


def test_fuzzed_run(tmp_path) -> None:
    """One fuzzed run (one test, so that xdist never runs it twice), three checks."""
    out = tmp_path / "run"
    code, err, sent, subs = fuzzed_run(out)
    _survives_with_clean_results(out, code, err, sent, tmp_path)
    _every_rejection_counted_by_process_and_reason(out, sent, subs)
    _each_reason_logged_once_per_source_without_tracebacks(out, sent, subs)


def _survives_with_clean_results(out, code, err, sent, tmp_path) -> None:
    assert code == 0, err[-3000:]
    events, summary = read_run(out)
    assert summary["complete"] and not summary["process_errors"]
    clean_events, clean_summary = run_inprocess(load_scenario(SHORT), tmp_path / "clean")
    assert events == clean_events
    strip = comparable_results
    assert strip(summary) == strip(clean_summary)
    assert len(sent) > 900  # about 60 per subscribed key (16 keys with 5 agents)


def _every_rejection_counted_by_process_and_reason(out, sent, subs) -> None:
    expected: dict[str, Counter] = defaultdict(Counter)
    for key, payload in sent:
        reason = expected_reason(key, payload)
        for node in subs[key]:
            expected[node][reason] += 1
    _, summary = read_run(out)
    got = {node: Counter(r) for node, r in summary["rejected"].items() if r}
    assert got == dict(expected)
    reasons = set().union(*expected.values())
    listed = {"not_msgpack", "wrong_shape", "wrong_type", "wrong_version", "unknown_kind"}
    listed |= {"non_finite", "out_of_range", "truncated", "oversized", "forged_source"}
    listed |= {"wrong_kind", "stale"}
    assert listed <= reasons, listed - reasons


def _each_reason_logged_once_per_source_without_tracebacks(out, sent, subs) -> None:
    pattern = re.compile(r"^\[([\w-]+)\] rejected message from (\S+): (\w+) ")
    for node in {n for nodes in subs.values() for n in nodes}:
        text = (out / "parts" / "logs" / f"{node}.log").read_text()
        assert "Traceback" not in text, text[-2000:]
        lines = Counter(m.groups() for line in text.splitlines() if (m := pattern.match(line)))
        want = {(node, key, expected_reason(key, p)) for key, p in sent if node in subs[key]}
        assert set(lines) == want
        assert set(lines.values()) == {1}
