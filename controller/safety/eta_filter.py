"""The low-pass on the measured imbalance eta that the interlock judges, derived from the load-cell noise
and the control rate (docs/interlocks.md "The eta filter, derived").

Noise of the measured eta = (T1 - T2) / (T1 + T2) for independent load-cell noise sigma_T on each rope,
at the smallest total load of a loaded trip D_min = ms (g - a_h) (decelerating):

    sigma_eta = sqrt(2) * sigma_T / D_min            (d eta ~ (dT1 - dT2) / D for |eta| << 1)

A first-order discrete low-pass y_k = y_(k-1) + alpha (x_k - y_(k-1)) at the control period h reduces
white noise to

    sigma_f^2 = sigma_eta^2 * alpha / (2 - alpha)

The interlock must not TRIP while the true |eta| stays below eta_max - eta_reserve: the filtered noise,
eta_noise_k standard deviations of it, must fit in the reserve, k sigma_f <= reserve, so

    rho = (reserve / (k sigma_eta))^2,   alpha = min(1, 2 rho / (1 + rho))

(the largest alpha, i.e. the fastest filter, that keeps the noise inside the reserve). sigma_T is the
load cells' noise spec ``sensors.load_cell_noise_fs * sensors.load_cell_fs``. The filter's lag on a
ramp is tau = h (1 - alpha) / alpha: the predicted-breach channel adds it to its horizon
(controller/safety/interlock.py), so the prediction is not late by it.
The noise grows as the load falls (sigma_eta ~ 1 / D): the service re-derives alpha at rest from the
measured load of the coming trip, D_min = W_rest (1 - a_h / g) (``alpha_for``, ``EtaFilter.follow_load``),
so an empty conveyance gets the slower filter its noisier eta needs and the interlock's prediction
horizon the matching lag (``Interlock.set_lag``). The configured design (``derive``, at ``conveyance.ms``)
holds until the first measurement at rest.
The filter's state is one float64 vector (controller/safety/arena.py); the service's update kernel runs
``filter_update`` and ``filter_follow_load`` on it in place, ``EtaFilter``'s methods are the same kernels.
Not RT-safe: ``derive``; RT-safe: ``alpha_for``, ``EtaFilter.update``, ``restart``, ``follow_load``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from controller.safety.arena import float_field, set_vectors


@dataclass(frozen=True)
class EtaFilterDesign:
    """sigma_T [N], D_min [N], sigma_eta [1], alpha [1], tau [s] (ramp lag), sigma_f [1] filtered noise."""

    sigma_T: float
    D_min: float
    sigma_eta: float
    alpha: float
    tau: float
    sigma_f: float

    def as_dict(self) -> dict:
        return {"sigma_T_N": self.sigma_T, "D_min_N": self.D_min, "sigma_eta": self.sigma_eta,
                "alpha": self.alpha, "tau_s": self.tau, "sigma_f": self.sigma_f}


def design(sigma_T: float, D_min: float, reserve: float, k: float, period_s: float) -> EtaFilterDesign:
    """The filter for load-cell noise sigma_T [N] at total load D_min [N], reserve [1], k [1] sigmas,
    control period period_s [s]. Not RT-safe."""
    if not (D_min > 0 and reserve > 0 and k > 0 and period_s > 0 and sigma_T >= 0):
        raise ValueError(f"eta filter: D_min = {D_min!r} N, reserve = {reserve!r}, k = {k!r}, period = "
                         f"{period_s!r} s must be > 0 and sigma_T = {sigma_T!r} N >= 0")
    # sigma_eta = sqrt(2) sigma_T / D_min
    sigma_eta = math.sqrt(2.0) * sigma_T / D_min
    if sigma_eta == 0.0:
        alpha = 1.0
    else:
        # rho = (reserve / (k sigma_eta))^2, alpha = 2 rho / (1 + rho)
        rho = (reserve / (k * sigma_eta)) ** 2
        alpha = min(1.0, 2.0 * rho / (1.0 + rho))
    # sigma_f = sigma_eta sqrt(alpha / (2 - alpha)); tau = h (1 - alpha) / alpha
    sigma_f = sigma_eta * math.sqrt(alpha / (2.0 - alpha))
    tau = period_s * (1.0 - alpha) / alpha
    return EtaFilterDesign(sigma_T, D_min, sigma_eta, alpha, tau, sigma_f)


def alpha_for(sigma_T: float, D_min: float, reserve: float, k: float) -> float:
    """alpha of ``design`` without the record (same equations): the fastest first-order low-pass whose
    k-sigma filtered noise fits in the reserve at total load D_min [N]; 1 without noise or load. RT-safe."""
    if not (D_min > 0.0) or sigma_T <= 0.0:
        return 1.0
    # sigma_eta = sqrt(2) sigma_T / D_min; rho = (reserve / (k sigma_eta))^2; alpha = 2 rho / (1 + rho)
    sigma_eta = math.sqrt(2.0) * sigma_T / D_min
    rho = (reserve / (k * sigma_eta)) ** 2
    return min(1.0, 2.0 * rho / (1.0 + rho))


def derive(cfg, period_s: float) -> EtaFilterDesign:
    """The filter of a configuration ([sensors], [conveyance], [environment], [profile], [interlock])
    at the control period period_s [s]. Not RT-safe."""
    se, il = cfg["sensors"], cfg["interlock"]
    sigma_T = se["load_cell_noise_fs"] * se["load_cell_fs"]
    # D_min = ms (g - a_h): the smallest total load of a loaded trip (decelerating)
    D_min = cfg["conveyance"]["ms"] * (cfg["environment"]["g"] - cfg["profile"]["a_h"])
    return design(sigma_T, D_min, il["eta_reserve"], il["eta_noise_k"], period_s)


# the filter's state vector
(EF_ALPHA, EF_VALUE, EF_INIT, EF_SIGMA_T, EF_RESERVE, EF_K, EF_PERIOD, EF_TWO) = range(8)
EF_SIZE = 8


@numba.njit(cache=True)
def alpha_kernel(F, D_min):
    """``alpha_for`` on the filter's constants in F at total load D_min [N]. The square is pow(x, F[EF_TWO])
    with the exponent 2 read from the vector: the compiler then calls the C library's pow as Python's
    ``x ** 2`` does (a literal 2 becomes x * x, which differs in the last bit for about 1 value in 2500).
    RT-safe."""
    sigma_T = F[EF_SIGMA_T]
    if not (D_min > 0.0) or sigma_T <= 0.0:
        return 1.0
    # sigma_eta = sqrt(2) sigma_T / D_min; rho = (reserve / (k sigma_eta))^2; alpha = 2 rho / (1 + rho)
    sigma_eta = math.sqrt(2.0) * sigma_T / D_min
    rho = (F[EF_RESERVE] / (F[EF_K] * sigma_eta)) ** F[EF_TWO]
    a = 2.0 * rho / (1.0 + rho)
    return a if a < 1.0 else 1.0


@numba.njit(cache=True)
def filter_follow_load(F, D_min):
    """``EtaFilter.follow_load`` on the state vector F. RT-safe."""
    a = alpha_kernel(F, D_min)
    F[EF_ALPHA] = a
    # tau = h (1 - alpha) / alpha
    return F[EF_PERIOD] * (1.0 - a) / a


@numba.njit(cache=True)
def filter_update(F, eta):
    """``EtaFilter.update`` on the state vector F. RT-safe."""
    if F[EF_INIT] != 0.0 or not eta == eta:
        F[EF_VALUE] = eta
        F[EF_INIT] = 0.0 if eta == eta else 1.0
    else:
        # y_k = y_(k-1) + alpha (x_k - y_(k-1))
        F[EF_VALUE] += (eta - F[EF_VALUE]) * F[EF_ALPHA]
    return F[EF_VALUE]


class EtaFilter:
    """The first-order low-pass of the measured eta (``value``); restarts from the next sample after
    ``restart`` or a NaN. RT-safe."""

    __slots__ = ("_F", "_Fm")

    alpha = float_field(EF_ALPHA)
    value = float_field(EF_VALUE)
    sigma_T = float_field(EF_SIGMA_T)
    reserve = float_field(EF_RESERVE)
    k = float_field(EF_K)
    period_s = float_field(EF_PERIOD)
    _init = property(lambda self: bool(self._F[EF_INIT]), doc="the next sample restarts the filter")

    def __init__(self, alpha: float, sigma_T: float = 0.0, reserve: float = 1.0, k: float = 1.0,
                 period_s: float = 1.0) -> None:
        set_vectors(self, np.array([alpha, 0.0, 1.0, sigma_T, reserve, k, period_s, 2.0], dtype=np.float64))

    def _state(self):
        return (self._F,)

    def _bind(self, views) -> None:
        set_vectors(self, *views)

    @classmethod
    def from_design(cls, d: EtaFilterDesign, reserve: float, k: float, period_s: float) -> "EtaFilter":
        """The filter of a design, able to re-derive itself at another load (``follow_load``). Not RT-safe."""
        return cls(d.alpha, d.sigma_T, reserve, k, period_s)

    def follow_load(self, D_min: float) -> float:
        """Re-derive alpha for the smallest total load D_min [N] of the coming trip; returns the ramp lag
        tau = h (1 - alpha) / alpha [s] for the interlock's prediction horizon. RT-safe."""
        return filter_follow_load(self._F, D_min)

    def restart(self) -> None:
        self._F[EF_INIT] = 1.0

    def update(self, eta: float) -> float:
        return filter_update(self._F, eta)
