"""Zenoh session configuration builder: explicit TCP endpoints only, no multicast / gossip discovery.

A control-room network must not see a hoist controller spraying multicast scouting packets, and a
session must never silently attach to whatever peer answers. So every config built here has
``scouting.multicast.enabled = false`` and ``scouting.gossip.enabled = false``, and endpoints are
listed explicitly as ``tcp/<host>:<port>``.
"""
from __future__ import annotations

import ipaddress
import json
import re
from collections.abc import Iterable

import zenoh

MODES = ("peer", "client", "router")
_ENDPOINT_RE = re.compile(r"^tcp/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})$")
_HOSTNAME_RE = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
                          r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")


class EndpointError(ValueError):
    """An endpoint string is not of the form ``tcp/<host>:<port>`` (or violates loopback_only)."""


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def validate_endpoint(endpoint: object, role: str, loopback_only: bool = False) -> str:
    """Return ``endpoint`` if it is ``tcp/<ipv4|[ipv6]|hostname>:<port 1..65535>``, else raise EndpointError."""
    if not isinstance(endpoint, str):
        raise EndpointError(f"telemetry: {role} endpoint {endpoint!r} must be a string 'tcp/<host>:<port>'")
    m = _ENDPOINT_RE.match(endpoint)
    if m is None:
        raise EndpointError(f"telemetry: {role} endpoint {endpoint!r} is not of the form 'tcp/<host>:<port>' "
                            "(only explicit TCP endpoints are allowed; no udp/, quic/, tls/ or bare host:port)")
    host, port = m.group("host"), int(m.group("port"))
    if not 1 <= port <= 65535:
        raise EndpointError(f"telemetry: {role} endpoint {endpoint!r}: port {port} must be in 1..65535")
    if host.startswith("["):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            raise EndpointError(f"telemetry: {role} endpoint {endpoint!r}: {host} is not an IPv6 literal") from None
    elif re.fullmatch(r"[0-9.]+", host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise EndpointError(f"telemetry: {role} endpoint {endpoint!r}: {host} is not an IPv4 literal") from None
    elif not _HOSTNAME_RE.match(host):
        raise EndpointError(f"telemetry: {role} endpoint {endpoint!r}: {host!r} is not a valid hostname")
    if loopback_only and not _is_loopback(host):
        raise EndpointError(f"telemetry: {role} endpoint {endpoint!r}: host {host} is not loopback "
                            "(loopback_only=True)")
    return endpoint


def zenoh_config(mode: str = "peer", listen: Iterable[str] = (), connect: Iterable[str] = (), *,
                 loopback_only: bool = False) -> zenoh.Config:
    """Build a ``zenoh.Config`` with multicast scouting and gossip disabled and explicit TCP endpoints.

    Raises ``ValueError`` (``EndpointError`` for endpoint problems) naming the offending value.
    """
    if mode not in MODES:
        raise ValueError(f"telemetry: mode {mode!r} must be one of {MODES}")
    if isinstance(listen, str) or isinstance(connect, str):
        raise EndpointError("telemetry: listen/connect must be sequences of endpoint strings, not a single string")
    listen_l = [validate_endpoint(e, "listen", loopback_only) for e in listen]
    connect_l = [validate_endpoint(e, "connect", loopback_only) for e in connect]
    if not listen_l and not connect_l:
        raise EndpointError("telemetry: no listen or connect endpoints; with multicast scouting disabled "
                            "the session could never reach anyone")
    if mode == "client" and not connect_l:
        raise EndpointError("telemetry: mode 'client' needs at least one connect endpoint")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(listen_l))
    cfg.insert_json5("connect/endpoints", json.dumps(connect_l))
    return cfg
