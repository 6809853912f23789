"""The model extensions: tip payload, flexible joint, friction (docs/model.md, "Extensions").

The equations are checked against a dense solve of the Lagrangian's matrices written out
here, the continuous power balance, finite differences of ``f`` and the friction law's cases;
frequencies against the exact continuum solution are in test/paper/test_continuum.py.
"""

import math

import numpy as np
import pytest

from model_helpers import random_state
from viscobeam_ros.model.parameters import ArmParameters, ParameterError
from viscobeam_ros.model.statespace import (equilibrium, linearize, modal_summary,
                                            quasi_linear, rigid_body_modes)
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.integrators import make_stepper

PAYLOAD = {"payload.mass": 0.4, "payload.inertia": 0.02}
JOINT = {"joint.flexible": True, "joint.stiffness": 300.0, "joint.damping": 0.3}
VISCOUS = {"friction.viscous": 0.05}
COULOMB = {"friction.coulomb": 0.2, "friction.stiction": 0.3}
SMOOTH = {**PAYLOAD, **JOINT, **VISCOUS}
EVERYTHING = {**SMOOTH, **COULOMB}


def make(drive="torque", **values):
    return ArmSystem(ArmParameters().with_values(values), drive)


# -- payload ----------------------------------------------------------------------------------
def test_payload_adds_mass_inertia_and_axial_force():
    base, loaded = make(), make(**PAYLOAD)
    m, j = PAYLOAD["payload.mass"], PAYLOAD["payload.inertia"]
    tip = ArmParameters().beam.hub_radius + ArmParameters().beam.length
    assert loaded.beam.mass[-1] == pytest.approx(base.beam.mass[-1] + m, rel=1e-15)
    assert np.array_equal(loaded.beam.mass[:-1], base.beam.mass[:-1])
    assert loaded.hub_inertia == pytest.approx(base.hub_inertia + m * tip ** 2 + j, rel=1e-14)
    # the payload's centrifugal pull m (r + L) per unit theta'^2 on every segment
    h = ArmParameters().beam.step
    pull = m * tip / h
    extra = loaded.beam.geometric.dense() - base.beam.geometric.dense()
    expected = pull * (2 * np.eye(8) - np.eye(8, k=1) - np.eye(8, k=-1))
    expected[-1, -1] = pull
    assert np.allclose(extra, expected, rtol=1e-12, atol=1e-12 * pull)


def test_rotary_payload_turns_with_the_tip_slope():
    system = make(**PAYLOAD)
    beam = system.beam
    j = PAYLOAD["payload.inertia"]
    # the slope of a quadratic is exact for the second-order one-sided difference
    x = beam.x
    length = x[-1]
    assert beam.tip_slope @ (x - x[0]) ** 2 == pytest.approx(2 * (length - x[0]), rel=1e-12)
    assert beam.tip_slope @ x == pytest.approx(1.0, rel=1e-13)
    # kinetic energy 1/2 J (theta' + w'(L)')^2 is in the mass matrix
    dense = beam.beam_mass.dense()
    assert np.allclose(dense - np.diag(beam.mass), j * np.outer(beam.tip_slope, beam.tip_slope))
    # M_w x = b, so rigid rotation of the undeformed arm needs no deflection
    assert np.allclose(beam.mass_matvec(x), beam.coupling, rtol=1e-12)
    rng = np.random.default_rng(1)
    r = rng.normal(size=beam.n)
    assert np.allclose(beam.mass_solve(r), np.linalg.solve(dense, r), rtol=1e-10)
    assert np.allclose(beam.mass_matvec(r), dense @ r, rtol=1e-13)


def test_rigid_rotation_with_payload_is_exact():
    # a hub torque on the undeformed arm changes its angular momentum at exactly T
    system = make(**PAYLOAD)
    acc = system.accelerations(system.rest_state(), np.array([0.55]))
    momentum_rate = system.hub_inertia * acc[0] + system.beam.coupling @ acc[1:]
    assert momentum_rate == pytest.approx(0.55, rel=1e-12)


# -- layout and refusals --------------------------------------------------------------------
def test_layout_with_a_flexible_joint():
    system = make("motor", **JOINT)
    lay = system.layout
    n = system.beam.n
    assert lay.size == 2 * n + 5 and lay.coordinates == n + 2
    names = lay.names()
    assert names[:3] == ["current", "motor_angle", "theta"]
    assert names[lay.motor_rate] == "motor_angle_dot" and names[lay.omega] == "theta_dot"
    assert names[lay.tip] == f"w_{n}" and names[-1] == f"w_dot_{n}"
    assert (lay.output_angle, lay.output_rate) == (lay.motor_angle, lay.motor_rate)
    assert linearize(system).state_names == tuple(names)
    rigid = make("motor").layout
    assert (rigid.output_angle, rigid.output_rate) == (rigid.theta, rigid.omega)
    assert rigid.motor_angle is None and rigid.motor_rate is None
    x = system.rest_state(0.7)
    assert x[lay.motor_angle] == x[lay.theta] == 0.7


@pytest.mark.parametrize("values, drive, words", [
    ({"friction.coulomb": 0.5, "friction.stiction": 0.2}, "torque", "friction.stiction"),
    ({"payload.mass": 101.0}, "torque", "payload.mass.*100 times the link"),
    ({"payload.inertia": 0.2, "beam.mass_per_length": 1e-3}, "motor", "payload.inertia"),
    ({"joint.flexible": True}, "prescribed", "free hub"),
    ({"joint.flexible": True, "motor.rotor_inertia": 0.0}, "motor", "motor.rotor_inertia"),
])
def test_impossible_combinations_are_refused_by_name(values, drive, words):
    with pytest.raises(ParameterError, match=words):
        make(drive, **values)


def test_central_difference_refuses_set_valued_friction():
    with pytest.raises(ParameterError, match="central-difference.*friction.coulomb"):
        make_stepper(make(**COULOMB), 1e-4, "central-difference")
    make_stepper(make(**SMOOTH), 1e-5, "central-difference")   # viscous friction is fine


# -- equations of motion ----------------------------------------------------------------------
def dense_accelerations(system, x, u):
    """The Lagrangian's equations written out densely: M(q) q'' = Q (no Coulomb friction)."""
    lay, beam = system.layout, system.beam
    w, om, wd = x[lay.w], x[lay.omega], x[lay.wdot]
    s, k = beam.spin.dense(), beam.stiffness.dense()
    hub = om * 0.0 - 2 * om * wd @ s @ w
    forces = [om ** 2 * s @ w - k @ (w + beam.damping_factor * wd)]
    actuator = system.params.motor.torque_gain * x[0] if lay.has_current else u[0]
    disturbance = u[1] if lay.has_current else 0.0
    c_v = system.params.friction.viscous
    if lay.flexible_joint:
        twist = x[lay.motor_angle] - x[lay.theta]
        slip = x[lay.motor_rate] - om
        joint = system.params.joint.stiffness * twist + system.params.joint.damping * slip
        motor = actuator - joint - c_v * x[lay.motor_rate]
        rhs = np.concatenate(([motor, hub + joint + disturbance], *forces))
    else:
        rhs = np.concatenate(([hub + actuator + disturbance - c_v * om], *forces))
    return np.linalg.solve(system.mass_matrix(w), rhs)


@pytest.mark.parametrize("drive", ["motor", "torque"])
@pytest.mark.parametrize("values", [PAYLOAD, JOINT, SMOOTH, VISCOUS])
def test_accelerations_solve_the_dense_equations(drive, values):
    system = make(drive, **values)
    rng = np.random.default_rng(5)
    for _ in range(5):
        x, u = random_state(system, rng), rng.normal(size=system.n_inputs)
        assert np.allclose(system.accelerations(x, u), dense_accelerations(system, x, u),
                           rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("drive", ["motor", "torque"])
@pytest.mark.parametrize("values", [SMOOTH, EVERYTHING])
def test_power_balance_of_the_continuous_equations(drive, values):
    """dE/dt along f = P_in - D_eta - D_R - D_joint - D_friction (sliding states)."""
    system = make(drive, **values)
    rng = np.random.default_rng(6)
    for _ in range(5):
        x, u = random_state(system, rng), rng.normal(size=system.n_inputs)
        dx = system.f(0.0, x, u)
        eps = 1e-6 / np.max(np.abs(dx))
        de_dt = (system.energy(x + eps * dx) - system.energy(x - eps * dx)) / (2 * eps)
        parts = system.dissipation_parts(x)
        expected = system.input_power(x, u) - sum(parts.values())
        assert system.dissipation(x) == pytest.approx(sum(parts.values()), rel=1e-14)
        assert all(p >= 0.0 for p in parts.values())
        scale = abs(system.energy(x)) * np.max(np.abs(dx)) + abs(expected)
        assert de_dt == pytest.approx(expected, abs=1e-7 * scale)


def test_friction_law_sticks_below_breakaway_and_slides_against_coulomb():
    system = make(**COULOMB)
    assert system.friction_torque(0.0, 0.25) == -0.25          # held: cancels the torque
    assert system.friction_torque(0.0, -0.3) == 0.3            # up to the breakaway torque
    assert system.friction_torque(0.0, 0.31) == -0.2           # beyond it: Coulomb
    assert system.friction_torque(1e-9, 5.0) == -0.2           # sliding: Coulomb only
    assert system.friction_torque(-2.0, 5.0) == 0.2
    viscous = make(**COULOMB, **VISCOUS)
    assert viscous.friction_torque(2.0, 0.0) == pytest.approx(-0.2 - 0.1)
    # held hub: with a torque below breakaway the acceleration is exactly zero
    acc = system.accelerations(system.rest_state(), np.array([0.29]))
    assert acc[0] == 0.0 and np.all(acc[1:] == 0.0)
    assert system.accelerations(system.rest_state(), np.array([0.31]))[0] > 0.0


@pytest.mark.parametrize("drive", ["motor", "torque"])
def test_quasi_linear_form_reproduces_f(drive):
    system = make(drive, **SMOOTH)
    rng = np.random.default_rng(7)
    for _ in range(3):
        x, u = random_state(system, rng), rng.normal(size=system.n_inputs)
        a, b = quasi_linear(system, x)
        scale = np.abs(a) @ np.abs(x) + np.abs(b) @ np.abs(u)
        assert np.all(np.abs(a @ x + b @ u - system.f(0.0, x, u)) <= 1e-10 * scale + 1e-12)


@pytest.mark.parametrize("drive", ["motor", "torque"])
@pytest.mark.parametrize("omega", [0.0, 4.0])
def test_linearize_matches_finite_differences(drive, omega):
    system = make(drive, **EVERYTHING)
    model = linearize(system, omega)
    x0, u0 = np.asarray(model.x_eq), np.asarray(model.u_eq)
    if omega == 0.0:
        # at rest the Coulomb torque is set-valued; linearise the sliding law's viscous part
        system = make(drive, **SMOOTH)
    f0 = system.f(0.0, x0, u0)
    assert np.allclose(f0[system.layout.v], 0.0, atol=1e-12)     # an equilibrium
    jac = np.empty_like(np.asarray(model.A))
    for k in range(x0.size):
        step = 1e-6 * max(1.0, abs(x0[k]))
        e = np.zeros(x0.size)
        e[k] = step
        jac[:, k] = (system.f(0.0, x0 + e, u0) - system.f(0.0, x0 - e, u0)) / (2 * step)
    scale = np.abs(np.asarray(model.A)).max(axis=1, keepdims=True) + 1.0
    assert np.all(np.abs(jac - model.A) <= 1e-6 * scale)


@pytest.mark.parametrize("drive", ["motor", "torque"])
def test_equilibrium_pays_the_friction(drive):
    system = make(drive, **COULOMB, **VISCOUS, **JOINT)
    x, u = equilibrium(system, 3.0)
    dx = system.f(0.0, x, u)
    lay = system.layout
    assert dx[lay.theta] == 3.0 and dx[lay.motor_angle] == 3.0
    assert np.allclose(np.delete(dx, [lay.theta, lay.motor_angle]), 0.0, atol=1e-12)
    torque = 0.2 + 0.05 * 3.0
    if drive == "torque":
        assert u[0] == pytest.approx(torque)
    else:
        gain = system.params.motor.torque_gain
        assert x[0] == pytest.approx(torque / gain)
        assert u[0] == pytest.approx(gain * 3.0 + system.params.motor.resistance * x[0])


def test_free_arm_with_a_flexible_joint_has_one_exact_rigid_mode():
    # the torque-driven arm turns as a whole (phi = theta); nothing else is a zero mode
    system = make("torque", **{**JOINT, "joint.damping": 0.0, "beam.viscosity": 0.0})
    model = linearize(system)
    assert rigid_body_modes(model) == 2             # angle and rate of the rigid rotation
    modes = modal_summary(model)
    assert all(m.oscillatory for m in modes) and len(modes) == system.beam.n + 1
    # the lowest is the joint mode, near the two-inertia value for this stiff Table 1 link
    two_inertia = math.sqrt(300.0 * (1 / system.motor_inertia + 1 / system.hub_inertia))
    assert modes[0].frequency == pytest.approx(two_inertia, rel=0.02)
