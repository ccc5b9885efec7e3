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
declare only its own liveliness tokens. A process hosting several agents (``fdir certs
--agent-host 0-4``: ``agents-0-4``) has an identity of its own that speaks for exactly those
agents, plus its ``fdir/*/host/<host>/**`` batch key. A denied put is dropped silently by the
router.

This module builds the certificates (Python ``cryptography``) and the Zenoh configuration as
``(key, json5 value)`` overrides for :class:`wire.bus.BusConfig` (it imports no zenoh).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
from pathlib import Path

from swarm_fdir.wire import keys

ROUTER = "router"
CA_CERT = "ca.pem"
CA_KEY = "ca.key"
VALID_DAYS = 365


class SecurityError(ValueError):
    """A certificate directory that cannot be used (one line, naming the file and the fix)."""


def node_names(n_agents: int) -> list[str]:
    """Every identity of a run with ``n_agents`` agents, the router included."""
    return [ROUTER, keys.SIM, keys.COMMS, keys.GROUND, *map(keys.agent_node, range(n_agents))]


def make_certs(
    out_dir: Path,
    n_agents: int,
    *,
    hosts: tuple[str, ...] = (),
    agent_hosts: tuple[tuple[int, ...], ...] = (),
) -> list[Path]:
    """Write a development CA and one certificate + key per node into ``out_dir``.

    Certificates name the node in their common name and carry ``localhost``, ``127.0.0.1`` and
    ``hosts`` (DNS names or IP addresses the router is reached at) as subject alternative names.
    ``agent_hosts``: groups of agents hosted by one process (``fdir agent --id 0-4``), each with
    an identity of its own, the process's name (``agents-0-4``), which the router lets speak for
    exactly those agents (:func:`access_control`). Private keys are written 0600. Returns the
    files written.
    """
    for ids in agent_hosts:
        if len(set(ids)) < 2 or not all(0 <= i < n_agents for i in ids):
            raise ValueError(
                f"--agent-host {keys.format_ids(ids)}: name two or more of the agents 0..{n_agents - 1}"
            )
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
    for node in [*node_names(n_agents), *(keys.host_node(ids) for ids in agent_hosts)]:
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
    ids = keys.host_ids(node)
    make = f"fdir certs {cert_dir}" + (f" --agent-host {keys.format_ids(ids)}" if ids else "")
    for path in files:
        if not path.is_file():
            raise SecurityError(f"--secure {cert_dir}: no {path.name} (make them: {make})")
    return files


def check_cert_dir(cert_dir: Path, n_agents: int, processes: tuple[str, ...] = ()) -> None:
    """Raise ``SecurityError`` unless ``cert_dir`` holds the CA and every node's certificate,
    and each agent-host process's in ``processes`` (``agents-0-4``; a one-agent process is the
    agent's own)."""
    for node in dict.fromkeys([*node_names(n_agents), *processes]):
        _files(cert_dir, node)


def host_identities(cert_dir: Path) -> list[str]:
    """The agent-host identities of a certificate directory: every ``agents-<ids>.pem``."""
    return sorted(
        p.stem for p in Path(cert_dir).glob("agents-*.pem") if keys.host_ids(p.stem) is not None
    )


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
    hosts = [
        h for h in host_identities(cert_dir) if max(keys.host_ids(h) or (n_agents,)) < n_agents
    ]
    return (
        *_tls(*_files(cert_dir, ROUTER), listen=True),
        ("access_control", json.dumps(access_control(n_agents, hosts=tuple(hosts)))),
    )


def access_control(n_agents: int, *, hosts: tuple[str, ...] = ()) -> dict:
    """The router's ``access_control`` config: who may publish (and hold a token) where, and
    who may subscribe to what.

    A put (ingress to the router) or a liveliness token is allowed only on the keys of the node
    named by the certificate's common name. An agent host (``hosts``, e.g. ``agents-0-4``)
    speaks for exactly its agents: their keys and tokens, and its own batch key. The sim, the
    comms proxy and the ground may subscribe to anything; a spacecraft only to what it receives
    in a run -- its own sensors (``sim/sensor/<i>``, a host's ``sim/sensors/<host>``), its own
    receive key (``rx/agent-<i>``) and ``control`` -- so no agent reads the truth (``sim/frame``),
    another agent's sensors or radio, or the ground's. Everyone may watch and query liveliness.
    """
    owned = {
        keys.SIM: ["fdir/*/sim/**", "fdir/*/control"],
        keys.COMMS: ["fdir/*/rx/**", "fdir/*/comms/**"],
        keys.GROUND: ["fdir/*/ground/**"],
        **{keys.agent_node(i): [f"fdir/*/agent/{i}/**"] for i in range(n_agents)},
    }
    speaks_for = {node: [node] for node in owned}  # whose liveliness tokens it may hold
    for host in hosts:
        ids = keys.host_ids(host) or ()
        owned[host] = [*(f"fdir/*/agent/{i}/**" for i in ids), f"fdir/*/host/{host}/**"]
        speaks_for[host] = [keys.agent_node(i) for i in ids]
    reads = {  # what a spacecraft may subscribe to; the others: everything
        keys.agent_node(i): [f"fdir/*/sim/sensor/{i}", f"fdir/*/rx/agent-{i}", "fdir/*/control"]
        for i in range(n_agents)
    }
    for host in hosts:
        ids = keys.host_ids(host) or ()
        reads[host] = [f"fdir/*/sim/sensors/{host}", *(x for i in ids for x in reads[f"agent-{i}"])]
    nodes = list(owned)
    rules = [
        {  # the router tells publishers who subscribes (egress), everyone watches liveliness
            "id": "read",
            "messages": [
                "declare_subscriber",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": ["fdir/**"],
        },
        {
            "id": "watch",
            "messages": ["declare_liveliness_subscriber", "liveliness_query"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": ["fdir/**"],
        },
        {
            "id": "subscribe-all",
            "messages": ["declare_subscriber"],
            "flows": ["ingress"],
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
    subjects = [
        {"id": "members", "cert_common_names": nodes},
        {"id": "infrastructure", "cert_common_names": [keys.SIM, keys.COMMS, keys.GROUND]},
    ]
    policies = [
        {"id": "members", "rules": ["read", "watch", "deliver"], "subjects": ["members"]},
        {"id": "infrastructure", "rules": ["subscribe-all"], "subjects": ["infrastructure"]},
    ]
    for node, exprs in owned.items():
        rules.append(
            {
                "id": f"publish-{node}",
                "messages": ["put", "liveliness_token"],
                "flows": ["ingress"],
                "permission": "allow",
                # its liveliness tokens, and those that announce its scenario's digests
                "key_exprs": [
                    *exprs,
                    *(f"fdir/*/alive/{n}" for n in speaks_for[node]),
                    *(f"fdir/*/alive/{n}/**" for n in speaks_for[node]),
                ],
            }
        )
        subjects.append({"id": f"is-{node}", "cert_common_names": [node]})
        own_rules = [f"publish-{node}"]
        if node in reads:
            rules.append(
                {
                    "id": f"subscribe-{node}",
                    "messages": ["declare_subscriber"],
                    "flows": ["ingress"],
                    "permission": "allow",
                    "key_exprs": reads[node],
                }
            )
            own_rules.append(f"subscribe-{node}")
        policies.append({"id": node, "rules": own_rules, "subjects": [f"is-{node}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
