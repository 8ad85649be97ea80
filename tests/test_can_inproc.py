"""The demo's zero-copy in-process bus (io_adapters/can/inproc.py): delivery to every other bus of the
channel (the sender's object itself, not a copy), no own messages, a full receiver queue refused like
python-can ``virtual``, a blocking receive woken by a send from another thread, shutdown detaching."""
import threading

import can
import pytest

from io_adapters.can import FrameCodec, open_bus
from io_adapters.can.inproc import InProcessBus


def test_a_frame_reaches_every_other_bus_of_the_channel_as_the_same_object_and_not_the_sender():
    a, b, c = (InProcessBus("t-inproc-1") for _ in range(3))
    other = InProcessBus("t-inproc-other")
    m = can.Message(arbitration_id=0x100, data=b"\x01\x02", is_extended_id=False)
    a.send(m)
    assert b.recv(0) is m and c.recv(0) is m
    assert a.recv(0) is None and other.recv(0) is None and b.recv(0) is None
    for x in (a, b, c, other):
        x.shutdown()


def test_a_full_receiver_queue_fails_the_send_after_delivering_to_the_others():
    a, small, big = InProcessBus("t-inproc-2"), InProcessBus("t-inproc-2", rx_queue_size=1), InProcessBus("t-inproc-2")
    m = can.Message(arbitration_id=1, data=b"", is_extended_id=False)
    a.send(m)
    with pytest.raises(can.CanOperationError):
        a.send(m)
    assert big.recv(0) is m and big.recv(0) is m and small.recv(0) is m and small.recv(0) is None
    for x in (a, small, big):
        x.shutdown()


def test_a_blocking_receive_wakes_on_a_send_from_another_thread_and_times_out_without_one():
    a, b = InProcessBus("t-inproc-3"), InProcessBus("t-inproc-3")
    m = can.Message(arbitration_id=2, data=b"x", is_extended_id=False)
    assert b.recv(0.01) is None
    got = []
    waiting = threading.Event()
    t = threading.Thread(target=lambda: (waiting.set(), got.append(b.recv(10.0))))
    t.start()
    waiting.wait()
    a.send(m)
    t.join(10.0)
    assert got == [m]
    a.shutdown()
    b.shutdown()
    with pytest.raises(can.CanOperationError):
        b.send(m)


def test_the_codec_and_the_bus_wrapper_run_over_inproc_as_over_virtual():
    tx, rx = open_bus("inproc", "t-inproc-4"), open_bus("inproc", "t-inproc-4")
    codec, dec = FrameCodec(), FrameCodec()
    msg = codec.encode("LC1_Tension", {"Status": 0, "Tension": 1234.5})
    assert tx.send(msg) and dec.decode(rx.poll()) == ("LC1_Tension", {"Status": 0, "Tension": 1234.5})
    assert rx.poll() is None and rx.rx_frames == 1
    tx.shutdown()
    rx.shutdown()
