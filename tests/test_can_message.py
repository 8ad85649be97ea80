"""The codec's frames (io_adapters/can/message.py ``FrameMessage``) copy to what python-can's own copy makes."""
from __future__ import annotations

import copy

import can

from io_adapters.can import FrameCodec
from io_adapters.can.message import FrameMessage

FIELDS = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel", "dlc",
          "data", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator")


def _as_plain(msg) -> can.Message:
    return can.Message(**{f: getattr(msg, f) for f in FIELDS})


def test_a_codec_frame_deep_copies_to_the_fields_of_python_cans_copy_with_its_own_payload():
    codec = FrameCodec()
    msg = codec.encode("MRD1_Setpoint", {"Enable": 1, "Current": 1.25}, timestamp=12.5)
    assert type(msg) is FrameMessage and isinstance(msg, can.Message)
    msg.channel = "bench-channel"
    for channel in ("bench-channel", 3, None, [1, 2]):
        msg.channel = channel
        ours, theirs = copy.deepcopy(msg), copy.deepcopy(_as_plain(msg))
        assert type(ours) is FrameMessage
        assert {f: getattr(ours, f) for f in FIELDS} == {f: getattr(theirs, f) for f in FIELDS}
        assert ours.data is not msg.data            # a receiver's copy never shares the sender's buffer
        if isinstance(channel, list):
            assert ours.channel is not msg.channel  # a mutable channel is copied as deepcopy copies it
    ours.data[0] ^= 0xFF
    assert msg.data[0] != ours.data[0]
    shallow = copy.copy(msg)
    assert type(shallow) is FrameMessage and shallow.data is msg.data and shallow.equals(msg)


def test_a_codec_frame_decodes_after_python_cans_virtual_bus_copied_it():
    tx, rx = FrameCodec(), FrameCodec()
    a = can.Bus(interface="virtual", channel="test-can-message-copy")
    b = can.Bus(interface="virtual", channel="test-can-message-copy")
    try:
        for k in range(20):
            a.send(tx.encode("MRD2_Setpoint", {"Enable": k % 2, "Current": 0.05 * k}))
            got = b.recv(1.0)
            assert type(got) is FrameMessage
            name, vals = rx.decode(got)
            assert name == "MRD2_Setpoint" and vals["Enable"] == k % 2 and abs(vals["Current"] - 0.05 * k) < 1e-3
        assert rx.rejected == 0
    finally:
        a.shutdown()
        b.shutdown()


def test_a_data_frame_built_directly_has_every_slot_the_keyword_constructor_gives_it():
    slots = [s for s in can.Message.__slots__ if s != "__weakref__"]
    data = bytearray(b"\x01\x02\x03\x04\x05\x06\x07\x08")
    ours = FrameMessage.data_frame(0x123, False, data, 8, 4.25)
    theirs = can.Message(arbitration_id=0x123, is_extended_id=False, data=data, dlc=8, timestamp=4.25, check=False)
    assert {s: getattr(ours, s) for s in slots} == {s: getattr(theirs, s) for s in slots}
    assert ours.data is data and ours.equals(theirs)
    # and what the codec sends is such a frame
    msg = FrameCodec().encode("LC1_Tension", {"Tension": 2.0e5, "Status": 0}, timestamp=1.5)
    plain = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False, data=msg.data, dlc=msg.dlc,
                        timestamp=1.5, check=False)
    assert {s: getattr(msg, s) for s in slots} == {s: getattr(plain, s) for s in slots}


def test_a_copied_frame_has_every_slot_python_cans_own_copy_gives_it_for_data_remote_and_error_frames():
    slots = [s for s in can.Message.__slots__ if s != "__weakref__"]
    cases = (dict(arbitration_id=0x20, is_extended_id=False, data=bytearray(b"\x11\x22\x33\x44"), dlc=4, timestamp=1.5),
             dict(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, data=bytearray(b"\x01"), dlc=5),
             dict(arbitration_id=0x20000080, is_extended_id=True, is_error_frame=True, data=bytearray(8), dlc=8,
                  channel="vcan0", is_rx=False),
             dict(arbitration_id=0x7FF, is_extended_id=False, is_fd=True, bitrate_switch=True,
                  error_state_indicator=True, data=bytearray(range(12)), dlc=12, channel=(1, 2)))
    for kw in cases:
        ours, theirs = FrameMessage(**kw), can.Message(**kw)
        for copier in (copy.deepcopy, copy.copy):
            a, b = copier(ours), copier(theirs)
            assert type(a) is FrameMessage
            assert {s: getattr(a, s) for s in slots} == {s: getattr(b, s) for s in slots}, (kw, copier)
        assert copy.deepcopy(ours).data is not ours.data
