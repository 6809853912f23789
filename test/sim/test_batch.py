"""simulate_batch against one simulate per arm: bit for bit, on both batched paths.

Arms of one parameter set share one step program and run as a block (sim/block.py, the
tabulated map without set-valued friction); the others (set-valued friction, the banded
map, different parameters) run one program per arm (kernels.run_batch).  Either way each
arm's recorded rows, states, counters and energy flows are those of its own run.
"""

import numpy as np
import pytest

from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim import block
from viscobeam_ros.sim.batch import simulate_batch
from viscobeam_ros.sim.integrators import IntegrationError
from viscobeam_ros.sim.signals import SpinUpProfile, TorquePulse, VoltageSquare
from viscobeam_ros.sim.simulator import simulate

PAYLOAD = {"payload.mass": 0.4, "payload.inertia": 0.02}
JOINT = {"joint.flexible": True, "joint.stiffness": 300.0, "joint.damping": 0.3,
         "friction.viscous": 0.02}
FRICTION = {"friction.coulomb": 0.05, "friction.stiction": 0.08}
#: More arms than one tile of the block, so that tiles and their last partial tile run.
ARMS = block.ARM_TILE + 3
DURATION = 0.3


def signals(drive, count):
    amplitudes = np.linspace(0.1, 1.0, count)
    if drive == "torque":
        return [TorquePulse(float(a), 0.1) for a in amplitudes]
    if drive == "prescribed":
        return [SpinUpProfile(float(4.0 * a), 0.1) for a in amplitudes]
    return [VoltageSquare(float(4.0 * a), 0.1) for a in amplitudes]


def assert_same(batched, single):
    assert np.array_equal(batched.data, single.data)
    assert np.array_equal(batched.states, single.states)
    assert batched.extras["stats"] == single.extras["stats"]      # steps and iterations


@pytest.mark.parametrize("drive, integrator, values, substeps", [
    ("torque", "exponential", {}, 1),
    ("torque", "midpoint", PAYLOAD, 1),
    ("motor", "exponential", JOINT, 2),
    ("motor", "midpoint", JOINT, 1),
    ("prescribed", "midpoint", {}, 1),
])
def test_arms_of_one_program_run_as_a_block_bit_for_bit(drive, integrator, values,
                                                        substeps):
    params = ArmParameters().with_values({"beam.segments": 8, **values})
    arms = signals(drive, ARMS)
    together = simulate_batch([params] * ARMS, arms, DURATION, 1e-3, integrator, substeps,
                              keep_states=True)
    for result, signal in zip(together, arms):
        single = simulate(ArmSystem(params, drive), signal, DURATION, 1e-3, integrator,
                          substeps)
        assert_same(result, single)


@pytest.mark.parametrize("values, segments", [(FRICTION, 8), ({}, 70)])
def test_arms_outside_the_block_run_one_program_each_bit_for_bit(values, segments):
    # set-valued friction and the banded map (n > 64) are not block programs
    params = ArmParameters().with_values({"beam.segments": segments, **values})
    arms = signals("torque", 3)
    for result, signal in zip(simulate_batch([params] * 3, arms, DURATION, 1e-3,
                                             keep_states=True), arms):
        assert_same(result, simulate(ArmSystem(params, "torque"), signal, DURATION, 1e-3))


def test_arms_of_different_parameters_and_shared_ones_mix():
    base = ArmParameters().with_values({"beam.segments": 8})
    soft = base.with_values({"beam.viscosity": 40.0})
    params = [base, soft, base, base, soft]
    arms = signals("torque", len(params))
    together = simulate_batch(params, arms, DURATION, 1e-3)
    for result, p, signal in zip(together, params, arms):
        assert np.array_equal(result.data,
                              simulate(ArmSystem(p, "torque"), signal, DURATION, 1e-3).data)


def test_a_failing_arm_of_a_block_fails_alone():
    # a very soft link: the large torque makes its rotational-force iteration diverge
    # (test_kernels.py), the small ones run on
    params = ArmParameters().with_values({"beam.segments": 8, "beam.youngs_modulus": 1e4})
    arms = [TorquePulse(0.01, 1.0), TorquePulse(1e3, 1.0), TorquePulse(0.02, 1.0)]
    together = simulate_batch([params] * 3, arms, 0.1, 1e-3, "midpoint")
    assert isinstance(together[1], IntegrationError)
    assert "rotational forces diverged" in str(together[1])
    for k in (0, 2):
        single = simulate(ArmSystem(params, "torque"), arms[k], 0.1, 1e-3, "midpoint")
        assert np.array_equal(together[k].data, single.data)
