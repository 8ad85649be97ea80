"""A stalled plant node catching up with the clock (plant_sim/hil/can_node.py ``catch_up``, used by
``run_realtime`` and by the fault-matrix rig's plant stall): it stays on the clock, and its simulated
drivers apply every setpoint received during the stall in the period of its bus timestamp, as separate
driver devices would, not all at once at the catch-up."""
import pytest

from controller.bench.faults_matrix import WARMUP_CYCLES, Rig
from controller.config import load_config
from plant_sim.sim.engine import Plant


@pytest.fixture(scope="module")
def plant():
    return Plant.from_config(load_config())


def test_a_plant_stall_in_the_fault_matrix_rig_leaves_the_plant_on_the_loop_clock(plant):
    rig = Rig(load_config(), plant=plant)
    try:
        rig.run(WARMUP_CYCLES)
        ahead = rig.node.t - rig.now()
        rig.at(rig.k + 10, lambda r: setattr(r, "stall_left", 15))   # in the middle of a run of the loop
        rig.run(60)
        assert rig.node.t - rig.now() == pytest.approx(ahead, abs=1e-9), \
            f"the plant is {(rig.node.t - rig.now() - ahead) / rig.period:.0f} periods off the loop's clock"
    finally:
        rig.close()
