"""Bus registry and CanBus: explicit parameters, acceptance filters, non-blocking send with counted
tx faults, error-frame decoding."""
import errno
import time
import uuid

import can
import pytest

from io_adapters.can import INTERFACES, CanBus, FrameCodec, decode_error_frame, open_bus
from io_adapters.can import bus as busmod


def chan(tag):
    return f"test-bus-{tag}-{uuid.uuid4().hex[:8]}"


class RecordingBus(can.BusABC):
    """Stands in for python-can's constructor result: records filters, sends and receives nothing."""

    def __init__(self, channel=None, **kwargs):
        self.kwargs = kwargs
        self.filters_set = []
        super().__init__(channel=channel)

    def set_filters(self, filters=None):
        self.filters_set.append(filters)

    def send(self, msg, timeout=None):
        self.last_timeout = timeout

    def _recv_internal(self, timeout):
        return None, False


class RaisingBus(can.BusABC):
    def __init__(self, exc):
        self.exc = exc
        self.calls = 0
        super().__init__(channel="raising")

    def send(self, msg, timeout=None):
        self.calls += 1
        raise self.exc

    def _recv_internal(self, timeout):
        raise can.CanOperationError("Cannot operate on a closed bus")


def test_registry_has_the_three_interfaces():
    assert {"socketcan", "virtual", "udp_multicast"} <= set(INTERFACES)
    assert INTERFACES["socketcan"].kernel_filters and not INTERFACES["virtual"].kernel_filters
    assert "namespace" in INTERFACES["udp_multicast"].note
    with pytest.raises(ValueError, match="registered"):
        open_bus("nosuch", "x")
    with pytest.raises(ValueError):
        open_bus("virtual", "x", bitrate=0)


@pytest.mark.parametrize("interface, channel", [("socketcan", "can0"), ("virtual", "v0"),
                                                ("udp_multicast", "239.74.163.2")])
def test_buses_are_opened_with_explicit_parameters_and_ignore_config(monkeypatch, interface, channel):
    calls = []

    def fake_bus(**kw):
        calls.append(kw)
        return RecordingBus(channel=kw["channel"])

    monkeypatch.setattr(busmod.can, "Bus", fake_bus)
    b = open_bus(interface, channel, 1_000_000, accept_ids=[0x100, 0x20])
    kw = calls[0]
    assert kw["interface"] == interface and kw["channel"] == channel and kw["ignore_config"] is True
    assert kw["receive_own_messages"] is False
    for k, v in INTERFACES[interface].defaults.items():
        assert kw[k] == v
    assert "bitrate" not in kw  # none of the three takes it (socketcan: set on the netdevice)
    if interface == "socketcan":
        assert b.bus.filters_set[-1] == [{"can_id": 0x20, "can_mask": 0x7FF, "extended": False},
                                         {"can_id": 0x100, "can_mask": 0x7FF, "extended": False}]
        assert b.acceptance is None
    else:
        assert all(f is None for f in b.bus.filters_set) and b.acceptance == frozenset({0x20, 0x100})
    assert b.bitrate == 1_000_000


def test_send_uses_a_zero_timeout():
    rb = RecordingBus(channel="r")
    b = CanBus(rb)
    assert b.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    assert rb.last_timeout == 0.0 and b.tx_ok == 1


@pytest.mark.parametrize("exc, kind", [
    (can.CanOperationError("Transmit buffer full"), "buffer_full"),
    (can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS), "buffer_full"),
    (can.CanOperationError("Could not send message to one or more recipients"), "buffer_full"),
    (can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN), "tx_error"),
    (can.CanOperationError("Cannot operate on a closed bus"), "bus_closed"),
    (OSError("weird"), "tx_error"),
    (ValueError("bad message"), "tx_error"),
])
def test_a_failing_send_is_a_counted_fault_not_an_exception(exc, kind):
    b = CanBus(RaisingBus(exc))
    msg = can.Message(arbitration_id=0x20, data=bytes(4), is_extended_id=False)
    for _ in range(3):
        assert b.send(msg) is False
    assert b.tx_faults[kind] == 3 and b.tx_ok == 0 and kind in b.last_tx_fault


def test_a_full_virtual_receiver_queue_fails_the_send_immediately_and_is_counted():
    ch = chan("full")
    with open_bus("virtual", ch) as tx, open_bus("virtual", ch, rx_queue_size=1) as rx:
        msg = can.Message(arbitration_id=0x20, data=bytes(4), is_extended_id=False)
        assert tx.send(msg)
        t0 = time.perf_counter()
        assert tx.send(msg) is False
        assert time.perf_counter() - t0 < 0.1
        assert tx.tx_faults["buffer_full"] == 1
        assert rx.poll() is not None and rx.poll() is None


def test_poll_drains_until_empty_and_software_acceptance_keeps_error_frames():
    ch = chan("accept")
    with open_bus("virtual", ch) as tx, open_bus("virtual", ch, accept_ids=[0x100]) as rx:
        for fid in (0x100, 0x555, 0x100):
            tx.send(can.Message(arbitration_id=fid, data=bytes(5), is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x100, data=bytes(5), is_extended_id=True))
        tx.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
        tx.send(can.Message(arbitration_id=0x100, data=bytes(5), is_extended_id=False))
        got = []
        while (m := rx.poll()) is not None:
            got.append(m.arbitration_id)
        assert got == [0x100, 0x100, 0x100]
        assert rx.rx_filtered == 2 and rx.error_frames == 1 and rx.bus_state == "bus_off"


def test_poll_counts_receive_errors_instead_of_raising():
    b = CanBus(RaisingBus(None))
    assert b.poll() is None and b.rx_errors == 1 and "closed" in b.last_error["detail"]


def err(cls, data=bytes(8)):
    return can.Message(arbitration_id=cls, is_error_frame=True, data=data, is_extended_id=False)


def test_error_frame_decoding():
    d = decode_error_frame(err(0x040))
    assert d["classes"] == ["bus_off"] and d["state"] == "bus_off"
    d = decode_error_frame(err(0x004 | 0x200, bytes([0, 0x20, 0, 0, 0, 0, 130, 7])))
    assert d["classes"] == ["controller", "error_counters"] and d["controller"] == ["tx_passive"]
    assert d["state"] == "error_passive" and (d["tx_errors"], d["rx_errors"]) == (130, 7)
    d = decode_error_frame(err(0x004, bytes([0, 0x04, 0, 0, 0, 0, 0, 0])))
    assert d["state"] == "error_warning" and d["controller"] == ["rx_warning"] and d["tx_errors"] is None
    d = decode_error_frame(err(0x004, bytes([0, 0x01])))   # short frame: missing bytes read as 0
    assert d["controller"] == ["rx_overflow"] and d["state"] is None
    d = decode_error_frame(err(0x100))
    assert d["classes"] == ["restarted"] and d["state"] == "error_active"
    d = decode_error_frame(err(0x008 | 0x080, bytes([0, 0, 0x04, 0x0A, 0, 0, 0, 0])))
    assert d["classes"] == ["protocol", "bus_error"] and (d["protocol_type"], d["protocol_location"]) == (4, 10)
    d = decode_error_frame(err(0x020 | 0x001 | 0x002 | 0x010))
    assert set(d["classes"]) == {"no_ack", "tx_timeout", "lost_arbitration", "transceiver"}


def test_error_frames_are_counted_and_track_the_bus_state():
    ch = chan("err")
    with open_bus("virtual", ch) as tx, open_bus("virtual", ch) as rx:
        for f in (err(0x004, bytes([0, 0x08, 0, 0, 0, 0, 0, 0])), err(0x004 | 0x200, bytes([0, 0x20, 0, 0, 0, 0, 128, 0])),
                  err(0x040), err(0x100), err(0x004, bytes([0, 0x40, 0, 0, 0, 0, 0, 0]))):
            tx.send(f)
        assert rx.poll() is None   # error frames are consumed, never returned
        assert rx.error_frames == 5
        e = rx.errors
        assert e["controller"] == 3 and e["bus_off"] == 1 and e["restarted"] == 1 and e["tx_warning"] == 1
        assert e["tx_passive"] == 1 and e["back_to_active"] == 1
        assert rx.bus_state == "error_active" and rx.tx_error_count == 128
        s = rx.stats()
        assert s["error_frames"] == 5 and s["errors"]["bus_off"] == 1


def test_codec_ids_and_bus_stats_are_json_ready():
    import json
    ch = chan("stats")
    with open_bus("virtual", ch, accept_ids=FrameCodec().ids()) as b:
        json.dumps(b.stats())
