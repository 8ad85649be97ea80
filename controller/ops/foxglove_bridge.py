"""Live Foxglove view of one hoist unit: a Foxglove WebSocket server fed by the Zenoh telemetry.

The channels are the ones ``hoistctl record`` writes to MCAP (controller/ops/recorder.py): same topics
(the Zenoh key expressions), same message encodings and schemas, so one layout
(config/foxglove-layout.json) serves a live connection and a recording alike:

* ``.../telemetry/state``  ``protobuf``, schema ``hoist.v1.State`` (serialized FileDescriptorSet); the
  payload bytes go out exactly as received.
* ``.../telemetry/events`` ``json``, JSON Schema ``hoist.v1.Event``; payload bytes as received.
* ``.../telemetry/alive``  ``json``, JSON Schema ``hoist.v1.Alive``: ``{"alive": true|false}`` when the
  service's liveliness token appears or disappears, and again to every new subscriber (a viewer that
  connects later still learns whether the service is there).

Message log time = receive time (ns since the epoch), as in the recorder. The bridge is a separate
process from the service: the Zenoh callbacks hand the bytes to the foxglove-sdk channel, which queues
them per WebSocket client and drops the oldest for a slow client (``message_backlog_size``), so no
viewer can hold up the subscription, let alone the control loop. Not RT-safe.
"""
from __future__ import annotations

import ipaddress
import json
import queue
import threading
import time
from dataclasses import dataclass, field

from io_adapters.telemetry.schema import STATE_MESSAGE, file_descriptor_set

from controller.ops.recorder import ALIVE_JSON_SCHEMA, EVENT_JSON_SCHEMA
from controller.ops.telemetry_client import TelemetryClient

__all__ = ["FoxgloveBridge", "BridgeCounters", "check_host", "channel_specs"]


def check_host(host: str, allow_remote: bool) -> str:
    """``host`` if it is a loopback address (or ``localhost``), or any address when ``allow_remote``;
    ValueError otherwise. The Foxglove WebSocket protocol has no authentication: anybody who reaches
    the port sees the telemetry. Not RT-safe."""
    if not isinstance(host, str) or not host:
        raise ValueError(f"--host {host!r}: expected an IP address or 'localhost'")
    if host == "localhost":
        return host
    try:
        addr = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        raise ValueError(f"--host {host!r}: not an IP address (give 127.0.0.1, ::1 or, with --allow-remote, "
                         "the address of an interface)") from None
    if not addr.is_loopback and not allow_remote:
        raise ValueError(f"--host {host}: not a loopback address; the Foxglove WebSocket has no "
                         "authentication, so serving beyond this machine needs --allow-remote")
    return host


def channel_specs(key_state: str, key_events: str, key_alive: str) -> list[dict]:
    """Topic, message encoding and schema (name, encoding, data) of the three channels, identical to the
    recorder's MCAP channels. Not RT-safe."""
    return [
        {"topic": key_state, "message_encoding": "protobuf", "schema_name": STATE_MESSAGE,
         "schema_encoding": "protobuf", "schema_data": file_descriptor_set()},
        {"topic": key_events, "message_encoding": "json", "schema_name": "hoist.v1.Event",
         "schema_encoding": "jsonschema", "schema_data": json.dumps(EVENT_JSON_SCHEMA).encode()},
        {"topic": key_alive, "message_encoding": "json", "schema_name": "hoist.v1.Alive",
         "schema_encoding": "jsonschema", "schema_data": json.dumps(ALIVE_JSON_SCHEMA).encode()},
    ]


@dataclass
class BridgeCounters:
    state: int = 0
    events: int = 0
    alive_changes: int = 0
    bad_payloads: int = 0
    subscriptions: int = 0
    alive_history: list = field(default_factory=list)
    auth: object = None   # TelemetryClient.auth_counters (authenticated, forged, replayed, stale)

    def as_dict(self) -> dict:
        auth = self.auth() if self.auth is not None else {"authenticated": False}
        return {**auth, "state": self.state, "events": self.events, "alive_changes": self.alive_changes,
                "bad_payloads": self.bad_payloads, "subscriptions": self.subscriptions,
                "alive_history": list(self.alive_history)}


class _Listener:
    """foxglove-sdk ServerListener: notes new subscriptions (the bridge thread answers them)."""

    def __init__(self, on_subscribe) -> None:
        self._on_subscribe = on_subscribe

    def on_subscribe(self, client, channel) -> None:
        self._on_subscribe(channel.topic)


class FoxgloveBridge:
    """Zenoh subscriptions of one unit -> Foxglove WebSocket server. ``run_until(stop)`` serves until
    the event is set; ``close()`` stops everything (idempotent). Not RT-safe."""

    def __init__(self, zcfg, site: str, unit: str, *, host: str, port: int,
                 allow_remote: bool = False, backlog: int = 1024, auth_key: bytes | None = None) -> None:
        """``auth_key``: the site key; only payloads with a valid HMAC tag are forwarded (None: all, and
        the counters say ``authenticated: false``)."""
        import foxglove

        check_host(host, allow_remote)
        if not isinstance(port, int) or not 0 <= port <= 65535:
            raise ValueError(f"--port {port!r}: must be in 0..65535 (0: any free port)")
        self.counters = BridgeCounters()
        self._alive: bool | None = None
        self._lock = threading.Lock()
        self._subscribed: queue.SimpleQueue = queue.SimpleQueue()
        self._seen = threading.Condition()
        self._seen_topics: set[str] = set()
        self._closed = False
        self._ctx = foxglove.Context()
        self.client = TelemetryClient(zcfg, site, unit, on_state=self._on_state, on_event=self._on_event,
                                      on_alive=self._on_alive, on_bad=self._on_bad, auth_key=auth_key)
        self.counters.auth = self.client.auth_counters
        try:
            self.specs = channel_specs(self.client.key_state, self.client.key_events, self.client.key_alive)
            chans = [foxglove.Channel(s["topic"], message_encoding=s["message_encoding"], context=self._ctx,
                                      schema=foxglove.Schema(name=s["schema_name"], encoding=s["schema_encoding"],
                                                             data=s["schema_data"]))
                     for s in self.specs]
            self.ch_state, self.ch_events, self.ch_alive = chans
            try:
                self.server = foxglove.start_server(name=f"hoist {site}/{unit}", host=host, port=port,
                                                    context=self._ctx, message_backlog_size=backlog,
                                                    server_listener=_Listener(self._subscribed.put))
            except Exception as exc:  # port in use, address not available
                raise ValueError(f"foxglove: cannot serve on {host}:{port}: {exc}") from None
        except BaseException:
            self.client.close()
            raise
        self.host, self.port = host, int(self.server.port)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    @property
    def topics(self) -> list[str]:
        return [s["topic"] for s in self.specs]

    # Zenoh threads: hand over and count, nothing else
    def _on_state(self, st, data: bytes, rx_ns: int) -> None:
        self.ch_state.log(data, log_time=rx_ns)
        self.counters.state += 1

    def _on_event(self, ev, data: bytes, rx_ns: int) -> None:
        self.ch_events.log(data, log_time=rx_ns)
        self.counters.events += 1

    def _on_alive(self, alive: bool, rx_ns: int) -> None:
        with self._lock:
            self._alive = alive
            self.counters.alive_changes += 1
            self.counters.alive_history.append(alive)
        self._log_alive(alive, rx_ns)

    def _on_bad(self, kind: str, err: str) -> None:
        self.counters.bad_payloads += 1

    def _log_alive(self, alive: bool, rx_ns: int | None = None) -> None:
        self.ch_alive.log(json.dumps({"alive": alive}).encode(), log_time=rx_ns or time.time_ns())

    def serve_once(self, timeout: float) -> None:
        """Answer subscriptions that arrived (the alive state goes to a new ``alive`` subscriber) within
        ``timeout`` seconds. Runs on the bridge's own thread, never inside a foxglove-sdk callback."""
        try:
            topic = self._subscribed.get(timeout=timeout)
        except queue.Empty:
            return
        self.counters.subscriptions += 1
        with self._lock:
            alive = self._alive
        if topic == self.ch_alive.topic() and alive is not None:
            self._log_alive(alive)
        with self._seen:
            self._seen_topics.add(topic)
            self._seen.notify_all()

    def wait_subscribed(self, topic: str, timeout: float) -> bool:
        """True once a WebSocket client has subscribed to ``topic`` and ``serve_once`` has answered it
        (tools and tests; False on timeout)."""
        with self._seen:
            return self._seen.wait_for(lambda: topic in self._seen_topics, timeout)

    def run_until(self, stop: threading.Event, deadline: float | None = None) -> None:
        """Serve until ``stop`` is set or ``time.monotonic()`` passes ``deadline``."""
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            self.serve_once(0.1)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.client.close()
        finally:
            self.server.stop()
