"""Reading a CAN log for `hoistctl replay`: every frame of a python-can log file (candump ``.log``,
``.asc``, ``.blf``, ...; ``can.LogReader``), checked against the DBC and sorted into control periods.

Frames whose timestamp falls in period k, i.e. in (t0 + (k-1) T, t0 + k T] with t0 the first frame's
timestamp and T the control period, are delivered before the service's read of period k (a tolerance of
1 % of T absorbs the rounding of the log's timestamps: candump writes microseconds). The service's own
frames (current setpoints, PLC interlock status and heartbeat) are not delivered: they are kept, decoded,
for the comparison with the replayed ones. Unknown and extended IDs are counted and skipped; a known ID
with the wrong DLC, a timestamp that is not finite or goes backwards, or a file python-can cannot read
is a ``ReplayError`` naming the file and the frame number (1-based, in file order). Not RT-safe.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import can

from io_adapters.can.buslog import LOG_SUFFIXES

#: the service's transmitted frames (io_adapters/can/controller_adapters.py): compared, not delivered
SERVICE_TX_FRAMES = ("MRD1_Setpoint", "MRD2_Setpoint", "CTRL_Interlock", "CTRL_Heartbeat", "CTRL_Advisory")
TS_TOLERANCE = 0.01   # fraction of a period
BACKWARDS_S = 1e-3    # a timestamp this much earlier than its predecessor is not the log's clock


class ReplayError(ValueError):
    """A CAN log that cannot be replayed; the message names the file (and the frame number)."""


@dataclass
class LogFrames:
    """The log sorted for the replay: ``rx`` [(period, msg)] in file order, ``logged`` {frame name:
    [(period, values)]} of the service's frames, ``periods`` (number of periods to run), ``t0``."""

    path: str
    t0: float
    periods: int
    frames: int = 0
    rx: list = field(default_factory=list)
    logged: dict = field(default_factory=dict)
    unknown: int = 0
    unknown_ids: dict = field(default_factory=dict)
    error_frames: int = 0


def open_reader(path: str | Path):
    """``can.LogReader`` of an existing file with a known extension; ReplayError otherwise. Not RT-safe."""
    p = Path(path)
    if not p.is_file():
        raise ReplayError(f"{path}: no such CAN log file")
    suffix = p.suffixes[-2] if p.suffix == ".gz" and len(p.suffixes) > 1 else p.suffix
    if suffix.lower() not in LOG_SUFFIXES or suffix.lower() in (".txt",):
        raise ReplayError(f"{path}: unknown CAN log format {p.suffix or '(no extension)'!r} "
                          f"(python-can LogReader reads: {', '.join(s for s in LOG_SUFFIXES if s != '.txt')})")
    try:
        return can.LogReader(str(p))
    except Exception as exc:
        raise ReplayError(f"{path}: cannot open the CAN log: {exc}") from None


def period_of(ts: float, t0: float, period: float) -> int:
    """Index k of the period whose read the frame at ``ts`` precedes (the module docstring). RT-safe."""
    return max(0, math.ceil((ts - t0) / period - TS_TOLERANCE))


def read_log(path: str | Path, codec, period: float) -> LogFrames:
    """Every frame of the log at ``path``, checked and sorted into periods (the module docstring).
    ``codec``: a FrameCodec (its DBC decides which IDs are known). Raises ReplayError. Not RT-safe."""
    reader = open_reader(path)
    tx_ids = {codec.frames[n].frame_id: n for n in SERVICE_TX_FRAMES}
    out = LogFrames(str(path), 0.0, 0, logged={n: [] for n in SERVICE_TX_FRAMES})
    n = 0
    last_ts = None
    try:
        it = iter(reader)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                break
            except Exception as exc:
                raise ReplayError(f"{path}: frame {n + 1}: unreadable ({type(exc).__name__}: {exc})") from None
            n += 1
            ts = float(msg.timestamp)
            if not math.isfinite(ts):
                raise ReplayError(f"{path}: frame {n}: timestamp {ts!r} is not a finite number")
            if last_ts is None:
                out.t0 = ts
            elif ts < last_ts - BACKWARDS_S:
                raise ReplayError(f"{path}: frame {n}: timestamp {ts:.6f} s is before the previous frame's "
                                  f"{last_ts:.6f} s (a log is in time order)")
            last_ts = ts if last_ts is None else max(ts, last_ts)
            k = period_of(ts, out.t0, period)
            if msg.is_error_frame:
                out.error_frames += 1
                out.rx.append((k, msg))
                continue
            spec = None if msg.is_extended_id else codec.by_id.get(msg.arbitration_id)
            if spec is None:
                out.unknown += 1
                key = f"0x{msg.arbitration_id:0{8 if msg.is_extended_id else 3}X}"
                out.unknown_ids[key] = out.unknown_ids.get(key, 0) + 1
                continue
            if not msg.is_remote_frame and (msg.dlc != spec.dlc or len(msg.data) != spec.dlc):
                raise ReplayError(f"{path}: frame {n}: {spec.name} (ID 0x{msg.arbitration_id:03X}) has DLC "
                                  f"{msg.dlc} ({len(msg.data)} data bytes), the DBC allows {spec.dlc}")
            name = tx_ids.get(msg.arbitration_id)
            if name is None:
                out.rx.append((k, msg))
                continue
            try:
                values = spec.message.decode(bytes(msg.data), decode_choices=False)
            except Exception as exc:
                raise ReplayError(f"{path}: frame {n}: {name} does not decode: {exc}") from None
            out.logged[name].append((k, values))
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    out.frames = n
    declared = getattr(reader, "file_size", None)   # BLF: the header's file size (the reader stops silently)
    size = Path(path).stat().st_size
    if isinstance(declared, int) and declared > size:
        raise ReplayError(f"{path}: truncated: {size} of the {declared} bytes its header declares; unreadable after "
                          f"frame {n}")
    if not out.rx:
        raise ReplayError(f"{path}: no sensor frames of the DBC to replay ({n} frames read, {out.unknown} with "
                          f"unknown IDs)")
    out.periods = max(k for k, _ in out.rx) + 1
    return out
