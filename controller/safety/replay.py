"""Replay detection on the measured signals (docs/can-bus.md "Replay"): a signal that repeats a window of
its own recent history exactly is a replayed recording, because measurement noise never repeats
bit-exactly.

A node that records frames and sends them again with a continuing alive counter and a valid CRC passes
every E2E check (the counter and the CRC are not secret). What it cannot change without forging new
values is the values themselves: each signal's quantised samples q_n = round(x_n / resolution) are
compared, window by window, with the signal's own last ``horizon`` samples.

For each channel c, the window of its last k_c samples (q_{n-k_c+1} .. q_n) is looked up among the windows
that ended in the last H periods (H = the horizon in periods, a power of two). A window equal to an
earlier one is a replay, unless it is constant (all k_c samples equal: a frozen signal is the stuck
check's finding, controller/safety/health.py). k_c is the shortest window whose false match on healthy
noise is negligible:

    p_c   = q_c / (2 sigma_c sqrt(pi))           probability that two noisy samples are equal
    H p_c^k_c <= REPLAY_FALSE_ALARM              per period and channel, over all H candidate windows

with sigma_c = REPLAY_NOISE_FLOOR x the configured noise (the configuration holds the sensor's upper
bound; the window must also hold for a quieter cell). A channel whose noise does not allow that with
k_c <= MAX_WINDOW is not checked.

The windows are found through a hash table: a polynomial rolling hash of the window mod the Mersenne prime
2^61 - 1 picks one of H buckets of WAYS = 2 entries, each holding the period index of a window that ended
there; a candidate is verified sample by sample against the ring of samples, so a hash collision never
reports a replay. A full bucket drops its oldest entry: a long replay is still found at the first window
whose entry survived. Everything is preallocated at start-up (``array``); ``check`` allocates no container.
RT-safe: ``check``, ``clear``. Not RT-safe: the constructor and ``from_config``.
"""
from __future__ import annotations

import math
from array import array

__all__ = ["ReplayCheck", "REPLAY_FALSE_ALARM", "REPLAY_NOISE_FLOOR", "MAX_WINDOW", "WAYS", "window_length"]

#: accepted probability per period and channel that healthy noise repeats an earlier window (at 500 Hz,
#: one false alarm per channel in about 60 years)
REPLAY_FALSE_ALARM = 1.0e-12
#: the configuration gives the sensor noise's upper bound (the sensor spec: std <= 0.5 % of full scale); a
#: real cell may be quieter, so the window is sized for noise of this fraction of the configured value
REPLAY_NOISE_FLOOR = 1.0e-3
#: longest window k [periods] a channel may need; beyond it the channel is not checked
MAX_WINDOW = 32
#: entries per hash bucket (check() reads both)
WAYS = 2
_P = (1 << 61) - 1   # Mersenne prime modulus of the rolling hash
_B = 1_000_003       # its base


def window_length(sigma: float, q: float, horizon: int) -> int:
    """Shortest window k >= 2 with horizon * p^k <= REPLAY_FALSE_ALARM, p = q / (2 sigma sqrt(pi)) the
    probability that two samples of Gaussian noise sigma quantised with step q are equal (q << sigma);
    0 when no k <= MAX_WINDOW achieves it (no noise, or noise below the resolution). Not RT-safe."""
    if not (sigma > 0.0 and q > 0.0 and horizon > 0):
        return 0
    p = min(1.0, q / (2.0 * sigma * math.sqrt(math.pi)))
    if p >= 1.0:
        return 0
    k = max(2, math.ceil(math.log(REPLAY_FALSE_ALARM / horizon) / math.log(p)))
    return k if k <= MAX_WINDOW else 0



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


class ReplayCheck:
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

    @classmethod
    def from_config(cls, cfg, period_s: float, names, resolutions) -> "ReplayCheck":
        """Channels among T1, T2 [N] (load-cell noise load_cell_noise_fs * load_cell_fs) and xm1, xm2 [m]
        (disp_noise) of [sensors], the windows sized for REPLAY_NOISE_FLOOR of that noise, with their
        resolutions [N or m]; horizon interlock.replay_horizon_s [s];
        period_s the control period [s]. Not RT-safe."""
        se = cfg["sensors"]
        sig_T = se["load_cell_noise_fs"] * se["load_cell_fs"]
        sigmas = {"T1": sig_T, "T2": sig_T, "xm1": se["disp_noise"], "xm2": se["disp_noise"]}
        horizon = int(round(cfg["interlock"]["replay_horizon_s"] / period_s))
        return cls(names, [sigmas[n] * REPLAY_NOISE_FLOOR for n in names], resolutions, horizon)

    @property
    def active(self) -> bool:
        return any(self.windows)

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

    def stats(self) -> dict:
        """JSON-ready summary (allocates)."""
        return {"channels": {nm: k for nm, k in zip(self.names, self.windows)}, "horizon_periods": self.size,
                "detections": self.detections, "last_lag": self.lag}
