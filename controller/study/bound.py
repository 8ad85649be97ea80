"""`hoistctl bound`: the best J_eta_max two semi-active dampers reach on a trip with full knowledge.

An offline optimisation over the two coil-current command histories, piecewise constant on segments of
`segment_s` and within [0, Imax], on the true plant (its drivers, MRDs and disturbance; the whole profile
known in advance), minimising J_eta_max = max_t |eta(t)|. Where J_eta_max is decided: the reference law's
worst instant t*. The histories are free only in the window [t* - before_s, t* + after_s]; before it they
are the reference law's commands (replayed open loop, which reproduces the law's run exactly), after it too,
and the objective is max |eta| from the window start to `tail_s` after it. The reported J_eta_max_bound is
the full-trip value of the composed history, re-simulated from t = 0, so it is attained by a current
history the dampers can follow: an achievable value (an upper estimate of the true optimum), never below
what the plant allows. The reference history itself is a candidate, so the bound is never above the law.

Why these numbers (docs/opd-search.md, "Bound"): a driver follows a command with tau = 0.04 s and at most
10 A/s (Table 2), so a full 0..1.6 A swing takes 0.16 s; segments of 0.1 s are the finest the drivers
track, a finer grid only adds variables. The window covers one period of the contact ring-down
(2 pi/omega_g = 1.26 s in the configuration) before t* -- the force history that shapes the suspension's
state at t* -- and the tail checks that no later peak is traded in (checked again over the whole trip).
Optimiser: Powell's derivative-free method within the box, from the reference's segment means, first on
the p-norm of |eta| (p = 32; the peak itself is flat wherever it sits at an instant the window's currents
do not move, and Powell stalls there), then on the peak. Not RT-safe.
"""
from __future__ import annotations

import time

import numpy as np

from plant_sim.model.galerkin import R_ETA
from plant_sim.sim.engine import Plant
from plant_sim.sim.indices import performance_indices

from controller.study.bound_kernel import initial_buffers, replay_currents

SEGMENT_S = 0.1
BEFORE_S = 1.5
AFTER_S = 0.5
TAIL_S = 1.0
MAX_EVALUATIONS = 1500
SOFT_P = 32.0
METHOD = "powell-window"


class CurrentReplay:
    """Replays command histories (one [I1, I2] row per integration step) into one plant. Not RT-safe."""

    def __init__(self, plant: Plant, dt: float | None = None):
        self.plant = plant
        self.dt = plant.cfg["model"]["dt"] if dt is None else float(dt)
        self.nsteps = int(round(plant.profile.tf / self.dt))
        a = plant.cfg["actuator"]
        self.Imax = a["Imax"]
        self._act = (a["tau1"], a["tau2"], a["r1max"], a["r2max"], a["Imax"])
        self.evaluations = 0

    def start(self):
        """The state at t = 0: (X, driver currents, damper parameters, measurement row)."""
        p = self.plant
        X = p.initial_state()
        applied, dpar, self._work, self._dist, sample = initial_buffers(X, p.pp, p.basis.phi1, p.prof, p.dp, p.mrdp)
        return X, applied, dpar, sample

    def advance(self, state, step0: int, cmds: np.ndarray, eta_out: np.ndarray) -> float:
        """Advance `state` (in place) over cmds.shape[0] steps from step0; max |eta| after each step."""
        p, b = self.plant, self.plant.basis
        X, applied, dpar, sample = state
        self.evaluations += 1
        return replay_currents(X, applied, dpar, step0, np.ascontiguousarray(cmds), self.dt, p.pp, b.G, b.H, b.K0,
                               b.P, b.R, b.phi1, p.prof, p.dp, p.mrdp, *self._act, self._work, self._dist, sample,
                               eta_out)

    def trip(self, cmds: np.ndarray) -> dict:
        """The whole trip with history cmds (nsteps rows): the performance indices (results schema)."""
        state = self.start()
        eta = np.empty(self.nsteps + 1)
        eta[0] = state[3][R_ETA]
        self.advance(state, 0, cmds, eta[1:])
        t = np.arange(self.nsteps + 1) * self.dt
        stage = self.plant.profile.stage(t)
        # only J_eta_max, Ms, Tv matter for the bound; dTd is not recorded here
        ind = performance_indices(t, eta, eta, np.zeros_like(eta), stage, self.plant.eta_max)
        return {k: ind[k] for k in ("J_eta_max", "Ms", "Tv_s")} | {"t_worst_s": float(t[np.argmax(np.abs(eta[:-1]))])}


class WindowProblem:
    """J over a window of free piecewise-constant currents, the reference history elsewhere."""

    def __init__(self, replay: CurrentReplay, reference: np.ndarray, t0: float, n_segments: int, segment_s: float,
                 tail_s: float):
        dt = replay.dt
        self.replay = replay
        self.reference = reference
        self.m = int(round(segment_s / dt))
        self.k0 = int(round(t0 / dt))
        self.n = n_segments
        self.k1 = min(self.k0 + self.n * self.m, replay.nsteps)
        self.k_end = min(self.k1 + int(round(tail_s / dt)), replay.nsteps)
        if self.k0 < 0 or self.k0 + self.n * self.m > replay.nsteps:
            raise ValueError(f"window [{t0:g}, {t0 + n_segments * segment_s:g}] s outside the trip [0, "
                             f"{replay.nsteps * dt:g}] s")
        state = replay.start()
        eta = np.empty(max(self.k0, 1))
        self.pre_peak = max(abs(state[3][R_ETA]), replay.advance(state, 0, reference[:self.k0], eta) if self.k0 else 0.0)
        self.state0 = state
        self._eta = np.empty(self.k_end - self.k0)
        self.t0 = self.k0 * dt
        self.t1 = self.k1 * dt

    @property
    def size(self) -> int:
        return 2 * self.n

    def history(self, u: np.ndarray) -> np.ndarray:
        """The window's command rows of the decision vector u = [I1 per segment..., I2 per segment...]."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, self.replay.Imax).reshape(2, self.n)
        return np.repeat(u.T, self.m, axis=0)[:self.k1 - self.k0]

    def reference_u(self) -> np.ndarray:
        """The reference history's segment means."""
        w = self.reference[self.k0:self.k0 + self.n * self.m].reshape(self.n, self.m, 2).mean(axis=1)
        return np.concatenate([w[:, 0], w[:, 1]])

    def window_peak(self, cmds_window: np.ndarray) -> float:
        """max |eta| from the window start to the end of the tail with these window commands."""
        X, applied, dpar, sample = (a.copy() for a in self.state0)
        cmds = np.concatenate([cmds_window, self.reference[self.k1:self.k_end]])
        return self.replay.advance((X, applied, dpar, sample), self.k0, cmds, self._eta)

    def __call__(self, u: np.ndarray) -> float:
        return self.window_peak(self.history(u))

    def soft_peak(self, u: np.ndarray, p: float = SOFT_P) -> float:
        """The p-norm (mean |eta|^p)^(1/p) over the same samples: a smooth stand-in for the peak, which
        is flat wherever the peak sits at an instant the window's currents do not move."""
        self.window_peak(self.history(u))
        e = np.abs(self._eta)
        m = float(np.max(e))
        return m * float(np.mean((e / m) ** p)) ** (1.0 / p) if m > 0.0 else 0.0

    def compose(self, cmds_window: np.ndarray) -> np.ndarray:
        full = self.reference.copy()
        full[self.k0:self.k1] = cmds_window
        return full


def optimise(problem: WindowProblem, x0: np.ndarray, max_evaluations: int = MAX_EVALUATIONS):
    """Powell within [0, Imax]^size from x0, in two stages: on the smooth p-norm of |eta| (half the
    budget), then on the peak itself from there. Returns (u, J over the window) of the best point seen
    (x0 included). Not RT-safe."""
    from scipy.optimize import minimize

    Imax = problem.replay.Imax
    bounds = [(0.0, Imax)] * problem.size
    best = [np.clip(np.asarray(x0, dtype=float), 0.0, Imax), problem(np.clip(x0, 0.0, Imax))]

    def peak(u):
        J = problem(u)
        if J < best[1]:
            best[0], best[1] = np.clip(u, 0.0, Imax).copy(), J
        return J

    budget = max(1, max_evaluations // 2)
    r = minimize(problem.soft_peak, best[0], method="Powell", bounds=bounds,
                 options={"maxfev": budget, "xtol": 1e-3, "ftol": 1e-6})
    peak(r.x)
    minimize(peak, best[0], method="Powell", bounds=bounds,
             options={"maxfev": max(1, max_evaluations - budget), "xtol": 1e-3, "ftol": 1e-7})
    return best[0], float(best[1])


def reference_history(plant: Plant, law: str) -> tuple[np.ndarray, dict]:
    """The command history (nsteps rows [A]) and indices of the law's closed-loop run on `plant`."""
    from controller.study.mrd_strategies import make_strategy, run

    res = run(plant, make_strategy(law, plant.cfg), record_every=1)
    cmds = np.column_stack([res.data["I1_cmd"][1:], res.data["I2_cmd"][1:]])
    return np.ascontiguousarray(cmds), res.indices


def bound(plant: Plant, law: str = "BLF-MRD-FT", segment_s: float = SEGMENT_S, before_s: float = BEFORE_S,
          after_s: float = AFTER_S, tail_s: float = TAIL_S, max_evaluations: int = MAX_EVALUATIONS) -> dict:
    """The bound of one trip (module docstring). Keys: J_eta_max_bound, method, window_s, evaluations,
    wall_s, and the reference law's figures beside it. Not RT-safe."""
    t_start = time.perf_counter()
    ref, ref_ind = reference_history(plant, law)
    replay = CurrentReplay(plant)
    ref_trip = replay.trip(ref)
    t_star = ref_trip["t_worst_s"]
    n = int(round((before_s + after_s) / segment_s))
    t0 = max(0.0, min(t_star - before_s, plant.profile.tf - n * segment_s))
    t0 = round(t0 / segment_s) * segment_s
    prob = WindowProblem(replay, ref, t0, n, segment_s, tail_s)
    ref_window = prob.window_peak(ref[prob.k0:prob.k1])
    u, J_opt = optimise(prob, prob.reference_u(), max_evaluations)
    improved = J_opt < ref_window
    cmds = prob.history(u) if improved else ref[prob.k0:prob.k1]
    trip = replay.trip(prob.compose(cmds))
    if trip["J_eta_max"] > ref_trip["J_eta_max"]:  # the window's tail missed a later peak: keep the law
        trip, improved = ref_trip, False
    u_ref = prob.reference_u()
    u_best = u if improved else u_ref
    return {"J_eta_max_bound": trip["J_eta_max"], "method": METHOD, "window_s": [prob.t0, prob.t1],
            "evaluations": replay.evaluations, "wall_s": time.perf_counter() - t_start,
            "Ms_bound": trip["Ms"], "Tv_s_bound": trip["Tv_s"], "t_worst_bound_s": trip["t_worst_s"],
            "reference": law, "J_eta_max_reference": ref_ind["J_eta_max"],
            "J_eta_max_reference_replayed": ref_trip["J_eta_max"], "t_worst_reference_s": t_star,
            "pre_window_peak": prob.pre_peak, "segment_s": segment_s, "tail_s": tail_s,
            "max_evaluations": max_evaluations,
            "segments_A": {"I1_bound": u_best[:prob.n].tolist(), "I2_bound": u_best[prob.n:].tolist(),
                           "I1_reference_mean": u_ref[:prob.n].tolist(), "I2_reference_mean": u_ref[prob.n:].tolist()}}
