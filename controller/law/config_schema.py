"""Configuration sections owned by the control law: the BLF and SMC gains and the observer's noise
model. Not RT-safe: validate once at start-up."""
from __future__ import annotations

from plant_sim.config.fields import Schema, integer, number, positive

LAW_SECTIONS = {
    "blf": {
        "c1": positive("1/s", 1e3, "BLF gain c1"),
        "c2": positive("1/s", 1e3, "BLF gain c2"),
        "kr": number("1/s^2", 0, 1e3, "robust gain kr"),
        "eps": positive("1/s", 10, "tanh boundary layer"),
    },
    "smc": {
        "lambda_s": positive("1/s", 1e3, "sliding-surface slope"),
        "k_s1": number("1/s", 0, 1e3, "SMC proportional gain"),
        "k_s2": number("1/s^2", 0, 1e3, "SMC switching gain"),
        "eps_s": positive("1/s", 10, "SMC boundary layer"),
    },
    "observer": {
        "q_acc": positive("m^2/s^3", 1e6, "modal-acceleration noise intensity"),
        "q_d": positive("m^2/s", 1e6, "head-sheave displacement random-walk intensity"),
        "q_db": positive("N^2/s", 1e16, "lower-end force random-walk intensity"),
        "q_F": positive("N^2/s", 1e16, "damper-force random-walk intensity"),
        "nsub": integer(1, 64, "RK4 sub-steps of the observer discretisation per control period"),
    },
}

LAW_SCHEMA = Schema(LAW_SECTIONS)
