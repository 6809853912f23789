"""Fixed-step integrators: order against a tight reference, energy, stability, timing."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from model_helpers import run
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.integrators import (ExplicitCentralDifference, ExponentialIntegrator,
                                           ImplicitMidpoint, IntegrationError,
                                           explicit_stability_limit, make_stepper,
                                           resolve_integrator)
from viscobeam_ros.sim.signals import SpinUpProfile, VoltageSquare, VoltageTable
from viscobeam_ros.sim.simulator import Simulator, simulate

PULSE = 0.55          # N m, Table 1 / Fig. 3
ITERATED = [ImplicitMidpoint, ExponentialIntegrator]


def make(drive="torque", **values):
    return ArmSystem(ArmParameters().with_values(values), drive)


def deflected_state(system, tip=0.01, omega=0.0):
    """Static tip-load shape with the given tip deflection (m) and hub rate (rad/s)."""
    x = system.rest_state()
    s = (system.beam.x - system.params.beam.hub_radius) / system.params.beam.length
    x[system.layout.w] = tip * s ** 2 * (3 - s) / 2
    x[system.layout.omega] = omega
    return x


@pytest.fixture(scope="module")
def pulse_reference():
    """Radau at rtol 1e-10 on the same equations, Table 1 pulse case (eta = 35, n = 8)."""
    system = make()
    horizon = 0.05
    sol = solve_ivp(lambda t, x: system.f(t, x, np.array([PULSE])), (0, horizon),
                    system.rest_state(), method="Radau", rtol=1e-10, atol=1e-14,
                    dense_output=True)
    assert sol.success
    return system, horizon, sol.sol


def test_midpoint_converges_at_second_order(pulse_reference):
    system, horizon, ref = pulse_reference
    tip = system.layout.tip
    errors = []
    dts = [4e-4, 2e-4, 1e-4, 5e-5]
    for dt in dts:
        steps = int(round(horizon / dt))
        traj = run(ImplicitMidpoint(system, dt), system.rest_state(), [PULSE], steps)
        exact = ref(np.arange(steps + 1) * dt)[tip]
        errors.append(np.max(np.abs(traj[:, tip] - exact)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # the abrupt pulse excites modes up to 9.5e3 rad/s; from dt = 4e-4 (omega_max dt < 4) on
    # the error is asymptotic (measured orders 1.99, 2.03, 2.01); the reference error
    # (rtol 1e-10 on |tip| ~ 1e-4 m) is 1e-5 of the smallest error here
    assert orders == pytest.approx([2.0, 2.0, 2.0], abs=0.1)
    assert errors[-1] < 1e-7


@pytest.fixture(scope="module")
def spin_reference():
    """DOP853 at rtol 1e-13 (non-stiff enough at n = 8 for an explicit reference): the
    coupled arm under 12 V for 0.3 s -- up to 2.7 rad/s, all nonlinear terms active."""
    system = make("motor")
    u = np.array([12.0, 0.0])
    sol = solve_ivp(lambda t, x: system.f(t, x, u), (0, 0.3), system.rest_state(),
                    method="DOP853", rtol=1e-13, atol=1e-16, dense_output=True)
    assert sol.success
    return system, u, sol.sol


@pytest.mark.parametrize("cls", ITERATED)
def test_second_order_on_the_rotating_arm(cls, spin_reference):
    system, u, ref = spin_reference
    errors = []
    for dt in (2e-3, 1e-3, 5e-4):
        steps = int(round(0.3 / dt))
        traj = run(cls(system, dt), system.rest_state(), u, steps)
        exact = ref(np.arange(steps + 1) * dt)
        errors.append(np.max(np.abs(traj[:, system.layout.tip] - exact[system.layout.tip])))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # measured: exponential 1.97, 1.99 (errors 2.9e-9 .. 1.9e-10 m); midpoint 1.83, 1.98
    # (7.4e-5 .. 5.2e-6 m, the 69 Hz mode is resolved by only 14 steps at 1 ms)
    assert orders[-1] == pytest.approx(2.0, abs=0.1)
    assert orders[0] > 1.7


def test_exponential_integrator_is_much_more_accurate_at_the_real_time_step(spin_reference):
    system, u, ref = spin_reference
    tips = {}
    for cls in ITERATED:
        traj = run(cls(system, 1e-3), system.rest_state(), u, 300)
        tips[cls] = np.max(np.abs(traj[:, system.layout.tip]
                                  - ref(np.arange(301) * 1e-3)[system.layout.tip]))
    # the linear flow (flexible modes, motor) is exact: measured 7.5e-10 m vs 2.1e-5 m
    assert tips[ExponentialIntegrator] < 1e-3 * tips[ImplicitMidpoint]


def test_auto_picks_exponential_for_small_n_and_midpoint_above():
    assert isinstance(make_stepper(make("motor"), 1e-3), ExponentialIntegrator)
    big = make("motor", **{"beam.segments": 128})
    assert isinstance(make_stepper(big, 1e-3), ImplicitMidpoint)
    assert isinstance(make_stepper(make("prescribed"), 1e-3), ImplicitMidpoint)
    with pytest.raises(ValueError, match="free hub"):
        ExponentialIntegrator(make("prescribed"), 1e-3)


def test_dense_and_banded_solvers_agree():
    for drive in ("torque", "motor"):
        system = make(drive, **{"beam.segments": 16})
        x0 = deflected_state(system, 0.01, 3.0)
        u = np.ones(system.n_inputs)
        # tight tolerance: otherwise rounding can change the iteration count near the limit
        a = run(ImplicitMidpoint(system, 1e-3, solver="dense", tol=1e-14), x0, u, 200)
        b = run(ImplicitMidpoint(system, 1e-3, solver="banded", tol=1e-14), x0, u, 200)
        # per state component, relative to its range: the two evaluations of the same map
        # differ by rounding only (measured 1e-11 after 200 steps)
        scale = np.abs(a).max(axis=0)
        assert np.all(np.abs(a - b).max(axis=0) <= 1e-9 * scale)


@pytest.mark.parametrize("cls", ITERATED)
def test_iteration_tolerance_is_far_below_the_truncation_error(cls):
    system = make("motor")
    x0 = deflected_state(system, 0.02, 5.0)
    tight = run(cls(system, 1e-3, tol=1e-15, max_iterations=100), x0, [5.0, 0.0], 1000)
    stepper = cls(system, 1e-3)
    default = run(stepper, x0, [5.0, 0.0], 1000)
    halved = run(cls(system, 5e-4, tol=1e-15, max_iterations=100), x0,
                 [5.0, 0.0], 2000)[::2]
    scale = np.abs(tight).max(axis=0)
    iteration = (np.abs(default - tight).max(axis=0) / scale).max()
    truncation = (np.abs(halved - tight).max(axis=0) / scale)[system.layout.tip]
    # after the accepting iteration the error is ~ h |theta_dot| times below the tolerance:
    # negligible next to what the step size itself costs at the tip
    assert iteration < 1e-6
    assert iteration < 1e-3 * truncation
    assert stepper.stats.unconverged == 0


@pytest.mark.parametrize("cls", ITERATED)
def test_energy_conserved_without_damping(cls):
    """eta = 0, no input, initial deflection: 10 s at dt = 1 ms, n = 8."""
    for omega in (0.0, 2.0):
        system = make(**{"beam.viscosity": 0.0})
        x0 = deflected_state(system, tip=0.01, omega=omega)
        stepper = cls(system, 1e-3)
        energy = np.array([system.energy(x) for x in run(stepper, x0, [0.0], 10_000)])
        drift = np.max(np.abs(energy - energy[0])) / energy[0]
        # bound: 5e-5 of the initial energy over 10 s.  Both schemes conserve the energy of
        # the linear part exactly; what remains is a bounded O(dt^2) oscillation from the
        # rocking hub's w^T S w theta'' term, not a drift (measured over 20 s: max 1.7e-5
        # midpoint, 2.2e-5 exponential at 1 ms; 4.5e-6 and 6.2e-6 at 0.5 ms)
        assert drift < 5e-5, (omega, drift)


def free_decay(dt, duration=2.0, integrator="midpoint", **values):
    system = make(**{"beam.viscosity": 35.0, **values})
    sim = Simulator(system, dt, integrator, x0=deflected_state(system, 0.01, 0.0),
                    track_energy=True)
    energy = [system.energy(sim.x)]
    for _ in range(int(round(duration / dt))):
        sim.step([0.0])
        energy.append(system.energy(sim.x))
    return np.array(energy), sim.ledger


@pytest.mark.parametrize("integrator", ["midpoint", "exponential"])
def test_energy_never_increases_with_damping(integrator):
    energy, ledger = free_decay(1e-3, integrator=integrator)
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    assert energy[-1] < 0.01 * energy[0]
    assert ledger.dissipated == pytest.approx(energy[0] - energy[-1], rel=1e-4)


def test_exponential_ledger_is_exact_for_the_linear_flow():
    # a hub too heavy to move: no rotational (nonlinear) terms, and the dissipation
    # integrated exactly along the linear flow balances the energy to rounding
    energy, ledger = free_decay(1e-3, integrator="exponential", **{"hub.inertia": 1e9})
    assert abs(ledger.residual(energy[-1])) < 1e-9 * energy[0]


def test_power_balance_holds_to_second_order():
    # E - E_0 = W_in - D, with D summed at the step midpoints, is exact for the linear part
    # of the midpoint rule; what remains is the O(dt^2) error of the rotational terms
    # (measured 8.7e-6, 1.3e-6, 4.4e-7, 1.2e-7 of E_0 at dt = 1, 0.5, 0.25, 0.125 ms; the
    # same to 1e-12 with the iteration tolerance at 1e-14, so it is truncation error)
    residuals = [abs(ledger.residual(energy[-1])) / energy[0]
                 for energy, ledger in (free_decay(dt) for dt in (1e-3, 2.5e-4))]
    assert residuals[0] < 2e-5
    assert np.log(residuals[0] / residuals[1]) / np.log(4) == pytest.approx(2.0, abs=0.3)


@pytest.mark.parametrize("dt", [2e-3, 1e-3, 5e-4])
def test_power_balance_under_input_converges(dt):
    system = make("motor")
    sim = Simulator(system, dt, track_energy=True)
    steps = int(round(0.5 / dt))
    for k in range(steps):
        sim.step([5.0 if k < steps // 2 else -5.0, 0.1])
    residual = abs(sim.ledger.residual(system.energy(sim.x)))
    # residual of the nonlinear terms, O(dt^2) relative to the work done
    assert residual < 1e-6 * sim.ledger.input_work * (dt / 1e-3) ** 2


@pytest.mark.parametrize("eta", [0.0, 35.0, 100.0, 1e4])
@pytest.mark.parametrize("n", [8, 64, 256])
def test_bounded_at_one_millisecond(eta, n):
    system = make("motor", **{"beam.viscosity": eta, "beam.segments": n})
    sim = Simulator(system, 1e-3, track_energy=True)
    for k in range(400):
        sim.step([5.0 if k < 200 else -5.0, 0.0])
        assert np.all(np.isfinite(sim.x))
    tip = np.abs(sim.x[system.layout.w]).max()
    assert tip < 0.01                        # stiff Table 1 arm: sub-millimetre deflection
    assert system.energy(sim.x) <= sim.ledger.input_work + 1e-9


@pytest.mark.parametrize("cls", ITERATED)
def test_substeps_equal_smaller_steps(cls):
    system = make("motor")
    x0 = deflected_state(system, 0.01, 1.0)
    a = cls(system, 1e-3, substeps=4).advance(x0, [2.0, 0.0])
    fine = cls(system, 2.5e-4)
    b = x0
    for _ in range(4):
        b = fine.advance(b, [2.0, 0.0])
    assert np.allclose(a, b, rtol=1e-12, atol=1e-14)


def test_zero_order_hold_is_causal():
    """The state at t_k depends only on the inputs held before t_k: a voltage that switches
    at t = 0.1 s changes nothing up to and including the state at 0.1 s, and the next one."""
    system = make("motor")
    steady = simulate(system, VoltageTable(np.array([0.0]), np.array([5.0])), 0.2, 1e-3)
    switched = simulate(system, VoltageTable(np.array([0.0, 0.1]), np.array([5.0, -5.0])),
                        0.2, 1e-3)
    k = 100                                  # t_k = 0.1 s, where the second input starts
    assert np.array_equal(steady.states[:k + 1], switched.states[:k + 1])
    assert not np.allclose(steady.states[k + 1], switched.states[k + 1], rtol=0, atol=1e-12)


def test_sim_time_is_steps_times_dt_without_accumulated_rounding():
    sim = Simulator(make(), 1e-3)
    accumulated = 0.0
    for _ in range(12345):
        sim.step([0.0])
        accumulated += 1e-3
    assert sim.steps == 12345 and sim.time == 12345 * 1e-3
    assert accumulated != 12345 * 1e-3     # a summed clock would have drifted by rounding


def test_non_finite_state_raises_and_keeps_state():
    system = make("motor")
    sim = Simulator(system, 1e-3)
    sim.step([1.0, 0.0])
    before = sim.x.copy()
    with pytest.raises(IntegrationError):
        sim.step([np.nan, 0.0])
    assert np.array_equal(sim.x, before) and sim.steps == 1


#: Every model extension on, with set-valued friction (test/sim/test_integrators_extensions.py).
EXTENDED = {"payload.mass": 0.4, "payload.inertia": 0.02, "joint.flexible": True,
            "joint.stiffness": 300.0, "joint.damping": 0.3, "friction.viscous": 0.02,
            "friction.coulomb": 0.05, "friction.stiction": 0.08}


@pytest.mark.parametrize("integrator, values", [
    ("exponential", {}), ("midpoint", {}), ("central-difference", {}),
    ("exponential", EXTENDED), ("midpoint", EXTENDED)])
def test_a_failed_step_leaves_the_stepper_usable(integrator, values):
    # A step that overflows must not poison the stepper (force history, counters, energy
    # ledger): the next valid steps give exactly what a stepper that never failed gives.
    system = make("motor", **values)
    dt = 1e-3 if integrator != "central-difference" else 1e-4
    failed = Simulator(system, dt, integrator, track_energy=True)
    clean = Simulator(system, dt, integrator, track_energy=True)
    for sim in (failed, clean):
        for _ in range(20):
            sim.step([5.0, 0.0])
    with pytest.raises(IntegrationError):
        failed.step([np.inf, 0.0])
    for sim in (failed, clean):
        for _ in range(20):
            sim.step([-5.0, 0.0])
    assert np.array_equal(failed.x, clean.x)
    assert failed.ledger == clean.ledger and failed.stepper.stats == clean.stepper.stats


def test_auto_avoids_the_exponential_where_it_loses_accuracy():
    # eta/E = 1e9 s: the stiff damped modes make scaling-and-squaring lose ~eps ||hA|| = 2e-2
    # of e^{hA}; auto hands over to the midpoint rule, which an independent finer run
    # confirms, and every run checks its own power balance.
    stiff = make("motor", **{"beam.viscosity": 1e15})
    assert resolve_integrator(stiff, "auto", 1e-3) == "midpoint"
    assert resolve_integrator(make("motor"), "auto", 1e-3) == "exponential"
    square = VoltageSquare(5.0, 0.5)
    auto = simulate(stiff, square, 1.0, 1e-3)
    fine = simulate(stiff, square, 1.0, 1e-4, "midpoint")
    # the 1 ms and 0.1 ms midpoint runs differ by 4.1e-8 rad (truncation, O(dt^2)); 1e-6 rad
    # leaves room for it and is 1e4 times below the exponential's 1.7e-2 rad
    assert auto.column("theta")[-1] == pytest.approx(fine.column("theta")[-1], abs=1e-6)
    assert auto.power_balance_warning() is None
    forced = simulate(stiff, square, 1.0, 1e-3, "exponential")
    assert abs(forced.column("theta")[-1] - fine.column("theta")[-1]) > 1e-3
    assert "power balance" in forced.power_balance_warning()


def test_explicit_scheme_stability_limit_matches_notes():
    system = make(**{"beam.viscosity": 35.0})
    limit = explicit_stability_limit(system)
    assert limit == pytest.approx(1.8e-4, rel=0.02)                # notes 7: 1.8e-4 s
    x0 = deflected_state(system, 0.001)
    stable = run(ExplicitCentralDifference(system, 0.95 * limit), x0, [0.0], 3000)
    assert np.abs(stable[:, system.layout.tip]).max() < 0.002
    with pytest.raises(IntegrationError):
        run(ExplicitCentralDifference(system, 1.05 * limit), x0, [0.0], 100_000)


def test_explicit_limit_falls_with_damping():
    limits = [explicit_stability_limit(make(**{"beam.viscosity": eta}))
              for eta in (0.0, 35.0, 100.0)]
    assert limits[0] > limits[1] > limits[2]


@pytest.mark.parametrize("bad", [0.0, -1e-3, np.inf, np.nan])
def test_bad_step_is_refused(bad):
    with pytest.raises(ValueError, match="dt must be"):
        ImplicitMidpoint(make(), bad)


def test_bad_substeps_is_refused():
    with pytest.raises(ValueError, match="substeps"):
        ImplicitMidpoint(make(), 1e-3, substeps=0)


def test_prescribed_hub_motion_follows_the_profile():
    system = make("prescribed", **{"beam.segments": 8})
    profile = SpinUpProfile(omega=2.0, period=1.0)
    result = simulate(system, profile, 1.5, 1e-3)
    t = result.column("t")
    # the held input is the mean acceleration of each step: the rate is exact at the steps
    # and the angle (trapezoidal rule on the rate) second order
    rates = np.array([profile.rate(tk) for tk in t])
    angles = np.array([profile.theta(tk) for tk in t])
    assert np.allclose(result.column("omega"), rates, rtol=0, atol=1e-12)
    assert np.allclose(result.column("theta"), angles, rtol=0, atol=1e-6)
    assert result.summary()["energy_residual_relative"] < 1e-6
    assert abs(result.column("tip_deflection")).max() > 0          # the beam lags the hub
