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
