"""Secured deployment: a development CA, one certificate per process, mutual TLS and Zenoh access
control (``docs/security.md``).

``fdir certs DIR`` writes ``ca.pem`` (and ``ca.key``, keep it off the hosts) and ``<node>.pem`` /
``<node>.key`` for ``router``, ``sim``, ``comms``, ``ground`` and ``agent-<i>``; each certificate's
common name is the node name. With ``--secure DIR`` every process joins as a Zenoh *client* of
a router over ``tls/`` with its own certificate (mutual TLS: a session without a certificate from
this CA is refused), and the router enforces, by certificate common name, who may publish where:
only ``agent-<i>`` on ``fdir/*/agent/<i>/**``, only ``comms`` on ``fdir/*/rx/**`` and
``fdir/*/comms/**``, only ``sim`` on
``fdir/*/sim/**`` and ``fdir/*/control``, only ``ground`` on ``fdir/*/ground/**``; each node may
declare only its own liveliness token. A denied put is dropped silently by the router.

This module builds the certificates (Python ``cryptography``) and the Zenoh configuration as
``(key, json5 value)`` overrides for :class:`comms.bus.BusConfig` (it imports no zenoh).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
from pathlib import Path

from swarm_fdir.comms import keys

ROUTER = "router"
CA_CERT = "ca.pem"
CA_KEY = "ca.key"
VALID_DAYS = 365


class SecurityError(ValueError):
    """A certificate directory that cannot be used (one line, naming the file and the fix)."""


def node_names(n_agents: int) -> list[str]:
    """Every identity of a run with ``n_agents`` agents, the router included."""
    return [ROUTER, keys.SIM, keys.COMMS, keys.GROUND, *map(keys.agent_node, range(n_agents))]


def make_certs(out_dir: Path, n_agents: int, *, hosts: tuple[str, ...] = ()) -> list[Path]:
    """Write a development CA and one certificate + key per node into ``out_dir``.

    Certificates name the node in their common name and carry ``localhost``, ``127.0.0.1`` and
    ``hosts`` (DNS names or IP addresses the router is reached at) as subject alternative names.
    Private keys are written 0600. Returns the files written.
    """
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=VALID_DAYS)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "swarm-fdir development CA")])
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(x509, ca=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), False)
        .sign(ca_key, hashes.SHA256())
    )
    written = [_write_cert(out_dir / CA_CERT, ca), _write_key(out_dir / CA_KEY, ca_key)]
    names: list[x509.GeneralName] = [x509.DNSName("localhost")]
    for host in ("127.0.0.1", *hosts):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    for node in node_names(n_agents):
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, node)]))
            .issuer_name(ca_name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(_key_usage(x509, ca=False), critical=True)
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
            )
            .sign(ca_key, hashes.SHA256())
        )
        written += [
            _write_cert(out_dir / f"{node}.pem", cert),
            _write_key(out_dir / f"{node}.key", key),
        ]
    return written


def _key_usage(x509, *, ca: bool):
    return x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=not ca,
        key_cert_sign=ca,
        crl_sign=ca,
        encipher_only=False,
        decipher_only=False,
    )


def _write_cert(path: Path, cert) -> Path:
    from cryptography.hazmat.primitives import serialization

    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    os.chmod(tmp, 0o644)
    tmp.replace(path)
    return path


def _write_key(path: Path, key) -> Path:
    from cryptography.hazmat.primitives import serialization

    tmp = path.with_name(f".{path.name}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(
            key.private_bytes(
                serialization.Encoding.PEM,
                serialization.PrivateFormat.PKCS8,
                serialization.NoEncryption(),
            )
        )
    tmp.replace(path)
    return path


def _files(cert_dir: Path, node: str) -> tuple[Path, Path, Path]:
    cert_dir = Path(cert_dir)
    files = (cert_dir / CA_CERT, cert_dir / f"{node}.pem", cert_dir / f"{node}.key")
    for path in files:
        if not path.is_file():
            raise SecurityError(
                f"--secure {cert_dir}: no {path.name} (make them: fdir certs {cert_dir})"
            )
    return files


def check_cert_dir(cert_dir: Path, n_agents: int) -> None:
    """Raise ``SecurityError`` unless ``cert_dir`` holds the CA and every node's certificate."""
    for node in node_names(n_agents):
        _files(cert_dir, node)


def _tls(ca: Path, cert: Path, key: Path, *, listen: bool) -> list[tuple[str, str]]:
    base = "transport/link/tls/"
    side = "listen" if listen else "connect"
    return [
        ("transport/link/protocols", json.dumps(["tls"])),  # nothing in clear
        (base + "root_ca_certificate", json.dumps(str(ca))),
        (base + "enable_mtls", "true"),
        (base + f"{side}_certificate", json.dumps(str(cert))),
        (base + f"{side}_private_key", json.dumps(str(key))),
    ]


def client_extra(cert_dir: Path, node: str) -> tuple[tuple[str, str], ...]:
    """Zenoh config overrides for ``node`` joining as a mutual-TLS client."""
    return tuple(_tls(*_files(cert_dir, node), listen=False))


def router_extra(cert_dir: Path) -> tuple[tuple[str, str], ...]:
    """Zenoh config overrides for the router: mutual TLS and the access control of a run (one
    agent identity per ``agent-<i>.pem`` in ``cert_dir``)."""
    n_agents = 0
    while (Path(cert_dir) / f"{keys.agent_node(n_agents)}.pem").is_file():
        n_agents += 1
    return (
        *_tls(*_files(cert_dir, ROUTER), listen=True),
        ("access_control", json.dumps(access_control(n_agents))),
    )


def access_control(n_agents: int) -> dict:
    """The router's ``access_control`` config: who may publish (and hold a token) where.

    Everyone with a certificate of the CA may subscribe to anything and receive what it
    subscribed to; a put (ingress to the router) or a liveliness token is allowed only on the
    keys of the node named by the certificate's common name.
    """
    owned = {
        keys.SIM: ["fdir/*/sim/**", "fdir/*/control"],
        keys.COMMS: ["fdir/*/rx/**", "fdir/*/comms/**"],
        keys.GROUND: ["fdir/*/ground/**"],
        **{keys.agent_node(i): [f"fdir/*/agent/{i}/**"] for i in range(n_agents)},
    }
    nodes = list(owned)
    rules = [
        {
            "id": "read",
            "messages": [
                "declare_subscriber",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ],
            "flows": ["ingress", "egress"],
            "permission": "allow",
            "key_exprs": ["fdir/**"],
        },
        {
            "id": "deliver",
            "messages": ["put", "liveliness_token"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": ["fdir/**"],
        },
    ]
    subjects = [{"id": "members", "cert_common_names": nodes}]
    policies = [{"id": "members", "rules": ["read", "deliver"], "subjects": ["members"]}]
    for node, exprs in owned.items():
        rules.append(
            {
                "id": f"publish-{node}",
                "messages": ["put", "liveliness_token"],
                "flows": ["ingress"],
                "permission": "allow",
                # its liveliness token, and the one that announces its scenario's digests
                "key_exprs": [*exprs, f"fdir/*/alive/{node}", f"fdir/*/alive/{node}/**"],
            }
        )
        subjects.append({"id": f"is-{node}", "cert_common_names": [node]})
        policies.append({"id": node, "rules": [f"publish-{node}"], "subjects": [f"is-{node}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
