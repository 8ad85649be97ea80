"""Configuration sections owned by the safety function: the interlock thresholds and the event log,
with their cross-field checks. Not RT-safe: validate once at start-up."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from plant_sim.config.fields import ConfigError, Schema, flag, integer, number, positive, text

SAFETY_SECTIONS = {
    "interlock": {  # docs/interlocks.md: thresholds of controller/safety/interlock.py and controller/safety/health.py
        "eta_reserve": positive("1", 1, "no TRIP while the true |eta| stays below eta_max - eta_reserve: the eta filter keeps eta_noise_k sigmas of its noise inside it"),
        "eta_noise_k": positive("1", 10, "standard deviations of the filtered eta noise that must fit in eta_reserve (derives the eta filter)"),
        "warn_lead_s": number("s", 0, 10, "the predicted-breach WARN looks this much further ahead than the predicted TRIP"),
        "transient_window_s": number("s", 0.01, 10, "how long after the end of the acceleration its eta excursion is measured, and held after the deceleration onset (controller/safety/transient.py)"),
        "warn_margin": number("1", 0, 1, "WARN when eta_max - |eta| falls below this margin"),
        "warn_hysteresis": number("1", 0, 1, "WARN clears when the margin is back above warn_margin + this"),
        "warn_min_s": number("s", 0, 10, "the margin must stay below warn_margin this long before WARN"),
        "predict_trip": flag("TRIP when the short-horizon prediction |eta + eta_dot * horizon| reaches eta_max"),
        "predict_horizon_s": number("s", 0, 5, "horizon of the eta prediction (docs/interlocks.md: why)"),
        "predict_min_s": number("s", 0, 10, "the prediction must stay at/over eta_max this long before TRIP"),
        "min_total_load": number("N", 0, 1e8, "load gate at the rated load (scaled by the measured load at rest): imbalance, slack and plausibility checks only above this T1 + T2"),
        "slack_rope": number("N", 0, 1e8, "slack-rope limit per rope at the rated load (scaled by the measured load at rest): TRIP when T1 or T2 falls below (above the gate)"),
        "tight_rope": positive("N", 1e8, "tight-rope limit per rope at the rated load (scaled by the measured load at rest): TRIP when T1 or T2 exceeds"),
        "payload_tol_kg": number("kg", 0, 1e5, "FAULT load_implausible at departure when the PLC's declared payload and the load cells' at rest differ by more, or the measured payload leaves [-tol, rated + tol]"),
        "rest_filter_s": positive("s", 100, "time constant of the average of T1 + T2 at rest (the measured load the gates follow)"),
        "plausibility_tol": positive("1", 10, "FAULT when |T1 + T2 - W_expected| > tol * W_expected"),
        "plausibility_min_s": number("s", 0, 10, "the implausible total load must persist this long before FAULT"),
        "stuck_cycles": integer(2, 100000, "FAULT when a tension or displacement repeats exactly this many control periods while hoisting"),
        "current_tol": positive("A", 10, "out of range: a measured coil current outside [-tol, Imax + tol]; tracking-error bound"),
        "tracking_min_s": number("s", 0, 10, "current-tracking error above current_tol this long before FAULT"),
        "encoder_speed_tol": positive("m/s", 20, "encoder speed tolerance: |sdot| <= v_peak + tol while hoisting, <= tol at rest (PLC phase idle/stopped)"),
        "encoder_position_tol": positive("m", 2000, "encoder position: |s - integral of sdot| and the range [-tol, 2000 m]"),
        "encoder_min_s": number("s", 0, 10, "an implausible encoder speed or position must persist this long before FAULT"),
        "nis_max": positive("1", 1e9, "FAULT when the filtered observer NIS exceeds this"),
        "nis_tau_s": positive("s", 100, "time constant of the NIS filter"),
        "input_timeout_s": positive("s", 10, "input_stale: the shortest timeout of a received signal; a frame is stale after 3 of its cycles, never sooner than this (the tolerance of a stalled sensor node or controller)"),
        "e2e_error_limit": integer(1, 1000, "FAULT at this many E2E CRC (or counter) errors within e2e_window_s"),
        "e2e_window_s": positive("s", 100, "window of the E2E error count"),
        "rtr_limit": integer(1, 1000000, "FAULT rtr_storm at this many remote (RTR) frames on the controller's IDs within rtr_window_s (fewer are ignored and counted)"),
        "rtr_window_s": positive("s", 3600, "window of the remote-frame count"),
        "replay_horizon_s": number("s", 0, 3600, "input_replay: how far back a tension or displacement window is remembered to detect its exact repetition (0: off)"),
        "overrun_limit": integer(1, 100000, "FAULT at this many loop overruns within overrun_window_s"),
        "overrun_window_s": positive("s", 3600, "window of the overrun count"),
        "config_check_period_s": positive("s", 3600, "period of the configuration-integrity (hash) check"),
    },
    "events": {
        "log_path": text("append-only event log of hoistctl run (JSON lines, fsynced per event)"),
        "max_bytes": number("B", 1024, 1e12, "rotate the event log when it would exceed this size", kind=int),
        "keep_files": integer(1, 1000, "rotated event-log files kept (events.jsonl.1 .. .N)"),
        "queue_len": integer(1, 1000000, "events the loop may queue for the writer thread (drops counted)"),
    },
}


def check_safety(v: Mapping[str, Mapping[str, Any]]) -> None:
    eta_max = v["safety"]["eta_max"]
    il = v["interlock"]
    if il["warn_margin"] + il["warn_hysteresis"] >= eta_max:
        raise ConfigError(f"interlock.warn_margin + interlock.warn_hysteresis = {il['warn_margin'] + il['warn_hysteresis']:g} "
                          f"must be < safety.eta_max = {eta_max} (otherwise WARN never clears)")
    if not il["slack_rope"] < il["min_total_load"] / 2:
        raise ConfigError(f"interlock.slack_rope = {il['slack_rope']:g} N must be < interlock.min_total_load / 2 = "
                          f"{il['min_total_load'] / 2:g} N (just above the gate each rope carries half of it: intact "
                          f"ropes would trip slack_rope; all three limits scale with the load, so this holds at every load)")
    if il["eta_reserve"] >= eta_max:
        raise ConfigError(f"interlock.eta_reserve = {il['eta_reserve']:g} must be < safety.eta_max = {eta_max}")
    if il["slack_rope"] >= il["tight_rope"]:
        raise ConfigError(f"interlock.slack_rope = {il['slack_rope']:g} N must be < interlock.tight_rope = "
                          f"{il['tight_rope']:g} N")
    if il["tight_rope"] > v["sensors"]["load_cell_fs"]:
        raise ConfigError(f"interlock.tight_rope = {il['tight_rope']:g} N must be <= sensors.load_cell_fs = "
                          f"{v['sensors']['load_cell_fs']:g} N (the load cells cannot see beyond full scale)")


SAFETY_SCHEMA = Schema(SAFETY_SECTIONS, (check_safety,))
