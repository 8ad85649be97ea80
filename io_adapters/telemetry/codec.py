"""Payload codecs for hoist telemetry.

The ``protobuf`` package is not a dependency of this project, so ``config/hoist_state.proto`` is the
documented schema and the wire format for the high-rate state stream is a fixed little-endian struct
with a version header (153 bytes/sample). The zenoh Encoding names the schema and the layout:
``application/octet-stream;hoist.v1.State/struct-le-1``. Field order and numbering match the .proto.

Layout (little-endian, no padding)::

    magic  2s  b"HS"
    ver    u8  STATE_VERSION (1)
    flags  u8  0 (reserved)
    seq    u64
    t .. I2_meas   17 x f64   (in STATE_FIELDS order)
    interlock_state u8  (0 OK, 1 WARN, 2 TRIP, 3 FAULT; controller.interlock)
    step_us         u32 (controller step execution time, microseconds, saturating)

Events are rare and meant for humans/loggers, so they are JSON:
``{"schema": "hoist.v1.Event", "v": 1, "seq": n, "t": ..., "kind": "...", ...}`` tagged
``application/json;hoist.v1.Event``.
"""
from __future__ import annotations

import json
import math
import struct
from collections.abc import Mapping, Sequence
from typing import Any

import zenoh

STATE_SCHEMA = "hoist.v1.State"
EVENT_SCHEMA = "hoist.v1.Event"
STATE_VERSION = 1
STATE_MAGIC = b"HS"
STATE_FORMAT_TAG = f"{STATE_SCHEMA}/struct-le-{STATE_VERSION}"

FLOAT_FIELDS = ("t", "l", "T1", "T2", "eta", "eta_tilde", "margin", "Fd_nom", "Fd_projected", "Dmin", "Dmax",
                "F1_star", "F2_star", "I1_cmd", "I2_cmd", "I1_meas", "I2_meas")
STATE_FIELDS = ("seq",) + FLOAT_FIELDS + ("interlock_state", "step_us")

_HEADER = struct.Struct("<2sBB")
_BODY = struct.Struct("<Q" + "d" * len(FLOAT_FIELDS) + "BI")
_STATE = struct.Struct("<2sBBQ" + "d" * len(FLOAT_FIELDS) + "BI")
STATE_SIZE = _STATE.size
_U32_MAX = 0xFFFFFFFF


def state_encoding() -> zenoh.Encoding:
    return zenoh.Encoding.APPLICATION_OCTET_STREAM.with_schema(STATE_FORMAT_TAG)


def event_encoding() -> zenoh.Encoding:
    return zenoh.Encoding.APPLICATION_JSON.with_schema(EVENT_SCHEMA)


def _values(sample: Any) -> tuple:
    if isinstance(sample, Mapping):
        try:
            return tuple(sample[f] for f in STATE_FIELDS)
        except KeyError as e:
            raise ValueError(f"telemetry: state sample is missing field {e.args[0]!r}") from None
    if isinstance(sample, Sequence) and not isinstance(sample, (str, bytes)):
        if len(sample) != len(STATE_FIELDS):
            raise ValueError(f"telemetry: state tuple has {len(sample)} values, expected {len(STATE_FIELDS)} "
                             f"in order {STATE_FIELDS}")
        return tuple(sample)
    try:
        return tuple(getattr(sample, f) for f in STATE_FIELDS)
    except AttributeError as e:
        raise ValueError(f"telemetry: state sample has no attribute: {e}") from None


def encode_state(sample: Any) -> bytes:
    """Encode a state sample (mapping, attribute object, or sequence in STATE_FIELDS order)."""
    v = _values(sample)
    seq = int(v[0])
    floats = [float(x) for x in v[1:-2]]
    ilk = int(v[-2])
    if not 0 <= ilk <= 255:
        raise ValueError(f"telemetry: interlock_state = {ilk!r} must fit in u8")
    step_us = v[-1]
    step_us = 0 if step_us is None or (isinstance(step_us, float) and math.isnan(step_us)) else \
        min(max(int(step_us), 0), _U32_MAX)
    return _STATE.pack(STATE_MAGIC, STATE_VERSION, 0, seq, *floats, ilk, step_us)


def decode_state(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Decode a state payload into a dict keyed by STATE_FIELDS. Raises ValueError on bad magic/version/size."""
    if len(data) < _HEADER.size:
        raise ValueError(f"telemetry: state payload too short ({len(data)} bytes)")
    magic, ver, _flags = _HEADER.unpack_from(data)
    if magic != STATE_MAGIC:
        raise ValueError(f"telemetry: bad state magic {magic!r}")
    if ver != STATE_VERSION:
        raise ValueError(f"telemetry: unsupported state version {ver} (this decoder: {STATE_VERSION})")
    if len(data) != STATE_SIZE:
        raise ValueError(f"telemetry: state payload is {len(data)} bytes, expected {STATE_SIZE}")
    return dict(zip(STATE_FIELDS, _BODY.unpack_from(data, _HEADER.size)))


def encode_event(seq: int, t: float, kind: str, fields: Mapping[str, Any] | None = None) -> bytes:
    body = {"schema": EVENT_SCHEMA, "v": 1, "seq": int(seq), "t": float(t), "kind": str(kind)}
    if fields:
        clash = set(fields) & set(body)
        if clash:
            raise ValueError(f"telemetry: event fields {sorted(clash)} clash with reserved keys")
        body.update(fields)
    return json.dumps(body, separators=(",", ":"), allow_nan=False, default=str).encode()


def decode_event(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    ev = json.loads(bytes(data))
    if ev.get("schema") != EVENT_SCHEMA:
        raise ValueError(f"telemetry: not a {EVENT_SCHEMA} payload: schema={ev.get('schema')!r}")
    return ev
