"""Lock-step synchronisation of a HIL bench: the plant and the service take turns, one control period each,
over the bus under test, for machines too slow for any fixed time scale (the software-emulated vcan VM,
docs/can-bus.md §10).

Two frames outside the product's DBC (they never reach the service's codec: its kernel acceptance
filters pass only DBC IDs), each on its own socket with a kernel filter for the one ID it waits for:

* ``TICK_ID`` (plant -> service): "the sensor frames of my next period are on the bus";
* ``ACK_ID`` (service -> plant): "my setpoint and interlock frames for that period are on the bus".

Payload: a 32-bit little-endian sequence number (diagnostics only; the protocol is strict alternation:
each side waits for the next frame of the other and consumes every frame queued by then). A wait is
bounded by a wall-clock timeout, counted, so a dead peer stalls nothing for ever. Transport only: not
RT-safe (blocking waits, by design -- a lock-step run is not a real-time run).
"""
from __future__ import annotations

import time

import can

from io_adapters.can.bus import INTERFACES

__all__ = ["TICK_ID", "ACK_ID", "LockstepChannel"]

TICK_ID = 0x7E0
ACK_ID = 0x7E1


class LockstepChannel:
    """One side of the lock-step handshake: ``signal()`` sends our frame, ``wait(timeout_s)`` blocks for the
    peer's next one. Opens its own bus on (interface, channel) with explicit parameters and a filter for
    ``wait_id``. Not RT-safe."""

    def __init__(self, interface: str, channel, send_id: int, wait_id: int) -> None:
        spec = INTERFACES.get(interface)
        if spec is None:
            raise ValueError(f"lock-step: unknown CAN interface {interface!r} (registered: {', '.join(INTERFACES)})")
        if send_id == wait_id or not all(0 <= i <= 0x7FF for i in (send_id, wait_id)):
            raise ValueError(f"lock-step IDs 0x{send_id:X}/0x{wait_id:X}: two different 11-bit IDs")
        self.send_id, self.wait_id = send_id, wait_id
        self.bus = can.Bus(interface=interface, channel=channel, ignore_config=True,
                           can_filters=[{"can_id": wait_id, "can_mask": 0x7FF, "extended": False}], **spec.defaults)
        self.sent = 0
        self.received = 0
        self.timeouts = 0
        self.peer_seq = -1

    def signal(self) -> None:
        """Send our frame (the next sequence number)."""
        self.bus.send(can.Message(arbitration_id=self.send_id, is_extended_id=False,
                                  data=(self.sent & 0xFFFFFFFF).to_bytes(4, "little")))
        self.sent += 1

    def wait(self, timeout_s: float) -> bool:
        """Block until the peer's next frame (True), consuming any others already queued, or until timeout_s
        of wall time have passed (False, counted)."""
        got = False
        deadline = time.monotonic() + timeout_s
        left = timeout_s
        while True:
            # block while nothing has come; once the peer's frame is here, only drain what is queued
            msg = self.bus.recv(timeout=0.0 if got else max(left, 0.0))
            if msg is None:
                if got or left <= 0.0:
                    break
            elif msg.arbitration_id == self.wait_id and not msg.is_error_frame:
                got = True
                self.received += 1
                if len(msg.data) >= 4:
                    self.peer_seq = int.from_bytes(bytes(msg.data[:4]), "little")
            left = deadline - time.monotonic()
        if not got:
            self.timeouts += 1
        return got

    def stats(self) -> dict:
        return {"sent": self.sent, "received": self.received, "timeouts": self.timeouts, "peer_seq": self.peer_seq}

    def close(self) -> None:
        self.bus.shutdown()
