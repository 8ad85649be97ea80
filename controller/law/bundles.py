"""The named bundles the compiled kernels take instead of long positional argument lists: plain
`collections.namedtuple`s, which numba compiles to structs (field access is free; building one in
compiled code allocates nothing). Construct them from arrays the caller owns. Not RT-safe to build in
Python; RT-safe to pass.
"""
from __future__ import annotations

from collections import namedtuple

#: The plant model's Galerkin constants (from `plant_sim.sim.engine.Plant` and its basis): pp the
#: parameter vector (galerkin.P_*), G and H the Galerkin matrices, K0, P, R the Galerkin vectors, phi1
#: the shape functions at the rope end.
GalerkinModel = namedtuple("GalerkinModel", ("pp", "G", "H", "K0", "P", "R", "phi1"))

#: The Kalman filter's arrays (n_o observer states, nz = 4 measurements, one input u = [1]):
#: x (n_o) the estimate and P (n_o, n_o) its covariance, updated in place; z (nz) the measurement;
#: u (1) the input; A (n_o, n_o), Bu (n_o, 1) the continuous model and Phi, Gam its discretisation
#: (work, rebuilt every step); Hm (nz, n_o) the measurement matrix; Q (n_o, n_o) the process noise of
#: one interval and Rm (nz, nz) the measurement noise; W1, W2 (n_o, n_o) and Sc (n_o, SCRATCH_COLS)
#: work arrays.
KalmanArrays = namedtuple("KalmanArrays", ("x", "P", "z", "u", "A", "Bu", "Phi", "Gam", "Hm", "Q", "Rm", "W1",
                                           "W2", "Sc"))

#: The hoisting motion from the drum encoder: rope length l [m], its rate v [m/s] and acceleration
#: vdot [m/s^2].
Motion = namedtuple("Motion", ("l", "v", "vdot"))

#: Both dampers at one instant: strokes xm_i [m], stroke rates xmd_i [m/s], excitation-amplitude
#: estimates V_i [mm/s], realised forces Fm_i [N].
Dampers = namedtuple("Dampers", ("xm1", "xm2", "xmd1", "xmd2", "V1", "V2", "Fm1", "Fm2"))

#: What the pipeline keeps of the previous period: the realised common-mode force Fc [N] and the
#: current commands I1, I2 [A].
Previous = namedtuple("Previous", ("Fc", "I1", "I2"))
