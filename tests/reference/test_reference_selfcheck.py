"""Self-checks of the independent reference solvers (analytic modes, FD rope) on their own terms.

These tests prove the *references* (tests/reference/analytic_modes.py, tests/reference/fd_rope.py),
which in turn are used to prove the Galerkin plant model (docs/method.md §11).  Nothing here imports
plant_sim or controller.  Nominal numbers (docs/method.md §2-§3): EA = 2.96e8 N, rho = 8.6 kg/m,
kp = 1e4 N/m per unit, ms = 40,000 kg, l from 900 m to 68 m.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson
from scipy.optimize import brentq

from tests.reference.analytic_modes import (
    analytic_frequencies,
    analytic_frequencies_families,
    antisymmetric_frequencies,
    antisymmetric_residual,
    symmetric_frequencies,
    symmetric_residual,
)
from tests.reference.fd_rope import (
    FDRope,
    fd_energy,
    fd_natural_frequencies,
    fd_static_state,
    simulate_fd,
    viscous_damper,
)

EA = 2.96e8
RHO = 8.6
KP = 1e4
MS = 40_000.0
C = math.sqrt(EA / RHO)
LENGTHS = (900.0, 300.0, 68.0)


def _zero_d(t):
    return np.zeros((2, 3))


def _zero_db(t):
    return np.zeros(2)


def _zero_dy(t):
    return 0.0


def _fixed(l, v=0.0, vdot=0.0):
    return lambda t: (l, v, vdot)


# ------------------------------------------------------------------------------------------------
# Analytic modes
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("l", LENGTHS)
def test_analytic_roots_satisfy_frequency_equations(l):
    s, a = analytic_frequencies_families(EA, RHO, KP, MS, l, 12)
    assert np.all(np.diff(s) > 0) and np.all(np.diff(a) > 0)
    assert np.max(np.abs(symmetric_residual(s, EA, RHO, KP, MS, l))) < 1e-12
    assert np.max(np.abs(antisymmetric_residual(a, EA, RHO, KP, l))) < 1e-12
    # no root skipped: the residual changes sign exactly once between consecutive roots' midpoints
    for fam, res in ((s, lambda w: symmetric_residual(w, EA, RHO, KP, MS, l)),
                     (a, lambda w: antisymmetric_residual(w, EA, RHO, KP, l))):
        pole = math.sqrt(KP / (0.5 * MS))
        # coarse scan plus a fine one around the conveyance root / k_eff pole (0.1% apart at 68 m)
        w = np.union1d(np.linspace(1e-6, fam[-1] * (1 - 1e-9), 200_001),
                       np.linspace(1e-6, 1.5 * pole, 200_001))
        r = res(w)
        k = np.nonzero(np.sign(r[1:]) != np.sign(r[:-1]))[0]
        if fam is s:  # drop the sign change across the pole of k_eff (not a root)
            k = k[~((w[k] < pole) & (w[k + 1] >= pole))]
        assert len(k) == len(fam) - 1
    merged = analytic_frequencies(EA, RHO, KP, MS, l, 10)
    assert np.allclose(merged, np.sort(np.concatenate([s, a]))[:10], rtol=0, atol=0)


@pytest.mark.parametrize("l", LENGTHS)
def test_conveyance_mode_matches_series_spring_estimate(l):
    # lowest symmetric mode: conveyance on two (rope EA/l in series with kp) springs; rope mass
    # correction is O((kp l/EA)^2 * rope mass / ms), far below 1e-3
    k_ser = 1.0 / (1.0 / KP + l / EA)
    w0 = math.sqrt(2 * k_ser / MS)
    s = symmetric_frequencies(EA, RHO, KP, MS, l, 1)
    assert abs(s[0] / w0 - 1) < 1e-3
    assert abs(s[0] - math.sqrt(2 * KP / MS)) / s[0] < 0.02  # docs/method.md §3.1: ~0.71 rad/s


@pytest.mark.parametrize("l", LENGTHS)
def test_kp_zero_gives_fixed_free_rope(l):
    expect = C * (np.arange(1, 9) - 0.5) * math.pi / l
    s, a = analytic_frequencies_families(EA, RHO, 0.0, MS, l, 8)
    assert np.allclose(s, expect, rtol=1e-12)
    assert np.allclose(a, expect, rtol=1e-12)
    # nominal kp is close to this limit (kp << EA/l): rope modes within 2% of fixed-free
    s, a = analytic_frequencies_families(EA, RHO, KP, MS, l, 9)
    assert np.allclose(a[:8], expect, rtol=0.02)
    assert np.allclose(s[1:9], expect, rtol=0.02)


@pytest.mark.parametrize("l", LENGTHS)
def test_kp_huge_gives_fixed_fixed_and_tip_mass(l):
    kp = 1e16
    ff = C * np.arange(1, 9) * math.pi / l
    a = antisymmetric_frequencies(EA, RHO, kp, l, 8)
    assert np.allclose(a, ff, rtol=1e-6)
    # symmetric family -> rod with tip mass m = ms/2: theta tan(theta) = rho l / m (independent brentq)
    m = 0.5 * MS
    g = lambda th: th * math.sin(th) - (RHO * l / m) * math.cos(th)  # noqa: E731
    tip = np.array([brentq(g, k * math.pi + 1e-12, k * math.pi + 0.5 * math.pi) for k in range(8)]) * C / l
    s = symmetric_frequencies(EA, RHO, kp, MS, l, 8)
    assert np.allclose(s, tip, rtol=1e-6)
    # and with a (nearly) immovable conveyance the symmetric rope modes become fixed-fixed too
    s = symmetric_frequencies(EA, RHO, kp, 1e14, l, 9)
    assert np.allclose(s[1:], ff, rtol=1e-6)


# ------------------------------------------------------------------------------------------------
# FD eigenfrequencies
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("l", LENGTHS)
def test_fd_frequencies_converge_second_order(l):
    n_modes = 7
    an = analytic_frequencies(EA, RHO, KP, MS, l, n_modes)
    errs = np.array([np.abs(fd_natural_frequencies(EA, RHO, KP, MS, l, n, n_modes) / an - 1)
                     for n in (50, 100, 200)])
    # conveyance mode: exact up to rounding (eigen-solver floor ~1e-8 relative)
    assert np.all(errs[:, 0] < 1e-6)
    order = np.log2(errs[:-1, 1:] / errs[1:, 1:])
    assert np.all((order > 1.95) & (order < 2.05)), order
    assert errs[-1, 1:].max() < 1e-4  # n_cells = 200
    # error constant of the lumped-mass scheme: rel err ~ (theta h)^2 / 24
    theta = an[1] * l / C
    assert errs[-1, 1] == pytest.approx((theta / 200) ** 2 / 24, rel=0.05)


def test_fd_rhs_is_the_same_discretisation_as_fd_eigen():
    """Eigenvalues of the simulate_fd right-hand side (v = 0) are +-i * fd_natural_frequencies,
    also with unequal ropes; and frozen v != 0 shows no spurious growth."""
    n = 30
    EAs, kps = (EA, 0.95 * EA), (KP, 1.3 * KP)
    for v in (0.0, -10.0, 10.0):
        rhs = FDRope(EA=EAs, rho=RHO, kp=kps, ms=MS, profile=_fixed(300.0, v), d_fun=_zero_d,
                     db_fun=_zero_db, dy_fun=_zero_dy, damper=None, n_cells=n)
        nz = 4 * n + 2
        f0 = rhs(0.0, np.zeros(nz))
        J = np.array([rhs(0.0, e) - f0 for e in np.eye(nz)]).T
        ev = np.linalg.eigvals(J)
        if v == 0.0:
            assert np.max(np.abs(ev.real)) < 1e-6
            w = np.sort(np.abs(ev.imag))[::2]
            fd = fd_natural_frequencies(EAs, RHO, kps, MS, 300.0, n)
            assert np.allclose(w, fd, rtol=1e-8)
        else:
            # physical length-variation growth/decay is O(|v|/l) = 0.033 1/s; grid modes ~1e3 rad/s
            assert np.max(ev.real) < abs(v) / 300.0


# ------------------------------------------------------------------------------------------------
# FD transients
# ------------------------------------------------------------------------------------------------
def _energy_history(r, EAs, kps, l):
    return np.array([fd_energy(r["U"][:, :, k], r["P"][:, :, k], r["ydot"][k], EA=EAs, rho=RHO,
                               kp=kps, ms=MS, l=l, xm=r["xm"][:, k]) for k in range(r["t"].size)])


def test_fd_energy_conserved_at_fixed_length_without_damping():
    l, n = 300.0, 30
    EAs, kps = (EA, 0.97 * EA), (KP, 1.1 * KP)

    def u0(x):
        return np.stack([0.02 * np.sin(0.5 * math.pi * x / l), -0.01 * np.sin(1.5 * math.pi * x / l)])

    def ut0(x):
        return np.stack([0.3 * np.sin(0.5 * math.pi * x / l), 0.2 * np.sin(1.5 * math.pi * x / l)])

    r = simulate_fd(EA=EAs, rho=RHO, kp=kps, ms=MS, profile=_fixed(l), d_fun=_zero_d,
                    db_fun=_zero_db, dy_fun=_zero_dy, damper=None, t0=0.0, t1=1.0,
                    t_eval=np.linspace(0, 1.0, 201), n_cells=n, rtol=1e-9, atol=1e-11,
                    u0=u0, ut0=ut0, y0=0.05, ydot0=-0.1, return_field=True)
    E = _energy_history(r, EAs, kps, l)
    assert np.max(np.abs(E / E[0] - 1)) < 1e-8
    # not vacuous: energy sloshes between rope kinetic and strain energy (and the suspension)
    ekin = np.array([0.5 * RHO * np.sum(np.trapezoid(r["P"][:, :, k] ** 2, dx=l / n, axis=1))
                     for k in range(r["t"].size)])
    assert (ekin.max() - ekin.min()) > 0.5 * E[0]


def test_fd_energy_balance_with_viscous_damper():
    """dE/dt = -cp * sum(xm_dot^2): checks the sign and placement of the damper force."""
    l, n, cp = 300.0, 20, 3e4

    def u0(x):  # smooth (low-mode) initial field so the dissipation integral is well resolved
        return np.stack([0.01 * np.sin(0.5 * math.pi * x / l), np.zeros_like(x)])

    t = np.linspace(0.0, 2.0, 4001)
    r = simulate_fd(EA=EA, rho=RHO, kp=KP, ms=MS, profile=_fixed(l), d_fun=_zero_d,
                    db_fun=_zero_db, dy_fun=_zero_dy, damper=viscous_damper(cp), t0=0.0,
                    t1=2.0, t_eval=t, n_cells=n, rtol=1e-9, atol=1e-11, u0=u0, y0=0.2,
                    return_field=True)
    E = _energy_history(r, (EA, EA), (KP, KP), l)
    diss = cumulative_simpson(cp * np.sum(r["xm_dot"] ** 2, axis=0), x=t, initial=0.0)
    assert E[-1] < 0.8 * E[0]  # damping is doing something
    assert np.max(np.abs(E + diss - E[0])) / E[0] < 5e-6  # Simpson-quadrature limited (~6e-7)


def _static_exact(EAs, kps, l, a):
    """Analytic static state under the inertial load vdot = a (v = 0, fixed length)."""
    EAs, kps = np.asarray(EAs, float), np.asarray(kps, float)
    # unknowns S1, S2, y:  y - S_i (l/EA_i + 1/kp_i) = -rho a l^2 / (2 EA_i);  S1 + S2 = -ms a
    A = np.array([[-(l / EAs[0] + 1 / kps[0]), 0.0, 1.0],
                  [0.0, -(l / EAs[1] + 1 / kps[1]), 1.0],
                  [1.0, 1.0, 0.0]])
    b = np.array([-RHO * a * l**2 / (2 * EAs[0]), -RHO * a * l**2 / (2 * EAs[1]), -MS * a])
    S1, S2, y = np.linalg.solve(A, b)
    S = np.array([S1, S2])

    def u(x):  # EA u_xx = rho a, u(0) = 0, EA u_x(l) = S
        return (S[:, None] * x[None, :] - RHO * a * (l * x[None, :] - 0.5 * x[None, :] ** 2)) / EAs[:, None]

    return S, y, u


def test_fd_static_inertial_load_matches_analytic():
    l, n, a = 300.0, 10, -0.75  # upward hoisting acceleration (x is downward)
    EAs, kps = (EA, 0.95 * EA), (KP, 1.2 * KP)
    S, y, u = _static_exact(EAs, kps, l, a)
    assert S.sum() == pytest.approx(-MS * a)  # conveyance feels ms*vdot exactly once
    rhs = FDRope(EA=EAs, rho=RHO, kp=kps, ms=MS, profile=_fixed(l, 0.0, a), d_fun=_zero_d,
                 db_fun=_zero_db, dy_fun=_zero_dy, damper=viscous_damper(2e4), n_cells=n)
    z = fd_static_state(rhs, 0.0)
    U, P, yf, ydf = rhs.unpack(z)
    x = rhs.xi[1:] * l
    # quadratic static field: central differences and the ghost-node BC are exact
    assert np.max(np.abs(U - u(x))) < 1e-9 * np.max(np.abs(u(x)))
    assert np.max(np.abs(P)) < 1e-12 and abs(ydf) < 1e-12
    assert yf == pytest.approx(y, rel=1e-10)
    # started at the analytic static state the transient stays there; T_id = S_i = const
    r = simulate_fd(EA=EAs, rho=RHO, kp=kps, ms=MS, profile=_fixed(l, 0.0, a), d_fun=_zero_d,
                    db_fun=_zero_db, dy_fun=_zero_dy, damper=viscous_damper(2e4), t0=0.0, t1=1.0,
                    t_eval=np.linspace(0, 1, 11), n_cells=n, u0=u, y0=y)
    assert np.allclose(r["T1d"], S[0], rtol=1e-8) and np.allclose(r["T2d"], S[1], rtol=1e-8)
    # from rest, a damped transient settles onto the same analytic static solution
    cp = math.sqrt(2 * KP * MS)
    r = simulate_fd(EA=EAs, rho=RHO, kp=kps, ms=MS, profile=_fixed(l, 0.0, a), d_fun=_zero_d,
                    db_fun=_zero_db, dy_fun=_zero_dy, damper=viscous_damper(cp), t0=0.0,
                    t1=30.0, t_eval=[30.0], n_cells=n, rtol=1e-8, atol=1e-9)
    assert r["T1d"][-1] == pytest.approx(S[0], rel=1e-5)
    assert r["T2d"][-1] == pytest.approx(S[1], rel=1e-5)
    assert r["y"][-1] == pytest.approx(y, rel=1e-5)
    assert np.allclose(r["xm"][:, -1], S / np.asarray(kps), rtol=1e-5)


# ------------------------------------------------------------------------------------------------
# Variable length: exact (d'Alembert) solution in material coordinates
# ------------------------------------------------------------------------------------------------
class ExactMovingRope:
    """Exact solution of the variable-length problem (independent of any discretisation).

    In the material coordinate s = x - (l(t) - l0) the rope PDE is rho (u_tt|_s + vdot) = EA u_ss
    with the rope's lower end fixed at s = l0 and the top at s = l0 - l(t).  So
        u_i(s, t) = A_i sin(k1_i (s - c_i t) + phi_i) + B_i cos(k2_i (s + c_i t)) - R(t),
        R(t) = l(t) - l0 - v0 t     (R'' = vdot, R(0) = R'(0) = 0),
    is exact; a prescribed conveyance motion y(t) is imposed by choosing d_i (= u_i at x = 0),
    db_i = EA_i u_i,s(l0) - S_i and dy = ms (y'' + vdot) + S_1 + S_2.  The end tension is then
    T_id = EA_i u_i,s(l0, t).  Eulerian derivatives: d/dt|_x = d/dt|_s - v d/ds."""

    def __init__(self, EAs, kps, cp, l0=300.0, v0=-13.0, acc=1.0,
                 wavelengths=(450.0, 600.0, 700.0, 380.0)):
        self.EA = np.asarray(EAs, float)
        self.kp = np.asarray(kps, float)
        self.cp = cp
        self.c = np.sqrt(self.EA / RHO)
        self.l0, self.v0, self.acc = l0, v0, acc
        self.A = np.array([1e-3, -0.6e-3])
        self.B = np.array([0.4e-3, 0.8e-3])
        lam = np.asarray(wavelengths, float)
        self.k1 = 2 * np.pi / lam[:2]
        self.k2 = 2 * np.pi / lam[2:]
        self.ph = np.array([0.3, 1.1])
        self.Y, self.Om = 0.05, 1.3
        self._t = None

    def profile(self, t):
        return (self.l0 + self.v0 * t + 0.5 * self.acc * t * t, self.v0 + self.acc * t, self.acc)

    def waves(self, s, t):
        """W, W_s, W_t, W_ss, W_st, W_tt of both ropes, shape (2, len(s))."""
        s = np.atleast_1d(np.asarray(s, float))[None, :]
        A, B, c = self.A[:, None], self.B[:, None], self.c[:, None]
        k1, k2 = self.k1[:, None], self.k2[:, None]
        a1 = k1 * (s - c * t) + self.ph[:, None]
        a2 = k2 * (s + c * t)
        s1, c1, s2, c2 = np.sin(a1), np.cos(a1), np.sin(a2), np.cos(a2)
        W = A * s1 + B * c2
        Ws = A * k1 * c1 - B * k2 * s2
        Wt = -A * k1 * c * c1 - B * k2 * c * s2
        Wss = -A * k1**2 * s1 - B * k2**2 * c2
        Wst = A * k1**2 * c * s1 - B * k2**2 * c * c2
        Wtt = -A * (k1 * c) ** 2 * s1 - B * (k2 * c) ** 2 * c2
        return W, Ws, Wt, Wss, Wst, Wtt

    def state(self, t):
        if self._t == t:
            return self._cache
        l, v, vd = self.profile(t)
        R, Rd = 0.5 * self.acc * t * t, self.acc * t
        W, Ws, Wt, Wss, Wst, Wtt = self.waves((self.l0 - l, self.l0), t)  # column 0 top, 1 end
        d = np.stack([W[:, 0] - R, Wt[:, 0] - v * Ws[:, 0] - Rd,
                      Wtt[:, 0] - 2 * v * Wst[:, 0] + v * v * Wss[:, 0] - vd * Ws[:, 0] - vd], axis=1)
        y = self.Y * math.sin(self.Om * t)
        yd = self.Y * self.Om * math.cos(self.Om * t)
        ydd = -self.Y * self.Om**2 * math.sin(self.Om * t)
        ue = W[:, 1] - R
        xm = y - ue
        xmd = yd - (Wt[:, 1] - Rd)  # material velocity of the rope end
        S = self.kp * xm + self.cp * xmd
        Td = self.EA * Ws[:, 1]
        self._cache = dict(d=d, db=Td - S, dy=MS * (ydd + vd) + S.sum(), y=y, yd=yd, ue=ue, xm=xm,
                           Td=Td, wave_end=W[:, 1])
        self._t = t
        return self._cache

    def d_fun(self, t):
        return self.state(t)["d"]

    def db_fun(self, t):
        return self.state(t)["db"]

    def dy_fun(self, t):
        return self.state(t)["dy"]

    def u0(self, x):
        return self.waves(x, 0.0)[0]

    def ut0(self, x):  # Eulerian u_t at t = 0: W_t - v0 W_s - R'(0)
        W, Ws, Wt = self.waves(x, 0.0)[:3]
        return Wt - self.v0 * Ws

    def ux0(self, x):
        return self.waves(x, 0.0)[1]


def _run_exact(ex, n, T, profile=None):
    """Relative max errors of the FD solution against the exact one (waves part for u, xm)."""
    t = np.linspace(0.0, T, 41)
    st0 = ex.state(0.0)
    r = simulate_fd(EA=ex.EA, rho=RHO, kp=ex.kp, ms=MS, profile=profile or ex.profile,
                    d_fun=ex.d_fun, db_fun=ex.db_fun, dy_fun=ex.dy_fun,
                    damper=viscous_damper(ex.cp), t0=0.0, t1=T, t_eval=t, n_cells=n,
                    u0=ex.u0, ut0=ex.ut0, ux0=ex.ux0, y0=st0["y"], ydot0=st0["yd"])
    st = [ex.state(tk) for tk in t]
    Td = np.array([q["Td"] for q in st]).T
    ue = np.array([q["ue"] for q in st]).T
    wave = np.abs(np.array([q["wave_end"] for q in st])).max()
    y = np.array([q["y"] for q in st])
    xm = np.array([q["xm"] for q in st]).T
    return dict(
        T=np.abs(np.stack([r["T1d"], r["T2d"]]) - Td).max() / np.abs(Td).max(),
        dT=np.abs(r["dTd"] - (Td[0] - Td[1])).max() / np.abs(Td[0] - Td[1]).max(),
        u=np.abs(r["u_end"] - ue).max() / wave,
        xm=np.abs(r["xm"] - xm).max() / wave,
        y=np.abs(r["y"] - y).max() / np.abs(y).max(),
    )


def test_fd_variable_length_matches_exact_moving_solution_second_order():
    """Nominal-like hoisting (v = -13 m/s decelerating at 1 m/s^2, l: 300 -> 293.6 m)."""
    ex = ExactMovingRope((EA, 0.97 * EA), (KP, 1.1 * KP), cp=2e4)
    T = 0.5
    e1 = _run_exact(ex, 40, T)
    e2 = _run_exact(ex, 80, T)
    for key in ("T", "dT", "u", "xm"):
        assert 3.6 < e1[key] / e2[key] < 4.4, (key, e1[key], e2[key])
    assert e2["T"] < 1e-3 and e2["u"] < 2e-3 and e2["y"] < 1e-5


def test_fd_variable_length_transport_terms_are_discriminated():
    """Exaggerated transport (v = -250 m/s, v/c ~ 4%) so that the v-terms dominate the check:
    the FD solution converges to the exact one, while the same data run with v := 0 or v := -v
    in the solver (true l(t) kept) miss it by far more than the discretisation error."""
    ex = ExactMovingRope((EA, 0.97 * EA), (KP, 1.1 * KP), cp=2e4, v0=-250.0, acc=100.0)
    T = 0.3  # l: 300 -> 229.5 m
    e1 = _run_exact(ex, 40, T)
    e2 = _run_exact(ex, 80, T)
    for key in ("T", "u"):
        assert 3.6 < e1[key] / e2[key] < 4.4, (key, e1[key], e2[key])
    for bad in (lambda t: (ex.profile(t)[0], 0.0, ex.acc),
                lambda t: (ex.profile(t)[0], -ex.profile(t)[1], ex.acc)):
        w = _run_exact(ex, 80, T, profile=bad)
        assert w["T"] > 20 * e2["T"] and w["u"] > 20 * e2["u"], (w, e2)
