"""The verdict of a run against the rule the product exists for, |eta| <= safety.eta_max, and the interlock's
story of the run (docs/interlocks.md "Verdict").

``TransitionLog`` records the interlock's transitions as the service sees them (time, state, reason) in a
preallocated ring (RT-safe ``note``); ``verdict`` judges a run: PASS when the peak |eta| stayed within
eta_max and no TRIP/FAULT latched that the scenario did not inject (the start-up FAULT is not a fault of
the run). Used by `hoistctl demo`, `soak` and `run --stats-json`. ``verdict`` is not RT-safe.
"""
from __future__ import annotations

import math

import numpy as np

from io_adapters.states import InterlockState, Reason

PASS, FAIL = "PASS", "FAIL"
_TRIP = InterlockState.TRIP.severity
_STARTUP = int(InterlockState.STARTUP)


class TransitionLog:
    """The interlock's transitions (t [s], state, reason) in a ring of ``capacity`` rows (the first
    ``capacity`` are kept when more happen: the first ones tell the cause), and the worst state of the
    run with its reason and time (the start-up FAULT and the FAULT of a requested stop are not faults of
    the run and do not count). RT-safe ``note``; not RT-safe to build."""

    def __init__(self, capacity: int = 256) -> None:
        self.rows = np.zeros((capacity, 3))
        self.count = 0
        self.worst_state = int(InterlockState.OK)
        self.worst_reason = int(Reason.NONE)
        self.worst_t = math.nan

    def note(self, t: float, state: int, reason: int) -> None:
        n = self.count
        if n < self.rows.shape[0]:
            r = self.rows[n]
            r[0], r[1], r[2] = t, state, reason
        self.count = n + 1
        # the start-up state (whatever blocks arming: drivers coming up, ...), the start-up FAULT and the
        # FAULT of a requested stop are not states of the run
        if (InterlockState(state).severity > InterlockState(self.worst_state).severity
                and state != _STARTUP and reason != Reason.STARTUP and reason != Reason.SHUTDOWN):
            self.worst_state, self.worst_reason, self.worst_t = int(state), int(reason), t

    def transitions(self, t0: float = 0.0) -> list[dict]:
        """[{t_s, state, reason}] by name, t_s counted from ``t0`` [s] on the service clock (allocates)."""
        n = min(self.count, self.rows.shape[0])
        return [{"t_s": _since(float(r[0]), t0), "state": InterlockState(int(r[1])).name,
                 "reason": Reason(int(r[2])).name.lower()} for r in self.rows[:n]]


def _since(t: float, t0: float) -> float:
    # rounded to the nanosecond: a period's time reads as the period's, not as a float difference
    return t if t0 == 0.0 else round(t - t0, 9)


def verdict(eta_peak: float, eta_peak_t: float, eta_max: float, log: TransitionLog, state: int, reason: int,
            overruns: int | None, injected: tuple = (), t_departure: float = 0.0) -> dict:
    """The verdict keys of a run: ``verdict`` (PASS/FAIL), ``J_eta_max`` (peak |eta|), ``eta_max_at_s``,
    ``eta_max`` (the rule), ``violation``, ``interlock: {state, reason, worst_state, worst_reason,
    worst_at_s, transitions, unexpected_latch}``, ``overruns``, ``failures`` (why FAIL, in words).
    ``injected``: reason codes or names the scenario injected (their latch is expected).
    ``t_departure``: the service clock's time [s] of the trip's departure when ``eta_peak_t`` is a trip
    time (a bench's plant record): the interlock's times are then told on the trip's clock too (negative
    before the departure), so every time of the verdict has one origin."""
    inj = {int(r) if not isinstance(r, str) else int(Reason[r.upper()]) for r in injected}
    violation = not (eta_peak <= eta_max)    # NaN is a violation
    ws, wr = log.worst_state, log.worst_reason
    unexpected = InterlockState(ws).severity >= _TRIP and wr not in inj
    failures = []
    if violation:
        failures.append(f"|eta| reached {eta_peak:.4f} > eta_max {eta_max:g} at t = {eta_peak_t:.2f} s")
    worst_t = _since(log.worst_t, t_departure)
    if unexpected:
        failures.append(f"{InterlockState(ws).name} {Reason(wr).name.lower()} latched at t = {worst_t:.2f} s "
                        f"(not injected)")
    return {"verdict": FAIL if failures else PASS, "J_eta_max": float(eta_peak), "eta_max_at_s": float(eta_peak_t),
            "eta_max": float(eta_max), "violation": violation, "overruns": overruns, "failures": failures,
            "interlock": {"state": InterlockState(int(state)).name, "reason": Reason(int(reason)).name.lower(),
                          "worst_state": InterlockState(ws).name, "worst_reason": Reason(wr).name.lower(),
                          "worst_at_s": None if math.isnan(worst_t) else float(worst_t),
                          "transitions": log.transitions(t_departure), "unexpected_latch": unexpected,
                          "injected": sorted(Reason(r).name.lower() for r in inj)}}


def verdict_line(v: dict) -> str:
    """One line: PASS/FAIL, the peak and its time, the worst interlock state with reason and time, the
    overruns (and why FAIL)."""
    il = v["interlock"]
    worst = (f"{il['worst_state']} {il['worst_reason']} at t = {il['worst_at_s']:.2f} s"
             if il["worst_at_s"] is not None else "OK throughout")
    line = (f"verdict {v['verdict']}: max |eta| {v['J_eta_max']:.4f} at t = {v['eta_max_at_s']:.2f} s "
            f"(eta_max {v['eta_max']:g}); worst interlock {worst}; overruns {v['overruns']}")
    if v["failures"]:
        line += " -- " + "; ".join(v["failures"])
    return line
