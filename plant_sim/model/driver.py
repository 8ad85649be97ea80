"""MRD coil-current driver model (docs/method.md §4.5, Eq. 34; Table 2).

    I_dot = sat_[-rmax, rmax]( ( sat_[0, Imax](Ic) - I ) / tau )                     (Eq. 34)

A first-order lag with time constant tau [s] whose rate is limited to +-rmax [A/s], driven by the
current command Ic [A] clipped to [0, Imax]. For a command held over a step dt the ODE has a closed-form
solution, which :func:`driver_step` evaluates exactly (no Euler/RK error, any dt):

* let u = sat_[0, Imax](Ic), e = u - I, b = rmax * tau (the error below which the rate limit is inactive);
* if |e| > b the current ramps at rmax * sign(e) for t1 = (|e| - b) / rmax, reaching I = u - sign(e) b;
* afterwards (or from the start if |e| <= b) it approaches u exponentially: u - e' exp(-t / tau).

The result is finally clamped to the segment between I and u, which the exact flow never leaves; this
only removes ulp-level rounding excursions and makes the [0, Imax] invariant hold in floating point.

Properties (tested in tests/test_driver.py): agreement with a fine-step numerical solution of Eq. 34,
|I_next - I| <= rmax dt, I_next between I and u (so I stays in [0, Imax] whenever it starts there),
the composition property step(dt1) then step(dt2) == step(dt1 + dt2) for a held command, and the time
constant tau in the linear regime.

A non-finite command is handled fail-passive: NaN -> 0 A (coil de-energised, the MRD's passive-off
state), +inf -> Imax, -inf -> 0 (the saturation does that anyway).

Units: A, A/s, s everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba

__all__ = ["DriverParams", "driver_step", "CurrentDriver"]


@numba.njit(cache=True)
def driver_step(I, Ic, dt, tau, rmax, Imax):
    """Exact solution of Eq. 34 over dt for a command held constant. RT-safe (after first call).

    I    current at the start of the step [A]
    Ic   commanded current [A] (any value; clipped to [0, Imax]; NaN -> 0)
    dt   step [s], >= 0
    tau  driver time constant [s], > 0
    rmax slew-rate limit [A/s], > 0
    Imax current limit [A], > 0
    Returns the current at the end of the step [A].

    Preconditions are not checked here (RT path); DriverParams / CurrentDriver validate them.
    """
    if not (Ic == Ic):  # NaN command -> fail-passive 0 A
        u = 0.0
    elif Ic < 0.0:
        u = 0.0
    elif Ic > Imax:
        u = Imax
    else:
        u = Ic
    e = u - I
    b = rmax * tau
    ae = abs(e)
    if ae > b:
        s = 1.0 if e > 0.0 else -1.0
        t1 = (ae - b) / rmax  # duration of the rate-limited ramp
        if dt <= t1:
            I_next = I + s * rmax * dt
        else:
            # the ramp ends on the boundary |u - I| = b, then the exponential approach
            I_next = u - s * b * math.exp(-(dt - t1) / tau)
    else:
        # I + e (1 - exp(-dt/tau)), written with expm1: exact I for dt = 0, accurate for dt << tau
        I_next = I - e * math.expm1(-dt / tau)
    # the exact flow never leaves the segment between I and u; remove ulp-level rounding excursions
    lo = I if I < u else u
    hi = u if I < u else I
    if I_next < lo:
        I_next = lo
    elif I_next > hi:
        I_next = hi
    return I_next


@dataclass(frozen=True)
class DriverParams:
    """Current-driver parameters (Table 2). Validated: all finite and > 0 (ValueError names the field).

    tau_s          time constant [s]          (0.04)
    rmax_A_per_s   slew-rate limit [A/s]      (10.0)
    imax_A         current limit [A]          (1.6)
    Not RT-safe (construction).
    """

    tau_s: float = 0.04
    rmax_A_per_s: float = 10.0
    imax_A: float = 1.6

    def __post_init__(self) -> None:
        for name in ("tau_s", "rmax_A_per_s", "imax_A"):
            value = getattr(self, name)
            try:
                ok = math.isfinite(float(value)) and float(value) > 0.0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"DriverParams.{name} = {value!r} is out of range: allowed range is (0, inf), finite")


class CurrentDriver:
    """One current driver with its state I [A].

    Constructor NOT RT-safe (validates, compiles/loads the kernel). ``step`` and ``reset`` are
    RT-safe. ``step(Ic, dt)`` holds Ic over dt and returns the new current.
    """

    __slots__ = ("params", "_tau", "_rmax", "_imax", "_I")

    def __init__(self, params: DriverParams | None = None, I0_A: float = 0.0) -> None:
        self.params = params if params is not None else DriverParams()
        self._tau = float(self.params.tau_s)
        self._rmax = float(self.params.rmax_A_per_s)
        self._imax = float(self.params.imax_A)
        driver_step(0.0, 0.0, 0.0, self._tau, self._rmax, self._imax)  # warm-up compile
        self._I = 0.0
        self.reset(I0_A)

    @property
    def I_A(self) -> float:
        """Present coil current [A]."""
        return self._I

    def step(self, Ic_A: float, dt_s: float) -> float:
        """Advance by dt_s [s] (>= 0) with command Ic_A [A] held; returns the new current [A]. RT-safe."""
        if not dt_s >= 0.0:
            raise ValueError(f"dt_s = {dt_s!r} is out of range: allowed range is [0, inf)")
        self._I = driver_step(self._I, Ic_A, dt_s, self._tau, self._rmax, self._imax)
        return self._I

    def reset(self, I0_A: float = 0.0) -> None:
        """Set the current to I0_A [A], which must lie in [0, Imax]. RT-safe."""
        if not (0.0 <= I0_A <= self._imax):
            raise ValueError(f"I0_A = {I0_A!r} is out of range: allowed range is [0, {self._imax}]")
        self._I = float(I0_A)
