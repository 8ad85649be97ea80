"""The predicted margin ahead of the deceleration onset (controller/safety/transient.py): the excursion the
end of the acceleration raised is measured, the time to the onset follows from the encoder and the plan,
and the prediction is given only inside the WARN horizon and the window after the onset."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controller.safety.transient import TransientWatch
from io_adapters.states import HoistingPhase
from plant_sim.model.profile import HoistingProfile, profile_state

PROFILE = HoistingProfile(l0=900.0, lift=832.0, a_h=0.8, v_max=13.0)
DT = 0.002
HORIZON = 0.42


def _phase(t: float) -> int:
    p = PROFILE
    if t <= 0.0:
        return int(HoistingPhase.IDLE)
    if t < p.t1:
        return int(HoistingPhase.ACCELERATION)
    if t < p.t2:
        return int(HoistingPhase.CONSTANT)
    if t < p.tf:
        return int(HoistingPhase.DECELERATION)
    return int(HoistingPhase.STOPPED)


def _eta(t: float, base: float = 0.03, bump: float = 0.044) -> float:
    # a transient after each mid-trip change of acceleration: a half-sine bump of 0.6 s, peak at 0.3 s
    p = PROFILE
    for tj in (p.t1, p.t2):
        if tj <= t < tj + 0.6:
            return base + bump * math.sin(math.pi * (t - tj) / 0.6)
    return base


def _run(watch: TransientWatch, t_from: float, t_to: float):
    arr = PROFILE.as_array()
    out = []
    for t in np.arange(t_from, t_to, DT):
        s, sd, _, _, _, _ = profile_state(t, arr)
        out.append((t, watch.update(t, _phase(t), _eta(t), s, sd, PROFILE.a_h, PROFILE.lift, HORIZON), watch.tau))
    return out


def test_the_time_to_the_deceleration_onset_is_the_distance_left_before_the_braking_distance_at_the_speed():
    watch = TransientWatch(1.0)
    rows = _run(watch, 0.0, PROFILE.t2 - DT)
    taus = [(t, tau) for t, _, tau in rows if t > PROFILE.t1 + 1.5]
    # the closed-form profile's own t2 is the independent reference
    assert max(abs(tau - (PROFILE.t2 - t)) for t, tau in taus) < 1e-6


def test_the_deceleration_onset_is_predicted_from_the_excursion_the_end_of_the_acceleration_raised():
    watch = TransientWatch(1.0)
    rows = _run(watch, 0.0, PROFILE.tf)
    assert watch.rise == pytest.approx(0.044, abs=2e-4) and watch.fall == pytest.approx(0.0, abs=1e-12)
    predicted = [(t, e) for t, e, _ in rows if e == e]
    t_first, t_last = predicted[0][0], predicted[-1][0]
    # inside the WARN horizon before the onset, and through the window after it, nowhere else
    assert t_first == pytest.approx(PROFILE.t2 - HORIZON, abs=2 * DT)
    assert t_last == pytest.approx(PROFILE.t2 + 1.0, abs=2 * DT)
    # the predicted extreme: the value before the onset plus the twin's rise
    assert all(e == pytest.approx(0.03 + 0.044, abs=2e-4) for _, e in predicted)
    # the true excursion after the onset reaches what was predicted
    assert max(_eta(t) for t, _ in predicted) == pytest.approx(0.074, abs=2e-4)


def test_nothing_is_predicted_before_a_twin_has_been_measured_in_the_present_trip():
    watch = TransientWatch(1.0)
    _run(watch, 0.0, PROFILE.t2 - 1.0)
    assert watch.rise == watch.rise
    # the conveyance comes to rest (a stopped or aborted trip): the next trip measures its own twin
    watch.update(70.0, int(HoistingPhase.STOPPED), 0.03, 0.0, 0.0, PROFILE.a_h, PROFILE.lift, HORIZON)
    assert watch.rise != watch.rise
    # a constant-speed stage without a measured end of acceleration predicts nothing, even at the onset
    for t in np.arange(PROFILE.t2 - 1.0, PROFILE.t2, DT):
        s, sd, _, _, _, _ = profile_state(t, PROFILE.as_array())
        assert math.isnan(watch.update(t, int(HoistingPhase.CONSTANT), 0.09, s, sd, PROFILE.a_h, PROFILE.lift,
                                       HORIZON))


def test_a_window_that_is_not_a_positive_time_is_refused_naming_it():
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="window_s"):
            TransientWatch(bad)
