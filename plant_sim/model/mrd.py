"""Magnetorheological damper (MRD) forward model f_MRD (docs/method.md §4.1, Eq. 23, Appendix A Table A1).

The paper uses the "simplified extended hyperbolic tangent function model" (SEHTFM) of its authors'
earlier study but publishes only its parameters. This module implements the reconstruction of docs/method.md §4.1
(see docs/mrd-model.md for the reasoning and the tested properties)::

    F = c(I, V) * xdot + d(I) * tanh( a(V) * xdot + bme * sgn_s(x) ) + fm0     [N, mm, mm/s, A]
    d(I)    = dm0 + dm1 I + dm2 I^2                       yield-force amplitude        [N]
    a(V)    = am1 * V^am0                                 tanh slope                   [s/mm]
    c(I, V) = cm0 (1 + cm1 I + cm2 I^2) + cm4 * V^cm3     viscous coefficient          [N s/mm]
    sgn_s(x) = tanh(x / x0)                               smoothed sign of the stroke  [-]

V is the excitation velocity amplitude [mm/s], estimated online by :func:`amplitude_update` and
floored at ``V_FLOOR`` inside the model.

Units boundary
--------------
Every public function takes SI inputs (x in m, xdot in m/s, I in A, dt in s) and returns SI
outputs (N), except the excitation amplitude V which is carried in mm/s because that is the unit
in which the power laws ``V^am0`` and ``V^cm3`` are defined (Table A1). The m -> mm and m/s -> mm/s
conversion of x and xdot happens in the private helper :func:`_tanh_and_viscous` only (plus the
|xdot| -> mm/s conversion of the envelope estimator, which produces V in mm/s); nothing else in the
project may multiply by 1000 for the MRD.

RT-safety
---------
The ``@numba.njit`` kernels (:func:`f_mrd`, :func:`f_mrd_dI`, :func:`mrd_current_coeffs`,
:func:`amplitude_update`) are RT-safe once compiled: no allocation, no I/O, bounded time. Their first
call compiles (or loads the on-disk cache) and is NOT RT-safe; :class:`MRDModel` triggers that in its
constructor. :class:`MRDParams` construction and ``as_array()`` allocate and are not RT-safe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

__all__ = [
    "DM0",
    "DM1",
    "DM2",
    "AM0",
    "AM1",
    "BME",
    "CM0",
    "CM1",
    "CM2",
    "CM3",
    "CM4",
    "FM0",
    "X0",
    "V_FLOOR",
    "TAU_V",
    "N_MRD_PARAMS",
    "M_TO_MM",
    "MRDParams",
    "f_mrd",
    "f_mrd_dI",
    "mrd_current_coeffs",
    "amplitude_update",
    "MRDModel",
]

# ---------------------------------------------------------------------------------------------
# Parameter-vector layout (float64, length N_MRD_PARAMS). Units as printed in Table A1, i.e. in
# the model's internal N / mm / mm/s / A system, except X0 which is in metres (it acts on SI x).
# ---------------------------------------------------------------------------------------------
DM0 = 0  # dm0  [N]        yield-force amplitude at I = 0
DM1 = 1  # dm1  [N/A]
DM2 = 2  # dm2  [N/A^2]
AM0 = 3  # am0  [-]        exponent of V in the tanh slope
AM1 = 4  # am1  [s/mm]     tanh slope at V = 1 mm/s
BME = 5  # bme  [-]        hysteresis offset inside tanh (multiplies sgn_s(x))
CM0 = 6  # cm0  [N s/mm]   viscous coefficient at I = 0 (current-dependent part)
CM1 = 7  # cm1  [1/A]
CM2 = 8  # cm2  [1/A^2]
CM3 = 9  # cm3  [-]        exponent of V in the amplitude-dependent viscous part
CM4 = 10  # cm4 [N s/mm]   amplitude-dependent viscous coefficient at V = 1 mm/s
FM0 = 11  # fm0 [N]        force offset (accumulator preload / bias)
X0 = 12  # x0   [m]        sign-smoothing length of sgn_s(x) = tanh(x / x0)
V_FLOOR = 13  # [mm/s]     floor of the excitation amplitude V
TAU_V = 14  # [s]          decay time of the |xdot| peak envelope
N_MRD_PARAMS = 15

M_TO_MM = 1000.0  # the single m -> mm factor of the MRD units boundary


@dataclass(frozen=True)
class MRDParams:
    """SEHTFM parameters; defaults are Table A1 plus the project's three reconstruction choices.

    Field units (as printed in Table A1; the model works internally in N, mm, mm/s, A):

    ============== ========= =======================================================
    dm0_N          N         yield-force amplitude at I = 0
    dm1_N_per_A    N/A       linear current coefficient of d(I)
    dm2_N_per_A2   N/A^2     quadratic current coefficient of d(I)
    am0            -         exponent of V in a(V) = am1 V^am0
    am1_s_per_mm   s/mm      tanh slope at V = 1 mm/s
    bme            -         hysteresis offset (multiplies sgn_s(x) inside tanh)
    cm0_Ns_per_mm  N s/mm    viscous coefficient at I = 0
    cm1_per_A      1/A       linear current coefficient of c(I, V)
    cm2_per_A2     1/A^2     quadratic current coefficient of c(I, V)
    cm3            -         exponent of V in the amplitude-dependent viscous term
    cm4_Ns_per_mm  N s/mm    amplitude-dependent viscous coefficient at V = 1 mm/s
    fm0_N          N         force offset
    x0_m           m         sign-smoothing length (project choice, default 1 mm)
    v_floor_mm_s   mm/s      floor of V (project choice, default 1 mm/s)
    tau_v_s        s         envelope decay time (project choice, default 1 s)
    ============== ========= =======================================================

    Validation (ValueError naming field, value and allowed range): every field finite;
    x0_m > 0, v_floor_mm_s > 0, tau_v_s > 0, am1_s_per_mm > 0 (the tanh must rise with velocity
    or the damper would inject energy), dm0_N >= 0, cm0_Ns_per_mm >= 0, cm4_Ns_per_mm >= 0.

    Not RT-safe (construction and ``as_array`` allocate).
    """

    dm0_N: float = 221.0
    dm1_N_per_A: float = 7512.1
    dm2_N_per_A2: float = -2223.0
    am0: float = -0.940
    am1_s_per_mm: float = 5.296
    bme: float = 0.2362
    cm0_Ns_per_mm: float = 7.285
    cm1_per_A: float = 1.279
    cm2_per_A2: float = -0.4
    cm3: float = -0.977
    cm4_Ns_per_mm: float = 911.6
    fm0_N: float = 110.0
    x0_m: float = 1e-3
    v_floor_mm_s: float = 1.0
    tau_v_s: float = 1.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            try:
                ok = math.isfinite(float(value))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"MRDParams.{f.name} = {value!r} is invalid: allowed range is a finite real number")
        positive = ("x0_m", "v_floor_mm_s", "tau_v_s", "am1_s_per_mm")
        non_negative = ("dm0_N", "cm0_Ns_per_mm", "cm4_Ns_per_mm")
        for name in positive:
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"MRDParams.{name} = {value!r} is out of range: allowed range is (0, inf)")
        for name in non_negative:
            value = getattr(self, name)
            if not value >= 0.0:
                raise ValueError(f"MRDParams.{name} = {value!r} is out of range: allowed range is [0, inf)")

    def as_array(self) -> np.ndarray:
        """Return the float64 parameter vector in the DM0..TAU_V layout (length N_MRD_PARAMS). Not RT-safe."""
        p = np.empty(N_MRD_PARAMS, dtype=np.float64)
        p[DM0] = self.dm0_N
        p[DM1] = self.dm1_N_per_A
        p[DM2] = self.dm2_N_per_A2
        p[AM0] = self.am0
        p[AM1] = self.am1_s_per_mm
        p[BME] = self.bme
        p[CM0] = self.cm0_Ns_per_mm
        p[CM1] = self.cm1_per_A
        p[CM2] = self.cm2_per_A2
        p[CM3] = self.cm3
        p[CM4] = self.cm4_Ns_per_mm
        p[FM0] = self.fm0_N
        p[X0] = self.x0_m
        p[V_FLOOR] = self.v_floor_mm_s
        p[TAU_V] = self.tau_v_s
        return p

    @classmethod
    def from_array(cls, p: np.ndarray) -> "MRDParams":
        """Inverse of :meth:`as_array` (validates). Not RT-safe."""
        p = np.asarray(p, dtype=np.float64)
        if p.shape != (N_MRD_PARAMS,):
            raise ValueError(f"MRD parameter vector has shape {p.shape}: allowed shape is ({N_MRD_PARAMS},)")
        return cls(*(float(v) for v in p))


# ---------------------------------------------------------------------------------------------
# Kernels (numba, RT-safe after compilation)
# ---------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _tanh_and_viscous(x, xdot, V, p):
    """Current-independent parts of the model. RT-safe.

    x [m], xdot [m/s], V [mm/s]. Returns (v_mm, t, cv) with v_mm = xdot [mm/s],
    t = tanh(a(V) v_mm + bme sgn_s(x)) [-], cv = cm4 V^cm3 [N s/mm]; V is floored at V_FLOOR.
    This is the only place x and xdot are converted to mm and mm/s.
    """
    v_mm = xdot * M_TO_MM
    Vf = V if V > p[V_FLOOR] else p[V_FLOOR]  # also maps NaN V to the floor
    sgn = math.tanh(x / p[X0])  # x and x0 both in metres
    a = p[AM1] * Vf ** p[AM0]
    t = math.tanh(a * v_mm + p[BME] * sgn)
    cv = p[CM4] * Vf ** p[CM3]
    return v_mm, t, cv


@numba.njit(cache=True)
def f_mrd(x, xdot, I, V, p):
    """MRD force f_MRD [N] (docs/method.md §4.1, Eq. 23). RT-safe (after first call).

    x    damper stroke [m] (relative displacement, sign convention of the plant)
    xdot damper stroke velocity [m/s]
    I    coil current [A] (not clipped here; the driver keeps it in [0, Imax])
    V    excitation velocity amplitude [mm/s] (floored at p[V_FLOOR])
    p    float64 parameter vector, layout DM0..TAU_V (MRDParams.as_array())

    F = c(I,V) xdot_mm + d(I) tanh(a(V) xdot_mm + bme tanh(x/x0)) + fm0.
    """
    v_mm, t, cv = _tanh_and_viscous(x, xdot, V, p)
    d = p[DM0] + p[DM1] * I + p[DM2] * I * I
    c = p[CM0] * (1.0 + p[CM1] * I + p[CM2] * I * I) + cv
    return c * v_mm + d * t + p[FM0]


@numba.njit(cache=True)
def mrd_current_coeffs(x, xdot, V, p):
    """Coefficients (A0 [N], A1 [N/A], A2 [N/A^2]) with f_mrd(x, xdot, I, V, p) = A0 + A1 I + A2 I^2. RT-safe.

    Exact for fixed (x, xdot, V) because a(V) and bme do not depend on I; the closed-form bounded
    inverse (docs/method.md §4.2) solves this quadratic. Same units and arguments as :func:`f_mrd`.
    """
    v_mm, t, cv = _tanh_and_viscous(x, xdot, V, p)
    A0 = (p[CM0] + cv) * v_mm + p[DM0] * t + p[FM0]
    A1 = p[CM0] * p[CM1] * v_mm + p[DM1] * t
    A2 = p[CM0] * p[CM2] * v_mm + p[DM2] * t
    return A0, A1, A2


@numba.njit(cache=True)
def f_mrd_dI(x, xdot, I, V, p):
    """Current sensitivity dF/dI [N/A] = A1 + 2 A2 I at (x [m], xdot [m/s], I [A], V [mm/s]). RT-safe."""
    _, A1, A2 = mrd_current_coeffs(x, xdot, V, p)
    return A1 + 2.0 * A2 * I


@numba.njit(cache=True)
def amplitude_update(V_prev, xdot, dt, p):
    """Peak-envelope estimate of the excitation velocity amplitude V [mm/s]. RT-safe.

    V_prev previous estimate [mm/s], xdot current stroke velocity [m/s], dt step [s] (>= 0).

        V = max(|xdot_mm|, V_floor + (V_prev - V_floor) exp(-dt / tau_v))

    Instant attack (V >= |xdot| after every update, so a new peak is tracked immediately) and
    exponential release toward V_floor with time constant tau_v. The release is the exact solution
    of dV/dt = -(V - V_floor)/tau_v over dt, so it is independent of how a quiet interval is split
    into steps. The result is never below V_floor; a NaN V_prev is treated as V_floor and a NaN
    xdot is ignored (does not corrupt the state).
    """
    vf = p[V_FLOOR]
    Vp = V_prev if V_prev > vf else vf
    decayed = vf + (Vp - vf) * math.exp(-dt / p[TAU_V])
    speed = abs(xdot) * M_TO_MM
    return speed if speed > decayed else decayed


# ---------------------------------------------------------------------------------------------
# Convenience wrapper
# ---------------------------------------------------------------------------------------------


class MRDModel:
    """One damper: parameters plus its excitation-amplitude envelope state V [mm/s].

    The constructor is NOT RT-safe (builds the parameter vector, compiles/loads the kernels).
    ``force``, ``force_dI``, ``current_coeffs``, ``update`` and ``reset`` are RT-safe (no array
    allocation, bounded time).

    Usage per integration/control step: evaluate ``force`` with the held V (V is a zero-order-hold
    over the step, also across RK4 stages), then call ``update(xdot, dt)`` once with the accepted
    end-of-step velocity.
    """

    __slots__ = ("params", "_p", "_V")

    def __init__(self, params: MRDParams | None = None, V0_mm_s: float | None = None) -> None:
        self.params = params if params is not None else MRDParams()
        self._p = self.params.as_array()
        self._V = self.params.v_floor_mm_s
        # warm up the kernels so the methods below never compile at run time
        f_mrd(0.0, 0.0, 0.0, self._V, self._p)
        f_mrd_dI(0.0, 0.0, 0.0, self._V, self._p)
        mrd_current_coeffs(0.0, 0.0, self._V, self._p)
        amplitude_update(self._V, 0.0, 0.0, self._p)
        self.reset(V0_mm_s)

    @property
    def p(self) -> np.ndarray:
        """The float64 parameter vector (read it, do not mutate it)."""
        return self._p

    @property
    def V_mm_s(self) -> float:
        """Current excitation-amplitude estimate [mm/s]."""
        return self._V

    def force(self, x: float, xdot: float, I: float) -> float:
        """Damper force [N] at stroke x [m], velocity xdot [m/s], current I [A], held V. RT-safe."""
        return f_mrd(x, xdot, I, self._V, self._p)

    def force_dI(self, x: float, xdot: float, I: float) -> float:
        """dF/dI [N/A] at the held V. RT-safe."""
        return f_mrd_dI(x, xdot, I, self._V, self._p)

    def current_coeffs(self, x: float, xdot: float) -> tuple[float, float, float]:
        """(A0 [N], A1 [N/A], A2 [N/A^2]) of F = A0 + A1 I + A2 I^2 at the held V. RT-safe."""
        return mrd_current_coeffs(x, xdot, self._V, self._p)

    def update(self, xdot: float, dt: float) -> float:
        """Advance the envelope by dt [s] with velocity xdot [m/s]; returns the new V [mm/s]. RT-safe."""
        self._V = amplitude_update(self._V, xdot, dt, self._p)
        return self._V

    def reset(self, V0_mm_s: float | None = None) -> None:
        """Reset V to V0_mm_s [mm/s] (default: the floor; values below the floor are floored). RT-safe."""
        vf = self.params.v_floor_mm_s
        if V0_mm_s is None or not V0_mm_s > vf:
            self._V = vf
        else:
            self._V = float(V0_mm_s)
