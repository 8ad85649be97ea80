#!/usr/bin/env python3
"""Feed random and mutated CAN frames through the controller's decoders (FrameCodec.decode) and report
that no exception escapes, with the rejection counts by reason.

Frames: --frames in total (default 100,000), half random (random ID among ours or any 11-bit ID,
random DLC 0..8, random bytes), half valid frames of every type with one mutation (bit flip, byte
change, DLC change, counter repeat/skip, CRC change, ID change). Prints one JSON object
{"frames", "exceptions", "accepted", "rejected", "by_reason", "per_s"}. Seeded (--seed).
"""
from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import can  # noqa: E402

from io_adapters.can import FrameCodec  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    tx = FrameCodec()
    rx = FrameCodec()
    names = sorted(tx.frames)
    ids = [tx.frames[n].frame_id for n in names]
    valid = {}
    for n in names:
        vals = {s.name: s.minimum for s in tx.frames[n].signals if s.name not in ("CRC", "Counter")}
        valid[n] = vals
    exceptions = accepted = fed = 0
    t0 = time.perf_counter()
    for k in range(args.frames):
        if k % 2 == 0:
            fid = rng.choice(ids) if rng.random() < 0.8 else rng.randrange(0x800)
            dlc = rng.randrange(9)
            msg = can.Message(arbitration_id=fid, is_extended_id=False, dlc=dlc,
                              data=bytes(rng.randrange(256) for _ in range(dlc)), timestamp=k * 1e-4)
        else:
            n = rng.choice(names)
            m = tx.encode(n, valid[n], timestamp=k * 1e-4)
            if m is None:
                raise SystemExit(f"encode of a valid {n} frame failed: {tx.last_tx_reject}")
            data = bytearray(m.data)
            kind = rng.randrange(5)
            if kind == 0 and data:
                i = rng.randrange(len(data))
                data[i] ^= 1 << rng.randrange(8)
            elif kind == 1 and data:
                data[rng.randrange(len(data))] = rng.randrange(256)
            elif kind == 2:
                data = data[:rng.randrange(len(data) + 1)] if rng.random() < 0.5 else data + b"\x00"
            elif kind == 3:
                m = tx.encode(n, valid[n], counter=rng.randrange(16), timestamp=k * 1e-4) or m
                data = bytearray(m.data)
            msg = can.Message(arbitration_id=m.arbitration_id if kind != 4 else rng.randrange(0x800),
                              is_extended_id=False, dlc=min(len(data), 8), data=bytes(data[:8]), timestamp=k * 1e-4)
        fed += 1
        try:
            if rx.decode(msg) is not None:
                accepted += 1
        except Exception:  # noqa: BLE001 - the point of the benchmark
            exceptions += 1
    wall = time.perf_counter() - t0
    out = {"frames": fed, "exceptions": exceptions, "accepted": accepted, "rejected": rx.rejected,
           "by_reason": {r: c for r, c in rx.rejects.items() if c}, "per_s": args.frames / wall, "seed": args.seed}
    print(json.dumps(out))
    return 0 if exceptions == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
