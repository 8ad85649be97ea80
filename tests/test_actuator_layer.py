"""Actuator layer (spec 4.2-4.5, Eq. 24-37): attainable sets, projection, allocation, bounded inverse,
driver prediction.

Test names read as sentences. Hypothesis tests are derandomised and random instance sets use fixed
seeds, so every run is deterministic. References are independent of the code under test: forces come
from plant_sim.model.mrd.f_mrd on dense current grids, roots from scipy.optimize.brentq, the allocation
optimum from scipy.optimize.minimize (SLSQP, a general constrained solver on the original
two-variable problem).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq, minimize, minimize_scalar

from controller.law import allocation

from controller.law import attainable

from controller.law import driver_prediction

from controller.law import inverse

from controller.law import projection
from controller.law.allocation import allocate, allocation_cost
from controller.law.attainable import damper_bounds, differential_bounds
from controller.law.driver_prediction import predict_current, realised_force_error
from controller.law.inverse import invert, invert_coeffs
from controller.law.projection import project, project_flagged
from plant_sim.model.driver import driver_step
from plant_sim.model.mrd import AM0, AM1, BME, DM2, FM0, X0, MRDParams, f_mrd, mrd_current_coeffs

DETERMINISTIC = settings(derandomize=True, deadline=None, max_examples=400, database=None)
MANY = settings(derandomize=True, deadline=None, max_examples=1000, database=None)
WIDE = settings(derandomize=True, deadline=None, max_examples=600, database=None)

P = MRDParams().as_array()
IMAX = 1.6  # A (Table 2)
TAU, RMAX = 0.04, 10.0  # s, A/s (Table 2)
DT = 2e-4  # s, control period
EPS_P = 1e-6  # W, dissipativity tolerance (spec 4.3)

# a parameter set whose yield force d(I) = 221 + 7512.1 I - 4000 I^2 peaks inside [0, 1.6] A, so the
# force has an interior extremum and attainable targets near it have two roots (root selection test)
P_HUMP = P.copy()
P_HUMP[DM2] = -4000.0

I_GRID = np.linspace(0.0, IMAX, 2001)


@numba.njit(cache=False)
def forces_on_grid(x, xdot, V, currents, p):
    """f_mrd at every current of the grid (test helper)."""
    out = np.empty(currents.size)
    for k in range(currents.size):
        out[k] = f_mrd(x, xdot, currents[k], V, p)
    return out


def raw_extremes(x, xdot, V, p=P, imax=IMAX):
    """Independent raw range of f_mrd over [0, Imax]: dense grid refined by a bounded scalar minimiser."""
    grid = np.linspace(0.0, imax, 2001)
    F = forces_on_grid(x, xdot, V, grid, p)
    lo, hi = float(F.min()), float(F.max())
    h = grid[1] - grid[0]
    for sign, k in ((1.0, int(F.argmin())), (-1.0, int(F.argmax()))):
        a, b = max(0.0, grid[k] - h), min(imax, grid[k] + h)
        res = minimize_scalar(lambda I: sign * f_mrd(x, xdot, I, V, p), bounds=(a, b), method="bounded",
                              options={"xatol": 1e-13})
        val = f_mrd(x, xdot, res.x, V, p)
        lo, hi = (min(lo, val), hi) if sign > 0 else (lo, max(hi, val))
    return lo, hi


# ---------------------------------------------------------------------------------------------
# strategies
# ---------------------------------------------------------------------------------------------


@st.composite
def operating_state(draw):
    """(x [m], xdot [m/s], V [mm/s]) in the operating domain: |x| <= 2, 5 mm/s <= |xdot| <= 1 m/s,
    |xdot| * 1000 <= V <= 5000."""
    x = draw(st.floats(-2.0, 2.0))
    speed = draw(st.floats(0.005, 1.0))
    xdot = speed if draw(st.booleans()) else -speed
    V = draw(st.floats(speed * 1000.0, 5000.0))
    return x, xdot, V


@st.composite
def any_state(draw):
    """States including reversal (xdot = 0, tiny |xdot|), V at the floor and far beyond the envelope."""
    x = draw(st.one_of(st.floats(-2.0, 2.0), st.sampled_from([0.0, -0.0, 1e-3, -1e-3, 2.0, -2.0])))
    xdot = draw(st.one_of(st.floats(-2.0, 2.0), st.floats(-1e-4, 1e-4),
                          st.sampled_from([0.0, -0.0, 1e-9, -1e-9, 1e-300, -1e-300])))
    V = draw(st.one_of(st.floats(0.0, 1e4), st.sampled_from([0.0, 1.0, 1e-12, 5000.0])))
    return x, xdot, V


finite = st.floats(allow_nan=False, allow_infinity=False)
wide = st.one_of(finite, st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 1.0, -1.0]))


# ---------------------------------------------------------------------------------------------
# all kernels are numba-compiled with an on-disk cache (callable from the compiled closed loop)
# ---------------------------------------------------------------------------------------------

KERNELS = [
    attainable.sanitize_imax,
    attainable.raw_force_range,
    attainable.damper_bounds,
    attainable.differential_bounds,
    projection.clip,
    projection.sat_finite,
    projection.project,
    projection.project_flagged,
    allocation.allocate,
    allocation.allocation_cost,
    inverse.invert,
    inverse.invert_coeffs,
    driver_prediction.predict_current,
    driver_prediction.realised_force_error,
]


@pytest.mark.parametrize("kernel", KERNELS, ids=lambda k: k.__name__)
def test_every_actuator_kernel_is_njit_compiled_with_cache_and_documents_rt_safety(kernel):
    assert isinstance(kernel, numba.core.registry.CPUDispatcher)
    assert type(kernel._cache).__name__ == "FunctionCache"
    assert "RT-safe" in kernel.__doc__


@numba.njit(cache=False)
def closed_loop_chain(n, p, imax, eps_p, dt, tau, rmax):
    """The whole actuator layer as the 0.2 ms loop would call it, on a synthetic two-damper motion."""
    I1 = 0.0
    I2 = 0.0
    Ic1 = 0.0
    Ic2 = 0.0
    worst = 0.0
    nflag = 0
    for k in range(n):
        t = k * dt
        x1 = 0.01 * math.sin(6.0 * t)
        x2 = -0.008 * math.sin(6.0 * t + 0.3)
        v1 = 0.06 * math.cos(6.0 * t)
        v2 = -0.048 * math.cos(6.0 * t + 0.3)
        V1 = 60.0
        V2 = 48.0
        F1min, F1max, f1 = damper_bounds(x1, v1, V1, imax, eps_p, p)
        F2min, F2max, f2 = damper_bounds(x2, v2, V2, imax, eps_p, p)
        Dmin, Dmax = differential_bounds(F1min, F1max, F2min, F2max)
        Fd_nom = 3000.0 * math.sin(2.0 * t)
        Fd_a, e_Fa = project(Fd_nom, Dmin, Dmax)
        F1s, F2s = allocate(Fd_a, F1min, F1max, F2min, F2max, 1.0, 0.1)
        Ic1, g1 = invert(F1s, x1, v1, V1, Ic1, imax, p)
        Ic2, g2 = invert(F2s, x2, v2, V2, Ic2, imax, p)
        I1 = predict_current(I1, Ic1, dt, tau, rmax, imax)
        I2 = predict_current(I2, Ic2, dt, tau, rmax, imax)
        e1, e2, er = realised_force_error(f_mrd(x1, v1, I1, V1, p), f_mrd(x2, v2, I2, V2, p), F1s, F2s)
        # Eq. 52 bookkeeping: realised differential force = Fd_nom + e_Fa + e_Fr
        Fd_real = f_mrd(x1, v1, I1, V1, p) - f_mrd(x2, v2, I2, V2, p)
        worst = max(worst, abs(Fd_real - (Fd_nom + e_Fa + er)))
        nflag += f1 + f2 + g1 + g2
    return worst, I1, I2, nflag


def test_the_whole_actuator_chain_runs_inside_a_numba_compiled_loop_and_closes_the_eq_52_identity():
    worst, I1, I2, nflag = closed_loop_chain(20000, P, IMAX, EPS_P, DT, TAU, RMAX)
    assert worst < 1e-6  # N: Fd = Fd_nom + e_Fa + e_Fr holds to rounding
    assert 0.0 <= I1 <= IMAX and 0.0 <= I2 <= IMAX
    assert nflag >= 0


# ---------------------------------------------------------------------------------------------
# attainable set, Eq. 26-31
# ---------------------------------------------------------------------------------------------


def _tol(scale):
    return 1e-9 * (1.0 + abs(scale))


def check_bounds_against_samples(x, xdot, V):
    Fmin, Fmax, flag = damper_bounds(x, xdot, V, IMAX, EPS_P, P)
    F = forces_on_grid(x, xdot, V, I_GRID, P)
    Rmin, Rmax = raw_extremes(x, xdot, V)
    tol = _tol(max(abs(Rmin), abs(Rmax)))
    assert Fmin <= Fmax
    if flag == 0:
        dissipative = F * xdot >= -EPS_P
        assert np.all(F[dissipative] >= Fmin - tol) and np.all(F[dissipative] <= Fmax + tol)
        # attained: both bounds are forces of some current in [0, Imax] (inside the raw range, which is
        # an interval since f_mrd is continuous in I) ...
        assert Rmin - tol <= Fmin <= Rmax + tol and Rmin - tol <= Fmax <= Rmax + tol
        # ... that are dissipative ...
        assert Fmin * xdot >= -EPS_P * (1 + 1e-9) - tol * abs(xdot)
        assert Fmax * xdot >= -EPS_P * (1 + 1e-9) - tol * abs(xdot)
        # ... and tight: a bound is either a raw extreme or the edge -eps_P / xdot of the half-line
        if xdot > 0:
            assert Fmax == pytest.approx(Rmax, abs=tol)
            assert Fmin == pytest.approx(max(Rmin, -EPS_P / xdot), abs=tol)
        elif xdot < 0:
            assert Fmin == pytest.approx(Rmin, abs=tol)
            assert Fmax == pytest.approx(min(Rmax, -EPS_P / xdot), abs=tol)
        else:
            assert (Fmin, Fmax) == (pytest.approx(Rmin, abs=tol), pytest.approx(Rmax, abs=tol))
    else:
        assert flag == 1
        assert np.all(F * xdot <= -EPS_P + tol * abs(xdot))
        assert Fmin == Fmax
        assert Fmin == pytest.approx(Rmax if xdot > 0 else Rmin, abs=tol)
    return flag


@DETERMINISTIC
@given(operating_state())
def test_damper_bounds_contain_every_dissipative_sampled_force_and_are_attained_in_the_operating_domain(s):
    event(f"flag {check_bounds_against_samples(*s)}")


@DETERMINISTIC
@given(any_state())
def test_damper_bounds_contain_every_dissipative_sampled_force_near_reversal_and_at_the_v_floor(s):
    event(f"flag {check_bounds_against_samples(*s)}")


def test_an_entirely_non_dissipative_raw_set_collapses_to_its_point_nearest_the_half_line_with_flag_1():
    # x = +1 cm (sgn_s = +1), xdot = -0.01 mm/s, V = 5000 mm/s: tanh argument ~ +0.236, every current
    # gives F > 0 while xdot < 0, so F * xdot < -eps_P everywhere
    x, xdot, V = 0.01, -1e-5, 5000.0
    F = forces_on_grid(x, xdot, V, I_GRID, P)
    assert np.all(F * xdot < -EPS_P)
    Fmin, Fmax, flag = damper_bounds(x, xdot, V, IMAX, EPS_P, P)
    assert flag == 1
    assert Fmin == Fmax == pytest.approx(F.min(), rel=1e-12)  # least positive force = least injected power
    # mirror case (xdot > 0, raw set entirely negative): impossible with fm0 = +110 N at small xdot > 0,
    # so shown with the offset reversed; the degenerate point is then the largest (least negative) force
    p_neg = P.copy()
    p_neg[FM0] = -110.0
    Fm = forces_on_grid(-0.01, 1e-5, 5000.0, I_GRID, p_neg)
    assert np.all(Fm * 1e-5 < -EPS_P)
    Fmin, Fmax, flag = damper_bounds(-0.01, 1e-5, 5000.0, IMAX, EPS_P, p_neg)
    assert flag == 1 and Fmin == Fmax == pytest.approx(Fm.max(), rel=1e-12)


def test_a_partly_non_dissipative_raw_set_is_trimmed_at_the_power_tolerance_edge():
    # docs/mrd-model.md example: xdot = -1 mm/s, x = -1 mm, V = 500 mm/s, I = 0 gives F > 0
    x, xdot, V = -1e-3, -1e-3, 500.0
    assert f_mrd(x, xdot, 0.0, V, P) > 0.0
    Fmin, Fmax, flag = damper_bounds(x, xdot, V, IMAX, EPS_P, P)
    assert flag == 0
    assert Fmax == pytest.approx(EPS_P / 1e-3, rel=1e-12)  # F <= eps_P / |xdot| = 1 mN
    assert Fmin == pytest.approx(raw_extremes(x, xdot, V)[0], rel=1e-9)


def test_zero_velocity_imposes_no_dissipativity_constraint():
    for x in (0.0, 0.004, -0.004):
        Fmin, Fmax, flag = damper_bounds(x, 0.0, 1.0, IMAX, EPS_P, P)
        lo, hi = raw_extremes(x, 0.0, 1.0)
        assert flag == 0 and Fmin == pytest.approx(lo, rel=1e-12) and Fmax == pytest.approx(hi, rel=1e-12)


def test_damper_bounds_report_a_non_finite_state_with_flag_2_and_a_zero_interval():
    for x, xdot in ((math.nan, 0.1), (0.0, math.nan), (0.0, math.inf), (0.0, 1e308)):
        assert damper_bounds(x, xdot, 100.0, IMAX, EPS_P, P) == (0.0, 0.0, 2)


def test_an_invalid_current_limit_leaves_only_the_de_energised_force():
    F0 = f_mrd(0.0, 0.1, 0.0, 100.0, P)
    for imax in (0.0, -1.0, math.nan, math.inf):
        Fmin, Fmax, flag = damper_bounds(0.0, 0.1, 100.0, imax, EPS_P, P)
        assert flag == 0 and Fmin == pytest.approx(F0, rel=1e-13) and Fmax == pytest.approx(F0, rel=1e-13)


@DETERMINISTIC
@given(st.floats(-2e4, 2e4), st.floats(0.0, 2e4), st.floats(-2e4, 2e4), st.floats(0.0, 2e4),
       st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_differential_bounds_are_eq_30_31_and_contain_every_attainable_difference(a1, w1, a2, w2, u1, u2):
    F1min, F1max, F2min, F2max = a1, a1 + w1, a2, a2 + w2
    Dmin, Dmax = differential_bounds(F1min, F1max, F2min, F2max)
    assert Dmin == F1min - F2max and Dmax == F1max - F2min
    F1 = F1min + u1 * (F1max - F1min)
    F2 = F2min + u2 * (F2max - F2min)
    assert Dmin - 1e-9 <= F1 - F2 <= Dmax + 1e-9


# ---------------------------------------------------------------------------------------------
# projection, Eq. 32
# ---------------------------------------------------------------------------------------------


@MANY
@given(wide, wide, wide)
def test_projection_output_always_lies_in_the_attainable_interval(Fd_nom, b1, b2):
    Dmin, Dmax = min(b1, b2), max(b1, b2)
    Fd_a, e_Fa = project(Fd_nom, Dmin, Dmax)
    assert Dmin <= Fd_a <= Dmax
    assert math.isfinite(Fd_a) and math.isfinite(e_Fa)
    if Dmin <= Fd_nom <= Dmax:
        assert Fd_a == Fd_nom and e_Fa == 0.0
    else:
        assert Fd_a == (Dmin if Fd_nom < Dmin else Dmax)
        if math.isfinite(Fd_a - Fd_nom):
            assert e_Fa == Fd_a - Fd_nom
    # idempotent: an attainable force is not corrected again
    assert project(Fd_a, Dmin, Dmax) == (Fd_a, 0.0)


def test_projection_error_is_the_signed_correction_of_eq_32():
    assert project(5000.0, -2000.0, 3000.0) == (3000.0, -2000.0)
    assert project(-2500.0, -2000.0, 3000.0) == (-2000.0, 500.0)
    assert project_flagged(100.0, -2000.0, 3000.0) == (100.0, 0.0, 0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_nominal_force_is_replaced_by_zero_projected_and_flagged(bad):
    assert project_flagged(bad, -2000.0, 3000.0) == (0.0, 0.0, 1)
    # 0 outside D: the projection of 0 and its correction relative to the substituted 0
    assert project_flagged(bad, 500.0, 3000.0) == (500.0, 500.0, 1)
    assert project(bad, -3000.0, -500.0) == (-500.0, -500.0)


def test_invalid_projection_bounds_are_flagged_and_still_give_finite_output():
    Fd_a, e_Fa, flag = project_flagged(10.0, math.nan, 5.0)
    assert flag == 2 and Fd_a == 5.0 and e_Fa == -5.0
    Fd_a, e_Fa, flag = project_flagged(0.0, 5.0, -5.0)
    assert flag == 2 and Fd_a == -5.0
    assert project_flagged(math.nan, math.nan, math.nan) == (0.0, 0.0, 3)


# ---------------------------------------------------------------------------------------------
# allocation, Eq. 33
# ---------------------------------------------------------------------------------------------


def random_allocation_instances(n, seed):
    """Random feasible instances: boxes (some degenerate), Fd_a in D (some at its ends), weights over
    six decades with wc = 0 in a fifth of the cases."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        F1min = rng.uniform(-15e3, 15e3)
        F2min = rng.uniform(-15e3, 15e3)
        F1max = F1min + (0.0 if rng.random() < 0.05 else rng.uniform(0.0, 1e4))
        F2max = F2min + (0.0 if rng.random() < 0.05 else rng.uniform(0.0, 1e4))
        Dmin, Dmax = F1min - F2max, F1max - F2min
        r = rng.random()
        Fd = Dmin if r < 0.05 else Dmax if r < 0.10 else rng.uniform(Dmin, Dmax)
        wc = 0.0 if rng.random() < 0.2 else 10 ** rng.uniform(-3, 3)
        wu = 10 ** rng.uniform(-3, 3)
        out.append((Fd, F1min, F1max, F2min, F2max, wc, wu))
    return out


def slsqp_reference(Fd, F1min, F1max, F2min, F2max, wc, wu):
    """Eq. 33 solved by a general constrained solver on the original two-variable problem (scaled)."""
    s = max(abs(F1min), abs(F1max), abs(F2min), abs(F2max), abs(Fd), 1.0)
    w = wc + wu

    def J(y):
        return (wc * (y[0] + y[1]) ** 2 + wu * (y[0] ** 2 + y[1] ** 2)) / w

    def dJ(y):
        S = y[0] + y[1]
        return np.array([2 * wc * S + 2 * wu * y[0], 2 * wc * S + 2 * wu * y[1]]) / w

    y0 = np.array([0.5 * (F1min + F1max), 0.5 * (F2min + F2max)]) / s  # box centre, generally infeasible
    res = minimize(J, y0, jac=dJ, method="SLSQP",
                   bounds=[(F1min / s, F1max / s), (F2min / s, F2max / s)],
                   constraints=[{"type": "eq", "fun": lambda y: y[0] - y[1] - Fd / s,
                                 "jac": lambda y: np.array([1.0, -1.0])}],
                   options={"ftol": 1e-16, "maxiter": 500})
    return res.x * s, res


def test_closed_form_allocation_matches_a_general_solver_on_thousands_of_random_feasible_instances():
    instances = random_allocation_instances(2500, seed=20240611)
    worst_obj = worst_con = 0.0
    for Fd, F1min, F1max, F2min, F2max, wc, wu in instances:
        F1, F2 = allocate(Fd, F1min, F1max, F2min, F2max, wc, wu)
        (R1, R2), res = slsqp_reference(Fd, F1min, F1max, F2min, F2max, wc, wu)
        s = max(abs(F1min), abs(F1max), abs(F2min), abs(F2max), abs(Fd), 1.0)
        # closed form: constraints within 1e-9 (relative to the force scale)
        con = max(abs(F1 - F2 - Fd) / s, max(F1min - F1, F1 - F1max, F2min - F2, F2 - F2max, 0.0) / s)
        worst_con = max(worst_con, con)
        # the reference, projected onto the exact feasible set (its own constraint slack is ~1e-12)
        J_cf = allocation_cost(F1, F2, wc, wu)
        J_ref = allocation_cost(R1, R2, wc, wu)
        rel = (J_cf - J_ref) / max(J_ref, (wc + wu) * s * s * 1e-6)
        worst_obj = max(worst_obj, abs(rel))
        assert rel <= 1e-9, (Fd, F1min, F1max, F2min, F2max, wc, wu, J_cf, J_ref, res.message)
    assert worst_con <= 1e-9
    assert worst_obj <= 1e-9


def test_the_allocation_minimiser_does_not_depend_on_the_weights():
    args = (1200.0, 900.0, 8000.0, 1500.0, 9000.0)
    ref = allocate(*args, 1.0, 1.0)
    for wc, wu in ((0.0, 1.0), (1e3, 1e-3), (1e-3, 1e3), (5.0, 0.2)):
        assert allocate(*args, wc, wu) == ref
    # unconstrained optimum F2 = -Fd/2 where the boxes allow it
    assert allocate(3000.0, -1e4, 1e4, -1e4, 1e4, 1.0, 1.0) == (1500.0, -1500.0)


@MANY
@given(st.floats(-15e3, 15e3), st.floats(0.0, 1e4), st.floats(-15e3, 15e3), st.floats(0.0, 1e4),
       st.floats(0.0, 1.0), st.one_of(st.just(0.0), st.floats(1e-3, 1e3)), st.floats(1e-3, 1e3))
def test_the_allocation_satisfies_the_kkt_conditions(F1min, w1, F2min, w2, u, wc, wu):
    F1max, F2max = F1min + w1, F2min + w2
    Dmin, Dmax = differential_bounds(F1min, F1max, F2min, F2max)
    Fd = Dmin + u * (Dmax - Dmin)
    assume(Dmin <= Fd <= Dmax)
    F1, F2 = allocate(Fd, F1min, F1max, F2min, F2max, wc, wu)
    s = max(abs(F1min), abs(F1max), abs(F2min), abs(F2max), 1.0)
    tol = 1e-9 * s
    # primal feasibility
    assert F1min <= F1 <= F1max and F2min <= F2 <= F2max
    assert abs(F1 - F2 - Fd) <= tol
    # stationarity with sign-constrained multipliers: grad J + lambda (1, -1) + nu = 0, nu_i >= 0 on an
    # active upper bound, <= 0 on an active lower bound, 0 if F_i is free. Eliminating lambda, a
    # (lambda, nu) exists iff grad J . (1, 1) = (4 wc + 2 wu)(F1 + F2) is >= 0 when both forces can
    # still increase and <= 0 when both can still decrease ((1, 1) spans the feasible segment)
    g1 = 2 * wc * (F1 + F2) + 2 * wu * F1
    g2 = 2 * wc * (F1 + F2) + 2 * wu * F2
    gs = (g1 + g2) / (4 * wc + 2 * wu)  # = F1 + F2
    can_increase = F1 < F1max - tol and F2 < F2max - tol
    can_decrease = F1 > F1min + tol and F2 > F2min + tol
    if can_increase:
        assert gs >= -tol  # no descent by moving both forces up
    if can_decrease:
        assert gs <= tol  # no descent by moving both forces down


@pytest.mark.parametrize("delta", [1e-12, 1e-9, 1e-6, 1.0, 1e3])
def test_a_differential_force_just_outside_d_still_gives_forces_inside_their_boxes(delta):
    F1min, F1max, F2min, F2max = 1371.3, 7768.9, 1402.7, 9146.2
    Dmin, Dmax = differential_bounds(F1min, F1max, F2min, F2max)
    for Fd in (Dmax + delta * abs(Dmax), Dmin - delta * abs(Dmin), np.nextafter(Dmax, np.inf)):
        F1, F2 = allocate(Fd, F1min, F1max, F2min, F2max, 1.0, 1.0)
        assert F1min <= F1 <= F1max and F2min <= F2 <= F2max
        Dnear = Dmax if Fd > Dmax else Dmin
        assert abs((F1 - F2) - Dnear) <= 1e-9 * abs(Dnear)


def test_a_non_finite_differential_force_is_allocated_as_zero():
    for bad in (math.nan, math.inf, -math.inf):
        assert allocate(bad, -1e4, 1e4, -1e4, 1e4, 1.0, 1.0) == (0.0, 0.0)


# ---------------------------------------------------------------------------------------------
# bounded inverse, Eq. 24-25
# ---------------------------------------------------------------------------------------------


def roots_by_brentq(F, x, xdot, V, p=P, imax=IMAX):
    """All roots of f_mrd(I) = F on [0, Imax] from sign changes on a dense grid (independent reference)."""
    grid = np.linspace(0.0, imax, 4001)
    r = forces_on_grid(x, xdot, V, grid, p) - F
    roots = [float(grid[k]) for k in np.flatnonzero(r == 0.0)]
    for k in np.flatnonzero(r[:-1] * r[1:] < 0.0):
        roots.append(brentq(lambda I: f_mrd(x, xdot, I, V, p) - F, grid[k], grid[k + 1], xtol=1e-15))
    return sorted(roots)


@MANY
@given(operating_state(), st.floats(0.0, IMAX), st.floats(0.0, IMAX))
def test_forward_of_inverse_reproduces_every_attainable_force_in_the_operating_domain(s, I_true, I_prev):
    x, xdot, V = s
    F = f_mrd(x, xdot, I_true, V, P)
    I_cmd, flag = invert(F, x, xdot, V, I_prev, IMAX, P)
    assert 0.0 <= I_cmd <= IMAX
    assert flag == 0
    assert abs(f_mrd(x, xdot, I_cmd, V, P) - F) <= 1e-6 * abs(F) + 1e-9


@DETERMINISTIC
@given(any_state(), st.floats(0.0, IMAX), st.floats(0.0, IMAX))
def test_forward_of_inverse_reproduces_attainable_forces_near_reversal_too(s, I_true, I_prev):
    x, xdot, V = s
    F = f_mrd(x, xdot, I_true, V, P)
    I_cmd, flag = invert(F, x, xdot, V, I_prev, IMAX, P)
    assert 0.0 <= I_cmd <= IMAX and flag == 0
    assert abs(f_mrd(x, xdot, I_cmd, V, P) - F) <= 1e-6 * abs(F) + 1e-9


@DETERMINISTIC
@given(st.floats(-0.2, 0.2), st.floats(0.005, 1.0), st.floats(0.0, 1.0), st.floats(0.0, IMAX),
       st.floats(0.0, 1.0))
def test_the_root_nearest_the_previous_command_is_chosen_when_two_roots_exist(x, speed, vfrac, I_prev, u):
    V = speed * 1000.0 + vfrac * (5000.0 - speed * 1000.0)
    xdot = speed
    lo, hi = raw_extremes(x, xdot, V, P_HUMP)
    F0, F1 = f_mrd(x, xdot, 0.0, V, P_HUMP), f_mrd(x, xdot, IMAX, V, P_HUMP)
    top = max(F0, F1)
    assume(hi - top > 1.0)  # interior maximum at least 1 N above both ends
    F = top + (0.02 + 0.96 * u) * (hi - top)  # strictly between: exactly two roots
    roots = roots_by_brentq(F, x, xdot, V, P_HUMP)
    assert len(roots) == 2
    d = [abs(r - I_prev) for r in roots]
    assume(abs(d[0] - d[1]) > 1e-6)
    expected = roots[int(np.argmin(d))]
    I_cmd, flag = invert(F, x, xdot, V, I_prev, IMAX, P_HUMP)
    assert flag == 0
    assert I_cmd == pytest.approx(expected, abs=1e-9)


def test_the_root_nearest_the_previous_command_is_chosen_in_the_thin_band_of_the_table_a1_model():
    # docs/mrd-model.md section 5: v = 50 mm/s, V = 2000 mm/s, tanh argument 1e-4 -> flat maximum of F
    # in (1.59875, 1.6] A
    v, V = 0.05, 2000.0
    a = P[AM1] * V ** P[AM0]
    x = P[X0] * math.atanh((1e-4 - a * v * 1000.0) / P[BME])
    A0, A1, A2 = mrd_current_coeffs(x, v, V, P)
    I_v = -A1 / (2 * A2)
    assert 1.59875 < I_v < IMAX
    F_v = f_mrd(x, v, I_v, V, P)
    F_end = f_mrd(x, v, IMAX, V, P)
    F = 0.5 * (F_v + F_end)
    roots = roots_by_brentq(F, x, v, V)
    assert len(roots) == 2 and roots[0] < I_v < roots[1]
    assert invert(F, x, v, V, 1.0, IMAX, P)[0] == pytest.approx(roots[0], abs=1e-7)
    assert invert(F, x, v, V, IMAX, IMAX, P)[0] == pytest.approx(roots[1], abs=1e-7)
    # a target above the flat maximum saturates at the vertex current, which attains the nearest force
    I_cmd, flag = invert(F_v + 10.0, x, v, V, 0.0, IMAX, P)
    assert flag == 1 and I_cmd == pytest.approx(I_v, rel=1e-12)


@DETERMINISTIC
@given(operating_state(), st.floats(1.0, 1e5), st.booleans(), st.floats(0.0, IMAX))
def test_an_unattainable_target_saturates_at_the_current_whose_force_is_closest(s, excess, above, I_prev):
    x, xdot, V = s
    lo, hi = raw_extremes(x, xdot, V)
    F = hi + excess if above else lo - excess
    I_cmd, flag = invert(F, x, xdot, V, I_prev, IMAX, P)
    assert flag == 1 and 0.0 <= I_cmd <= IMAX
    best = hi if above else lo
    assert f_mrd(x, xdot, I_cmd, V, P) == pytest.approx(best, abs=1e-9 * (1 + abs(best)))
    # the bound current is 0 or Imax unless an interior vertex attains the extreme
    if I_cmd not in (0.0, IMAX):
        A0, A1, A2 = mrd_current_coeffs(x, xdot, V, P)
        assert I_cmd == pytest.approx(-A1 / (2 * A2), rel=1e-12)


def test_the_linear_and_constant_force_cases_have_closed_form_inverses():
    # linear: F = 100 + 1000 I on [0, 1.6]
    assert invert_coeffs(900.0, 100.0, 1000.0, 0.0, 0.0, IMAX) == (pytest.approx(0.8, rel=1e-15), 0)
    assert invert_coeffs(1e4, 100.0, 1000.0, 0.0, 0.0, IMAX) == (IMAX, 1)
    assert invert_coeffs(-2000.0, 100.0, -1000.0, 0.0, 0.0, IMAX) == (IMAX, 1)  # decreasing: lowest force at Imax
    # nearly linear: A2 tiny, the stable formula keeps the root accurate
    I, flag = invert_coeffs(900.0, 100.0, 1000.0, 1e-14, 0.0, IMAX)
    assert flag == 0 and I == pytest.approx(0.8, rel=1e-14)
    # constant: every current attains A0 -> keep the previous command (clipped)
    assert invert_coeffs(250.0, 250.0, 0.0, 0.0, 0.7, IMAX) == (0.7, 0)
    assert invert_coeffs(300.0, 250.0, 0.0, 0.0, 2.5, IMAX) == (IMAX, 1)
    # tangent target (double root at the vertex I = 0.8 of F = 1000 - 500 (I - 0.8)^2)
    A2 = -500.0
    A1 = 800.0
    A0 = 1000.0 - 500.0 * 0.64
    I, flag = invert_coeffs(1000.0, A0, A1, A2, 0.0, IMAX)
    assert flag == 0 and I == pytest.approx(0.8, abs=1e-7)
    # equidistant roots 0.4 and 1.2 from I_prev = 0.8: the lower current wins
    F = A0 + 0.4 * (A1 + A2 * 0.4)
    assert invert_coeffs(F, A0, A1, A2, 0.8, IMAX)[0] == pytest.approx(0.4, abs=1e-12)


def test_a_nan_target_or_state_gives_zero_current_with_flag_2_and_infinite_targets_saturate():
    assert invert(math.nan, 0.0, 0.1, 100.0, 1.0, IMAX, P) == (0.0, 2)
    assert invert(5000.0, math.nan, 0.1, 100.0, 1.0, IMAX, P) == (0.0, 2)
    assert invert(5000.0, 0.0, math.inf, 100.0, 1.0, IMAX, P) == (0.0, 2)
    assert invert(math.inf, 0.0, 0.1, 100.0, 1.0, IMAX, P) == (IMAX, 1)
    assert invert(-math.inf, 0.0, 0.1, 100.0, 1.0, IMAX, P) == (0.0, 1)
    I, flag = invert(5000.0, 0.0, 0.1, 100.0, math.nan, IMAX, P)
    assert flag == 0 and 0.0 <= I <= IMAX


# ---------------------------------------------------------------------------------------------
# driver prediction and realised force errors, Eq. 34-37
# ---------------------------------------------------------------------------------------------


@MANY
@given(st.floats(0.0, IMAX), st.floats(-5.0, 5.0), st.floats(0.0, 0.5), st.floats(1e-3, 1.0),
       st.floats(0.1, 100.0))
def test_driver_prediction_stays_in_range_and_its_slew_never_exceeds_rmax(I, Ic, dt, tau, rmax):
    I_next = predict_current(I, Ic, dt, tau, rmax, IMAX)
    assert 0.0 <= I_next <= IMAX
    assert abs(I_next - I) <= rmax * dt * (1 + 1e-12) + 1e-15
    assert I_next == driver_step(I, Ic, dt, tau, rmax, IMAX)  # a pure wrapper for valid inputs


def test_driver_prediction_over_a_random_command_sequence_respects_range_and_slew_at_every_step():
    rng = np.random.default_rng(7)
    I = 0.0
    for Ic in rng.uniform(-1.0, 2.6, 20000):
        I_next = predict_current(I, Ic, DT, TAU, RMAX, IMAX)
        assert 0.0 <= I_next <= IMAX and abs(I_next - I) <= RMAX * DT * (1 + 1e-12)
        I = I_next


def test_driver_prediction_guards_invalid_inputs():
    assert predict_current(math.nan, 1.0, DT, TAU, RMAX, IMAX) == driver_step(0.0, 1.0, DT, TAU, RMAX, IMAX)
    assert predict_current(3.0, 3.0, DT, TAU, RMAX, IMAX) == IMAX  # state clipped into [0, Imax]
    assert predict_current(0.5, 1.0, math.nan, TAU, RMAX, IMAX) == 0.5
    assert predict_current(0.5, 1.0, -1.0, TAU, RMAX, IMAX) == 0.5
    assert predict_current(0.5, 1.0, DT, TAU, math.nan, IMAX) == 0.5
    assert predict_current(0.5, 1.0, DT, math.nan, RMAX, IMAX) == pytest.approx(0.5 + RMAX * DT)
    assert predict_current(0.5, 1.0, math.inf, TAU, RMAX, IMAX) == 1.0
    assert predict_current(0.5, math.nan, DT, TAU, RMAX, IMAX) < 0.5  # NaN command -> toward 0 A
    assert predict_current(0.5, 1.0, DT, TAU, RMAX, math.nan) == 0.0


def test_realised_force_errors_are_eq_35_37():
    assert realised_force_error(5100.0, 2950.0, 5000.0, 3000.0) == (100.0, -50.0, 150.0)
    assert realised_force_error(math.nan, 2950.0, 5000.0, 3000.0) == (0.0, -50.0, 50.0)
    assert realised_force_error(1e308, -1e308, -1e308, 1e308) == (projection.DBL_MAX, -projection.DBL_MAX,
                                                                   projection.DBL_MAX)


# ---------------------------------------------------------------------------------------------
# nothing returns NaN/inf for finite inputs
# ---------------------------------------------------------------------------------------------


def all_finite(*values):
    return all(math.isfinite(v) for v in values)


@WIDE
@given(wide, wide, wide, st.one_of(wide, st.floats(0.0, 10.0)), st.one_of(wide, st.floats(0.0, 1e-3)))
def test_damper_bounds_are_finite_and_ordered_for_any_finite_input(x, xdot, V, imax, eps_p):
    Fmin, Fmax, flag = damper_bounds(x, xdot, V, imax, eps_p, P)
    assert all_finite(Fmin, Fmax) and Fmin <= Fmax and flag in (0, 1, 2)


@WIDE
@given(wide, wide, wide, wide)
def test_differential_bounds_and_realised_errors_are_finite_for_any_finite_input(a, b, c, d):
    assert all_finite(*differential_bounds(a, b, c, d))
    assert all_finite(*realised_force_error(a, b, c, d))


@WIDE
@given(wide, wide, wide, wide, wide, st.one_of(wide, st.floats(0.0, 1e3)), st.one_of(wide, st.floats(1e-3, 1e3)))
def test_allocation_is_finite_for_any_finite_input(Fd, a, b, c, d, wc, wu):
    F1min, F1max = min(a, b), max(a, b)
    F2min, F2max = min(c, d), max(c, d)
    F1, F2 = allocate(Fd, F1min, F1max, F2min, F2max, wc, wu)
    assert all_finite(F1, F2)
    assert F1min <= F1 <= F1max and F2min <= F2 <= F2max


@WIDE
@given(wide, wide, wide, wide, wide, st.one_of(wide, st.floats(0.0, 10.0)))
def test_inverse_is_finite_and_in_range_for_any_finite_input(F, x, xdot, V, I_prev, imax):
    I_cmd, flag = invert(F, x, xdot, V, I_prev, imax, P)
    assert math.isfinite(I_cmd) and flag in (0, 1, 2)
    assert 0.0 <= I_cmd <= attainable.sanitize_imax(imax)


@WIDE
@given(wide, wide, wide, wide, wide, st.one_of(wide, st.floats(0.0, 10.0)))
def test_inverse_coefficients_path_is_finite_for_any_finite_coefficients(F, A0, A1, A2, I_prev, imax):
    I_cmd, flag = invert_coeffs(F, A0, A1, A2, I_prev, imax)
    assert math.isfinite(I_cmd) and 0.0 <= I_cmd <= attainable.sanitize_imax(imax) and flag in (0, 1, 2)


@WIDE
@given(wide, wide, wide, wide, wide, st.one_of(wide, st.floats(0.0, 10.0)))
def test_driver_prediction_is_finite_and_in_range_for_any_finite_input(I, Ic, dt, tau, rmax, imax):
    I_next = predict_current(I, Ic, dt, tau, rmax, imax)
    Im = attainable.sanitize_imax(imax)
    assert math.isfinite(I_next) and 0.0 <= I_next <= Im
    I0 = min(max(I, 0.0), Im)
    if rmax > 0 and dt > 0 and math.isfinite(rmax * dt):
        assert abs(I_next - I0) <= rmax * dt * (1 + 1e-12) + 1e-300
