"""Zenoh session configuration builder: explicit TCP endpoints only, no multicast / gossip discovery.

A control-room network must not see a hoist controller spraying multicast scouting packets, and a
session must never silently attach to whatever peer answers. So every config built here has
``scouting.multicast.enabled = false`` and ``scouting.gossip.enabled = false``, and endpoints are
listed explicitly as ``tcp/<host>:<port>`` or ``tls/<host>:<port>``. TLS (and mTLS), user/password
authentication and an access-control policy are options (docs/telemetry.md: Security).
"""
from __future__ import annotations

import ipaddress
import json
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import zenoh

MODES = ("peer", "client", "router")
_ENDPOINT_RE = re.compile(r"^(?P<proto>tcp|tls)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})$")
_HOSTNAME_RE = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
                          r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")


class EndpointError(ValueError):
    """An endpoint string is not of the form ``tcp|tls/<host>:<port>`` (or violates loopback_only)."""


@dataclass(frozen=True)
class TlsOptions:
    """PEM file paths for ``tls/`` endpoints. ``root_ca`` verifies the other side; ``certificate`` /
    ``private_key`` are this node's identity (required to listen on tls/, and to connect with mTLS).
    ``mtls=True``: a listener demands a client certificate signed by ``root_ca``."""

    root_ca: str
    certificate: str = ""
    private_key: str = ""
    mtls: bool = False
    verify_name: bool = True


@dataclass(frozen=True)
class AuthOptions:
    """Zenoh user/password authentication. ``user``/``password``: what this node presents when it
    connects; ``dictionary_file``: ``user:password`` lines a listener accepts."""

    user: str = ""
    password: str = ""
    dictionary_file: str = ""


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def validate_endpoint(endpoint: object, role: str, loopback_only: bool = False) -> str:
    """Return ``endpoint`` if it is ``tcp|tls/<ipv4|[ipv6]|hostname>:<port 1..65535>``, else raise EndpointError."""
    if not isinstance(endpoint, str):
        raise EndpointError(f"telemetry: {role} endpoint {endpoint!r} must be a string 'tcp/<host>:<port>' "
                            "or 'tls/<host>:<port>'")
    m = _ENDPOINT_RE.match(endpoint)
    if m is None:
        raise EndpointError(f"telemetry: {role} endpoint {endpoint!r} is not of the form 'tcp/<host>:<port>' "
                            "or 'tls/<host>:<port>' (only explicit TCP/TLS endpoints; no udp/, quic/ or bare "
                            "host:port)")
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
                 loopback_only: bool = False, tls: TlsOptions | None = None, auth: AuthOptions | None = None,
                 access_control: str | None = None) -> zenoh.Config:
    """Build a ``zenoh.Config`` with multicast scouting and gossip disabled and explicit TCP/TLS endpoints.

    ``tls`` is required when any endpoint is ``tls/``; ``auth`` enables user/password authentication;
    ``access_control`` is the JSON5 text of a Zenoh ``access_control`` object (docs/telemetry.md).
    Raises ``ValueError`` (``EndpointError`` for endpoint problems) naming the offending value. Not RT-safe.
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
    uses_tls = any(e.startswith("tls/") for e in listen_l + connect_l)
    if uses_tls and tls is None:
        raise EndpointError("telemetry: tls/ endpoints need TLS options (at least a root CA certificate)")
    if tls is not None:
        _apply_tls(cfg, tls, bool([e for e in listen_l if e.startswith("tls/")]))
    if auth is not None:
        _apply_auth(cfg, auth)
    if access_control is not None:
        try:
            cfg.insert_json5("access_control", access_control)
        except Exception as exc:  # zenoh.ZError: JSON5 syntax or unknown keys
            raise ValueError(f"telemetry: access_control configuration rejected by zenoh: {exc}") from None
    return cfg


def _readable(path: str, what: str) -> str:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"telemetry: {what} {path!r} is not a readable file")
    return str(p)


def _apply_tls(cfg: zenoh.Config, tls: TlsOptions, listens_tls: bool) -> None:
    if not tls.root_ca:
        raise ValueError("telemetry: TLS root CA certificate path is empty")
    base = "transport/link/tls/"
    cfg.insert_json5(base + "root_ca_certificate", json.dumps(_readable(tls.root_ca, "TLS root CA")))
    if bool(tls.certificate) != bool(tls.private_key):
        raise ValueError("telemetry: TLS certificate and private key must be given together")
    if listens_tls and not tls.certificate:
        raise ValueError("telemetry: listening on a tls/ endpoint needs a certificate and private key")
    if tls.mtls and not tls.certificate:
        raise ValueError("telemetry: mutual TLS needs this node's certificate and private key")
    if tls.certificate:
        cert = json.dumps(_readable(tls.certificate, "TLS certificate"))
        key = json.dumps(_readable(tls.private_key, "TLS private key"))
        cfg.insert_json5(base + "listen_certificate", cert)
        cfg.insert_json5(base + "listen_private_key", key)
        cfg.insert_json5(base + "connect_certificate", cert)
        cfg.insert_json5(base + "connect_private_key", key)
    cfg.insert_json5(base + "enable_mtls", "true" if tls.mtls else "false")
    cfg.insert_json5(base + "verify_name_on_connect", "true" if tls.verify_name else "false")


def _apply_auth(cfg: zenoh.Config, auth: AuthOptions) -> None:
    if bool(auth.user) != bool(auth.password):
        raise ValueError("telemetry: authentication user and password must be given together")
    if not auth.user and not auth.dictionary_file:
        raise ValueError("telemetry: authentication needs a user/password or a dictionary file")
    if auth.user:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(auth.user))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(auth.password))
    if auth.dictionary_file:
        cfg.insert_json5("transport/auth/usrpwd/dictionary_file",
                         json.dumps(_readable(auth.dictionary_file, "authentication dictionary file")))
