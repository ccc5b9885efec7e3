"""Secured deployment (docs/security.md): development certificates, mutual TLS, access control by
certificate common name. Every endpoint is ``tls/127.0.0.1:<free port>``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from swarm_fdir.app import cli
from swarm_fdir.app.outputs import comparable
from swarm_fdir.comms.bus import BusError, client_config, free_tcp_port, open_bus
from swarm_fdir.comms.security import ROUTER, client_extra, make_certs, node_names
from swarm_fdir.scenario import load_scenario
from tests.e2e_util import (
    SHORT,
    fdir,
    read_run,
    run_inprocess,
    start_router,
    variant,
)

pytestmark = pytest.mark.slow

RUN = "sec"


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    assert cli.main(["certs", str(out), "--agents", "5"]) == 0
    return out


@pytest.fixture(scope="module")
def router(certs):
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    router = start_router(endpoint, "--secure", str(certs))
    try:
        yield endpoint
    finally:
        router.stop()


def _join(endpoint: str, extra) -> object:
    return open_bus(client_config(connect=(endpoint,), extra=tuple(extra)))


def test_certs_are_signed_by_the_ca_and_name_each_process(certs) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    ca = x509.load_pem_x509_certificate((certs / "ca.pem").read_bytes())
    for node in node_names(5):
        cert = x509.load_pem_x509_certificate((certs / f"{node}.pem").read_bytes())
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == node
        ca.public_key().verify(
            cert.signature, cert.tbs_certificate_bytes, ec.ECDSA(cert.signature_hash_algorithm)
        )
        assert (certs / f"{node}.key").stat().st_mode & 0o077 == 0  # private keys: owner only


def test_a_session_without_a_valid_certificate_cannot_connect(certs, router, tmp_path) -> None:
    no_cert = [(k, v) for k, v in client_extra(certs, "agent-2") if "connect_" not in k]
    with pytest.raises(BusError):
        _join(router, no_cert)  # trusts the CA, presents no certificate
    make_certs(tmp_path / "rogue", 5)
    with pytest.raises(BusError):  # a certificate from another CA, with a valid-looking name
        rogue = dict(client_extra(tmp_path / "rogue", "agent-2"))
        rogue["transport/link/tls/root_ca_certificate"] = json.dumps(str(certs / "ca.pem"))
        _join(router, rogue.items())
    with pytest.raises(BusError):  # plain TCP on the TLS port
        _join(router.replace("tls/", "tcp/"), ())
    bus = _join(router, client_extra(certs, "agent-2"))  # and the real identity does connect
    assert bus.peers()
    bus.close()


def test_agent_2_cannot_publish_as_agent_3_or_as_comms_or_sim(certs, router) -> None:
    with (
        _join(router, client_extra(certs, "comms")) as comms,
        _join(router, client_extra(certs, "agent-2")) as agent2,
    ):
        comms.subscribe(f"fdir/{RUN}/**")
        comms.watch_liveliness(f"fdir/{RUN}/alive/*")
        assert agent2.wait_for_subscribers(f"fdir/{RUN}/agent/2/step", 10.0)
        forged = [
            f"fdir/{RUN}/agent/3/step",  # agent 3's step (pointing command and transmissions)
            f"fdir/{RUN}/rx/ground",  # only comms publishes receive keys
            f"fdir/{RUN}/comms/mail",  # and the mail list
            f"fdir/{RUN}/sim/frame",  # only the sim publishes clock, truth and sensors
            f"fdir/{RUN}/sim/roster",
            f"fdir/{RUN}/control",
        ]
        for key in forged:
            agent2.put(key, b"forged")
        agent2.declare_token(f"fdir/{RUN}/alive/ground")  # posing as the ground
        agent2.declare_token(f"fdir/{RUN}/alive/agent-2")
        agent2.put(f"fdir/{RUN}/agent/2/step", b"own")
        got: list = []
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not any(e.payload == b"own" for e in got):
            if (ev := comms.get(0.5)) is not None:
                got.append(ev)
        time.sleep(0.5)
        got += comms.drain()
    samples = [(e.key, e.payload) for e in got if e.kind == "sample"]
    assert samples == [(f"fdir/{RUN}/agent/2/step", b"own")]
    alive = {e.key for e in got if e.kind == "alive"}
    assert alive == {f"fdir/{RUN}/alive/agent-2"}  # its own token only


def test_secured_run_equals_the_plain_run(certs, tmp_path) -> None:
    out = tmp_path / "secure"
    scn = variant(tmp_path, "sec", duration_s=150.0)
    proc = fdir("run", str(scn), "--out", str(out), "--quiet", "--no-viz", "--secure", str(certs))
    assert proc.returncode == 0, proc.stderr[-2000:]
    events, summary = read_run(out)
    clean_events, clean_summary = run_inprocess(load_scenario(scn), tmp_path / "plain")
    assert events == clean_events
    assert comparable(summary) == comparable(clean_summary)
    assert (out / "parts" / "logs" / "router.log").exists()


def test_missing_certificates_fail_before_any_process(certs, tmp_path) -> None:
    partial = tmp_path / "partial"
    partial.mkdir()
    for name in ("ca.pem", f"{ROUTER}.pem", f"{ROUTER}.key"):
        (partial / name).write_bytes((certs / name).read_bytes())
    proc = fdir("run", str(SHORT), "--out", str(tmp_path / "never"), "--secure", str(partial))
    assert proc.returncode == 2
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith(f"fdir: --secure {partial}: no ") and "fdir certs" in line
    assert not (tmp_path / "never" / "parts").exists()
