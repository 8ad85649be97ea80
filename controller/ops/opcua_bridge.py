"""From telemetry to OPC UA values: the latest-sample holder the Zenoh callbacks fill, and the function
that turns one snapshot of it into (value, status code) per variable. No asyncua session, no network:
``controller/ops/opcua_server.py`` writes what ``values`` returns. Not RT-safe (tool).

Zenoh callbacks only store a reference to the newest decoded sample under a lock (latest wins: SCADA
reads at a far lower rate than 500 Hz, and a slow OPC UA client can never back-pressure telemetry).

Status codes (docs/opcua.md "When the service goes away"):
* state values: BadWaitingForInitialData before the first sample; BadNoCommunication while the service's
  liveliness token is absent (the last value is kept); UncertainLastUsableValue when the service is alive
  but the newest sample is older than ``stale_s``; Good otherwise.
* status values: the same, with the status query's age against ``status_stale_s``; a field the service
  reports as null is Uncertain.
* the server's own variables (Service/Alive, SampleAgeS, sample counters): always Good.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from asyncua import ua

from controller.ops.opcua_nodes import BOOL, DOUBLE, INT32, INT64, STRING, UINT64, VARIABLES, Var
from controller.ops.telemetry_client import SeqTracker
from controller.safety.interlock import REASON_NAMES, STATE_NAMES

GOOD = ua.StatusCodes.Good
UNCERTAIN = ua.StatusCodes.Uncertain
LAST_USABLE = ua.StatusCodes.UncertainLastUsableValue
NO_COMMUNICATION = ua.StatusCodes.BadNoCommunication
WAITING = ua.StatusCodes.BadWaitingForInitialData


@dataclass
class Snapshot:
    """A consistent copy of the bridge, taken under its lock."""

    state: dict | None
    state_rx_ns: int
    alive: bool
    status: dict | None
    status_rx_ns: int
    event: dict | None
    event_json: str
    counters: dict = field(default_factory=dict)


class TelemetryBridge:
    """Holds the newest state sample, event and status document. ``on_state`` / ``on_event`` /
    ``on_alive`` are TelemetryClient callbacks (Zenoh threads); ``set_status`` is called by the status
    poller; ``snapshot`` by the OPC UA updater."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state: dict | None = None
        self._state_rx = 0
        self._alive = False
        self._status: dict | None = None
        self._status_rx = 0
        self._event: dict | None = None
        self._event_json = ""
        self.events_received = 0
        self.bad_payloads = 0
        self.seq = SeqTracker()
        self.alive_changed = threading.Event()   # wakes the status poller: a new service run is queried at once

    def on_state(self, st: dict, data: bytes, rx_ns: int) -> None:
        """TelemetryClient state callback (Zenoh thread): keep the newest sample. Not RT-safe."""
        with self._lock:
            self._state, self._state_rx = st, rx_ns
            self.seq.add(int(st["seq"]))

    def on_event(self, ev: dict, data: bytes, rx_ns: int) -> None:
        """TelemetryClient event callback (Zenoh thread): keep the last event. Not RT-safe."""
        text = bytes(data).decode("utf-8", "replace")
        with self._lock:
            self._event, self._event_json = ev, text
            self.events_received += 1

    def on_alive(self, alive: bool, rx_ns: int) -> None:
        """TelemetryClient liveliness callback (Zenoh thread). Not RT-safe."""
        with self._lock:
            self._alive = alive
            if not alive:
                self._status = None   # a new service run answers its own status
        self.alive_changed.set()

    def on_bad(self, kind: str, text: str) -> None:
        """TelemetryClient callback for an undecodable payload: count it. Not RT-safe."""
        with self._lock:
            self.bad_payloads += 1

    def set_status(self, doc: dict | None, rx_ns: int) -> None:
        """Store a status reply (poller thread); None (no reply) keeps the previous one. Not RT-safe."""
        if doc is None:
            return
        with self._lock:
            self._status, self._status_rx = doc, rx_ns

    @property
    def alive(self) -> bool:
        """The service's liveliness token is present. Not RT-safe."""
        with self._lock:
            return self._alive

    def snapshot(self) -> Snapshot:
        """A consistent copy for the updater. Not RT-safe."""
        with self._lock:
            return Snapshot(self._state, self._state_rx, self._alive, self._status, self._status_rx, self._event,
                            self._event_json, {"received": self.seq.received, "lost": self.seq.lost,
                                               "restarts": self.seq.restarts, "events_received": self.events_received,
                                               "bad_payloads": self.bad_payloads})


def state_quality(snap: Snapshot, now_ns: int, stale_s: float) -> int:
    """Status code of the state values for ``snap`` at ``now_ns``. Not RT-safe."""
    if snap.state is None:
        return WAITING
    if not snap.alive:
        return NO_COMMUNICATION
    if now_ns - snap.state_rx_ns > stale_s * 1e9:
        return LAST_USABLE
    return GOOD


def status_quality(snap: Snapshot, now_ns: int, stale_s: float) -> int:
    """Status code of the status values for ``snap`` at ``now_ns``. Not RT-safe."""
    if not snap.alive:
        return NO_COMMUNICATION
    if snap.status is None:
        return WAITING
    if now_ns - snap.status_rx_ns > stale_s * 1e9:
        return LAST_USABLE
    return GOOD


def _dig(doc: dict | None, dotted: str) -> Any:
    cur: Any = doc
    for part in dotted.split("."):
        if not isinstance(cur, dict):
            return None
        cur = cur.get(part)
    return cur


def _name(names: tuple, code: Any) -> str:
    return names[code] if isinstance(code, int) and 0 <= code < len(names) else f"UNKNOWN({code})"


def convert(var: Var, raw: Any) -> tuple[Any, bool]:
    """(value of the variable's type, True if ``raw`` was usable). None/NaN/wrong types give the type's
    initial value and False. Not RT-safe."""
    try:
        if raw is None:
            raise TypeError
        if var.dtype == DOUBLE:
            return float(raw), True
        if var.dtype == UINT64:
            return max(0, int(raw)), True
        if var.dtype in (INT64, INT32):
            return int(raw), True
        if var.dtype == BOOL:
            return bool(raw), True
        if var.dtype == STRING:
            return str(raw), True
    except (TypeError, ValueError, OverflowError):
        pass
    return var.initial, False


def _state_raw(st: dict, name: str) -> Any:
    if name == "interlock_state_name":
        return _name(STATE_NAMES, st.get("interlock_state"))
    if name == "interlock_reason_name":
        return _name(REASON_NAMES, st.get("interlock_reason"))
    return st.get(name)


def values(snap: Snapshot, now_ns: int, stale_s: float, status_stale_s: float,
           variables: tuple[Var, ...] = VARIABLES) -> dict[str, tuple[Any, int, int]]:
    """(value, status code, source timestamp ns) per variable path for one snapshot. Not RT-safe."""
    sq = state_quality(snap, now_ns, stale_s)
    tq = status_quality(snap, now_ns, status_stale_s)
    out: dict[str, tuple[Any, int, int]] = {}
    for var in variables:
        kind, _, name = var.source.partition(":")
        if kind == "state":
            raw, quality, ts = (None, sq, now_ns) if snap.state is None else (_state_raw(snap.state, name), sq,
                                                                               snap.state_rx_ns)
        elif kind == "status":
            raw, quality, ts = _dig(snap.status, name), tq, snap.status_rx_ns or now_ns
        elif kind == "event":
            raw = None if snap.event is None else (snap.event_json if name == "json" else snap.event.get(name))
            quality, ts = (WAITING if snap.event is None else GOOD), now_ns
        else:   # bridge: the server's own knowledge, always Good
            if name == "alive":
                raw = snap.alive
            elif name == "age_s":
                raw = (now_ns - snap.state_rx_ns) / 1e9 if snap.state is not None else math.inf
            else:
                raw = snap.counters[name]
            quality, ts = GOOD, now_ns
        value, usable = convert(var, raw)
        if not usable and quality == GOOD:
            quality = UNCERTAIN
        out[var.path] = (value, quality, ts)
    return out


def now_ns() -> int:
    """Wall-clock time [ns] (SourceTimestamps are wall-clock). Not RT-safe."""
    return time.time_ns()
