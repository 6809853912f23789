"""The Stepper protocol (sim/stepper.py): what every integrator provides, and that the
simulator and the batched runs need nothing else (docs/model.md, "Integrators")."""

import numpy as np
import pytest

from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.batch import simulate_batch
from viscobeam_ros.sim.compiled import CompiledProgram
from viscobeam_ros.sim.integrators import make_stepper
from viscobeam_ros.sim.signals import TorquePulse
from viscobeam_ros.sim.simulator import simulate
from viscobeam_ros.sim.stepper import Stepper

SYSTEM = ArmSystem(ArmParameters().with_values({"beam.segments": 4}), "torque")
#: A step the explicit scheme is stable at for this beam (its limit: 8.3e-4 s).
EXPLICIT_DT = 1e-4


@pytest.mark.parametrize("integrator, engine, compiled", [
    ("exponential", "compiled", True), ("exponential", "numpy", False),
    ("midpoint", "compiled", True), ("midpoint", "numpy", False),
    ("central-difference", "numpy", False),
])
def test_every_stepper_is_a_stepper_with_its_program(integrator, engine, compiled):
    stepper = make_stepper(SYSTEM, 1e-3, integrator, 2, engine)
    assert isinstance(stepper, Stepper)
    assert (stepper.name, stepper.engine, stepper.dt, stepper.substeps) == \
        (integrator, engine, 1e-3, 2)
    assert isinstance(stepper.program, CompiledProgram) if compiled else \
        stepper.program is None


@pytest.mark.parametrize("integrator, dt", [("exponential", 1e-3),
                                            ("central-difference", EXPLICIT_DT)])
def test_a_fresh_stepper_starts_as_built(integrator, dt):
    stepper = make_stepper(SYSTEM, dt, integrator)
    flows = stepper.enable_energy_ledger()
    stepper.advance(SYSTEM.rest_state(), [0.5])
    other = stepper.fresh()
    assert other.stats.steps == 0 and other.flows is None
    assert stepper.stats.steps == 1 and flows.input_work > 0.0     # the original kept its own
    other.enable_energy_ledger()
    again = make_stepper(SYSTEM, dt, integrator)
    again.enable_energy_ledger()
    assert np.array_equal(other.advance(SYSTEM.rest_state(), [0.5]),
                          again.advance(SYSTEM.rest_state(), [0.5]))


def test_explicit_arms_of_one_parameter_set_run_in_a_batch():
    """Equal parameter sets share one set-up (``Simulator.clone``: ``Stepper.fresh``);
    the explicit scheme's arms run one by one and give :func:`simulate`'s rows."""
    params = SYSTEM.params
    arms = [TorquePulse(0.2, 1e-3), TorquePulse(0.4, 1e-3)]
    together = simulate_batch([params, params], arms, 2e-3, EXPLICIT_DT,
                              "central-difference")
    for result, signal in zip(together, arms):
        single = simulate(SYSTEM, signal, 2e-3, EXPLICIT_DT, "central-difference")
        assert np.array_equal(result.data, single.data)
