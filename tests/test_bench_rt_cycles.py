"""benchmarks/bench_rt_cycles.py's judgement of a run, on hand-made run documents: only what the PLC side
saw after the service armed counts, every TRIP and FAULT is counted by reason, and a run is clean only
without any of them."""
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def bench():
    spec = importlib.util.spec_from_file_location("bench_rt_cycles", ROOT / "benchmarks" / "bench_rt_cycles.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def doc(changes, rejects=None, eta=0.05):
    return {"plant": {"record": {"interlock": changes, "max_abs_eta": eta, "t_max_abs_eta": 12.0},
                      "run": {"late": 0, "skipped": 0}},
            "service": {"io": {"codec_rejects": rejects or {}}, "loop": {"overruns": 3, "skipped_periods": 4}},
            "wall_s": 120.04}


def test_trips_and_faults_before_arming_do_not_count_and_those_after_are_counted_by_reason():
    b = bench()
    before = [[0.0, "STARTUP", "startup"], [0.1, "FAULT", "input_stale"], [0.5, "OK", "none"]]
    a = b.judge(doc(before + [[64.46, "TRIP", "eta_predicted"]]))
    c = b.judge(doc(before + [[79.8, "FAULT", "driver_tracking"], [80.0, "OK", "none"],
                              [90.0, "FAULT", "driver_tracking"]]))
    d = b.judge(doc(before))
    assert a["trip_fault"] == [[64.46, "TRIP", "eta_predicted"]] and d["trip_fault"] == []
    for o, clean in ((a, False), (c, False), (d, True)):
        o.update(passed=True, clean=clean)
    s = b.summarise([a, c, d])
    assert (s["runs"], s["clean_runs"], s["trips"], s["faults"]) == (3, 1, 1, 2)
    assert s["reasons"] == {"FAULT driver_tracking": 2, "TRIP eta_predicted": 1}


def test_a_run_that_never_armed_has_no_trip_fault_list_but_is_marked_not_armed():
    o = bench().judge(doc([[0.0, "STARTUP", "startup"], [1.0, "FAULT", "input_stale"]]))
    assert o["armed"] is False and o["trip_fault"] == []


def test_the_setpoints_lead_before_the_plants_burst_and_the_periods_without_one_come_from_the_bus_log(tmp_path):
    # plant bursts every 2 ms at 10.000, 10.002, ...; setpoints 0.4 ms before each, one missing, one doubled
    lines = []
    for k in range(6):
        tb = 10.0 + 0.002 * k
        lines.append(f"({tb:.6f}) vcan0 100#0011223344 R")
        if k in (1, 2, 4):
            lines.append(f"({tb + 0.0016:.6f}) vcan0 020#00112233 R")
        if k == 2:
            lines.append(f"({tb + 0.0018:.6f}) vcan0 020#00112233 R")
    log = tmp_path / "bus.log"
    log.write_text("\n".join(lines) + "\n")
    lead = bench().setpoint_lead(log)
    assert 0.2 <= lead["p1"] < 0.21 and lead["p50"] == 0.4 and lead["periods"] == 5
    assert (lead["periods_without"], lead["periods_with_more"]) == (2, 1)
