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
whose entry survived. Everything is preallocated at start-up in one int64 arena, and a period's check of
every channel is one compiled call (``replay_kernel``), the hash reduced mod P in int64 to the values
Python's big integers give. ``check`` allocates nothing. RT-safe: ``check``, ``clear``. Not RT-safe: the
constructor (compiles or loads the kernel) and ``from_config``.
"""
from __future__ import annotations

import math

import numba
import numpy as np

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



# the state of all channels in one int64 arena (one compiled call per period, two array arguments):
# [n, lag, detections], then per channel [k, B^k mod P, h, same], then the rings (size each), then the
# hash tables (WAYS * size each)
_N, _LAG, _DET, _HEAD = 0, 1, 2, 3
_CH_K, _CH_BK, _CH_H, _CH_SAME, _CH_W = 0, 1, 2, 3, 4
#: a quantised sample must stay well inside int64 (round(x / q) exact): beyond it the sample is treated as NaN
_Q_LIMIT = float(1 << 62)


@numba.njit(cache=True, inline="always")
def _mod_p(x):
    """x mod P for 0 <= x < 2^63 (2^61 = 1 mod P). RT-safe."""
    r = (x & _P) + (x >> 61)
    return r - _P if r >= _P else r


@numba.njit(cache=True, inline="always")
def _mulmod_p(a, b):
    """a b mod P for 0 <= a, b < P, in int64 (the halves of 31 and 30 bits: 2^62 = 2 and 2^61 = 1 mod P).
    RT-safe."""
    au = a >> 31
    ad = a & 0x7FFFFFFF
    bu = b >> 31
    bd = b & 0x7FFFFFFF
    mid = ad * bu + au * bd
    s = _mod_p(2 * au * bu + (mid >> 30) + ((mid & 0x3FFFFFFF) << 31))
    return _mod_p(s + ad * bd)


@numba.njit(cache=True)
def replay_kernel(I, F, nch, size):
    """One period of the check on the arena ``I`` (layout above) with this period's samples in
    F[nch:2 nch] (physical units; F[:nch] = 1 / resolution per channel): returns the first channel whose
    latest window of k samples equals one that ended within the horizon, else -1 (module docstring).
    The hash is the same polynomial mod P as Python's big integers give (every term reduced mod P in
    int64), so the buckets, the entries kept and the findings are those of the arithmetic as written:
    h_n = h_{n-1} B + q_n - q_{n-k} B^k (mod P). RT-safe."""
    n = I[_N]
    I[_N] = n + 1
    mask = size - 1
    live = size
    found = -1
    ring0 = _HEAD + _CH_W * nch
    tab0 = ring0 + nch * size
    for j in range(nch):
        c = _HEAD + _CH_W * j
        k = I[c + _CH_K]
        if k == 0:
            continue
        x = F[nch + j]
        y = x * F[j]
        if not (abs(y) < _Q_LIMIT):   # NaN (the NaN check owns it): the window restarts
            I[c + _CH_SAME] = 0
            continue
        r = ring0 + j * size
        v = np.int64(np.rint(y))
        i0 = n & mask
        I[c + _CH_SAME] = I[c + _CH_SAME] + 1 if n > 0 and v == I[r + ((n - 1) & mask)] else 0
        I[r + i0] = v
        h = _mulmod_p(I[c + _CH_H], _B) + v % _P
        if n >= k:
            h -= _mulmod_p(I[r + ((n - k) & mask)] % _P, I[c + _CH_BK])
        h = h % _P
        I[c + _CH_H] = h
        if n + 1 < k:
            continue
        w = tab0 + j * WAYS * size + ((h ^ (h >> 31)) & mask) * WAYS
        p0 = I[w]
        p1 = I[w + 1]
        # a live entry (its window still in the ring) whose samples equal the present window; a constant
        # window (same >= k - 1) is the stuck check's, not a replay
        if found < 0 and I[c + _CH_SAME] < k - 1:
            # the latest sample first: on healthy noise it differs (p ~ 1e-5), so one compare per entry
            p = -1
            if p0 >= 0 and I[r + (p0 & mask)] == v:
                p = p0
            elif p1 >= 0 and I[r + (p1 & mask)] == v:
                p = p1
            if p >= 0 and n - p < live - k:
                if _same_window(I, r, mask, p, n, k):
                    found = j
                    I[_LAG] = n - p
                elif (p == p0 and p1 >= 0 and I[r + (p1 & mask)] == v and n - p1 < live - k
                      and _same_window(I, r, mask, p1, n, k)):
                    found = j
                    I[_LAG] = n - p1
        # the new entry replaces the older one of the bucket (an empty one first)
        I[w if p0 <= p1 else w + 1] = n
    if found >= 0:
        I[_DET] += 1
    return found


@numba.njit(cache=True, inline="always")
def _same_window(I, r, mask, p, n, k):
    """The k samples of the ring at I[r:] ending at position p equal the k ending at n (their latest
    already compared). RT-safe."""
    i = 1
    while i < k and I[r + ((p - i) & mask)] == I[r + ((n - i) & mask)]:
        i += 1
    return i == k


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
        nch = len(self.names)
        self._nch = nch
        self._tab0 = _HEAD + _CH_W * nch + nch * size
        self._I = np.zeros(self._tab0 + nch * WAYS * size, dtype=np.int64)
        self._F = np.zeros(2 * nch)
        for j, (k, q) in enumerate(zip(self.windows, resolutions)):
            c = _HEAD + _CH_W * j
            self._I[c + _CH_K] = k
            self._I[c + _CH_BK] = pow(_B, k, _P)   # B^k mod P: removes the sample leaving the window
            self._F[j] = 1.0 / q
        self.clear()
        replay_kernel(self._I.copy(), self._F.copy(), nch, size)   # compiled (or loaded) before the loop

    def _state(self):
        """The state vectors (controller/safety/arena.py): 1 / resolution and samples, the int64 arena."""
        return (self._F, self._I)

    def _bind(self, views) -> None:
        self._F, self._I = views

    @property
    def n(self) -> int:
        """Samples taken since the last clear."""
        return int(self._I[_N])

    @property
    def lag(self) -> int:
        return int(self._I[_LAG])

    @property
    def detections(self) -> int:
        return int(self._I[_DET])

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
        """Forget the history (service activation). RT-safe (fills of the preallocated arena)."""
        I = self._I
        I[self._tab0:] = -1
        for j in range(self._nch):
            c = _HEAD + _CH_W * j
            I[c + _CH_H] = 0
            I[c + _CH_SAME] = 0
        I[_N] = 0

    def check(self, values) -> int:
        """Take this period's sample of every channel (``values`` in the order of ``names``, physical units;
        a non-finite one restarts its channel's window) and return the index of the first channel whose
        window of its last k samples equals a window that ended within the horizon, else -1. RT-safe."""
        F = self._F
        nch = self._nch
        j = 0
        for x in values:
            F[nch + j] = x
            j += 1
        return replay_kernel(self._I, F, nch, self.size)

    def stats(self) -> dict:
        """JSON-ready summary (allocates)."""
        return {"channels": {nm: k for nm, k in zip(self.names, self.windows)}, "horizon_periods": self.size,
                "detections": self.detections, "last_lag": self.lag}
