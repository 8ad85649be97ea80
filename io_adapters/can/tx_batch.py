"""``TxBatch``: a fixed set of transmit frames encoded together in one compiled call.

The DriverAdapter sends both current set-points every control period. Through ``FrameCodec.encode`` each
costs ~3.8 us of Python (the generated ``TxPlan.pack``: the values' dict, the checks, the packing, the
unrolled CRC; then the message). Here the frames' layouts are read once from the same plans (bit
positions, scale, offset, limits, enumerations, the E2E Data ID folded into the CRC's start value) into
two tables, and ``pack_batch`` (numba) packs every frame of the batch from a float64 row of values per
frame in one call: for each data signal in DBC order

    v in [minimum, maximum]          (an enumeration: v one of its listed values)
    raw = round((v - offset) / scale) (ties to even, as Python's round; IdentityConversion: round(v))
    x  |= (raw & mask) << shift       (the raw value must fit its bits)

then the alive counter into its field, the little-endian bytes of x, and the CRC over every byte but the
CRC's (e2e.py ``e2e_crc``: table CRC-8/SAE-J1850 from the folded Data ID). A frame the kernel does not
pack (a value out of range, not finite, not listed, a raw value that does not fit) goes through
``FrameCodec.encode`` with the same values, which refuses it with its reason and counts it exactly as
before: the batch only ever takes the frames ``pack`` would accept, and packs them to the same bytes
(tests/test_tx_batch.py holds the two to each other and to cantools on random and boundary values).
The codec's transmit state (each plan's ``c_next`` / ``c_last`` alive counter) stays the one truth.

A frame qualifies when its plan has a generated ``pack``, every signal is little-endian with a linear
(float or integer scale), identity or enumerated conversion, and the frame is at most 8 bytes; ``TxBatch.supports`` says which. Not RT-safe to
build; ``encode`` is RT-safe (no validation, one compiled call, one payload and, unless the bus copies
every frame it sends, one message per frame).
"""
from __future__ import annotations

import numba
import numpy as np
from cantools.database.conversion import IdentityConversion, LinearConversion, LinearIntegerConversion

from io_adapters.can import e2e
from io_adapters.can.message import FrameMessage
from io_adapters.can.plans import _Field

__all__ = ["TxBatch"]

# int table, per frame: header then per signal SIG_I columns, then the listed raw values of enumerations
H_LEN, H_NSIG, H_PROT, H_CRCI, H_CRCK, H_CTRS, H_XOROUT, H_CTR, H_XOR = range(9)
N_HEAD = 9
S_SHIFT, S_MASK, S_KIND, S_COFF, S_CN, S_RLO, S_RHI = range(7)
SIG_I = 7
# float table, per signal: scale, offset, minimum, maximum; then the listed values of enumerations
F_SCALE, F_OFFSET, F_LO, F_HI = range(4)
SIG_F = 4
K_LINEAR, K_IDENTITY, K_CHOICES = 0, 1, 2

_NEXT = tuple(e2e.next_counter(c) for c in range(16))


@numba.njit(cache=True)
def pack_batch(I, F, T, V, out):
    """Pack frame f of the batch from V[f, :nsig] (data-signal values in DBC order) with alive counter
    I[f, H_CTR] and CRC XOR I[f, H_XOR] into out[f, :length] (tables I, F: see the module; T the CRC-8
    table).
    Returns the mask of frames not packed (bit f: a value the encoder's checks refuse or a raw value
    that does not fit; out[f] is then unchanged). RT-safe."""
    failed = 0
    nf = I.shape[0]
    for f in range(nf):
        L = I[f, H_LEN]
        x = np.uint64(0)
        ok = True
        for j in range(I[f, H_NSIG]):
            o = N_HEAD + SIG_I * j
            q = SIG_F * j
            v = V[f, j]
            kind = I[f, o + S_KIND]
            if kind == K_CHOICES:
                r = np.int64(0)
                hit = False
                c0 = I[f, o + S_COFF]
                for c in range(c0, c0 + I[f, o + S_CN]):
                    if F[f, c] == v:
                        r = I[f, c]
                        hit = True
                        break
                if not hit:
                    ok = False
                    break
            else:
                # the checks the encoder admits without its exact path: a number within the limits
                if not (F[f, q + F_LO] <= v <= F[f, q + F_HI]):
                    ok = False
                    break
                if kind == K_LINEAR:
                    # raw = round((v - offset) / scale), ties to even (LinearConversion.numeric_scaled_to_raw)
                    r = np.int64(np.rint((v - F[f, q + F_OFFSET]) / F[f, q + F_SCALE]))
                else:
                    r = np.int64(np.rint(v))
            if r < I[f, o + S_RLO] or r > I[f, o + S_RHI]:
                ok = False
                break
            x |= np.uint64(r & I[f, o + S_MASK]) << np.uint64(I[f, o + S_SHIFT])
        if not ok:
            failed |= 1 << f
            continue
        if I[f, H_PROT]:
            x |= np.uint64(I[f, H_CTR]) << np.uint64(I[f, H_CTRS])
        for i in range(L):
            out[f, i] = np.uint8((x >> np.uint64(8 * i)) & np.uint64(255))
        if I[f, H_PROT]:
            ci = I[f, H_CRCI]
            crc = I[f, H_CRCK]
            for i in range(L):
                if i != ci:
                    crc = T[crc ^ out[f, i]]
            out[f, ci] = np.uint8((crc ^ I[f, H_XOROUT] ^ I[f, H_XOR]) & 255)
    return failed


def _layout(plan):
    """(int row, float row, enumeration raws, enumeration values) of one plan, or None when the frame does
    not qualify (see the module docstring). Not RT-safe."""
    spec = plan.spec
    m = spec.message
    if plan.pack is None or m.length > 8:
        return None
    fields = {s.name: _Field(k, s, m.length) for k, s in enumerate(m.signals)}
    if not all(fl.little for fl in fields.values()):
        return None
    ints, flts, craw, cval = [], [], [], []
    for sname, choices, lo, hi, s in plan.checks:
        fl = fields[sname]
        conv = fl.conv
        if choices is not None:
            table = {c: conv.numeric_scaled_to_raw(c) for c in choices}
            if not all(isinstance(r, int) for r in table.values()):
                return None
            kind, listed = K_CHOICES, sorted(table.items())
        elif type(conv) is LinearConversion or type(conv) is LinearIntegerConversion:
            # LinearIntegerConversion divides exactly when it can (divmod): for raw values below 2**53 that
            # is the same integer as rounding the quotient
            if max(-fl.rlo, fl.rhi) >= 1 << 53:
                return None
            kind, listed = K_LINEAR, []
        elif type(conv) is IdentityConversion:
            kind, listed = K_IDENTITY, []
        else:
            return None
        ints.append([fl.shift, fl.mask, kind, len(craw), len(listed), fl.rlo, fl.rhi])
        flts.append([float(getattr(conv, "scale", 1.0)), float(getattr(conv, "offset", 0.0)), float(lo), float(hi)])
        cval += [float(c) for c, _ in listed]
        craw += [int(r) for _, r in listed]
    if spec.protected:
        t = e2e._TABLE
        k = t[t[e2e.E2E_CRC_INIT ^ (spec.data_id & 0xFF)] ^ ((spec.data_id >> 8) & 0xFF)]
        head = [m.length, len(ints), 1, spec.crc_index, k, fields["Counter"].shift, e2e.E2E_CRC_XOROUT, 0, 0]
    else:
        head = [m.length, len(ints), 0, -1, 0, 0, 0, 0, 0]
    return head + [v for row in ints for v in row], [v for row in flts for v in row], craw, cval


class TxBatch:
    """Frames ``names`` of ``codec`` encoded in one compiled call: write the values of frame f into
    ``values[f, :]`` (its data signals in DBC order; ``signals[f]`` names them), then ``encode(now)``
    returns the messages in ``names`` order (None for a frame the codec refused, counted there as always).
    ``reuse``: the bus copies every frame it sends (python-can virtual, SocketCAN, UDP multicast), so each
    frame's message object is kept and only its payload and timestamp change. Not RT-safe to build."""

    def __init__(self, codec, names, reuse: bool = False) -> None:
        plans = [codec._tx_plan[n] for n in names]
        rows = []
        for n, p in zip(names, plans):
            lay = _layout(p)
            if lay is None:
                raise ValueError(f"TxBatch: frame {n} has no compiled layout (a big-endian, float, multiplexed "
                                 "or longer than 8-byte frame): send it through FrameCodec.encode")
            rows.append(lay)
        nf = len(names)
        nsig = max(len(p.checks) for p in plans)
        # the enumerations' listed raws (int table) and values (float table) at the same columns, after
        # the widest frame's rows
        cbase = max(max(len(r[0]) for r in rows), SIG_F * nsig)
        width = cbase + max(len(r[2]) for r in rows)
        self.I = np.zeros((nf, width), dtype=np.int64)
        self.F = np.zeros((nf, width))
        for f, (irow, frow, craw, cval) in enumerate(rows):
            self.I[f, :len(irow)] = irow
            self.F[f, :len(frow)] = frow
            for j in range(irow[H_NSIG]):
                self.I[f, N_HEAD + SIG_I * j + S_COFF] += cbase
            self.I[f, cbase:cbase + len(craw)] = craw
            self.F[f, cbase:cbase + len(cval)] = cval
        self.T = np.asarray(e2e._TABLE, dtype=np.int64)
        self.values = np.zeros((nf, nsig))
        # the payloads, written by the kernel into one buffer that each frame's payload is sliced from
        self._buf = bytearray(8 * nf)
        self.out = np.frombuffer(self._buf, dtype=np.uint8).reshape(nf, 8)
        self.names = tuple(names)
        self.signals = tuple(tuple(c[0] for c in p.checks) for p in plans)
        self.codec = codec
        self.reuse = bool(reuse)
        self._plans = tuple(plans)
        # per frame: (index, plan, payload slice, message kept for reuse or None)
        self._rows = tuple((f, p, 8 * f, 8 * f + p.length,
                            FrameMessage.data_frame(p.frame_id, p.extended, bytearray(p.length), p.length, 0.0)
                            if reuse else None) for f, p in enumerate(plans))
        self._counters = tuple((f, p) for f, p in enumerate(plans))
        self._result = [None] * nf
        self.refused = 0      # frames the kernel left to FrameCodec.encode (see stats of the codec for why)
        pack_batch(self.I, self.F, self.T, self.values, self.out)   # compile / load before the loop

    @staticmethod
    def supports(codec, name: str) -> bool:
        """Whether frame ``name`` can be in a batch. Not RT-safe."""
        p = codec._tx_plan.get(name)
        return p is not None and _layout(p) is not None

    def encode(self, now: float) -> list:
        """The batch's messages for the values now in ``values`` (alive counters advanced as by
        FrameCodec.encode; a refused frame None, counted by the codec). The list is reused. RT-safe."""
        I = self.I
        for f, p in self._counters:
            I[f, H_CTR] = p.c_next
        failed = pack_batch(I, self.F, self.T, self.values, self.out)
        buf, res = self._buf, self._result
        n = 0
        for f, p, lo, hi, m in self._rows:
            if failed and failed >> f & 1:
                # the encoder's exact path: its reason counted, the counter taken as it takes it
                self.refused += 1
                res[f] = self.codec.encode(self.names[f], dict(zip(self.signals[f], self.values[f].tolist())), None, 0,
                                           now)
                continue
            if p.protected:
                c = p.c_next
                p.c_last = c
                p.c_next = _NEXT[c]
            n += 1
            if m is None:
                res[f] = FrameMessage.data_frame(p.frame_id, p.extended, buf[lo:hi], hi - lo, now)
            else:
                m.data = buf[lo:hi]
                m.timestamp = now
                res[f] = m
        self.codec.encoded += n
        return res
