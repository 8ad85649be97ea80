#!/usr/bin/env python3
"""CAN codec cost per frame and per control period, this tree against a baseline revision side by side.

The baseline is io_adapters/can/*.py as of ``--baseline`` (a git revision, default: the commit before
the codec speed-up), loaded from ``git show`` into a temporary package, so both run in one process on
the same DBC. Old and new are measured in interleaved repetitions (the machine is shared and noisy);
every sample is the mean of ``--batch`` calls.

* ``frames``: per DBC frame, ``FrameCodec.encode`` and ``FrameCodec.decode`` (an in-sequence stream of
  alive counters, so every frame is accepted), median and p99 [us];
* ``per_period``: ``plant_tx`` = PlantSensorTx.write of the full 7-frame sensor burst (fault injector,
  encode, CanBus.send) and ``service_rx`` = SensorAdapter.read of that burst (CanBus.poll, decode,
  SignalTable.update) + fill; both over a stub python-can bus whose send/recv do nothing, i.e. our code
  only, not python-can's interface (the virtual interface deep-copies every frame, SocketCAN is a syscall).

    python benchmarks/bench_codec.py [--reps 30] [--batch 20] [--baseline REV]

Prints one JSON object; "ratio" is baseline median / new median (> 1: faster now).

``--prove N``: instead of timing, the equivalence proof of the generated per-frame functions
(io_adapters/can/plans.py) on N fuzzed frames: half encode calls (valid and invalid values, explicit and
bad counters, CRC faults), half decode calls (valid frames of every type with one mutation, random and
re-signed payloads, remote/error/FD/extended frames), each through this tree's FrameCodec (and, the frames a
bus hands a receiver, through the receiving adapter's drain into its signal table) and through the
straightforward cantools reference of tests/test_can_codec_speed_equivalence.py (Message.encode /
Message.decode, a bitwise CRC-8), on config/hoist.dbc and on the test DBCs with the layouts hoist.dbc
does not use. Compared after every call: the frame bytes or the decoded values (and their types), every
reject counter, the last reject's details, the alive-counter state. Prints {"frames", "mismatches",
"accepted", "rejected", "receiver_frames", "receiver_accepted", "by_reason", "tx_by_reason", "seconds"}; exit status 1 on any mismatch.
"""
from __future__ import annotations

import argparse
import importlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

BASELINE = "996b1c7"   # last commit before the codec speed-up
MODULES = ("bus", "busload", "codec", "e2e", "faults", "table", "adapters")

NOMINAL = {
    "CTRL_Interlock": {"State": 1, "Reason": 1, "Eta": 0.0213, "Margin": 0.0787},
    "CTRL_Heartbeat": {"ServiceState": 2, "Overruns": 3},
    "MRD1_Setpoint": {"Enable": 1, "Current": 0.8123},
    "MRD2_Setpoint": {"Enable": 1, "Current": 0.4567},
    "LC1_Tension": {"Status": 0, "Tension": 201234.5},
    "LC2_Tension": {"Status": 0, "Tension": 192345.6},
    "SUSP1_Displacement": {"Status": 0, "Displacement": 0.01234},
    "SUSP2_Displacement": {"Status": 0, "Displacement": -0.02345},
    "HOIST_Encoder": {"Phase": 1, "Position": 12.5, "Velocity": 3.25},
    "MRD1_Status": {"Enabled": 1, "FaultBits": 0, "Current": 0.5},
    "MRD2_Status": {"Enabled": 1, "FaultBits": 0, "Current": 0.6},
}


def load_baseline(rev: str, tmp: Path):
    """The io_adapters/can package of ``rev`` as the package ``_baseline_can``: every module of it, with
    its absolute ``io_adapters.can`` imports pointed at the copy (else the copy would run this tree's
    modules). Modules outside io_adapters/can are this tree's."""
    pkg = tmp / "_baseline_can"
    pkg.mkdir()
    names = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", f"{rev}:io_adapters/can/"],
                           check=True, capture_output=True, text=True).stdout.split()
    for name in names:
        if not name.endswith(".py"):
            continue
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:io_adapters/can/{name}"],
                             check=True, capture_output=True, text=True).stdout
        (pkg / name).write_text(src.replace("io_adapters.can", "_baseline_can"))
    sys.path.insert(0, str(tmp))
    return SimpleNamespace(**{m: importlib.import_module(f"_baseline_can.{m}") for m in MODULES})


def load_current():
    return SimpleNamespace(**{m: importlib.import_module(f"io_adapters.can.{m}") for m in MODULES})


class StubBus:
    """python-can-like bus: send drops the frame, recv replays ``queue`` (our code only is measured)."""

    def __init__(self):
        self.queue = []
        self._i = 0

    def send(self, msg, timeout=None):
        pass

    def recv(self, timeout=None):
        q = self._i
        if q < len(self.queue):
            self._i = q + 1
            return self.queue[q]
        return None

    def rewind(self):
        self._i = 0

    def shutdown(self):
        pass


def build(lib, db):
    """One stack: codecs, per-frame streams, plant sensor transmitter, service sensor receiver."""
    codec = lib.codec.FrameCodec(db)
    rx_codec = lib.codec.FrameCodec(db)
    tx_codec = lib.codec.FrameCodec(db)
    # 15 consecutive alive counters: decoding the stream cyclically stays in sequence (14 -> 0)
    nom = nominal(codec.frames)
    streams = {n: [tx_codec.encode(n, nom[n]) for _ in range(15)] for n in codec.frames}
    tx_bus, rx_bus = StubBus(), StubBus()
    tx = lib.adapters.PlantSensorTx(lib.bus.CanBus(tx_bus), lib.codec.FrameCodec(db))
    rx = lib.adapters.SensorAdapter(lib.bus.CanBus(rx_bus), lib.codec.FrameCodec(db))
    for a in (tx, rx):
        assert a.configure().ok and a.activate().ok
    for f in tx.tx_frames:
        tx.set(f, **nom[f])
    # the receiver replays 15 consecutive bursts (all seven frames, alive counters in sequence)
    burst_codec = lib.codec.FrameCodec(db)
    bursts = [[burst_codec.encode(f, nom[f]) for f in tx.tx_frames] for _ in range(15)]
    return SimpleNamespace(codec=codec, rx_codec=rx_codec, streams=streams, nom=nom, tx=tx, rx=rx, rx_bus=rx_bus,
                           bursts=bursts, meas=SimpleNamespace(), k={}, k_rx=0)


def sample_encode(st, name, batch):
    enc = st.codec.encode
    v = st.nom[name]
    t0 = time.perf_counter()
    for _ in range(batch):
        enc(name, v)
    return (time.perf_counter() - t0) / batch


def sample_decode(st, name, batch):
    dec = st.rx_codec.decode
    s = st.streams[name]
    k = st.k.get(name, 0)            # each stream continues where it stopped: always in sequence
    msgs = [s[(k + i) % 15] for i in range(batch)]
    st.k[name] = (k + batch) % 15
    t0 = time.perf_counter()
    for m in msgs:
        dec(m)
    return (time.perf_counter() - t0) / batch


def sample_tx(st, batch):
    tx = st.tx
    t0 = time.perf_counter()
    for i in range(batch):
        tx.write(i * 0.002)   # _every of the MRD status frames: 5; mean over the batch as on the bus
    return (time.perf_counter() - t0) / batch


def sample_rx(st, batch):
    rx, bus = st.rx, st.rx_bus
    t = 0.0
    for i in range(batch):
        bus.queue = st.bursts[(st.k_rx + i) % 15]
        bus.rewind()
        t0 = time.perf_counter()
        rx.read(i * 0.002)
        rx.fill(st.meas, i * 0.002)
        t += time.perf_counter() - t0
    st.k_rx = (st.k_rx + batch) % 15
    return t / batch


def stats(xs):
    xs = sorted(x * 1e6 for x in xs)
    return {"median_us": round(statistics.median(xs), 3), "p99_us": round(xs[min(len(xs) - 1, int(0.99 * len(xs)))], 3)}


def nominal(frames) -> dict:
    """NOMINAL completed for any DBC: a frame or signal it does not list gets its lowest listed value or
    the middle of its range."""
    out = {}
    for name, spec in frames.items():
        v = dict(NOMINAL.get(name, {}))
        for s in spec.signals:
            if s.name not in v:
                v[s.name] = (min(s.choices) if s.choices is not None
                             else 0.5 * (max(s.minimum, -1e6) + min(s.maximum, 1e6)))
        out[name] = {k: v[k] for k in (s.name for s in spec.signals)}
    return out


def prove(n: int, seed: int) -> int:
    import random

    import cantools

    import can
    import numpy as np

    from io_adapters.can.table import SignalTable
    from tests import test_can_codec_speed_equivalence as eq
    from tests import test_codec_plans as tp

    dbs = eq.databases() + [("layouts", cantools.database.load_string(tp.LAYOUTS_DBC, database_format="dbc"))]
    rng = random.Random(seed)
    t0 = time.perf_counter()
    mismatches = []
    done = accepted = received = rx_accepted = 0
    by_reason: dict = {}
    tx_by_reason: dict = {}
    per_db = -(-n // len(dbs))
    for dbname, db in dbs:
        cur = load_current()
        enc_fast, enc_ref = cur.codec.FrameCodec(db), eq.RefCodec(db)
        tx, dec_fast, dec_ref = cur.codec.FrameCodec(db), cur.codec.FrameCodec(db), eq.RefCodec(db)
        names = list(enc_ref.frames) + ["NOPE"]
        ids = [f.frame_id for f in enc_ref.frames.values()]
        # the receiving adapter's drain (its generated decode-and-store for in-sequence frames) against the
        # reference decode + SignalTable.update, fed the frames a bus hands a receiver (no error or remote frames)
        rx = eq._receiver(db, list(enc_ref.frames))
        rx_ref = eq.RefCodec(db)
        rx_table = SignalTable(rx_ref.frames, list(rx_ref.frames))
        i = -1
        start = done
        while done - start < per_db:
            i += 1
            if i % 2 == 0:
                name = rng.choice(names)
                spec = enc_ref.frames.get(name)
                values = eq.random_values(rng, spec, valid=rng.random() < 0.7) if spec is not None else {}
                if rng.random() < 0.02:
                    values = rng.choice([None, [], "LC1"])
                counter = None if rng.random() < 0.85 else rng.choice([0, 7, 14, 15, 16, -1, 3.0, True])
                kw = {"counter": counter, "crc_xor": 0 if rng.random() < 0.9 else rng.randrange(256),
                      "timestamp": i * 0.002}
                got, want = enc_fast.encode(name, values, **kw), enc_ref.encode(name, values, **kw)
                ok = eq.msg_key(got) == eq.msg_key(want)
                try:
                    eq.assert_same_state(enc_fast, enc_ref)
                except AssertionError:
                    ok = False
                case = (dbname, "encode", name, repr(values)[:200], repr(kw))
            else:
                name = rng.choice(list(dec_ref.frames))
                m = tx.encode(name, eq.random_values(rng, dec_ref.frames[name], valid=rng.random() < 0.9))
                if m is None:
                    continue
                x = eq.mutate(rng, m, ids)
                if isinstance(x, tuple):
                    x = eq.resign(dec_ref, x[1], x[2])
                got, want = dec_fast.decode(x), dec_ref.decode(x)
                accepted += got is not None
                ok = eq.same(got, want)
                try:
                    eq.assert_same_state(dec_fast, dec_ref)
                except AssertionError:
                    ok = False
                if isinstance(x, can.Message) and not (x.is_error_frame or x.is_remote_frame):
                    x.timestamp = i * 0.5
                    rx.bus.bus.q.append(x)
                    rx.read(i * 0.002)
                    received += 1
                    r = rx_ref.decode(x)
                    if r is not None:
                        rx_table.update(r[0], r[1], i * 0.002, x.timestamp)
                    try:
                        eq.assert_same_state(rx.codec, rx_ref)
                        ok = ok and bool(np.array_equal(rx.table.value, rx_table.value, equal_nan=True)
                                         and eq.same(rx.table.frame_rx.tolist(), rx_table.frame_rx.tolist())
                                         and rx.table.frame_counts.tolist() == rx_table.frame_counts.tolist())
                    except AssertionError:
                        ok = False
                case = (dbname, "decode", repr(x)[:200])
                if rng.random() < 0.01:
                    dec_fast.reset_e2e(name)
                    rx.codec.reset_e2e(name)
                    for ref in (dec_ref, rx_ref):
                        if name in ref.chk:
                            ref.chk[name].reset()
            done += 1
            if not ok and len(mismatches) < 20:
                mismatches.append(case)
            elif not ok:
                mismatches.append(None)
        rx_accepted += rx.codec.decoded
        for k, v in dec_fast.rejects.items():
            by_reason[k] = by_reason.get(k, 0) + v
        for k, v in enc_fast.tx_rejects.items():
            tx_by_reason[k] = tx_by_reason.get(k, 0) + v
    res = {"frames": done, "mismatches": len(mismatches), "first_mismatches": [m for m in mismatches if m][:20],
           "accepted": accepted, "rejected": sum(by_reason.values()),
           "receiver_frames": received, "receiver_accepted": rx_accepted,
           "by_reason": {k: v for k, v in by_reason.items() if v},
           "tx_by_reason": {k: v for k, v in tx_by_reason.items() if v},
           "databases": [d for d, _ in dbs], "seed": seed, "seconds": round(time.perf_counter() - t0, 1)}
    print(json.dumps(res))
    return 1 if mismatches else 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reps", type=int, default=30, help="interleaved repetitions")
    p.add_argument("--batch", type=int, default=20, help="calls per sample")
    p.add_argument("--baseline", default=BASELINE, help="git revision of the old implementation")
    p.add_argument("--prove", type=int, metavar="N", help="the equivalence proof on N fuzzed frames instead")
    p.add_argument("--seed", type=int, default=1, help="seed of --prove (default 1)")
    a = p.parse_args(argv)
    if a.prove is not None:
        if a.prove < 1:
            p.error(f"--prove {a.prove}: must be positive")
        return prove(a.prove, a.seed)
    cur = load_current()
    db = cur.codec.load_dbc()
    with tempfile.TemporaryDirectory(prefix="bench-codec-") as tmp:
        old = load_baseline(a.baseline, Path(tmp))
        stacks = {"baseline": build(old, db), "new": build(cur, db)}
        names = list(stacks["new"].nom)
        samples = {impl: {"enc": {n: [] for n in names}, "dec": {n: [] for n in names}, "tx": [], "rx": []}
                   for impl in stacks}
        order = list(stacks)
        for rep in range(a.reps + 3):          # 3 warm-up repetitions, discarded
            order.reverse()                    # alternate which implementation goes first
            for impl in order:
                st, out = stacks[impl], samples[impl]
                keep = rep >= 3
                for n in names:
                    e = sample_encode(st, n, a.batch)
                    d = sample_decode(st, n, a.batch)
                    if keep:
                        out["enc"][n].append(e)
                        out["dec"][n].append(d)
                for _ in range(5):
                    x, y = sample_tx(st, a.batch), sample_rx(st, a.batch)
                    if keep:
                        out["tx"].append(x)
                        out["rx"].append(y)
        for impl, st in stacks.items():     # everything decoded was accepted, in both implementations
            for c in (st.rx_codec, st.rx.codec):
                assert c.rejected == 0, (impl, c.stats())
    res = {"baseline_rev": a.baseline, "reps": a.reps, "batch": a.batch, "frames": {}, "per_period": {}}
    for n in names:
        row = {}
        for kind, label in (("enc", "encode"), ("dec", "decode")):
            b, c = stats(samples["baseline"][kind][n]), stats(samples["new"][kind][n])
            row[label] = {"baseline": b, "new": c, "ratio": round(b["median_us"] / c["median_us"], 2)}
        res["frames"][n] = row
    for kind, label in (("tx", "plant_tx"), ("rx", "service_rx")):
        b, c = stats(samples["baseline"][kind]), stats(samples["new"][kind])
        res["per_period"][label] = {"baseline": b, "new": c, "ratio": round(b["median_us"] / c["median_us"], 2)}
    tb = res["per_period"]["plant_tx"]["baseline"]["median_us"] + res["per_period"]["service_rx"]["baseline"]["median_us"]
    tn = res["per_period"]["plant_tx"]["new"]["median_us"] + res["per_period"]["service_rx"]["new"]["median_us"]
    res["per_period"]["total"] = {"baseline_median_us": round(tb, 2), "new_median_us": round(tn, 2),
                                  "ratio": round(tb / tn, 2)}
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
