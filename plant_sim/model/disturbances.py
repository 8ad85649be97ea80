"""Disturbance model (docs/method.md §10.1): few physically motivated channels, all linear in their amplitudes.

The paper uses d_i(t), db_i(t), dy(t) without specifying them. With identical ropes and springs nothing
else makes the two ropes respond differently, and because kp (1e4 N/m) is far softer than EA/l, the
dynamic tension difference is governed by the suspension:
dTd = kp (u2(l) - u1(l)) + (Fm1 - Fm2) + (db1 - db2). The channels below are the ones that can reach
kN-level dTd without absurd rope strains (see docs/disturbance-model.md):

Both rope channels are functions of the drum position, measured as the rope wound in since the
conveyance was at the bottom, w(t) = l0 - l(t) = w0 + d s(t) (w0 = l0 - l_start: 0 for a hoisting trip,
lift for a lowering trip; d = +1 up, -1 down; s >= 0 the distance travelled). The preload mechanisms are
locked at the start of each trip, so every channel is counted from its value at w0:

1. Rope-length mismatch (differential effective winding radius, rope-diameter tolerance/creep) while the
   preload mechanisms are locked: the two ropes are wound in (hoisting) or paid out (lowering) by
   different lengths, so the head-sheave end of rope i is displaced by
   d_i = +/- 0.5 * delta_L * (w - w0) = +/- 0.5 * delta_L * d s(t). Lowering reverses the sign of the
   creep: the rope that gained length while hoisting loses it while lowering. Parameter delta_L [-].
2. Sheave/drum eccentricity excitation at the rope-path wavelength lambda_w (one drum or sheave
   circumference), phase fixed by the drum angle: d_i = +/- 0.5 * A_w * (sin(2 pi w / lambda_w) -
   sin(2 pi w0 / lambda_w)). Parameters A_w [m], lambda_w [m] (lambda_w fixed by geometry, not fitted).
3. Guide-contact transients at the stage transitions: every jump Delta_k of the conveyance's upward
   acceleration d * sddot (jerk at t_k = 0, t1, t2, tf; hoisting +a_h, -a_h, -a_h, +a_h, lowering the
   opposite signs) makes the eccentric conveyance pitch against its guide rollers; the roller contact
   rings down and feeds an antisymmetric axial force pair into the rope attachments,
   db_i = +/- 0.5 * F_g(t), F_g = kappa * ms * sum_k Delta_k exp(-(t - t_k)/tau_g) sin(omega_g (t - t_k)).
   Parameters kappa [-] (fitted), omega_g [rad/s] and tau_g [s] (guide-roller contact dynamics, fixed).
   The contact amplitude differs between the switches (the guide alignment and roller preload vary along
   the shaft, and the jerk's sense relative to the load differs): the switch into constant speed (t1)
   carries kappa * kappa_rel_t1, the switches into deceleration and the stop (t2, tf) kappa * kappa_rel_t2.
   Both are 1 unless a fit says otherwise (docs/disturbance-model.md, "paper-fit-dT").
   The PLC's jerk-limited controlled stop (plant_sim/model/controlled_stop.py) changes the acceleration
   in two ramps instead of steps; the contact being linear, each ramp of Delta over T contributes
   (Delta / T) int_0^T h(tau - u) du, h the step's ring-down above.
For a hoisting trip (w0 = 0, d = +1) these are d_i = +/- 0.5 (delta_L s + A_w sin(2 pi s / lambda_w)),
bit for bit.

Antisymmetric channels (rope 1 +, rope 2 -) leave the common mode untouched, so the response is a
linear combination of unit-amplitude responses; the calibration script exploits this.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from plant_sim.model.controlled_stop import P_A_STOP, P_J_STOP, P_SDD_STOP, P_T_REST, P_T_STOP, ramp_ring_down
from plant_sim.model.profile import P_A_H, P_DIRECTION, P_L0, P_L_START

# packed layout of the disturbance parameter vector used by the numba kernels
D_DELTA_L = 0
D_A_W = 1
D_LAMBDA_W = 2
D_KAPPA = 3
D_MS = 4
D_OMEGA_G = 5
D_TAU_G = 6
D_KREL_T1 = 7
D_KREL_T2 = 8
N_DIST_PARAMS = 9


@dataclass(frozen=True)
class DisturbanceParams:
    """delta_L [-] rope-length mismatch per hoisted metre; A_w [m] sheave-excitation amplitude;
    lambda_w [m] its wavelength along the rope path; kappa [-] guide-transient force per ms * jump of the
    hoisting acceleration; omega_g [rad/s], tau_g [s] ring-down frequency and decay time of the transient;
    kappa_rel_t1, kappa_rel_t2 [-] the transient's amplitude at t1 and at t2, tf relative to t = 0."""

    delta_L: float = 0.0
    A_w: float = 0.0
    lambda_w: float = 15.7
    kappa: float = 0.0
    omega_g: float = 1.0
    tau_g: float = 5.0
    kappa_rel_t1: float = 1.0
    kappa_rel_t2: float = 1.0

    def __post_init__(self) -> None:
        for name in ("delta_L", "A_w", "kappa"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"disturbance.{name} = {value!r}: must be finite")
        if abs(self.delta_L) > 0.01:
            raise ValueError(f"disturbance.delta_L = {self.delta_L}: allowed |delta_L| <= 0.01 (1% length mismatch)")
        if abs(self.A_w) > 0.1:
            raise ValueError(f"disturbance.A_w = {self.A_w} m: allowed |A_w| <= 0.1 m")
        if not (self.lambda_w > 0.0 and np.isfinite(self.lambda_w)):
            raise ValueError(f"disturbance.lambda_w = {self.lambda_w} m: must be > 0")
        if abs(self.kappa) > 5.0:
            raise ValueError(f"disturbance.kappa = {self.kappa}: allowed |kappa| <= 5")
        if not (self.omega_g > 0.0 and np.isfinite(self.omega_g)):
            raise ValueError(f"disturbance.omega_g = {self.omega_g} rad/s: must be > 0")
        if not (self.tau_g > 0.0 and np.isfinite(self.tau_g)):
            raise ValueError(f"disturbance.tau_g = {self.tau_g} s: must be > 0")
        for name in ("kappa_rel_t1", "kappa_rel_t2"):
            value = getattr(self, name)
            if not (np.isfinite(value) and abs(value) <= 20.0):
                raise ValueError(f"disturbance.{name} = {value!r}: allowed |{name}| <= 20")

    def as_array(self, ms: float) -> np.ndarray:
        p = np.zeros(N_DIST_PARAMS)
        p[D_DELTA_L] = self.delta_L
        p[D_A_W] = self.A_w
        p[D_LAMBDA_W] = self.lambda_w
        p[D_KAPPA] = self.kappa
        p[D_MS] = ms
        p[D_OMEGA_G] = self.omega_g
        p[D_TAU_G] = self.tau_g
        p[D_KREL_T1] = self.kappa_rel_t1
        p[D_KREL_T2] = self.kappa_rel_t2
        return p


@numba.njit(cache=True)
def disturbance_state(t, s, sd, sdd, prof, dp, out):
    """Evaluate the disturbances at time t [s], distance travelled s [m], speed sd [m/s], acceleration
    sdd [m/s^2] of the profile prof (profile.HoistingProfile.as_array(): direction and l_start decide
    the drum position w = w0 + direction s, see the module docstring).

    Writes out[0:2] = d_i [m], out[2:4] = d_i_dot [m/s], out[4:6] = d_i_ddot [m/s^2],
    out[6:8] = db_i [N], out[8] = dy [N]. RT-safe (no allocation).
    """
    k = 2.0 * np.pi / dp[D_LAMBDA_W]
    half_dl = 0.5 * dp[D_DELTA_L]
    half_aw = 0.5 * dp[D_A_W]
    direction = prof[P_DIRECTION]
    # drum position w = w0 + direction s (rope wound in since the bottom), its rates along the profile
    w0 = prof[P_L0] - prof[P_L_START]
    w = w0 + direction * s
    wd = direction * sd
    wdd = direction * sdd
    sn = np.sin(k * w)
    cs = np.cos(k * w)
    # d = dL/2 (w - w0) + Aw/2 (sin(k w) - sin(k w0)) and its time derivatives
    d = half_dl * (w - w0) + half_aw * (sn - np.sin(k * w0))
    dd = half_dl * wd + half_aw * k * cs * wd
    ddd = half_dl * wdd + half_aw * (k * cs * wdd - k * k * sn * wd * wd)
    # F_g = kappa ms sum_k r_k Delta_k exp(-(t - t_k)/tau_g) sin(omega_g (t - t_k)); db1 = -db2 = F_g / 2,
    # Delta_k the jumps of the upward acceleration direction * sddot; r_0 = 1, r_1 = kappa_rel_t1,
    # r_2 = r_3 = kappa_rel_t2
    a_h = direction * prof[P_A_H]
    # a jerk-limited controlled stop replaces the step switches at and after its onset by its two ramps
    t_stop = np.inf
    if prof.shape[0] > P_T_REST and not np.isinf(prof[P_J_STOP]):
        t_stop = prof[P_T_STOP]
    Fg = 0.0
    for k in range(4):
        tk = 0.0 if k == 0 else prof[P_A_H + 1 + k]
        if t > tk and not (k > 0 and tk >= t_stop):
            jump = a_h if (k == 0 or k == 3) else -a_h
            if k == 1:
                jump *= dp[D_KREL_T1]
            elif k >= 2:
                jump *= dp[D_KREL_T2]
            tau = t - tk
            Fg += jump * np.exp(-tau / dp[D_TAU_G]) * np.sin(dp[D_OMEGA_G] * tau)
    if t > t_stop:
        # the stop's ramps of the upward acceleration: a0 -> -a_p over T1 (the part a0 > 0 leaving the
        # acceleration weighs as the switch t1, the rest as t2), -a_p -> 0 over T3 ending at rest (as tf)
        a0, a_p, j = prof[P_SDD_STOP], prof[P_A_STOP], prof[P_J_STOP]
        T1 = (a0 + a_p) / j
        T3 = a_p / j
        up_on = -direction * (max(a0, 0.0) * dp[D_KREL_T1] + (a_p + min(a0, 0.0)) * dp[D_KREL_T2])
        up_end = direction * a_p * dp[D_KREL_T2]
        Fg += up_on * ramp_ring_down(t - t_stop, T1, dp[D_OMEGA_G], dp[D_TAU_G])
        Fg += up_end * ramp_ring_down(t - (prof[P_T_REST] - T3), T3, dp[D_OMEGA_G], dp[D_TAU_G])
    db = 0.5 * dp[D_KAPPA] * dp[D_MS] * Fg
    out[0] = d
    out[1] = -d
    out[2] = dd
    out[3] = -dd
    out[4] = ddd
    out[5] = -ddd
    out[6] = db
    out[7] = -db
    out[8] = 0.0
