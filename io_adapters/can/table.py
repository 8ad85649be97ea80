"""Latest-value-per-signal table with receive timestamps and per-signal staleness.

Keys are ``"Frame.Signal"`` (e.g. ``"LC1_Tension.Tension"``). Everything is preallocated when the table
is built. ``value`` is a numpy array indexed by a fixed signal index. All signals of a frame arrive
together, so the receive time (the drain's clock, used for staleness), the bus timestamp
(``msg.timestamp`` as the interface gives it, for latency measurements) and the update count are kept
once per frame, in numpy arrays (``frame_rx``, ``frame_bus``: float64, ``frame_counts``: int64) that the
receiver's compiled drain writes in place (io_adapters/can/rx_kernel.py; ``place`` moves all four arrays
into its arena); ``t_rx``, ``t_bus`` and ``count`` give them per signal (allocates: diagnostics). A
signal is stale when it was never received or when ``now - t_rx > timeout`` (+ 1 ns for float rounding);
the timeout is ``stale_cycles`` times the cycle time of its frame, at least ``min_timeout_s``, unless
overridden per frame or per signal. A frame is therefore stale from the
moment its first signal is (the smallest timeout among its signals), which is what ``any_stale`` tests,
frame by frame. ``update``/``is_stale``/``any_stale`` allocate nothing beyond scalars.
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
        self.timeout = np.asarray(timeouts, dtype=float)
        self._limit = self.timeout + STALE_EPS_S
        self._limits = self._limit.tolist()
        # per frame (in the order of ``frames``): receive time, bus time, update count
        self.place(self.value, np.full(len(names), math.nan), np.full(len(names), math.nan),
                   np.zeros(len(names), dtype=np.int64))
        # the frame of each signal, and per frame its (name, index) slots and position
        self._sig_frame = [0] * n
        self._frame_of: dict[str, tuple] = {}
        for fi, f in enumerate(names):
            for _, idx in self._frame_slots[f]:
                self._sig_frame[idx] = fi
            self._frame_of[f] = (fi, self._frame_slots[f])
        # any_stale: per frame with signals, its index and the smallest staleness limit of its signals
        self._frame_limits = tuple((fi, min(self._limits[i] for _, i in self._frame_slots[f]))
                                   for fi, f in enumerate(names) if self._frame_slots[f])

    def place(self, value: np.ndarray, frame_rx: np.ndarray, frame_bus: np.ndarray, frame_counts: np.ndarray) -> None:
        """Keep the values (float64, one per signal), receive and bus times (float64) and update counts
        (int64, one each per frame) in these arrays from now on, the present contents copied into them (the
        receiver's arena, io_adapters/can/rx_kernel.py: one copy of the state). Not RT-safe."""
        n, nf = len(self.keys), len(self.frames)
        for a, size, kind in ((value, n, np.float64), (frame_rx, nf, np.float64), (frame_bus, nf, np.float64),
                              (frame_counts, nf, np.int64)):
            if not (isinstance(a, np.ndarray) and a.shape == (size,) and a.dtype == kind):
                raise ValueError(f"SignalTable.place: an array of {size} {np.dtype(kind).name} expected, got "
                                 f"{getattr(a, 'shape', None)} {getattr(a, 'dtype', type(a).__name__)}")
        if value is not getattr(self, "value", None):
            value[:] = self.value
        for name, a in (("_f_rx", frame_rx), ("_f_bus", frame_bus), ("_f_count", frame_counts)):
            old = getattr(self, name, None)
            if old is not None and old is not a:
                a[:] = old
        self.value = value
        self._f_rx, self._f_bus, self._f_count = frame_rx, frame_bus, frame_counts
        #: updates per frame, in the order of ``frames`` (the array itself: read it, RT-safe; frame_index)
        self.frame_counts = frame_counts
        #: receive time and bus time per frame (the arrays themselves: the receiver's drain writes them with
        #: the values, io_adapters/can/adapter_base.py; everyone else reads)
        self.frame_rx = frame_rx
        self.frame_bus = frame_bus

    def signal_slots(self) -> dict:
        """{frame: (index in ``value`` of each of its signals, in DBC order)} (the receiver's arena). Not RT-safe."""
        return {f: tuple(i for _, i in self._frame_slots[f]) for f in self.frames}

    def frame_index(self, key: str) -> int:
        """Position in ``frames`` (and ``frame_counts``) of the frame of signal "Frame.Signal". Not RT-safe."""
        return self._sig_frame[self.index(key)]

    @property
    def t_rx(self) -> np.ndarray:
        """Receive time [s] per signal (NaN: never received; allocates)."""
        return self._f_rx[self._sig_frame].astype(float)

    @property
    def t_bus(self) -> np.ndarray:
        """Bus timestamp per signal as the interface gave it (NaN: never received; allocates)."""
        return self._f_bus[self._sig_frame].astype(float)

    @property
    def count(self) -> np.ndarray:
        """Updates per signal (allocates)."""
        return self._f_count[self._sig_frame].astype(np.int64)

    @property
    def frame_count(self) -> dict:
        """Updates per frame name (allocates)."""
        return dict(zip(self.frames, self._f_count.tolist()))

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
        """Store the decoded values of one frame received at t_rx. False if the frame is not held. RT-safe."""
        slot = self._frame_of.get(frame)
        if slot is None:
            return False
        fi, slots = slot
        val = self.value
        for name, idx in slots:
            val[idx] = values[name]
        self._f_rx[fi] = t_rx
        self._f_bus[fi] = t_bus
        self._f_count[fi] += 1
        return True

    def get(self, key: str) -> tuple[float, float]:
        """(latest value, receive time); NaN, NaN if never received."""
        i = self.index(key)
        return float(self.value[i]), float(self._f_rx[self._sig_frame[i]])

    def __getitem__(self, key: str) -> float:
        return float(self.value[self.index(key)])

    def age(self, key_or_index, now: float) -> float:
        """now - t_rx of the signal [s] (inf if never received)."""
        i = key_or_index if isinstance(key_or_index, (int, np.integer)) else self.index(key_or_index)
        t = self._f_rx[self._sig_frame[i]]
        return math.inf if t != t else now - float(t)

    def is_stale(self, key_or_index, now: float) -> bool:
        i = key_or_index if isinstance(key_or_index, (int, np.integer)) else self.index(key_or_index)
        return not (now - self._f_rx[self._sig_frame[i]] <= self._limits[i])  # NaN (never received) -> stale

    def frame_stale(self, frame: str, now: float) -> bool:
        """Staleness of a frame (its first data signal: all signals of a frame are updated together)."""
        i = self._frame_first[frame]
        return i < 0 or self.is_stale(i, now)

    def any_stale(self, now: float) -> bool:
        """Whether any signal is stale at ``now``: a frame is stale once its earliest-timing-out signal
        is (its signals share the receive time). RT-safe."""
        t = self._f_rx
        for fi, lim in self._frame_limits:
            if not (now - t[fi] <= lim):   # NaN (never received) -> stale
                return True
        return False

    def stale(self, now: float) -> list[str]:
        """Keys of the stale signals (allocates: diagnostics)."""
        return [k for i, k in enumerate(self.keys) if self.is_stale(i, now)]

    def snapshot(self, now: float | None = None) -> dict:
        """{key: {"value", "t_rx", "count", "timeout_s"[, "stale", "age_s"]}} (allocates)."""
        out = {}
        for i, k in enumerate(self.keys):
            fi = self._sig_frame[i]
            d = {"value": float(self.value[i]), "t_rx": float(self._f_rx[fi]), "count": int(self._f_count[fi]),
                 "timeout_s": float(self.timeout[i])}
            if now is not None:
                d["stale"] = self.is_stale(i, now)
                d["age_s"] = self.age(i, now)
            out[k] = d
        return out
