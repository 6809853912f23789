"""The exact continuum frequencies (paper/continuum.py) and the extension studies.

The continuum solver is checked against published numbers first (Blevins' cantilever and
tip-mass roots, the free-hub root of docs/paper-notes.md), then used as the independent
reference of the finite differences with payload and flexible joint.
"""

import math

import numpy as np
import pytest

from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.paper import extensions as ext
from viscobeam_ros.paper.common import CANTILEVER_ROOTS, FREE_HUB_ROOT, QUICK
from viscobeam_ros.paper.continuum import ContinuumArm, frequencies, two_inertia_frequency
from viscobeam_ros.paper.validation import validation_rows
from viscobeam_ros.paper.validation_extensions import TIP_MASS_TABLE


def test_cantilever_and_free_hub_roots_are_the_published_ones():
    # Blevins Table 8-1 to its 7 digits; the free hub (I_H / I_b = 0.042) to 5
    assert np.allclose(ContinuumArm().roots(4), CANTILEVER_ROOTS[:4], rtol=0, atol=6e-7)
    free = ContinuumArm.from_parameters(ArmParameters()).roots(1)[0]
    assert free == pytest.approx(FREE_HUB_ROOT, abs=5e-5)
    # a hub too heavy to turn is a clamp
    heavy = ContinuumArm(radius=0.075, hub_inertia=1e9).roots(2)
    assert np.allclose(heavy, CANTILEVER_ROOTS[:2], atol=1e-6)


@pytest.mark.parametrize("ratio, table", TIP_MASS_TABLE.items())
def test_tip_mass_roots_are_the_tabulated_ones(ratio, table):
    assert ContinuumArm(tip_mass=ratio).roots(1)[0] == pytest.approx(table, abs=5e-5)


def test_rotary_inertia_lowers_and_huge_joint_stiffness_restores():
    plain = ContinuumArm(tip_mass=1.0).roots(3)
    rotary = ContinuumArm(tip_mass=1.0, tip_inertia=0.1).roots(3)
    assert np.all(rotary < plain)                         # more inertia, lower frequencies
    # a joint stiff enough is rigid: the motor side joins the hub
    params = ArmParameters().with_values({"joint.flexible": True, "joint.stiffness": 1e12})
    side = 144 * 8e-4
    stiff = frequencies(params, 3, motor_side=side)
    rigid = frequencies(ArmParameters().with_values({"hub.inertia": 0.0174 + side}), 3)
    assert np.allclose(stiff, rigid, rtol=1e-6)


def test_joint_mode_of_a_stiff_link_is_the_two_inertia_one():
    params = ArmParameters().with_values({"joint.flexible": True, "joint.stiffness": 5.0,
                                          "beam.youngs_modulus": 1e10, "payload.mass": 0.3})
    side = 144 * 8e-4
    hub = 0.0174 + ((1.075) ** 3 - 0.075 ** 3) / 3 + 0.3 * 1.075 ** 2
    first = frequencies(params, 1, motor_side=side)[0]
    assert first == pytest.approx(two_inertia_frequency(5.0, side, hub), rel=1e-6)


@pytest.mark.parametrize("values, clamped", [
    ({"payload__mass": 1.0, "payload__inertia": 0.1}, True),
    ({"payload__mass": 0.5, "payload__inertia": 0.02}, False),
    ({"payload__mass": 0.5, "joint__flexible": True, "joint__stiffness": 500.0}, False),
])
def test_finite_differences_converge_at_second_order_to_the_continuum(values, clamped):
    params = ext.model(**values)
    exact = ext.continuum(params, clamped)
    fd = {n: (ext.clamped_frequencies(params, n) if clamped
              else ext.state_space_frequencies(params, n)) for n in (16, 32)}
    # the measured error at n = 32 is below 3.6e-3 for modes 1-3 of these cases (the largest:
    # mode 3 of the clamped rotary payload), and 1.1e-3 for modes 1-2
    assert np.allclose(fd[32], exact, rtol=4e-3)
    assert np.allclose(fd[32][:2], exact[:2], rtol=1.5e-3)
    order = ext.observed_order(fd, exact)
    assert np.all(np.abs(order - 2.0) < 0.3), order


def test_extension_validation_rows_pass_at_the_quick_settings():
    rows = validation_rows(QUICK, ["payload", "joint", "friction", "extended-energy"])
    failed = [(r.case, r.quantity, r.error, r.tolerance) for r in rows if not r.passed]
    assert not failed
    assert len(rows) >= 30 and all(math.isfinite(r.computed) for r in rows)
