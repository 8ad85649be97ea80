"""Payload codecs for hoist telemetry.

State: protobuf ``hoist.v1.State`` (config/hoist_state.proto; descriptor in schema.py), Encoding
``application/protobuf;hoist.v1.State``. Protobuf was chosen over a fixed struct because the schema has
to evolve (new fields keep old subscribers and recordings readable) and because Foxglove and other
tools decode it from the schema embedded in an MCAP file (docs/telemetry.md: Payload schema).

Events are rare and meant for humans/loggers, so they are JSON:
``{"schema": "hoist.v1.Event", "v": 1, "seq": n, "t": ..., "kind": "...", ...}`` tagged
``application/json;hoist.v1.Event``.

Encoding runs on the publisher thread, never in the control loop (not RT-safe: allocates).
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import zenoh

from io_adapters.telemetry.schema import STATE_FIELD_SPECS, State
from io_adapters.states import InterlockState

STATE_SCHEMA = "hoist.v1.State"
EVENT_SCHEMA = "hoist.v1.Event"
STATUS_SCHEMA = "hoist.v1.Status"
STATE_FORMAT_TAG = f"protobuf;{STATE_SCHEMA}"   # what the status reply says the state stream is

STATE_FIELDS: tuple[str, ...] = tuple(name for name, _, _ in STATE_FIELD_SPECS)
FIELD_INDEX = {name: i for i, name in enumerate(STATE_FIELDS)}
_INT_FIELDS = frozenset(n for n, _, t in STATE_FIELD_SPECS if t != "double")
_U32_MAX = 0xFFFFFFFF
_U64_MAX = 0xFFFFFFFFFFFFFFFF
_I64_MIN, _I64_MAX = -(1 << 63), (1 << 63) - 1
_RANGES = {n: ((0, _U32_MAX) if t == "uint32" else (_I64_MIN, _I64_MAX) if t == "int64" else (0, _U64_MAX))
           for n, _, t in STATE_FIELD_SPECS if t in ("uint32", "uint64", "int64")}
# the interlock state is the closed wire enum; reasons are an open set of codes (a newer controller may
# send one this decoder does not name yet)
_ENUM_RANGES = {"interlock_state": (min(InterlockState), max(InterlockState)), "interlock_reason": (0, _U32_MAX)}


def state_encoding() -> zenoh.Encoding:
    return zenoh.Encoding.APPLICATION_PROTOBUF.with_schema(STATE_SCHEMA)


def event_encoding() -> zenoh.Encoding:
    return zenoh.Encoding.APPLICATION_JSON.with_schema(EVENT_SCHEMA)


def new_record() -> list:
    """A state record: a list in STATE_FIELDS order (what the control loop fills in place)."""
    return [0 if n in _INT_FIELDS else 0.0 for n in STATE_FIELDS]


def _values(sample: Any) -> Sequence:
    if isinstance(sample, Mapping):
        try:
            return [sample[f] for f in STATE_FIELDS]
        except KeyError as e:
            raise ValueError(f"telemetry: state sample is missing field {e.args[0]!r}") from None
    if isinstance(sample, Sequence) and not isinstance(sample, (str, bytes)):
        if len(sample) != len(STATE_FIELDS):
            raise ValueError(f"telemetry: state record has {len(sample)} values, expected {len(STATE_FIELDS)} "
                             f"in order {STATE_FIELDS}")
        return sample
    try:
        return [getattr(sample, f) for f in STATE_FIELDS]
    except AttributeError as e:
        raise ValueError(f"telemetry: state sample has no attribute: {e}") from None


class StateEncoder:
    """Reusable encoder (one per publisher thread: keeps one State message). Not RT-safe."""

    def __init__(self) -> None:
        self._msg = State()

    def encode(self, sample: Any) -> bytes:
        v = _values(sample)
        msg = self._msg
        for i, name in enumerate(STATE_FIELDS):
            x = v[i]
            if name in _INT_FIELDS:
                if x is None or (isinstance(x, float) and not math.isfinite(x)):
                    x = 0
                x = int(x)
                rng = _RANGES.get(name)
                if rng is not None:      # saturate counters/timings rather than fail the sample
                    x = min(max(x, rng[0]), rng[1])
                else:
                    lo, hi = _ENUM_RANGES[name]
                    if not lo <= x <= hi:
                        raise ValueError(f"telemetry: {name} = {x!r} outside {lo}..{hi}")
            else:
                x = float(x)
            setattr(msg, name, x)
        return msg.SerializeToString()


def encode_state(sample: Any) -> bytes:
    """Encode a state sample (mapping, attribute object, or sequence in STATE_FIELDS order)."""
    return StateEncoder().encode(sample)


def decode_state(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Decode a ``hoist.v1.State`` payload into a dict keyed by STATE_FIELDS (absent fields = 0, as
    proto3 defines). Raises ValueError on a payload that is not a State message."""
    try:
        msg = State.FromString(bytes(data))
    except Exception as exc:  # google.protobuf.message.DecodeError
        raise ValueError(f"telemetry: not a {STATE_SCHEMA} payload ({len(data)} bytes): {exc}") from None
    return {name: getattr(msg, name) for name in STATE_FIELDS}


def json_safe(v: Any) -> Any:
    """JSON-safe copy of a document (NaN/inf -> None; keys as strings; tuples as lists): the events and
    status replies go out with ``allow_nan=False``. Not RT-safe (allocates)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    return v


def encode_event(seq: int, t: float, kind: str, fields: Mapping[str, Any] | None = None) -> bytes:
    body = {"schema": EVENT_SCHEMA, "v": 1, "seq": int(seq), "t": float(t), "kind": str(kind)}
    if fields:
        clash = set(fields) & set(body)
        if clash:
            raise ValueError(f"telemetry: event fields {sorted(clash)} clash with reserved keys")
        body.update(fields)
    return json.dumps(body, separators=(",", ":"), allow_nan=False, default=str).encode()


def decode_event(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    try:
        ev = json.loads(bytes(data))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"telemetry: event payload is not JSON: {exc}") from None
    if not isinstance(ev, dict) or ev.get("schema") != EVENT_SCHEMA:
        raise ValueError(f"telemetry: not a {EVENT_SCHEMA} payload: "
                         f"schema={ev.get('schema') if isinstance(ev, dict) else None!r}")
    return ev
