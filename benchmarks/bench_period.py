#!/usr/bin/env python3
"""Where the control period goes: the service's own read -> update -> limits -> write over python-can
``virtual`` with the plant in another thread, the codec per frame, and the demo's whole period, in one run.

* ``service_*``: the demo composition (controller/bench/demo.py ``build_demo``: the CAN-attached plant
  and the service on one private python-can ``virtual`` channel, telemetry off), driven period by
  period. The plant node steps in its own thread (receive the setpoints, integrate one period, send its
  sensor frames) while the main thread waits on an Event; then the main thread times the service's four
  phases with ``perf_counter_ns``. Only the service is timed, and the bus is python-can's, as deployed
  (python-can ``virtual`` deep-copies every frame for every receiver; SocketCAN makes a syscall).
  ``phases``: p50/p99 of each phase [us]; ``service_inproc_*`` / ``phases_inproc``: the same over the
  zero-copy ``inproc`` bus (what is left without python-can virtual's deep copies and queue locks);
  ``service_cpu_*``: the same period in the main thread's CPU
  time (``thread_time_ns``: what the service costs without the time the machine's load preempts it).
* ``service_own_*`` / ``service_bus_*`` (python-can ``virtual``) and ``service_inproc_own_*`` /
  ``service_inproc_bus_*``: a separate pass of the same period with the service's python-can calls (every
  receive of the drain, every send) timed: ``bus`` the time inside them per period, ``own`` the rest, the
  service's own work (the wrappers' call overhead, ~0.1 us a call, counted in ``own``);
  ``*_split_p50_us`` the whole period of that pass.
* ``bus_floor_*``: the floor python-can ``virtual`` puts under ``service_*`` (benchmarks/period_floor.py):
  the frames the service received and sent in each timed period of a run like ``service_*``
  (``bus_floor_rx_per_period`` / ``bus_floor_tx_per_period`` on average), replayed through the same
  python-can calls (receive until empty, send) with nothing else, the sender in another thread: what the
  period would cost if the service's own work were free.
* ``codec_*``: ``FrameCodec.encode`` (E2E counter and CRC filled in) and ``FrameCodec.decode`` (every check:
  ID, DLC, CRC, alive counter, enumerations, ranges) of every frame of the DBC on an in-sequence stream;
  each sample is the mean of ``--batch`` calls; the figure is the median over all frames' samples, and
  ``codec_frames`` gives it per frame.
* ``demo_period_*``: the demo's whole period as `hoistctl demo` runs it (plant step in the same thread,
  then the service), on the demo's own bus (``demo_bus``) and, for comparison, on python-can ``virtual``
  (``demo_period_virtual_*``); ``bus_send_recv_us``: one frame sent and received on each.
* ``virtual_us``: python-can ``virtual``'s cost per frame and what of it we choose (``bench_virtual``): a send
  of the codec's frame (``FrameMessage``, io_adapters/can/message.py) against a plain ``can.Message``, with
  receive_own_messages on, a receive with a frame queued and on an empty queue, the deep copy of each.
* ``--breakdown``: ``breakdown_us`` / ``breakdown_virtual_us``, the mean time per period of the service's
  calls (``BREAKDOWN``: the sensor adapter's drain and fill (``read.sensor``: one call, the decodes of frames
  the compiled drain did not take inside it; ``read.drain`` / ``read.fill``: a tree with two calls;
  ``read.recv``: python-can's receive calls inside them, the bus's share), the compiled update
  (``update.kernel``: checks, lag bank, control step and interlock in one call) or, in a tree without it,
  the control step, input checks, replay check, interlock, ...; dotted labels nest, a child inside its
  parent; a call the service never made is left out; ``clock_s``: the service clock, read in read and in
  update) over ``inproc`` and ``virtual``, each call wrapped in two clock reads.
* ``--rounds N`` (with ``--baseline``): N runs of each tree, alternating which goes first (this tree's
  later rounds in a subprocess), the headline figures of every round and their medians under ``"rounds"``
  (on a shared machine the load moves between two runs a minute apart by more than most changes).
* ``--baseline REV``: the same benchmark on the tree of git revision REV (``git archive`` into a
  temporary directory, run there as a subprocess after this tree's run; numba's cache for it under
  $TMPDIR/bench-period-numba), its JSON under ``"baseline"``: before and after in one invocation.

    python benchmarks/bench_period.py [--periods 4000] [--warmup 500] [--batch 10] [--breakdown] [--baseline REV
        [--rounds N]] [--json]

Every timed loop runs with the garbage collector as the deployed service has it (``hoistctl run``'s
real-time set-up, controller/runtime/rt_setup.py ``gc_freeze``): heap collected and frozen, the cyclic
collector off (``"gc": "frozen"`` in the JSON).

Prints one JSON object: {"service_p50_us", "service_p99_us", "demo_period_p50_us", "codec_encode_p50_us",
"codec_decode_p50_us", "phases": {phase: {"p50_us", "p99_us"}}, ...}. Timing figures depend on the
machine's load: ``load_avg`` is os.getloadavg() at the start. Not RT-safe (tooling).
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from controller.bench.demo import build_demo  # noqa: E402
from controller.config import load_config  # noqa: E402
from io_adapters.can import FrameCodec  # noqa: E402
from io_adapters.can import bus as can_bus  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
import period_floor  # noqa: E402

PHASE_NAMES = ("read", "update", "limits", "write")


def freeze_gc() -> bool:
    """The deployed service's collector set-up for a timed loop (controller/runtime/rt_setup.py step
    ``gc_freeze``: collect, freeze the heap, disable the cyclic collector; the service then never pauses
    for a collection). Returns whether the collector was on, for thaw_gc."""
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    return was


def thaw_gc(was: bool) -> None:
    gc.unfreeze()
    if was:
        gc.enable()


def pct(ns, q) -> float:
    return round(float(np.percentile(np.asarray(ns, dtype=float), q)) / 1e3, 2)


def summary(ns) -> dict:
    return {"p50_us": pct(ns, 50), "p99_us": pct(ns, 99), "max_us": round(max(ns) / 1e3, 1)}


# ---- codec ---------------------------------------------------------------------------------------

def nominal_values(spec) -> dict:
    """A valid value of every data signal: the lowest listed value, else the middle of the DBC range."""
    out = {}
    for s in spec.signals:
        if s.choices is not None:
            out[s.name] = min(s.choices)
        else:
            lo, hi = max(s.minimum, -1e6), min(s.maximum, 1e6)
            out[s.name] = 0.5 * (lo + hi) + 0.123 * s.scale
    return out


def bench_codec(batch: int, reps: int) -> dict:
    tx, stream_tx, rx = FrameCodec(), FrameCodec(), FrameCodec()
    frames = {}
    enc_all, dec_all = [], []
    for name, spec in tx.frames.items():
        v = nominal_values(spec)
        msgs = [stream_tx.encode(name, v) for _ in range(15)]   # 15 consecutive counters: cyclic, in sequence
        assert all(m is not None for m in msgs), (name, stream_tx.last_tx_reject)
        enc, dec = [], []
        k = 0
        for _ in range(reps):
            t0 = time.perf_counter_ns()
            for _ in range(batch):
                tx.encode(name, v)
            enc.append((time.perf_counter_ns() - t0) / batch)
            sel = [msgs[(k + i) % 15] for i in range(batch)]
            k = (k + batch) % 15
            t0 = time.perf_counter_ns()
            for m in sel:
                rx.decode(m)
            dec.append((time.perf_counter_ns() - t0) / batch)
        frames[name] = {"encode_p50_us": pct(enc, 50), "decode_p50_us": pct(dec, 50)}
        enc_all += enc
        dec_all += dec
    assert rx.rejected == 0, rx.stats()
    return {"codec_encode_p50_us": pct(enc_all, 50), "codec_decode_p50_us": pct(dec_all, 50),
            "codec_encode_p99_us": pct(enc_all, 99), "codec_decode_p99_us": pct(dec_all, 99), "codec_frames": frames}


# ---- the service with the plant in another thread ------------------------------------------------

class PlantThread:
    """The plant node stepping in its own thread, one period per ``step()`` of the main thread."""

    def __init__(self, node) -> None:
        self.node = node
        self.go = threading.Event()
        self.done = threading.Event()
        self.stop = False
        self.error = None
        self.thread = threading.Thread(target=self._run, name="plant", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        first = True
        while True:
            self.go.wait()
            self.go.clear()
            if self.stop:
                return
            try:
                if first:
                    self.node.start()
                    first = False
                else:
                    self.node.step()
            except Exception as exc:  # reported by the main thread
                self.error = exc
            self.done.set()

    def step(self) -> None:
        self.go.set()
        self.done.wait()
        self.done.clear()
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        self.stop = True
        self.go.set()
        self.thread.join(5)


def _time_bus_calls(can_bus_obj, cell):
    """Wrap the service's python-can calls (CanBus._recv, the raw bus's send) so the time inside them
    accumulates in cell[0] [ns]; the wrappers' own call overhead (~0.1 us a call) stays in the service's
    share. Tooling."""
    clock = time.perf_counter_ns
    recv, raw = can_bus_obj._recv, can_bus_obj.bus
    send = raw.send

    def timed_recv(timeout):
        t0 = clock()
        r = recv(timeout)
        cell[0] += clock() - t0
        return r

    def timed_send(msg, timeout=None):
        t0 = clock()
        try:
            return send(msg, timeout)
        finally:
            cell[0] += clock() - t0
    can_bus_obj._recv = timed_recv
    raw.send = timed_send


def bench_service(cfg, periods: int, warmup: int, interface: str = "virtual", split_bus: bool = False) -> dict:
    """The service's period over ``interface``; with ``split_bus`` (a separate pass: the wrappers cost a
    little), the time inside python-can's calls (``bus``) and the rest (``own``) per period."""
    try:
        demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1, interface=interface)
    except TypeError:          # a tree whose build_demo has no interface choice: python-can virtual already
        if interface != "virtual":
            return {}
        demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1)
    service, loop = demo.service, demo.loop
    comp = demo.comp
    period_ns = int(round(1e9 / cfg["service"]["control_rate_hz"]))
    loop.configure()
    loop.activate()
    plant = PlantThread(demo.node)
    ph = np.zeros((4, periods), dtype=np.int64)
    cpu = np.zeros(periods, dtype=np.int64)
    in_bus = np.zeros(periods, dtype=np.int64)
    cell = [0]
    if split_bus:
        if not hasattr(demo.io.bus, "_recv"):     # a tree whose CanBus has no separate receive call
            demo.close()
            return {}
        _time_bus_calls(demo.io.bus, cell)
    clock = time.perf_counter_ns
    cpu_clock = time.thread_time_ns
    gc_was = freeze_gc()
    try:
        for k in range(warmup + periods):
            plant.step()
            comp.k = k                     # the service's clock (HoistService's clock_s) is the demo's k * period
            cell[0] = 0
            c0 = cpu_clock()
            t0 = clock()
            service.read()
            t1 = clock()
            service.update(k * period_ns, 1)
            t2 = clock()
            service.enforce_limits()
            t3 = clock()
            service.write()
            t4 = clock()
            c1 = cpu_clock()
            j = k - warmup
            if j >= 0:
                ph[0, j], ph[1, j], ph[2, j], ph[3, j] = t1 - t0, t2 - t1, t3 - t2, t4 - t3
                cpu[j] = c1 - c0
                in_bus[j] = cell[0]
    finally:
        thaw_gc(gc_was)
        plant.close()
        state = service.interlock.name
        demo.close()
    total = ph.sum(axis=0)
    if split_bus:
        return {"p50_us": pct(total, 50), "own_p50_us": pct(total - in_bus, 50), "own_p99_us": pct(total - in_bus, 99),
                "bus_p50_us": pct(in_bus, 50), "bus_p99_us": pct(in_bus, 99)}
    out = {"service_p50_us": pct(total, 50), "service_p99_us": pct(total, 99),
           "service_max_us": round(float(total.max()) / 1e3, 1),
           "service_cpu_p50_us": pct(cpu, 50), "service_cpu_p99_us": pct(cpu, 99),
           "phases": {n: summary(ph[i]) for i, n in enumerate(PHASE_NAMES)}, "service_interlock_state": state,
           "service_bus": demo.io.bus.interface}
    return out


# the service's calls timed by --breakdown: (label, path from the service to the object, method); a path
# a tree does not have is left out
BREAKDOWN = (("read", "", "read"), ("read.drain", "io.sensor", "read"), ("read.fill", "io.sensor", "fill"),
             ("read.fill.any_stale", "io.sensor.table", "any_stale"),
             ("read.sensor", "io.sensor", "read_fill"), ("read.recv", "io.bus", "_recv"),
             ("read.sensor.decode", "io.codec", "decode"),
             ("update", "", "update"),
             # the compiled update (controller/service/update_kernel.py): checks, lag bank, step, interlock in one
             # call (twice in a period that restarts the estimator); the advisory at rest (Python)
             ("update.kernel", "", "_kernel"),
             ("update.advisory", "advisory", "at_rest"),
             # a tree whose update calls the parts one by one from Python
             ("update.step", "ws", "step"), ("update.check_inputs", "health", "check_inputs"),
             ("update.check_inputs.replay", "health.replay", "check"), ("update.lag", "lag", "update"),
             ("update.interlock", "interlock", "evaluate"), ("update.transient", "transient", "update"),
             ("update.check_model", "health", "check_model"), ("clock_s", "", "clock_s"),
             ("limits", "", "enforce_limits"), ("write", "", "write"),
             ("write.setpoints", "io", "write_setpoints"), ("write.status", "io", "write_status"),
             ("write.advisory", "io", "write_advisory"))


def bench_breakdown(cfg, periods: int, warmup: int, interface: str = "inproc") -> dict:
    """Mean time per period [us] of the service's calls in BREAKDOWN, each wrapped in two perf_counter_ns
    reads (~0.2 us per wrapped call, inside its parent's figure), the plant in another thread as in
    bench_service. Means, not medians: a call's figure and its parent's add up."""
    try:
        demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1, interface=interface)
    except TypeError:
        if interface != "virtual":
            return {}
        demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1)
    service, comp = demo.service, demo.comp
    clock = time.perf_counter_ns
    acc = {}

    def wrap(label, obj, name):
        f = getattr(obj, name)
        cell = acc.setdefault(label, [0, 0])

        def timed(*a, **k):
            t0 = clock()
            r = f(*a, **k)
            cell[0] += clock() - t0
            cell[1] += 1
            return r
        try:
            setattr(obj, name, timed)
        except AttributeError:     # a slotted object: not timed
            del acc[label]

    for label, path, name in BREAKDOWN:
        obj = service
        try:
            for part in filter(None, path.split(".")):
                obj = getattr(obj, part)
            getattr(obj, name)
        except AttributeError:
            continue
        wrap(label, obj, name)
    period_ns = int(round(1e9 / cfg["service"]["control_rate_hz"]))
    demo.loop.configure()
    demo.loop.activate()
    plant = PlantThread(demo.node)
    gc_was = freeze_gc()
    try:
        for k in range(warmup + periods):
            if k == warmup:
                for cell in acc.values():
                    cell[0] = cell[1] = 0
            plant.step()
            comp.k = k
            service.read()
            service.update(k * period_ns, 1)
            service.enforce_limits()
            service.write()
    finally:
        thaw_gc(gc_was)
        plant.close()
        demo.close()
    # a call the service never made in its period (the tree's structure is another) is left out
    return {label: round(cell[0] / periods / 1e3, 2) for label, cell in acc.items() if cell[1]}


def bench_floor(cfg, periods: int, warmup: int) -> dict:
    """python-can ``virtual``'s floor under the service's period (benchmarks/period_floor.py): the frames the
    service received and sent in each timed period of a run like bench_service, replayed through the same
    python-can calls with nothing else, the sender in another thread."""
    try:
        demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1, interface="virtual")
    except TypeError:
        demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1)
    if not hasattr(demo.io.bus, "_recv"):
        demo.close()
        return {}
    period_ns = int(round(1e9 / cfg["service"]["control_rate_hz"]))
    demo.loop.configure()
    demo.loop.activate()
    plant = PlantThread(demo.node)
    gc_was = freeze_gc()
    try:
        traffic = period_floor.record(demo, plant.step, periods, warmup, period_ns)
    finally:
        thaw_gc(gc_was)
        plant.close()
        demo.close()
    gc_was = freeze_gc()
    try:
        return period_floor.replay(traffic, f"bench-period-floor-{os.getpid()}")
    finally:
        thaw_gc(gc_was)


# ---- the demo's whole period ---------------------------------------------------------------------

def bench_demo(cfg, periods: int, warmup: int, interface: str | None) -> dict:
    kw = {} if interface is None else {"interface": interface}
    try:
        demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1, **kw)
    except TypeError:          # a tree whose build_demo has no interface choice: its own bus only
        if interface is not None:
            return {}
        demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1)
    comp, loop = demo.comp, demo.loop
    period_ns = int(round(1e9 / cfg["service"]["control_rate_hz"]))
    loop.configure()
    loop.activate()
    t = np.zeros(periods, dtype=np.int64)
    clock = time.perf_counter_ns
    gc_was = freeze_gc()
    try:
        for k in range(warmup + periods):
            t0 = clock()
            comp.read()
            comp.update(k * period_ns, 1)
            comp.enforce_limits()
            comp.write()
            t1 = clock()
            if k >= warmup:
                t[k - warmup] = t1 - t0
    finally:
        thaw_gc(gc_was)
        state = demo.service.interlock.name
        bus = demo.io.bus.interface
        demo.close()
    return {"p50_us": pct(t, 50), "p99_us": pct(t, 99), "bus": bus, "interlock_state": state}


def bench_bus(interface: str, n: int = 2000) -> float | None:
    """One frame sent on one bus and received on another of the same channel [us, median of n]."""
    if interface not in can_bus.INTERFACES:
        return None
    ch = f"bench-period-{interface}-{os.getpid()}"
    a, b = can_bus.open_bus(interface, ch), can_bus.open_bus(interface, ch)
    codec = FrameCodec()
    spec = codec.frames["LC1_Tension"]
    msg = codec.encode(spec.name, nominal_values(spec))
    ts = []
    try:
        for _ in range(n):
            t0 = time.perf_counter_ns()
            a.send(msg)
            b.poll()
            ts.append(time.perf_counter_ns() - t0)
    finally:
        a.shutdown()
        b.shutdown()
    return pct(ts, 50)


def bench_virtual(n: int = 3000) -> dict:
    """What python-can ``virtual`` costs per frame and what of it we can choose [us, medians of n]:
    ``send_*``: one send to one receiver of the codec's frame and of a plain ``can.Message`` with the same
    fields (virtual deep-copies the frame for every receiver); ``send_own_messages``: the codec's frame
    with receive_own_messages=True (a second copy, into the sender's own queue); ``recv_frame`` /
    ``recv_empty``: ``_recv_internal(0)`` with a frame queued and on an empty queue (the end of every
    drain); ``deepcopy_*``: copy.deepcopy of the two messages."""
    import copy

    import can
    codec = FrameCodec()
    spec = codec.frames["MRD1_Setpoint"]
    ours = codec.encode(spec.name, nominal_values(spec))
    plain = can.Message(arbitration_id=ours.arbitration_id, is_extended_id=False, data=bytearray(ours.data),
                        dlc=ours.dlc, check=False)
    ch = f"bench-period-virtual-{os.getpid()}"
    out = {"frame_type": type(ours).__name__}

    def med(ts):
        return round(float(np.median(ts)) / 1e3, 2)

    clock = time.perf_counter_ns
    for own in (False, True):
        a = can.Bus(interface="virtual", channel=ch + str(own), receive_own_messages=own)
        b = can.Bus(interface="virtual", channel=ch + str(own))
        try:
            cases = (("send_own_messages", ours),) if own else (("send_codec_frame", ours), ("send_plain_message", plain))
            for label, msg in cases:
                ts = []
                for _ in range(n):
                    t0 = clock()
                    a.send(msg, timeout=0.0)
                    ts.append(clock() - t0)
                    b.recv(0)
                    if own:
                        a.recv(0)
                out[label] = med(ts)
            if not own:
                tf, te = [], []
                for _ in range(n):
                    a.send(ours, timeout=0.0)
                    t0 = clock()
                    b._recv_internal(0.0)
                    t1 = clock()
                    b._recv_internal(0.0)
                    t2 = clock()
                    tf.append(t1 - t0)
                    te.append(t2 - t1)
                out["recv_frame"], out["recv_empty"] = med(tf), med(te)
        finally:
            a.shutdown()
            b.shutdown()
    for label, msg in (("deepcopy_codec_frame", ours), ("deepcopy_plain_message", plain)):
        ts = []
        for _ in range(n):
            t0 = clock()
            copy.deepcopy(msg)
            ts.append(clock() - t0)
        out[label] = med(ts)
    return out


# ---- the baseline tree ---------------------------------------------------------------------------

def run_baseline(rev: str, argv: list[str]) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-period-") as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        script = Path(tmp) / "benchmarks" / "bench_period.py"
        script.write_text(Path(__file__).read_text())
        # this benchmark's own helper module, which an older tree may not have
        (script.parent / "period_floor.py").write_text((ROOT / "benchmarks" / "period_floor.py").read_text())
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tempfile.gettempdir()) / "bench-period-numba"),
                   PYTHONPATH=tmp)
        r = subprocess.run([sys.executable, str(script), *argv, "--json"], cwd=tmp, env=env, capture_output=True,
                           text=True, timeout=3600)
        if r.returncode != 0:
            return {"rev": rev, "error": r.stderr.strip().splitlines()[-1:] or ["failed"]}
        doc = json.loads(r.stdout)
        doc["rev"] = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], capture_output=True,
                                    text=True).stdout.strip()
        return doc


#: the figures compared round by round (--rounds)
ROUND_KEYS = ("service_p50_us", "service_p99_us", "service_inproc_p50_us", "service_inproc_p99_us", "service_own_p50_us",
              "service_bus_p50_us", "bus_floor_p50_us", "bus_floor_p99_us", "demo_period_p50_us")


def run_current(argv: list[str]) -> dict:
    """This benchmark on this tree in a subprocess (a round of --rounds)."""
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv, "--json"], cwd=str(ROOT),
                       capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        return {"error": r.stderr.strip().splitlines()[-1:] or ["failed"]}
    return json.loads(r.stdout)


def run_rounds(first: dict, rev: str, argv: list[str], rounds: int, say) -> dict:
    """``rounds`` runs of both trees, the first being the run already made (``first`` and its baseline),
    then alternating which tree goes first so that a load that changes during the runs hits both alike:
    {key: {"new": [...], "baseline": [...], "new_median", "baseline_median"}} for ROUND_KEYS."""
    docs = {"new": [first], "baseline": [first["baseline"]]}
    for r in range(1, rounds):
        order = ("baseline", "new") if r % 2 else ("new", "baseline")
        for side in order:
            say(f"round {r + 1}/{rounds}: {side} ...")
            docs[side].append(run_baseline(rev, argv) if side == "baseline" else run_current(argv))
    out = {}
    for k in ROUND_KEYS:
        row = {side: [d.get(k) for d in docs[side]] for side in docs}
        for side in docs:
            xs = [x for x in row[side] if isinstance(x, (int, float))]
            row[f"{side}_median"] = round(float(np.median(xs)), 2) if xs else None
        out[k] = row
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--periods", type=int, default=4000, help="timed periods of each run (default 4000)")
    p.add_argument("--warmup", type=int, default=500, help="periods run first and not timed (default 500)")
    p.add_argument("--batch", type=int, default=10, help="codec calls per sample (default 10)")
    p.add_argument("--reps", type=int, default=200, help="codec samples per frame and direction (default 200)")
    p.add_argument("--baseline", metavar="REV", help="also run this benchmark on the tree of git revision REV")
    p.add_argument("--rounds", type=int, default=1,
                   help="with --baseline: run both trees this many times, alternating which goes first (default 1)")
    p.add_argument("--breakdown", action="store_true",
                   help="also time the service's calls per period (breakdown_us, breakdown_virtual_us)")
    p.add_argument("--json", action="store_true", help="print the JSON object only (no progress on stderr)")
    a = p.parse_args(argv)
    if a.rounds < 1 or (a.rounds > 1 and not a.baseline):
        p.error(f"--rounds {a.rounds}: a positive count, above 1 only with --baseline")
    for k in ("periods", "warmup", "batch", "reps"):
        if getattr(a, k) < (1 if k != "warmup" else 0):
            p.error(f"--{k} {getattr(a, k)}: must be positive")
    say = (lambda *x: None) if a.json else (lambda *x: print("bench_period:", *x, file=sys.stderr))
    cfg = load_config()
    res = {"load_avg": [round(x, 2) for x in os.getloadavg()], "periods": a.periods, "warmup": a.warmup,
           "gc": "frozen"}
    say("codec ...")
    res.update(bench_codec(a.batch, a.reps))
    say("service (plant in another thread) ...")
    res.update(bench_service(cfg, a.periods, a.warmup))
    if "inproc" in can_bus.INTERFACES:
        say("service over inproc ...")
        x = bench_service(cfg, a.periods, a.warmup, "inproc")
        res.update({"service_inproc_p50_us": x["service_p50_us"], "service_inproc_p99_us": x["service_p99_us"],
                    "phases_inproc": x["phases"]})
    say("service: its own share and python-can's ...")
    for iface, key in (("virtual", "service"), ("inproc", "service_inproc")):
        if iface in can_bus.INTERFACES:
            x = bench_service(cfg, a.periods, a.warmup, iface, split_bus=True)
            if x:
                res[f"{key}_own_p50_us"], res[f"{key}_own_p99_us"] = x["own_p50_us"], x["own_p99_us"]
                res[f"{key}_bus_p50_us"], res[f"{key}_bus_p99_us"] = x["bus_p50_us"], x["bus_p99_us"]
                res[f"{key}_split_p50_us"] = x["p50_us"]
    say("python-can virtual's floor under the service's period ...")
    x = bench_floor(cfg, a.periods, a.warmup)
    if x:
        res.update({"bus_floor_p50_us": x["p50_us"], "bus_floor_p99_us": x["p99_us"],
                    "bus_floor_rx_per_period": x["rx_per_period"], "bus_floor_tx_per_period": x["tx_per_period"]})
    say("demo ...")
    d = bench_demo(cfg, a.periods, a.warmup, None)
    res.update({"demo_period_p50_us": d["p50_us"], "demo_period_p99_us": d["p99_us"], "demo_bus": d["bus"]})
    if d["bus"] != "virtual":
        v = bench_demo(cfg, a.periods, a.warmup, "virtual")
        if v:
            res.update({"demo_period_virtual_p50_us": v["p50_us"], "demo_period_virtual_p99_us": v["p99_us"]})
    res["bus_send_recv_us"] = {i: bench_bus(i) for i in ("virtual", "inproc") if i in can_bus.INTERFACES}
    say("python-can virtual per frame ...")
    res["virtual_us"] = bench_virtual()
    if a.breakdown:
        say("breakdown of the service's calls ...")
        res["breakdown_us"] = bench_breakdown(cfg, a.periods, a.warmup, "inproc")
        res["breakdown_virtual_us"] = bench_breakdown(cfg, a.periods, a.warmup, "virtual")
    if a.baseline:
        say(f"baseline {a.baseline} ...")
        args = ["--periods", str(a.periods), "--warmup", str(a.warmup), "--batch", str(a.batch), "--reps", str(a.reps)]
        args += ["--breakdown"] if a.breakdown else []
        res["baseline"] = run_baseline(a.baseline, args)
        if a.rounds > 1:
            res["rounds"] = run_rounds(res, a.baseline, args, a.rounds, say)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
