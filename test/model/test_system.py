"""The coupled ODE: equations of motion, energy consistency, the motor alone."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from model_helpers import random_state
from viscobeam_ros.model.motor import DCMotor
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem

CASES = [(drive, stiff, stencil) for drive in ("motor", "torque")
         for stiff in (True, False) for stencil in ("central", "paper")]


def make(drive, stiff=True, stencil="central", **values):
    values.update({"model.geometric_stiffening": stiff, "model.stencil": stencil})
    return ArmSystem(ArmParameters().with_values(values), drive)


def random_input(system, rng):
    return rng.normal(size=system.n_inputs) * 3


@pytest.mark.parametrize("drive,stiff,stencil", CASES)
def test_accelerations_solve_the_dense_equations(drive, stiff, stencil):
    system = make(drive, stiff, stencil)
    beam, lay = system.beam, system.layout
    rng = np.random.default_rng(2)
    for _ in range(5):
        x, u = random_state(system, rng), random_input(system, rng)
        w, om, wd = x[lay.w], x[lay.omega], x[lay.wdot]
        mass = beam.mass_matrix(w, system.hub_inertia - beam.rigid_inertia)
        s, k = beam.spin.dense(), beam.stiffness.dense()
        rhs = np.concatenate(([system.external_hub_torque(x, u) - 2 * om * wd @ s @ w],
                              om ** 2 * s @ w - k @ (w + beam.damping_factor * wd)))
        assert np.allclose(system.accelerations(x, u), np.linalg.solve(mass, rhs),
                           rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("drive,stiff,stencil", CASES)
def test_power_balance_of_the_continuous_equations(drive, stiff, stencil):
    """dE/dt along f equals input power minus dissipation: the equations are Lagrangian."""
    system = make(drive, stiff, stencil)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, u = random_state(system, rng), random_input(system, rng)
        dx = system.f(0.0, x, u)
        eps = 1e-6 / np.max(np.abs(dx))
        de_dt = (system.energy(x + eps * dx) - system.energy(x - eps * dx)) / (2 * eps)
        expected = system.input_power(x, u) - system.dissipation(x)
        # central difference of a smooth function: O(eps^2) plus rounding of E / eps
        scale = abs(system.energy(x)) * np.max(np.abs(dx)) + abs(expected)
        assert de_dt == pytest.approx(expected, abs=1e-7 * scale)


def test_dissipation_is_non_negative_and_zero_without_damping():
    rng = np.random.default_rng(4)
    system = make("torque", **{"beam.viscosity": 0.0})
    assert system.dissipation(random_state(system, rng)) == 0.0
    system = make("motor")
    for _ in range(10):
        assert system.dissipation(random_state(system, rng)) >= 0.0


def test_rigid_rotation_is_exact():
    # A torque T on the undeformed arm accelerates the hub at T / (I_H + I_b + N^2 J_m)
    # (exact beam inertia: docs/paper-notes.md, reference numbers) and does not bend it at once.
    system = make("torque")
    acc = system.accelerations(system.rest_state(), np.array([0.55]))
    assert acc[0] > 0.55 / system.hub_inertia      # the beam's reaction helps at t = 0
    p = ArmParameters()
    i_b = ((p.beam.hub_radius + 1) ** 3 - p.beam.hub_radius ** 3) / 3
    assert system.hub_inertia == pytest.approx(0.0174 + i_b)
    motor = make("motor")
    assert motor.hub_inertia == pytest.approx(0.0174 + i_b + 144 * 8e-4)


def test_layout_and_names():
    system = make("motor")
    lay = system.layout
    assert lay.size == 2 * 8 + 3
    names = lay.names()
    assert names[0] == "current" and names[lay.theta] == "theta"
    assert names[lay.tip] == "w_8" and names[lay.omega] == "theta_dot"
    assert system.input_names == ("voltage", "disturbance_torque")
    assert make("torque").layout.size == 2 * 8 + 2


def test_motor_alone_equals_tight_reference():
    """Section 6, +5 V for 2.5 s then -5 V: the matrix exponential is exact for ZOH input."""
    motor = DCMotor(ArmParameters().motor)
    dt = 1e-3
    inputs = np.array([[5.0 if k < 2500 else -5.0, 0.0] for k in range(5000)])
    exact = motor.simulate(np.zeros(3), inputs, dt)
    ref1 = solve_ivp(motor.f, (0, 2.5), np.zeros(3), args=(np.array([5.0, 0.0]),),
                     method="DOP853", rtol=1e-12, atol=1e-12, t_eval=np.arange(2501) * dt)
    ref2 = solve_ivp(motor.f, (2.5, 5.0), ref1.y[:, -1], args=(np.array([-5.0, 0.0]),),
                     method="DOP853", rtol=1e-12, atol=1e-12,
                     t_eval=2.5 + np.arange(2501) * dt)
    ref = np.concatenate((ref1.y.T, ref2.y.T[1:]))
    assert np.allclose(exact, ref, rtol=1e-8, atol=1e-9)
    # speed -> V / (N K_m) = 8.33 rad/s with the mechanical time constant
    # J_e R / (N K_m)^2 = 0.45 s: after 2.5 s within exp(-2.5 / 0.45) = 0.4 %
    assert exact[2500, 1] == pytest.approx(motor.steady_speed(5.0), rel=5e-3)
    assert motor.electrical_time_constant == pytest.approx(0.04167, rel=1e-3)


def test_motor_closed_form_eigenvalues():
    # J_e L' s^2 + J_e R s + (N K_m)^2 = 0 is the characteristic equation of Eq. 37
    p = ArmParameters().motor
    a, _, _, _ = DCMotor(p).matrices
    roots = np.roots([p.effective_inertia * p.inductance,
                      p.effective_inertia * p.resistance, p.torque_gain ** 2])
    eig = np.sort_complex(np.linalg.eigvals(a))
    assert np.allclose(np.sort_complex(np.append(roots, 0.0)), eig)
