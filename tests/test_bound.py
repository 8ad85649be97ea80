"""The bound (controller/study/bound.py): its evaluator against the closed loop, its optimiser against
brute force on a reduced problem, and the `hoistctl bound --json` contract."""
from __future__ import annotations

import json

import numpy as np
import pytest

from controller.config import load_config
from plant_sim.sim.engine import Plant


@pytest.fixture(scope="module")
def plant():
    return Plant.from_config(load_config())


def test_replaying_a_laws_current_commands_reproduces_its_closed_loop_run_exactly(plant):
    from controller.study.bound import CurrentReplay
    from controller.study.closed_loop import simulate_closed_loop
    from controller.study.mrd_strategies import make_strategy

    res = simulate_closed_loop(plant, make_strategy("BLF-MRD-FT", plant.cfg), record_every=1, t_end=8.0)
    cmds = np.column_stack([res.data["I1_cmd"][1:], res.data["I2_cmd"][1:]])
    replay = CurrentReplay(plant)
    eta = np.empty(cmds.shape[0])
    peak = replay.advance(replay.start(), 0, cmds, eta)
    # the same plant, drivers and amplitude estimates step for step: identical to rounding
    assert np.max(np.abs(eta - res.data["eta"][1:])) < 1e-12
    assert peak == pytest.approx(np.max(np.abs(res.data["eta"][1:])), abs=1e-12)


def test_the_optimiser_finds_the_brute_force_optimum_of_a_one_segment_window(plant):
    from controller.study.bound import CurrentReplay, WindowProblem, optimise

    replay = CurrentReplay(plant)
    # reduced problem: both currents constant over one 0.5 s window in the start transient, zero elsewhere
    prob = WindowProblem(replay, np.zeros((replay.nsteps, 2)), 2.5, 1, 0.5, 0.2)
    grid = np.linspace(0.0, replay.Imax, 5)
    J = np.array([[prob(np.array([a, b])) for b in grid] for a in grid])
    x0 = np.array([0.9 * replay.Imax, 0.1 * replay.Imax])
    assert prob(x0) - J.min() > 1e-3  # the start is far from optimal: the search has work to do
    u, J_opt = optimise(prob, x0, max_evaluations=120)
    assert J_opt <= J.min() + 1e-6
    assert prob(u) == pytest.approx(J_opt, abs=1e-12)
    assert np.all((u >= 0.0) & (u <= replay.Imax))


def test_hoistctl_bound_prints_the_documented_json_keys_and_never_exceeds_its_reference_law(capsys):
    from controller.cli import main

    assert main(["bound", "--json", "--max-evaluations", "12", "--before", "0.4", "--after", "0.2"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("J_eta_max_bound", "method", "window_s", "evaluations", "wall_s"):
        assert key in doc
    assert doc["J_eta_max_bound"] <= doc["J_eta_max_reference"] + 1e-12
    assert doc["J_eta_max_reference_replayed"] == pytest.approx(doc["J_eta_max_reference"], abs=1e-12)
    assert doc["window_s"][1] - doc["window_s"][0] == pytest.approx(0.6)


def test_hoistctl_bound_refuses_a_window_shorter_than_one_segment_naming_the_flags(capsys):
    from controller.cli import main

    assert main(["bound", "--segment", "0.5", "--before", "0.1", "--after", "0.1"]) == 2
    assert "--before + --after = 0.2 s: must hold at least one --segment (0.5 s)" in capsys.readouterr().err
