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
Not RT-safe: ``derive``; RT-safe: ``alpha_for``, ``EtaFilter.update``, ``restart``, ``follow_load``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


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


class EtaFilter:
    """The first-order low-pass of the measured eta (``value``); restarts from the next sample after
    ``restart`` or a NaN. RT-safe."""

    __slots__ = ("alpha", "value", "_init", "sigma_T", "reserve", "k", "period_s")

    def __init__(self, alpha: float, sigma_T: float = 0.0, reserve: float = 1.0, k: float = 1.0,
                 period_s: float = 1.0) -> None:
        self.alpha = float(alpha)
        self.value = 0.0
        self._init = True
        self.sigma_T, self.reserve, self.k, self.period_s = float(sigma_T), float(reserve), float(k), float(period_s)

    @classmethod
    def from_design(cls, d: EtaFilterDesign, reserve: float, k: float, period_s: float) -> "EtaFilter":
        """The filter of a design, able to re-derive itself at another load (``follow_load``). Not RT-safe."""
        return cls(d.alpha, d.sigma_T, reserve, k, period_s)

    def follow_load(self, D_min: float) -> float:
        """Re-derive alpha for the smallest total load D_min [N] of the coming trip; returns the ramp lag
        tau = h (1 - alpha) / alpha [s] for the interlock's prediction horizon. RT-safe."""
        self.alpha = alpha_for(self.sigma_T, D_min, self.reserve, self.k)
        return self.period_s * (1.0 - self.alpha) / self.alpha

    def restart(self) -> None:
        self._init = True

    def update(self, eta: float) -> float:
        if self._init or not eta == eta:
            self.value = eta
            self._init = not eta == eta
        else:
            # y_k = y_(k-1) + alpha (x_k - y_(k-1))
            self.value += (eta - self.value) * self.alpha
        return self.value
