"""Current-driver model, Eq. 34 (docs/method.md §4.5, Table 2): exact held-command solution.

Test names read as sentences. All hypothesis tests are derandomised (deterministic).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from plant_sim.model.driver import CurrentDriver, DriverParams, driver_step

DETERMINISTIC = settings(derandomize=True, deadline=None, max_examples=500, database=None)

TAU, RMAX, IMAX = 0.04, 10.0, 1.6  # Table 2


def eq34_rhs(Ic, tau=TAU, rmax=RMAX, imax=IMAX):
    """Right-hand side of Eq. 34 for a held command, written independently of plant_sim.model.driver."""
    u = min(max(Ic, 0.0), imax)

    def rhs(_t, y):
        return [min(max((u - y[0]) / tau, -rmax), rmax)]

    return rhs


def reference_solution(I0, Ic, T, **kw):
    sol = solve_ivp(eq34_rhs(Ic, **kw), (0.0, T), [I0], method="DOP853", rtol=1e-12, atol=1e-13, max_step=1e-3)
    assert sol.success
    return sol.y[0, -1]


# ---------------------------------------------------------------------------------------------
# exactness
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "I0, Ic, T",
    [
        (0.0, 1.6, 0.5),  # full-scale step up: ramp 0.12 s then exponential
        (1.6, 0.0, 0.5),  # full-scale step down
        (0.3, 0.5, 0.2),  # linear regime only (|error| <= rmax*tau = 0.4 A)
        (0.8, 5.0, 0.3),  # command above Imax
        (0.8, -3.0, 0.3),  # command below zero
        (1.0, 1.0, 0.1),  # already at the setpoint
        (0.0, 1.6, 0.05),  # still ramping at the end of the step
        (0.2, 0.9, 0.03),  # ends exactly in the ramp-to-exponential transition region
    ],
)
def test_exact_step_agrees_with_a_fine_step_numerical_solution_of_eq_34(I0, Ic, T):
    assert driver_step(I0, Ic, T, TAU, RMAX, IMAX) == pytest.approx(reference_solution(I0, Ic, T), abs=1e-6)


def test_exact_steps_track_a_numerical_solution_over_a_random_command_sequence():
    rng = np.random.default_rng(20260808)
    dt = 1e-3  # 1 kHz control period
    commands = np.repeat(rng.uniform(-0.5, 2.1, size=40), 25)  # new command every 25 ms
    I_exact, I_ref = 0.0, 0.0
    worst = 0.0
    for Ic in commands:
        I_exact = driver_step(I_exact, Ic, dt, TAU, RMAX, IMAX)
        I_ref = reference_solution(I_ref, Ic, dt)
        worst = max(worst, abs(I_exact - I_ref))
    assert worst < 1e-6


@DETERMINISTIC
@given(
    I0=st.floats(0.0, IMAX),
    Ic=st.floats(-1.0, 3.0),
    dt1=st.floats(0.0, 0.5),
    dt2=st.floats(0.0, 0.5),
)
def test_two_consecutive_steps_equal_one_step_of_the_summed_length(I0, Ic, dt1, dt2):
    # semigroup property of the exact flow for a held command (Euler would fail this)
    two = driver_step(driver_step(I0, Ic, dt1, TAU, RMAX, IMAX), Ic, dt2, TAU, RMAX, IMAX)
    one = driver_step(I0, Ic, dt1 + dt2, TAU, RMAX, IMAX)
    assert two == pytest.approx(one, abs=1e-12)


# ---------------------------------------------------------------------------------------------
# bounds, slew limit, time constant
# ---------------------------------------------------------------------------------------------

any_command = st.floats(allow_nan=True, allow_infinity=True)
driver_params = st.tuples(st.floats(1e-3, 1.0), st.floats(0.1, 100.0), st.floats(0.1, 10.0))


@DETERMINISTIC
@given(frac=st.floats(0.0, 1.0), Ic=any_command, dt=st.floats(0.0, 10.0), params=driver_params)
def test_current_stays_within_zero_and_imax_for_any_command(frac, Ic, dt, params):
    tau, rmax, imax = params
    I0 = frac * imax
    I1 = driver_step(I0, Ic, dt, tau, rmax, imax)
    assert 0.0 <= I1 <= imax


@DETERMINISTIC
@given(frac=st.floats(0.0, 1.0), Ic=any_command, dt=st.floats(0.0, 1.0), params=driver_params)
def test_current_never_changes_faster_than_the_slew_limit(frac, Ic, dt, params):
    tau, rmax, imax = params
    I0 = frac * imax
    I1 = driver_step(I0, Ic, dt, tau, rmax, imax)
    assert abs(I1 - I0) <= rmax * dt * (1.0 + 1e-12) + 1e-15


@DETERMINISTIC
@given(I0=st.floats(0.0, IMAX), Ic=st.floats(-1.0, 3.0), dt=st.floats(0.0, 1.0))
def test_current_moves_monotonically_toward_the_clipped_command_without_overshoot(I0, Ic, dt):
    u = min(max(Ic, 0.0), IMAX)
    I1 = driver_step(I0, Ic, dt, TAU, RMAX, IMAX)
    assert min(I0, u) <= I1 <= max(I0, u)


def test_large_step_ramps_at_exactly_the_slew_limit_until_the_error_is_rmax_tau():
    assert driver_step(0.0, 1.6, 0.05, TAU, RMAX, IMAX) == pytest.approx(0.5, abs=1e-15)
    assert driver_step(1.6, 0.0, 0.05, TAU, RMAX, IMAX) == pytest.approx(1.1, abs=1e-15)
    # ramp lasts (1.6 - rmax*tau)/rmax = 0.12 s and ends 0.4 A short of the setpoint
    assert driver_step(0.0, 1.6, 0.12, TAU, RMAX, IMAX) == pytest.approx(1.2, abs=1e-14)
    # then exponential with time constant tau
    after = driver_step(0.0, 1.6, 0.12 + TAU, TAU, RMAX, IMAX)
    assert after == pytest.approx(1.6 - 0.4 * math.exp(-1.0), abs=1e-14)


def test_current_reaches_the_setpoint_with_time_constant_tau_in_the_linear_regime():
    I0, Ic = 0.5, 0.8  # |error| = 0.3 A <= rmax*tau = 0.4 A: the rate limit never acts
    assert driver_step(I0, Ic, TAU, TAU, RMAX, IMAX) == pytest.approx(0.8 - 0.3 * math.exp(-1.0), abs=1e-15)
    assert driver_step(I0, Ic, 3 * TAU, TAU, RMAX, IMAX) == pytest.approx(0.8 - 0.3 * math.exp(-3.0), abs=1e-15)
    # same with the fixed plant step of 0.2 ms
    I = I0
    for _ in range(200):  # 200 * 0.2 ms = tau
        I = driver_step(I, Ic, 2e-4, TAU, RMAX, IMAX)
    assert I == pytest.approx(0.8 - 0.3 * math.exp(-1.0), abs=1e-12)


def test_a_nan_command_de_energises_the_coil_and_infinite_commands_saturate():
    assert driver_step(1.0, math.nan, 10.0, TAU, RMAX, IMAX) == pytest.approx(0.0, abs=1e-12)
    assert driver_step(1.0, math.inf, 10.0, TAU, RMAX, IMAX) == pytest.approx(IMAX, abs=1e-12)
    assert driver_step(1.0, -math.inf, 10.0, TAU, RMAX, IMAX) == pytest.approx(0.0, abs=1e-12)


def test_zero_step_leaves_the_current_unchanged():
    assert driver_step(0.7, 1.5, 0.0, TAU, RMAX, IMAX) == 0.7
    assert driver_step(0.7, 0.8, 0.0, TAU, RMAX, IMAX) == 0.7


# ---------------------------------------------------------------------------------------------
# parameters and stateful wrapper
# ---------------------------------------------------------------------------------------------


def test_default_driver_parameters_are_the_table_2_values():
    p = DriverParams()
    assert (p.tau_s, p.rmax_A_per_s, p.imax_A) == (0.04, 10.0, 1.6)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.tau_s = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(
    "field, bad",
    [("tau_s", 0.0), ("tau_s", -0.04), ("rmax_A_per_s", 0.0), ("imax_A", -1.6), ("imax_A", math.nan), ("tau_s", math.inf)],
)
def test_invalid_driver_parameters_are_rejected_with_field_value_and_allowed_range(field, bad):
    with pytest.raises(ValueError) as info:
        DriverParams(**{field: bad})
    message = str(info.value)
    assert field in message and repr(bad) in message and "allowed range" in message


def test_current_driver_object_integrates_held_commands_with_the_exact_step():
    drv = CurrentDriver()
    assert drv.I_A == 0.0
    I_direct = 0.0
    for Ic, dt in [(1.6, 0.05), (1.6, 0.1), (0.3, 0.02), (-1.0, 0.3), (0.9, 2e-4)]:
        I_direct = driver_step(I_direct, Ic, dt, TAU, RMAX, IMAX)
        assert drv.step(Ic, dt) == I_direct
        assert drv.I_A == I_direct
    drv.reset(1.2)
    assert drv.I_A == 1.2
    drv.reset()
    assert drv.I_A == 0.0


def test_current_driver_object_rejects_a_negative_step_and_an_out_of_range_initial_current():
    drv = CurrentDriver(DriverParams(imax_A=1.0), I0_A=0.5)
    with pytest.raises(ValueError, match="dt_s"):
        drv.step(0.5, -1e-3)
    with pytest.raises(ValueError, match="I0_A"):
        drv.reset(1.5)
    with pytest.raises(ValueError, match="I0_A"):
        CurrentDriver(I0_A=-0.1)
