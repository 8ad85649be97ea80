"""Oracle: the replay check as plain Python (array rings and tables, big-integer hash arithmetic), the
implementation controller/safety/replay.py compiled into ``replay_kernel``. tests/test_replay_kernel.py
holds the kernel to it call by call."""
from __future__ import annotations

import math
from array import array

from controller.safety.replay import _B, _P, MAX_WINDOW, REPLAY_FALSE_ALARM, WAYS, window_length  # noqa: F401


def _same_window(ring, mask: int, p: int, n: int, k: int) -> bool:
    """The k samples ending at ring position p equal the k ending at n (their latest already compared).
    RT-safe."""
    i = 1
    while i < k and ring[(p - i) & mask] == ring[(n - i) & mask]:
        i += 1
    return i == k

class _Channel:
    """One signal's ring of quantised samples, its rolling window hash and its hash table."""

    __slots__ = ("k", "inv_q", "ring", "table", "empty", "h", "bk", "same")

    def __init__(self, k: int, q: float, size: int) -> None:
        self.k = k
        self.inv_q = 1.0 / q
        self.ring = array("q", bytes(8 * size))
        self.table = array("q", [-1]) * (WAYS * size)
        self.empty = array("q", self.table)   # the cleared table, copied over it by clear()
        self.h = 0
        self.bk = pow(_B, k, _P)   # B^k mod P: removes the sample leaving the window
        self.same = 0              # consecutive equal samples (a constant window is not a replay)


class PythonReplayCheck:
    """Exact-repetition check of the signals ``names`` (one value each per period), module docstring.

    ``check(values)`` returns the index of the first channel whose latest window repeats an earlier one
    (-1: none); ``lag`` is then its distance in periods. ``detections`` counts the periods with a finding."""

    def __init__(self, names, sigmas, resolutions, horizon_periods: int) -> None:
        size = 1
        while size < max(2, int(horizon_periods)):
            size *= 2
        self.names = tuple(names)
        self.size = size
        self.mask = size - 1
        self.bucket_mask = size - 1
        self.windows = tuple(window_length(s, q, size) if horizon_periods > 0 else 0
                             for s, q in zip(sigmas, resolutions))
        self._ch = tuple(_Channel(k, q, size) if k else None for k, q in zip(self.windows, resolutions))
        self.n = 0            # samples taken since the last clear
        self.lag = 0
        self.detections = 0

    def clear(self) -> None:
        """Forget the history (service activation). RT-safe (a copy into the preallocated table)."""
        for c in self._ch:
            if c is not None:
                c.table[:] = c.empty
                c.h = 0
                c.same = 0
        self.n = 0

    def check(self, values) -> int:
        """Take this period's sample of every channel (``values`` in the order of ``names``, physical units)
        and return the index of the first channel whose window of its last k samples equals a window
        that ended within the horizon, else -1. RT-safe."""
        n = self.n
        self.n = n + 1
        mask = self.mask
        bmask = self.bucket_mask
        live = self.size
        found = -1
        j = -1
        for c in self._ch:
            j += 1
            if c is None:
                continue
            x = values[j]
            if x != x:       # NaN: the NaN check owns it; the window restarts
                c.same = 0
                continue
            ring = c.ring
            k = c.k
            v = round(x * c.inv_q)
            i0 = n & mask
            c.same = c.same + 1 if n and v == ring[(n - 1) & mask] else 0
            ring[i0] = v
            # h_n = h_{n-1} B + q_n - q_{n-k} B^k (mod P): the hash of the window q_{n-k+1} .. q_n
            if n >= k:
                h = (c.h * _B + v - ring[(n - k) & mask] * c.bk) % _P
            else:
                h = (c.h * _B + v) % _P
            c.h = h
            if n + 1 < k:
                continue
            t = c.table
            w = ((h ^ (h >> 31)) & bmask) * WAYS
            p0 = t[w]
            p1 = t[w + 1]
            # a live entry (its window still in the ring) whose samples equal the present window; a
            # constant window (c.same >= k - 1) is the stuck check's, not a replay
            if found < 0 and c.same < k - 1:
                # the latest sample first: on healthy noise it differs (p ~ 1e-5), so one compare per entry
                p = p0 if p0 >= 0 and ring[p0 & mask] == v else (p1 if p1 >= 0 and ring[p1 & mask] == v else -1)
                if p >= 0 and n - p < live - k:
                    if _same_window(ring, mask, p, n, k):
                        found = j
                        self.lag = n - p
                    elif (p == p0 and p1 >= 0 and ring[p1 & mask] == v and n - p1 < live - k
                          and _same_window(ring, mask, p1, n, k)):
                        found = j
                        self.lag = n - p1
            # the new entry replaces the older one of the bucket (an empty one first)
            t[w if p0 <= p1 else w + 1] = n
        if found >= 0:
            self.detections += 1
        return found

