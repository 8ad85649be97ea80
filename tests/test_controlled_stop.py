"""The PLC's jerk-limited controlled stop (plant_sim/model/controlled_stop.py), proven against independent
references: the stop's acceleration history integrated numerically (kinematics), and the guide-contact
force as the numerical convolution of the step ring-down with that history (disturbances)."""
from __future__ import annotations

import numpy as np
import pytest

from plant_sim.model.controlled_stop import ramp_ring_down
from plant_sim.model.disturbances import DisturbanceParams, disturbance_state
from plant_sim.model.profile import P_A_STOP, P_T1, P_T2, P_T_REST, P_T_STOP, P_TF, HoistingProfile, profile_state, set_stop

PROFILE = HoistingProfile(900.0, 832.0, 0.65, 13.0)
DT = 1e-4


def _history(prof, t0, t1, dt=DT):
    t = np.arange(t0, t1, dt)
    return t, np.array([profile_state(tt, prof)[:3] for tt in t])


@pytest.mark.parametrize("t_stop, what", [(3.0, "acceleration"), (30.0, "constant speed"), (0.1, "low speed")])
def test_a_jerk_limited_stop_keeps_its_jerk_and_deceleration_and_rests_where_its_integral_says(t_stop, what):
    a_s, j = 0.65, 1.0
    prof = PROFILE.with_stop_array()
    s0, v0, a0 = profile_state(t_stop, prof)[:3]
    set_stop(prof, t_stop, a_s, j)
    assert prof[P_T_STOP] == t_stop and prof[P_TF] == prof[P_T_REST]
    t, st = _history(prof, max(t_stop - 0.5, 0.01), prof[P_T_REST] + 1.0)
    s, sd, sdd = st.T
    # the jerk limit holds everywhere (no step at the onset, at the hold, or at rest), so does the deceleration
    assert np.abs(np.diff(sdd)).max() <= j * DT * (1 + 1e-9)
    assert sdd.min() >= -a_s - 1e-12
    # independent reference: sddot integrated twice by the trapezoidal rule reproduces sdot and s
    v_num = sd[0] + np.concatenate([[0.0], np.cumsum(0.5 * (sdd[1:] + sdd[:-1]) * DT)])
    s_num = s[0] + np.concatenate([[0.0], np.cumsum(0.5 * (v_num[1:] + v_num[:-1]) * DT)])
    assert np.abs(v_num - sd).max() < 1e-9
    assert np.abs(s_num - s).max() < 1e-6
    # at rest from t_rest on, never reversing
    assert sd.min() >= -1e-12 and sd[-1] == 0.0 and sdd[-1] == 0.0
    rest = t >= prof[P_T_REST]
    assert np.all(sd[rest] == 0.0)
    if what == "low speed":
        # a slow stop never reaches the full deceleration: its peak is sqrt(j v0 + a0^2 / 2)
        assert prof[P_A_STOP] == pytest.approx(np.sqrt(j * v0 + 0.5 * a0 * a0)) and prof[P_A_STOP] < a_s
    else:
        assert prof[P_A_STOP] == a_s


def test_the_stage_switches_move_with_a_jerk_limited_stop_and_its_own_deceleration_is_kept():
    prof = PROFILE.with_stop_array()
    set_stop(prof, 3.0, 0.65, 1.0)
    assert prof[P_T1] == prof[P_T2] == 3.0
    before = PROFILE.as_array()
    assert profile_state(2.9, prof)[:3] == profile_state(2.9, before)[:3]
    # in the trip's own deceleration at the same rate, the profile is kept (it stops as fast already)
    p2 = PROFILE.with_stop_array()
    set_stop(p2, PROFILE.t2 + 1.0, 0.65, 1.0)
    assert p2[P_T_STOP] == np.inf
    # a harder stop from the deceleration stage ramps from -a_h to the stop's deceleration
    p3 = PROFILE.with_stop_array()
    set_stop(p3, PROFILE.t2 + 1.0, 0.9, 1.0)
    assert p3[P_T_STOP] == PROFILE.t2 + 1.0 and p3[P_T2] == PROFILE.t2
    assert profile_state(PROFILE.t2 + 1.0 + 0.1, p3)[2] == pytest.approx(-0.65 - 0.1)


def test_the_ramp_ring_down_is_the_convolution_of_the_step_ring_down_and_tends_to_it_for_a_short_ramp():
    omega_g, tau_g = 5.0, 2.0
    u = np.arange(0.0, 8.0, 1e-4)
    h = np.exp(-u / tau_g) * np.sin(omega_g * u)
    for T in (0.3, 1.3):
        for tau in (0.2, 1.0, 2.5, 6.0):
            # (1/T) int_0^min(tau, T) h(tau - w) dw by the midpoint rule
            w = np.arange(0.0, min(tau, T), 1e-5) + 0.5e-5
            ref = np.sum(np.exp(-(tau - w) / tau_g) * np.sin(omega_g * (tau - w))) * 1e-5 / T
            assert ramp_ring_down(tau, T, omega_g, tau_g) == pytest.approx(ref, abs=1e-6)
    assert ramp_ring_down(2.0, 1e-6, omega_g, tau_g) == pytest.approx(np.exp(-2.0 / tau_g) * np.sin(omega_g * 2.0),
                                                                       rel=1e-5)
    assert ramp_ring_down(0.0, 0.5, omega_g, tau_g) == 0.0 and h[0] == 0.0


@pytest.mark.parametrize("direction", [1, -1])
def test_the_guide_contact_force_of_a_jerk_limited_stop_is_the_response_to_the_profiles_acceleration_history(direction):
    dist = DisturbanceParams(kappa=-0.95, omega_g=5.0, tau_g=2.0)
    ms = 40000.0
    dp = dist.as_array(ms)
    prof = PROFILE.with_direction(direction).with_stop_array()
    set_stop(prof, 3.0, 0.65, 1.0)
    out = np.zeros(9)
    # independent reference: F_g = kappa ms sum over the acceleration history's increments of
    # d(direction sddot) h(t - u), the profile sampled at DT (the step at t = 0 included)
    t_hist, st = _history(prof, -DT, 14.0)
    up = direction * st[:, 2]
    d_up = np.diff(up)
    u = t_hist[1:]
    for t in (2.0, 3.6, 4.3, 6.0, 7.7, 9.0, 13.0):
        s, sd, sdd = profile_state(t, prof)[:3]
        disturbance_state(t, s, sd, sdd, prof, dp, out)
        m = u < t
        Fg = np.sum(d_up[m] * np.exp(-(t - u[m]) / 2.0) * np.sin(5.0 * (t - u[m])))
        assert out[6] == pytest.approx(0.5 * -0.95 * ms * Fg, abs=2e-3 * 0.95 * ms * 0.65)
