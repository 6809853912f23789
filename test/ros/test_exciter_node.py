"""Node tests of the exciter (:mod:`viscobeam_ros.ros.exciter_node`) with real rclpy in this
process (a private context each): in lock-step with the simulator node its run is the offline
``simulate`` of the same signal, exactly; the safety limits and the end of the duration; its
parameters are refused with a reason."""

from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64

from conftest import spin_until
from lockstep_runs import DT, DT_NS, RECORD_DEPTH, Recorder
from viscobeam_ros.control.design import Measurement
from viscobeam_ros.control.excitation import ExcitationController, ExciterDesign
from viscobeam_ros.model.parameters import ArmParameters, ParameterError
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.ros.composition import EXECUTABLES
from viscobeam_ros.ros.exciter_node import ExciterNode, markdown_table
from viscobeam_ros.ros.simulator_node import SimulatorNode
from viscobeam_ros.sim.signals import Multisine
from viscobeam_ros.sim.simulator import simulate

#: A small arm (fast) and a short run: 150 lock-step ticks.
SEGMENTS = 4
TICKS = 150
#: The ``rest`` of the run with one, ticks.
REST_TICKS = 50
#: Wall-time guard of a spin, s (a failure, not a measurement).
GUARD = 60.0


def _sim(ctx):
    depth = [Parameter(f"qos_overrides./{topic}.publisher.depth", value=RECORD_DEPTH)
             for topic in ("joint_states", "beam/deflection")]
    return SimulatorNode(context=ctx, parameter_overrides=[
        Parameter("beam.segments", value=SEGMENTS), Parameter("lockstep", value=True),
        Parameter("lockstep_period", value=1), Parameter("publish_clock", value=True),
        Parameter("real_time_factor", value=0.0), Parameter("command_timeout", value=0.0),
        Parameter("marker_rate_hz", value=0.0), *depth])


def _exciter(ctx, **values):
    overrides = [Parameter("lockstep", value=True), Parameter("use_sim_time", value=True)]
    overrides += [Parameter(k, value=v) for k, v in values.items()]
    return ExciterNode(context=ctx, parameter_overrides=overrides)


@pytest.mark.parametrize("rest_ticks", [0, REST_TICKS])
def test_lockstep_exciter_run_is_the_offline_simulate(ros_context, rest_ticks):
    """Bit for bit the offline run of the same signal; with ``rest``, the signal's run
    goes on at 0 V (the signal is zero past its duration) for that long before the exit."""
    duration = TICKS * DT
    values = dict(signal="multisine", amplitude=3.0, f_start=2.0, f_end=80.0, seed=5,
                  offset=0.5, duration=duration, rest=rest_ticks * DT)
    ticks = TICKS + rest_ticks
    sim = _sim(ros_context)
    recorder = Recorder(context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    exciter = None
    for node in (sim, recorder):
        executor.add_node(node)
    try:
        # the simulator re-sends the set of tick 0 while it waits: once heard, the recorder
        # is matched before anything moves
        assert spin_until(executor, lambda: 0 in recorder.joint and 0 in recorder.tip, GUARD)
        exciter = _exciter(ros_context, **values)
        executor.add_node(exciter)
        assert spin_until(executor, lambda: exciter.exit_status is not None
                          and all(k * DT_NS in recorder.joint for k in range(ticks + 1))
                          and all(k * DT_NS in recorder.tip for k in range(ticks + 1)),
                          GUARD)
        lay = sim.layout
    finally:
        executor.shutdown()
        for node in (recorder, exciter, sim):
            if node is not None:
                node.destroy_node()
    assert exciter.exit_status == 0 and exciter.fatal_error is None
    assert exciter.samples == ticks  # one command per tick before the end, then 0 V
    signal = Multisine(3.0, 2.0, 80.0, duration, seed=5, offset=0.5)
    ref = simulate(ArmSystem(ArmParameters().with_values({"beam.segments": SEGMENTS})),
                   signal, ticks * DT, DT)
    theta = np.array([recorder.joint[k * DT_NS][0] for k in range(ticks + 1)])
    omega = np.array([recorder.joint[k * DT_NS][1] for k in range(ticks + 1)])
    tip = np.array([recorder.tip[k * DT_NS] for k in range(ticks + 1)])
    # the same inputs at the same steps through the same stepper: bit for bit (the signal
    # is evaluated at k * (1 / rate) on the graph and at k * dt offline, the same numbers)
    np.testing.assert_array_equal(theta, ref.states[:, lay.theta])
    np.testing.assert_array_equal(omega, ref.states[:, lay.omega])
    np.testing.assert_array_equal(tip, ref.states[:, lay.tip])
    assert np.ptp(theta) > 1e-3  # it moved: the check is not of a resting arm
    # the rest: the arm rings on with no command (the simulator's input latched at 0 V)
    assert not rest_ticks or np.ptp(tip[TICKS:]) > 0


def test_the_excitation_begins_once_the_readers_are_matched(ros_context):
    """``wait_for_subscribers`` 2: with the simulator as the only reader of motor/voltage the
    exciter holds its first command (the simulator stays at tick 0); once a second reader
    subscribes it gets every command of the run from the first, whose excitation time is 0,
    and then 0 V."""
    duration = TICKS * DT
    values = dict(signal="multisine", amplitude=3.0, f_start=2.0, f_end=80.0, seed=5,
                  offset=0.5, duration=duration)
    sim = _sim(ros_context)
    exciter = _exciter(ros_context, wait_for_subscribers=2, **values)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (sim, exciter):
        executor.add_node(node)
    reader = None
    heard: list[float] = []
    try:
        # the first command computed and held; the simulator waits through 3 re-send periods
        assert spin_until(executor, lambda: exciter.held_commands == 1
                          and sim.core.gate.resent >= 3, GUARD)
        assert exciter.samples == 1 and sim.ticks == 0
        assert exciter._pub.get_subscription_count() == 1
        assert "waiting for 2 readers" in exciter_state(exciter)
        reader = rclpy.create_node("second_reader", context=ros_context)
        reader.create_subscription(Float64, "motor/voltage", lambda m: heard.append(m.data),
                                   QoSProfile(depth=RECORD_DEPTH))
        executor.add_node(reader)
        assert spin_until(executor, lambda: exciter.exit_status is not None
                          and sim.ticks >= TICKS and len(heard) >= TICKS + 1, GUARD)
    finally:
        executor.shutdown()
        for node in (reader, exciter, sim):
            if node is not None:
                node.destroy_node()
    assert exciter.exit_status == 0 and exciter.samples == TICKS
    signal = Multisine(3.0, 2.0, 80.0, duration, seed=5, offset=0.5)
    # every command in order from the first (a set the simulator re-sent while it waited is
    # answered again with the same value: consecutive repeats are one command), then 0 V
    commands = [v for k, v in enumerate(heard) if k == 0 or v != heard[k - 1]]
    assert commands == [float(signal(k * DT)[0]) for k in range(TICKS)] + [0.0]


def exciter_state(exciter) -> str:
    """The message of the exciter's next /diagnostics status."""
    sent = []
    real = exciter._diag.publish
    exciter._diag.publish = lambda level, message, values: sent.append(message)
    try:
        exciter.publish_status()
    finally:
        exciter._diag.publish = real
    return sent[0]


def test_angle_limit_stops_with_zero_volts_and_status_1(ros_context):
    sim = _sim(ros_context)
    exciter = _exciter(ros_context, signal="square", amplitude=8.0, f_start=0.5,
                       duration=10.0, voltage_limit=8.0, angle_limit=0.02)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (sim, exciter):
        executor.add_node(node)
    try:
        assert spin_until(executor, lambda: exciter.exit_status is not None, GUARD)
        stopped = sim.ticks
        assert spin_until(executor, lambda: sim.latched_input[0] == 0.0, GUARD)
    finally:
        executor.shutdown()
        exciter.destroy_node()
        sim.destroy_node()
    assert exciter.exit_status == 1
    assert "angle_limit 0.02 rad" in exciter.fatal_error
    assert exciter._command == 0.0
    # it stopped well before the end of the duration (10 s = 10000 ticks)
    assert 0 < stopped < 10_000


def test_controller_hold_limits_and_grid_time():
    d = ExciterDesign().with_values(dict(signal="chirp", amplitude=1.0, f_start=1.0,
                                         f_end=10.0, duration=1.0, hold_kp=2.0, hold_kd=0.5,
                                         rate=100.0, angle_limit=0.3, rate_limit=5.0))
    c = ExcitationController(d)
    c.set_reference(0.1)
    at_rest = Measurement(theta=0.1, tip_deflection=0.0, theta_dot=0.0)
    # t = 0 of the excitation: sin 0 (cos(-pi/2) = 6e-17 in floating point), no hold error
    assert c.update(7.0, at_rest) == pytest.approx(0.0, abs=1e-15)
    # 0.254 s after the first sample is the sample k = 25: t = 25 / 100 s on the grid
    assert c.excitation_time(7.254) == 25 * (1 / 100.0)
    moved = Measurement(theta=0.2, tip_deflection=0.0, theta_dot=1.0)
    expected = c.signal_value(0.25) + 2.0 * (0.1 - 0.2) - 0.5 * 1.0
    assert c.update(7.25, moved) == pytest.approx(expected, abs=1e-15)
    assert c.limit_violation(moved) is None
    assert "angle_limit" in c.limit_violation(Measurement(theta=0.41, tip_deflection=0.0))
    assert "rate_limit" in c.limit_violation(Measurement(0.1, 0.0, theta_dot=-5.5))
    assert not c.finished(7.99) and c.finished(8.0)
    assert c.signal_value(1.0) == 0.0  # nothing past the duration
    # with a rest: the hold alone after the duration, the end after duration + rest
    c = ExcitationController(d.with_values({"rest": 0.5}))
    c.set_reference(0.1)
    c.update(7.0, at_rest)
    assert c.update(8.2, moved) == pytest.approx(2.0 * (0.1 - 0.2) - 0.5 * 1.0, abs=1e-15)
    assert not c.finished(8.49) and c.finished(8.5)


@pytest.mark.parametrize("values, needle", [
    (dict(amplitude=12.0), "voltage_limit"),
    (dict(f_end=600.0), "Nyquist"),
    (dict(signal="prbs", bit_period=1e-4), "bit_period"),
    (dict(signal="multisine", f_start=0.01, f_end=0.02, duration=1.0), "no harmonic"),
    (dict(signal="sine"), "signal"),
    (dict(duration=-1.0), "duration"),
    (dict(rest=-1.0), "rest"),
])
def test_bad_parameters_are_refused_with_a_reason(ros_context, values, needle):
    with pytest.raises(ParameterError, match=needle):
        _exciter(ros_context, **values)


def test_exciter_is_a_registered_executable():
    exe = EXECUTABLES["exciter"]
    assert exe.script == "viscobeam-exciter"
    assert exe.entry_point == "viscobeam_ros.ros.exciter_node:main"


def test_the_parameter_table_in_the_docs_is_current():
    docs = Path(__file__).resolve().parents[2] / "docs" / "identification.md"
    assert markdown_table().strip() in docs.read_text(encoding="utf-8")
