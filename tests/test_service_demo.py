"""The service over CAN against the CAN-attached plant (in-process virtual bus, simulated clock)."""
import json
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest

from controller.service.can_io import CanServiceIO
from controller.bench.demo import DemoComponents, run_demo
from controller.safety.interlock import FAULT, OK, R_INPUT_STALE
from controller.runtime import ControlLoop, LoopConfig, SimulatedClock
from controller.service.hoist import HoistService
from io_adapters.can import FrameCodec, open_bus
from plant_sim.hil.can_node import CanPlantNode
from controller.config import load_config
from plant_sim.sim.engine import Plant
from tests.config_copies import with_absolute_table

ROOT = Path(__file__).resolve().parent.parent


def _setup(cfg, seconds):
    rate = cfg["service"]["control_rate_hz"]
    ch = f"test-{uuid.uuid4().hex}"
    plant = Plant.from_config(cfg)
    node = CanPlantNode(open_bus("virtual", ch), cfg, codec=FrameCodec(control_rate_hz=rate), plant=plant)
    io = CanServiceIO(open_bus("virtual", ch), rate, cfg["actuator"]["Imax"])
    holder = {}
    svc = HoistService(cfg, io, lambda: holder["c"].now())
    comp = DemoComponents(svc, node, 1.0 / rate, int(seconds * rate) + 1)
    holder["c"] = comp
    loop = ControlLoop(comp, clock=SimulatedClock(), config=LoopConfig(rate_hz=rate))
    return node, io, svc, comp, loop


def test_the_service_arms_after_start_up_and_commands_currents_in_range():
    cfg = load_config()
    node, io, svc, comp, loop = _setup(cfg, 2.0)
    loop.configure()
    loop.activate()
    loop.run(max_cycles=1000)
    assert svc.interlock.state == OK
    assert comp.k == 1000
    assert np.all((comp.rec[:1000, 13] >= 0.0) & (comp.rec[:1000, 13] <= 1.6))  # applied current I1
    assert io.stats()["driver"]["tx_failed"] == 0
    node.bus.shutdown()
    io.bus.shutdown()


def test_after_skipped_periods_the_service_spans_the_loops_period_count_and_restarts_past_the_limit():
    cfg = load_config()
    node, io, svc, comp, loop = _setup(cfg, 2.0)
    clock = loop.clock
    period_ns = loop.period_ns
    stall = {600: 3 * period_ns + period_ns // 2, 700: 15 * period_ns + period_ns // 2}   # overruns by cycle

    def write():   # the write of cycle k overruns the loop's grid by the stall of k
        k = comp.k
        DemoComponents.write(comp)
        clock.advance(stall.get(k, 0))
    comp.write = write
    intervals = []
    set_interval = svc.ws.set_interval
    svc.ws.set_interval = lambda k: (intervals.append(k), set_interval(k))
    resets = []
    reset = svc.ws.reset
    svc.ws.reset = lambda **kw: (resets.append(comp.k), reset(**kw))
    loop.configure()
    loop.activate()
    loop.run(max_cycles=800)
    assert loop.skipped_periods == 3 + 15 and svc.skips == 2
    # 4 periods since the previous update: propagated over 4 and back to 1; 16 > MAX_SPAN_PERIODS: restarted
    assert intervals == [4, 1]
    assert 701 in resets
    assert svc.interlock.state == OK
    node.bus.shutdown()
    io.bus.shutdown()


def test_a_sensor_stream_that_stops_drives_fault_and_the_passive_fallback_currents():
    cfg = load_config()
    node, io, svc, comp, loop = _setup(cfg, 3.0)
    loop.configure()
    loop.activate()
    loop.run(max_cycles=500)
    assert svc.interlock.state == OK
    node.injector.drop("LC1_Tension")        # load cell 1 goes silent
    loop.activate()                          # the run ended in INACTIVE; continue the same session
    loop.run(max_cycles=30)                  # staleness after interlock.input_timeout_s (50 ms = 25 cycles)
    assert svc.interlock.state == FAULT and svc.interlock.reason == R_INPUT_STALE
    # a stale input: the best passive setting, not 0 A (controller/service/fallback.py)
    sv = cfg["service"]
    assert (svc.I_cmd[0], svc.I_cmd[1]) == (sv["passive_I1_A"], sv["passive_I2_A"])
    node.bus.shutdown()
    io.bus.shutdown()


def test_demo_json_has_the_results_schema_keys_and_loop_statistics():
    r = subprocess.run([sys.executable, "-m", "controller.cli", "demo", "--seconds", "2", "--json"],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode in (0, 3), r.stderr
    doc = json.loads(r.stdout)
    # a real-time run: exit 3 (verdict FAIL) only for what a starved loop on a shared machine latches
    assert (r.returncode == 0) == (doc["verdict"] == "PASS")
    if r.returncode == 3:
        # a stall longer than the drivers' setpoint timeout is reported by the drivers (driver_fault)
        assert doc["interlock"]["worst_reason"] in ("overrun_burst", "driver_fault"), doc["failures"]
        assert doc["loop"]["overruns"] > 0, doc["failures"]
    assert {"J_eta_max", "Ms", "Tv_s", "J_eta_tilde_rms", "J_dT_max_kN", "J_dT_rms_kN", "stages"} <= set(doc)
    assert {"rate_hz", "overruns", "step_p50_us", "step_p99_us", "step_max_us", "wake_p99_us"} <= set(doc["loop"])
    assert doc["loop"]["rate_hz"] == 500.0
    # the trip's 2 s after the rest at the station (--idle, default 2 s) in which the service measures the load
    # the run lasts the plant's periods: a cycle an overrun skipped is still a period of the hoist
    assert doc["demo"]["idle_s"] == 2.0 and doc["demo"]["periods"] == 1000 + 1000 and doc["demo"]["realtime"] is True
    assert doc["demo"]["cycles"] <= doc["demo"]["periods"] <= doc["demo"]["cycles"] + doc["loop"]["skipped_periods"]
    assert doc["loop"]["step_p99_us"] is not None and doc["loop"]["step_p99_us"] > 0


def test_bus_load_budget_of_the_default_configuration_is_at_most_half_the_bus():
    r = subprocess.run([sys.executable, "-m", "controller.cli", "bus-load", "--json"], capture_output=True, text=True,
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    b = json.loads(r.stdout)
    assert b["load_pct"] <= 50.0 and b["within_limit"]


def test_hoistctl_run_notifies_ready_kicks_the_watchdog_and_stops_cleanly_on_sigterm(tmp_path):
    import os
    import signal
    import socket

    text = (ROOT / "config" / "hoist.toml").read_text()
    text = text.replace("rt_priority    = { value = 45,", "rt_priority    = { value = 0,")
    text = text.replace("rt_lock_memory = { value = true,", "rt_lock_memory = { value = false,")
    log = tmp_path / "events.jsonl"
    text = text.replace('log_path   = { value = "/var/lib/hoistctl/events.jsonl",', f'log_path   = {{ value = "{log}",')
    assert str(log) in text
    # a port of its own: other tests' services listen on the default 7447 at the same time
    from tests.telemetry_helpers import free_port
    text = text.replace('"tcp/127.0.0.1:7447"', f'"tcp/127.0.0.1:{free_port()}"', 1)
    assert '["tcp/127.0.0.1:7447"]' not in text
    cfg = tmp_path / "svc.toml"
    cfg.write_text(with_absolute_table(text))
    sock_path = str(tmp_path / "notify.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(sock_path)
    rx.settimeout(120.0)
    env = dict(os.environ, NOTIFY_SOCKET=sock_path, WATCHDOG_USEC="2000000", PYTHONPATH=str(ROOT))
    env.pop("WATCHDOG_PID", None)
    p = subprocess.Popen([sys.executable, "-m", "controller.cli", "run", "--config", str(cfg)], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        seen = []
        while b"READY=1" not in seen:
            seen.append(rx.recv(4096))
        while b"WATCHDOG=1" not in seen:      # kicked from the loop itself
            seen.append(rx.recv(4096))
        p.send_signal(signal.SIGTERM)
        while b"STOPPING=1" not in seen:
            seen.append(rx.recv(4096))
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
        rx.close()
    assert p.returncode == 0, err
    assert any(m.startswith(b"STATUS=") for m in seen)
    assert "stopped (stop_requested)" in err
    from controller.safety.events import read_events
    recs = list(read_events(log))
    assert recs[0]["kind"] == "start" and recs[0]["reason"] == "startup"    # never resumes by itself
    assert recs[0]["state"] == "STARTUP"
    assert recs[-1]["kind"] == "stop" and (recs[-1]["state"], recs[-1]["reason"]) == ("FAULT", "shutdown")


def test_hoistctl_plant_rejects_an_unknown_frame_and_runs_with_injected_faults(capsys):
    from controller.cli import main

    assert main(["plant", "--seconds", "0.1", "--drop", "NOPE"]) == 2
    assert "--drop 'NOPE': unknown frame" in capsys.readouterr().err
    assert main(["plant", "--seconds", "0.2", "--drop", "LC1_Tension", "--corrupt-crc", "LC2_Tension",
                 "--freeze", "SUSP1_Displacement.Displacement=0.5"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["run"]["periods"] == 100 and len(out["faults"]) == 3


@pytest.mark.slow
def test_a_full_cycle_demo_keeps_eta_inside_the_limit_with_the_observer_and_noisy_sensors():
    """The issue-4 criterion on the design basis (design-basis disturbance, sensor noise in the frames,
    observer in the loop), on a trip the same plant uncontrolled does not survive: the half payload
    (32.5 t) with the eccentricity at 0.08 m (UC 0.1073, docs/envelope.md). At the nominal 40 t, e 0.06 m
    the design basis's uncontrolled trip already stays inside (0.0819), so it could not show that the
    controller is what keeps eta inside."""
    from controller.study.reproduce import build_strategy
    from controller.study.mrd_strategies import run
    from plant_sim.config.loads import with_payload

    cfg = with_payload(load_config(), 17500.0).with_overrides({"conveyance.e": 0.08})
    assert cfg["sensors"]["plant_noise"] is True
    uc = run(Plant.from_config(cfg), build_strategy("UC", cfg))
    assert uc.indices["J_eta_max"] > cfg["safety"]["eta_max"]
    doc = run_demo(cfg, realtime=False)
    assert doc["cycles"] == int(round((doc["idle_s"] + Plant.from_config(cfg).profile.tf) * cfg["service"]["control_rate_hz"]))
    assert doc["run"]["J_eta_max"] < cfg["safety"]["eta_max"]
    assert doc["run"]["Tv_s"] == 0.0
    assert doc["interlock"]["state"] != "FAULT"


def test_named_disturbance_sets_carry_the_calibrated_amplitudes_and_reject_unknown_names():
    from controller.config import ConfigError
    from plant_sim.sim.disturbance_sets import with_disturbance_set

    cfg = load_config()
    assert with_disturbance_set(cfg, "config") is cfg
    pf = with_disturbance_set(cfg, "paper-fit")
    assert pf["disturbance"]["delta_L"] == -3.2808e-3 and pf["disturbance"]["kappa"] == -0.95198
    assert pf["disturbance"]["A_w"] == cfg["disturbance"]["A_w"]
    with pytest.raises(ConfigError, match="disturbance set 'nope': allowed config, paper-fit, paper-fit-all"):
        with_disturbance_set(cfg, "nope")


@pytest.mark.parametrize("t_fault", [10.0, 21.0])
def test_an_estimator_restart_during_the_trip_converges_without_observer_faults(t_fault):
    """A FAULT during the trip (here latched by hand, as an overrun burst would) sends the service to the
    fail-safe; once re-armed the estimator restarts mid-transient from the wide prior and the NIS check
    stays quiet (with the rest prior it faulted again every few periods: 2917 times in one cycle)."""
    from controller.bench.demo import build_demo
    from controller.safety.interlock import R_INTERNAL, REASON_NAMES

    cfg = load_config()
    period = 1.0 / cfg["service"]["control_rate_hz"]
    n = int(round((t_fault + 10.0) / period))
    demo = build_demo(cfg, realtime=False, telemetry=False, nrec=n + 1)
    svc, comp = demo.service, demo.comp
    svc.rearm_any_fault = True   # as on a HIL bench: re-arm once the cause has cleared
    seen = []
    write = comp.write

    def write_and_watch():
        write()
        if comp.k == int(round(t_fault / period)):
            svc.interlock.latch_fault(R_INTERNAL)
        seen.append(REASON_NAMES[svc.interlock.reason])

    comp.write = write_and_watch
    try:
        demo.loop.configure()
        demo.loop.activate()
        demo.loop.run(max_cycles=n)
    finally:
        demo.close()
    assert "internal" in seen
    assert "observer_nis" not in seen
    assert svc.interlock.name in ("OK", "WARN")


def test_a_real_time_demo_hands_the_gil_to_its_loop_within_the_configured_interval_and_restores_it():
    from controller.bench.demo import build_demo

    before = sys.getswitchinterval()
    cfg = load_config()
    demo = build_demo(cfg, realtime=True, telemetry=False)
    try:
        assert sys.getswitchinterval() == pytest.approx(cfg["service"]["rt_gil_switch_us"] / 1e6)
    finally:
        demo.close()
    assert sys.getswitchinterval() == before
