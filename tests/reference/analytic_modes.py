"""Analytic natural frequencies of the fixed-length double-rope / spring / rigid-mass system.

Independent reference for the modal tests of docs/method.md §11.  Uses only numpy/scipy; nothing here is
shared with ``plant_sim`` or ``controller``.

System (v = 0, fixed length, no damping, no excitation)
-------------------------------------------------------
Two identical vertical ropes (axial stiffness EA [N], mass per length rho [kg/m], length l [m]),
x downward from the head-sheave tangent point, top fixed (u_i(0,t) = 0).  Rope i ends in a spring kp
[N/m] attached to one rigid conveyance of mass ms [kg] (displacement y, downward positive):

    rho u_i,tt = EA u_i,xx                              (Eq. 12 with v = vdot = 0)
    EA u_i,x(l,t) = S_i,   S_i = kp (y - u_i(l,t))       (Eq. 17, Fm = db = 0)
    ms y_tt + S_1 + S_2 = 0                              (Eq. 18)

Harmonic solution u_i = A_i sin(beta x) e^{i w t}, beta = w/c, c = sqrt(EA/rho) (satisfies the
fixed top).  Write theta = beta l = w l / c.

Antisymmetric modes (A_2 = -A_1, S_2 = -S_1): the conveyance equation gives y = 0, so each rope end
sees a grounded spring, S = -kp u(l):

    EA beta cos(beta l) = -kp sin(beta l)
    <=>  G_a(theta) = EA theta cos(theta) + kp l sin(theta) = 0,   theta > 0.

Symmetric modes (A_2 = A_1, S_2 = S_1 = S): -ms w^2 y + 2 S = 0, i.e. each rope drives half the
mass m = ms/2 through its spring: y = S / (m w^2).  Substituting into S = kp (y - u(l)):
S (1 - kp/(m w^2)) = -kp u(l)  =>  S = k_eff(w) u(l) with

    k_eff(w) = kp m w^2 / (kp - m w^2)

(sign check: m -> infinity gives k_eff -> -kp, the grounded spring above; kp -> infinity gives
k_eff -> +m w^2, the classical rod with tip mass, EA beta cos = m w^2 sin, i.e. theta tan theta =
rho l / m; kp -> 0 gives k_eff -> 0, the free end).  The frequency equation
EA beta cos(beta l) = k_eff sin(beta l) has a pole at w^2 = kp/m; clearing the denominator and the
trivial factor beta:

    G_s(theta) = EA (kp - m c^2 theta^2 / l^2) cos(theta) - kp m c^2 (theta / l) sin(theta) = 0.

Root bracketing (why it is robust)
----------------------------------
For theta not a multiple of pi, G_s = 0 <=> cot(theta) = h_s(theta) = R theta / (1 - mu theta^2)
with R = m/(rho l) (half conveyance mass over rope mass) and mu = m c^2/(kp l^2) = 1/theta_p^2
(theta_p = (l/c) sqrt(kp/m) is the pole of k_eff).  h_s is strictly increasing
on (0, theta_p) (from 0 to +inf) and on (theta_p, inf) (from -inf to 0-), while cot is strictly
decreasing on every (k pi, (k+1) pi).  Hence every root is isolated by the breakpoints
{k pi/2} U {theta_p}: below theta_p one root in each (k pi, k pi + pi/2), above theta_p one root in
each (k pi + pi/2, (k+1) pi), and one root on each side of the pole in the period that contains it.
The antisymmetric case is the same with h_a = -kp l / (EA theta) (increasing, negative): one root in
each (k pi + pi/2, (k+1) pi).  We evaluate the cleared (pole-free, smooth) functions at the sorted
breakpoints, bracket every sign change and refine with brentq; a breakpoint where G vanishes to
rounding (e.g. kp = 0, roots exactly at (k+1/2) pi) is taken as the root itself.  The zero-frequency
rigid-body mode that exists for kp = 0 (free conveyance) is excluded.

All frequencies returned are angular frequencies in rad/s, sorted ascending.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

__all__ = [
    "wave_speed",
    "symmetric_residual",
    "antisymmetric_residual",
    "symmetric_frequencies",
    "antisymmetric_frequencies",
    "analytic_frequencies",
    "analytic_frequencies_families",
]

_XTOL = 1e-15
_RTOL = 4 * np.finfo(float).eps


def wave_speed(EA: float, rho: float) -> float:
    """Longitudinal wave speed c = sqrt(EA/rho) [m/s]; EA in N, rho in kg/m."""
    return math.sqrt(EA / rho)


# ---------------------------------------------------------------------------------------------
# Frequency equations in their original (un-cleared) form, normalised; used to check the roots.
# ---------------------------------------------------------------------------------------------
def symmetric_residual(omega, EA, rho, kp, ms, l):
    """Normalised residual of EA beta cos(beta l) - k_eff(w) sin(beta l) (symmetric modes).

    omega in rad/s.  Normalised by EA beta + |k_eff| so that a root gives ~machine precision."""
    omega = np.asarray(omega, dtype=float)
    c = wave_speed(EA, rho)
    m = 0.5 * ms
    beta = omega / c
    keff = kp * m * omega**2 / (kp - m * omega**2)
    return (EA * beta * np.cos(beta * l) - keff * np.sin(beta * l)) / (EA * beta + np.abs(keff))


def antisymmetric_residual(omega, EA, rho, kp, l):
    """Normalised residual of EA beta cos(beta l) + kp sin(beta l) (antisymmetric modes)."""
    omega = np.asarray(omega, dtype=float)
    c = wave_speed(EA, rho)
    beta = omega / c
    return (EA * beta * np.cos(beta * l) + kp * np.sin(beta * l)) / (EA * beta + kp)


# ---------------------------------------------------------------------------------------------
# Cleared (pole-free) functions of theta = w l / c and their scales
# ---------------------------------------------------------------------------------------------
def _gs(theta, EA, rho, kp, ms, l):
    c2 = EA / rho
    m = 0.5 * ms
    return EA * (kp - m * c2 * theta**2 / l**2) * math.cos(theta) - kp * m * c2 * (theta / l) * math.sin(theta)


def _gs_scale(theta, EA, rho, kp, ms, l):
    c2 = EA / rho
    m = 0.5 * ms
    return EA * (kp + m * c2 * theta**2 / l**2) + kp * m * c2 * theta / l


def _ga(theta, EA, kp, l):
    return EA * theta * math.cos(theta) + kp * l * math.sin(theta)


def _ga_scale(theta, EA, kp, l):
    return EA * theta + kp * l


def _roots_on_breakpoints(f, scale, breakpoints, n, zero_tol=1e-12):
    """Roots of f at/between consecutive breakpoints (each sub-interval holds at most one root)."""
    roots = []
    vals = [f(b) for b in breakpoints]
    is_zero = [abs(fv) <= zero_tol * scale(b) for fv, b in zip(vals, breakpoints)]
    for k in range(len(breakpoints)):
        if is_zero[k] and breakpoints[k] > 0.0:
            roots.append(breakpoints[k])
        if k + 1 < len(breakpoints):
            a, b = breakpoints[k], breakpoints[k + 1]
            if b <= a or is_zero[k] or is_zero[k + 1]:
                continue
            if vals[k] * vals[k + 1] < 0.0:
                roots.append(brentq(f, a, b, xtol=_XTOL, rtol=_RTOL, maxiter=200))
    roots = sorted(roots)
    # de-duplicate (a root can coincide with a breakpoint)
    out = []
    for r in roots:
        if not out or abs(r - out[-1]) > 1e-12 * max(1.0, r):
            out.append(r)
    return out[:n]


def _theta_breakpoints(n_half_periods, extra=()):
    bps = [0.5 * math.pi * k for k in range(n_half_periods + 1)]
    bps.extend(extra)
    return sorted(set(bps))


def symmetric_frequencies(EA, rho, kp, ms, l, n):
    """First n symmetric-mode (in-phase ropes, conveyance moving) frequencies [rad/s], sorted.

    EA [N], rho [kg/m], kp [N/m] per suspension spring, ms [kg] total conveyance mass, l [m]."""
    if n <= 0:
        return np.zeros(0)
    c = wave_speed(EA, rho)
    m = 0.5 * ms
    theta_p = (l / c) * math.sqrt(kp / m) if kp > 0 else 0.0
    f = lambda th: _gs(th, EA, rho, kp, ms, l)  # noqa: E731
    sc = lambda th: _gs_scale(th, EA, rho, kp, ms, l)  # noqa: E731
    n_half = 2 * n + 4 + int(2 * theta_p / math.pi)
    while True:
        roots = _roots_on_breakpoints(f, sc, _theta_breakpoints(n_half, [theta_p]), n)
        if len(roots) >= n:
            break
        n_half *= 2
    return np.array(roots) * c / l


def antisymmetric_frequencies(EA, rho, kp, l, n):
    """First n antisymmetric-mode (out-of-phase ropes, conveyance at rest) frequencies [rad/s]."""
    if n <= 0:
        return np.zeros(0)
    c = wave_speed(EA, rho)
    f = lambda th: _ga(th, EA, kp, l)  # noqa: E731
    sc = lambda th: _ga_scale(th, EA, kp, l)  # noqa: E731
    n_half = 2 * n + 4
    while True:
        roots = _roots_on_breakpoints(f, sc, _theta_breakpoints(n_half)[1:], n)
        if len(roots) >= n:
            break
        n_half *= 2
    return np.array(roots) * c / l


def analytic_frequencies_families(EA, rho, kp, ms, l, n):
    """(symmetric, antisymmetric) arrays with the first n frequencies [rad/s] of each family."""
    return symmetric_frequencies(EA, rho, kp, ms, l, n), antisymmetric_frequencies(EA, rho, kp, l, n)


def analytic_frequencies(EA, rho, kp, ms, l, n):
    """First n natural frequencies [rad/s] of the whole system (both families merged, sorted)."""
    s, a = analytic_frequencies_families(EA, rho, kp, ms, l, n)
    return np.sort(np.concatenate([s, a]))[:n]
