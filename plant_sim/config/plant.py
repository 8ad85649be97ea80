"""Configuration sections owned by the plant: the hoist's physical parameters, the hoisting profile, the
simulation model, the actuator and MRD, the optimised-passive search, the sensors and the disturbance
channels, with the cross-field physics checks (|e| < a, a reachable v_max, an RK4 step the stiffest
mode allows, ...). Physically impossible combinations are rejected here, before any simulation starts.
Not RT-safe: validate once at start-up.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from plant_sim.config.fields import INF, ConfigError, Schema, flag, integer, number, per_rope, positive, rope_pair, text

#: RK4 stability limit on the imaginary axis is 2.83; we require omega_max * dt below this margin.
RK4_OMEGA_DT_LIMIT = 2.0

PLANT_SECTIONS = {
    "rope": {
        "EA": per_rope(positive("N", INF, "axial stiffness: one value (both ropes) or [rope 1, rope 2]")),
        "rho": positive("kg/m", INF, "rope mass per unit length"),
        "l0": positive("m", 1e4, "longest vertical rope length (conveyance at the bottom of the shaft)"),
        "lc": positive("m", 1e3, "catenary length, drum to head sheave (augmented reference model only)"),
        "EA_mismatch": number("1", -0.5, 0.5, "relative axial-stiffness difference on top of EA: EA_1,2 = EA[1,2] (1 +/- m/2)"),
    },
    "suspension": {
        "kp1": positive("N/m", INF, "suspension spring stiffness, rope 1"),
        "kp2": positive("N/m", INF, "suspension spring stiffness, rope 2"),
    },
    "conveyance": {
        "ms": positive("kg", 1e6, "suspended mass of the trip: conveyance + payload (payload = ms - mass_kg)"),
        "mass_kg": positive("kg", 1e6, "mass of the empty conveyance (without payload)"),
        "payload_rated_kg": positive("kg", 1e6, "rated payload; the rated suspended mass is mass_kg + payload_rated_kg"),
        "a": positive("m", 100, "half spacing of the suspension points"),
        "e": number("m", -100, 100, "signed eccentricity of the centre of gravity (+ toward rope 1)"),
    },
    "environment": {"g": positive("m/s^2", 20, "gravitational acceleration")},
    "safety": {"eta_max": positive("1", 1, "allowed tension-imbalance ratio")},
    "profile": {
        "a_h": positive("m/s^2", 5, "hoisting acceleration magnitude"),
        "v_max": positive("m/s", 30, "maximum hoisting speed"),
        "lift": positive("m", 1e4, "trip distance (rope.l0 -> l0 - lift hoisting up, back lowering)"),
        "direction": text("trip direction: up (hoisting, the vertical rope shortens from rope.l0) or down "
                          "(lowering, it lengthens to rope.l0)", ("up", "down")),
        "stop_decel": positive("m/s^2", 5, "deceleration of the PLC's controlled stop on a trip signal "
                               "(heartbeat withdrawn; plant_sim/hil/can_node.py); a trip planned with a "
                               "larger a_h stops at that a_h, so a stop never overruns the trip's own deceleration"),
        "stop_jerk": positive("m/s^3", 100, "jerk limit of the PLC's controlled stop: the deceleration is "
                              "ramped in and out at this rate (plant_sim/model/controlled_stop.py)"),
    },
    "model": {
        "N": integer(1, 32, "Galerkin modes per rope"),
        "N_reference": integer(1, 32, "modes of the reference model for convergence checks"),
        "N_augmented": integer(1, 64, "modes of the rope + catenary augmented reference model"),
        "dt": positive("s", 0.01, "fixed RK4 step"),
        "record_every": integer(1, 1_000_000, "record one sample every this many steps"),
    },
    "actuator": {
        "tau1": positive("s", 10, "current-driver time constant, damper 1"),
        "tau2": positive("s", 10, "current-driver time constant, damper 2"),
        "r1max": positive("A/s", 1e4, "current slew limit, driver 1"),
        "r2max": positive("A/s", 1e4, "current slew limit, driver 2"),
        "Imax": positive("A", 10, "maximum coil current"),
        "driver_watchdog_s": positive("s", 10, "the current drivers' setpoint watchdog: a driver holds its last setpoint "
                                      "this long without a fresh one, then commands 0 A and reports a setpoint timeout"),
        "wc": number("N/A", 0, 1e9, "allocation weight on the common-mode force"),
        "wu": positive("N/A", 1e9, "allocation weight on the individual forces"),
        "eps_p": number("W", 0, 1e3, "dissipativity power tolerance"),
    },
    "mrd": {
        "dm0": per_rope(number("N", 0, 1e6, "SEHTFM yield-force amplitude, constant term")),
        "dm1": per_rope(number("N/A", -1e6, 1e6, "SEHTFM yield-force amplitude, linear term")),
        "dm2": per_rope(number("N/A^2", -1e6, 1e6, "SEHTFM yield-force amplitude, quadratic term")),
        "am0": per_rope(number("1", -10, 10, "SEHTFM tanh-slope exponent of V")),
        "am1": per_rope(positive("s/mm", 1e3, "SEHTFM tanh-slope coefficient")),
        "bme": per_rope(number("1", -10, 10, "SEHTFM displacement-sign offset inside tanh")),
        "cm0": per_rope(number("N*s/mm", 0, 1e6, "SEHTFM viscous coefficient")),
        "cm1": per_rope(number("1/A", -100, 100, "SEHTFM viscous current coefficient, linear")),
        "cm2": per_rope(number("1/A^2", -100, 100, "SEHTFM viscous current coefficient, quadratic")),
        "cm3": per_rope(number("1", -10, 10, "SEHTFM viscous exponent of V")),
        "cm4": per_rope(number("N*s/mm", 0, 1e6, "SEHTFM amplitude-dependent viscous coefficient")),
        "fm0": per_rope(number("N", -1e5, 1e5, "SEHTFM force offset")),
        "x0": positive("m", 1, "sgn(x) smoothing length"),
        "v_floor": positive("mm/s", 1e4, "floor of the excitation-amplitude estimate"),
        "tau_v": positive("s", 1e3, "decay time of the excitation-amplitude envelope"),
    },
    "opd": {
        "cp": number("N*s/m", 0, 1e7, "viscous damping of each OPD damper"),
        "cp_max": positive("N*s/m", 1e7, "upper end of the OPD search"),
        "cp_step": positive("N*s/m", 1e6, "resolution of the OPD search"),
    },
    "sensors": {
        "load_cell_fs": positive("N", 1e8, "load-cell full scale"),
        "load_cell_noise_fs": number("1", 0, 1, "load-cell noise std as a fraction of full scale"),
        "disp_noise": number("m", 0, 1, "displacement-sensor noise std"),
        "current_noise": number("A", 0, 1, "coil-current measurement noise std"),
        "delay_in": number("s", 0, 1, "measurement delay (simulated I/O)"),
        "delay_out": number("s", 0, 1, "command delay (simulated I/O)"),
        "seed": integer(0, 2 ** 31 - 1, "seed of the simulated measurement noise"),
        "plant_noise": flag("the CAN-attached simulated plant adds the noise above to the frames it sends "
                          "(demo, HIL); off: exact values (quantised by the DBC only)"),
    },
    "disturbance": {
        "delta_L": number("1", -0.01, 0.01, "rope-length mismatch per hoisted metre"),
        "A_w": number("m", -0.1, 0.1, "sheave/drum eccentricity excitation amplitude"),
        "lambda_w": positive("m", 1e3, "wavelength of the sheave/drum excitation along the rope"),
        "kappa": number("1", -5, 5, "guide-transient force per ms * jump of the hoisting acceleration"),
        "omega_g": positive("rad/s", 1e3, "ring-down frequency of the guide-contact transient"),
        "tau_g": positive("s", 1e3, "decay time of the guide-contact transient"),
        "kappa_rel_t1": number("1", -20, 20, "guide-transient amplitude at the switch into constant speed, relative to the start's"),
        "kappa_rel_t2": number("1", -20, 20, "guide-transient amplitude at the switches into deceleration and the stop, relative to the start's"),
    },
}


def rope_EA(rope: Mapping[str, Any]) -> tuple[float, float]:
    """Axial stiffness (EA_1, EA_2) [N] of the two ropes from the [rope] section: the per-rope EA with the
    relative mismatch on top, EA_i = EA[i] (1 +/- EA_mismatch / 2)."""
    EA1, EA2 = rope_pair(rope["EA"])
    m = rope["EA_mismatch"]
    return EA1 * (1 + m / 2), EA2 * (1 - m / 2)


def highest_modal_frequency(N: int, EA: float, rho: float, l_min: float) -> float:
    """Upper estimate of the highest modal frequency [rad/s] of an N-mode rope at its shortest length
    (the fixed-free rope frequency (N - 1/2) pi c / l; the soft suspension raises it negligibly)."""
    return (N - 0.5) * math.pi * math.sqrt(EA / rho) / l_min * 1.01


def check_dt(dt: float, N: int, EA: float, rho: float, l_min: float, name: str = "dt") -> None:
    """Reject a step too large for the stiffest mode (omega_max * dt > RK4_OMEGA_DT_LIMIT)."""
    w = highest_modal_frequency(N, EA, rho, l_min)
    if w * dt > RK4_OMEGA_DT_LIMIT:
        raise ConfigError(
            f"{name} = {dt:g} s too large for the highest modal frequency {w:.4g} rad/s at l = {l_min:g} m with "
            f"N = {N}: omega*dt = {w * dt:.3g} > {RK4_OMEGA_DT_LIMIT} (RK4); allowed dt <= {RK4_OMEGA_DT_LIMIT / w:.3g} s")


def check_plant_physics(v: Mapping[str, Mapping[str, Any]]) -> None:
    a, e = v["conveyance"]["a"], v["conveyance"]["e"]
    if abs(e) >= a:
        raise ConfigError(f"conveyance.e = {e} m: |e| must be < conveyance.a = {a} m (Eq. 5)")
    eta_max = v["safety"]["eta_max"]
    if abs(e / a) >= eta_max:
        raise ConfigError(f"conveyance.e = {e} m gives |eta_s| = |e/a| = {abs(e / a):.4g} >= safety.eta_max = "
                          f"{eta_max}: no residual margin kb (Eq. 10); allowed |e| < {eta_max * a:g} m")
    c = v["conveyance"]
    if not c["mass_kg"] <= c["ms"] <= c["mass_kg"] + c["payload_rated_kg"]:
        raise ConfigError(f"conveyance.ms = {c['ms']:g} kg (conveyance + payload) must lie in [conveyance.mass_kg, "
                          f"conveyance.mass_kg + conveyance.payload_rated_kg] = [{c['mass_kg']:g}, "
                          f"{c['mass_kg'] + c['payload_rated_kg']:g}] kg (payload 0 .. rated)")
    l0, lift = v["rope"]["l0"], v["profile"]["lift"]
    if lift >= l0:
        raise ConfigError(f"profile.lift = {lift} m must be < rope.l0 = {l0} m")
    a_h, v_max = v["profile"]["a_h"], v["profile"]["v_max"]
    if v_max * v_max / a_h > lift:
        raise ConfigError(f"profile.v_max = {v_max} m/s is not reachable with profile.a_h = {a_h} m/s^2 within "
                          f"profile.lift = {lift} m: allowed v_max <= sqrt(lift * a_h) = {math.sqrt(lift * a_h):.4g} m/s")
    if v["opd"]["cp"] > v["opd"]["cp_max"]:
        raise ConfigError(f"opd.cp = {v['opd']['cp']} must be <= opd.cp_max = {v['opd']['cp_max']}")
    N = max(v["model"]["N"], v["model"]["N_reference"])
    check_dt(v["model"]["dt"], N, max(rope_EA(v["rope"])),
             v["rope"]["rho"], l0 - lift, name="model.dt")


PLANT_SCHEMA = Schema(PLANT_SECTIONS, (check_plant_physics,))
