"""``InProcessBus``: a zero-copy in-process python-can bus (interface ``inproc``) for the demo's harness.

python-can's ``virtual`` interface deep-copies every frame for every receiver (``copy.deepcopy`` of a
``can.Message``: ~10 us per frame per receiver here, more than our whole codec), and its queues take a
lock and a condition per frame. In `hoistctl demo` the plant and the service are one process and nobody
modifies a frame once it is sent, so this bus hands the sender's ``can.Message`` object itself to every
other bus on the channel (a ``collections.deque`` per receiver; ``append``/``popleft`` are atomic under
the GIL). Contract: a sender does not modify a message after ``send`` (the codec builds a new one per
frame), receivers only read it; the bus sets ``timestamp`` (``time.time()`` unless
``preserve_timestamps``) and ``channel`` on the object it delivers.

It is a ``can.BusABC``, so ``CanBus`` (io_adapters/can/bus.py), python-can's ``Notifier`` and the bus
logger use it like any interface. The deployed service never uses it: it runs on SocketCAN, and the
service's own period is measured over python-can ``virtual`` (benchmarks/bench_period.py).

Same behaviour as ``virtual`` where the harness relies on it: no own messages by default, a full
receiver queue (``rx_queue_size``, 0 = unbounded) makes ``send`` raise ``CanOperationError`` after
delivering to the others, ``recv(timeout)`` waits up to ``timeout`` (a condition per receiver, notified
only while someone waits). RT-safe: ``send`` / ``recv(0)``; not RT-safe: construction, ``shutdown``.
"""
from __future__ import annotations

import threading
import time
from collections import deque

import can

__all__ = ["InProcessBus"]

_channels: dict[str, list["InProcessBus"]] = {}
_channels_lock = threading.Lock()


class InProcessBus(can.BusABC):
    def __init__(self, channel="inproc", receive_own_messages: bool = False, rx_queue_size: int = 4096,
                 preserve_timestamps: bool = False, **kwargs) -> None:
        if not (isinstance(rx_queue_size, int) and rx_queue_size >= 0):
            raise ValueError(f"rx_queue_size = {rx_queue_size!r}: must be an integer >= 0 (0: unbounded)")
        self.channel_id = channel
        self.channel_info = f"in-process zero-copy channel {channel}"
        self.receive_own_messages = bool(receive_own_messages)
        self.preserve_timestamps = bool(preserve_timestamps)
        self.rx_queue_size = rx_queue_size
        self.queue: deque = deque()
        self._cond = threading.Condition()
        self._waiting = 0
        self._open = True
        with _channels_lock:
            self._peers = _channels.setdefault(str(channel), [])
            self._peers.append(self)
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        if not self.preserve_timestamps:
            msg.timestamp = time.time()
        msg.channel = self.channel_id
        full = False
        for peer in self._peers:
            if peer is self and not self.receive_own_messages:
                continue
            q = peer.queue
            size = peer.rx_queue_size
            if size and len(q) >= size:
                full = True
                continue
            q.append(msg)
            if peer._waiting:            # read after the append: a waiter either sees the frame or is woken
                with peer._cond:
                    peer._cond.notify_all()
        if full:
            raise can.CanOperationError("Could not send message to one or more recipients")

    def _recv_internal(self, timeout: float | None):
        if not self._open:
            raise can.CanOperationError("Cannot operate on a closed bus")
        q = self.queue
        if q:
            return q.popleft(), False
        if timeout is not None and timeout <= 0:
            return None, False
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            self._waiting += 1
            try:
                while not q:
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        return None, False
                    self._cond.wait(left)
                    if not self._open:
                        return None, False
            finally:
                self._waiting -= 1
        return q.popleft(), False

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            with _channels_lock:
                if self in self._peers:
                    self._peers.remove(self)
                if not self._peers:
                    _channels.pop(str(self.channel_id), None)
            with self._cond:
                self._cond.notify_all()
        super().shutdown()
