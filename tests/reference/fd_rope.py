r"""Independent finite-difference reference solver for the double-rope hoist (docs/method.md §3, §11).

Used only to *prove* the Galerkin plant model; it shares no code with ``plant_sim``/``controller``
and uses no modal expansion (numpy/scipy only).

Units: SI throughout -- x, l, u, y in m; t in s; v in m/s; vdot in m/s^2; EA, forces in N;
rho in kg/m; kp in N/m; ms in kg; frequencies in rad/s.

Model (project sign convention)
-------------------------------
Two vertical ropes i = 1, 2; x downward from the head-sheave tangent point, x in [0, l(t)];
u_i(x, t) downward longitudinal displacement about the quasi-static state; transport velocity
v = dl/dt (negative while hoisting up).  The rope material moves with velocity v along +x, so with
the material derivative D/Dt = d/dt|_x + v d/dx, Eq. 12 reads

    rho (D^2 u/Dt^2 + vdot) = EA u_xx,
    D^2 u/Dt^2 = u_tt + 2 v u_xt + v^2 u_xx + vdot u_x.

Boundary / coupling conditions:

    u_i(0, t) = d_i(t)                                 (prescribed head-sheave excitation)
    EA_i u_i,x(l, t) = S_i + db_i(t),   S_i = kp_i xm_i + Fm_i(xm_i, xm_i_dot)
    xm_i = y - u_i(l(t), t),   xm_i_dot = d/dt[xm_i] = y_dot - (u_i,t + v u_i,x)|_{x=l}
    ms (y_ddot + vdot) + S_1 + S_2 = dy(t)
    T_id = S_i + db_i,   dTd = T_1d - T_2d.

Fixed domain
------------
With xi = x / l(t) in [0, 1] and U(xi, t) = u(x, t):  d/dt|_x = d/dt|_xi - (xi v / l) d/dxi and
d/dx = (1/l) d/dxi, so

    D/Dt = d/dt|_xi + w d/dxi,     w(xi, t) = (1 - xi) v / l,
    D^2U = U_tt + 2 w U_xi,t + (w_t + w w_xi) U_xi + w^2 U_xixi,
    w_t + w w_xi = (1 - xi)(vdot/l - v^2/l^2) - (1 - xi) v^2/l^2 = (1 - xi)(vdot/l - 2 v^2/l^2),
    EA u_xx = (EA / l^2) U_xixi.

The cross term 2 w U_xi,t makes a second-order-in-time form implicit in the velocities.  We avoid it
by using the material velocity p = DU/Dt = U_t + w U_xi as the second field.  Because
D^2U = Dp/Dt = p_t + w p_xi, the PDE becomes the explicit first-order system

    U_t = p - w U_xi
    p_t = -w p_xi + (c^2 / l^2) U_xixi - vdot,          c^2 = EA / rho.

(Expanding p_t + w p_xi reproduces every term of D^2U above, including (w_t + w w_xi) U_xi.)
At the lower end xi = 1 we have w = 0, so p(1, t) = U_t(1, t) = d/dt[u(l(t), t)]: the velocity of
the moving rope end, which is what enters xm_dot = y_dot - p(1).  At the top xi = 0 the material
velocity is p(0, t) = d_dot + (v / l) U_xi(0, t).

Discretisation (method of lines)
--------------------------------
Uniform grid xi_j = j h, h = 1/N, j = 0..N (N = n_cells).  Unknowns U_j, p_j for j = 1..N on each
rope, plus y, y_dot.  Second-order central differences for U_xi, p_xi, U_xixi at the interior nodes.

* Top (Dirichlet): U_0 = d(t);  p_0 = d_dot(t) + (v/l) (-3 U_0 + 4 U_1 - U_2)/(2h)  (2nd order).
  d_ddot is not needed by this first-order form (it is accepted and ignored).
* Bottom (force BC): ghost node U_{N+1} = U_{N-1} + 2 h U_xi(1) with U_xi(1) = l (S + db) / EA,
  i.e. the central approximation of EA u_x(l) = S + db.  At xi = 1, w = 0 so no p-ghost is needed.
  Multiplying the end-node equation by the half-cell mass rho l h / 2 shows it is exactly the
  lumped-mass end node  (rho l h/2)(p_N,t + vdot) = EA (U_{N-1} - U_N)/(l h) + S + db.

At v = 0 the semi-discrete system is the lumped-mass spring chain (masses rho l h, end mass
rho l h/2, element stiffness EA/(l h)), which conserves the discrete energy (see ``fd_energy``)
exactly; its eigenfrequencies are given by ``fd_natural_frequencies``.  Spatial error is O(h^2).
Time integration: scipy ``solve_ivp`` (DOP853 by default, tight tolerances).

Independent check used in the tests: in the material coordinate s = x - (l(t) - l0) the PDE is the
plain wave equation rho (u_tt|_s + vdot) = EA u_ss with the lower end fixed at s = l0, so
d'Alembert waves minus the rigid term (l(t) - l0 - v0 (t - t0)) are exact solutions of the
variable-length problem when d, db, dy are chosen consistently.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import eigh

__all__ = [
    "simulate_fd",
    "fd_natural_frequencies",
    "fd_energy",
    "fd_static_state",
    "FDRope",
    "no_damper",
    "viscous_damper",
]


def no_damper(xm, xm_dot):
    """Fm = 0 (uncontrolled suspension: springs only)."""
    return np.zeros(2)


def viscous_damper(cp):
    """Fm_i = cp * xm_i_dot [N], cp in N s/m (scalar or 2-tuple)."""
    cp = np.broadcast_to(np.asarray(cp, dtype=float), (2,)).copy()

    def damper(xm, xm_dot):
        return cp * np.asarray(xm_dot)

    return damper


def _pair(a):
    return np.broadcast_to(np.asarray(a, dtype=float), (2,)).copy()


class FDRope:
    """Method-of-lines right-hand side of the two-rope FD model (state layout documented below).

    State z (length 4N + 2):  z[0:2N] = U[i, j] (i = rope, j = 1..N, row-major),
    z[2N:4N] = p[i, j], z[4N] = y, z[4N+1] = y_dot.
    """

    def __init__(self, *, EA, rho, kp, ms, profile, d_fun, db_fun, dy_fun, damper, n_cells):
        if n_cells < 2:
            raise ValueError("n_cells must be >= 2")
        self.EA = _pair(EA)
        self.rho = float(rho)
        self.kp = _pair(kp)
        self.ms = float(ms)
        self.c2 = (self.EA / self.rho)[:, None]
        self.profile = profile
        self.d_fun = d_fun
        self.db_fun = db_fun
        self.dy_fun = dy_fun
        self.damper = damper if damper is not None else no_damper
        self.N = int(n_cells)
        self.h = 1.0 / self.N
        self.xi = np.linspace(0.0, 1.0, self.N + 1)
        self.one_minus_xi = (1.0 - self.xi[1:])[None, :]  # nodes 1..N
        self._wc = self.one_minus_xi / (2.0 * self.h)
        self._inv2h = 1.0 / (2.0 * self.h)
        self._c2h2 = self.c2 / (self.h * self.h)
        self._ghost = 2.0 * self.h / self.EA
        N = self.N
        F = self._F = np.zeros((4, N + 2))
        self._D = np.empty((4, N))
        # views (created once; slicing costs as much as the arithmetic at these sizes)
        self._F_in, self._F_right, self._F_left = F[:, 1 : N + 1], F[:, 2:], F[:, :-2]
        self._U_in, self._U_right, self._U_left = F[0:2, 1 : N + 1], F[0:2, 2:], F[0:2, :-2]
        self._P_in = F[2:4, 1 : N + 1]
        self._U_end, self._P_end = F[0:2, N], F[2:4, N]
        self._U_top, self._P_top = F[0:2, 0], F[2:4, 0]
        self._U_ghost, self._U_Nm1 = F[0:2, N + 1], F[0:2, N - 1]
        self._U_1, self._U_2 = F[0:2, 1], F[0:2, 2]
        self._DU, self._DP = self._D[0:2], self._D[2:4]
        self.nfev = 0

    # -- helpers --------------------------------------------------------------------------------
    def unpack(self, z):
        N = self.N
        U = z[: 2 * N].reshape(2, N)
        P = z[2 * N : 4 * N].reshape(2, N)
        return U, P, z[4 * N], z[4 * N + 1]

    def pack(self, U, P, y, ydot):
        return np.concatenate([np.ravel(U), np.ravel(P), [y, ydot]])

    def end_forces(self, t, z):
        """xm, xm_dot, Fm, S, db at time t for state z (arrays of shape (2,))."""
        U, P, y, ydot = self.unpack(z)
        xm = y - U[:, -1]
        xm_dot = ydot - P[:, -1]
        Fm = np.asarray(self.damper(xm, xm_dot), dtype=float)
        S = self.kp * xm + Fm
        db = np.asarray(self.db_fun(t), dtype=float)
        return xm, xm_dot, Fm, S, db

    def full_fields(self, t, z):
        """Nodal U (2, N+1) and p (2, N+1) including the top node."""
        U, P, _, _ = self.unpack(z)
        l, v, _ = self.profile(t)
        d = np.asarray(self.d_fun(t), dtype=float)
        Uf = np.empty((2, self.N + 1))
        Uf[:, 0] = d[:, 0]
        Uf[:, 1:] = U
        Pf = np.empty((2, self.N + 1))
        Pf[:, 1:] = P
        Pf[:, 0] = d[:, 1] + (v / l) * (-3.0 * Uf[:, 0] + 4.0 * Uf[:, 1] - Uf[:, 2]) / (2.0 * self.h)
        return Uf, Pf

    def jac_sparsity(self):
        """Structural sparsity (superset) of d rhs / d z, for implicit integrators."""
        from scipy.sparse import lil_matrix

        N = self.N
        n = 4 * N + 2
        J = lil_matrix((n, n), dtype=np.int8)
        for i in range(2):
            for j in range(N):
                rows = (i * N + j, 2 * N + i * N + j)
                cols = []
                for jj in range(max(0, j - 2), min(N, j + 3)):
                    cols += [i * N + jj, 2 * N + i * N + jj]
                for r in rows:
                    for cidx in cols:
                        J[r, cidx] = 1
        ends = [N - 1, 2 * N - 1, 3 * N - 1, 4 * N - 1, 4 * N, 4 * N + 1]
        for r in ends:
            for cidx in ends:
                J[r, cidx] = 1
        return J.tocsr()

    # -- right-hand side ----------------------------------------------------------------------
    def __call__(self, t, z):
        # Hot loop: one stacked buffer F (rows U_1, U_2, p_1, p_2; columns node 0..N and the ghost
        # N+1), views prepared in __init__, and in-place ufuncs.  The arithmetic is exactly the
        # scheme of the module docstring.
        self.nfev += 1
        N = self.N
        l, v, vdot = self.profile(t)
        d = np.asarray(self.d_fun(t), dtype=float)
        self._F_in[...] = z[: 4 * N].reshape(4, N)
        ydot = z[4 * N + 1]
        xm = z[4 * N] - self._U_end
        xm_dot = ydot - self._P_end
        S = self.kp * xm + np.asarray(self.damper(xm, xm_dot), dtype=float)
        Ft = S + np.asarray(self.db_fun(t), dtype=float)
        a = v / l
        U0 = d[:, 0]
        self._U_top[...] = U0  # Dirichlet top
        # ghost node: U_{N+1} = U_{N-1} + 2h U_xi(1),  U_xi(1) = l (S + db) / EA
        np.multiply(self._ghost, l * Ft, out=self._U_ghost)
        self._U_ghost += self._U_Nm1
        # p_0 = d_dot + (v/l) U_xi(0), one-sided 2nd order; F[2:4, N+1] stays 0 (w_N = 0)
        self._P_top[...] = d[:, 1] + (a * self._inv2h) * (4.0 * self._U_1 - self._U_2 - 3.0 * U0)

        out = np.empty(4 * N + 2)
        o = out[: 4 * N].reshape(4, N)
        D = self._D
        np.subtract(self._F_right, self._F_left, out=D)  # 2h d/dxi of U, p at nodes 1..N
        D *= self._wc * a  # w d/dxi
        np.subtract(self._P_in, self._DU, out=o[0:2])  # U_t = p - w U_xi
        o2 = o[2:4]
        np.add(self._U_right, self._U_left, out=o2)
        o2 -= 2.0 * self._U_in
        o2 *= self._c2h2 / (l * l)  # c^2/l^2 U_xixi
        o2 -= self._DP  # - w p_xi
        o2 -= vdot
        out[4 * N] = ydot
        out[4 * N + 1] = (float(self.dy_fun(t)) - S[0] - S[1]) / self.ms - vdot
        return out


def fd_energy(U, P, ydot, *, EA, rho, kp, ms, l, xm):
    """Mechanical energy [J] of the perturbation field at fixed length (v = 0).

    U, P: nodal displacement and velocity, shape (2, N+1) (node 0 = top), l in m, xm (2,) m.
    Rope kinetic energy by the trapezoid rule of rho/2 p^2 dx, strain energy by the midpoint rule of
    EA/2 u_x^2 dx (the quadratures the lumped-mass scheme conserves exactly), plus the suspension
    springs kp xm^2 / 2 and the conveyance ms ydot^2 / 2."""
    EA = _pair(EA)
    kp = _pair(kp)
    U = np.asarray(U)
    P = np.asarray(P)
    N = U.shape[1] - 1
    dx = l / N
    wts = np.full(N + 1, dx)
    wts[0] = wts[-1] = 0.5 * dx
    kin = 0.5 * rho * np.sum(P**2 * wts[None, :])
    ux = np.diff(U, axis=1) / dx
    strain = 0.5 * np.sum(EA[:, None] * ux**2) * dx
    return kin + strain + 0.5 * np.sum(kp * np.asarray(xm) ** 2) + 0.5 * ms * ydot**2


def simulate_fd(
    *,
    EA,
    rho,
    kp,
    ms,
    profile: Callable,
    d_fun: Callable,
    db_fun: Callable,
    dy_fun: Callable,
    damper: Callable | None,
    t0: float,
    t1: float,
    t_eval,
    n_cells: int = 200,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    method: str = "DOP853",
    u0: Callable | None = None,
    ut0: Callable | None = None,
    ux0: Callable | None = None,
    y0: float = 0.0,
    ydot0: float = 0.0,
    z0=None,
    return_field: bool = False,
    max_step: float = np.inf,
):
    """Integrate the FD double-rope model from t0 to t1 and sample it at t_eval.

    Parameters (SI units)
    ---------------------
    EA, kp : 2-tuples (or scalars) -- rope axial stiffness [N], suspension spring rate [N/m].
    rho : rope mass per length [kg/m];  ms : conveyance mass [kg].
    profile(t) -> (l, v, vdot) : rope length [m], v = dl/dt [m/s] (< 0 hoisting up), vdot [m/s^2].
    d_fun(t) -> array (2, 3), rows [d_i, d_i_dot, d_i_ddot] : head-sheave displacement [m, m/s, m/s^2].
    db_fun(t) -> (db1, db2) [N] : lower-end force disturbances.   dy_fun(t) -> float [N].
    damper(xm (2,), xm_dot (2,)) -> Fm (2,) [N] (None: no damper).
    Initial state: zero (quiescent) unless given by ``z0`` (raw state vector, see ``FDRope``) or by
    callables ``u0(x)``, ``ut0(x)`` (Eulerian u_t at fixed x) and optionally ``ux0(x)`` (each
    returning shape (2, len(x)), x in m at t0), plus y0 [m], ydot0 [m/s].  If ux0 is omitted the slope
    needed for p = u_t + v u_x is taken by second-order differences of u0.

    Returns dict with t, T1d, T2d, dTd [N], y [m], ydot [m/s], xm (2, n) [m], xm_dot (2, n),
    u_end (2, n) [m] (= u_i(l(t), t)), Fm, S, db (2, n) [N], l (n,), nfev, sol (solve_ivp result);
    with return_field also U, P (2, N+1, n) nodal fields and xi (N+1,).
    """
    rhs = FDRope(
        EA=EA, rho=rho, kp=kp, ms=ms, profile=profile, d_fun=d_fun, db_fun=db_fun,
        dy_fun=dy_fun, damper=damper, n_cells=n_cells,
    )
    N = rhs.N
    if z0 is None:
        l_0, v_0, _ = profile(t0)
        x = rhs.xi * l_0
        Ufull = np.zeros((2, N + 1)) if u0 is None else np.asarray(u0(x), dtype=float).reshape(2, N + 1)
        Ut = np.zeros((2, N + 1)) if ut0 is None else np.asarray(ut0(x), dtype=float).reshape(2, N + 1)
        if ux0 is not None:
            Ux = np.asarray(ux0(x), dtype=float).reshape(2, N + 1)
        else:
            Ux = np.gradient(Ufull, x, axis=1, edge_order=2)
        Pfull = Ut + v_0 * Ux  # material velocity Du/Dt = u_t + v u_x
        z0 = rhs.pack(Ufull[:, 1:], Pfull[:, 1:], y0, ydot0)
    z0 = np.asarray(z0, dtype=float)

    t_eval = np.asarray(t_eval, dtype=float)
    extra = {}
    if method in ("Radau", "BDF", "LSODA"):
        extra["jac_sparsity"] = rhs.jac_sparsity()
    sol = solve_ivp(rhs, (t0, t1), z0, method=method, t_eval=t_eval, rtol=rtol, atol=atol,
                    max_step=max_step, **extra)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")

    n = sol.t.size
    res = {k: np.empty((2, n)) for k in ("xm", "xm_dot", "Fm", "S", "db", "u_end")}
    y = sol.y[4 * N]
    ydot = sol.y[4 * N + 1]
    ls = np.empty(n)
    if return_field:
        Uh = np.empty((2, N + 1, n))
        Ph = np.empty((2, N + 1, n))
    for k in range(n):
        z = sol.y[:, k]
        xm, xm_dot, Fm, S, db = rhs.end_forces(sol.t[k], z)
        res["xm"][:, k], res["xm_dot"][:, k], res["Fm"][:, k] = xm, xm_dot, Fm
        res["S"][:, k], res["db"][:, k] = S, db
        res["u_end"][:, k] = z[N - 1], z[2 * N - 1]
        ls[k] = profile(sol.t[k])[0]
        if return_field:
            Uh[:, :, k], Ph[:, :, k] = rhs.full_fields(sol.t[k], z)
    Td = res["S"] + res["db"]
    out = dict(
        t=sol.t, T1d=Td[0], T2d=Td[1], dTd=Td[0] - Td[1], y=y, ydot=ydot, l=ls,
        nfev=rhs.nfev, sol=sol, **res,
    )
    if return_field:
        out.update(U=Uh, P=Ph, xi=rhs.xi.copy())
    return out


def fd_static_state(rhs: FDRope, t: float):
    """State z* with rhs(t, z*) = 0 (equilibrium of the FD system frozen at time t).

    Exploits that the right-hand side is affine in z when the damper is linear (or zero at rest):
    J = d rhs / d z is built column by column (exact for an affine map) and J z* = -rhs(t, 0)."""
    n = 4 * rhs.N + 2
    f0 = rhs(t, np.zeros(n))
    J = np.empty((n, n))
    e = np.zeros(n)
    for k in range(n):
        e[k] = 1.0
        J[:, k] = rhs(t, e) - f0
        e[k] = 0.0
    return np.linalg.solve(J, -f0)


def fd_natural_frequencies(EA, rho, kp, ms, l, n_cells, n_modes=None):
    """Natural frequencies [rad/s], sorted, of the fixed-length (v = 0) FD system.

    Same discretisation as ``simulate_fd`` at v = 0: per rope N lumped masses (rho l h, end node
    rho l h/2), element springs EA/(l h), top node fixed, end node tied to the conveyance (ms) by
    kp.  EA, kp may be scalars or 2-tuples.  Returns all 2N+1 frequencies, or the lowest n_modes."""
    EA = _pair(EA)
    kp = _pair(kp)
    N = int(n_cells)
    h = 1.0 / N
    ndof = 2 * N + 1
    K = np.zeros((ndof, ndof))
    Mdiag = np.empty(ndof)
    for i in range(2):
        ke = EA[i] / (l * h)
        base = i * N
        for j in range(N):  # element between node j and j+1 (node 0 fixed)
            a = base + j  # dof index of node j+1
            K[a, a] += ke
            if j > 0:
                K[a - 1, a - 1] += ke
                K[a, a - 1] -= ke
                K[a - 1, a] -= ke
        Mdiag[base : base + N] = rho * l * h
        Mdiag[base + N - 1] = 0.5 * rho * l * h
        e = base + N - 1
        K[e, e] += kp[i]
        K[-1, -1] += kp[i]
        K[e, -1] -= kp[i]
        K[-1, e] -= kp[i]
    Mdiag[-1] = ms
    # symmetric scaling with the diagonal mass: A = M^{-1/2} K M^{-1/2}
    s = 1.0 / np.sqrt(Mdiag)
    A = K * s[:, None] * s[None, :]
    if n_modes is None:
        lam = eigh(A, eigvals_only=True)
    else:
        lam = eigh(A, eigvals_only=True, subset_by_index=[0, int(n_modes) - 1])
    return np.sqrt(np.clip(lam, 0.0, None))
