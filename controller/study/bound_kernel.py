"""Open-loop replay of a coil-current command history into the MRD plant, compiled (the bound's evaluator).

The plant, its current drivers (Eq. 34, exact held-command step) and its excitation-amplitude estimates
advance exactly as in the closed loop (`plant_sim.model.galerkin.advance_mrd`), so replaying the command
history a law produced reproduces that law's run bit for bit; the bound searches over such histories.
"""
from __future__ import annotations

import numba
import numpy as np

from plant_sim.model import galerkin as gk


@numba.njit(cache=True)
def replay_currents(X, applied, dpar, step0, cmds, dt, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, tau1, tau2,
                    r1max, r2max, Imax, work, dist, sample, eta_out):
    """Advance the plant cmds.shape[0] steps from step index step0 with command row cmds[j] = [I1, I2] [A]
    held over step j. X (state), applied (driver currents [A], (2,)), dpar (damper parameters, (4,): the
    excitation-amplitude estimates in dpar[2:4]) and sample (measurement row) are advanced in place;
    eta_out[j] (length >= cmds.shape[0]) receives eta [-] after step j. Returns max |eta| [-] over those
    samples. RT-safe (no allocation)."""
    peak = 0.0
    for j in range(cmds.shape[0]):
        gk.advance_mrd(X, step0 + j, 1, dt, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, applied, cmds[j], dpar,
                       tau1, tau2, r1max, r2max, Imax, work, dist, sample)
        eta_out[j] = sample[gk.R_ETA]
        e = abs(eta_out[j])
        if e > peak:
            peak = e
    return peak


@numba.njit(cache=True)
def initial_buffers(X, pp, phi1, prof, dp, mrdp):
    """Driver currents, damper parameters, RK4 work rows, disturbance state and the measurement row at
    t = 0, as the closed loop starts (drivers at 0 A, amplitude estimates at the floor mrdp[13]).
    Not RT-safe (allocates)."""
    applied = np.zeros(2)
    dpar = np.zeros(4)
    dpar[2] = mrdp[13]
    dpar[3] = mrdp[13]
    work = np.zeros((6, max(X.shape[0], 9)))
    dist = np.zeros(9)
    sample = np.zeros(gk.N_REC)
    gk.measure(0.0, X, pp, phi1, prof, dp, gk.DAMPER_MRD, applied, dpar, mrdp, dist, sample)
    return applied, dpar, work, dist, sample
