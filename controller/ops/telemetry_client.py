"""Subscriber side of the hoist telemetry, shared by ``hoistctl monitor`` and ``hoistctl record``.

``TelemetryClient`` opens a Zenoh session (peer, explicit connect endpoints, no scouting), subscribes
to ``.../state`` and ``.../events``, watches the ``.../alive`` liveliness token and queries
``.../status``. Zenoh callbacks only decode, count and hand over (a callable given by the tool); the
tools do their rendering / file writing on their own thread. ``SeqTracker`` turns the state ``seq``
numbers into loss counts and detects a restarted service (seq goes backwards). With the site key
(``--auth-key-file`` or the config's ``telemetry.auth_key_file``) every payload's HMAC attachment is
verified before it is decoded: forged, replayed and stale samples are dropped and counted, and only a
status reply with a valid tag over the query's nonce is taken (io_adapters/telemetry/auth.py). Without a
key everything is delivered and ``authenticated`` is False. Not RT-safe: tools.
"""
from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from io_adapters.telemetry import AuthOptions, TlsOptions, Verifier, decode_event, load_key, decode_state, json_safe, key_prefix, zenoh_config

from io_adapters.telemetry.auth import NONCE_LEN, OK

from controller.ops.telemetry_args import DEFAULT_CONNECT, add_client_arguments  # noqa: F401  (re-exported)


def auth_key_from_args(args) -> bytes | None:
    """The site key a tool verifies with: ``--auth-key-file``, else the ``telemetry.auth_key_file`` of an
    explicitly given ``--config``, else None (data shown as unauthenticated). ValueError names the flag or
    field and the file (missing, group/world permissions, too short)."""
    path = getattr(args, "auth_key_file", None)
    if path:
        return load_key(path, "--auth-key-file")
    if getattr(args, "config", None):
        from controller.config import load_config
        from controller.service.telemetry_tap import auth_key_path

        cfg = load_config(args.config)
        kp = auth_key_path(cfg["telemetry"], os.path.dirname(os.path.abspath(args.config)))
        if kp:
            return load_key(kp)
    return None


def client_config_from_args(args) -> tuple[zenoh.Config, str, str]:
    """(zenoh config, site, unit) from the tool flags; ValueError names the bad flag/value."""
    from controller.config import load_config

    site, unit = args.site, args.unit
    if site is None or unit is None:
        cfg = load_config(getattr(args, "config", None))
        site = site if site is not None else cfg["service"]["site"]
        unit = unit if unit is not None else cfg["service"]["unit"]
    key_prefix(site, unit)  # validates --site/--unit
    tls = None
    if args.tls_ca:
        tls = TlsOptions(root_ca=args.tls_ca, certificate=args.tls_cert or "", private_key=args.tls_key or "",
                         mtls=bool(args.tls_cert))
    elif args.tls_cert or args.tls_key:
        raise ValueError("--tls-cert/--tls-key need --tls-ca")
    auth = None
    if args.user or args.password_file:
        if not (args.user and args.password_file):
            raise ValueError("--user and --password-file must be given together")
        try:
            pw = open(args.password_file).read().strip()
        except OSError as exc:
            raise ValueError(f"--password-file {args.password_file!r}: {exc}") from None
        auth = AuthOptions(user=args.user, password=pw)
    eps = args.connect or [DEFAULT_CONNECT]
    cfg = zenoh_config("peer", connect=eps, tls=tls, auth=auth)
    tool_reconnect(cfg)
    return cfg, site, unit


def tool_reconnect(cfg: zenoh.Config) -> zenoh.Config:
    """Retry the connect endpoints every 0.25..1 s (zenoh's default backs off to 4 s): a monitor or
    recorder must pick a restarted service up promptly. Tools only (never the service)."""
    cfg.insert_json5("connect/retry", '{"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}')
    return cfg


@dataclass
class SeqTracker:
    """Counts received state samples, lost ones (gaps in ``seq``) and service restarts (``seq`` going
    backwards, or a new liveliness token: a new process numbers from 0)."""

    received: int = 0
    lost: int = 0
    restarts: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    segments: list = field(default_factory=list)   # [first_seq, last_seq, received, lost] per service run

    def add(self, seq: int) -> None:
        self.received += 1
        if self.last_seq is None or seq <= self.last_seq:
            if self.last_seq is not None:
                self.restarts += 1
            self.segments.append([seq, seq, 1, 0])
            if self.first_seq is None:
                self.first_seq = seq
        else:
            gap = seq - self.last_seq - 1
            seg = self.segments[-1]
            seg[1] = seq
            seg[2] += 1
            seg[3] += gap
            self.lost += gap
        self.last_seq = seq

    def as_dict(self) -> dict:
        return {"received": self.received, "lost": self.lost, "restarts": self.restarts, "first_seq": self.first_seq,
                "last_seq": self.last_seq, "segments": [dict(zip(("first_seq", "last_seq", "received", "lost"), s))
                                                        for s in self.segments]}


class TelemetryClient:
    """Subscriptions for one hoist unit. Callbacks run on Zenoh threads; keep them short.

    ``on_state(state_dict, payload_bytes, rx_ns)``, ``on_event(event_dict, payload_bytes, rx_ns)``,
    ``on_alive(alive: bool, rx_ns)``, ``on_bad(kind, error_text)`` for undecodable payloads.
    """

    def __init__(self, zcfg: zenoh.Config, site: str, unit: str, *, on_state: Callable | None = None,
                 on_event: Callable | None = None, on_alive: Callable | None = None,
                 on_bad: Callable | None = None, auth_key: bytes | None = None,
                 on_rejected: Callable | None = None) -> None:
        """``auth_key``: verify every payload with the site key (None: deliver all, ``authenticated`` is
        False). ``on_rejected(kind, verdict)`` is called for each dropped forged/replayed/stale payload."""
        prefix = key_prefix(site, unit)
        self.authenticated = auth_key is not None
        self.verifier = Verifier(auth_key) if auth_key is not None else None
        self._status_verifier = Verifier(auth_key) if auth_key is not None else None
        self._on_rejected = on_rejected
        self.forged_status = 0
        self.site, self.unit = site, unit
        self.key_state, self.key_events = f"{prefix}/state", f"{prefix}/events"
        self.key_status, self.key_alive = f"{prefix}/status", f"{prefix}/alive"
        self._on_alive, self._on_bad = on_alive, on_bad
        self.bad_payloads = 0
        self.alive = False
        self._lock = threading.Lock()
        self.session = zenoh.open(zcfg)
        try:
            self._subs = [self.session.declare_subscriber(self.key_state,
                                                         self._decoding_cb("state", decode_state, on_state)),
                          self.session.declare_subscriber(self.key_events,
                                                         self._decoding_cb("event", decode_event, on_event)),
                          self.session.liveliness().declare_subscriber(self.key_alive, self._alive_cb, history=True)]
        except BaseException:
            self.session.close()
            raise

    def _bad(self, kind: str, exc: Exception) -> None:
        self.bad_payloads += 1
        if self._on_bad is not None:
            self._on_bad(kind, str(exc))

    def _decoding_cb(self, kind: str, decode: Callable, deliver: Callable | None) -> Callable:
        """A Zenoh callback that decodes each payload with ``decode`` and hands it to ``deliver``;
        an undecodable payload is counted and reported as ``kind``."""
        key_expr = self.key_state if kind == "state" else self.key_events

        def cb(sample: zenoh.Sample) -> None:
            rx = time.time_ns()
            data = sample.payload.to_bytes()
            if self.verifier is not None:
                att = sample.attachment
                verdict = self.verifier.verify(key_expr, data, None if att is None else att.to_bytes())
                if verdict != OK:
                    if self._on_rejected is not None:
                        self._on_rejected(kind, verdict)
                    return
            try:
                msg = decode(data)
            except ValueError as exc:
                self._bad(kind, exc)
                return
            if deliver is not None:
                deliver(msg, data, rx)
        return cb

    def _alive_cb(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            self.alive = alive
        if self._on_alive is not None:
            self._on_alive(alive, time.time_ns())

    def query_status(self, timeout: float = 2.0) -> dict | None:
        """The service's status document, or None (no reply within ``timeout`` / error reply). With a key,
        only a reply whose tag is valid over this query's random nonce is taken; every other reply (a
        forger answering the query, an old reply re-sent) is ignored and counted in ``forged_status``.
        All replies are collected (no consolidation), so a forged reply cannot hide the genuine one."""
        nonce = os.urandom(NONCE_LEN)
        try:
            replies = self.session.get(self.key_status, timeout=timeout, attachment=nonce,
                                       consolidation=zenoh.ConsolidationMode.NONE)
            for reply in replies:
                if reply.ok is None:
                    continue
                data = reply.ok.payload.to_bytes()
                if self._status_verifier is not None:
                    att = reply.ok.attachment
                    verdict = self._status_verifier.verify(self.key_status, data,
                                                           None if att is None else att.to_bytes(), nonce)
                    if verdict != OK:
                        self.forged_status += 1
                        if self._on_rejected is not None:
                            self._on_rejected("status", verdict)
                        continue
                try:
                    doc = json.loads(data)
                except ValueError:
                    return None
                if isinstance(doc, dict):
                    doc["authenticated"] = self.authenticated
                return doc
        except Exception:  # session closing, timeout machinery: the tool keeps running
            return None
        return None

    def auth_counters(self) -> dict:
        """``authenticated`` and the rejected-payload counts (all 0 without a key)."""
        c = self.verifier.counters() if self.verifier is not None else {"forged": 0, "replayed": 0, "stale": 0}
        return {"authenticated": self.authenticated, **c, "forged_status": self.forged_status}

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self.session.close()


def json_line(obj: dict[str, Any]) -> str:
    return json.dumps(json_safe(obj), allow_nan=False, default=str, separators=(",", ":"))
