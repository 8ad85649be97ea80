"""TelemetryPublisher: decimated state stream, reliable events, JSON status queryable, liveliness token.

Threading model: the control loop calls ``submit(state)`` / ``event(kind, t, **fields)``; both only
touch a preallocated ``Slot`` and never wait on the network. One daemon thread ("telemetry-pub")
drains events first, then state samples, encodes them and calls ``zenoh`` ``put``.
"""
from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable, Mapping
from typing import Any

import zenoh

from io_adapters.telemetry.codec import (EVENT_SCHEMA, STATE_FORMAT_TAG, STATE_SCHEMA, STATUS_SCHEMA, StateEncoder, encode_event,
                    event_encoding, state_encoding)
from io_adapters.telemetry.auth import NONCE_LEN, Signer
from io_adapters.telemetry.slot import Slot

KEY_VERSION = "@v1"
_CHUNK_RE = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def key_prefix(site: str, unit: str) -> str:
    """``hoist/@v1/<site>/<unit>/telemetry``; site/unit must be plain chunks ([A-Za-z0-9_-]{1,64})."""
    for name, v in (("site", site), ("unit", unit)):
        if not isinstance(v, str) or not _CHUNK_RE.match(v):
            raise ValueError(f"telemetry: {name} = {v!r} must match [A-Za-z0-9_-]{{1,64}} "
                             "(no '/', wildcards, '$', '@' or spaces)")
    return f"hoist/{KEY_VERSION}/{site}/{unit}/telemetry"


class _SharedEventSlot(Slot):
    """Slot whose wake-up Event is shared with another slot (one consumer waits on both)."""

    __slots__ = ()

    def __init__(self, capacity: int, ready: threading.Event, notify: bool = True) -> None:
        super().__init__(capacity, notify)
        self._ready = ready


class TelemetryPublisher:
    def __init__(self, site: str, unit: str, zenoh_cfg: zenoh.Config, decimate: int = 1, *,
                 status_fn: Callable[[], Mapping[str, Any]] | None = None, capacity: int = 64,
                 event_capacity: int = 256, join_timeout_s: float = 5.0, poll_s: float = 0.002,
                 auth_key: bytes | None = None) -> None:
        """``auth_key``: the site key (io_adapters/telemetry/auth.py load_key); with it every sample, event
        and status reply carries an HMAC-SHA256 attachment, computed on the publisher thread (None: open,
        readers mark the data unauthenticated). ``poll_s``: the publisher thread looks for state samples every ``poll_s`` instead of being
        woken per sample (a per-sample wake-up costs the control loop a context switch on a loaded
        machine: bench_telemetry.py); events still wake it at once. Not RT-safe."""
        if not (isinstance(poll_s, (int, float)) and 0 < poll_s <= 1):
            raise ValueError(f"telemetry: poll_s = {poll_s!r} must be in (0, 1] s")
        if not isinstance(decimate, int) or decimate < 1:
            raise ValueError(f"telemetry: decimate = {decimate!r} must be an int >= 1")
        if not isinstance(zenoh_cfg, zenoh.Config):
            raise TypeError("telemetry: zenoh_cfg must be a zenoh.Config (build it with zenoh_config())")
        prefix = key_prefix(site, unit)
        self.site, self.unit, self.decimate = site, unit, decimate
        self.key_state = f"{prefix}/state"
        self.key_events = f"{prefix}/events"
        self.key_status = f"{prefix}/status"
        self.key_alive = f"{prefix}/alive"
        self._status_fn = status_fn
        self._join_timeout_s = join_timeout_s

        self._wake = threading.Event()
        self.slot = _SharedEventSlot(capacity, self._wake, notify=False)   # polled: see poll_s
        self._poll_s = float(poll_s)
        self._events = _SharedEventSlot(event_capacity, self._wake)
        self._stop = threading.Event()
        self._closed = False
        self._close_lock = threading.Lock()

        self.submitted = 0
        self.decimated = 0
        self.published = 0
        self.events_published = 0
        self.put_errors = 0
        self._n = 0
        self._event_seq = 0
        self._encoder = StateEncoder()   # used only on the publisher thread
        self._signer = Signer(auth_key) if auth_key is not None else None

        self.session = zenoh.open(zenoh_cfg)
        try:
            self._state_pub = self.session.declare_publisher(
                self.key_state, encoding=state_encoding(), congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA)
            self._event_pub = self.session.declare_publisher(
                self.key_events, encoding=event_encoding(), congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.DATA_HIGH, reliability=zenoh.Reliability.RELIABLE)
            self._queryable = self.session.declare_queryable(self.key_status, self._on_status_query)
            self._token = self.session.liveliness().declare_token(self.key_alive)
        except BaseException:
            self.session.close()
            raise
        self._thread = threading.Thread(target=self._run, name="telemetry-pub", daemon=True)
        self._thread.start()

    # ---- control-loop side (never waits on the network) -------------------------------------------
    def submit(self, sample: Any) -> bool:
        """Offer a state sample. Returns False only if it was dropped because the slot was full
        (decimated-away samples return True and are counted in ``decimated``). RT-safe: never waits on
        the network; the publisher thread encodes the sample later, so the caller must not modify it
        until it has been consumed (see controller/service/telemetry_tap.py for a record ring)."""
        self.submitted += 1
        n = self._n
        self._n = n + 1
        if n % self.decimate:
            self.decimated += 1
            return True
        return self.slot.try_put(sample)

    def event(self, kind: str, t: float, **fields: Any) -> bool:
        """Queue an event for the reliable events channel. False if the event ring was full. RT-safe
        apart from the ``fields`` dict the caller builds (events are rare)."""
        self._event_seq += 1
        return self._events.try_put((self._event_seq, t, kind, fields))

    # ---- counters / status ------------------------------------------------------------------------
    @property
    def dropped_slot(self) -> int:
        return self.slot.dropped

    @property
    def dropped_events(self) -> int:
        return self._events.dropped

    def counters(self) -> dict[str, int]:
        return {"submitted": self.submitted, "decimated": self.decimated, "published": self.published,
                "dropped_slot": self.dropped_slot, "put_errors": self.put_errors,
                "events_published": self.events_published, "dropped_events": self.dropped_events}

    def status(self) -> dict[str, Any]:
        st: dict[str, Any] = {"schema": STATUS_SCHEMA, "site": self.site, "unit": self.unit,
                              "state_format": STATE_FORMAT_TAG, "state_schema": STATE_SCHEMA,
                              "event_schema": EVENT_SCHEMA,
                              "decimate": self.decimate, "counters": self.counters(),
                              "authenticated": self._signer is not None}
        if self._status_fn is not None:
            st["app"] = dict(self._status_fn())
        return st

    def _on_status_query(self, query: zenoh.Query) -> None:
        try:
            body = json.dumps(self.status(), allow_nan=False, default=str)
        except Exception as e:  # status_fn failed: tell the caller instead of hanging its get()
            query.reply_err(json.dumps({"error": f"{type(e).__name__}: {e}"}), encoding=zenoh.Encoding.APPLICATION_JSON)
            return
        att = None
        if self._signer is not None:
            # the reply is bound to the reader's nonce: an old reply cannot answer a new query
            nonce = query.attachment.to_bytes()[:NONCE_LEN] if query.attachment is not None else b""
            att = self._signer.sign(self.key_status, body.encode(), nonce)
        query.reply(self.key_status, body, encoding=zenoh.Encoding.APPLICATION_JSON.with_schema(STATUS_SCHEMA),
                    attachment=att)

    def wait_for_subscriber(self, timeout: float, channel: str = "state") -> bool:
        """Block (caller side, never the control loop) until a subscriber matches the ``channel``
        ("state" or "events") key expression. Returns False on timeout."""
        pubs = {"state": self._state_pub, "events": self._event_pub}
        if channel not in pubs:
            raise ValueError(f"telemetry: channel = {channel!r} must be 'state' or 'events'")
        zpub = pubs[channel]
        ev = threading.Event()
        listener = zpub.declare_matching_listener(lambda st: ev.set() if st.matching else None)
        try:
            if zpub.matching_status.matching:
                return True
            return ev.wait(timeout)
        finally:
            listener.undeclare()

    # ---- publisher thread -------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            ev = self._events.take()
            if ev is not None:
                self._put_event(ev)
                continue
            sample = self.slot.take()
            if sample is not None:
                self._put_state(sample)
                continue
            if self._stop.is_set():
                return
            self._wake.wait(self._poll_s)

    def _put_state(self, sample: Any) -> None:
        try:
            data = self._encoder.encode(sample)
            signer = self._signer
            self._state_pub.put(data, attachment=None if signer is None else signer.sign(self.key_state, data))
            self.published += 1
        except Exception:
            self.put_errors += 1

    def _put_event(self, ev: tuple) -> None:
        seq, t, kind, fields = ev
        try:
            data = encode_event(seq, t, kind, fields)
            signer = self._signer
            self._event_pub.put(data, attachment=None if signer is None else signer.sign(self.key_events, data))
            self.events_published += 1
        except Exception:
            self.put_errors += 1

    # ---- shutdown ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Drain queued samples/events, join the thread, undeclare everything, close the session. Idempotent."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        self._wake.set()
        self._thread.join(self._join_timeout_s)
        for ent in (self._token, self._queryable, self._event_pub, self._state_pub):
            try:
                ent.undeclare()
            except Exception:
                pass
        self.session.close()

    def __enter__(self) -> "TelemetryPublisher":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
