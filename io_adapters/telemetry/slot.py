"""Non-blocking handoff from the control loop to the telemetry publisher thread.

``Slot(capacity)`` is a preallocated ring of object references (capacity 1 = single slot).
``try_put`` never waits for the consumer: when the ring is full the *new* sample is dropped,
``dropped`` is incremented and ``False`` is returned. The internal lock only guards a handful of
index updates (no allocation, no I/O), so the producer never waits on the publisher's network work.
"""
from __future__ import annotations

import threading
from typing import Any


class Slot:
    __slots__ = ("_buf", "_cap", "_head", "_count", "_lock", "_ready", "_notify", "dropped", "accepted")

    def __init__(self, capacity: int = 1, notify: bool = True) -> None:
        """``notify=False``: ``try_put`` does not signal the consumer (it polls). Signalling wakes a
        thread, and on a busy machine that wake-up can preempt the producer -- the control loop."""
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"telemetry slot: capacity = {capacity!r} must be an int >= 1")
        self._buf: list[Any] = [None] * capacity   # preallocated; never resized
        self._cap = capacity
        self._head = 0      # index of oldest element
        self._count = 0
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self._notify = notify
        self.dropped = 0
        self.accepted = 0

    @property
    def capacity(self) -> int:
        return self._cap

    def __len__(self) -> int:
        return self._count

    def try_put(self, sample: Any) -> bool:
        """Store ``sample`` if there is room; otherwise drop it, count it and return False. Never blocks
        on the consumer."""
        with self._lock:
            if self._count == self._cap:
                self.dropped += 1
                return False
            self._buf[(self._head + self._count) % self._cap] = sample
            self._count += 1
            self.accepted += 1
        if self._notify:
            self._ready.set()
        return True

    def take(self) -> Any | None:
        """Remove and return the oldest sample, or None if empty (never blocks)."""
        with self._lock:
            if self._count == 0:
                self._ready.clear()
                return None
            i = self._head
            sample = self._buf[i]
            self._buf[i] = None
            self._head = (i + 1) % self._cap
            self._count -= 1
            return sample

    def wait(self, timeout: float | None = None) -> bool:
        """Consumer side: wait until a sample may be available (or timeout). Returns the event state."""
        return self._ready.wait(timeout)

    def wake(self) -> None:
        """Wake a consumer blocked in ``wait`` (used on shutdown)."""
        self._ready.set()
