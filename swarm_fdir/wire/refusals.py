"""Refused connections and access-control denials of a Zenoh router: read from Zenoh's own log.

What eclipse-zenoh 1.10 exposes (measured; it has no API or callback for either):

* an access-control denial is logged only at TRACE level by the target
  ``zenoh::net::routing::interceptor::access_control``: once per key and peer when the policy is
  computed (``<zid> on Interface(lo)+CertCommonName(agent-0)+... is unauthorized to Put (ingress)
  on <key>``: this names the certificate), then for every message ``Using cached result: <zid>
  is unauthorized to Put (ingress) on <key>``;
* a refused TLS handshake (a certificate of another CA, none at all) is a WARN of
  ``zenoh_link_tls::unicast`` (``received fatal alert: ...``) that names neither the peer's
  address nor its certificate; an accepted one is a DEBUG line with the address and the common
  name.

:class:`RefusalCounter` parses those lines (``feed``), keeps the counts by peer (the certificate
common name when Zenoh logged it, else the Zenoh id) and key, and says which lines to log (the
first of each kind per peer and key: a flood does not flood the log). :func:`RUST_LOG_FILTER` is
the filter that makes Zenoh emit exactly those targets. The router process wires it
(``wire.bus.watch_zenoh_log``).
"""

from __future__ import annotations

import re

RUST_LOG_FILTER = (
    "warn,zenoh::net::routing::interceptor::access_control=trace,zenoh_link_tls::unicast=debug"
)

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_IDENTITY = re.compile(r"(\w+) on Interface\([^)]*\)\+CertCommonName\(([^)]*)\)")
_DENIED = re.compile(
    r"Using cached result: (\w+) is unauthorized to "
    r"(Put|Declare/Undeclare Liveliness Token|Delete) \(ingress\) on (\S+)"
)
_TLS_REFUSED = re.compile(r"zenoh_link_tls::unicast: (.*)")


class RefusalCounter:
    """Counts of refused TLS connections and access-control denials, from Zenoh log lines."""

    def __init__(self) -> None:
        self.names: dict[str, str] = {}  # zenoh id -> certificate common name
        self.denied: dict[str, dict[str, int]] = {}  # peer -> "action key" -> count
        self.tls_refused = 0
        self.tls_reasons: dict[str, int] = {}

    def feed(self, line: str) -> str | None:
        """Take one log line; the line to log about it (first of its kind), or None."""
        text = _ANSI.sub("", line).rstrip()
        if "TRACE" in text or "DEBUG" in text:
            ident = _IDENTITY.search(text)
            if ident:
                self.names.setdefault(ident.group(1), ident.group(2))
            denied = _DENIED.search(text)
            if denied is None:
                return None
            zid, action, key = denied.groups()
            peer = self.names.get(zid, zid)
            what = f"{'put' if action == 'Put' else action.lower()} {key}"
            counts = self.denied.setdefault(peer, {})
            counts[what] = counts.get(what, 0) + 1
            if counts[what] == 1:
                return (
                    f"[router] access control denied {peer} (zenoh id {zid}): {what}; "
                    "further ones are counted silently"
                )
            return None
        if " WARN " in text or " ERROR " in text:
            tls = _TLS_REFUSED.search(text)
            if tls is not None:
                self.tls_refused += 1
                reason = tls.group(1).split(". Hint:")[0]
                self.tls_reasons[reason] = self.tls_reasons.get(reason, 0) + 1
                if self.tls_reasons[reason] == 1:
                    return (
                        f"[router] refused a TLS connection: {reason} (Zenoh logs neither the "
                        "peer's address nor its certificate); further ones are counted silently"
                    )
                return None
            return f"[router] zenoh: {text}"
        return None

    def summary(self) -> dict:
        """``{"tls_refused", "tls_reasons", "acl_denied", "acl_denied_total"}``."""
        return {
            "tls_refused": self.tls_refused,
            "tls_reasons": dict(sorted(self.tls_reasons.items())),
            "acl_denied": {p: dict(sorted(c.items())) for p, c in sorted(self.denied.items())},
            "acl_denied_total": sum(sum(c.values()) for c in self.denied.values()),
        }
