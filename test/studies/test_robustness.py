"""LQG on the extended plant (payload, flexible joint) and its payload robustness study."""

from pathlib import Path

import numpy as np
import pytest

from viscobeam_ros.control.closed_loop import closed_loop, manoeuvre_metrics
from viscobeam_ros.control.controllers import LQGController
from viscobeam_ros.studies.robustness import (STUDY_EXTENSIONS, STUDY_PAYLOADS, loop_is_stable,
                                              loop_matrix, payload_robustness,
                                              robustness_markdown)
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model.system import ArmSystem

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def design_plant():
    return load_config(REPO / "config" / "soft_arm.yaml").with_values(STUDY_EXTENSIONS)


def test_lqg_designs_on_the_extended_model_and_reaches_the_target(design_plant):
    controller = LQGController(design_plant)
    assert "motor_angle" in controller.model.state_names
    result = closed_loop(ArmSystem(design_plant), controller, 1.0, 6.0)
    metrics = manoeuvre_metrics(result.t, result.theta, result.tip_deflection, result.voltage,
                                1.0, 4.0)
    # the designed-for plant (docs/control.md: settled at 2.2 s, 6.6e-6 of the step off at
    # 6 s, 0.022 mm residual RMS)
    assert metrics.final_error < 1e-3 and metrics.settling_time < 3.0
    assert metrics.residual_rms < 1e-4


def test_separation_principle_checks_the_loop_matrix(design_plant):
    # for the plant it was designed on, the loop's eigenvalues are the regulator's and the
    # estimator's (separation principle): an independent check of loop_is_stable's matrix
    controller = LQGController(design_plant)
    a = np.asarray(controller.model.A)
    bv = np.asarray(controller.model.B)[:, 0]
    c = np.asarray(controller.model.C)
    expected = np.concatenate((np.linalg.eigvals(a - np.outer(bv, controller.gain)),
                               np.linalg.eigvals(a - controller.estimator_gain @ c @ a)))
    twin = LQGController(design_plant)
    assert loop_is_stable(controller, twin)
    n = a.shape[0]
    closed = loop_matrix(controller, twin)
    assert closed.shape == (2 * n, 2 * n)
    got = np.sort_complex(np.linalg.eigvals(closed))
    assert np.allclose(got, np.sort_complex(expected), atol=1e-9)


def test_off_design_payloads_degrade_the_fixed_design(design_plant):
    rows = payload_robustness(design_plant, (0.1, 0.3))
    design, heavy = rows
    assert design.payload == design.design_payload == 0.1
    # designed for: the fixed and the redesigned controller are the same one
    assert design.fixed.residual_rms == pytest.approx(design.matched.residual_rms, rel=1e-12)
    assert design.stable and heavy.stable
    # three times the payload: much more residual vibration than the redesigned LQG leaves
    # (measured 2.7 mm against 0.39 mm)
    assert heavy.fixed.residual_rms > 3.0 * heavy.matched.residual_rms
    assert heavy.fixed.overshoot > design.fixed.overshoot
    table = robustness_markdown(rows)
    assert "0.1 kg (design)" in table and table.count("\n") == 4


def test_control_doc_carries_the_generated_table():
    text = (REPO / "docs" / "control.md").read_text(encoding="utf-8")
    begin, end = "<!-- lqg-robustness -->\n", "<!-- /lqg-robustness -->"
    table = text.split(begin)[1].split(end)[0]
    rows = [line for line in table.splitlines() if line.startswith("| ") and " kg" in line]
    assert [float(r.split("|")[1].split()[0]) for r in rows] == list(STUDY_PAYLOADS)


def test_feedforward_carries_the_joint_twist(design_plant):
    # quasi-static motion of the flexible-joint arm: the motor side accelerates with the hub,
    # ahead of it by the twist whose spring torque accelerates the hub side
    from viscobeam_ros.control.trajectory import Feedforward, ReferenceSample
    system = ArmSystem(design_plant)
    lay = system.layout
    feedforward = Feedforward(system)
    ref = ReferenceSample(0.3, 0.8, 2.0, 0.0)
    x = feedforward.state(ref)
    dx = system.f(0.0, x, np.array([feedforward.voltage(ref), 0.0]))
    assert dx[lay.motor_rate] == pytest.approx(2.0, rel=1e-12)
    # the hub row (the link's quasi-static rates are left out: 2e-4 relative)
    assert dx[lay.omega] == pytest.approx(2.0, rel=1e-3)
    assert dx[0] == pytest.approx(0.0, abs=1e-9)           # the current holds its value
    twist = x[lay.motor_angle] - x[lay.theta]
    torque = STUDY_EXTENSIONS["joint.stiffness"] * twist
    # the joint torque accelerates the hub side's rigid inertia (within the link's lag)
    assert torque == pytest.approx(system.hub_inertia * 2.0, rel=0.05)
    rest = feedforward.state(ReferenceSample(1.0, 0.0, 0.0, 0.0))
    assert rest[lay.motor_angle] == rest[lay.theta] == 1.0 and np.count_nonzero(rest) == 2
