import math
import re
from pathlib import Path

import pytest

from controller.safety.health import INPUT_REASONS, ConfigIntegrity, HealthMonitor, WindowCounter, input_reason
from controller.safety.interlock import (FAULT, OK, R_BUS_ERROR, R_DRIVER_FAULT, R_DRIVER_TRACKING, R_E2E_COUNTER,
                                         R_E2E_CRC, R_ETA_LIMIT, R_ETA_PREDICTED, R_INPUT_INVALID, R_INPUT_NAN,
                                         R_INPUT_RANGE, R_INPUT_STALE, R_INPUT_STUCK, R_LOAD_IMPLAUSIBLE, R_NONE,
                                         R_OBSERVER_NIS, R_OVERRUN_BURST, R_RTR_STORM, R_SENSOR_STATUS, R_SLACK_ROPE, R_STARTUP,
                                         R_TIGHT_ROPE, REASONS, STARTUP, TRIP, WARN, Interlock, reason_code)
from io_adapters.can.status import InputStatus
from io_adapters.states import Reason
from controller.service.ports import Measurement
from controller.config import load_config

ROOT = Path(__file__).resolve().parent.parent
W = 3.9e5  # total load above the empty-conveyance gate
T = W / 2


def armed(**kw):
    il = Interlock(0.1, warn_margin=0.02, hysteresis=0.005, warn_min_s=0.01, **kw)
    il.evaluate(0.0, 0.02, W)
    assert il.reset()
    return il


def test_a_new_interlock_starts_in_startup_not_fault_and_needs_a_reset_with_healthy_inputs():
    il = Interlock(0.1)
    assert (il.state, il.reason) == (STARTUP, R_STARTUP)
    assert il.latched and il.failsafe
    assert not il.reset()           # no healthy evaluation yet
    il.evaluate(0.0, 0.02, W, input_fault=R_INPUT_STALE)
    assert (il.state, il.reason) == (STARTUP, R_INPUT_STALE)   # what stands in the way of arming
    assert not il.reset()
    il.evaluate(0.1, 0.02, W)
    assert (il.state, il.reason) == (STARTUP, R_STARTUP)       # only the acknowledgement is missing
    assert il.reset() and il.state == OK


def test_a_load_implausible_at_start_up_is_named_and_a_fault_after_arming_keeps_its_cause():
    il = Interlock(0.1, plausibility_tol=0.25, plausibility_min_s=0.05)
    for k in range(40):             # both cells read 60 % of the expected weight from the start
        il.evaluate(0.002 * k, 0.02, 0.6 * W, w_expected=W)
    assert (il.state, il.reason) == (STARTUP, R_LOAD_IMPLAUSIBLE)
    assert not il.reset()
    il.evaluate(0.2, 0.02, W, w_expected=W)
    assert il.reset() and il.state == OK
    for k in range(40):
        il.evaluate(1.0 + 0.002 * k, 0.02, 0.6 * W, w_expected=W)
    assert (il.state, il.reason) == (FAULT, R_LOAD_IMPLAUSIBLE)
    il.evaluate(1.2, 0.02, W, input_fault=R_INPUT_STALE)
    assert il.reason == R_LOAD_IMPLAUSIBLE   # a latched FAULT keeps its first reason


def test_a_stop_or_an_internal_error_during_start_up_latches_fault_with_its_own_reason():
    il = Interlock(0.1)
    il.latch_fault(Reason.SHUTDOWN)
    assert (il.state, il.reason) == (FAULT, Reason.SHUTDOWN)
    il = Interlock(0.1)
    il.latch_fault(Reason.INTERNAL)
    assert (il.state, il.reason) == (FAULT, Reason.INTERNAL)


def test_no_fault_of_any_reachable_path_ever_carries_the_startup_reason():
    il = Interlock(0.1, plausibility_tol=0.25, plausibility_min_s=0.0, tight_rope=3.0e5, slack_rope=1.0e4)
    seen = set()
    causes = [dict(input_fault=R_INPUT_STALE), dict(T1=3.5e5, T2=T), dict(w_expected=2 * W), {}, dict(model_fault=R_OBSERVER_NIS)]
    for k in range(200):
        il.evaluate(0.002 * k, 0.02 + 0.1 * (k % 7 == 0), W, **causes[k % len(causes)])
        seen.add((il.state, il.reason))
        if k % 11 == 0:
            il.reset()
    assert all(r != R_STARTUP for s, r in seen if s != STARTUP)
    assert all(s == STARTUP for s, r in seen if r == R_STARTUP)


def test_warn_needs_the_minimum_duration_and_clears_with_hysteresis():
    il = armed()
    il.evaluate(1.000, 0.085, W)
    assert il.state == OK           # below the warning margin, but not for 10 ms yet
    il.evaluate(1.011, 0.085, W)
    assert il.state == WARN
    il.evaluate(1.02, 0.078, W)     # margin 0.022 < 0.02 + 0.005: still WARN
    assert il.state == WARN
    il.evaluate(1.03, 0.07, W)
    assert il.state == OK


def test_trip_latches_until_a_reset_after_the_cause_cleared():
    il = armed()
    il.evaluate(2.0, -0.101, W)
    assert il.state == TRIP and il.reason == R_ETA_LIMIT
    assert not il.reset()
    il.evaluate(2.1, 0.05, W)
    assert il.state == TRIP         # latched
    assert il.reset() and il.state == OK


def test_the_prediction_trips_before_the_limit_only_after_its_persistence():
    il = armed(predict_horizon_s=0.2, predict_min_s=0.01)
    il.evaluate(1.000, 0.08, W, eta_dot=0.15)        # 0.08 + 0.03 = 0.11 >= 0.1
    assert il.state != TRIP and il.eta_pred == pytest.approx(0.11)
    il.evaluate(1.010, 0.081, W, eta_dot=0.15)
    assert (il.state, il.reason) == (TRIP, R_ETA_PREDICTED)
    off = armed(predict_trip=False)
    off.evaluate(1.0, 0.08, W, eta_dot=0.15)
    off.evaluate(1.1, 0.08, W, eta_dot=0.15)
    assert off.state != TRIP


def test_a_fault_escalates_a_latched_trip_and_nothing_de_escalates():
    il = armed()
    il.evaluate(1.0, 0.12, W)
    assert il.state == TRIP
    il.evaluate(1.002, 0.12, W, input_fault=R_INPUT_STALE)
    assert (il.state, il.reason) == (FAULT, R_INPUT_STALE)
    il.evaluate(1.004, 0.12, W)
    assert il.state == FAULT and not il.reset()     # |eta| still over the limit: the cause is active


def test_per_rope_limits_and_the_empty_conveyance_gate():
    il = armed(slack_rope=5e4, tight_rope=4e5)
    il.evaluate(3.0, 0.5, 1.0e4, T1=7.5e3, T2=2.5e3)   # empty conveyance: no imbalance, no slack check
    assert il.state == OK
    il.evaluate(3.1, 0.02, W, T1=T, T2=T)
    assert il.state == OK
    il.evaluate(3.2, 0.0, 4.4e5, T1=4.1e5, T2=3e4)     # tight is checked first (and also below the gate)
    assert (il.state, il.reason) == (TRIP, R_TIGHT_ROPE)
    il2 = armed(slack_rope=5e4, tight_rope=4e5)
    il2.evaluate(3.0, 0.75, W, T1=3.4e5, T2=4.5e4)
    assert (il2.state, il2.reason) == (TRIP, R_SLACK_ROPE)


def test_an_implausible_total_load_faults_after_its_persistence_and_ranks_after_the_trips():
    il = armed(plausibility_tol=0.25, plausibility_min_s=0.05)
    il.evaluate(1.00, 0.0, 0.6 * W, T1=0.3 * W, T2=0.3 * W, w_expected=W)
    assert il.state == OK and il.cause_active and not il.reset()
    il.evaluate(1.05, 0.0, 0.6 * W, T1=0.3 * W, T2=0.3 * W, w_expected=W)
    assert (il.state, il.reason) == (FAULT, R_LOAD_IMPLAUSIBLE)
    il2 = armed(plausibility_tol=0.25, plausibility_min_s=0.0)
    il2.evaluate(1.0, 0.2, 0.6 * W, T1=0.36 * W, T2=0.24 * W, w_expected=W, model_fault=R_OBSERVER_NIS)
    assert (il2.state, il2.reason) == (TRIP, R_ETA_LIMIT)    # the physical limit first, then
    il2.evaluate(1.002, 0.2, 0.6 * W, T1=0.36 * W, T2=0.24 * W, w_expected=W)
    assert (il2.state, il2.reason) == (FAULT, R_LOAD_IMPLAUSIBLE)


def test_a_nan_imbalance_above_the_gate_is_a_fault():
    il = armed()
    il.evaluate(1.0, math.nan, W)
    assert (il.state, il.reason) == (FAULT, R_INPUT_NAN)


def test_reason_codes_are_named_documented_and_on_the_plc_frame():
    codes = [int(r[0]) for r in REASONS]
    assert codes == sorted(set(codes))   # unique, in code order (codes are allocated in blocks: gaps allowed)
    assert reason_code("eta_limit") == R_ETA_LIMIT == reason_code("2")
    with pytest.raises(ValueError, match="unknown reason 'x'"):
        reason_code("x")
    doc = (ROOT / "docs" / "interlocks.md").read_text()
    rows = re.findall(r"^\| (\d+) \| `(\w+)` \| (\w+) \|", doc, re.M)
    assert [(int(c), n, s) for c, n, s in rows] == [(c, n, s) for c, n, s, _ in REASONS]


# ---- health monitor --------------------------------------------------------------------------------------

def _m(**kw):
    m = Measurement(T1=T, T2=T, xm1=0.01, xm2=0.02, I1=0.5, I2=0.5, s=10.0, sdot=0.0, phase=2)
    for k, v in kw.items():
        setattr(m, k, v)
    return m


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_health_flags_nan_range_and_stuck_signals(cfg):
    h = HealthMonitor(cfg, 0.002)
    assert h.check_inputs(_m(xm1=math.nan), 0) == R_INPUT_NAN
    assert h.check_inputs(_m(T1=6e5), 0) == R_INPUT_RANGE
    assert h.check_inputs(_m(I2=2.5), 0) == R_INPUT_RANGE
    n = cfg["interlock"]["stuck_cycles"]
    verdicts = [h.check_inputs(_m(T1=T + (i if i < 5 else 5), T2=T + i, xm1=i * 1e-4, xm2=i * 1e-4), 0)
                for i in range(5 + n)]
    assert verdicts.index(R_INPUT_STUCK) == 5 + n - 1   # the n-th identical value of T1 in a row (i = 5 .. 4 + n)
    h.reset()
    still = [h.check_inputs(_m(phase=4), 0) for _ in range(2 * n)]   # stopped: the sensor noise still moves them
    assert still.index(R_INPUT_STUCK) == n - 1


def test_stuck_at_rest_is_checked_only_where_the_configured_noise_makes_a_false_repeat_negligible(cfg):
    from controller.safety.health import RESOLUTION, STUCK_FALSE_ALARM, repeat_probability
    n = cfg["interlock"]["stuck_cycles"]
    se = cfg["sensors"]
    # 0.5 % FS of 500 kN at 0.1 N steps, 0.1 mm at 0.01 mm steps: a repeat of n periods is far below 1e-9
    assert repeat_probability(se["load_cell_noise_fs"] * se["load_cell_fs"], 0.1) ** (n - 1) < 1e-100
    assert repeat_probability(se["disp_noise"], 1e-5) ** (n - 1) < STUCK_FALSE_ALARM
    assert HealthMonitor(cfg, 0.002).stuck_at_rest == (True, True, True, True)
    quiet = cfg.with_overrides({"sensors.load_cell_noise_fs": 0.0, "sensors.disp_noise": 1e-6})
    h = HealthMonitor(quiet, 0.002)
    assert h.stuck_at_rest == (False, False, False, False)
    assert {h.check_inputs(_m(phase=0), 0) for _ in range(2 * n)} == {R_NONE}   # idle, noise-free: may rest
    # the repeat probability against a direct count on quantised Gaussian noise
    import numpy as np
    rng = np.random.default_rng(3)
    x = np.round(rng.normal(0.0, 4.0, 400_000))           # sigma = 4 steps
    assert np.mean(x[1:] == x[:-1]) == pytest.approx(repeat_probability(4.0, 1.0), rel=0.05)
    from io_adapters.can.dbc import load_dbc
    db = load_dbc()
    scale = {(m.name, s.name): s.scale for m in db.messages for s in m.signals}
    assert RESOLUTION == (scale[("LC1_Tension", "Tension")], scale[("LC2_Tension", "Tension")],
                          scale[("SUSP1_Displacement", "Displacement")], scale[("SUSP2_Displacement", "Displacement")])


def test_health_flags_driver_tracking_after_its_duration_and_an_overrun_burst(cfg):
    h = HealthMonitor(cfg, 0.002)
    need = round(cfg["interlock"]["tracking_min_s"] / 0.002)
    out = []
    for i in range(need + 2):
        out.append(h.check_inputs(_m(I1=1.0, T1=T + i, T2=T - i, xm1=i * 1e-4, xm2=-i * 1e-4), 0))
        h.set_prediction(0.5, 0.5)            # driver model expects 0.5 A, it measures 1.0 A
    assert out.index(R_DRIVER_TRACKING) == need
    h2 = HealthMonitor(cfg, 0.002)
    lim = cfg["interlock"]["overrun_limit"]
    v = [h2.check_inputs(_m(T1=T + i, T2=T - i, xm1=i * 1e-4, xm2=-i * 1e-4), i) for i in range(lim + 1)]
    assert v[:lim] == [R_NONE] * lim and v[lim] == R_OVERRUN_BURST


def test_a_held_driver_current_is_not_judged_again_but_a_tracking_error_persists_between_samples(cfg):
    # the driver status comes every 5th period (10 ms): between its samples the measured current is held
    period = 0.002
    need = round(cfg["interlock"]["tracking_min_s"] / period)

    def run(measured, fresh_every=5, n=3 * need):
        h = HealthMonitor(cfg, period)
        out = []
        for k in range(n):
            fresh = 0b001111 | (0b110000 if k % fresh_every == 0 else 0)
            I = measured(k - k % fresh_every)   # the sample of the last status frame, held
            out.append(h.check_inputs(_m(I1=I, I2=I, T1=T + k, T2=T - k, xm1=k * 1e-4, xm2=-k * 1e-4, fresh=fresh), 0))
            h.set_prediction(0.1 + 10.0 * period * k, 0.1 + 10.0 * period * k)   # a 10 A/s ramp
        return out

    # a driver that follows the ramp, its status held 90 ms (the health check alone; staleness is the
    # transport's): the held sample falls up to 0.9 A behind the moving prediction, but is never judged again
    assert R_DRIVER_TRACKING not in run(lambda k: 0.1 + 10.0 * period * (k - 1), fresh_every=45)
    # a driver stuck at 0.1 A: the error of each sample persists in time, FAULT after tracking_min_s
    out = run(lambda k: 0.1)
    first_error = next(k for k in range(len(out)) if k % 5 == 0 and 10.0 * period * k - 10.0 * period > 0.3)
    assert out.index(R_DRIVER_TRACKING) == first_error + need - 1


def test_nis_filter_and_its_hold_while_the_load_is_implausible(cfg):
    h = HealthMonitor(cfg, 0.002)
    assert [h.check_model(3.0) for _ in range(100)][-1] == R_NONE
    assert h.check_model(1e6, implausible=True) == R_NONE
    assert h.check_model(1e6) == R_OBSERVER_NIS


def test_window_counter_sums_the_last_n_periods():
    w = WindowCounter(3)
    assert [w.add(k) for k in (1, 0, 2, 0, 0, 0)] == [1, 1, 3, 2, 2, 0]


def test_config_integrity_notices_a_changed_running_configuration():
    cfg = load_config()
    il = Interlock.from_config(cfg)
    h = HealthMonitor(cfg, 0.002)
    ci = ConfigIntegrity(cfg, il, h, 1.0)
    assert ci.check() and h.config_ok
    il.slack_rope = 0.0               # the copy in force changed
    assert not ci.check() and not h.config_ok
    il.slack_rope = cfg["interlock"]["slack_rope"]
    assert not ci.check()             # latched: a corrupted configuration is never trusted again


def test_each_transport_finding_maps_to_its_reason_and_the_most_specific_one_wins():
    assert input_reason(InputStatus(0)) == R_NONE
    for flag, reason in INPUT_REASONS:
        assert input_reason(flag) == reason
    assert input_reason(InputStatus.BUS | InputStatus.STALE | InputStatus.E2E_CRC) == R_BUS_ERROR
    assert input_reason(InputStatus.STALE | InputStatus.INVALID) == R_INPUT_INVALID
    assert input_reason(InputStatus.E2E_COUNTER | InputStatus.RANGE) == R_E2E_COUNTER
    assert [r for _, r in INPUT_REASONS] == [R_BUS_ERROR, R_RTR_STORM, R_DRIVER_FAULT, R_SENSOR_STATUS, R_E2E_CRC, R_E2E_COUNTER,
                                            R_INPUT_RANGE, R_INPUT_INVALID, R_INPUT_STALE]


def test_the_reason_table_is_the_reason_enum_in_code_order():
    assert [r[0] for r in REASONS] == list(Reason) and [r[1] for r in REASONS] == [m.label for m in Reason]
