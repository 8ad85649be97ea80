"""E2E profile: CRC-8/SAE-J1850 check values (both variants), the Profile-1 CRC layout and the alive-counter
state machine."""
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from io_adapters.can import e2e
from io_adapters.can.e2e import (INITIAL, INVALID_COUNTER, OK, OK_SOME_LOST, REPEATED, WRONG_CRC, WRONG_SEQUENCE,
                                 CounterCheck, crc8_sae_j1850, crc8_update, e2e_crc, next_counter)

CHECK = b"123456789"


def crc8_bitwise(data, init, xorout, poly=0x1D):
    """Independent bit-by-bit reference (MSB first, no reflection)."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xorout


def test_catalogue_check_value_of_crc8_sae_j1850_init_ff_xorout_ff_is_0x4b():
    assert crc8_sae_j1850(CHECK) == 0x4B
    assert crc8_sae_j1850(CHECK, init=0xFF, xorout=0xFF) == 0x4B
    assert crc8_bitwise(CHECK, 0xFF, 0xFF) == 0x4B


def test_profile1_variant_init_00_xorout_00_check_value_is_0x37():
    # the E2E Profile-1 parameters (the catalogue's CRC-8/GSM-A)
    assert crc8_sae_j1850(CHECK, init=0x00, xorout=0x00) == 0x37
    assert e2e.E2E_CRC_INIT == 0x00 and e2e.E2E_CRC_XOROUT == 0x00 and e2e.CRC8_POLY == 0x1D
    assert crc8_bitwise(CHECK, 0x00, 0x00) == 0x37


def test_autosar_crc_library_sae_j1850_examples():
    # AUTOSAR SWS CRC Library, Crc_CalculateCRC8 (SAE J1850, init 0xFF, xorout 0xFF) example table
    assert crc8_sae_j1850(bytes([0x00, 0x00, 0x00, 0x00])) == 0x59
    assert crc8_sae_j1850(bytes([0xF2, 0x01, 0x83])) == 0x37
    assert crc8_sae_j1850(bytes([0x0F, 0xAA, 0x00, 0x55])) == 0x79
    assert crc8_sae_j1850(bytes([0x00, 0xFF, 0x55, 0x11])) == 0xB8
    assert crc8_sae_j1850(bytes([0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF])) == 0xCB
    assert crc8_sae_j1850(bytes([0x92, 0x6B, 0x55])) == 0x8C
    assert crc8_sae_j1850(bytes([0xFF, 0xFF, 0xFF, 0xFF])) == 0x74


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=64), st.integers(0, 255), st.integers(0, 255))
def test_table_driven_crc_equals_the_bitwise_reference(data, init, xorout):
    assert crc8_sae_j1850(data, init, xorout) == crc8_bitwise(data, init, xorout)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=32), st.binary(max_size=32))
def test_crc_register_update_chains(a, b):
    assert crc8_update(crc8_update(0x00, a), b) == crc8_update(0x00, a + b)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 0xFFFF), st.binary(min_size=1, max_size=8), st.data())
def test_profile1_crc_is_over_data_id_low_high_then_payload_without_the_crc_byte(data_id, payload, draw):
    idx = draw.draw(st.integers(0, len(payload) - 1))
    stream = bytes([data_id & 0xFF, data_id >> 8]) + bytes(b for i, b in enumerate(payload) if i != idx)
    assert e2e_crc(data_id, payload, idx) == crc8_bitwise(stream, 0x00, 0x00)
    # the CRC byte itself does not enter
    mutated = bytearray(payload)
    mutated[idx] ^= 0xA5
    assert e2e_crc(data_id, mutated, idx) == e2e_crc(data_id, payload, idx)


def test_data_id_byte_order_matters():
    payload = bytes([0, 1, 2, 3])
    assert e2e_crc(0x1234, payload) != e2e_crc(0x3412, payload)


def test_counter_runs_0_to_14_and_wraps_without_15():
    seq = [0]
    for _ in range(40):
        seq.append(next_counter(seq[-1]))
    assert max(seq) == 14 and 15 not in seq
    assert seq[14] == 14 and seq[15] == 0


def test_counter_state_machine_transitions():
    c = CounterCheck()
    assert c.check(7) == INITIAL          # any first counter
    assert c.check(8) == OK
    assert c.check(8) == REPEATED         # state unchanged
    assert c.check(9) == OK
    assert c.check(11) == WRONG_SEQUENCE  # skipped 10 (strict profile: max_delta 1) -> resync on 11
    assert c.check(12) == OK
    assert c.check(15) == INVALID_COUNTER
    assert c.check(13) == OK
    assert c.check(14, crc_ok=False) == WRONG_CRC   # CRC first; counter state not advanced
    assert c.check(14) == OK
    assert c.check(0) == OK               # wrap 14 -> 0
    c.reset()
    assert c.check(3) == INITIAL


def test_counter_state_machine_with_tolerated_loss_counts_lost_frames():
    c = CounterCheck(max_delta=3)
    assert c.check(13) == INITIAL
    assert c.check(1) == OK_SOME_LOST     # 14, 0 lost (wrap)
    assert c.lost == 2
    assert c.check(5) == WRONG_SEQUENCE   # delta 4 > 3
    assert c.check(6) == OK


@pytest.mark.parametrize("bad", [0, 15, 1.5, None])
def test_counter_check_rejects_bad_max_delta(bad):
    with pytest.raises(ValueError):
        CounterCheck(bad)
