from controller.interlock import FAULT, OK, R_ETA_LIMIT, R_INPUT_STALE, TRIP, WARN, Interlock

W = 3.9e5  # total load above the empty-conveyance gate


def armed():
    il = Interlock(0.1, warn_margin=0.02, hysteresis=0.005, warn_min_s=0.01)
    il.evaluate(0.0, 0.02, W)
    assert il.reset()
    return il


def test_a_new_interlock_starts_in_fault_and_needs_a_reset_with_healthy_inputs():
    il = Interlock(0.1)
    assert il.state == FAULT
    assert not il.reset()           # cause (start-up) not yet cleared: no healthy evaluation yet
    il.evaluate(0.0, 0.02, W)
    assert il.reset() and il.state == OK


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


def test_imbalance_is_ignored_below_the_empty_conveyance_gate():
    il = armed()
    il.evaluate(3.0, 0.5, 1.0e4)
    assert il.state == OK


def test_input_faults_latch_fault_until_they_clear():
    il = armed()
    il.evaluate(4.0, 0.02, W, input_fault=R_INPUT_STALE)
    assert il.state == FAULT and il.reason == R_INPUT_STALE
    assert not il.reset()
    il.evaluate(4.1, 0.02, W)
    assert il.reset() and il.state == OK
