"""Issue 35 #1 under ``--secure`` as real processes: an attacker process holding agent 2's own
valid certificate (the router lets it publish on agent 2's keys and nothing else) floods agent
2's transmit key with 72 tiny, different bundles for ticks ahead (more than ``MAX_COPIES``), so
the bundles agent 2's frames name are crowded out. The run completes, comms counts the flood
(``too_many_copies``) and closes those slots as agent 2's loss (``message_lost``), and every
other agent's results equal the clean run's."""

from __future__ import annotations

import subprocess
import sys

import pytest

from swarm_fdir.app import cli
from swarm_fdir.app.outputs import comparable
from swarm_fdir.comms.core import MAX_COPIES
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire.bus import free_tcp_port
from swarm_fdir.wire.lockstep import COMMS_WINDOW_TICKS
from tests.e2e_util import ROOT, fdir, read_run, run_inprocess, start_router, stop_process, variant

pytestmark = pytest.mark.slow

RUN = "secflood"
FLOODED_TICKS = tuple(range(5, 45))  # the attacker floods tick + AHEAD on seeing these
AHEAD = 8  # < COMMS_WINDOW_TICKS - 1 (further ahead is refused as ``early``)
COPIES = 72
PACE = 20.0  # x real time: the flood of tick + AHEAD lands AHEAD / PACE s = 0.4 s before agent
# 2 can send its own bundle of that tick. Unpaced on a loaded 2-core CI machine the attacker's
# 72 puts sometimes came after it for every tick: the real bundle was held, nothing lost.

_ATTACKER = """
import sys, time
from pathlib import Path
from swarm_fdir.wire import keys
from swarm_fdir.wire.bus import client_config, open_bus
from swarm_fdir.wire.schema import SensorFrame, TxBundle, decode, encode
from swarm_fdir.wire.security import client_extra
run, endpoint, certs, copies, ahead = sys.argv[1:6]
ticks = {int(t) for t in sys.argv[6].split(",")}
extra = client_extra(Path(certs), "agent-2")  # agent 2's own certificate
bus = open_bus(client_config(connect=[endpoint], extra=tuple(extra)))
bus.subscribe(keys.sensor(run, 2))
tx = keys.agent_tx(run, 2)
sent, deadline = 0, time.monotonic() + 90.0
while ticks and time.monotonic() < deadline:
    event = bus.get(timeout_s=1.0)
    if event is None or event.kind != "sample":
        continue
    frame = decode(event.payload)
    if not isinstance(frame, SensorFrame) or frame.tick not in ticks:
        continue
    ticks.discard(frame.tick)
    tick = frame.tick + int(ahead)
    for j in range(int(copies)):
        junk = TxBundle(src="agent-2", seq=10_000 + j, t_ns=frame.t_ns, tick=tick)
        bus.put(tx, encode(junk))
        sent += 1
print(sent, flush=True)
bus.close()
"""


def _others(summary: dict) -> list[dict]:
    return [a for a in comparable(summary)["agents"] if a["id"] != 2]


def test_a_flood_under_agent_2s_own_certificate_costs_only_agent_2(tmp_path) -> None:
    assert COPIES > MAX_COPIES and AHEAD < COMMS_WINDOW_TICKS - 1
    certs = tmp_path / "certs"
    assert cli.main(["certs", str(certs), "--agents", "5"]) == 0
    scn = variant(tmp_path, "secflood", duration_s=120.0)
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    router = start_router(endpoint, "--secure", str(certs))
    ticks = ",".join(str(t) for t in FLOODED_TICKS)
    attacker = subprocess.Popen(
        [
            sys.executable,
            "-c",
            _ATTACKER,
            RUN,
            endpoint,
            str(certs),
            str(COPIES),
            str(AHEAD),
            ticks,
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out = tmp_path / "out"
    try:
        proc = fdir(
            "run",
            str(scn),
            "--out",
            str(out),
            "--quiet",
            "--no-viz",
            "--secure",
            str(certs),
            "--router",
            endpoint,
            "--run-id",
            RUN,
            "--realtime-factor",
            str(PACE),
        )
        flooded, attack_err = attacker.communicate(timeout=100)
    finally:
        stop_process(attacker)
        router.stop()
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert flooded.strip() == str(COPIES * len(FLOODED_TICKS)), attack_err[-2000:]
    events, summary = read_run(out)
    assert summary["complete"] and not summary["aborted"]
    comms = summary["rejected"]["comms"]
    assert comms.get("too_many_copies", 0) > 0, comms  # the flood counted and refused
    lost = [e for e in events if e.get("kind") == "message_lost"]
    assert lost and {e["node"] for e in lost} == {"agent-2"}, comms
    assert {e["cause"] for e in lost} == {"too_many_copies"}
    print("comms rejected:", comms, "lost:", len(lost))
    _, clean = run_inprocess(load_scenario(scn), tmp_path / "clean")
    assert _others(summary) == _others(clean)
