"""Bus-load budget from the DBC cycle times at the configured control rate (classical CAN).

Bits per frame, worst-case bit stuffing (Davis, Burns, Bril, Lukkien 2007), including the 3-bit
interframe space:

    standard 11-bit ID, n data bytes:  47 + 8n + floor((34 + 8n - 1) / 4)
    extended 29-bit ID, n data bytes:  67 + 8n + floor((54 + 8n - 1) / 4)

Frames with CycleMode = ControlPeriod are sent once per control period (1/control_rate_hz); the others
at GenMsgCycleTime; ``cycle_overrides_ms`` replaces either. Load = sum(bits/frame * frames/s) / bitrate.
"""
from __future__ import annotations

from typing import Mapping

from io_adapters.can.codec import FrameCodec, frame_specs, load_dbc

__all__ = ["frame_bits", "budget", "format_table", "DEFAULT_LIMIT_PCT"]

DEFAULT_LIMIT_PCT = 50.0


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case length of one classical CAN data frame with ``dlc`` (0..8) data bytes [bit]."""
    if not (isinstance(dlc, int) and 0 <= dlc <= 8):
        raise ValueError(f"dlc = {dlc!r}: classical CAN carries 0..8 data bytes")
    if extended:
        return 67 + 8 * dlc + (54 + 8 * dlc - 1) // 4
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


def budget(dbc=None, control_rate_hz: float = 500.0, cycle_overrides_ms: Mapping[str, float] | None = None,
           bitrate: int | None = None, limit_pct: float = DEFAULT_LIMIT_PCT) -> dict:
    """Bus-load budget. ``dbc``: a path, a cantools database, a FrameCodec or None (config/hoist.dbc);
    ``bitrate`` defaults to the DBC's Baudrate attribute (1 Mbit/s). Returns a JSON-ready dict:
    {"bitrate", "control_rate_hz", "limit_pct", "frames": [{"name", "id", "dlc", "bits", "cycle_ms",
    "frames_per_s", "bits_per_s", "load_pct"}], "total_frames_per_s", "total_bits_per_s", "load_pct",
    "within_limit"}. Frames in ID (priority) order."""
    if isinstance(dbc, FrameCodec):
        db = dbc.db
        if cycle_overrides_ms is None and control_rate_hz == dbc.control_rate_hz:
            specs = dbc.frames
        else:
            specs = frame_specs(db, control_rate_hz, cycle_overrides_ms)
    else:
        db = load_dbc(dbc) if dbc is None or isinstance(dbc, str) or hasattr(dbc, "__fspath__") else dbc
        specs = frame_specs(db, control_rate_hz, cycle_overrides_ms)
    if bitrate is None:
        a = db.dbc.attributes.get("Baudrate") if db.dbc is not None else None
        bitrate = int(a.value) if a is not None else 1_000_000
    rows = []
    total_bits = 0.0
    total_frames = 0.0
    for f in sorted(specs.values(), key=lambda f: f.frame_id):
        bits = frame_bits(f.dlc, f.extended)
        fps = 1.0 / f.cycle_s
        bps = bits * fps
        total_bits += bps
        total_frames += fps
        rows.append({"name": f.name, "id": f.frame_id, "dlc": f.dlc, "bits": bits, "cycle_ms": f.cycle_s * 1e3,
                     "cycle_mode": f.cycle_mode, "frames_per_s": fps, "bits_per_s": bps,
                     "load_pct": 100.0 * bps / bitrate})
    load = 100.0 * total_bits / bitrate
    return {"bitrate": bitrate, "control_rate_hz": float(control_rate_hz), "limit_pct": limit_pct, "frames": rows,
            "total_frames_per_s": total_frames, "total_bits_per_s": total_bits, "load_pct": load,
            "within_limit": load <= limit_pct}


def format_table(b: dict) -> str:
    """Plain-text table of a budget() result."""
    lines = [f"CAN bus-load budget: {b['bitrate'] / 1e6:g} Mbit/s classical CAN, control rate "
             f"{b['control_rate_hz']:g} Hz, worst-case stuffing",
             f"{'ID':>5}  {'frame':<20} {'DLC':>3} {'bits':>5} {'cycle ms':>9} {'frames/s':>9} {'bit/s':>10} {'load %':>7}"]
    for r in b["frames"]:
        lines.append(f"0x{r['id']:03X}  {r['name']:<20} {r['dlc']:>3} {r['bits']:>5} {r['cycle_ms']:>9.3g} "
                     f"{r['frames_per_s']:>9.1f} {r['bits_per_s']:>10.0f} {r['load_pct']:>7.2f}")
    verdict = "within" if b["within_limit"] else "OVER"
    lines.append(f"{'total':<37} {b['total_frames_per_s']:>19.1f} {b['total_bits_per_s']:>10.0f} "
                 f"{b['load_pct']:>7.2f}  ({verdict} the {b['limit_pct']:g}% limit)")
    return "\n".join(lines)
