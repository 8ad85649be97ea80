"""Per-frame encode/decode plans generated from the DBC when a codec is built: ``TxPlan`` (encode) and
``RxPlan`` (decode). Not RT-safe to build; the generated functions are the codec's hot path.

Why generated: a 2 ms period encodes 3-4 frames and decodes 7-8, and going through cantools' generic
``encode``/``decode`` (signal dicts, per-signal type dispatch, bitstruct's format interpreter, then the
E2E CRC as a Python loop) costs ~10-20 us per frame. What the DBC fixes -- bit positions, masks, byte
order, sign, scale, offset, the E2E Data ID, which checks can fail at all -- is therefore written out
once per frame as the source of one small Python function, compiled with ``compile``/``exec`` (the way
``collections.namedtuple`` and ``dataclasses`` build their methods), with the frame's constants bound as
the function's globals. The functions reproduce cantools exactly:

* decode: the payload as one integer, ``x = int.from_bytes(d, "little")`` (and ``"big"`` for
  big-endian signals); a little-endian signal starting at bit ``s`` with ``n`` bits is
  ``raw = (x >> s) & (2**n - 1)``; a big-endian (Motorola) signal whose first bit in network order is
  ``b = 8*(start//8) + 7 - start%8`` is ``raw = (y >> (8*L - b - n)) & mask`` (cantools ``start_bit``);
  signed: ``raw - 2**n`` when the sign bit is set; scaled as cantools' conversion does:
  ``raw * scale + offset`` (LinearConversion, same expression, same float operations), the raw integer
  (IdentityConversion), or the conversion's own ``raw_to_scaled`` (anything else);
* encode: the raw value is cantools' ``numeric_scaled_to_raw`` written out (``round((v - offset) /
  scale)`` or ``round(v)``; enumerations through a table of the conversion's own results), a raw value
  that does not fit its bits is an error as in bitstruct, the fields are OR-ed into one integer;
* the E2E CRC (io_adapters/can/e2e.py ``e2e_crc``) is unrolled: the Data ID part is a constant per
  frame, then one table lookup per payload byte;
* value checks the DBC makes impossible to fail are left out (a 4-bit status with range [0|15], an
  enumeration listing every raw value): the scaled extremes of the raw range are inside the widened
  limits, and ``raw * scale + offset`` is monotonic in ``raw``.

Frames with multiplexers, containers or IEEE float signals, and E2E fields that are not plain integers,
have no generated functions (``TxPlan.pack`` / ``RxPlan.unpack`` None): the codec sends them through
cantools' ``Message.encode`` / ``Message.decode``. tests/test_codec_plans.py proves the generated
functions identical to cantools on every frame and signal of config/hoist.dbc and of a DBC with
big-endian, signed, offset and integer-scaled signals; ``benchmarks/bench_codec.py --prove 100000`` does
the same on 100,000 fuzzed frames through the whole codec (values, reject reasons, counters).
"""
from __future__ import annotations

import math

from cantools.database.conversion import IdentityConversion, LinearConversion, NamedSignalConversion

from io_adapters.can import e2e
from io_adapters.can.dbc import FrameSpec

__all__ = ["TxPlan", "RxPlan", "RawOverflow", "generated_source"]


class RawOverflow(OverflowError):
    """A validated value whose raw value does not fit its bits (bitstruct's OverflowError under cantools).
    Its own class: the codec has taken the frame's counter by then, as on the cantools path."""

_NUM = (int, float)
#: largest raw range whose enumeration coverage is checked value by value
_ENUM_SPAN_CHECK = 1 << 12


def _generatable(m) -> bool:
    """Whether the frame's layout has generated functions (see the module docstring)."""
    codecs = getattr(m, "_codecs", None)
    if codecs is None or codecs["multiplexers"] or m.is_container:
        return False
    return all(not s.is_float and not s.is_multiplexer and s.multiplexer_ids is None for s in m.signals)


class _Field:
    """One signal's bit layout and conversion, as the generated source needs it."""

    def __init__(self, k: int, s, length: int) -> None:
        self.k = k
        self.name = s.name
        self.n = s.length
        self.mask = (1 << s.length) - 1
        self.signed = bool(s.is_signed)
        self.little = s.byte_order == "little_endian"
        if self.little:
            self.shift = s.start
        else:
            b = 8 * (s.start // 8) + (7 - s.start % 8)     # cantools.database.utils.start_bit
            self.shift = 8 * length - b - s.length
        c = s.conversion
        # a value table does not change the numbers (decode_choices=False): its inner conversion does
        self.conv = c._conversion if type(c) is NamedSignalConversion else c
        self.rlo, self.rhi = ((-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if self.signed
                              else (0, (1 << s.length) - 1))

    def raw_expr(self, x: str, y: str) -> str:
        src = y if not self.little else x
        e = f"(({src} >> {self.shift}) & {self.mask})" if self.shift else f"({src} & {self.mask})"
        if self.signed:
            # two's complement of the n-bit field, the field evaluated once
            t = f"t{self.k}"
            e = f"({t} - {1 << self.n} if ({t} := {e}) >= {1 << (self.n - 1)} else {t})"
        return e

    def scaled_expr(self, raw: str) -> str:
        c, k = self.conv, self.k
        if type(c) is IdentityConversion and not c.is_float:
            return raw
        if type(c) is LinearConversion:
            return f"{raw} * S{k} + O{k}"          # cantools LinearConversion.raw_to_scaled
        return f"F{k}({raw}, False)"


def _crc_expr(data_id: int, positions, byte: str) -> str:
    """Unrolled e2e.e2e_crc: the Data ID bytes folded into a constant, one lookup per payload byte."""
    t = e2e._TABLE
    k = t[t[e2e.E2E_CRC_INIT ^ (data_id & 0xFF)] ^ ((data_id >> 8) & 0xFF)]
    e = str(k)
    for i in positions:
        e = f"T[{e} ^ {byte.format(i)}]"
    return f"({e} ^ {e2e.E2E_CRC_XOROUT})" if e2e.E2E_CRC_XOROUT else e


def _always_passes(fl: _Field, lo: float, hi: float, choices) -> bool:
    """Whether the check of this signal cannot fail on any raw value of its bits (see the docstring)."""
    f = fl.conv.raw_to_scaled
    if choices is not None:
        span = fl.rhi - fl.rlo + 1
        return span <= _ENUM_SPAN_CHECK and all(f(r, False) in choices for r in range(fl.rlo, fl.rhi + 1))
    a, b = f(fl.rlo, False), f(fl.rhi, False)
    return isinstance(a, _NUM) and isinstance(b, _NUM) and lo <= min(a, b) and max(a, b) <= hi


def _always_fits(fl: _Field, lo: float, hi: float, table) -> bool:
    """Whether every value the encode checks admit has a raw value inside the field's bits: the listed
    raw values of an enumeration, else the raw values of the two limits (the conversion is monotonic)."""
    if table is not None:
        return all(isinstance(r, int) and fl.rlo <= r <= fl.rhi for r in table.values())
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return False
    try:
        a, b = fl.conv.numeric_scaled_to_raw(lo), fl.conv.numeric_scaled_to_raw(hi)
    except (ArithmeticError, ValueError, TypeError):
        return False
    return fl.rlo <= min(a, b) and max(a, b) <= fl.rhi


def _compile(name: str, src: str, env: dict):
    env = dict(env)
    exec(compile(src, f"<plan {name}>", "exec"), env)
    return env[name]


class RxPlan:
    """What decode needs of one frame. ``unpack(d)`` (generated; None for the cantools fallback) takes the
    payload (bytes or bytearray of the DBC length) and returns ``(crc, crc_expected, counter, values,
    bad)``: the CRC and counter fields (-1 for an unprotected frame), the data-signal dict in DBC order
    and the first failing value check ``(reason, signal, value, allowed)`` or None."""

    __slots__ = ("spec", "name", "dlc", "checks", "data_id", "crc_index", "chk", "unpack", "source", "_parts")

    def __init__(self, spec: FrameSpec, chk) -> None:
        m = spec.message
        self.spec = spec
        self.name = spec.name
        self.dlc = spec.dlc
        checks = []
        for s in spec.signals:
            tol = 0.5 * abs(s.scale)   # a value encoded exactly at a limit may round by half a step
            checks.append((s.name, s.choices, s.minimum - tol, s.maximum + tol, s))
        self.checks = tuple(checks)
        self.data_id = spec.data_id
        self.crc_index = spec.crc_index
        self.chk = chk
        self.unpack = None
        self.source = None
        self._parts = None
        if not _generatable(m):
            return
        L = m.length
        fields = {s.name: _Field(k, s, L) for k, s in enumerate(m.signals)}
        if spec.protected and not all(type(fields[n].conv) is IdentityConversion for n in ("CRC", "Counter")):
            return
        env = {"T": e2e._TABLE, "_from": int.from_bytes}
        lines = ["def unpack(d):"]
        if any(f.little for f in fields.values()):
            lines.append("    x = _from(d, 'little')")
        if any(not f.little for f in fields.values()):
            lines.append("    y = _from(d, 'big')")
        names = []
        for s in spec.signals:
            fl = fields[s.name]
            env[f"S{fl.k}"], env[f"O{fl.k}"] = getattr(fl.conv, "scale", 1), getattr(fl.conv, "offset", 0)
            env[f"F{fl.k}"] = fl.conv.raw_to_scaled
            lines.append(f"    v{fl.k} = {fl.scaled_expr(fl.raw_expr('x', 'y'))}")
            names.append(f"{s.name!r}: v{fl.k}")
        head = lines[1:]    # the payload read and the scaled values (the Python drain of tests/oracles/python_drain.py)
        conds = []          # the value checks that can fail, in DBC order
        lines.append("    vals = {" + ", ".join(names) + "}")
        first = True
        for sname, choices, lo, hi, s in checks:
            fl = fields[sname]
            if _always_passes(fl, lo, hi, choices):
                continue
            k = fl.k
            env[f"A{k}"] = s.allowed
            if choices is not None:
                env[f"C{k}"] = choices
                cond, reason = f"v{k} not in C{k}", "invalid_enum"
            else:
                env[f"L{k}"], env[f"H{k}"] = lo, hi
                cond, reason = f"v{k} < L{k} or v{k} > H{k}", "out_of_range"
            lines.append(f"    {'if' if first else 'elif'} {cond}: bad = ({reason!r}, {sname!r}, v{k}, A{k})")
            conds.append(cond)
            first = False
        lines.append("    else: bad = None" if not first else "    bad = None")
        e2e_src = None
        if spec.protected:
            crc, ctr = fields["CRC"], fields["Counter"]
            pos = [i for i in range(L) if i != spec.crc_index]
            e2e_src = (crc.raw_expr('x', 'y'), _crc_expr(spec.data_id, pos, 'd[{}]'), ctr.raw_expr('x', 'y'))
            lines.append(f"    return ({e2e_src[0]}, {e2e_src[1]}, {e2e_src[2]}, vals, bad)")
        else:
            lines.append("    return -1, -1, -1, vals, bad")
        self.source = "\n".join(lines) + "\n"
        self.unpack = _compile("unpack", self.source, env)
        # the parts of the source, for the receiver's Python reference drain (tests/oracles/python_drain.py);
        # the receiver's own path is compiled from the same layout (io_adapters/can/rx_kernel.py)
        self._parts = (head, conds, e2e_src, [f"v{fields[s.name].k}" for s in spec.signals], env)


class TxPlan:
    """What encode needs of one frame. ``pack(values, counter, crc_xor)`` (generated; None for the
    cantools fallback) validates the data signals of ``values`` in DBC order exactly as the codec's
    contract says (missing, non-finite, enumeration, range) and returns ``(payload, None)`` with the
    counter and the CRC (XOR ``crc_xor``) filled in, or ``(None, (reason, signal, value, allowed))``.
    A raw value that does not fit its bits raises RawOverflow, as bitstruct raises under cantools."""

    __slots__ = ("spec", "checks", "vals", "length", "pack", "source", "frame_id", "extended", "protected", "c_next",
                 "c_last")

    def __init__(self, spec: FrameSpec) -> None:
        m = spec.message
        self.spec = spec
        # (name, choices, minimum, maximum, SignalSpec): the fallback path's checks
        self.checks = tuple((s.name, s.choices, s.minimum, s.maximum, s) for s in spec.signals)
        self.vals = {s.name: 0 for s in spec.signals}     # validated physical values (fallback path)
        if spec.protected:
            self.vals["CRC"] = 0
            self.vals["Counter"] = 0
        self.length = m.length
        self.frame_id, self.extended, self.protected = spec.frame_id, spec.extended, spec.protected
        self.c_next = 0       # the alive counter of the next frame sent in sequence (the codec's transmit state)
        self.c_last = -1      # the counter of the last frame sent (-1: none yet)
        self.pack = None
        self.source = None
        if not _generatable(m):
            return
        L = m.length
        fields = {s.name: _Field(k, s, L) for k, s in enumerate(m.signals)}
        if spec.protected and not all(type(fields[n].conv) is IdentityConversion for n in ("CRC", "Counter")):
            return
        env = {"T": e2e._TABLE, "RawOverflow": RawOverflow, "_NUM": _NUM, "_isfinite": math.isfinite, "_from": int.from_bytes,
               "_bytearray": bytearray}
        lines = ["def pack(values, c, crc_xor):"]
        terms_le, terms_be = [], []
        for sname, choices, lo, hi, s in self.checks:
            fl = fields[sname]
            k = fl.k
            env[f"A{k}"] = s.allowed
            # the first test admits what the exact checks below admit with the same raw value (a number in
            # range, a listed enumeration value): those then run only for the values they refuse
            lines += [f"    if {sname!r} not in values: return None, ('missing_signal', {sname!r}, None, A{k})",
                      f"    v = values[{sname!r}]"]
            exact = ["        if isinstance(v, bool): v = int(v)",
                     f"        if not isinstance(v, _NUM) or not _isfinite(v): return None, ('non_finite', {sname!r}, v, A{k})"]
            conv = fl.conv
            if choices is not None:
                # cantools' conversion of each listed value, evaluated once
                env[f"C{k}"] = {c: conv.numeric_scaled_to_raw(c) for c in choices}
                lines += [f"    r = C{k}.get(v) if isinstance(v, _NUM) else None",
                          "    if r is None:"]
                lines += exact + [
                    f"        if v != int(v) or int(v) not in C{k}: return None, ('invalid_enum', {sname!r}, v, A{k})",
                    f"        r = C{k}[int(v)]"]
            else:
                env[f"L{k}"], env[f"H{k}"] = lo, hi
                if type(conv) is LinearConversion:
                    env[f"S{k}"], env[f"O{k}"] = conv.scale, conv.offset
                    to_raw = f"round((v - O{k}) / S{k})"     # LinearConversion.numeric_scaled_to_raw
                elif type(conv) is IdentityConversion:
                    to_raw = "round(v)"
                else:
                    env[f"F{k}"] = conv.numeric_scaled_to_raw
                    to_raw = f"F{k}(v)"
                lines += [f"    t = v.__class__",
                          f"    if (t is not float and t is not int) or not (L{k} <= v <= H{k}):"]
                lines += exact + [f"        if not (L{k} <= v <= H{k}): return None, ('out_of_range', {sname!r}, v, A{k})"]
                lines.append(f"    r = {to_raw}")
            if not _always_fits(fl, lo, hi, env.get(f"C{k}") if choices is not None else None):
                lines.append(f"    if r < {fl.rlo} or r > {fl.rhi}: "
                             f"raise RawOverflow({sname!r} + ' raw value ' + str(r) + ' does not fit {fl.n} bits')")
            lines.append(f"    r{k} = r")
            term = f"((r{k} & {fl.mask}) << {fl.shift})" if fl.signed else f"(r{k} << {fl.shift})"
            (terms_le if fl.little else terms_be).append(term)
        if spec.protected:
            ctr = fields["Counter"]
            (terms_le if ctr.little else terms_be).append(f"(c << {ctr.shift})")
        le = " | ".join(terms_le) or "0"
        if terms_be:
            lines.append(f"    x = ({le}) | _from(({' | '.join(terms_be)}).to_bytes({L}, 'big'), 'little')")
        else:
            lines.append(f"    x = {le}")
        if spec.protected:
            pos = [i for i in range(L) if i != spec.crc_index]
            lines += [f"    b = x.to_bytes({L}, 'little')",
                      "    data = _bytearray(b)",
                      f"    data[{spec.crc_index}] = ({_crc_expr(spec.data_id, pos, 'b[{}]')} ^ crc_xor) & 255",
                      "    return data, None"]
        else:
            lines.append(f"    return _bytearray(x.to_bytes({L}, 'little')), None")
        self.source = "\n".join(lines) + "\n"
        self.pack = _compile("pack", self.source, env)


def generated_source(plan) -> str | None:
    """The generated source of a TxPlan or RxPlan (None for the cantools fallback): for review and tests."""
    return plan.source
