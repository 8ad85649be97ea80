"""The demo's harness around the service: the simulated hoist keeps moving while the controller stalls."""
from __future__ import annotations

from types import SimpleNamespace

from controller.bench.demo import DemoComponents


class _Node:
    def __init__(self):
        self.steps = 0
        self.sample = [0.0]

    def start(self):
        pass

    def step(self):
        self.steps += 1


def test_the_demo_plant_advances_by_every_period_an_overrun_skipped_so_the_encoder_integral_stays_true():
    node = _Node()
    service = SimpleNamespace(loop_sample=SimpleNamespace(grid_index=0), interlock=None)
    comp = DemoComponents(service, node, 0.002, 0)
    for grid in (0, 1, 2, 6, 7):       # the loop skipped periods 3, 4, 5 after an overrun
        service.loop_sample.grid_index = grid
        comp.before_read()
        comp.after_write()
    assert node.steps == 7             # the plant's time is the loop's grid, not its cycle count


def test_the_service_clock_of_the_demo_is_the_plants_so_a_skipped_period_has_passed_for_both():
    node = _Node()
    service = SimpleNamespace(loop_sample=SimpleNamespace(grid_index=0), interlock=None)
    comp = DemoComponents(service, node, 0.002, 8)
    seen = []
    for grid in (0, 1, 2, 6, 7):
        service.loop_sample.grid_index = grid
        comp.before_read()
        seen.append(comp.now())
        comp.after_write()
    # input staleness and interlock times run on this clock: a stall of 3 periods is 6 ms, not 2 ms
    assert seen == [0.0, 0.002, 0.004, 0.012, 0.014]
    assert comp.k == 5 and comp.p == 7


def _run_with_a_lost_period(monkeypatch, t_trip: float, sleeps: int):
    """The simulated-clock demo whose loop wakes 2 periods late ``sleeps`` times from trip time t_trip."""
    from controller.bench import demo as demo_mod
    from controller.config import load_config
    from controller.runtime import SimulatedClock

    cfg = load_config(None)
    period = 1.0 / cfg["service"]["control_rate_hz"]
    p_ns = int(round(period * 1e9))
    k0 = int(round((2.0 + t_trip) / period))   # 2 s at rest before the departure (idle_s)

    class LateClock(SimulatedClock):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.set_wake_jitter(lambda i: 2 * p_ns if k0 <= i < k0 + sleeps else 0)

    monkeypatch.setattr(demo_mod, "SimulatedClock", LateClock)
    return demo_mod.run_demo(cfg, seconds=t_trip + 1.0, realtime=False, telemetry=False)


def test_a_demo_loop_that_loses_its_period_latches_fault_at_the_instant_the_plc_begins_its_stop(monkeypatch):
    doc = _run_with_a_lost_period(monkeypatch, 10.0, 25)
    v = doc["verdict"]
    il = v["interlock"]
    assert (il["worst_state"], il["worst_reason"]) == ("FAULT", "overrun_burst")
    # one clock in the verdict: the latch, the PLC's stop and the peak are trip times (t = 0 at departure)
    assert il["worst_at_s"] == v["plc_stop_t"]
    # within the burst that began at 10 s (overrun_limit skipped periods within overrun_window_s)
    assert 10.0 < il["worst_at_s"] <= 10.1
    assert il["transitions"][0]["t_s"] == -2.0       # the start-up, at rest before the departure
    assert doc["cycles"] + doc["loop"]["skipped_periods"] == doc["periods"] == int(round(13.0 / 0.002))


def test_the_demo_refuses_rt_with_the_simulated_clock_and_names_both_flags(capsys):
    from controller.cli import main

    assert main(["demo", "--rt", "--fast", "--seconds", "1"]) != 0
    err = capsys.readouterr().err
    assert "--rt" in err and "--fast" in err
