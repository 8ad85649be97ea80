"""End-to-end protection in the style of AUTOSAR E2E Profile 1 (docs/can-bus.md, "E2E profile").

CRC: CRC-8/SAE-J1850 polynomial 0x1D, MSB first (no reflection). The catalogue variant CRC-8/SAE-J1850
uses init 0xFF and final XOR 0xFF (check value over ASCII "123456789": 0x4B); E2E Profile 1 uses the
same polynomial with start value 0x00 and final XOR 0x00 (that variant is the catalogue's CRC-8/GSM-A,
check value 0x37). ``crc8_sae_j1850`` takes both as parameters; its defaults are the catalogue's.

Protected frame (all safety frames of config/hoist.dbc):

* byte 0: CRC (8 bits);
* bits 8..11 (low nibble of byte 1): alive counter 0..14, incremented by one per sent frame and
  wrapping 14 -> 0; the value 15 is never sent (invalid);
* CRC = CRC8(init 0x00, xorout 0x00) over the 16-bit Data ID, low byte first then high byte (Profile 1
  mode "DATAID_BOTH"), followed by all payload bytes in order except the CRC byte itself.

Receiver state machine (``CounterCheck``, per Data ID), delta = (counter - last) mod 15:

* first frame after start or ``reset()``: INITIAL, accepted, counter stored;
* delta == 1: OK;
* 2 <= delta <= max_delta: OK_SOME_LOST (accepted; delta - 1 frames lost, counted);
* delta == 0: REPEATED (rejected, state unchanged);
* delta > max_delta: WRONG_SEQUENCE (rejected; the receiver re-synchronises on this counter, so the next
  consecutive frame is OK again);
* counter 15: INVALID_COUNTER (rejected, state unchanged);
* the CRC is checked before the counter; WRONG_CRC leaves the counter state unchanged.

The default max_delta = 1 is Profile 1's strict setting: any lost frame is a fault. Everything here is
plain Python integer arithmetic, allocation-free per call except for Python int objects, and never raises
on byte input of any length.
"""
from __future__ import annotations

__all__ = [
    "CRC8_POLY", "E2E_CRC_INIT", "E2E_CRC_XOROUT", "COUNTER_MAX", "COUNTER_MODULO",
    "crc8_sae_j1850", "crc8_update", "e2e_crc", "CounterCheck", "next_counter",
    "INITIAL", "OK", "OK_SOME_LOST", "REPEATED", "WRONG_SEQUENCE", "WRONG_CRC", "INVALID_COUNTER", "STATUS_NAMES",
]

CRC8_POLY = 0x1D
E2E_CRC_INIT = 0x00
E2E_CRC_XOROUT = 0x00
COUNTER_MAX = 14        # counters run 0..14
COUNTER_MODULO = 15     # 15 is invalid

INITIAL, OK, OK_SOME_LOST, REPEATED, WRONG_SEQUENCE, WRONG_CRC, INVALID_COUNTER = range(7)
STATUS_NAMES = ("initial", "ok", "ok_some_lost", "counter_repeated", "counter_skipped", "crc", "counter_invalid")
#: statuses whose frame is accepted
ACCEPTED = frozenset((INITIAL, OK, OK_SOME_LOST))


def _make_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_TABLE = _make_table(CRC8_POLY)
#: types e2e_crc may slice (bytes-like sequences of ints 0..255)
_SLICEABLE = (bytes, bytearray)


def crc8_update(crc: int, data) -> int:
    """Raw CRC-8 (poly 0x1D, MSB first) register update over ``data`` (bytes-like or iterable of ints
    0..255), no init and no final XOR applied. Chains: crc8_update(crc8_update(c, a), b) == crc8_update(c, a + b)."""
    t = _TABLE
    for b in data:
        crc = t[crc ^ b]
    return crc


def crc8_sae_j1850(data, init: int = 0xFF, xorout: int = 0xFF) -> int:
    """CRC-8/SAE-J1850 of ``data``. Defaults are the catalogue variant (init 0xFF, xorout 0xFF,
    check("123456789") = 0x4B); E2E Profile 1 uses init 0x00, xorout 0x00 (check = 0x37)."""
    return crc8_update(init & 0xFF, data) ^ (xorout & 0xFF)


def e2e_crc(data_id: int, data, crc_index: int = 0) -> int:
    """Profile-1 CRC of a frame: CRC8(init 0x00, xorout 0x00) over Data ID low byte, Data ID high byte,
    then every byte of ``data`` except ``data[crc_index]``."""
    t = _TABLE
    crc = t[E2E_CRC_INIT ^ (data_id & 0xFF)]
    crc = t[crc ^ ((data_id >> 8) & 0xFF)]
    if crc_index >= 0 and type(data) in _SLICEABLE:
        # hot path (every frame, both directions): two slice loops instead of an index test per byte;
        # slicing past the end gives an empty tail, so crc_index >= len(data) still covers every byte
        if crc_index:
            for b in data[:crc_index]:
                crc = t[crc ^ b]
        for b in data[crc_index + 1:]:
            crc = t[crc ^ b]
        return crc ^ E2E_CRC_XOROUT
    for i, b in enumerate(data):   # any other iterable of ints, or a negative index (skips nothing)
        if i != crc_index:
            crc = t[crc ^ b]
    return crc ^ E2E_CRC_XOROUT


def next_counter(counter: int) -> int:
    """Alive counter successor: 0, 1, ..., 14, 0, ..."""
    return 0 if counter >= COUNTER_MAX else counter + 1


class CounterCheck:
    """Receiver-side alive-counter state machine for one Data ID (see the module docstring)."""

    __slots__ = ("max_delta", "last", "lost")

    def __init__(self, max_delta: int = 1) -> None:
        if not (isinstance(max_delta, int) and 1 <= max_delta <= COUNTER_MAX):
            raise ValueError(f"max_delta = {max_delta!r}: allowed an integer in [1, {COUNTER_MAX}]")
        self.max_delta = max_delta
        self.last = -1          # -1: no frame seen yet
        self.lost = 0           # frames lost in OK_SOME_LOST receptions (cumulative)

    def reset(self) -> None:
        self.last = -1

    def check(self, counter: int, crc_ok: bool = True) -> int:
        """Status of a received frame with alive counter ``counter`` and CRC verdict ``crc_ok``."""
        if not crc_ok:
            return WRONG_CRC
        if not (0 <= counter <= COUNTER_MAX):
            return INVALID_COUNTER
        last = self.last
        if last < 0:
            self.last = counter
            return INITIAL
        delta = (counter - last) % COUNTER_MODULO
        if delta == 0:
            return REPEATED
        self.last = counter
        if delta == 1:
            return OK
        if delta <= self.max_delta:
            self.lost += delta - 1
            return OK_SOME_LOST
        return WRONG_SEQUENCE
