"""Properties of the reconstructed SEHTFM forward model f_MRD (docs/method.md §4.1, Table A1).

Test names read as sentences. All hypothesis tests are derandomised (deterministic).
"""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from plant_sim.model.mrd import (
    AM0,
    AM1,
    BME,
    CM0,
    CM1,
    CM2,
    CM3,
    CM4,
    DM0,
    DM1,
    DM2,
    FM0,
    N_MRD_PARAMS,
    TAU_V,
    V_FLOOR,
    X0,
    MRDModel,
    MRDParams,
    amplitude_update,
    f_mrd,
    f_mrd_dI,
    mrd_current_coeffs,
)

DETERMINISTIC = settings(derandomize=True, deadline=None, max_examples=400, database=None)

P = MRDParams().as_array()
IMAX = 1.6  # A, Table 2
MM = 1e-3  # m per mm (test-side conversion, to state inputs in the model's printed units)


def tanh_arg(x_m: float, xdot_m_s: float, V_mm_s: float, p: np.ndarray = P) -> float:
    """a(V) * xdot_mm + bme * tanh(x / x0), evaluated independently of plant_sim.model.mrd."""
    V = max(V_mm_s, p[V_FLOOR])
    return p[AM1] * V ** p[AM0] * (xdot_m_s / MM) + p[BME] * math.tanh(x_m / p[X0])


# ---------------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------------


def test_default_parameters_are_the_table_a1_values_in_the_documented_layout():
    expected = {
        DM0: 221.0,
        DM1: 7512.1,
        DM2: -2223.0,
        AM0: -0.940,
        AM1: 5.296,
        BME: 0.2362,
        CM0: 7.285,
        CM1: 1.279,
        CM2: -0.4,
        CM3: -0.977,
        CM4: 911.6,
        FM0: 110.0,
        X0: 1e-3,
        V_FLOOR: 1.0,
        TAU_V: 1.0,
    }
    assert N_MRD_PARAMS == 15
    assert sorted(expected) == list(range(N_MRD_PARAMS))
    assert P.dtype == np.float64 and P.shape == (N_MRD_PARAMS,)
    for index, value in expected.items():
        assert P[index] == value


def test_parameter_vector_round_trips_through_from_array():
    params = MRDParams(x0_m=2e-3, tau_v_s=3.0, v_floor_mm_s=0.5)
    assert MRDParams.from_array(params.as_array()) == params


@pytest.mark.parametrize(
    "field, bad",
    [
        ("x0_m", 0.0),
        ("x0_m", -1e-3),
        ("tau_v_s", 0.0),
        ("tau_v_s", -1.0),
        ("v_floor_mm_s", 0.0),
        ("am1_s_per_mm", -5.296),
        ("dm0_N", -1.0),
        ("cm0_Ns_per_mm", -0.1),
        ("cm4_Ns_per_mm", -1.0),
        ("bme", math.nan),
        ("fm0_N", math.inf),
    ],
)
def test_invalid_parameters_are_rejected_with_field_value_and_allowed_range(field, bad):
    with pytest.raises(ValueError) as info:
        MRDParams(**{field: bad})
    message = str(info.value)
    assert field in message
    assert repr(bad) in message
    assert "allowed range" in message


def test_parameters_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        MRDParams().x0_m = 2.0  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------
# magnitude check and units boundary
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "I, v_mm_s, expected_kN",
    [
        (0.0, 10.0, 1.37),
        (0.0, 100.0, 2.07),
        (0.0, 500.0, 5.0),
        (1.6, 10.0, 7.8),
        (1.6, 100.0, 9.1),
        (1.6, 500.0, 15.1),
    ],
)
def test_force_at_zero_stroke_matches_the_spec_magnitude_check_within_two_percent(I, v_mm_s, expected_kN):
    F = f_mrd(0.0, v_mm_s * MM, I, v_mm_s, P)
    assert F == pytest.approx(expected_kN * 1e3, rel=0.02)


def test_model_converts_metres_to_millimetres_at_its_boundary():
    # x = 1 mm, xdot = 10 mm/s, V = 10 mm/s, I = 0.8 A, evaluated by hand with Table A1 numbers
    x_mm, v_mm, V, I = 1.0, 10.0, 10.0, 0.8
    d = 221.0 + 7512.1 * I - 2223.0 * I**2
    a = 5.296 * V**-0.940
    c = 7.285 * (1.0 + 1.279 * I - 0.4 * I**2) + 911.6 * V**-0.977
    sgn = math.tanh(x_mm / 1.0)  # x0 = 1 mm
    by_hand = c * v_mm + d * math.tanh(a * v_mm + 0.2362 * sgn) + 110.0
    assert f_mrd(0.001, 0.01, I, V, P) == pytest.approx(by_hand, rel=1e-13)
    # and an SI velocity is not mistaken for mm/s: 0.01 m/s is 10 mm/s, not 0.01 mm/s
    assert f_mrd(0.001, 0.01, I, V, P) != pytest.approx(f_mrd(0.001, 0.00001, I, V, P), rel=0.1)


def test_excitation_amplitude_is_floored_inside_the_model():
    at_floor = f_mrd(0.002, 0.0005, 0.7, 1.0, P)
    for V in (0.0, -3.0, 0.5, math.nan):
        assert f_mrd(0.002, 0.0005, 0.7, V, P) == at_floor


# ---------------------------------------------------------------------------------------------
# structure: quadratic in I, continuity
# ---------------------------------------------------------------------------------------------

stroke_m = st.floats(-2.0, 2.0)
velocity_m_s = st.floats(-2.0, 2.0)
amplitude_mm_s = st.floats(0.0, 5000.0)
current_A = st.floats(0.0, IMAX)


@DETERMINISTIC
@given(x=stroke_m, xdot=velocity_m_s, V=amplitude_mm_s, I=current_A)
def test_force_equals_its_quadratic_current_coefficients_for_fixed_motion(x, xdot, V, I):
    A0, A1, A2 = mrd_current_coeffs(x, xdot, V, P)
    F = f_mrd(x, xdot, I, V, P)
    scale = abs(A0) + abs(A1) * I + abs(A2) * I * I
    assert A0 + A1 * I + A2 * I * I == pytest.approx(F, rel=0.0, abs=1e-13 * scale + 1e-12)
    assert f_mrd_dI(x, xdot, I, V, P) == pytest.approx(A1 + 2.0 * A2 * I, rel=1e-15, abs=1e-12)


@DETERMINISTIC
@given(x=stroke_m, xdot=velocity_m_s, V=amplitude_mm_s)
def test_force_is_lipschitz_continuous_in_current_over_zero_to_imax(x, xdot, V):
    currents = np.linspace(0.0, IMAX, 4001)
    forces = np.array([f_mrd(x, xdot, I, V, P) for I in currents])
    _, A1, A2 = mrd_current_coeffs(x, xdot, V, P)
    lipschitz = abs(A1) + 2.0 * abs(A2) * IMAX  # bound on |dF/dI| over [0, Imax]
    step = currents[1] - currents[0]
    assert np.all(np.isfinite(forces))
    assert np.max(np.abs(np.diff(forces))) <= lipschitz * step * (1 + 1e-9) + 1e-9


@pytest.mark.parametrize("I", [0.0, 0.8, 1.6])
def test_force_is_continuous_through_stroke_and_velocity_reversal(I):
    # the smoothed sign keeps the right-hand side continuous for a fixed-step integrator
    h = 1e-10  # m or m/s
    for V in (1.0, 50.0, 500.0):
        across_x = abs(f_mrd(h, 0.0, I, V, P) - f_mrd(-h, 0.0, I, V, P))
        across_v = abs(f_mrd(0.0, h, I, V, P) - f_mrd(0.0, -h, I, V, P))
        assert across_x < 1e-2  # N, for a 0.2 nm change of stroke
        assert across_v < 1e-1  # N, for a 0.2 nm/s change of velocity


# ---------------------------------------------------------------------------------------------
# monotonicity in I (what the bounded inverse needs) and where it fails
# ---------------------------------------------------------------------------------------------


def _sensitivity_at_ends(x, xdot, V):
    """dF/dI is affine in I, so its sign on [0, Imax] is decided by its two end values."""
    return f_mrd_dI(x, xdot, 0.0, V, P), f_mrd_dI(x, xdot, IMAX, V, P)


speed_mm_s = st.floats(5.0, 500.0)
direction = st.sampled_from([1.0, -1.0])


@DETERMINISTIC
@given(
    v=speed_mm_s,
    s=direction,
    V_over_v=st.floats(1.0, 1000.0),
    x_abs=st.one_of(st.just(0.0), st.floats(1e-9, 2.0)),
)
def test_force_magnitude_grows_with_current_when_stroke_has_the_velocity_sign(v, s, V_over_v, x_abs):
    # operating domain: |xdot| in [5, 500] mm/s, V in [|xdot|, 5000] mm/s, sign(x) = sign(xdot) or x = 0
    V = min(v * V_over_v, 5000.0)
    x, xdot = s * x_abs, s * v * MM
    lo, hi = _sensitivity_at_ends(x, xdot, V)
    assert s * lo > 0.0 and s * hi > 0.0


@DETERMINISTIC
@given(
    v=speed_mm_s,
    s=direction,
    V_over_v=st.floats(1.0, 1000.0),
    x_abs=st.floats(1e-9, 2.0),
)
def test_force_magnitude_grows_with_current_against_the_stroke_sign_once_past_the_hysteresis_band(
    v, s, V_over_v, x_abs
):
    # x opposite to xdot: monotone whenever the tanh argument has the velocity's sign (margin 0.01)
    V = min(v * V_over_v, 5000.0)
    x, xdot = -s * x_abs, s * v * MM
    assume(s * tanh_arg(x, xdot, V) >= 0.01)
    lo, hi = _sensitivity_at_ends(x, xdot, V)
    assert s * lo > 0.0 and s * hi > 0.0


def test_force_is_monotone_in_current_at_every_speed_when_amplitude_is_the_instantaneous_speed():
    # with V = |xdot| the tanh argument is at least am1*|v|^(1+am0) - bme > 0 for |v| >= 5 mm/s
    for v in np.geomspace(5.0, 500.0, 60):
        for s in (1.0, -1.0):
            for x in (-2.0, -5e-3, -1e-3, 0.0, 1e-3, 5e-3, 2.0):
                lo, hi = _sensitivity_at_ends(x, s * v * MM, v)
                assert s * lo > 0.0 and s * hi > 0.0


def test_monotonicity_fails_just_after_velocity_reversal_inside_the_hysteresis_band():
    # xdot > 0 but the stroke is still negative and the envelope holds an earlier, larger peak:
    # a(V)*xdot < bme*|sgn(x)|, so the tanh term is negative and more current pulls F down.
    x, xdot, V = -5e-3, 5e-3, 500.0
    assert tanh_arg(x, xdot, V) < 0.0
    lo, hi = _sensitivity_at_ends(x, xdot, V)
    assert lo < 0.0 and hi < 0.0


def test_monotonicity_fails_near_imax_in_a_thin_band_around_a_zero_tanh_argument():
    # c(I) peaks at I* = -cm1/(2 cm2) = 1.59875 A, so dc/dI < 0 on (I*, 1.6]; where tanh(arg) is
    # tiny (|tanh| < |dc/dI| |v| / dd/dI ~ 1.8e-5 |v|) that wins and dF/dI(1.6 A) < 0.
    i_star = -P[CM1] / (2.0 * P[CM2])
    assert i_star == pytest.approx(1.59875)
    v, V = 50.0, 2000.0
    a_v = P[AM1] * V ** P[AM0] * v
    assert a_v < P[BME]
    x = P[X0] * math.atanh((1e-4 - a_v) / P[BME])  # chosen so that the tanh argument is 1e-4
    assert tanh_arg(x, v * MM, V) == pytest.approx(1e-4, rel=1e-6)
    assert f_mrd_dI(x, v * MM, 1.5, V, P) > 0.0
    assert f_mrd_dI(x, v * MM, IMAX, V, P) < 0.0


# ---------------------------------------------------------------------------------------------
# dissipative sign
# ---------------------------------------------------------------------------------------------


@DETERMINISTIC
@given(
    v=st.floats(15.0, 2000.0),
    s=direction,
    V_over_v=st.floats(1.0, 1000.0),
    x_abs=st.one_of(st.just(0.0), st.floats(1e-9, 2.0)),
    I=current_A,
)
def test_force_opposes_motion_above_15_mm_s_when_stroke_has_the_velocity_sign(v, s, V_over_v, x_abs, I):
    # F*xdot > 0 (the paper's force convention) for |xdot| >= 15 mm/s, V in [|xdot|, 5000] mm/s
    V = min(v * V_over_v, 5000.0)
    xdot = s * v * MM
    F = f_mrd(s * x_abs, xdot, I, V, P)
    assert F * xdot > 0.0


def test_force_can_be_non_dissipative_at_low_speed_because_of_the_offset_fm0():
    # the +110 N offset outweighs a slow negative motion: the attainable-set step (docs/method.md §4.3) must
    # intersect with the dissipative half-line
    xdot = -1e-3  # -1 mm/s
    F = f_mrd(-1e-3, xdot, 0.0, 500.0, P)
    assert F > 0.0 and F * xdot < 0.0


# ---------------------------------------------------------------------------------------------
# excitation-amplitude envelope
# ---------------------------------------------------------------------------------------------


def test_envelope_decays_toward_the_floor_with_time_constant_tau_v():
    tau = P[TAU_V]
    V0 = 101.0  # mm/s, floor 1 mm/s
    V1 = amplitude_update(V0, 0.0, tau, P)
    assert V1 == pytest.approx(1.0 + 100.0 * math.exp(-1.0), rel=1e-14)
    V = V0
    for _ in range(5000):  # same interval in 5000 steps: the release is step-size independent
        V = amplitude_update(V, 0.0, tau / 5000, P)
    assert V == pytest.approx(V1, rel=1e-12)
    for _ in range(100):
        V = amplitude_update(V, 0.0, tau, P)
    assert V == pytest.approx(P[V_FLOOR], rel=1e-12) and V >= P[V_FLOOR]


def test_envelope_jumps_to_a_new_peak_immediately():
    assert amplitude_update(3.0, 0.25, 2e-4, P) == pytest.approx(250.0)
    assert amplitude_update(3.0, -0.25, 2e-4, P) == pytest.approx(250.0)


@DETERMINISTIC
@given(V_prev=st.floats(-10.0, 1e4), xdot=velocity_m_s, dt=st.floats(0.0, 10.0))
def test_envelope_is_never_below_the_speed_or_the_floor(V_prev, xdot, dt):
    V = amplitude_update(V_prev, xdot, dt, P)
    assert V >= abs(xdot) * 1e3
    assert V >= P[V_FLOOR]


def test_envelope_ignores_a_nan_velocity_and_recovers_from_a_nan_state():
    assert amplitude_update(50.0, math.nan, 0.0, P) == 50.0
    assert amplitude_update(math.nan, 0.01, 0.0, P) == pytest.approx(10.0)


@pytest.mark.parametrize("tau_v", [1.0, 10.0])
def test_envelope_tracks_the_amplitude_of_a_sinusoidal_stroke_velocity(tau_v):
    p = MRDParams(tau_v_s=tau_v).as_array()
    A, T, dt = 0.2, 1.0, 2e-4  # 200 mm/s amplitude, 1 s period, the plant's 0.2 ms step
    t = np.arange(0.0, 10.0, dt)
    xdot = A * np.sin(2 * np.pi * t / T)
    V = np.empty_like(t)
    v = p[V_FLOOR]
    for k, xd in enumerate(xdot):
        v = amplitude_update(v, xd, dt, p)
        V[k] = v
    settled = t >= T / 4  # after the first peak
    droop_bound = 200.0 * math.exp(-(T / 2) / tau_v)  # |xdot| peaks every T/2
    assert np.all(V[settled] <= 200.0 + 1e-9)
    assert np.all(V[settled] >= droop_bound - 1e-9)
    peaks = np.isclose(np.abs(xdot), A, rtol=1e-6)
    assert np.allclose(V[peaks], 200.0, rtol=1e-5)


# ---------------------------------------------------------------------------------------------
# wrapper class and use from other numba kernels
# ---------------------------------------------------------------------------------------------


def test_model_object_evaluates_the_kernel_with_its_held_amplitude():
    model = MRDModel()
    assert model.V_mm_s == 1.0
    V = model.update(0.3, 2e-4)
    assert V == pytest.approx(300.0)
    assert model.force(0.01, 0.1, 0.9) == f_mrd(0.01, 0.1, 0.9, 300.0, model.p)
    assert model.force_dI(0.01, 0.1, 0.9) == f_mrd_dI(0.01, 0.1, 0.9, 300.0, model.p)
    assert model.current_coeffs(0.01, 0.1) == mrd_current_coeffs(0.01, 0.1, 300.0, model.p)
    model.update(0.0, 1.0)
    assert model.V_mm_s == pytest.approx(1.0 + 299.0 * math.exp(-1.0))
    model.reset()
    assert model.V_mm_s == 1.0
    model.reset(42.0)
    assert model.V_mm_s == 42.0
    model.reset(0.1)  # below the floor -> floored
    assert model.V_mm_s == 1.0


def test_model_object_uses_its_own_parameters():
    model = MRDModel(MRDParams(fm0_N=0.0), V0_mm_s=100.0)
    assert model.force(0.0, 0.0, 0.0) == 0.0


@numba.njit
def _two_damper_differential_force(x1, v1, I1, x2, v2, I2, V1, V2, p):
    return f_mrd(x1, v1, I1, V1, p) - f_mrd(x2, v2, I2, V2, p)


def test_kernels_can_be_called_from_other_numba_kernels():
    got = _two_damper_differential_force(0.01, 0.1, 1.0, -0.01, -0.05, 0.2, 100.0, 50.0, P)
    expected = f_mrd(0.01, 0.1, 1.0, 100.0, P) - f_mrd(-0.01, -0.05, 0.2, 50.0, P)
    assert got == pytest.approx(expected, rel=1e-14)
