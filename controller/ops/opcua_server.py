"""The read-only OPC UA server behind ``hoistctl opcua``: a separate process that subscribes to a hoist
service's Zenoh telemetry (``TelemetryClient``) and serves the values to SCADA / historians.

Threads: Zenoh callbacks fill a ``TelemetryBridge`` (latest wins); a status poller thread queries the
service's ``status`` queryable every ``status_period_s`` (and at once when the service appears); the
asyncio loop runs the asyncua server and, every ``period_s``, writes one consistent snapshot into the
address space. Nothing here runs in, or can block, the control loop: telemetry is one-way.
Layout, units, status codes and security: docs/opcua.md. Not RT-safe (tool).
"""
from __future__ import annotations

import asyncio
import datetime as _dt
import json
import signal
import sys
import threading
from dataclasses import dataclass

from asyncua import Server, ua

from controller.ops.opcua_bridge import TelemetryBridge, now_ns, values
from controller.ops.opcua_nodes import NAMESPACE_URI, VARIABLES, build_address_space
from controller.ops.opcua_security import ReadOnlyRuleset, ReadOnlyUserManager, file_format

DEFAULT_ENDPOINT = "opc.tcp://127.0.0.1:4840"
DEFAULT_APPLICATION_URI = "urn:hoistctl:opcua"


@dataclass
class ServerOptions:
    """Validated options (controller/ops/opcua_command.py builds them from the command line)."""

    endpoint: str
    cfg: object                       # controller.config Config (EURange bounds)
    site: str
    unit: str
    certificate: str | None = None
    private_key: str | None = None
    users: dict | None = None         # user -> password; None: no user/password identities
    allow_anonymous: bool = False     # loopback endpoints only (checked by the command)
    trusted_clients: str | None = None
    period_s: float = 0.1
    stale_s: float = 1.0
    status_period_s: float = 2.0
    seconds: float | None = None
    application_uri: str = DEFAULT_APPLICATION_URI
    auth_key: bytes | None = None     # site key: only HMAC-verified telemetry reaches the address space


def _dt_from_ns(ns: int) -> _dt.datetime:
    return _dt.datetime.fromtimestamp(ns / 1e9, _dt.timezone.utc)


async def configure_server(opts: ServerOptions) -> Server:
    """An asyncua Server with the security of ``opts`` and the hoist address space (not started). Not RT-safe."""
    server = Server(user_manager=ReadOnlyUserManager(opts.users or {}, opts.allow_anonymous))
    await server.init()
    server.allow_remote_admin(False)
    server.set_endpoint(opts.endpoint)
    server.set_server_name(f"hoistctl opcua {opts.site}/{opts.unit}")
    await server.set_application_uri(opts.application_uri)
    policies, tokens = [], []
    if opts.certificate:
        await server.load_certificate(opts.certificate, format=file_format(opts.certificate))
        await server.load_private_key(opts.private_key, format=file_format(opts.private_key))
        policies.append(ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt)
    if opts.users:
        tokens.append(ua.UserNameIdentityToken)
    if opts.allow_anonymous:
        policies.append(ua.SecurityPolicyType.NoSecurity)
        tokens.append(ua.AnonymousIdentityToken)
    server.set_security_policy(policies, permission_ruleset=ReadOnlyRuleset())
    server.set_identity_tokens(tokens)
    if opts.trusted_clients:
        from pathlib import Path

        from asyncua.crypto.truststore import TrustStore
        from asyncua.crypto.validator import CertificateValidator, CertificateValidatorOptions

        store = TrustStore([Path(opts.trusted_clients)], [])
        await store.load()
        server.set_certificate_validator(CertificateValidator(
            CertificateValidatorOptions.TIME_RANGE | CertificateValidatorOptions.TRUSTED
            | CertificateValidatorOptions.PEER_CLIENT, store))
    return server


class AddressSpaceWriter:
    """Writes snapshots into the address space; a variable is rewritten only when its value or status
    changed (so subscriptions see changes, not a 10 Hz stream of identical values)."""

    def __init__(self, server: Server, ids: dict[str, ua.NodeId], stale_s: float, status_stale_s: float) -> None:
        self.server, self.ids = server, ids
        self.stale_s, self.status_stale_s = stale_s, status_stale_s
        self._last: dict[str, tuple] = {}
        self.writes = 0

    async def write(self, bridge: TelemetryBridge) -> None:
        """Write one snapshot of ``bridge`` (changed variables only). Not RT-safe."""
        t = now_ns()
        server_ts = _dt_from_ns(t)
        vals = values(bridge.snapshot(), t, self.stale_s, self.status_stale_s)
        for var in VARIABLES:
            value, code, ts = vals[var.path]
            key = ("nan" if isinstance(value, float) and value != value else value, code)   # NaN != NaN
            if self._last.get(var.path) == key:
                continue
            self._last[var.path] = key
            dv = ua.DataValue(ua.Variant(value, var.variant), StatusCode=ua.StatusCode(code),
                              SourceTimestamp=_dt_from_ns(ts), ServerTimestamp=server_ts)
            await self.server.write_attribute_value(self.ids[var.path], dv)
            self.writes += 1


def _status_poller(client, bridge: TelemetryBridge, period_s: float, stop: threading.Event) -> None:
    """Query the service's status every ``period_s`` while it is alive, at once when it appears."""
    while not stop.is_set():
        bridge.alive_changed.clear()
        if bridge.alive:
            doc = client.query_status(timeout=2.0)   # a loaded service answers late; nothing waits on this thread
            if doc is not None:
                bridge.set_status(doc, now_ns())
        bridge.alive_changed.wait(period_s)   # a period, not synchronisation: returns early on liveliness change


async def serve(opts: ServerOptions, zcfg, *, ready=None, stop: asyncio.Event | None = None) -> dict:
    """Run until ``stop`` is set, SIGINT/SIGTERM or ``opts.seconds``; returns a summary. ``ready(info)``
    is called once the endpoint is listening. Raises OSError if the endpoint cannot be bound. Not RT-safe."""
    from controller.ops.telemetry_client import TelemetryClient

    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (RuntimeError, ValueError):   # not the main thread (in-process tests): stop via ``stop``
            pass
    bridge = TelemetryBridge()
    server = await configure_server(opts)
    ids = await build_address_space(server, opts.cfg, opts.site, opts.unit)
    writer = AddressSpaceWriter(server, ids, opts.stale_s, 3 * opts.status_period_s)
    await writer.write(bridge)
    client = await asyncio.to_thread(TelemetryClient, zcfg, opts.site, opts.unit, on_state=bridge.on_state,
                                     on_event=bridge.on_event, on_alive=bridge.on_alive, on_bad=bridge.on_bad,
                                     auth_key=opts.auth_key)
    poll_stop = threading.Event()
    poller = threading.Thread(target=_status_poller, args=(client, bridge, opts.status_period_s, poll_stop),
                              name="opcua-status", daemon=True)
    try:
        await server.start()
        try:
            poller.start()
            ns = await server.get_namespace_index(NAMESPACE_URI)
            if ready is not None:
                ready({"opcua": "listening", "endpoint": opts.endpoint, "namespace_uri": NAMESPACE_URI,
                       "namespace_index": ns, "anonymous": opts.allow_anonymous,
                       "secure": bool(opts.certificate), "variables": len(VARIABLES)})
            end = None if opts.seconds is None else loop.time() + opts.seconds
            while not stop.is_set() and (end is None or loop.time() < end):
                await writer.write(bridge)
                try:
                    await asyncio.wait_for(stop.wait(), opts.period_s)
                except asyncio.TimeoutError:
                    pass
        finally:
            await server.stop()
    finally:
        poll_stop.set()
        bridge.alive_changed.set()
        if poller.is_alive():
            poller.join(5.0)
        await asyncio.to_thread(client.close)
    snap = bridge.snapshot()
    return {"opcua": "stopped", "writes": writer.writes, **snap.counters, "alive": snap.alive}


def _no_traceback(record) -> bool:
    """asyncua logs a bind failure with its traceback; ``run`` reports it in one line instead."""
    record.exc_info = record.exc_text = None
    return True


def print_json(obj: dict) -> None:
    """One compact JSON line on stdout, flushed. Not RT-safe."""
    print(json.dumps(obj, separators=(",", ":")), flush=True)


def run(opts: ServerOptions, zcfg) -> int:
    """Blocking entry of the command: serve, print the ready line and the summary as JSON on stdout. Not RT-safe."""
    import logging

    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="opcua: %(levelname)s %(name)s: %(message)s")
    logging.getLogger("asyncua.server.server").addFilter(_no_traceback)
    import zenoh

    try:
        summary = asyncio.run(serve(opts, zcfg, ready=print_json))
    except OSError as exc:
        print(f"hoistctl opcua: cannot serve {opts.endpoint}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    except zenoh.ZError as exc:   # e.g. an unreadable TLS file: the Zenoh session does not open
        print(f"hoistctl opcua: cannot open the Zenoh session: {exc}", file=sys.stderr)
        return 1
    print_json(summary)
    return 0
