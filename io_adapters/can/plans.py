"""What the codec works out once per frame when it is built, so that encode and decode do only the
per-frame work: ``TxPlan`` (encode) and ``RxPlan`` (decode). See io_adapters/can/codec.py for why
(the per-period cost) and for the contract both keep (cantools packs and unpacks every payload).
Not RT-safe to build.
"""
from __future__ import annotations

from io_adapters.can.dbc import FrameSpec

__all__ = ["TxPlan", "RxPlan"]


#: integer signals up to this many bits have their cantools conversion checked for identity on every raw value
_IDENTITY_CHECK_BITS = 8


def _simple_codecs(m):
    """cantools' compiled codecs of a message without multiplexers (None for multiplexed or container
    messages, which keep going through Message.encode / Message.decode with scaling)."""
    codecs = getattr(m, "_codecs", None)
    if codecs is None or codecs["multiplexers"] or m.is_container:
        return None
    return codecs


class TxPlan:
    """What encode needs of one frame, resolved when the codec is built (see the module docstring).

    For a frame without multiplexers encode does what cantools' ``encode_data`` does for numeric values,
    with the message's own objects: ``conversion.numeric_scaled_to_raw`` per signal (looked up in a table
    evaluated at build time for the E2E fields and enumerations), then the message's compiled bitstruct
    formats pack the raw values. The bit packing stays cantools'; what is saved is its per-signal type
    dispatch, two call layers and the dicts it allocates."""

    __slots__ = ("spec", "checks", "vals", "raw", "to_raw", "crc_raw", "counter_raw", "pack_be", "pack_le", "length")

    def __init__(self, spec: FrameSpec) -> None:
        m = spec.message
        self.spec = spec
        # (name, choices, minimum, maximum, SignalSpec): the spec only for the reject text
        self.checks = tuple((s.name, s.choices, s.minimum, s.maximum, s) for s in spec.signals)
        self.vals = {s.name: 0 for s in spec.signals}     # validated physical values (fallback path)
        if spec.protected:
            self.vals["CRC"] = 0
            self.vals["Counter"] = 0
        self.length = m.length
        codecs = _simple_codecs(m)
        self.pack_be = self.pack_le = None
        if codecs is None:
            return
        conv = {s.name: s.conversion for s in m.signals}
        to_raw = []
        for s in spec.signals:
            f = conv[s.name].numeric_scaled_to_raw
            # an enumeration carries one of a few integers: cantools' conversion of each, evaluated once
            to_raw.append((s.name, {c: f(c) for c in s.choices} if s.choices is not None else None, f))
        self.to_raw = tuple(to_raw)
        if spec.protected:
            self.crc_raw = conv["CRC"].numeric_scaled_to_raw(0)
            self.counter_raw = tuple(conv["Counter"].numeric_scaled_to_raw(c) for c in range(16))
        self.raw = dict.fromkeys(conv, 0)
        self.pack_be = codecs["formats"].big_endian.pack
        self.pack_le = codecs["formats"].little_endian.pack


class RxPlan:
    """What decode needs of one frame, resolved when the codec is built.

    For a frame without multiplexers decode asks ``Message.decode`` for the raw values (scaling=False)
    and applies each signal's ``conversion.raw_to_scaled`` itself, except where that conversion was
    checked at build time, over every raw value, to be the identity (integer signals of up to 8 bits with
    scale 1 and offset 0: the E2E fields, enums, status bits). The result is what
    ``Message.decode(scaling=True)`` returns, value for value and type for type. Message.decode itself
    stays in the path (it is the cantools entry point the decode_error contract is tested on)."""

    __slots__ = ("spec", "name", "dlc", "checks", "data_id", "crc_index", "chk", "scalers")

    def __init__(self, spec: FrameSpec, chk) -> None:
        m = spec.message
        self.spec = spec
        self.name = spec.name
        self.dlc = spec.dlc
        checks = []
        for s in spec.signals:
            tol = 0.5 * abs(s.scale)   # same expression as the check it replaces: identical floats
            checks.append((s.name, s.choices, s.minimum - tol, s.maximum + tol, s))
        self.checks = tuple(checks)
        self.data_id = spec.data_id
        self.crc_index = spec.crc_index
        self.chk = chk
        self.scalers = None            # None: Message.decode(scaling=True)
        if _simple_codecs(m) is None:
            return
        scalers = []
        for s in m.signals:
            f = s.conversion.raw_to_scaled
            if not s.is_float and s.length <= _IDENTITY_CHECK_BITS:
                lo, hi = (-(1 << (s.length - 1)), 1 << (s.length - 1)) if s.is_signed else (0, 1 << s.length)
                if all(type(f(r, False)) is int and f(r, False) == r for r in range(lo, hi)):
                    continue   # checked for every raw value: the raw value is the scaled one
            scalers.append((s.name, f))
        self.scalers = tuple(scalers)
