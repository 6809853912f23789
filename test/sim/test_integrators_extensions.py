"""The integrators with payload, flexible joint and friction (docs/model.md, "Extensions").

Order against tight ``solve_ivp`` references, energy and power balance, and the set-valued
friction step: exact stick, breakaway above stiction, Coulomb deceleration in closed form.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from model_helpers import run
from viscobeam_ros.model.parameters import ArmParameters, ParameterError, parameter_specs
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.integrators import (ExponentialIntegrator, ImplicitMidpoint,
                                           IntegrationError, make_stepper)
from viscobeam_ros.sim.signals import TorquePulse, VoltageSquare
from viscobeam_ros.sim.simulator import Simulator, simulate

ITERATED = ["exponential", "midpoint"]
PAYLOAD = {"payload.mass": 0.4, "payload.inertia": 0.02}
JOINT = {"joint.flexible": True, "joint.stiffness": 300.0}
FRICTION = {"friction.coulomb": 0.4, "friction.stiction": 0.6}
EVERYTHING = {**PAYLOAD, **JOINT, "joint.damping": 0.3, "friction.viscous": 0.02,
              "friction.coulomb": 0.05, "friction.stiction": 0.08}
SIGNALS = {"torque": TorquePulse(0.55, 1.0), "motor": VoltageSquare(5.0, 1.0)}


def make(drive="torque", **values):
    return ArmSystem(ArmParameters().with_values(values), drive)


@pytest.mark.parametrize("drive", ["torque", "motor"])
@pytest.mark.parametrize("integrator", ITERATED)
def test_energy_of_the_extended_arm_is_conserved_without_damping(drive, integrator):
    system = make(drive, **PAYLOAD, **JOINT, **{"beam.viscosity": 0.0})
    if drive == "motor":           # the armature resistance dissipates: check the balance
        result = simulate(system, SIGNALS[drive], 2.0, 1e-3, integrator)
        assert result.summary()["energy_residual_relative"] < 1e-9
        return
    result = simulate(system, SIGNALS[drive], 3.0, 1e-3, integrator)
    energy = result.column("energy")[result.column("t") >= 1.0]
    # the base model's bound (docs/validation.md): measured 2e-12 and 2e-11 here
    assert np.ptp(energy) / energy[0] < 1e-6
    assert result.column("dissipated_energy")[-1] == 0.0


@pytest.mark.parametrize("drive", ["torque", "motor"])
@pytest.mark.parametrize("integrator, segments", [("exponential", 8), ("midpoint", 8),
                                                  ("midpoint", 80)])
def test_power_balance_closes_with_everything_on(drive, integrator, segments):
    # n = 80 takes the banded (structured) evaluation of the midpoint map
    system = make(drive, **EVERYTHING, **{"beam.segments": segments})
    sim = Simulator(system, 1e-3, integrator, track_energy=True)
    signal = SIGNALS[drive]
    for _ in range(2000):
        sim.step(signal(sim.time))
    ledger = sim.ledger
    # exact for the linear part and the Coulomb work; measured 1e-13 .. 1.4e-10
    assert abs(ledger.residual(system.energy(sim.x))) < 1e-8 * ledger.input_work
    assert ledger.joint_dissipated > 0.0 and ledger.friction_dissipated > 0.0
    assert ledger.dissipated > ledger.joint_dissipated + ledger.friction_dissipated


@pytest.fixture(scope="module")
def smooth_reference():
    """Radau at rtol 1e-11 on the extended arm without Coulomb friction (smooth f)."""
    values = {**PAYLOAD, **JOINT, "joint.damping": 0.3, "friction.viscous": 0.02}
    system = make("motor", **values)
    u = np.array([12.0, 0.0])
    sol = solve_ivp(lambda t, x: system.f(t, x, u), (0, 0.1), system.rest_state(),
                    method="Radau", rtol=1e-11, atol=1e-14, dense_output=True)
    assert sol.success
    return system, u, sol.sol


@pytest.mark.parametrize("cls", [ImplicitMidpoint, ExponentialIntegrator])
def test_second_order_against_a_tight_reference(cls, smooth_reference):
    system, u, ref = smooth_reference
    lay = system.layout
    errors = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        steps = int(round(0.1 / dt))
        traj = run(cls(system, dt, tol=1e-13, max_iterations=100), system.rest_state(), u,
                   steps)
        exact = ref(np.arange(steps + 1) * dt)
        errors.append(np.max(np.abs(traj[:, lay.omega] - exact[lay.omega])))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.25), (errors, orders)


def test_exponential_is_far_more_accurate_at_the_real_time_step(smooth_reference):
    system, u, ref = smooth_reference
    tip = system.layout.tip
    exact = ref(np.arange(101) * 1e-3)[tip]
    err = {cls: np.max(np.abs(run(cls(system, 1e-3), system.rest_state(), u, 100)[:, tip]
                              - exact)) for cls in (ImplicitMidpoint, ExponentialIntegrator)}
    assert err[ExponentialIntegrator] < 1e-2 * err[ImplicitMidpoint]


def test_dense_and_banded_evaluations_agree_with_friction():
    system = make("motor", **EVERYTHING, **{"beam.segments": 16})
    u = np.array([6.0, 0.1])
    a = run(ImplicitMidpoint(system, 1e-3, solver="dense", tol=1e-14), system.rest_state(),
            u, 300)
    b = run(ImplicitMidpoint(system, 1e-3, solver="banded", tol=1e-14), system.rest_state(),
            u, 300)
    scale = np.abs(a).max(axis=0) + 1e-300
    assert np.all(np.abs(a - b).max(axis=0) <= 1e-9 * scale)


# -- friction -----------------------------------------------------------------------------------
@pytest.mark.parametrize("integrator", ITERATED)
@pytest.mark.parametrize("drive, held", [("torque", [0.55]), ("motor", [1.0, 0.0])])
@pytest.mark.parametrize("flexible", [False, True])
def test_a_held_arm_does_not_creep(integrator, drive, held, flexible):
    # 0.55 N m (or the stalled motor's 0.5 N m) below the 0.6 N m breakaway torque, with the
    # link vibrating at the start (its root moment, 3e-3 N m, stays within the margin): the
    # gearbox output stays exactly where it is
    system = make(drive, **FRICTION, **{"joint.flexible": flexible})
    lay = system.layout
    x0 = system.rest_state(0.3)
    s = (system.beam.x - system.params.beam.hub_radius) / system.params.beam.length
    x0[lay.w] = 1e-6 * s ** 2
    sim = Simulator(system, 1e-3, integrator, x0=x0, track_energy=True)
    for _ in range(3000):
        x = sim.step(held)
        assert x[lay.output_rate] == 0.0 and x[lay.output_angle] == 0.3
    # the held step's ledger is exact for its linear flow, so what is left is rounding.  Its
    # floor: a flexible joint's step mixes the held angle (0.3 rad) into every component, and
    # the energy reads it back through the twist phi - theta, so each step rounds at the scale
    # k_j theta^2 / 2 (22.5 J here, against the link's 3e-9 J); over N steps an unbiased walk
    # gives sqrt(N) eps k_j theta^2 / 2 = 2.7e-13 J.  Measured: 2.6e-15 J (AMD EPYC, AVX-512),
    # 1e-17 J at 0.03 rad, 3e-21 J at 0 rad (it scales with the held angle, not the link).
    held_scale = 0.5 * system.joint_stiffness * 0.3 ** 2 if flexible else 0.0
    floor = np.sqrt(3000) * np.finfo(float).eps * held_scale
    assert abs(sim.ledger.residual(system.energy(sim.x))) < 1e-7 * max(
        sim.ledger.input_work, system.energy(x0)) + floor
    assert sim.ledger.friction_dissipated == 0.0


@pytest.mark.parametrize("integrator", ITERATED)
def test_breakaway_only_above_stiction(integrator):
    system = make("torque", **FRICTION)
    lay = system.layout
    sim = Simulator(system, 1e-3, integrator)
    ramp = 1e-4
    for k in range(3000):
        torque = 0.5 + ramp * (k + 0.5)           # never exactly T_s
        x = sim.step([torque])
        if x[lay.omega] != 0.0:
            break
    assert 0.6 < torque <= 0.6 + ramp and x[lay.omega] > 0.0
    # then it slides against T_c: 0.2 N m more than friction accelerates the arm (the hub
    # rate carries the link's vibration, so it may touch zero now and then: stick-slip)
    start = x[lay.theta]
    for _ in range(500):
        x = sim.step([0.6])
    assert x[lay.theta] - start == pytest.approx(0.5 * 0.2 / system.hub_inertia * 0.5 ** 2,
                                                 rel=0.05)


@pytest.mark.parametrize("integrator", ITERATED)
def test_coulomb_friction_stops_a_coasting_hub_in_closed_form(integrator):
    system = make("torque", **{"friction.coulomb": 0.4})
    lay, beam = system.layout, system.beam
    x0 = system.rest_state()
    x0[lay.omega] = 2.0
    sim = Simulator(system, 1e-3, integrator, x0=x0, track_energy=True)

    def momentum(x):
        w = x[lay.w]
        return (system.hub_inertia + w @ beam.spin.matvec(w)) * x[lay.omega] \
            + beam.coupling @ x[lay.wdot]

    stop = system.hub_inertia * 2.0 / 0.4           # t* = J theta'_0 / T_c = 2.157 s
    while sim.x[lay.omega] != 0.0:
        # only friction acts: the angular momentum falls at exactly T_c
        assert momentum(sim.x) == pytest.approx(momentum(x0) - 0.4 * sim.time, abs=1e-10)
        sim.step([0.0])
        assert sim.time < stop + 0.01
    assert sim.time == pytest.approx(stop, abs=1e-3)
    for _ in range(500):                             # and then it stays stuck
        assert sim.step([0.0])[lay.omega] == 0.0
    ledger = sim.ledger
    assert ledger.dissipated == pytest.approx(system.energy(x0) - system.energy(sim.x),
                                              rel=1e-9)
    # friction took the kinetic energy; the link's damping only its small vibration
    assert 0.99 * ledger.dissipated < ledger.friction_dissipated < ledger.dissipated


def test_central_difference_runs_payload_and_joint():
    # the explicit scheme through the accelerations: it agrees with the midpoint rule at a
    # step far below both truncation errors
    system = make("motor", **PAYLOAD, **JOINT)
    u = [5.0, 0.0]
    explicit = run(make_stepper(system, 2e-6, "central-difference"), system.rest_state(), u,
                   5000)
    implicit = run(make_stepper(system, 1e-4, "midpoint"), system.rest_state(), u, 100)
    lay = system.layout
    assert explicit[-1, lay.omega] == pytest.approx(implicit[-1, lay.omega], rel=1e-3)
    assert explicit[-1, lay.motor_rate] == pytest.approx(implicit[-1, lay.motor_rate],
                                                         rel=1e-3)


def _extension_corners():
    """(key, value) at each end of each extension key's range."""
    for key, spec in parameter_specs().items():
        if key.split(".")[0] in ("payload", "joint", "friction") and spec.kind is float:
            yield key, spec.low
            yield key, spec.high


@pytest.mark.parametrize("key, value", list(_extension_corners()))
@pytest.mark.parametrize("drive", ["motor", "torque"])
def test_extension_range_ends_step_or_are_refused_by_name(key, value, drive):
    # with the joint flexible and some friction on, so every extension key matters
    values = {"joint.flexible": True, "friction.coulomb": 0.01, key: value}
    if key == "friction.stiction" and value < 0.01:
        values["friction.coulomb"] = 0.0
    try:
        system = make(drive, **values)
    except ParameterError as exc:
        # only a payload beyond 100 times the 1 kg link (PAYLOAD_MAX_RATIO)
        assert key.startswith("payload.") and value > 100.0 and key in str(exc)
        return
    stepper = make_stepper(system, 1e-3)
    x = system.rest_state()
    for _ in range(20):
        x = stepper.advance(x, np.ones(system.n_inputs))
    assert np.all(np.isfinite(x))


def test_a_diverging_rotational_force_iteration_says_so():
    # a very soft link under a large torque: w^T S w of the deflection overtakes the hub
    # row's Schur complement and the weak-force iteration diverges (the base model too)
    system = make("torque", **{"beam.youngs_modulus": 1e4})
    stepper = make_stepper(system, 1e-3, "midpoint")
    x = system.rest_state()
    with pytest.raises(IntegrationError, match="rotational forces diverged"):
        for _ in range(100):
            x = stepper.advance(x, [1e3])
    # a non-finite input is not reported as a divergence of the iteration
    with pytest.raises(IntegrationError) as err:
        make_stepper(system, 1e-3, "midpoint").advance(system.rest_state(), [np.nan])
    assert "diverged" not in str(err.value)
