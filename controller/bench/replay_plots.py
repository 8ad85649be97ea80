"""`hoistctl replay --out DIR`: the five figures of `hoistctl plot` for a replay.

The replayed per-period samples are written as the service's telemetry state records into
``DIR/replay.mcap`` (the layout of `hoistctl record`: controller/ops/recorder.py; log time = the CAN
log's clock), and that recording is drawn by controller/ops/plot_recording.py, so the figures are the
live ones exactly (eta, tensions, currents, forces, interlock). A replay has no event log and no
liveliness channel: no event markers and no "service gone" shading. Not RT-safe.
"""
from __future__ import annotations

from pathlib import Path

from io_adapters.telemetry.codec import STATE_FIELDS, encode_state
from io_adapters.telemetry.schema import STATE_MESSAGE, file_descriptor_set

from controller.bench.replay import COLS


def write_replay_mcap(doc: dict, cfg, path: Path) -> int:
    """The replay's samples (``doc["rows"]``) as hoist.v1.State messages in an MCAP file; returns the count.
    Not RT-safe."""
    from mcap.writer import Writer

    rows, t0 = doc["rows"], doc["log"]["t0"]
    col = {c: i for i, c in enumerate(COLS)}
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="hoistctl-replay")
        sid = w.register_schema(STATE_MESSAGE, "protobuf", file_descriptor_set())
        ch = w.register_channel("replay/telemetry/state", "protobuf", sid)
        meta = {"source": f"hoistctl replay {doc['log']['path']}", "config_hash": cfg.hash}
        if t0 > 1e9:   # an epoch timestamp (SocketCAN, BLF); a demo's log starts at 0 s
            meta["started_unix_s"] = str(t0)
        w.add_metadata("hoist", meta)
        for seq, r in enumerate(rows):
            rec = {n: 0 for n in STATE_FIELDS}
            for n in STATE_FIELDS:
                if n in col:
                    v = r[col[n]]
                    rec[n] = (int(v) if n in ("interlock_state", "interlock_reason") else float(v)) if v == v else 0.0
            rec["seq"], rec["cycle"] = seq, seq
            t_ns = max(0, int(round((t0 + r[col["t"]]) * 1e9)))
            w.add_message(ch, log_time=t_ns, data=encode_state(rec), publish_time=t_ns, sequence=seq & 0xFFFFFFFF)
        w.finish()
    return len(rows)


def plot_replay(doc: dict, cfg, out_dir) -> dict:
    """Write DIR/replay.mcap and the PNGs of `hoistctl plot` for it; returns plot_recording's summary
    with "mcap". Not RT-safe."""
    from controller.ops.plot_recording import plot_recording

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mcap = out / "replay.mcap"
    write_replay_mcap(doc, cfg, mcap)
    res = plot_recording(mcap, out)
    res["mcap"] = str(mcap)
    return res
