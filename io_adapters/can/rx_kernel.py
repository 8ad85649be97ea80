"""The receiver's compiled path: one call per drain decodes, checks and stores every in-sequence frame,
one call per fill derives the period's fresh/gap bits, staleness and device status bits.

Why compiled: the receiving adapter takes ~5.4 frames a period (docs/runtime.md "The control period,
measured"), and a Python decode-and-store per frame pays a Python call, an integer of the payload, the
CRC lookups and the stores one bytecode at a time, with the caches cold after the plant's step. Here
Python only polls the bus and copies each frame's payload and timestamp into a staging buffer
(``RxArena``); ``drain_kernel`` then does, per frame and in order, what the generated decode of the plans
(io_adapters/can/plans.py) checks:

* the payload as integers (``x``: little-endian, ``y``: big-endian) and each signal's raw field
  ``raw = (x >> shift) & mask`` (signed: ``raw - 2**n`` when the sign bit is set), scaled as cantools
  does, ``v = raw * scale + offset`` (LinearConversion, LinearIntegerConversion) or ``v = raw``
  (IdentityConversion);
* the value checks that can fail: ``v < lo or v > hi`` (the DBC range widened by half a step), a
  value-table signal by a table of the accepted raw values (built with Python's own ``in`` test);
* the E2E CRC (table lookups over every byte but the CRC byte, the Data ID folded into the start value)
  and the alive counter: only the successor of the stored counter is taken (E2E status OK);
* then the counter advanced, the data signals stored at their table slots, the frame's receive time,
  bus time and count.

A frame it does not take (a kind it was not built for, a failed check, a first frame or a counter gap)
is left untouched and its index returned: the adapter sends that frame through ``FrameCodec.decode``
(its reject reason and counters exactly as before) and resumes the kernel after it, so the frames are
processed in their order. The alive-counter state is the codec's, one int64 slot per protected frame
that both the kernel and ``decode`` read and write (io_adapters/can/codec.py ``ArrayCounterCheck``).

A frame's layout is taken only where the kernel's float64/int64 arithmetic gives the bits of the
Python expression: fields of at most 53 bits, linear or identity conversions whose scale and offset
are exact floats (integer ones bounded so that every value is below 2**53), value tables over at most
4096 raw values, classical frames of at most 8 bytes (``kernel_layout``); anything else is a kind the
kernel never takes. tests/test_rx_kernel.py holds the
drain to the former Python path (tests/oracles/python_drain.py) and to decode + SignalTable.update on
fuzzed streams of every test DBC; ``benchmarks/bench_codec.py --prove`` does it on 100,000 frames.

Arena layout: ``I`` (int64) a header of offsets, then the kinds' and signals' descriptors, the frame
counts, the alive counters, the fill descriptors and the fresh state (an ``array('q')``'s memory, which the
codec's counter checks index from Python); ``F`` (float64, an ``array('d')``'s memory) the table's values,
receive and bus times, the staged timestamps, per signal scale/offset/lo/hi, the fill's gap limits, last
sample times and staleness limits; ``B`` (uint8, a bytearray's memory) the staged payloads and kinds, the
CRC table and the value tables. Three arrays: the dispatch of a compiled call costs ~0.2 us per array.
"""
from __future__ import annotations

import math
from array import array

import numba
import numpy as np
from cantools.database.conversion import IdentityConversion, LinearConversion, LinearIntegerConversion

from io_adapters.can import e2e
from io_adapters.can.plans import _ENUM_SPAN_CHECK, _always_passes, _Field

__all__ = ["RxArena", "drain_kernel", "fill_kernel", "drain_fill_kernel", "kernel_layout", "NO_KIND", "FILL_STALE",
           "FILL_SENSOR", "FILL_DRIVER", "FILL_ALL"]

#: staged kind of a frame the kernel does not take (it goes through decode)
NO_KIND = 255
#: the fill kernel's result: flags in the low byte (InputStatus STALE / SENSOR_STATUS / DRIVER_FAULT values),
#: fresh bits from bit 16, gap bits from bit 24, FILL_ALL: every signal of ``received`` holds a value
FILL_STALE, FILL_SENSOR, FILL_DRIVER = 1, 4, 8
FILL_ALL = 1 << 32
_EXACT = float(1 << 53)
#: conversions computed as raw * scale + offset (LinearIntegerConversion with Python ints: exact, bounded below)
_LINEAR = (LinearConversion, LinearIntegerConversion)

# header slots of I: offsets of the regions and their lengths
(H_NKIND, H_KIND, H_SIG, H_CNT, H_CTR, H_V, H_RX, H_BUS, H_TS, H_FS, H_PAY, H_SK, H_CRC, H_NFRESH, H_FRESH,
 H_FRESH_F, H_NSTAT, H_STAT, H_NSTALE, H_STALE, H_LIM, H_XOR, H_NF, H_NV, H_NALL, H_ALL) = range(26)
_HEAD = 26
# per kind (KW ints): table frame, DLC, protected, CRC byte, CRC start value, counter slot, CRC field
# (shift, mask, big), counter field (shift, mask, big), first signal, number of signals
(K_FI, K_DLC, K_PROT, K_CRCI, K_CRC0, K_CTR, K_CS, K_CM, K_CB, K_NS, K_NM, K_NB, K_SIG0, K_NSIG) = range(14)
_KW = 14
# per signal (SW ints): shift, mask, bits, signed, big, linear, check (0 none, 1 range, 2 table), value-table
# offset in B, lowest raw value, table slot (-1: not stored), offset in F of scale, offset, lo, hi
(S_SH, S_MASK, S_N, S_SGN, S_BIG, S_LIN, S_CHK, S_ENUM, S_RLO, S_SLOT, S_F) = range(11)
_SW = 11


@numba.njit(cache=True, inline="always")
def _field(x, y, big, shift, mask):
    """The raw field of the payload integers x (little-endian) / y (big-endian). RT-safe."""
    src = y if big else x
    return (src >> shift) & mask


@numba.njit(cache=True)
def drain_kernel(I, F, B, start, n, now):
    """Decode, check and store the staged frames start .. n-1 in order (module docstring); returns the
    index of the first frame not taken (n: all taken). RT-safe."""
    kind0 = I[H_KIND]
    sig0 = I[H_SIG]
    pay = I[H_PAY]
    sk = I[H_SK]
    crct = I[H_CRC]
    for j in range(start, n):
        kd = B[sk + j]
        if kd == NO_KIND:
            return j
        K = kind0 + _KW * np.int64(kd)
        L = I[K + K_DLC]
        p = pay + 8 * j
        x = np.int64(0)
        y = np.int64(0)
        for i in range(L):
            b = np.int64(B[p + i])
            # x = int.from_bytes(d, "little"), y = int.from_bytes(d, "big") (int64, wrapping at byte 8)
            x |= b << (8 * i)
            y = (y << 8) | b
        s0 = sig0 + _SW * I[K + K_SIG0]
        ns = I[K + K_NSIG]
        ok = True
        for q in range(ns):
            S = s0 + _SW * q
            chk = I[S + S_CHK]
            if chk == 0:
                continue
            raw = _field(x, y, I[S + S_BIG], I[S + S_SH], I[S + S_MASK])
            nb = I[S + S_N]
            if I[S + S_SGN] and raw >= (np.int64(1) << (nb - 1)):
                raw -= np.int64(1) << nb
            if chk == 2:
                if B[I[S + S_ENUM] + raw - I[S + S_RLO]] == 0:
                    ok = False
                    break
            else:
                f = I[S + S_F]
                # v = raw * scale + offset (cantools LinearConversion.raw_to_scaled), or the raw value
                v = raw * F[f] + F[f + 1] if I[S + S_LIN] else np.float64(raw)
                if v < F[f + 2] or v > F[f + 3]:
                    ok = False
                    break
        if not ok:
            return j
        if I[K + K_PROT]:
            ci = I[K + K_CRCI]
            c = I[K + K_CRC0]
            for i in range(L):
                if i != ci:
                    c = B[crct + (c ^ B[p + i])]
            c ^= I[H_XOR]
            if _field(x, y, I[K + K_CB], I[K + K_CS], I[K + K_CM]) != c:
                return j
            ctr = _field(x, y, I[K + K_NB], I[K + K_NS], I[K + K_NM])
            slot = I[H_CTR] + I[K + K_CTR]
            last = I[slot]
            # only the successor of a stored counter (0 .. 14, wrapping 14 -> 0); -1 (none yet) is INITIAL
            if last < 0 or ctr != (0 if last >= e2e.COUNTER_MAX else last + 1):
                return j
            I[slot] = ctr
        vv = I[H_V]
        for q in range(ns):
            S = s0 + _SW * q
            slot = I[S + S_SLOT]
            if slot < 0:
                continue
            raw = _field(x, y, I[S + S_BIG], I[S + S_SH], I[S + S_MASK])
            nb = I[S + S_N]
            if I[S + S_SGN] and raw >= (np.int64(1) << (nb - 1)):
                raw -= np.int64(1) << nb
            f = I[S + S_F]
            F[vv + slot] = raw * F[f] + F[f + 1] if I[S + S_LIN] else np.float64(raw)
        fi = I[K + K_FI]
        F[I[H_RX] + fi] = now
        F[I[H_BUS] + fi] = F[I[H_TS] + j]
        I[I[H_CNT] + fi] += 1
    return n


@numba.njit(cache=True)
def fill_kernel(I, F, now):
    """The fill's derived bits at ``now`` [s]: flags (FILL_STALE: a frame older than its limit or never
    received; FILL_SENSOR / FILL_DRIVER: a device status bit under its mask) | fresh << 16 | gap << 24
    | FILL_ALL (no signal of ``received`` is NaN), the fresh/gap state advanced
    (controller_adapters.SensorAdapter.fill). RT-safe."""
    flags = 0
    cnt = I[H_CNT]
    fresh = 0
    gap = 0
    fo = I[H_FRESH]
    ff = I[H_FRESH_F]
    for b in range(I[H_NFRESH]):
        e = fo + 3 * b
        c = I[cnt + I[e + 1]]
        if c != I[e + 2]:
            I[e + 2] = c
            fresh |= I[e]
            # received more than its longest gap after the previous sample (NaN: the first one)
            if now - F[ff + 2 * b + 1] > F[ff + 2 * b]:
                gap |= I[e]
            F[ff + 2 * b + 1] = now
    rx = I[H_RX]
    so = I[H_STALE]
    lim = I[H_LIM]
    for q in range(I[H_NSTALE]):
        if not (now - F[rx + I[so + q]] <= F[lim + q]):   # NaN (never received) -> stale
            flags |= FILL_STALE
            break
    vv = I[H_V]
    st = I[H_STAT]
    for q in range(I[H_NSTAT]):
        e = st + 3 * q
        if flags & I[e + 2]:
            continue
        v = F[vv + I[e]]
        # int(v) & mask of a received value (NaN: never received); status fields are small integers
        if v == v and np.int64(v) & I[e + 1]:
            flags |= I[e + 2]
    full = FILL_ALL
    ao = I[H_ALL]
    for q in range(I[H_NALL]):
        v = F[vv + I[ao + q]]
        if v != v:
            full = 0
            break
    return flags | (fresh << 16) | (gap << 24) | full


@numba.njit(cache=True)
def drain_fill_kernel(I, F, B, n, now):
    """``drain_kernel`` of the staged frames 0 .. n-1 and, when it took them all, ``fill_kernel`` at ``now``
    in the same call: returns n | fill_kernel(...) << 16, else the index of the frame it stopped at
    (below n; the fill not run). One call per period on a healthy bus. RT-safe."""
    j = drain_kernel(I, F, B, 0, n, now)
    if j < n:
        return j
    return n | (fill_kernel(I, F, now) << 16)


def _exact(c) -> bool:
    """A scale or offset whose float64 gives the Python expression's bits: a float, or an int below 2**53."""
    return c.__class__ is float or (c.__class__ is int and abs(c) < _EXACT)


def kernel_layout(plan):
    """The kernel's description of one frame (an RxPlan with generated functions): (fields, signal
    rows), or None when the kernel cannot give the Python expression's bits (module docstring). A signal
    row: (field, slot position in DBC order or -1, check (0 none, 1 range, 2 table), lo, hi, valid raw
    values or None). Not RT-safe."""
    if plan.unpack is None or plan.dlc > 8:
        return None
    m = plan.spec.message
    L = m.length
    if L != plan.dlc:
        return None
    fields = {s.name: _Field(k, s, L) for k, s in enumerate(m.signals)}
    for fl in fields.values():
        c = fl.conv
        if fl.n > 53:
            return None
        if type(c) in _LINEAR:
            s, o = c.scale, c.offset
            if not (_exact(s) and _exact(o)):
                return None
            if s.__class__ is int and o.__class__ is int and max(-fl.rlo, fl.rhi) * abs(s) + abs(o) >= _EXACT:
                return None
        elif not (type(c) is IdentityConversion and not c.is_float):
            return None
    checks = {name: (choices, lo, hi) for name, choices, lo, hi, _ in plan.checks}
    slots = {s.name: i for i, s in enumerate(plan.spec.signals)}
    rows = []
    for s in m.signals:
        fl = fields[s.name]
        chk, lo, hi, valid = 0, 0.0, 0.0, None
        if s.name in checks:
            choices, lo, hi = checks[s.name]
            if not _always_passes(fl, lo, hi, choices):
                if choices is not None:
                    if fl.rhi - fl.rlo + 1 > _ENUM_SPAN_CHECK:
                        return None
                    f = fl.conv.raw_to_scaled
                    # the generated check's own test, `v not in C`, on every raw value of the field
                    valid = bytes(1 if f(r, False) in choices else 0 for r in range(fl.rlo, fl.rhi + 1))
                    chk = 2
                else:
                    chk = 1
        rows.append((fl, slots.get(s.name, -1), chk, float(lo), float(hi), valid))
    return fields, rows


class RxArena:
    """The compiled receiver's state and staging for one adapter: the table's values, times and counts
    and the codec's alive counters placed in the arena (one copy each), the per-frame descriptors of the
    kinds the kernel takes, and the fill's descriptors (``fresh``: ((bit, table frame, longest gap [s]),
    ...); ``status``: ((table index, mask, flag), ...); ``received``: the table indices FILL_ALL covers).
    Not RT-safe to build; the kernels over ``I``, ``F``, ``B`` are the RT path."""

    def __init__(self, codec, table, max_frames: int, fresh=(), status=(), received=()) -> None:
        if not (isinstance(max_frames, int) and 1 <= max_frames <= 0xFFFF):
            raise ValueError(f"max_frames = {max_frames!r}: frames one drain takes, an integer in [1, 65535]")
        plans = {}
        for name in table.frames:
            spec = codec.frames[name]
            plan = None if spec.extended else codec._rx_plan.get(spec.frame_id)
            if plan is not None and plan.name == name:
                lay = kernel_layout(plan)
                if lay is not None and len(plans) < NO_KIND:
                    plans[name] = (plan, lay)
        slots_of = table.signal_slots()
        kinds, sig_rows = [], []
        ctr_checks = []
        for name, (plan, (fields, rows)) in plans.items():
            ci = -1
            if plan.chk is not None:
                ci = len(ctr_checks)
                ctr_checks.append(plan.chk)
            kinds.append((name, plan, fields, len(sig_rows), len(rows), ci))
            sig_rows += [(r, slots_of[name]) for r in rows]
        nv, nf = len(table.value), len(table.frames)
        stale = table._frame_limits
        # F: values | rx | bus | staged ts | 4 per signal | fresh 2 each | stale limits
        fo = {"V": 0, "RX": nv, "BUS": nv + nf, "TS": nv + 2 * nf}
        fo["FS"] = fo["TS"] + max_frames
        fo["FRESH"] = fo["FS"] + 4 * len(sig_rows)
        fo["LIM"] = fo["FRESH"] + 2 * len(fresh)
        nF = fo["LIM"] + len(stale)
        io = {"KIND": _HEAD}
        io["SIG"] = io["KIND"] + _KW * len(kinds)
        io["CNT"] = io["SIG"] + _SW * len(sig_rows)
        io["CTR"] = io["CNT"] + nf
        io["FRESH"] = io["CTR"] + len(ctr_checks)
        io["STAT"] = io["FRESH"] + 3 * len(fresh)
        io["STALE"] = io["STAT"] + 3 * len(status)
        io["ALL"] = io["STALE"] + len(stale)
        nI = io["ALL"] + len(received)
        enums = [r[5] for r, _ in sig_rows if r[5] is not None]
        bo = {"PAY": 0, "SK": 8 * max_frames}
        bo["CRC"] = bo["SK"] + max_frames
        bo["ENUM"] = bo["CRC"] + 256
        nB = bo["ENUM"] + sum(len(e) for e in enums)
        self._f = array("d", bytes(8 * nF))
        self.F = np.frombuffer(self._f, dtype=np.float64)
        self._q = array("q", bytes(8 * nI))      # Python's view of I: the alive counters' slots (codec.py)
        self.I = np.frombuffer(self._q, dtype=np.int64)
        self.stage = bytearray(nB)
        self.B = np.frombuffer(self.stage, dtype=np.uint8)
        I, F, B = self.I, self.F, self.B
        I[[H_NKIND, H_KIND, H_SIG, H_CNT, H_CTR, H_V, H_RX, H_BUS, H_TS, H_FS, H_PAY, H_SK, H_CRC]] = (
            len(kinds), io["KIND"], io["SIG"], io["CNT"], io["CTR"], fo["V"], fo["RX"], fo["BUS"], fo["TS"], fo["FS"],
            bo["PAY"], bo["SK"], bo["CRC"])
        I[[H_NFRESH, H_FRESH, H_FRESH_F, H_NSTAT, H_STAT, H_NSTALE, H_STALE, H_LIM, H_XOR, H_NF, H_NV]] = (
            len(fresh), io["FRESH"], fo["FRESH"], len(status), io["STAT"], len(stale), io["STALE"], fo["LIM"],
            e2e.E2E_CRC_XOROUT, nf, nv)
        I[[H_NALL, H_ALL]] = (len(received), io["ALL"])
        I[io["ALL"]:io["ALL"] + len(received)] = received
        B[bo["CRC"]:bo["CRC"] + 256] = e2e._TABLE
        t = e2e._TABLE
        eo = bo["ENUM"]
        for si, ((fl, pos, chk, lo, hi, valid), slots) in enumerate(sig_rows):
            S = io["SIG"] + _SW * si
            c = fl.conv
            lin = type(c) in _LINEAR
            ev = 0
            if valid is not None:
                ev = eo
                B[eo:eo + len(valid)] = np.frombuffer(valid, dtype=np.uint8)
                eo += len(valid)
            I[S:S + _SW] = (fl.shift, fl.mask, fl.n, int(fl.signed), int(not fl.little), int(lin), chk, ev, fl.rlo,
                            -1 if pos < 0 else slots[pos], fo["FS"] + 4 * si)
            F[fo["FS"] + 4 * si: fo["FS"] + 4 * si + 4] = (float(c.scale) if lin else 1.0,
                                                            float(c.offset) if lin else 0.0, lo, hi)
        self.kind_of = {}
        for kd, (name, plan, fields, s0, ns, ci) in enumerate(kinds):
            K = io["KIND"] + _KW * kd
            spec = plan.spec
            crc0 = 0
            cs = cm = cb = ns_ = nm = nb = 0
            if plan.chk is not None:
                did = spec.data_id
                crc0 = t[t[e2e.E2E_CRC_INIT ^ (did & 0xFF)] ^ ((did >> 8) & 0xFF)]
                crc, ctr = fields["CRC"], fields["Counter"]
                cs, cm, cb = crc.shift, crc.mask, int(not crc.little)
                ns_, nm, nb = ctr.shift, ctr.mask, int(not ctr.little)
            I[K:K + _KW] = (table.frames.index(name), plan.dlc, int(plan.chk is not None), spec.crc_index if
                            plan.chk is not None else -1, crc0, max(ci, 0), cs, cm, cb, ns_, nm, nb, s0, ns)
            self.kind_of[spec.frame_id] = (kd, plan.dlc)
        for b, (bit, fi, max_gap) in enumerate(fresh):
            e = io["FRESH"] + 3 * b
            I[e:e + 3] = (bit, fi, -1)
            F[fo["FRESH"] + 2 * b: fo["FRESH"] + 2 * b + 2] = (max_gap, math.nan)
        for q, (idx, mask, flag) in enumerate(status):
            I[io["STAT"] + 3 * q: io["STAT"] + 3 * q + 3] = (idx, mask, flag)
        for q, (fi, lim) in enumerate(stale):
            I[io["STALE"] + q] = fi
            F[fo["LIM"] + q] = lim
        self.pay, self.sk, self.ts = bo["PAY"], bo["SK"], fo["TS"]
        # the table's values, times and counts and the codec's counters now live here (copied in)
        table.place(F[fo["V"]:fo["V"] + nv], F[fo["RX"]:fo["RX"] + nf], F[fo["BUS"]:fo["BUS"] + nf],
                    I[io["CNT"]:io["CNT"] + nf])
        for k, chk in enumerate(ctr_checks):
            chk.bind(self._q, io["CTR"] + k)
        self.ctr_checks = tuple(ctr_checks)
        # compiled (or loaded from numba's cache) before the loop: no frame staged, nothing changes
        drain_kernel(I, F, B, 0, 0, 0.0)
        fill_kernel(I.copy(), F.copy(), 0.0)
        drain_fill_kernel(I.copy(), F.copy(), B.copy(), 0, 0.0)
