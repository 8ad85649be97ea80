"""One control period of the MRD strategies, composed from the stage modules:

    measurements -> control-oriented model (eta, eta_dot, fT, gT) -> law (BLF or SMC: Fd_nom)
      -> attainable sets [F_i,min, F_i,max], D = [Dmin, Dmax] -> projection (Fd_a, e_Fa)
      -> allocation (F1*, F2*) -> bounded inverse (I1c, I2c)

Everything is compiled and allocation-free (RT-safe). Parameters travel in one float vector (layout
below, built once by `controller_params`), the outputs in one row (layout `CTRL_CHANNELS`).
"""
from __future__ import annotations

import numba
import numpy as np

from controller.law.allocation import allocate
from controller.law.attainable import damper_bounds, differential_bounds
from controller.law.blf import blf_law
from controller.law.inverse import invert
from controller.law.model import feedthrough_demand, output_terms
from controller.law.projection import project
from controller.law.smc import smc_law

LAW_BLF = 0   # Eq. 58-64 on the relative-degree-two model (paper formulation)
LAW_SMC = 1   # docs/method.md §7.2 on the same model (paper formulation)
LAW_FT = 2    # feedthrough formulation: exact inversion of the relative-degree-zero output map

# controller parameter vector
C_LAW, C_C1, C_C2, C_KR, C_EPS, C_LAMBDA, C_KS1, C_KS2, C_EPSS, C_KB, C_ETAS, C_IMAX, C_EPSP, C_WC, C_WU = range(15)
N_CTRL_PARAMS = 15

# controller output row
CTRL_CHANNELS = ("Fd_nom", "Fd_a", "e_Fa", "Dmin", "Dmax", "F1_star", "F2_star", "I1_cmd", "I2_cmd", "gT", "fT",
                 "eta_dot", "law_flags", "act_flags", "F1_min", "F1_max", "F2_min", "F2_max")
(K_FDNOM, K_FDA, K_EFA, K_DMIN, K_DMAX, K_F1S, K_F2S, K_I1C, K_I2C, K_GT, K_FT, K_ETAD, K_LFLAGS, K_AFLAGS,
 K_F1MIN, K_F1MAX, K_F2MIN, K_F2MAX) = range(18)
N_CTRL = len(CTRL_CHANNELS)

ACT_EMPTY_1 = 1   # damper 1: raw set entirely non-dissipative (degenerate interval used)
ACT_EMPTY_2 = 2
ACT_SAT_1 = 4     # inverse of damper 1 saturated at a current bound
ACT_SAT_2 = 8
ACT_FAULT_1 = 16  # damper 1: non-finite stroke state or target (de-energised: 0 A)
ACT_FAULT_2 = 32


def controller_params(cfg, law: int, gains: dict) -> np.ndarray:
    """Pack the validated configuration and a gain set ({c1, c2, kr, eps, lambda_s, k_s1, k_s2, eps_s})
    into the parameter vector. Not RT-safe."""
    from plant_sim.model.statics import static_sharing

    c = cfg["conveyance"]
    st = static_sharing(c["ms"], cfg["environment"]["g"], c["a"], c["e"], cfg["safety"]["eta_max"])
    p = np.zeros(N_CTRL_PARAMS)
    p[C_LAW] = law
    p[C_C1], p[C_C2], p[C_KR], p[C_EPS] = gains["c1"], gains["c2"], gains["kr"], gains["eps"]
    p[C_LAMBDA], p[C_KS1], p[C_KS2], p[C_EPSS] = gains["lambda_s"], gains["k_s1"], gains["k_s2"], gains["eps_s"]
    p[C_KB] = st.kb
    p[C_ETAS] = st.eta_s
    a = cfg["actuator"]
    p[C_IMAX], p[C_EPSP], p[C_WC], p[C_WU] = a["Imax"], a["eps_p"], a["wc"], a["wu"]
    return p


@numba.njit(cache=True)
def control_period(X, T1, T2, dampers, motion, prev, gm, mrdp, cp, out):
    """One control period; writes the CTRL_CHANNELS row `out`. RT-safe.

    X modal state estimate; T1, T2 measured tensions [N]; `dampers` (a bundles.Dampers): strokes and
    rates, excitation-amplitude estimates V_i [mm/s] and realised forces Fm_i [N] (full state: the MRD
    model at the measured stroke, rate and coil current; output feedback: the observer's estimate);
    `motion` (bundles.Motion) from the encoder; `prev` (bundles.Previous): the previous realised
    common-mode force and current commands; gm the GalerkinModel, mrdp the MRD parameters, cp the
    controller parameter vector (C_*)."""
    xm1, xm2, xmd1, xmd2, V1, V2 = dampers.xm1, dampers.xm2, dampers.xmd1, dampers.xmd2, dampers.V1, dampers.V2
    eta, eta_dot, fT, gT = output_terms(X, T1, T2, motion.l, motion.v, motion.vdot, prev.Fc, gm.pp, gm.G, gm.H, gm.K0,
                                        gm.R, gm.phi1)
    x1 = eta - cp[C_ETAS]
    if cp[C_LAW] == LAW_BLF:
        Fd_nom, lflags = blf_law(x1, eta_dot, fT, gT, cp[C_KB], cp[C_C1], cp[C_C2], cp[C_KR], cp[C_EPS])
    elif cp[C_LAW] == LAW_SMC:
        Fd_nom, lflags = smc_law(x1, eta_dot, fT, gT, cp[C_LAMBDA], cp[C_KS1], cp[C_KS2], cp[C_EPSS])
    else:
        Fd_nom, lflags = feedthrough_demand(T1, T2, dampers.Fm1, dampers.Fm2, prev.Fc, cp[C_ETAS], cp[C_KB])
    Imax = cp[C_IMAX]
    F1min, F1max, e1 = damper_bounds(xm1, xmd1, V1, Imax, cp[C_EPSP], mrdp)
    F2min, F2max, e2 = damper_bounds(xm2, xmd2, V2, Imax, cp[C_EPSP], mrdp)
    Dmin, Dmax = differential_bounds(F1min, F1max, F2min, F2max)
    Fd_a, e_Fa = project(Fd_nom, Dmin, Dmax)
    F1s, F2s = allocate(Fd_a, F1min, F1max, F2min, F2max, cp[C_WC], cp[C_WU])
    I1c, s1 = invert(F1s, xm1, xmd1, V1, prev.I1, Imax, mrdp)
    I2c, s2 = invert(F2s, xm2, xmd2, V2, prev.I2, Imax, mrdp)
    aflags = 0
    if e1 == 1:
        aflags |= ACT_EMPTY_1
    if e2 == 1:
        aflags |= ACT_EMPTY_2
    if s1 == 1:
        aflags |= ACT_SAT_1
    if s2 == 1:
        aflags |= ACT_SAT_2
    if e1 == 2 or s1 == 2:
        aflags |= ACT_FAULT_1
    if e2 == 2 or s2 == 2:
        aflags |= ACT_FAULT_2
    out[K_FDNOM] = Fd_nom
    out[K_FDA] = Fd_a
    out[K_EFA] = e_Fa
    out[K_DMIN] = Dmin
    out[K_DMAX] = Dmax
    out[K_F1S] = F1s
    out[K_F2S] = F2s
    out[K_I1C] = I1c
    out[K_I2C] = I2c
    out[K_GT] = gT
    out[K_FT] = fT
    out[K_ETAD] = eta_dot
    out[K_LFLAGS] = lflags
    out[K_AFLAGS] = aflags
    out[K_F1MIN] = F1min
    out[K_F1MAX] = F1max
    out[K_F2MIN] = F2min
    out[K_F2MAX] = F2max

