"""Issue 15 #6: a secured router logs and counts refused TLS connections and access-control
denials (read from Zenoh's own log: ``swarm_fdir/wire/refusals.py`` says what Zenoh 1.10 exposes)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from swarm_fdir.app import cli
from swarm_fdir.wire.bus import BusError, client_config, free_tcp_port, open_bus
from swarm_fdir.wire.refusals import RefusalCounter
from swarm_fdir.wire.security import client_extra
from tests.e2e_util import ROOT, stop_process

pytestmark = pytest.mark.slow


def test_the_counter_reads_zenoh_lines() -> None:
    c = RefusalCounter()
    ident = (
        "TRACE rx-1 zenoh::net::routing::interceptor::access_control: abc1 on Interface(lo)"
        "+CertCommonName(agent-0)+Transport(Tls)+abc1 is unauthorized to Put (ingress) on k/1"
    )
    cached = (
        "\x1b[2mTRACE\x1b[0m rx-1 zenoh::net::routing::interceptor::access_control: Using cached"
        " result: abc1 is unauthorized to Put (ingress) on k/1"
    )
    tls = "2026-01-01T00:00:00Z  WARN acc-0 zenoh_link_tls::unicast: received fatal alert: DecryptError. Hint: x"
    assert c.feed(ident) is None
    first = c.feed(cached)
    assert first is not None and "agent-0" in first and "put k/1" in first
    assert c.feed(cached) is None  # counted silently
    assert "refused a TLS connection" in (c.feed(tls) or "")
    assert c.summary() == {
        "tls_refused": 1,
        "tls_reasons": {"received fatal alert: DecryptError": 1},
        "acl_denied": {"agent-0": {"put k/1": 2}},
        "acl_denied_total": 2,
    }


def test_a_secured_router_logs_and_counts_refusals(tmp_path) -> None:
    certs, other = tmp_path / "certs", tmp_path / "other"
    assert cli.main(["certs", str(certs), "--agents", "2"]) == 0
    assert cli.main(["certs", str(other), "--agents", "2"]) == 0  # another CA
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    stats, log = tmp_path / "stats.json", tmp_path / "router.log"
    cmd = [sys.executable, "-m", "swarm_fdir", "router", "--listen", endpoint]
    cmd += ["--secure", str(certs), "--stats", str(stats)]
    with open(log, "w") as err:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=err, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "READY"
        with pytest.raises(BusError):
            open_bus(client_config(connect=(endpoint,), extra=client_extra(other, "agent-0")))
        victim = open_bus(client_config(connect=(endpoint,), extra=client_extra(certs, "sim")))
        victim.subscribe("fdir/r/agent/1/act")
        with open_bus(
            client_config(connect=(endpoint,), extra=client_extra(certs, "agent-0"))
        ) as rogue:
            time.sleep(0.5)
            for _ in range(3):
                rogue.put("fdir/r/agent/1/act", b"forged")
                time.sleep(0.2)
            time.sleep(0.5)
        assert victim.get(0.5) is None  # the router dropped them
        victim.close()
    finally:
        stop_process(proc)
    text = log.read_text()
    assert "refused a TLS connection" in text
    assert "access control denied agent-0" in text and "put fdir/r/agent/1/act" in text
    counts = json.loads(stats.read_text())
    assert counts["tls_refused"] >= 1
    assert counts["acl_denied"]["agent-0"]["put fdir/r/agent/1/act"] >= 1
    print("denials counted for 3 forged puts:", counts["acl_denied_total"])
