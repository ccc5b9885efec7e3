"""Secured deployment (docs/security.md): development certificates, mutual TLS, access control by
certificate common name. Every endpoint is ``tls/127.0.0.1:<free port>``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from swarm_fdir.app import cli
from swarm_fdir.app.outputs import comparable
from swarm_fdir.scenario import load_scenario
from swarm_fdir.wire.bus import BusError, client_config, free_tcp_port, open_bus
from swarm_fdir.wire.security import ROUTER, client_extra, make_certs, node_names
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
    argv = ["certs", str(out), "--agents", "5", "--agent-host", "0-4", "--agent-host", "1-2"]
    assert cli.main(argv) == 0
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


def _publish_as(certs, router, identity: str, puts: list[str], tokens: list[str]):
    """Join as ``identity``, put ``b"x"`` on each key of ``puts`` and declare each liveliness
    token of ``tokens`` (run ``RUN``; an ``own``-marked key last); return what the comms
    proxy's session saw arrive: ``(sample keys, alive token keys)``."""
    with (
        _join(router, client_extra(certs, "comms")) as comms,
        _join(router, client_extra(certs, identity)) as forger,
    ):
        comms.subscribe(f"fdir/{RUN}/**")
        comms.watch_liveliness(f"fdir/{RUN}/alive/**")
        assert forger.wait_for_subscribers(puts[-1], 10.0)
        for key in puts:
            forger.put(key, b"x")
        for token in tokens:
            forger.declare_token(token)
        forger.put(f"{puts[-1]}", b"last")  # the end marker: everything before it has arrived
        got: list = []
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not any(e.payload == b"last" for e in got):
            if (ev := comms.get(0.5)) is not None:
                got.append(ev)
        time.sleep(0.5)
        got += comms.drain()
    samples = {e.key for e in got if e.kind == "sample" and e.payload == b"x"}
    alive = {e.key for e in got if e.kind == "alive"}
    return samples, alive


def test_agent_2_cannot_publish_as_agent_3_or_as_comms_or_sim(certs, router) -> None:
    forged = [
        f"fdir/{RUN}/agent/3/step",  # agent 3's step (pointing command and transmissions)
        f"fdir/{RUN}/rx/ground",  # only comms publishes receive keys
        f"fdir/{RUN}/comms/mail",  # and the mail list
        f"fdir/{RUN}/sim/frame",  # only the sim publishes clock, truth and sensors
        f"fdir/{RUN}/sim/roster",
        f"fdir/{RUN}/control",
        f"fdir/{RUN}/ground/tx",  # only the ground transmits acks and commands
    ]
    own = f"fdir/{RUN}/agent/2/step"
    tokens = [f"fdir/{RUN}/alive/ground", f"fdir/{RUN}/alive/agent-2"]  # posing as the ground
    samples, alive = _publish_as(certs, router, "agent-2", [*forged, own], tokens)
    assert samples == {own}
    assert alive == {f"fdir/{RUN}/alive/agent-2"}  # its own token only


def test_an_agent_host_speaks_for_its_agents_only(certs, router) -> None:
    """``agents-1-2`` (``fdir certs --agent-host 1-2``): its agents' keys and tokens and its own
    batch key, nothing of agent 3, of another host, of comms or of the sim."""
    own = [
        f"fdir/{RUN}/agent/2/tx",
        f"fdir/{RUN}/host/agents-1-2/steps",
        f"fdir/{RUN}/agent/1/step",
    ]
    forged = [
        f"fdir/{RUN}/agent/3/step",
        f"fdir/{RUN}/agent/0/tx",
        f"fdir/{RUN}/host/agents-0-4/steps",
        f"fdir/{RUN}/rx/agent-1",
        f"fdir/{RUN}/sim/sensors/agents-1-2",
    ]
    names = ["agent-3", "ground", "agent-3/scenario/seed.00", "agent-1", "agent-2"]
    names.append("agent-2/scenario/seed.00")
    tokens = [f"fdir/{RUN}/alive/{n}" for n in names]
    samples, alive = _publish_as(certs, router, "agents-1-2", [*forged, *own], tokens)
    assert samples == set(own)
    assert alive == {f"fdir/{RUN}/alive/{n}" for n in names[3:]}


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


def test_secured_run_with_hosted_agents_equals_the_plain_run(certs, tmp_path) -> None:
    out = tmp_path / "secure_hosted"
    scn = variant(tmp_path, "sech", duration_s=150.0)
    proc = fdir(
        "run", str(scn), "--out", str(out), "--quiet", "--no-viz", "--secure", str(certs),
        "--agents-per-process", "5",
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    events, summary = read_run(out)
    clean_events, clean_summary = run_inprocess(load_scenario(scn), tmp_path / "plain")
    assert events == clean_events
    assert comparable(summary) == comparable(clean_summary)
    assert (out / "parts" / "logs" / "agents-0-4.log").exists()  # one process hosted them


def test_a_missing_host_certificate_fails_before_any_process(certs, tmp_path) -> None:
    proc = fdir(
        "run", str(SHORT), "--out", str(tmp_path / "never"), "--secure", str(certs),
        "--agents-per-process", "2",
    )  # fmt: skip
    assert proc.returncode == 2
    line = proc.stderr.strip().splitlines()[-1]
    assert "no agents-0-1.pem" in line and f"fdir certs {certs} --agent-host 0-1" in line, line
    assert not (tmp_path / "never" / "parts").exists()


@pytest.mark.parametrize("identity", ["agent-2", "agents-1-2"])
def test_a_spacecraft_cannot_read_the_truth_or_another_agents_sensors(
    certs, router, identity
) -> None:
    """A spacecraft's identity may subscribe only to its own sensors, its own receive key and
    ``control``: a subscription to the truth, another agent's sensors or radio, the ground's
    radio, or the whole run is refused by the router, so nothing arrives on it."""
    own = [f"fdir/{RUN}/sim/sensor/2", f"fdir/{RUN}/control"]
    if identity.startswith("agents-"):
        own.append(f"fdir/{RUN}/sim/sensors/{identity}")
    others = [
        f"fdir/{RUN}/sim/frame",
        f"fdir/{RUN}/sim/sensor/3",
        f"fdir/{RUN}/sim/sensors/agents-0-4",
    ]
    radio = [f"fdir/{RUN}/rx/ground", f"fdir/{RUN}/rx/agent-3"]
    with (
        _join(router, client_extra(certs, "sim")) as sim,
        _join(router, client_extra(certs, "comms")) as comms,
        _join(router, client_extra(certs, identity)) as spy,
    ):
        for key in [*others, *radio, f"fdir/{RUN}/**", *own]:
            spy.subscribe(key)
        assert sim.wait_for_subscribers(own[0], 10.0)
        time.sleep(0.5)
        for key in [*others, *own]:
            sim.put(key, b"x")  # their publishers' own keys: the router lets them in
        for key in radio:
            comms.put(key, b"x")
        got: list = []
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len({e.key for e in got}) < len(own):
            if (ev := spy.get(0.5)) is not None:
                got.append(ev)
        time.sleep(0.5)
        got += spy.drain()
    assert {e.key for e in got if e.kind == "sample"} == set(own)
