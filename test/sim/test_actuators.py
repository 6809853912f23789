"""The amplifier models (:mod:`viscobeam_ros.sim.actuators`): DAC, delay, and the current-mode
drive against the armature equation's exact solution and an independent ODE solution."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from viscobeam_ros.model.parameters import ArmParameters, ParameterError
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.actuators import ActuatorModel, current_drive_voltage
from viscobeam_ros.sim.signals import VoltageTable
from viscobeam_ros.sim.simulator import CURRENT_COMMAND_COLUMN, simulate

DT = 1e-3


def _params(**actuator) -> ArmParameters:
    return ArmParameters().with_values({f"actuator.{k}": v for k, v in actuator.items()})


def test_dac_quantises_within_the_supply_and_per_tick_equals_transform():
    q = 20.0 / 4096  # a 12-bit DAC over +-10 V
    model = ActuatorModel(_params(voltage_resolution=q, delay_ticks=2), DT, voltage_limit=10.0)
    commands = np.concatenate([np.linspace(-12.0, 12.0, 301), [9.999, -10.0, 0.0]])
    state = model.new_state()
    per_tick = np.array([model.step(state, c) for c in commands])
    np.testing.assert_array_equal(per_tick, model.transform(commands))
    acting = per_tick[2:]
    steps = acting / q
    np.testing.assert_allclose(steps, np.rint(steps), rtol=0, atol=1e-9)
    assert np.all(np.abs(acting) <= 10.0)
    assert np.all(np.abs(acting - np.clip(commands[:-2], -10, 10)) <= q / 2 + 1e-12)
    # a delay of two ticks: nothing acts before, then the command of two ticks earlier
    assert per_tick[0] == per_tick[1] == 0.0


def test_voltage_mode_without_models_is_the_identity():
    model = ActuatorModel(_params(), DT, voltage_limit=math.inf)
    assert model.identity
    commands = np.array([0.0, 3.3, -100.0, 1e-17])
    np.testing.assert_array_equal(model.transform(commands), commands)


def test_drive_law_reaches_the_first_order_target_on_the_armature_equation():
    """Independent check: integrate L' di/dt = V - R i - N K_m rate (scipy, tight tolerance)
    over one tick with the law's voltage; the current must land on the first-order target."""
    p = ArmParameters()
    m = p.motor
    model = ActuatorModel(_params(current_bandwidth_hz=100.0), DT, voltage_limit=1e6)
    decay = math.exp(-2 * math.pi * 100.0 * DT)
    for i_cmd, i0, rate in ((2.0, 0.0, 0.0), (-1.0, 0.5, 3.0), (0.3, 0.3, -10.0)):
        v = model.drive_voltage(i_cmd, i0, rate)
        sol = solve_ivp(lambda t, i: [(v - m.resistance * i[0] - m.torque_gain * rate)
                                      / m.inductance], (0.0, DT), [i0], rtol=1e-12,
                        atol=1e-14)
        target = i_cmd + (i0 - i_cmd) * decay
        # the ODE solution's own tolerance (1e-12 relative) bounds the agreement
        assert sol.y[0, -1] == pytest.approx(target, rel=1e-9, abs=1e-12)


def _current_run(command: float, duration: float, **actuator):
    # a very heavy hub (1000 kg m^2) keeps the hub rate, hence the back-emf, nearly constant
    # over each tick, which is the law's only approximation
    params = _params(mode="current", **actuator).with_values({"hub.inertia": 1000.0})
    system = ArmSystem(params, drive="motor")
    signal = VoltageTable(np.array([0.0]), np.array([command]))
    return simulate(system, signal, duration, DT)


def test_current_mode_tracks_a_step_at_its_bandwidth():
    f = 50.0
    run = _current_run(1.0, 0.1, current_bandwidth_hz=f)
    t, i = run.column("t"), run.column("current")
    expected = 1.0 - np.exp(-2 * math.pi * f * t)
    # the back-emf changes by N K_m * (rate change over a tick) ~ 1e-7 V here
    np.testing.assert_allclose(i, expected, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(run.columns()[CURRENT_COMMAND_COLUMN], np.ones(t.size))
    assert np.all(np.abs(run.column("voltage")) <= 24.0)


def test_current_mode_saturates_at_its_limits():
    # the command is clipped to current_limit
    run = _current_run(50.0, 0.3, current_limit=2.0, current_bandwidth_hz=100.0)
    assert run.column("current")[-1] == pytest.approx(2.0, rel=1e-6)
    assert np.max(run.column("current")) <= 2.0 + 1e-9
    # a fast loop asks for more than the supply: the voltage sits at the limit and the
    # current lags the first-order response (it rises at the motor's own R/L' rate)
    fast = _current_run(2.0, 0.02, current_bandwidth_hz=400.0)
    volts, i = fast.column("voltage"), fast.column("current")
    assert volts[0] == 24.0
    assert i[5] < 2.0 * (1 - math.exp(-2 * math.pi * 400.0 * 5 * DT))


def test_law_is_plain_float_arithmetic_with_clipping():
    v = current_drive_voltage(10.0, 0.0, 0.0, 0.5, 0.9, 1.0, 0.6, 1.0, 5.0)
    assert v == 5.0  # wants R * 0.5 / 0.1 = 5 V for the 1 A (clipped) command: at the limit
    assert current_drive_voltage(0.0, 0.0, 2.0, 0.5, 0.9, 1.0, 0.6, 1.0, 5.0) == \
        pytest.approx(1.2)  # holds zero current against the back-emf of 2 rad/s


def test_bandwidth_above_half_the_tick_rate_is_refused():
    with pytest.raises(ParameterError, match="actuator.current_bandwidth_hz = 600"):
        ActuatorModel(_params(mode="current", current_bandwidth_hz=600.0), DT)
    ActuatorModel(_params(mode="voltage", current_bandwidth_hz=600.0), DT)  # unused: fine
