"""Detection of the interlock against independent references: the encoder plausibility against a closed-form
trapezoidal trip in both directions, the derived eta filter against the noise it is derived for (a Monte
Carlo count), the predicted-breach WARN/TRIP on a ramp."""
import math

import numpy as np
import pytest

from controller.config import load_config
from controller.safety.encoder import EncoderCheck
from controller.safety.eta_filter import EtaFilter, derive, design
from controller.safety.interlock import (OK, R_ENCODER_POSITION, R_ENCODER_SPEED, R_ETA_PREDICTED,
                                         R_MARGIN_PREDICTED, R_NONE, TRIP, WARN, Interlock)
from io_adapters.states import HoistingPhase

H = 0.002
W = 3.9e5


def trapezoid(t, a, v, lift):
    """Closed-form s(t), sdot(t), phase of a trapezoidal trip (independent of plant_sim's profile)."""
    t1 = v / a
    tf = lift / v + t1
    if t <= 0:
        return 0.0, 0.0, HoistingPhase.IDLE
    if t < t1:
        return 0.5 * a * t * t, a * t, HoistingPhase.ACCELERATION
    if t < tf - t1:
        return 0.5 * a * t1 * t1 + v * (t - t1), v, HoistingPhase.CONSTANT
    if t < tf:
        r = tf - t
        return lift - 0.5 * a * r * r, a * r, HoistingPhase.DECELERATION
    return lift, 0.0, HoistingPhase.STOPPED


def encoder(**kw):
    args = dict(v_max=13.0, a_h=0.65, lift=832.0, speed_tol=0.1, position_tol=0.5, min_s=0.01, period_s=H)
    args.update(kw)
    return EncoderCheck(**args)


@pytest.mark.parametrize("sign", [+1, -1], ids=["sdot-positive", "sdot-negative"])
def test_a_healthy_trip_in_either_sign_of_the_encoder_passes_every_encoder_check(sign):
    enc = encoder()
    found = set()
    for k in range(-500, int(86 / H)):
        s, sd, ph = trapezoid(k * H, 0.65, 13.0, 832.0)
        found.add(enc.check(sign * s if sign > 0 else 832.0 - s, sign * sd, ph, H))
    assert found == {R_NONE}


def test_a_speed_beyond_the_profile_or_a_moving_drum_at_rest_is_an_encoder_speed_fault():
    enc = encoder()
    v = [enc.check(10.0 - 20.0 * H * k, -20.0, HoistingPhase.CONSTANT, H) for k in range(6)]
    assert v.index(R_ENCODER_SPEED) == 4            # 5 periods of persistence (encoder_min_s)
    enc = encoder()
    v = [enc.check(0.3 * H * k, 0.3, HoistingPhase.IDLE, H) for k in range(6)]
    assert v[-1] == R_ENCODER_SPEED                 # 0.3 m/s while the PLC says the conveyance rests
    enc = encoder(lift=50.0)                        # a short lift never reaches v_max: v_peak = sqrt(a_h lift)
    assert enc.v_limit == pytest.approx(math.sqrt(0.65 * 50.0) + 0.1)


def test_a_position_away_from_the_integrated_speed_is_an_encoder_position_fault_and_one_glitch_is_not():
    enc = encoder()
    out = []
    for k in range(400):
        s, sd, ph = trapezoid(k * H, 0.65, 13.0, 832.0)
        out.append(enc.check(800.0 if k >= 300 else s, sd, ph, H))
    assert out.index(R_ENCODER_POSITION) == 304
    enc = encoder()
    out = []
    for k in range(400):
        s, sd, ph = trapezoid(k * H, 0.65, 13.0, 832.0)
        out.append(enc.check(800.0 if k == 300 else s, sd, ph, H))
    assert set(out) == {R_NONE}
    enc = encoder()
    assert enc.check(-1.0, 0.0, HoistingPhase.IDLE, H) == R_NONE and enc._n_pos == 1   # below the shaft


def test_a_new_trip_at_the_loading_station_re_anchors_the_position():
    enc = encoder()
    assert enc.check(832.0, 0.0, HoistingPhase.STOPPED, H) == R_NONE
    assert {enc.check(0.0, 0.0, HoistingPhase.IDLE, H) for _ in range(10)} == {R_NONE}


def test_the_eta_filter_keeps_k_sigmas_of_its_noise_inside_the_reserve_counted_on_noise():
    d = design(5000.0, 3.66e5, 0.007, 4.0, 1.0 / 200)   # 1 % FS of 500 kN at 200 Hz
    assert 4.0 * d.sigma_f == pytest.approx(0.007)
    rng = np.random.default_rng(11)
    T1 = 1.83e5 + 5000.0 * rng.standard_normal(200_000)
    T2 = 1.83e5 + 5000.0 * rng.standard_normal(200_000)
    eta = (T1 - T2) / (T1 + T2)
    assert np.std(eta) == pytest.approx(d.sigma_eta, rel=0.02)
    f = EtaFilter(d.alpha)
    y = np.array([f.update(x) for x in eta])[2000:]
    assert np.std(y) == pytest.approx(d.sigma_f, rel=0.05)
    # the ramp lag tau = h (1 - alpha) / alpha
    f = EtaFilter(d.alpha)
    ramp = 0.01 * np.arange(20_000) * (1.0 / 200)
    y = np.array([f.update(x) for x in ramp])
    assert ramp[-1] - y[-1] == pytest.approx(0.01 * d.tau, rel=1e-6)


def test_the_default_filter_is_derived_from_the_configured_noise_and_the_control_rate():
    cfg = load_config()
    d500 = derive(cfg, 1.0 / 500)
    d200 = derive(cfg.with_overrides({"sensors.load_cell_noise_fs": 0.01}), 1.0 / 200)
    ms, g, a_h = cfg["conveyance"]["ms"], cfg["environment"]["g"], cfg["profile"]["a_h"]
    assert d500.sigma_eta == pytest.approx(math.sqrt(2) * 2500.0 / (ms * (g - a_h)), rel=1e-9)
    assert 0.02 < d500.tau < 0.04 and 0.25 < d200.tau < 0.35   # noisier and slower: a longer filter


def test_the_predicted_breach_warns_warn_lead_s_before_it_trips_on_a_ramp_and_before_the_measured_limit():
    il = Interlock(0.1, warn_margin=0.02, hysteresis=0.005, warn_min_s=0.01, predict_horizon_s=0.2,
                   predict_min_s=0.01, lag_s=0.03, warn_lead_s=0.2)
    il.evaluate(0.0, 0.0, W)
    assert il.reset()
    rate = 0.05   # /s
    t_warn = t_trip = None
    for k in range(1, 2000):
        t = k * H
        true = 0.05 + rate * t
        st = il.evaluate(t, true - rate * 0.03, W, eta_dot=rate)   # the filtered eta lags by 0.03 s
        if st == WARN and t_warn is None:
            t_warn = t
            assert il.reason == R_MARGIN_PREDICTED
        if st == TRIP:
            t_trip = t
            assert il.reason == R_ETA_PREDICTED
            break
    # WARN when eta + rate (0.2 + 0.2) = 0.08, TRIP when eta + rate 0.2 = 0.1: 0.6 s apart on this ramp
    assert t_trip - t_warn >= 0.2 + 0.02 / rate - 0.02
    assert 0.05 + rate * t_trip < 0.1 - rate * 0.2 + 0.002   # tripped 0.2 s before the true limit


def test_a_predicted_warn_turns_into_margin_low_and_clears_only_when_both_margins_are_back():
    il = Interlock(0.1, warn_margin=0.02, hysteresis=0.005, warn_min_s=0.0, predict_horizon_s=0.2, warn_lead_s=0.2)
    il.evaluate(0.0, 0.0, W)
    assert il.reset()
    assert il.evaluate(1.0, 0.07, W, eta_dot=0.05) == WARN and il.reason == R_MARGIN_PREDICTED
    il.evaluate(1.1, 0.085, W, eta_dot=0.0)
    assert il.reason != R_MARGIN_PREDICTED
    il.evaluate(1.2, 0.07, W, eta_dot=0.02)      # measured margin 0.03 > 0.025, predicted 0.022: still WARN
    assert il.state == WARN
    assert il.evaluate(1.3, 0.07, W, eta_dot=0.0) == OK


def test_the_eta_filter_rederived_at_a_measured_load_keeps_its_filtered_noise_inside_the_reserve():
    # independent check: Monte Carlo of the filter at the empty conveyance's load, against the reserve
    import numpy as np

    from controller.safety.eta_filter import EtaFilter, alpha_for, design

    sigma_T, reserve, k, h = 2500.0, 0.007, 4.0, 0.002
    loaded = design(sigma_T, 40000 * (9.8 - 0.65), reserve, k, h)
    f = EtaFilter.from_design(loaded, reserve, k, h)
    D_empty = 15000 * (9.8 - 0.65)
    lag = f.follow_load(D_empty)
    assert f.alpha == alpha_for(sigma_T, D_empty, reserve, k) < loaded.alpha
    assert lag == pytest.approx(h * (1 - f.alpha) / f.alpha) and lag > 0.2
    rng = np.random.default_rng(3)
    n = 200_000
    # eta noise of the empty conveyance: (dT1 - dT2) / D
    eta = (rng.normal(0, sigma_T, n) - rng.normal(0, sigma_T, n)) / D_empty
    out = np.empty(n)
    for i in range(n):
        out[i] = f.update(eta[i])
    sigma_f = out[5000:].std()
    assert k * sigma_f <= reserve * 1.05
    # the loaded trip's filter on the empty conveyance's noise would not fit: the re-derivation is needed
    assert k * (2 ** 0.5 * sigma_T / D_empty) * (loaded.alpha / (2 - loaded.alpha)) ** 0.5 > 2 * reserve


def test_set_lag_moves_both_prediction_horizons_and_leaves_the_integrity_parameters_alone():
    cfg = load_config()
    from controller.safety.interlock import Interlock

    il = Interlock.from_config(cfg, lag_s=0.03)
    before = il.params()
    il.set_lag(0.2)
    assert il._h_trip == pytest.approx(il.predict_horizon_s + 0.2)
    assert il._h_warn == pytest.approx(il.predict_horizon_s + 0.2 + il.warn_lead_s)
    assert il.params() == before


def test_a_stuck_load_cell_does_not_leave_a_gap_in_the_encoder_integral_that_faults_a_healthy_encoder():
    # a 1 s freeze of T1 while hoisting at 13 m/s: input_stuck while it lasts, nothing after it
    from controller.safety.health import HealthMonitor
    from controller.service.ports import Measurement
    from controller.safety.interlock import R_INPUT_STUCK, R_NONE

    cfg = load_config()
    h = HealthMonitor(cfg, 0.002)
    rng = np.random.default_rng(1)
    verdicts = []
    s = 100.0
    for k in range(1500):
        s += 13.0 * 0.002
        T1 = 2.0e5 if 300 <= k < 800 else 2.0e5 + rng.normal(0, 100)
        m = Measurement(T1=T1, T2=2.0e5 + rng.normal(0, 100), xm1=0.01 + rng.normal(0, 1e-4),
                        xm2=0.02 + rng.normal(0, 1e-4), I1=0.5, I2=0.5, s=s, sdot=13.0, phase=2)
        verdicts.append(h.check_inputs(m, 0))
    assert R_INPUT_STUCK in verdicts[300:800]
    assert set(verdicts[820:]) == {R_NONE}
