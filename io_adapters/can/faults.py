"""Fault-injection hook of the plant-side transmitter (``PlantSensorTx``, ``CanPlantNode``).

A small API object; the transmitter consults it for every frame it is about to send:

    inj = FaultInjector()
    inj.drop("LC1_Tension")                       # lose the frames (until cleared, or count=n frames); the
                                                  # sender's alive counter keeps running, as for frames lost on the wire
    inj.stop_device("MRD1", codec)                # drop every frame the DBC node sends (device timeout)
    inj.freeze("LC2_Tension", "Tension")          # hold the value last sent (or value=...); E2E stays valid
    inj.corrupt_crc("SUSP1_Displacement", count=1)
    inj.repeat_counter("HOIST_Encoder", count=1)  # resend the previous alive counter (valid CRC)
    inj.delay("LC1_Tension", 0.010, jitter_s=0.002)
    inj.error_frame(0x040)                        # one error frame (class bits, linux/can/error.h)
    inj.replay("LC1_Tension", 200)                # send the values of the last 200 frames again, in order and
                                                  # looping, with the alive counter and CRC continuing (valid E2E)
    inj.remote_frames(0x101, count=None)          # one remote (RTR) frame on an ID per write (a babbling node)
    inj.clear("LC1_Tension"); inj.clear()

``count=None`` means "until cleared"; a counted fault expires after affecting that many frames.
``applied`` counts what was actually done (kind -> frames). Jitter is drawn from a seeded generator,
so runs are reproducible. Not RT-critical (plant side), but allocation per frame is small.
"""
from __future__ import annotations

import random
from collections import deque
from dataclasses import dataclass, field

__all__ = ["FaultInjector", "TxAction"]

KINDS = ("drop", "freeze", "corrupt_crc", "repeat_counter", "delay", "error_frame", "replay", "remote_frame")
#: frames of each kind whose sent values are kept for replay()
HISTORY = 4096


@dataclass
class TxAction:
    """What the transmitter does with one frame (reused object)."""

    drop: bool = False
    counter: int | None = None     # alive counter to reuse (repeat) or None
    crc_xor: int = 0
    delay_s: float = 0.0


@dataclass
class _Rule:
    count: int | None = None        # frames left (None: until cleared)
    value: object = None
    extra: float = 0.0

    def take(self) -> bool:
        """Consume one frame of this rule; False when it has expired."""
        if self.count is None:
            return True
        if self.count <= 0:
            return False
        self.count -= 1
        return True


def _fires(rules: dict, key) -> _Rule | None:
    """The rule of ``key`` if it affects this frame (consuming one of its frames); an expired rule is
    dropped."""
    r = rules.get(key)
    if r is None:
        return None
    if r.take():
        return r
    del rules[key]
    return None


@dataclass
class FaultInjector:
    seed: int = 0
    _drop: dict = field(default_factory=dict)
    _freeze: dict = field(default_factory=dict)     # (frame, signal) -> _Rule(value or None)
    _crc: dict = field(default_factory=dict)
    _repeat: dict = field(default_factory=dict)
    _delay: dict = field(default_factory=dict)
    _errors: list = field(default_factory=list)
    _remote: dict = field(default_factory=dict)     # CAN ID -> _Rule (remote frames per write)
    applied: dict = field(default_factory=lambda: {k: 0 for k in KINDS})

    def __post_init__(self) -> None:
        self._rng = random.Random(self.seed)
        self._action = TxAction()
        self._last_sent: dict = {}
        self._history: dict = {}    # frame -> deque of the values last sent (for replay)
        self._replay: dict = {}     # frame -> [recorded values, next index, frames left or None]

    # ---- configuration API ---------------------------------------------------------------------
    def drop(self, frame: str, count: int | None = None) -> None:
        self._drop[frame] = _Rule(count)

    def stop_device(self, node: str, codec) -> list[str]:
        """Drop every frame the DBC node ``node`` sends; returns the frames."""
        frames = [n for n, f in codec.frames.items() if node in f.senders]
        if not frames:
            raise ValueError(f"node {node!r} sends no frame in the DBC")
        for f in frames:
            self.drop(f)
        return frames

    def freeze(self, frame: str, signal: str, value: float | None = None, count: int | None = None) -> None:
        """Hold ``signal`` of ``frame`` at ``value`` (None: the value of the last frame sent)."""
        self._freeze[(frame, signal)] = _Rule(count, value)

    def corrupt_crc(self, frame: str, count: int | None = 1, xor: int = 0xFF) -> None:
        if not 1 <= xor <= 0xFF:
            raise ValueError(f"xor = {xor!r}: must be in [1, 255] (0 would not corrupt)")
        self._crc[frame] = _Rule(count, xor)

    def repeat_counter(self, frame: str, count: int | None = 1) -> None:
        self._repeat[frame] = _Rule(count)

    def delay(self, frame: str, seconds: float, jitter_s: float = 0.0, count: int | None = None) -> None:
        if not (seconds >= 0 and jitter_s >= 0):
            raise ValueError("delay and jitter must be >= 0 s")
        self._delay[frame] = _Rule(count, float(seconds), float(jitter_s))

    def error_frame(self, class_bits: int = 0x004, data: bytes = b"\x00" * 8) -> None:
        """Queue one error frame (sent by the transmitter's next write)."""
        self._errors.append((int(class_bits), bytes(data)[:8].ljust(8, b"\x00")))

    def replay(self, frame: str, frames: int, count: int | None = None) -> None:
        """Send the values of the last ``frames`` frames of ``frame`` again, oldest first and looping (until
        cleared, or ``count`` frames): a recording replayed with the alive counter and CRC continuing, so
        every E2E check passes."""
        hist = self._history.get(frame)
        if not (isinstance(frames, int) and 1 <= frames <= HISTORY):
            raise ValueError(f"replay frames = {frames!r}: must be an integer in [1, {HISTORY}]")
        if hist is None or len(hist) < frames:
            raise ValueError(f"replay {frame}: only {0 if hist is None else len(hist)} frames recorded, {frames} asked")
        self._replay[frame] = [list(hist)[-frames:], 0, count]

    def remote_frames(self, can_id: int, count: int | None = None) -> None:
        """One remote (RTR) frame on the 11-bit ``can_id`` per write of the transmitter (until cleared, or
        ``count`` writes): a babbling node requesting a frame."""
        if not (isinstance(can_id, int) and 0 <= can_id <= 0x7FF):
            raise ValueError(f"remote_frames can_id = {can_id!r}: must be an 11-bit identifier")
        self._remote[can_id] = _Rule(count)

    def pending_remote_frames(self) -> list:
        """The IDs of the remote frames due with this write (allocates; plant side)."""
        out = [i for i in list(self._remote) if _fires(self._remote, i) is not None]
        self.applied["remote_frame"] += len(out)
        return out

    def clear(self, frame: str | None = None) -> None:
        if frame is None:
            self._remote.clear()
        for k in [k for k in self._replay if frame is None or k == frame]:
            del self._replay[k]
        for d in (self._drop, self._crc, self._repeat, self._delay):
            for k in [k for k in d if frame is None or k == frame]:
                del d[k]
        for k in [k for k in self._freeze if frame is None or k[0] == frame]:
            del self._freeze[k]
        if frame is None:
            self._errors.clear()

    def active(self) -> dict:
        """{kind: [frame or frame.signal, ...]} of the faults still active."""
        return {"drop": sorted(self._drop), "freeze": sorted(f"{a}.{b}" for a, b in self._freeze),
                "corrupt_crc": sorted(self._crc), "repeat_counter": sorted(self._repeat),
                "delay": sorted(self._delay), "replay": sorted(self._replay),
                "remote_frames": [f"0x{i:03X}" for i in sorted(self._remote)],
                "error_frames_pending": len(self._errors)}

    # ---- transmitter hooks ---------------------------------------------------------------------
    def pending_error_frames(self) -> list:
        out, self._errors = self._errors, []
        self.applied["error_frame"] += len(out)
        return out

    def apply(self, frame: str, values: dict, codec) -> TxAction:
        """Called once per frame before encoding; may modify ``values`` in place (freeze). Returns the
        action (drop / counter to reuse / CRC corruption / delay)."""
        a = self._action
        a.drop, a.counter, a.crc_xor, a.delay_s = False, None, 0, 0.0
        if _fires(self._drop, frame) is not None:
            a.drop = True
            self.applied["drop"] += 1
            return a
        if self._freeze:
            last = self._last_sent.get(frame)
            for f, sig in list(self._freeze):
                if f != frame:
                    continue
                rule = _fires(self._freeze, (f, sig))
                if rule is None:
                    continue
                if rule.value is None and last is not None and sig in last:
                    rule.value = last[sig]
                if rule.value is not None and sig in values:
                    values[sig] = rule.value
                    self.applied["freeze"] += 1
        rp = self._replay.get(frame)
        if rp is not None:
            rec, i, left = rp
            values.update(rec[i])
            rp[1] = i + 1 if i + 1 < len(rec) else 0
            self.applied["replay"] += 1
            if left is not None:
                rp[2] = left - 1
                if left <= 1:
                    del self._replay[frame]
        sent = dict(values)
        self._last_sent[frame] = sent
        hist = self._history.get(frame)
        if hist is None:
            hist = self._history[frame] = deque(maxlen=HISTORY)
        hist.append(sent)
        if frame in self._repeat:
            last_ctr = codec.last_tx_counter(frame)
            if last_ctr >= 0 and _fires(self._repeat, frame) is not None:
                a.counter = last_ctr
                self.applied["repeat_counter"] += 1
        r = _fires(self._crc, frame)
        if r is not None:
            a.crc_xor = int(r.value)
            self.applied["corrupt_crc"] += 1
        r = _fires(self._delay, frame)
        if r is not None:
            a.delay_s = r.value + (self._rng.uniform(0.0, r.extra) if r.extra > 0 else 0.0)
            self.applied["delay"] += 1
        return a
