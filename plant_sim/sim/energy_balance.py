"""Energy balance of the variable-length ropes (docs/model-derivation.md, "Energy balance of the moving
ropes"): the perturbation energy of the Galerkin field, evaluated on the continuum by quadrature, against
the time integral of the power that enters it, for a hoisting (rope shortening) or lowering (rope
lengthening) trip. Not RT-safe (numpy over whole records; used by the tests and `validate-model`).

Per rope, in the Eulerian span 0 <= x <= l(t) with material velocity p = Du/Dt = u_t + v u_x:

    E_i = int_0^l [rho p^2 / 2 + EA_i u_x^2 / 2] dx + kp_i xm_i^2 / 2,    E = sum_i E_i + ms ydot^2 / 2.

With Reynolds' transport theorem over the moving span (the lower end moves with the material, dl/dt = v;
the head-sheave end x = 0 is fixed, material crosses it at speed v) and rho Dp/Dt = EA u_xx - rho vdot,

    dE/dt = sum_i [ P_top,i - rho vdot int_0^l p_i dx - Fm_i xm_i_dot + db_i ue_i_dot ] + ydot (dy - ms vdot),
    P_top,i = -EA_i u_x(0) p(0) + v (rho p(0)^2 / 2 + EA_i u_x(0)^2 / 2),   p(0) = d_i_dot + v u_x(0),

so with d_i = 0 the moving-boundary power is P_top,i = -v (EA_i - rho v^2) u_x(0)^2 / 2: positive while
hoisting up (v < 0, a shortening rope gains energy), negative while lowering (v > 0).
"""
from __future__ import annotations

import numpy as np

from plant_sim.model import galerkin as gk
from plant_sim.model.disturbances import disturbance_state
from plant_sim.model.profile import profile_state


def _quadrature(basis, n_quad: int = 64):
    """Gauss-Legendre nodes xi (nq,), weights (nq,) on [0, 1] and phi_r, phi_r' there (N, nq)."""
    xg, wg = np.polynomial.legendre.leggauss(n_quad)
    xi = 0.5 * (xg + 1.0)
    phi = np.sin(np.outer(basis.beta, xi))
    dphi = basis.beta[:, None] * np.cos(np.outer(basis.beta, xi))
    return xi, 0.5 * wg, phi, dphi


def energy_and_power(plant, t: np.ndarray, X: np.ndarray, Fm: np.ndarray, quad) -> tuple[np.ndarray, ...]:
    """E [J], P [W], P_top [W] (each (K,)) of the states X (K, 2(2N+1)) at times t (K,) with damper forces
    Fm (K, 2) [N]; quad from `_quadrature`. P is the whole right-hand side of the balance, P_top its
    moving-boundary part."""
    xi, w, phi, dphi = quad
    b = plant.basis
    N = b.N
    n = 2 * N + 1
    rho, ms = plant.rope.rho, plant.rope.ms
    K = t.size
    motion = np.empty((K, 6))
    dist = np.empty((K, 9))
    for k in range(K):
        motion[k] = profile_state(t[k], plant.prof)
        disturbance_state(t[k], motion[k, 0], motion[k, 1], motion[k, 2], plant.prof, plant.dp, dist[k])
    l, v, vdot = motion[:, 3:4], motion[:, 4:5], motion[:, 5:6]
    y, yd = X[:, 2 * N], X[:, n + 2 * N]
    E = 0.5 * ms * yd * yd
    # ms y'' = dy - ms vdot - S1 - S2
    P = yd * (dist[:, 8] - ms * vdot[:, 0])
    P_top = np.zeros(K)
    for i in range(2):
        q, qd = X[:, i * N:(i + 1) * N], X[:, n + i * N:n + (i + 1) * N]
        d, dd = dist[:, i:i + 1], dist[:, 2 + i:3 + i]
        EA, kp = plant.rope.EA[i], plant.rope.kp[i]
        # u = (1 - xi) d + phi . q;  u_x = (phi' . q - d) / l;  p = u_t|xi + w u_xi, w = (1 - xi) v / l
        u_xi = q @ dphi - d
        u_x = u_xi / l
        p = (1.0 - xi) * dd + qd @ phi + (1.0 - xi) * v / l * u_xi
        E += l[:, 0] * ((0.5 * rho * p * p + 0.5 * EA * u_x * u_x) @ w)
        xm = y - q @ b.phi1
        E += 0.5 * kp * xm * xm
        ue_dot = qd @ b.phi1
        xm_dot = yd - ue_dot
        # u_x(0) exactly from the basis (phi_r'(0) = beta_r), p(0) = d_dot + v u_x(0)
        ux0 = (q @ b.beta - d[:, 0]) / l[:, 0]
        p0 = dd[:, 0] + v[:, 0] * ux0
        top = -EA * ux0 * p0 + v[:, 0] * (0.5 * rho * p0 * p0 + 0.5 * EA * ux0 * ux0)
        P_top += top
        P += top - rho * vdot[:, 0] * l[:, 0] * (p @ w) - Fm[:, i] * xm_dot + dist[:, 6 + i] * ue_dot
    return E, P, P_top


def energy_balance(plant, X0: np.ndarray, t0: float, duration: float, dt: float, cp: float = 0.0) -> dict:
    """Integrate the plant (UC, or viscous dampers cp [N s/m]) with fixed-step RK4 from state X0 at t0 for
    `duration` and compare the energy change with the time integral of the power (Simpson's rule on the
    step grid). Returns the figures: E0_J, dE_J (final E - E0), work_J (int P dt), boundary_work_J
    (int P_top dt), residual_J (max over the record of |E - E0 - int P dt|), rel_residual = residual_J /
    max|E - E0| and boundary_share = |boundary_work_J| / max|E - E0|."""
    b = plant.basis
    X = np.array(X0, dtype=float)
    nsteps = int(round(duration / dt))
    kind = gk.DAMPER_VISCOUS if cp > 0.0 else gk.DAMPER_NONE
    dpar = np.array([cp, cp, 0.0, 0.0])
    cmd = np.zeros(2)
    work = np.zeros((6, max(X.size, 9)))
    N = b.N
    n = 2 * N + 1
    rec = np.empty((nsteps + 1, X.size))
    rec[0] = X
    for k in range(1, nsteps + 1):
        gk.rk4_step(t0 + (k - 1) * dt, X, dt, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, plant.prof, plant.dp,
                    kind, cmd, dpar, plant.mrdp, work)
        rec[k] = X
    t = t0 + dt * np.arange(nsteps + 1)
    # Fm_i = cp xm_i_dot, xm_i_dot = ydot - phi1 . q_i_dot
    yd = rec[:, n + 2 * N]
    Fm = np.stack([cp * (yd - rec[:, n:n + N] @ b.phi1), cp * (yd - rec[:, n + N:n + 2 * N] @ b.phi1)], axis=1)
    E, P, Pt = energy_and_power(plant, t, rec, Fm, _quadrature(b))
    W = _cumulative_simpson(P, dt)
    Wt = _cumulative_simpson(Pt, dt)
    dE = E - E[0]
    scale = float(np.max(np.abs(dE)))
    residual = float(np.max(np.abs(dE - W)))
    return {"E0_J": float(E[0]), "dE_J": float(dE[-1]), "work_J": float(W[-1]), "boundary_work_J": float(Wt[-1]),
            "residual_J": residual, "rel_residual": residual / scale, "boundary_share": abs(float(Wt[-1])) / scale,
            "t0_s": t0, "duration_s": duration, "dt_s": dt, "direction": plant.profile.direction_text}


def _cumulative_simpson(f: np.ndarray, h: float) -> np.ndarray:
    """Running integral of samples f on a uniform grid of spacing h: Simpson's rule at the even nodes,
    the odd nodes from the previous even node plus the trapezoid of their interval (O(h^3) locally)."""
    out = np.zeros_like(f)
    pairs = (f[0:-2:2] + 4.0 * f[1:-1:2] + f[2::2]) * (h / 3.0)
    out[2::2] = np.cumsum(pairs)
    out[1::2] = out[0:-1:2][: out[1::2].size] + 0.5 * h * (f[0:-1:2][: out[1::2].size] + f[1::2])
    return out
