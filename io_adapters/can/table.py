"""Latest-value-per-signal table with receive timestamps and per-signal staleness.

Keys are ``"Frame.Signal"`` (e.g. ``"LC1_Tension.Tension"``). Everything is preallocated when the table
is built: values, receive times (the drain's clock, used for staleness), bus timestamps (``msg.timestamp``
as the interface gives it, for latency measurements), update counts and timeouts are numpy arrays
indexed by a fixed signal index. A signal is stale when it was never received or when
``now - t_rx > timeout`` (+ 1 ns for float rounding); the timeout is ``stale_cycles`` times the cycle time of its frame, at least ``min_timeout_s``, unless
overridden per frame or per signal. ``update``/``is_stale``/``any_stale`` allocate nothing beyond
Python floats.
"""
from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np

__all__ = ["SignalTable", "STALE_EPS_S"]

#: added to every timeout in the comparison, so a frame exactly ``stale_cycles`` periods old on a float time
#: grid (k * 0.002 s) is not declared stale by rounding
STALE_EPS_S = 1e-9


class SignalTable:
    def __init__(self, frames: Mapping, names: Iterable[str] | None = None, stale_cycles: float = 3.0,
                 stale_overrides_s: Mapping[str, float] | None = None, min_timeout_s: float = 0.0) -> None:
        """frames: FrameSpec per frame name (FrameCodec.frames); names: the frames to hold (all if None);
        stale_cycles: timeout in cycle times of each frame, but never below min_timeout_s [s] (the
        receiver's tolerance of a stalled sender or receiver); stale_overrides_s: {"Frame" or
        "Frame.Signal": timeout [s]}, taken as given. Not RT-safe."""
        if not (isinstance(stale_cycles, (int, float)) and math.isfinite(stale_cycles) and stale_cycles > 0):
            raise ValueError(f"stale_cycles = {stale_cycles!r}: must be finite and > 0")
        if not (isinstance(min_timeout_s, (int, float)) and math.isfinite(min_timeout_s) and min_timeout_s >= 0):
            raise ValueError(f"min_timeout_s = {min_timeout_s!r} s: must be finite and >= 0")
        names = list(frames) if names is None else list(names)
        for n in names:
            if n not in frames:
                raise ValueError(f"unknown frame {n!r} (frames: {', '.join(frames)})")
        overrides = dict(stale_overrides_s or {})
        keys = []
        timeouts = []
        self._frame_slots: dict[str, tuple] = {}
        self._frame_first: dict[str, int] = {}
        self._frame_span: dict[str, tuple] = {}
        for n in names:
            spec = frames[n]
            slots = []
            for s in spec.signals:
                idx = len(keys)
                keys.append(s.key)
                timeouts.append(overrides.get(s.key, overrides.get(n, max(stale_cycles * spec.cycle_s, min_timeout_s))))
                slots.append((s.name, idx))
            self._frame_slots[n] = tuple(slots)
            self._frame_first[n] = slots[0][1] if slots else -1
            self._frame_span[n] = (slots[0][1], slots[-1][1] + 1) if slots else (0, 0)
        known = set(keys) | set(names)
        for k, v in overrides.items():
            if k not in known:
                raise ValueError(f"staleness override for unknown frame/signal {k!r}")
            if not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"staleness override {k} = {v!r} s: must be > 0")
        self.keys: tuple[str, ...] = tuple(keys)
        self.frames: tuple[str, ...] = tuple(names)
        self._index = {k: i for i, k in enumerate(keys)}
        n = len(keys)
        self.value = np.full(n, np.nan)
        self.t_rx = np.full(n, np.nan)
        self.t_bus = np.full(n, np.nan)
        self.count = np.zeros(n, dtype=np.int64)
        self.timeout = np.asarray(timeouts, dtype=float)
        self._limit = self.timeout + STALE_EPS_S
        self.frame_count = {f: 0 for f in names}
        self._age = np.zeros(n)
        self._fresh = np.zeros(n, dtype=bool)
        # update() per frame: the signals of a frame have consecutive indices, so its receive times, bus
        # times and counts are slices; views made once write them with one numpy call each instead of one
        # scalar store per signal (numpy's per-call cost, not the data, is what a 2 ms loop pays for)
        self._frame_views = {f: (self._frame_slots[f], self.t_rx[a:b], self.t_bus[a:b], self.count[a:b])
                             for f, (a, b) in self._frame_span.items()}

    def __len__(self) -> int:
        return len(self.keys)

    def __contains__(self, key: str) -> bool:
        return key in self._index

    def index(self, key: str) -> int:
        """Fixed index of "Frame.Signal" (KeyError naming the known keys otherwise)."""
        try:
            return self._index[key]
        except KeyError:
            raise KeyError(f"unknown signal {key!r} (known: {', '.join(self.keys)})") from None

    def update(self, frame: str, values: Mapping[str, float], t_rx: float, t_bus: float = math.nan) -> bool:
        """Store the decoded values of one frame received at t_rx. False if the frame is not held."""
        views = self._frame_views.get(frame)
        if views is None:
            return False
        slots, trx, tbus, cnt = views
        val = self.value
        for name, idx in slots:
            val[idx] = values[name]
        trx.fill(t_rx)
        tbus.fill(t_bus)
        np.add(cnt, 1, out=cnt)
        self.frame_count[frame] += 1
        return True

    def get(self, key: str) -> tuple[float, float]:
        """(latest value, receive time); NaN, NaN if never received."""
        i = self.index(key)
        return float(self.value[i]), float(self.t_rx[i])

    def __getitem__(self, key: str) -> float:
        return float(self.value[self.index(key)])

    def age(self, key_or_index, now: float) -> float:
        """now - t_rx of the signal [s] (inf if never received)."""
        i = key_or_index if isinstance(key_or_index, (int, np.integer)) else self.index(key_or_index)
        t = self.t_rx[i]
        return math.inf if t != t else now - float(t)

    def is_stale(self, key_or_index, now: float) -> bool:
        i = key_or_index if isinstance(key_or_index, (int, np.integer)) else self.index(key_or_index)
        return not (now - self.t_rx[i] <= self._limit[i])  # NaN (never received) -> stale

    def frame_stale(self, frame: str, now: float) -> bool:
        """Staleness of a frame (its first data signal: all signals of a frame are updated together)."""
        i = self._frame_first[frame]
        return i < 0 or self.is_stale(i, now)

    def any_stale(self, now: float) -> bool:
        # into preallocated buffers (no temporary array); ndarray.all() skips np.all's Python wrapper
        np.subtract(now, self.t_rx, out=self._age)
        np.less_equal(self._age, self._limit, out=self._fresh)   # NaN (never received) -> False -> stale
        return not self._fresh.all()

    def stale(self, now: float) -> list[str]:
        """Keys of the stale signals (allocates: diagnostics)."""
        return [k for i, k in enumerate(self.keys) if self.is_stale(i, now)]

    def snapshot(self, now: float | None = None) -> dict:
        """{key: {"value", "t_rx", "count", "timeout_s"[, "stale", "age_s"]}} (allocates)."""
        out = {}
        for i, k in enumerate(self.keys):
            d = {"value": float(self.value[i]), "t_rx": float(self.t_rx[i]), "count": int(self.count[i]),
                 "timeout_s": float(self.timeout[i])}
            if now is not None:
                d["stale"] = self.is_stale(i, now)
                d["age_s"] = self.age(i, now)
            out[k] = d
        return out
