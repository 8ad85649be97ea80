"""Current-driver prediction and realised force errors (docs/method.md §4.5, Eq. 34-37).

Driver model (Eq. 34), evaluated exactly for a command held over one control period by
plant_sim.model.driver.driver_step::

    I_dot = sat_[-r_max, r_max]( ( sat_[0, Imax](Ic*) - I ) / tau )                  (Eq. 34)

The controller runs a copy of this model to predict the current each MRD actually carries, hence the
realised force Fm_i = f_MRD(xm_i, xm_i_dot, I_i) and the realised force errors::

    e_Fi = Fm_i - Fm_i*                    (Eq. 35-36, i = 1, 2)
    e_Fr = e_F1 - e_F2                     (Eq. 37)

so that Fd = Fm1 - Fm2 = Fd_nom + e_Fa + e_Fr (Eq. 52).

Guards (the RT path never raises; docs/actuator-layer.md, "Decisions"):

* Imax NaN, <= 0 or +inf -> 0 A (controller.law.attainable.sanitize_imax).
* I_pred NaN -> 0 A; I_pred is clipped to [0, Imax] (the prediction state is kept admissible).
* I_cmd NaN -> 0 A, +-inf saturate (as driver_step).
* dt NaN or <= 0, or rmax NaN or <= 0 -> no change (the clipped I_pred is returned).
* tau NaN or <= 0 -> 0 s: pure rate limiter, evaluated here (driver_step divides by tau); tau = +inf
  -> no change; rmax = +inf -> pure lag.
* A non-finite driver_step result (not reachable after the guards) -> the clipped I_pred.
* realised_force_error: an error with a non-finite operand (NaN/inf force) is reported as 0 N,
  overflow of finite operands saturates to the finite float64 range; forces must be checked for finiteness upstream (the
  inverse and the attainable set flag non-finite states).

Units: A, A/s, s, N. RT-safe once compiled (``@numba.njit(cache=True)``, no allocation).
"""

from __future__ import annotations

import numba

from controller.law.attainable import sanitize_imax
from controller.law.projection import DBL_MAX, clip, sat_finite
from plant_sim.model.driver import driver_step

__all__ = ["predict_current", "realised_force_error"]


@numba.njit(cache=True)
def predict_current(I_pred, I_cmd, dt, tau, rmax, Imax):
    """Predicted coil current after one period with I_cmd held, exact Eq. 34 solution. RT-safe.

    I_pred  predicted current at the start of the period [A]
    I_cmd   current command Ic* [A] (clipped to [0, Imax]; NaN -> 0)
    dt      period [s] (control period 2e-4 s)
    tau     driver time constant [s] (0.04)
    rmax    slew-rate limit [A/s] (10)
    Imax    current limit [A] (1.6)
    Returns I_next [A] in [0, Imax], with |I_next - I_pred| <= rmax dt (I_pred after clipping).
    """
    Im = sanitize_imax(Imax)
    I0 = I_pred if I_pred == I_pred else 0.0
    I0 = clip(I0, 0.0, Im)
    if not (dt > 0.0) or not (rmax > 0.0):
        return I0
    if tau > DBL_MAX:
        return I0  # infinite time constant: the current does not move
    if tau > 0.0:
        # Eq. 34, exact held-command solution over dt
        I_next = driver_step(I0, I_cmd, dt, tau, rmax, Im)
    else:
        # tau = 0 (or NaN / negative, treated as 0): Eq. 34 degenerates to a pure rate limiter,
        # I moves toward u = sat_[0, Imax](Ic*) at rmax (driver_step would divide by tau)
        u = I_cmd if I_cmd == I_cmd else 0.0
        u = clip(u, 0.0, Im)
        step = rmax * dt
        I_next = I0 + clip(u - I0, -step, step)
    if not (I_next - I_next == 0.0):
        return I0
    return clip(I_next, 0.0, Im)


@numba.njit(cache=True)
def realised_force_error(F1_real, F2_real, F1_star, F2_star):
    """Realised force errors, Eq. 35-37. RT-safe.

    F1_real, F2_real  realised MRD forces Fm_i = f_MRD at the (predicted) applied current [N]
    F1_star, F2_star  allocated force targets Fm_i* (Eq. 33) [N]
    Returns (e_F1, e_F2, e_Fr) [N]: e_Fi = Fm_i - Fm_i*, e_Fr = e_F1 - e_F2; an error with a
    non-finite operand -> 0 N, overflow saturated to the finite range.
    """
    # Eq. 35-36: e_Fi = Fm_i - Fm_i*
    e_F1 = 0.0
    if (F1_real - F1_real == 0.0) and (F1_star - F1_star == 0.0):
        e_F1 = sat_finite(F1_real - F1_star)
    e_F2 = 0.0
    if (F2_real - F2_real == 0.0) and (F2_star - F2_star == 0.0):
        e_F2 = sat_finite(F2_real - F2_star)
    # Eq. 37: e_Fr = e_F1 - e_F2
    e_Fr = sat_finite(e_F1 - e_F2)
    return e_F1, e_F2, e_Fr
