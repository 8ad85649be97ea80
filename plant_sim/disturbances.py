"""Disturbance model (spec §10.1): few physically motivated channels, all linear in their amplitudes.

The paper uses d_i(t), db_i(t), dy(t) without specifying them. With identical ropes and springs nothing
else makes the two ropes respond differently, and because kp (1e4 N/m) is far softer than EA/l, the
dynamic tension difference is governed by the suspension:
dTd = kp (u2(l) - u1(l)) + (Fm1 - Fm2) + (db1 - db2). The channels below are the ones that can reach
kN-level dTd without absurd rope strains (see docs/disturbance-model.md):

1. Rope-length mismatch (differential effective winding radius, rope-diameter tolerance/creep) while the
   preload mechanisms are locked: the two ropes pay out different lengths, so the head-sheave end of
   rope i is displaced by d_i = +/- 0.5 * delta_L * s(t) (s = hoisted distance). Parameter delta_L [-].
2. Sheave/drum eccentricity excitation at the rope-path wavelength lambda_w (one drum or sheave
   circumference): d_i = +/- 0.5 * A_w * sin(2 pi s / lambda_w). Parameters A_w [m], lambda_w [m]
   (lambda_w fixed by geometry, not fitted).
3. Guide reaction to the eccentric conveyance under hoisting acceleration: the pitching moment
   ms * e * sddot is reacted partly by the guide rollers, whose contact friction feeds an antisymmetric
   axial force pair into the rope attachments, db_i = +/- 0.5 * kappa * ms * sddot. Parameter kappa [-].

Antisymmetric channels (rope 1 +, rope 2 -) leave the common mode untouched, so the response is a
linear combination of unit-amplitude responses; the calibration script exploits this.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

# packed layout of the disturbance parameter vector used by the numba kernels
D_DELTA_L = 0
D_A_W = 1
D_LAMBDA_W = 2
D_KAPPA = 3
D_MS = 4
N_DIST_PARAMS = 5


@dataclass(frozen=True)
class DisturbanceParams:
    """delta_L [-] rope-length mismatch per hoisted metre; A_w [m] sheave-excitation amplitude;
    lambda_w [m] its wavelength along the rope path; kappa [-] guide-reaction fraction of ms*sddot."""

    delta_L: float = 0.0
    A_w: float = 0.0
    lambda_w: float = 15.7
    kappa: float = 0.0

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
        if abs(self.kappa) > 1.0:
            raise ValueError(f"disturbance.kappa = {self.kappa}: allowed |kappa| <= 1")

    def as_array(self, ms: float) -> np.ndarray:
        p = np.zeros(N_DIST_PARAMS)
        p[D_DELTA_L] = self.delta_L
        p[D_A_W] = self.A_w
        p[D_LAMBDA_W] = self.lambda_w
        p[D_KAPPA] = self.kappa
        p[D_MS] = ms
        return p


@numba.njit(cache=True)
def disturbance_state(s, sd, sdd, dp, out):
    """Evaluate the disturbances at hoisted distance s [m], speed sd [m/s], acceleration sdd [m/s^2].

    Writes out[0:2] = d_i [m], out[2:4] = d_i_dot [m/s], out[4:6] = d_i_ddot [m/s^2],
    out[6:8] = db_i [N], out[8] = dy [N]. RT-safe (no allocation).
    """
    k = 2.0 * np.pi / dp[D_LAMBDA_W]
    half_dl = 0.5 * dp[D_DELTA_L]
    half_aw = 0.5 * dp[D_A_W]
    sn = np.sin(k * s)
    cs = np.cos(k * s)
    # d = dL/2 s + Aw/2 sin(k s) and its time derivatives along the profile
    d = half_dl * s + half_aw * sn
    dd = half_dl * sd + half_aw * k * cs * sd
    ddd = half_dl * sdd + half_aw * (k * cs * sdd - k * k * sn * sd * sd)
    # db1 = -db2 = kappa ms sddot / 2
    db = 0.5 * dp[D_KAPPA] * dp[D_MS] * sdd
    out[0] = d
    out[1] = -d
    out[2] = dd
    out[3] = -dd
    out[4] = ddd
    out[5] = -ddd
    out[6] = db
    out[7] = -db
    out[8] = 0.0
