"""Plain-numpy oracle of the reduced model: the matrix form of Eq. 21 assembled every RK stage with
numpy (`galerkin.model_matrices`), a dense solve for chi'', and a textbook RK4 loop in Python.

Deliberately straightforward: it is the reference the fast compiled engine must match to 1e-9
relative, and the baseline of benchmarks/bench_sim.py. Supports the passive dampers (none, viscous).
"""
from __future__ import annotations

import numpy as np

from plant_sim.model import galerkin as gk
from plant_sim.model.disturbances import disturbance_state
from plant_sim.model.profile import profile_state


def _accel(plant, t, X, cp):
    b = plant.basis
    n = 2 * b.N + 1
    chi, chid = X[:n], X[n:]
    s, sd, sdd, l, v, vdot = profile_state(t, plant.prof)
    dist = np.zeros(9)
    disturbance_state(t, s, sd, sdd, plant.prof, plant.dp, dist)
    d = np.array([dist[0], dist[1], dist[2], dist[3], dist[4], dist[5], dist[6], dist[7], dist[8]])
    M, C, K, q0, Bm, Bd = gk.model_matrices(b, plant.rope, l, v, vdot)
    ue = np.array([b.phi1 @ chi[:b.N], b.phi1 @ chi[b.N:2 * b.N]])
    ued = np.array([b.phi1 @ chid[:b.N], b.phi1 @ chid[b.N:2 * b.N]])
    xm_dot = chid[n - 1] - ued
    Fm = cp * xm_dot
    # M chi'' = q0 + Bm Fm + Bd d - C chi' - K chi
    chidd = np.linalg.solve(M, q0 + Bm @ Fm + Bd @ d - C @ chid - K @ chi)
    return np.concatenate([chid, chidd])


def tensions(plant, t, X, cp):
    """(T1, T2) [N] at state X (Eq. 22)."""
    b = plant.basis
    n = 2 * b.N + 1
    chi, chid = X[:n], X[n:]
    s, sd, sdd, l, v, vdot = profile_state(t, plant.prof)
    dist = np.zeros(9)
    disturbance_state(t, s, sd, sdd, plant.prof, plant.dp, dist)
    J = gk.tension_jacobian(b, plant.rope)
    xm_dot = chid[n - 1] - np.array([b.phi1 @ chid[:b.N], b.phi1 @ chid[b.N:2 * b.N]])
    T = np.array([plant.rope.T1s, plant.rope.T2s]) + J @ chi + cp * xm_dot + dist[6:8]
    return T


def run(plant, dt, nsteps, cp=0.0, record_every=1):
    """Integrate nsteps of RK4 from the rest state; returns (t, T (k, 2), X_final)."""
    X = plant.initial_state()
    cpv = np.array([cp, cp])
    ts, Ts = [0.0], [tensions(plant, 0.0, X, cpv)]
    for k in range(nsteps):
        t = k * dt
        k1 = _accel(plant, t, X, cpv)
        k2 = _accel(plant, t + 0.5 * dt, X + 0.5 * dt * k1, cpv)
        k3 = _accel(plant, t + 0.5 * dt, X + 0.5 * dt * k2, cpv)
        k4 = _accel(plant, t + dt, X + dt * k3, cpv)
        X = X + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if (k + 1) % record_every == 0:
            ts.append((k + 1) * dt)
            Ts.append(tensions(plant, (k + 1) * dt, X, cpv))
    return np.array(ts), np.array(Ts), X
