"""Configuration sections owned by the control law: the BLF and SMC gains and the observer's noise
model. Not RT-safe: validate once at start-up."""
from __future__ import annotations

from plant_sim.config.fields import Schema, number

LAW_SECTIONS = {
    "blf": {
        "c1": number("1/s", 0, 1e3, "BLF gain c1", lo_open=True),
        "c2": number("1/s", 0, 1e3, "BLF gain c2", lo_open=True),
        "kr": number("1/s^2", 0, 1e3, "robust gain kr"),
        "eps": number("1/s", 0, 10, "tanh boundary layer", lo_open=True),
    },
    "smc": {
        "lambda_s": number("1/s", 0, 1e3, "sliding-surface slope", lo_open=True),
        "k_s1": number("1/s", 0, 1e3, "SMC proportional gain"),
        "k_s2": number("1/s^2", 0, 1e3, "SMC switching gain"),
        "eps_s": number("1/s", 0, 10, "SMC boundary layer", lo_open=True),
    },
    "observer": {
        "q_acc": number("m^2/s^3", 0, 1e6, "modal-acceleration noise intensity", lo_open=True),
        "q_d": number("m^2/s", 0, 1e6, "head-sheave displacement random-walk intensity", lo_open=True),
        "q_db": number("N^2/s", 0, 1e16, "lower-end force random-walk intensity", lo_open=True),
        "q_F": number("N^2/s", 0, 1e16, "damper-force random-walk intensity", lo_open=True),
        "nsub": number("1", 1, 64, "RK4 sub-steps of the observer discretisation per control period", kind=int),
    },
}

LAW_SCHEMA = Schema(LAW_SECTIONS)
