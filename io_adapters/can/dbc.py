"""The bus contract as the codec sees it: config/hoist.dbc parsed by cantools (``load_dbc``) and, per
frame, its effective cycle time, E2E layout and data signals (``frame_specs`` -> ``FrameSpec`` /
``SignalSpec``). Not RT-safe (parsing and validation, once, when a codec is built).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import cantools

__all__ = ["DEFAULT_DBC_PATH", "load_dbc", "SignalSpec", "FrameSpec", "frame_specs", "CONTROL_PERIOD", "FIXED"]

DEFAULT_DBC_PATH = Path(__file__).resolve().parents[2] / "config" / "hoist.dbc"

FIXED = "Fixed"
CONTROL_PERIOD = "ControlPeriod"

def load_dbc(path: str | Path | None = None):
    """Parse a DBC file (default config/hoist.dbc) with cantools (strict). Not RT-safe."""
    p = Path(path) if path is not None else DEFAULT_DBC_PATH
    return cantools.database.load_file(str(p), database_format="dbc", strict=True)


@dataclass(frozen=True)
class SignalSpec:
    """One data signal of a frame (CRC and Counter are not data signals)."""

    name: str
    key: str            # "Frame.Signal", the SignalTable key
    unit: str
    minimum: float
    maximum: float
    scale: float
    offset: float
    bits: int
    signed: bool
    is_float: bool
    choices: frozenset | None
    comment: str

    @property
    def allowed(self) -> str:
        if self.choices is not None:
            return "{" + ", ".join(str(c) for c in sorted(self.choices)) + "}"
        u = f" {self.unit}" if self.unit else ""
        return f"[{self.minimum:g}, {self.maximum:g}]{u}"


@dataclass
class FrameSpec:
    """A DBC frame with its effective cycle time and E2E layout."""

    name: str
    frame_id: int
    dlc: int
    extended: bool
    message: object = field(repr=False)      # cantools Message
    cycle_ms_dbc: float                      # GenMsgCycleTime
    cycle_mode: str                          # FIXED | CONTROL_PERIOD
    cycle_s: float                           # effective cycle at the configured loop rate / overrides
    data_id: int | None                      # E2E Data ID (None: not protected)
    crc_index: int                           # byte index of the CRC (E2E frames), else -1
    signals: tuple                           # data SignalSpecs (DBC order)
    senders: tuple
    receivers: tuple
    comment: str

    @property
    def protected(self) -> bool:
        return self.data_id is not None

    def periods(self, control_rate_hz: float) -> int:
        """Send this frame every n-th control period (n >= 1) at control_rate_hz."""
        return max(1, int(round(self.cycle_s * control_rate_hz)))


def _attr(msg, name, default=None):
    a = msg.dbc.attributes.get(name) if msg.dbc is not None else None
    return default if a is None else a.value


def _enum_attr(db, msg, name, default):
    """Value of an ENUM message attribute as its label (cantools gives the index)."""
    value = _attr(msg, name, None)
    if value is None:
        d = db.dbc.attribute_definitions.get(name)
        return default if d is None or d.default_value is None else d.default_value
    d = db.dbc.attribute_definitions.get(name)
    if d is not None and d.choices and isinstance(value, int) and 0 <= value < len(d.choices):
        return d.choices[value]
    return value


def frame_specs(db, control_rate_hz: float = 500.0, cycle_overrides_ms: Mapping[str, float] | None = None) -> dict:
    """FrameSpec per frame name. Effective cycle: override [ms] if given, else 1/control_rate_hz for
    CycleMode = ControlPeriod frames, else GenMsgCycleTime. Raises ValueError on a layout the codec cannot
    protect or a frame without a positive cycle. Not RT-safe."""
    if not (isinstance(control_rate_hz, (int, float)) and math.isfinite(control_rate_hz) and control_rate_hz > 0):
        raise ValueError(f"control_rate_hz = {control_rate_hz!r}: must be finite and > 0")
    overrides = dict(cycle_overrides_ms or {})
    names = {m.name for m in db.messages}
    for k, v in overrides.items():
        if k not in names:
            raise ValueError(f"cycle override for unknown frame {k!r} (frames: {', '.join(sorted(names))})")
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"cycle override {k} = {v!r} ms: must be finite and > 0")
    out = {}
    for m in db.messages:
        mode = _enum_attr(db, m, "CycleMode", FIXED)
        cyc = m.cycle_time or 0
        if m.name in overrides:
            cycle_ms = float(overrides[m.name])
        elif mode == CONTROL_PERIOD:
            cycle_ms = 1000.0 / float(control_rate_hz)
        else:
            cycle_ms = float(cyc)
        if not cycle_ms > 0:
            raise ValueError(f"frame {m.name}: no cycle time (GenMsgCycleTime) and no override")
        profile = _enum_attr(db, m, "E2EProfile", "None")
        data_id = None
        crc_index = -1
        sigs = []
        for s in m.signals:
            if profile == "P01" and s.name in ("CRC", "Counter"):
                continue
            choices = frozenset(int(k) for k in s.choices) if s.choices else None
            lo = -math.inf if s.minimum is None else float(s.minimum)
            hi = math.inf if s.maximum is None else float(s.maximum)
            sigs.append(SignalSpec(s.name, f"{m.name}.{s.name}", s.unit or "", lo, hi, float(s.scale), float(s.offset),
                                   int(s.length), bool(s.is_signed), bool(s.is_float), choices, s.comment or ""))
        if profile == "P01":
            data_id = int(_attr(m, "E2EDataID", 0))
            crc = m.get_signal_by_name("CRC")
            ctr = m.get_signal_by_name("Counter")
            if not (crc.length == 8 and crc.start % 8 == 0 and crc.byte_order == "little_endian"):
                raise ValueError(f"frame {m.name}: CRC must be a byte-aligned 8-bit little-endian signal")
            if not (ctr.length == 4 and not ctr.is_signed):
                raise ValueError(f"frame {m.name}: Counter must be a 4-bit unsigned signal")
            if not 0 < data_id <= 0xFFFF:
                raise ValueError(f"frame {m.name}: E2EDataID = {data_id} must be in [1, 65535]")
            crc_index = crc.start // 8
        out[m.name] = FrameSpec(m.name, m.frame_id, m.length, bool(m.is_extended_frame), m, float(cyc), mode,
                                cycle_ms / 1000.0, data_id, crc_index, tuple(sigs), tuple(m.senders or ()),
                                tuple(sorted(m.receivers or ())), m.comment or "")
    return out
