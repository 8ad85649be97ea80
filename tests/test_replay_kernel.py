"""The compiled replay check (controller/safety/replay.py ``replay_kernel``) against the plain-Python check it
replaced (tests/oracles/python_replay.py: array rings, big-integer hash arithmetic): the same verdict, lag
and detection count after every sample, on seeded noisy streams with replays at random lags (inside and
beyond the horizon), constant stretches, NaN samples, negative and large values, clears, and horizons small
enough that hash buckets collide and entries are evicted."""
import math
import random

import pytest

from controller.safety.replay import ReplayCheck
from tests.oracles.python_replay import PythonReplayCheck


def stream(rng, n, nch, q, sigma, run):
    hist = []
    base = [rng.uniform(-5e4, 5e5) for _ in range(nch)]
    i = 0
    while i < n:
        kind = rng.random()
        if kind < 0.1 and len(hist) > 4:        # a replay of an earlier stretch
            lag = rng.randrange(1, min(len(hist), 400))   # mostly inside the horizon, sometimes beyond
            for _ in range(rng.randrange(1, run)):
                hist.append(list(hist[-lag]))
                i += 1
        elif kind < 0.13:                        # a frozen signal
            v = list(hist[-1]) if hist else list(base)
            for _ in range(rng.randrange(2, 30)):
                hist.append(list(v))
                i += 1
        elif kind < 0.15:                        # a NaN on one channel
            v = [b + rng.gauss(0, sigma) for b in base]
            v[rng.randrange(nch)] = math.nan
            hist.append(v)
            i += 1
        else:
            hist.append([b + q * round(rng.gauss(0, sigma) / q) for b in base])
            i += 1
    return hist


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_replay_check_gives_the_python_checks_verdict_lag_and_count_after_every_sample(seed):
    rng = random.Random(seed)
    nch = 1 + seed % 3
    q = [0.1, 1e-5, 0.5][:nch] + [0.1] * max(0, nch - 3)
    sigma = rng.choice([0.2, 0.5, 3.0])             # few quantisation steps: samples repeat by chance too
    horizon = rng.choice([3, 8, 50, 700])
    sig = [sigma * qq / 0.1 for qq in q]
    new, old = ReplayCheck(["a", "b", "c"][:nch], sig, q, horizon), PythonReplayCheck(["a", "b", "c"][:nch], sig, q, horizon)
    assert new.windows == old.windows and new.size == old.size and all(new.windows)
    found = 0
    for i, v in enumerate(stream(rng, 4000, nch, q[0], sigma, 2 * max(new.windows) + 2)):
        v = [x * qq / q[0] if x == x else x for x, qq in zip(v, q)]
        a, b = new.check(v), old.check(v)
        assert (a, new.lag, new.detections, new.n) == (b, old.lag, old.detections, old.n), (i, v)
        found += a >= 0
        if rng.random() < 0.002:
            new.clear()
            old.clear()
    assert found > 0 or new.size <= 2 * max(new.windows)   # a ring shorter than two windows finds nothing


def test_windows_at_every_length_and_a_horizon_of_two_agree_with_the_python_check():
    # short windows (coarse noise) on the smallest ring: every bucket collides, every entry is evicted
    rng = random.Random(99)
    for sigma in (0.04, 0.06, 0.1, 0.3):
        new, old = ReplayCheck(["T"], [sigma], [0.1], 2), PythonReplayCheck(["T"], [sigma], [0.1], 2)
        for i in range(3000):
            v = [0.1 * rng.randrange(-3, 4) + (1e12 if i % 97 == 0 else 0.0)]
            assert (new.check(v), new.lag, new.detections) == (old.check(v), old.lag, old.detections)
