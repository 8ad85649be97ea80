"""The degraded modes of the service: what the two MRD drivers are commanded when the control law does
not command them (docs/interlocks.md "Degraded modes").

Per reason, one of two settings:

* the best passive setting, `service.passive_I1_A` / `passive_I2_A`: constant coil currents computed
  offline for the configuration by `hoistctl passive` (plant_sim/sim/passive_currents.py) to minimise
  J_eta_max. A constant current needs no measurement, no estimator and no timing, so it is the fallback
  of every loop, estimator, input and driver-tracking fault;
* the fail-safe current `service.failsafe_current_A` (0 A, de-energised) on both drivers where the
  passive setting is unsafe or meaningless (FAILSAFE_REASONS):
  - driver_fault: a driver reports a fault and goes fail-passive (0 A) itself; its partner alone at a
    passive current would make the damping one-sided, a differential force of its own;
  - bus_error: the drivers no longer hear the service and go fail-passive themselves; commanding the
    same 0 A keeps what the service says equal to what the drivers do;
  - config_integrity: the running configuration (the passive currents included) no longer matches its
    start-up hash, so the configured setting is not trusted;
  - shutdown: an orderly stop; the drivers time out to 0 A when the service has gone anyway.

Built once at start-up (not RT-safe); the service then indexes the table by reason code (RT-safe).
"""
from __future__ import annotations

import numpy as np

from io_adapters.states import Reason

#: reasons whose fallback is the fail-safe current on both drivers (the rest: the passive setting)
FAILSAFE_REASONS = (Reason.DRIVER_FAULT, Reason.BUS_ERROR, Reason.CONFIG_INTEGRITY, Reason.SHUTDOWN)

#: rows of the table: every CTRL_Interlock.Reason code the DBC signal can carry (8 bits)
N_CODES = 256


def fallback_table(cfg) -> np.ndarray:
    """(N_CODES, 2) coil currents [A] commanded per reason code when the law does not command the drivers:
    the passive setting (service.passive_I1_A, passive_I2_A) except FAILSAFE_REASONS (failsafe_current_A
    on both), each within [0, actuator.Imax] (an offline case that lowers Imax below the configured passive
    setting gets the nearest current the drivers can carry; a deployed configuration with passive currents
    above Imax is refused at start-up, controller/service/preflight.py). Not RT-safe."""
    sv = cfg["service"]
    Imax = cfg["actuator"]["Imax"]
    table = np.empty((N_CODES, 2))
    table[:, 0] = min(sv["passive_I1_A"], Imax)
    table[:, 1] = min(sv["passive_I2_A"], Imax)
    for r in FAILSAFE_REASONS:
        table[int(r)] = sv["failsafe_current_A"]
    return table


def mode_name(reason) -> str:
    """'fail-safe' or 'passive': the degraded mode of a reason (reports, the fault matrix). Not RT-safe."""
    return "fail-safe" if int(reason) in {int(r) for r in FAILSAFE_REASONS} else "passive"
