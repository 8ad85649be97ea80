"""The interlock on whole trips through the service and the CAN plant with the plant's sensor noise on:
no nuisance TRIP under 1 % FS load-cell noise at a 200 Hz control rate, and the predicted-breach channel
and the WARN ahead of the TRIP on a breach that develops in the plant (the fault-matrix row
`developing-breach`). Full trips: marked slow (the figures of every case: benchmarks/bench_interlock.py)."""
import numpy as np
import pytest

from controller.bench.faults_matrix import CASES, run_trip
from controller.config import load_config
from controller.safety.interlock import REASON_NAMES, TRIP, WARN

pytestmark = [pytest.mark.slow, pytest.mark.faults]


def test_one_percent_fs_load_cell_noise_at_200_hz_does_not_trip_a_trip_that_stays_below_the_reserve():
    cfg = load_config().with_overrides({"sensors.load_cell_noise_fs": 0.01, "service.control_rate_hz": 200.0})
    tt = run_trip(cfg)
    armed = tt.armed()
    true = np.abs(np.array(tt.true_eta[armed:]))
    # the premise: the true imbalance stays below eta_max - eta_reserve (the design-basis trip, 0.0675 here)
    assert true.max() < cfg["safety"]["eta_max"] - cfg["interlock"]["eta_reserve"]
    latched = [(k / tt.rate, REASON_NAMES[r]) for k, s, r in tt.trace[armed:] if s >= TRIP]
    assert not latched, f"nuisance trip at a true max |eta| {true.max():.4f}: {latched[:1]}"
    assert tt.design.tau > 0.25   # the noisier, slower case gets the longer filter (0.30 s)


def test_a_breach_developing_in_the_plant_is_warned_and_tripped_within_the_rows_deadline():
    case = next(c for c in CASES if c.id == "developing-breach")
    cfg = load_config().with_overrides(dict(case.overrides))
    tt = run_trip(cfg)
    armed = tt.armed()
    trip = tt.first(lambda s, r: s >= TRIP, armed)
    assert trip is not None, "the combined case does not breach"
    k_trip, state, reason = tt.trace[trip]
    assert (state, REASON_NAMES[reason]) == (case.state, case.reason)
    assert trip - armed + 1 <= case.deadline
    onset = tt.warn_onset(trip)
    assert tt.trace[onset][1] == WARN
    assert (k_trip - tt.trace[onset][0]) / tt.rate >= case.warn_lead_s
    assert abs(tt.true_eta[trip]) == pytest.approx(cfg["safety"]["eta_max"], abs=0.003)   # tripped at the limit
