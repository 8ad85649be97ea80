"""Degraded modes (docs/interlocks.md "Degraded modes"): the passive fallback currents and their search, the
fallback per reason, the PLC's controlled stop on a trip signal, and the verdict of a run."""
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.bench.demo import run_demo
from controller.config import load_config
from controller.service.fallback import FAILSAFE_REASONS, fallback_table, mode_name
from controller.service.verdict import FAIL, PASS, TransitionLog, verdict, verdict_line
from io_adapters.states import InterlockState, Reason
from plant_sim.hil.can_node import PHASE_CONSTANT, PHASE_DECELERATION, PHASE_STOPPED, hoisting_phase
from plant_sim.model import galerkin as gk
from plant_sim.model.profile import P_A_STOP, P_T2, P_T_STOP, P_TF, HoistingProfile, profile_state, set_stop
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.passive_currents import constant_current_trip, passive_search
from plant_sim.sim.strategies import DAMPER_MRD, ActiveStrategy
from tests.config_copies import with_absolute_table

ROOT = Path(__file__).resolve().parent.parent
OK, WARN, TRIP, FAULT, STARTUP = (InterlockState.OK, InterlockState.WARN, InterlockState.TRIP, InterlockState.FAULT,
                               InterlockState.STARTUP)


# ---- the passive search -----------------------------------------------------------------------------
def _bowl(c1, c2):
    def evaluate(args):
        _, I1, I2, _ = args
        return I1, I2, 0.09 + (I1 - c1) ** 2 + 2.0 * (I2 - c2) ** 2, 0.0
    return evaluate


@pytest.mark.parametrize("c1, c2", [(1.3, 0.45), (1.6, 0.0), (0.075, 0.925)])
def test_the_coarse_to_fine_passive_search_finds_the_grid_optimum_of_a_bowl_inside_and_on_the_bound(c1, c2):
    cfg = load_config()
    r = passive_search(cfg, step_A=0.025, evaluate=_bowl(c1, c2))
    assert (r["I1_A"], r["I2_A"]) == pytest.approx((c1, c2), abs=1e-9)
    assert r["J_eta_max"] == pytest.approx(0.09)
    assert r["n_simulations"] < 100    # far fewer than the 65 x 65 grid
    assert all(0.0 <= p[0] <= 1.6 and 0.0 <= p[1] <= 1.6 for p in r["evaluated"])


class _ConstantCurrents(ActiveStrategy):
    name = "constant"
    damper_kind = DAMPER_MRD

    def __init__(self, I1, I2):
        self.I = (I1, I2)

    def command(self, t, sample, X, out):
        out[0], out[1] = self.I


def test_driver_status_frames_that_arrive_late_are_a_latency_not_a_slower_driver():
    # a nominal driver whose status frames reach the controller 3 ms after they were sampled (transport,
    # the other process's phase): the bank explains it by a latency of 1-2 periods and keeps the nominal
    # model; without the latency candidates it picked tau 80 ms within 10 s and, at the deceleration's
    # fast commands (64.9 s), latched driver_tracking
    from controller.bench.faults_matrix import Rig
    cfg = load_config()
    r = Rig(cfg, plant=Plant.from_config(cfg))
    r.at(1, lambda rig: [rig.node.injector.delay(f, 0.003) for f in ("MRD1_Status", "MRD2_Status")])
    try:
        r.run(5000)
        est = r.service.lag.estimate()
        assert not est["degraded"] and est["tau_s"] == [cfg["actuator"]["tau1"], cfg["actuator"]["tau2"]]
        assert all(1 <= d <= 2 for d in est["latency_periods"])
        assert all(state == InterlockState.OK for k, state, _ in r.trace if k > 100)
    finally:
        r.close()


def test_a_trip_the_plc_stops_is_the_carried_on_trip_until_the_stop_and_ends_after_the_ring_down():
    from plant_sim.sim.passive_currents import SETTLE_S, stopped_profile
    cfg = load_config()
    plant = Plant.from_config(cfg)
    # until the trip signal both are the same physics
    a = constant_current_trip(cfg, 0.925, 0.1, plant=plant, t_end=3.0)
    b = constant_current_trip(cfg, 0.925, 0.1, plant=plant, stop_at=3.0, t_end=3.0)
    assert a["J_eta_max"] == b["J_eta_max"]
    # the stopped trip is simulated to SETTLE_S past its rest, at the PLC's rate and jerk
    prof, t_end = stopped_profile(cfg, plant, 3.0)
    assert prof[P_T_STOP] == 3.0 and prof[P_A_STOP] == cfg["profile"]["stop_decel"]
    assert t_end == pytest.approx(prof[P_TF] + SETTLE_S)
    # a stop in the trip's own deceleration at its rate keeps the profile: simulated to the trip's end
    _, t_end2 = stopped_profile(cfg, plant, plant.profile.t2 + 1.0)
    assert t_end2 == plant.profile.tf
    # the search takes the worst of the carried-on and the stopped trips, and says which stops it judged
    seen = []

    def evaluate(args):
        seen.append(args[3])
        return args[1], args[2], 0.09 + (args[1] - 0.5) ** 2 + (args[2] - 0.5) ** 2, 0.0
    r = passive_search(cfg, step_A=0.4, evaluate=evaluate, stop_at=(3.0, 24.0))
    assert r["stop_at"] == [3.0, 24.0] and set(seen) == {(3.0, 24.0)}
    with pytest.raises(ValueError, match="stop_at"):
        passive_search(cfg, step_A=0.4, evaluate=evaluate, stop_at=(500.0,))


def test_a_constant_current_trip_agrees_with_the_engines_step_by_step_mrd_integration():
    # independent path: engine._run_active (Python loop, driver and amplitude updated per step, recorded at
    # every step) against galerkin.advance_mrd per 2 ms period
    cfg = load_config()
    plant = Plant.from_config(cfg)
    ref = simulate(plant, _ConstantCurrents(1.6, 0.0), t_end=6.0)
    got = constant_current_trip(cfg, 1.6, 0.0, plant=plant, t_end=6.0)
    assert got["J_eta_max"] == pytest.approx(ref.indices["J_eta_max"], abs=2e-4)
    assert got["J_eta_max"] > 0.01


# ---- the fallback per reason -----------------------------------------------------------------------
def test_the_fallback_is_the_passive_setting_except_where_the_drivers_go_fail_passive_themselves():
    cfg = load_config()
    sv = cfg["service"]
    table = fallback_table(cfg)
    for r in Reason:
        want = ((sv["failsafe_current_A"],) * 2 if r in FAILSAFE_REASONS else (sv["passive_I1_A"], sv["passive_I2_A"]))
        assert tuple(table[int(r)]) == want, r.name
    assert mode_name(Reason.DRIVER_FAULT) == "fail-safe" and mode_name(Reason.OVERRUN_BURST) == "passive"
    assert mode_name(Reason.DRIVER_TRACKING) == "passive" and mode_name(Reason.OBSERVER_NIS) == "passive"
    # the configured passive setting is not the de-energised one (0 A is the uncontrolled case)
    assert (sv["passive_I1_A"], sv["passive_I2_A"]) != (0.0, 0.0)


def test_passive_currents_above_imax_are_refused_at_service_start_naming_the_field_and_clamped_offline():
    from controller.service.fallback import fallback_table
    from controller.service.preflight import check_passive_setting
    from plant_sim.config.fields import ConfigError
    cfg = load_config().with_overrides({"service.passive_I1_A": 2.0})
    with pytest.raises(ConfigError, match="service.passive_I1_A"):
        check_passive_setting(cfg)
    # an offline case that lowers Imax (the I_0.6 sensitivity case) still builds, its fallback clamped
    low = load_config().with_overrides({"actuator.Imax": 0.6})
    assert fallback_table(low)[int(Reason.DRIVER_TRACKING)].tolist() == [0.6, min(low["service"]["passive_I2_A"], 0.6)]


# ---- the PLC's controlled stop ---------------------------------------------------------------------
def test_a_controlled_stop_decelerates_at_the_stop_rate_and_rests_where_the_kinematics_say():
    prof_obj = HoistingProfile(900.0, 832.0, 0.65, 13.0)
    prof = prof_obj.with_stop_array()
    t_s, a_s = 30.0, 0.9
    s0, v0, _, _, _, _ = profile_state(t_s, prof)
    set_stop(prof, t_s, a_s)
    # continuous position and speed at the stop, then sdot = v0 - a_s tau
    s1, v1, a1, _, _, _ = profile_state(t_s + 1e-9, prof)
    assert s1 == pytest.approx(s0, abs=1e-6) and v1 == pytest.approx(v0, abs=1e-6) and a1 == -a_s
    _, v5, _, _, _, _ = profile_state(t_s + 5.0, prof)
    assert v5 == pytest.approx(v0 - 5.0 * a_s)
    # at rest after v0 / a_s at s0 + v0^2 / (2 a_s); the encoder phase follows
    t_rest = v0 / a_s
    s_end, v_end, _, l_end, _, _ = profile_state(t_s + t_rest + 1.0, prof)
    assert v_end == 0.0 and s_end == pytest.approx(s0 + v0 * v0 / (2 * a_s))
    assert l_end == pytest.approx(900.0 - s_end)
    # the stage switches the disturbances are keyed to move with the stop
    assert prof[P_T2] == t_s and prof[P_TF] == pytest.approx(t_s + t_rest)
    assert profile_state(t_s - 1.0, prof)[:3] == profile_state(t_s - 1.0, prof_obj.as_array())[:3]
    assert hoisting_phase(t_s - 1.0, prof) == PHASE_CONSTANT
    assert hoisting_phase(t_s + 1.0, prof) == PHASE_DECELERATION
    assert hoisting_phase(t_s + t_rest + 0.1, prof) == PHASE_STOPPED
    # a stop in the profile's own deceleration at the same rate keeps the profile; a second stop is ignored
    p2 = prof_obj.with_stop_array()
    set_stop(p2, prof_obj.t2 + 1.0, 0.65)
    assert p2[P_T_STOP] == np.inf
    set_stop(prof, t_s + 2.0, 2.0)
    assert prof[P_T_STOP] == t_s and prof[P_A_STOP] == a_s


def test_on_an_injected_fault_the_simulated_plc_stops_the_hoist_at_the_configured_deceleration():
    cfg = load_config()
    doc = run_demo(cfg, seconds=6.0, realtime=False, telemetry=False, inject_fault=(3.0, int(Reason.OVERRUN_BURST)))
    v = doc["verdict"]
    # the FAULT goes out on the interlock frame within a status cycle; the PLC stops on it
    assert v["plc_stop_t"] is not None and 3.0 <= v["plc_stop_t"] <= 3.05
    assert v["interlock"]["state"] == "FAULT" and v["interlock"]["reason"] == "overrun_burst"
    assert v["interlock"]["injected"] == ["overrun_burst"] and not v["interlock"]["unexpected_latch"]
    # a stop from the acceleration stage jumps the acceleration by a_h + stop_decel: the guide-roller
    # ring-down it excites is what the verdict judges (docs/interlocks.md "Measured")
    assert v["eta_max_at_s"] > 3.0


def test_without_plc_stop_the_profile_carries_on_after_a_fault():
    cfg = load_config()
    doc = run_demo(cfg, seconds=4.0, realtime=False, telemetry=False, inject_fault=(2.0, int(Reason.OVERRUN_BURST)),
                   plc_stop=False)
    assert doc["verdict"]["plc_stop_t"] is None


# ---- the verdict -----------------------------------------------------------------------------------
def _log(*rows):
    log = TransitionLog(capacity=4)
    for t, st, r in rows:
        log.note(t, st, r)
    return log


def test_the_verdict_passes_within_eta_max_and_ignores_the_start_up_and_stop_faults():
    log = _log((0.0, STARTUP, Reason.DRIVER_FAULT), (0.005, FAULT, Reason.STARTUP), (0.01, OK, Reason.NONE),
               (5.0, WARN, Reason.MARGIN_LOW), (5.5, OK, Reason.NONE), (80.0, FAULT, Reason.SHUTDOWN))
    v = verdict(0.095, 64.2, 0.1, log, FAULT, Reason.SHUTDOWN, 12)
    assert v["verdict"] == PASS and v["eta_max_at_s"] == 64.2 and v["overruns"] == 12
    il = v["interlock"]
    assert (il["worst_state"], il["worst_reason"], il["worst_at_s"]) == ("WARN", "margin_low", 5.0)
    assert len(il["transitions"]) == 4 and log.count == 6   # the first capacity rows are kept
    assert "PASS" in verdict_line(v) and "WARN margin_low at t = 5.00 s" in verdict_line(v)


def test_the_verdict_fails_on_a_violation_and_on_a_latch_the_scenario_did_not_inject():
    log = _log((0.0, FAULT, Reason.STARTUP), (0.01, OK, Reason.NONE), (24.4, FAULT, Reason.OVERRUN_BURST))
    v = verdict(0.11, 70.0, 0.1, log, FAULT, Reason.OVERRUN_BURST, 300)
    assert v["verdict"] == FAIL and v["violation"] and v["interlock"]["unexpected_latch"]
    assert len(v["failures"]) == 2 and "0.1100 > eta_max 0.1" in v["failures"][0]
    injected = verdict(0.09, 70.0, 0.1, log, FAULT, Reason.OVERRUN_BURST, 300, injected=("overrun_burst",))
    assert injected["verdict"] == PASS
    assert verdict(math.nan, 0.0, 0.1, _log(), OK, Reason.NONE, 0)["verdict"] == FAIL


def test_hoistctl_demo_exits_3_with_the_verdict_keys_when_a_trip_latches_that_was_not_injected(tmp_path):
    # a lowered eta_max makes the ordinary start of a trip a violation with a latched TRIP eta_limit
    text = (ROOT / "config" / "hoist.toml").read_text()
    text, n = re.subn(r"^eta_max\s*=\s*\{\s*value\s*=\s*[0-9.e+-]+", "eta_max = { value = 0.045", text, flags=re.M)
    assert n == 1
    cfg_path = tmp_path / "low.toml"
    cfg_path.write_text(with_absolute_table(text))
    r = subprocess.run([sys.executable, "-m", "controller.cli", "demo", "--fast", "--seconds", "3", "--json",
                        "--no-telemetry", "--quiet", "--config", str(cfg_path)],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 3, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["verdict"] == FAIL and out["J_eta_max"] > 0.045
    assert out["interlock"]["worst_state"] in ("TRIP", "FAULT") and out["interlock"]["unexpected_latch"]
    assert isinstance(out["interlock"]["transitions"], list) and out["eta_max_at_s"] >= 0.0


# ---- a slow driver --------------------------------------------------------------------------------
def test_an_aged_driver_is_followed_with_its_estimated_lag_instead_of_a_tracking_fault():
    # tau 80 ms and 5 A/s instead of 40 ms and 10 A/s; with the nominal model alone the tracking check
    # latches driver_tracking FAULT 0.22 s into the trip (driver_lag_max_factor = 1)
    cfg = load_config()
    aged = cfg.with_overrides({"actuator.tau1": 0.08, "actuator.tau2": 0.08, "actuator.r1max": 5.0,
                               "actuator.r2max": 5.0})
    doc = run_demo(cfg, seconds=3.0, realtime=False, telemetry=False, plant_cfg=aged)
    v = doc["verdict"]
    # no TRIP/FAULT (the start-up state before arming is not a fault of the run)
    assert v["interlock"]["worst_state"] == "OK" and v["verdict"] == PASS
    assert all(tr["state"] not in ("TRIP", "FAULT") for tr in v["interlock"]["transitions"])
    lag = doc["driver_lag"]
    assert lag["degraded"] and lag["tau_s"][0] == pytest.approx(0.08, rel=0.25)
    assert lag["rmax_A_s"][0] == pytest.approx(5.0, rel=0.25)


def test_a_driver_slower_than_the_bounded_degradation_still_latches_a_tracking_fault():
    cfg = load_config().with_overrides({"service.driver_lag_max_factor": 1.5})
    aged = cfg.with_overrides({"actuator.tau1": 0.16, "actuator.tau2": 0.16, "actuator.r1max": 2.5,
                               "actuator.r2max": 2.5})
    doc = run_demo(cfg, seconds=3.0, realtime=False, telemetry=False, plant_cfg=aged)
    il = doc["verdict"]["interlock"]
    assert (il["worst_state"], il["worst_reason"]) == ("FAULT", "driver_tracking")


def test_open_loop_constant_currents_are_what_the_drivers_get_and_the_tracking_check_follows_them():
    # demo --strategy UC / PASSIVE: the service watches, the drivers get the constant currents
    cfg = load_config()
    sv = cfg["service"]
    doc = run_demo(cfg, seconds=3.0, realtime=False, telemetry=False,
                   open_loop=(sv["passive_I1_A"], sv["passive_I2_A"]))
    il = doc["verdict"]["interlock"]
    assert all(tr["state"] not in ("TRIP", "FAULT") for tr in il["transitions"]), il["transitions"]
    # MRD2 held at 0 A is not excited: its model stays the nominal one
    assert doc["driver_lag"]["tau_s"][1] == cfg["actuator"]["tau2"]


def test_a_fault_latched_at_rest_holds_the_hoist_at_the_station_instead_of_starting_the_trip():
    from controller.safety.interlock import R_OVERRUN_BURST

    cfg = load_config()
    # latched 1 s before the departure (the service armed at -1.99 s): the trip signal is on at the departure
    doc = run_demo(cfg, seconds=3.0, realtime=False, telemetry=False, inject_fault=(-1.0, int(R_OVERRUN_BURST)))
    v = doc["verdict"]
    assert v["plc_stop_t"] is None                 # nothing to stop: the hoist never started
    assert v["plc_held_s"] >= 2.99                 # held for the whole run
    assert v["J_eta_max"] < 0.03                   # the static imbalance at rest, no departure transient
    assert v["interlock"]["worst_at_s"] == -1.0 and v["verdict"] == "PASS"   # the injected latch is expected
