"""Cycle timing statistics with no per-cycle allocation of containers.

* ``PhaseStat`` -- count / last / mean / max of one duration (a loop phase, the whole step).
* ``LatencyHistogram`` -- fixed, log-spaced buckets, preallocated at construction; ``record`` is a
  bisect into a preallocated edge list and an increment; percentile queries walk the counts
  (nearest-rank definition) and are meant for the status/telemetry rate, not every cycle.

All values are integer nanoseconds; snapshots convert to microseconds (floats).
"""
from __future__ import annotations

import math
from bisect import bisect_right

__all__ = ["PhaseStat", "LatencyHistogram"]


class PhaseStat:
    """Running count, last, total (mean) and max of a duration in ns."""

    __slots__ = ("count", "total", "last", "max")

    def __init__(self) -> None:
        self.count = 0
        self.total = 0
        self.last = 0
        self.max = 0

    def record(self, ns: int) -> None:
        self.count += 1
        self.total += ns
        self.last = ns
        if ns > self.max:
            self.max = ns

    def reset(self) -> None:
        self.count = self.total = self.last = self.max = 0

    @property
    def mean(self) -> float | None:
        return self.total / self.count if self.count else None

    def snapshot_us(self) -> dict:
        m = self.mean
        return {"count": self.count, "last_us": self.last / 1e3, "mean_us": None if m is None else m / 1e3,
                "max_us": self.max / 1e3}


class LatencyHistogram:
    """Log-spaced fixed-bucket histogram of non-negative durations (ns).

    Bucket edges ``e_i = min_ns * 10**(i / buckets_per_decade)`` (rounded to integer ns, i = 0..n) from
    ``min_ns`` to ``max_ns``; plus an underflow bucket ``[0, min_ns)`` and an overflow bucket
    ``[max_ns, inf)``. A value ``v`` is counted in the bucket with ``e_{i-1} <= v < e_i``. Negative
    values are counted as 0. With the defaults (100 ns .. 10 s, 50 per decade) there are 402 buckets and
    the relative resolution is 10**(1/50) - 1 = 4.7 %.

    ``percentile(q)`` (q in percent) uses the nearest-rank definition: the smallest recorded value ``v``
    such that at least q % of the samples are <= v. It returns the upper edge of the bucket holding
    that rank, clamped to the exact recorded [min, max] -- never below the true percentile, and above it
    by at most one bucket width (exact when all samples in the bucket are equal, e.g. for the max).
    """

    __slots__ = ("min_ns", "max_ns", "buckets_per_decade", "_edges", "_counts", "count", "total", "min", "max")

    def __init__(self, min_ns: int = 100, max_ns: int = 10_000_000_000, buckets_per_decade: int = 50) -> None:
        if not (0 < min_ns < max_ns):
            raise ValueError("need 0 < min_ns < max_ns")
        if buckets_per_decade < 1:
            raise ValueError("buckets_per_decade must be >= 1")
        self.min_ns = int(min_ns)
        self.max_ns = int(max_ns)
        self.buckets_per_decade = int(buckets_per_decade)
        n = math.ceil(self.buckets_per_decade * math.log10(self.max_ns / self.min_ns) - 1e-9)
        edges: list[int] = []
        for i in range(n + 1):
            e = min(int(round(self.min_ns * 10.0 ** (i / self.buckets_per_decade))), self.max_ns)
            if not edges or e > edges[-1]:
                edges.append(e)
        if edges[-1] != self.max_ns:
            edges.append(self.max_ns)
        self._edges = edges
        self._counts = [0] * (len(edges) + 1)
        self.count = 0
        self.total = 0
        self.min = 0
        self.max = 0

    # -- hot path -------------------------------------------------------------------------------------
    def record(self, ns: int) -> None:
        if ns < 0:
            ns = 0
        self._counts[bisect_right(self._edges, ns)] += 1
        if self.count == 0:
            self.min = self.max = ns
        elif ns > self.max:
            self.max = ns
        elif ns < self.min:
            self.min = ns
        self.count += 1
        self.total += ns

    # -- queries (status rate) ------------------------------------------------------------------------
    @property
    def n_buckets(self) -> int:
        return len(self._counts)

    def reset(self) -> None:
        for i in range(len(self._counts)):
            self._counts[i] = 0
        self.count = self.total = self.min = self.max = 0

    def bucket_bounds(self, index: int) -> tuple[int, int | None]:
        """[lower, upper) of bucket ``index`` in ns (upper None for the overflow bucket)."""
        lo = 0 if index == 0 else self._edges[index - 1]
        hi = self._edges[index] if index < len(self._edges) else None
        return lo, hi

    def buckets(self) -> list[tuple[int, int | None, int]]:
        """Non-empty buckets as (lower_ns, upper_ns or None, count)."""
        return [(*self.bucket_bounds(i), c) for i, c in enumerate(self._counts) if c]

    def percentile(self, q: float) -> int | None:
        """Nearest-rank q-th percentile (0 < q <= 100) in ns, to bucket resolution; None if empty."""
        if not 0 < q <= 100:
            raise ValueError("q must be in (0, 100]")
        n = self.count
        if n == 0:
            return None
        rank = max(1, math.ceil(q * n / 100.0 - 1e-9))
        acc = 0
        for i, c in enumerate(self._counts):
            acc += c
            if acc >= rank:
                hi = self._edges[i] if i < len(self._edges) else self.max
                return min(max(hi, self.min), self.max)
        return self.max  # pragma: no cover - rank <= n always reached

    def p50(self) -> int | None:
        return self.percentile(50)

    def p99(self) -> int | None:
        return self.percentile(99)

    @property
    def mean(self) -> float | None:
        return self.total / self.count if self.count else None

    def snapshot_us(self) -> dict:
        def us(v):
            return None if v is None else v / 1e3
        empty = self.count == 0
        return {"count": self.count, "p50_us": us(self.p50()), "p99_us": us(self.p99()),
                "p999_us": us(self.percentile(99.9)) if not empty else None,
                "max_us": None if empty else self.max / 1e3, "min_us": None if empty else self.min / 1e3,
                "mean_us": us(self.mean)}
