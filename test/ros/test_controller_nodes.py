"""ROS tests of the controller nodes (:mod:`viscobeam_ros.ros.controller_nodes`).

End to end, in lock-step: the simulator and each controller run as separate processes
(loopback discovery, a ROS domain of this module's own), the simulator waiting for each
command (``lockstep``), the controller answering every measurement set on its grid
(``lockstep``) with the reference given as a parameter from t = 0; a recorder node in this
process records ``joint_states`` and ``beam/deflection`` by stamp (:mod:`lockstep_runs`).
Nothing depends on wall-clock timing: the ROS run equals the offline
:func:`~viscobeam_ros.control.closed_loop.closed_loop` sample for sample.  In-process tests
(private ``Context``) cover the exact-time pairing, stale measurements (on /clock time) and
bad parameters;
subprocess tests cover the exit status.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from conftest import reserved_domain
from geometry_msgs.msg import PointStamped
from lockstep_runs import DT, SOFT_ARM, START_TIMEOUT, env, lockstep_run
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock as RosClock
from std_msgs.msg import Float64

from viscobeam_ros.control.closed_loop import closed_loop
from viscobeam_ros.control.controllers import LQGController, make_controller
from viscobeam_ros.control.design import CONTROLLERS
from viscobeam_ros.control.shaping import shaper_for_model
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model.parameters import ParameterError
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.ros.controller_nodes import ControllerNode, markdown_table

REPO = Path(__file__).resolve().parents[2]
#: Rest-to-rest manoeuvre: reference (rad, a parameter from t = 0) and recorded length (s).
TARGET = 1.0
DURATION = 3.0
#: Residual-vibration window, s (both have settled by then, docs/control.md).
RESIDUAL_FROM = 2.0
#: Agreement with the offline loop (rad, m): the same float operations on both sides, so
#: only a different sample or command could differ (by 1e-6 and more: one tick late).
AGREEMENT = 1e-9
#: Controllers run through ROS in lock-step here; the MPC's lock-step run is the end-to-end
#: test's (test/e2e/test_lockstep_determinism.py: the lab arm, under two CPU burners), to
#: keep the suite's time budget.
LOCKSTEP_KINDS = ("pd", "lqg")
#: LQG must cut the residual tip RMS of PD by at least this factor (measured ~50 over
#: t >= 2 s of a 3 s run, docs/control.md).
RESIDUAL_FACTOR = 10.0


@pytest.fixture(scope="module")
def ros_runs(tmp_path_factory):
    """Both manoeuvres through ROS in lock-step: {kind: recorded arrays}."""
    tmp = tmp_path_factory.mktemp("ros_closed_loop")
    stop_signal = {"pd": signal.SIGTERM, "lqg": signal.SIGINT}
    runs = {}
    with reserved_domain() as domain:
        for kind in LOCKSTEP_KINDS:
            runs[kind] = lockstep_run(kind, domain, tmp, DURATION,
                                      ["-p", f"config_file:={SOFT_ARM}"], TARGET,
                                      stop_signal[kind])
    return runs


def _offline(kind: str):
    params = load_config(SOFT_ARM)
    return closed_loop(ArmSystem(params), make_controller(kind, params), TARGET, DURATION, DT)


@pytest.mark.parametrize("kind", LOCKSTEP_KINDS)
def test_ros_lockstep_manoeuvre_equals_the_offline_loop(ros_runs, kind):
    run = ros_runs[kind]
    offline = _offline(kind)
    d_theta = np.max(np.abs(run["theta"] - offline.theta))
    d_tip = np.max(np.abs(run["tip"] - offline.tip_deflection))
    print(f"{kind}: max |theta_ros - theta_offline| = {d_theta:.3g} rad, "
          f"max |tip_ros - tip_offline| = {d_tip:.3g} m, wall {run['wall']:.1f} s")
    assert d_theta <= AGREEMENT and d_tip <= AGREEMENT
    # the hub rate and the motor torque N K_m i of joint_states too
    np.testing.assert_allclose(run["theta_dot"], offline.theta_dot, rtol=0, atol=AGREEMENT)
    gain = load_config(SOFT_ARM).motor.torque_gain
    np.testing.assert_allclose(run["effort"], gain * offline.current, rtol=0, atol=AGREEMENT)
    assert abs(run["theta"][-1] - TARGET) / TARGET < 0.01


def test_ros_lqg_cuts_residual_vibration(ros_runs):
    rms = {}
    for kind in LOCKSTEP_KINDS:
        run = ros_runs[kind]
        window = run["t"] >= RESIDUAL_FROM
        rms[kind] = float(np.sqrt(np.mean(run["tip"][window] ** 2)))
    factor = rms["pd"] / rms["lqg"]
    print(f"residual tip RMS (t >= {RESIDUAL_FROM} s): PD {rms['pd']:.3g} m, "
          f"LQG {rms['lqg']:.3g} m, factor {factor:.3g}")
    assert factor > RESIDUAL_FACTOR


def test_ros_processes_exit_cleanly_on_signals(ros_runs):
    # pd_controller got SIGTERM, lqg_controller SIGINT, the simulators SIGINT
    assert {kind: ros_runs[kind]["exit"] for kind in LOCKSTEP_KINDS} == {
        kind: {kind: 0, "simulator": 0} for kind in LOCKSTEP_KINDS}


# -- in-process node tests ------------------------------------------------------------------
@pytest.fixture
def ros_context(ros_domain):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)


#: Interval of the probe's measurements, s: a 200 Hz sensor, slower than the executor
#: takes messages, so that its sets pair (a faster one would overflow the queues).
PROBE_PERIOD = 0.005


def _spin_for(executor, seconds: float, action=None) -> None:
    end = time.monotonic() + seconds
    next_action = time.monotonic()
    while time.monotonic() < end:
        if action is not None and time.monotonic() >= next_action:
            action()
            next_action += PROBE_PERIOD
        executor.spin_once(timeout_sec=min(0.002, seconds))


def _spin_until(executor, condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        executor.spin_once(timeout_sec=0.01)


def _stamp(msg, ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return msg


class Probe(Node):
    """Publishes stamped measurements and a reference; records the controller's voltages."""

    def __init__(self, kind: str, listen: bool = True, **kwargs) -> None:
        super().__init__("controller_probe", **kwargs)
        self.joint = self.create_publisher(JointState, "joint_states", 100)
        self.tip = self.create_publisher(PointStamped, "tip/position", 100)
        self.reference = self.create_publisher(Float64, f"{kind}_controller/reference", 10)
        self.voltages: list[tuple[float, float]] = []
        self.stamp_ns = 0
        if listen:
            self.listen()

    def listen(self):
        """Subscribe to motor/voltage (recorded in ``voltages``); the subscription."""
        return self.create_subscription(
            Float64, "motor/voltage", lambda m: self.voltages.append((time.monotonic(), m.data)),
            10)

    def measure(self, theta: float, tip: float = 0.0, joint_ns: int | None = None,
                tip_ns: int | None = None) -> None:
        """One tick's measurements, stamped with the next tick (or the stamps given)."""
        self.stamp_ns += 1_000_000
        self.joint.publish(_stamp(JointState(name=["hub_joint"], position=[theta],
                                             velocity=[0.0], effort=[0.0]),
                                  self.stamp_ns if joint_ns is None else joint_ns))
        point = _stamp(PointStamped(), self.stamp_ns if tip_ns is None else tip_ns)
        point.point.y = tip
        self.tip.publish(point)


def test_controller_never_pairs_different_stamps(ros_context):
    """Lock-step controller fed joint_states and tip/position of mismatched stamps: only
    the sets whose two stamps agree reach the controller, each once, at its stamp."""
    node = ControllerNode("pd", context=ros_context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("reference", value=0.5)])
    seen = []
    update = node.controller.update

    def recording_update(t, measurement):
        seen.append((t, measurement))
        return update(t, measurement)
    node.controller.update = recording_update
    probe = Probe("pd", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    period_ns = 10_000_000  # the default 100 Hz
    try:
        _spin_until(executor, lambda: probe.joint.get_subscription_count() > 0
                    and probe.tip.get_subscription_count() > 0, START_TIMEOUT, "discovery")
        # sample k: theta = k, tip = k mm; every third sample its tip carries the stamp of
        # the sample before (already answered): no set of that sample can complete
        for k in range(1, 13):
            ns = k * period_ns
            mismatched = k % 3 == 0
            probe.measure(float(k), k * 1e-3, joint_ns=ns,
                          tip_ns=ns - period_ns if mismatched else ns)
            wanted = len([j for j in range(1, k + 1) if j % 3])
            _spin_until(executor, (lambda: node.sync.pending == 2) if mismatched else
                        (lambda: node.samples == wanted), START_TIMEOUT, f"sample {k}")
        assert [round(t * 1e9) for t, _ in seen] == [k * period_ns for k in range(1, 13)
                                                     if k % 3]
        for t, m in seen:
            k = round(t * 1e9) // period_ns
            assert m.theta == float(k) and m.tip_deflection == k * 1e-3
        # each mismatched sample leaves two incomplete sets (its joint, the stray tip),
        # dropped when the next set completes; the last two are still pending
        assert node.sync.dropped == 6 and node.sync.pending == 2
        assert node.skipped_samples == 3 and node.samples == 8
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


class CommandListener(Node):
    """A reader of motor/voltage that joins when created: the values it received."""

    def __init__(self, name: str, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.values: list[float] = []
        self.create_subscription(Float64, "motor/voltage",
                                 lambda m: self.values.append(m.data), 10)


def test_lockstep_commands_reach_the_simulator_once_whatever_matched_first(ros_context):
    """Lock-step, the two start-up races of the command path, by counts:

    * the first command is held until the node sending the measurements (here the probe,
      in the simulator's place) subscribes to motor/voltage and every reader is matched: a
      recorder-like listener matched before gets it once, like the sender;
    * a command written while no reader was matched is written again when one matches,
      and a reader joining after a command that reached a reader gets no old one.
    """
    node = ControllerNode("pd", context=ros_context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("reference", value=0.5)])
    probe = Probe("pd", listen=False, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    period_ns = 10_000_000  # the default 100 Hz
    listeners = []

    def answer(k: int, theta: float) -> float:
        probe.measure(theta, 0.0, joint_ns=k * period_ns, tip_ns=k * period_ns)
        _spin_until(executor, lambda: node.samples == k, START_TIMEOUT, f"sample {k}")
        return node._command

    def matched(count: int, what: str) -> None:
        _spin_until(executor, lambda: node._pub.get_subscription_count() == count,
                    START_TIMEOUT, what)

    def join(name: str) -> CommandListener:
        listener = CommandListener(name, context=ros_context)
        executor.add_node(listener)
        listeners.append(listener)
        return listener

    def sent() -> list[float]:
        return [v for _, v in probe.voltages]

    try:
        _spin_until(executor, lambda: probe.joint.get_subscription_count() > 0
                    and probe.tip.get_subscription_count() > 0, START_TIMEOUT, "discovery")
        recorder = join("recorder_like")
        matched(1, "the recorder-like listener")
        first = answer(1, 0.0)  # the sender has no command subscription yet: held
        assert node.held_commands == 1 and node._held == first and not node._path_ready
        command_sub = probe.listen()
        _spin_until(executor, lambda: sent() and recorder.values, START_TIMEOUT,
                    "the held command")
        second = answer(2, 0.1)
        _spin_until(executor, lambda: len(sent()) == 2 and len(recorder.values) == 2,
                    START_TIMEOUT, "sample 2")
        assert sent() == recorder.values == [first, second] and first != second
        # every reader gone: the next command reaches nobody, and goes to the next reader
        probe.destroy_subscription(command_sub)
        executor.remove_node(recorder)
        recorder.destroy_node()
        listeners.remove(recorder)
        matched(0, "no reader")
        third = answer(3, 0.2)
        assert node.late_matches == 0
        early = join("early_listener")
        _spin_until(executor, lambda: early.values, START_TIMEOUT, "the command again")
        assert node.late_matches == 1
        late = join("late_listener")  # the last command reached a reader: not written again
        matched(2, "the late listener")
        fourth = answer(4, 0.3)
        _spin_until(executor, lambda: len(early.values) == 2 and late.values, START_TIMEOUT,
                    "sample 4")
        assert early.values == [third, fourth] and late.values == [fourth]
        assert node.late_matches == 1 and node.held_commands == 1
    finally:
        executor.shutdown()
        for other in (*listeners, probe):
            other.destroy_node()
        node.destroy_node()


def _set_clock(executor, probe, node, ns: int) -> None:
    """Publish /clock = ``ns`` until the node's (simulated) clock reads it."""
    def arrived():
        return node.get_clock().now().nanoseconds == ns
    for _ in range(int(START_TIMEOUT / 0.2)):
        probe.clock.publish(RosClock(clock=Time(sec=ns // 1_000_000_000,
                                                nanosec=ns % 1_000_000_000)))
        deadline = time.monotonic() + 0.2
        while not arrived() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        if arrived():
            return
    raise AssertionError(f"/clock {ns} ns never reached the controller")


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_stale_measurement_publishes_zero_volts(ros_context, kind):
    """On simulation time (``use_sim_time``, /clock from the test): a measurement is stale
    exactly when the node's clock is more than ``stale_timeout`` past its arrival; each
    timer period is released by one /clock step and awaited by the node's counters, so the
    test depends on stamps and sequence only, never on the wall clock."""
    stale_timeout = 0.1
    overrides = [Parameter("stale_timeout", value=stale_timeout),
                 Parameter("use_sim_time", value=True)]
    if kind != "pd":
        overrides.append(Parameter("config_file", value=str(SOFT_ARM)))
    node = ControllerNode(kind, context=ros_context, parameter_overrides=overrides)
    probe = Probe(kind, context=ros_context)
    probe.clock = probe.create_publisher(RosClock, "/clock", 10)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    period = round(node.controller.period * 1e9)

    def periods() -> int:  # timer callbacks so far (each counts one of these)
        return node.samples + node.stale_samples + node.skipped_samples

    def release(ns: int) -> None:
        """Advance the clock to ``ns`` (one timer period) and wait for its callback."""
        before = periods()
        _set_clock(executor, probe, node, ns)
        _spin_until(executor, lambda: periods() > before, START_TIMEOUT, f"period at {ns}")

    def fresh(ns: int) -> None:
        """A measurement set stamped ``ns`` at clock ``ns``, used by the period after it."""
        probe.measure(0.0, joint_ns=ns, tip_ns=ns)
        _spin_until(executor, lambda: node._newest is not None and node._newest[0] == ns,
                    START_TIMEOUT, f"the set stamped {ns}")
        samples = node.samples
        release(ns + period)
        assert node.samples == samples + 1 and not node.stale
        # 0.5 rad short of the reference: positive (PD, LQG: above 1 V).  The MPC on its
        # timer has a wall-clock time limit, and a solve it cuts short falls back to the
        # shifted plan or the LQR: only the sign does not depend on the machine's load.
        assert node._command > (0.0 if kind == "mpc" else 1.0)
        heard(node._command)

    def heard(volts: float) -> None:  # the newest voltage on motor/voltage (one stream)
        _spin_until(executor, lambda: probe.voltages and probe.voltages[-1][1] == volts,
                    START_TIMEOUT, f"{volts} V on motor/voltage")

    try:
        _set_clock(executor, probe, node, period)
        _spin_until(executor, lambda: probe.reference.get_subscription_count() > 0
                    and probe.joint.get_subscription_count() > 0
                    and probe.tip.get_subscription_count() > 0, START_TIMEOUT, "discovery")
        probe.reference.publish(Float64(data=0.5))
        _spin_until(executor, lambda: node.reference == 0.5, START_TIMEOUT, "the reference")
        t = 2 * period
        _set_clock(executor, probe, node, t)
        for _ in range(5):
            fresh(t)
            t += period
        # silence after the set that arrived at t - period (the clock is at t): held
        # (skipped) while its age is at most stale_timeout, 0 V every period after that
        last = t - period
        ages = []
        for _ in range(15):
            t += period
            stale, skipped = node.stale_samples, node.skipped_samples
            release(t)
            ages.append(t - last)
            if t - last > stale_timeout * 1e9:
                assert node.stale and node.stale_samples == stale + 1, t - last
                heard(0.0)
            else:
                assert not node.stale and node.skipped_samples == skipped + 1, t - last
        assert sum(age > stale_timeout * 1e9 for age in ages) == 6  # 110 .. 160 ms
        # measurements back: the controller resumes (reset at the measured angle)
        _set_clock(executor, probe, node, t)
        fresh(t)
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


def test_timer_controller_sends_nothing_until_its_readers_are_matched(ros_context):
    """``wait_for_subscribers`` 2 on the timer (on /clock time): with the probe as the only
    reader of motor/voltage, timer periods pass and nothing is sent (not even the 0 V of
    the start-up); once a second reader subscribes, the next period publishes."""
    node = ControllerNode("pd", context=ros_context, parameter_overrides=[
        Parameter("use_sim_time", value=True), Parameter("wait_for_subscribers", value=2)])
    probe = Probe("pd", context=ros_context)
    probe.clock = probe.create_publisher(RosClock, "/clock", 10)
    executor = SingleThreadedExecutor(context=ros_context)
    for n in (node, probe):
        executor.add_node(n)
    reader = None
    period = round(node.controller.period * 1e9)
    try:
        _spin_until(executor, lambda: node._pub.get_subscription_count() == 1, START_TIMEOUT,
                    "the probe's subscription")
        for k in range(1, 4):
            _set_clock(executor, probe, node, k * period)
            _spin_until(executor, lambda: node.waiting_periods >= k, START_TIMEOUT,
                        f"waiting period {k}")
        assert node.stale_samples == node.samples == 0 and probe.voltages == []
        reader = rclpy.create_node("second_reader", context=ros_context)
        reader.create_subscription(Float64, "motor/voltage", lambda m: None, 10)
        executor.add_node(reader)
        _spin_until(executor, lambda: node._pub.get_subscription_count() == 2, START_TIMEOUT,
                    "the second reader")
        waited = node.waiting_periods
        _set_clock(executor, probe, node, 4 * period)
        _spin_until(executor, lambda: probe.voltages, START_TIMEOUT, "a command")
        assert node.waiting_periods == waited and node.stale_samples == 1  # start-up 0 V
        assert probe.voltages[-1][1] == 0.0
    finally:
        executor.shutdown()
        for n in (reader, probe, node):
            if n is not None:
                n.destroy_node()


def test_lqg_node_uses_the_configured_plant(ros_context):
    params = load_config(SOFT_ARM)
    node = ControllerNode("lqg", context=ros_context, parameter_overrides=[
        Parameter("config_file", value=str(SOFT_ARM)),
        Parameter("beam.viscosity", value=2.0e7)])
    try:
        assert node.model_parameters == params.with_values({"beam.viscosity": 2.0e7})
        offline = LQGController(node.model_parameters)
        np.testing.assert_allclose(node.controller.gain, offline.gain)
        assert node.get_parameter("beam.length").value == params.beam.length
        descriptor = node.describe_parameter("tip_weight")
        assert "tip deflection" in descriptor.description and descriptor.read_only
        assert descriptor.floating_point_range[0].from_value == 0.0
        assert "read-only" in node.describe_parameter("rate_hz").additional_constraints
    finally:
        node.destroy_node()


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_reference_parameter_is_known_and_used(ros_context, kind, capfd):
    """``-p reference:=1.0`` (issue 22.12): used, and no "unknown parameter" warning for it;
    a parameter no node has still gets one, naming it."""
    node = ControllerNode(kind, context=ros_context, cli_args=[
        "--ros-args", "-p", "reference:=1.0", "-p", "no_such_key:=3.0"])
    try:
        assert node.reference == 1.0 and node.controller.reference == 1.0
        assert node.get_parameter("reference").value == 1.0
    finally:
        node.destroy_node()
    err = capfd.readouterr().err
    assert "ignoring unknown parameter 'reference'" not in err, err
    assert "ignoring unknown parameter 'no_such_key'" in err, err


@pytest.mark.parametrize("kind, name, value, needles", [
    ("pd", "kp", -1.0, ("kp", "out of range")),
    ("pd", "kp", 5, ("kp", "expected double", "5.0")),
    ("pd", "stale_timeout", 0.0, ("stale_timeout", ">= 0.001")),
    ("lqg", "tip_noise", 0.0, ("tip_noise", ">= 1e-12")),
    ("lqg", "beam.length", -0.5, ("beam.length",)),
    ("lqg", "config_file", "/nonexistent/arm.yaml", ("config_file", "/nonexistent/arm.yaml")),
    ("mpc", "horizon", 0, ("horizon", "out of range")),
    ("mpc", "horizon", 2.5, ("horizon",)),
    ("mpc", "slew_limit", 1.0, ("slew_limit", "infeasible constraint set")),
    ("mpc", "voltage_limit", 0.0, ("voltage_limit",)),
    ("mpc", "tip_penalty", -1.0, ("tip_penalty",)),
    ("mpc", "time_limit", 0.5, ("time_limit", "sample period")),
])
def test_bad_parameter_raises_naming_it(ros_context, kind, name, value, needles):
    with pytest.raises(ParameterError) as info:
        ControllerNode(kind, context=ros_context,
                       parameter_overrides=[Parameter(name, value=value)])
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


@pytest.mark.parametrize("lockstep, time_limit", [(False, 0.003), (True, 0.0)])
def test_mpc_node_time_limit_only_on_its_timer(ros_context, lockstep, time_limit):
    """Timer-driven: OSQP's per-sample time limit; lock-step: the iteration budget only
    (a run equal to the offline loop on any machine).  The MPC's counters are in the
    status values of /diagnostics."""
    node = ControllerNode("mpc", context=ros_context, parameter_overrides=[
        Parameter("config_file", value=str(SOFT_ARM)), Parameter("lockstep", value=lockstep),
        Parameter("horizon", value=10)])
    try:
        assert node.controller.mpc.time_limit == time_limit
        assert node.controller.mpc.horizon == 10
        assert node.get_parameter("horizon").value == 10
        assert "read-only" in node.describe_parameter("slew_limit").additional_constraints
        status = node.controller.diagnostics()
        assert {"solves", "failures", "plan_fallbacks", "lqr_fallbacks", "p99_solve_ms",
                "time_limit_s"} <= set(status)
        assert status["time_limit_s"] == f"{time_limit:g}"
        # and they go out on /diagnostics with the node's own counters
        heard = []
        listener = Node("mpc_diagnostics_listener", context=ros_context)
        listener.create_subscription(DiagnosticArray, "/diagnostics", heard.append, 10)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        executor.add_node(listener)
        try:
            _spin_until(executor, lambda: listener.count_publishers("/diagnostics") > 0
                        and node.count_subscribers("/diagnostics") > 0, START_TIMEOUT,
                        "discovery of /diagnostics")
            node.publish_status()
            _spin_until(executor, lambda: heard, START_TIMEOUT, "the MPC node's status")
        finally:
            executor.shutdown()
            listener.destroy_node()
        values = {kv.key: kv.value for kv in heard[-1].status[0].values}
        assert values["time_limit_s"] == f"{time_limit:g}" and "samples" in values
        assert values["lqr_fallbacks"] == "0" and values["lockstep"] == str(lockstep).lower()
    finally:
        node.destroy_node()


def test_bad_parameter_exits_nonzero_naming_it(ros_domain, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "viscobeam_ros.ros.controller_nodes", "lqg",
                           "--ros-args", "-p", "voltage_weight:=-1.0"],
                          env=env(ros_domain), capture_output=True, text=True,
                          timeout=START_TIMEOUT, cwd=REPO)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("lqg_controller: error:"), proc.stderr
    assert "voltage_weight" in lines[0]


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_docs_parameter_table_is_generated(kind):
    text = (REPO / "docs" / "control.md").read_text(encoding="utf-8")
    begin, end = f"<!-- {kind}-parameters -->\n", f"<!-- /{kind}-parameters -->"
    assert text.split(begin)[1].split(end)[0] == markdown_table(kind), \
        f"regenerate with: ./dev docs {kind}-parameters"


#: The shaped lock-step run (issue 26): PD + ZVD on the first two modes, 1 s (past the
#: shaper's 0.40 s and the move's steepest part).
SHAPED_DURATION = 1.0
SHAPER_ARGS = ("-p", "shaper:=zvd", "-p", "shaper_modes:=1,2")


def test_ros_lockstep_with_a_shaper_equals_the_offline_loop(tmp_path):
    """With ``shaper`` on, the ROS loop in lock-step still equals the offline loop sample
    for sample, and ``~/shaped_reference`` carries the offline shaped reference in order."""
    with reserved_domain() as domain:
        run = lockstep_run("pd", domain, tmp_path, SHAPED_DURATION,
                           ["-p", f"config_file:={SOFT_ARM}"], TARGET,
                           controller_args=SHAPER_ARGS)
    params = load_config(SOFT_ARM)
    controller = make_controller("pd", params)
    controller.set_shaper(shaper_for_model(params, "zvd", "1,2"))
    offline = closed_loop(ArmSystem(params), controller, TARGET, SHAPED_DURATION, DT)
    assert np.max(np.abs(run["theta"] - offline.theta)) <= AGREEMENT
    assert np.max(np.abs(run["tip"] - offline.tip_deflection)) <= AGREEMENT
    np.testing.assert_allclose(run["theta_dot"], offline.theta_dot, rtol=0, atol=AGREEMENT)
    # one shaped reference per sample (held for 10 simulator steps offline).  The controller
    # waited for the recorder (wait_for_subscribers), so every one from sample 1 on was
    # written to it; sample 0's went out while the first command was held, perhaps before
    # the controller's writer had matched the recorder.  The last ones may arrive after the
    # recording stopped.  So: a run of the offline samples from sample 0 or 1, in order,
    # none repeated or missing between
    samples = offline.shaped_reference[::round(controller.period / DT)]
    heard = run["shaped"]
    offsets = [i for i in range(samples.size - heard.size + 1)
               if np.array_equal(heard, samples[i:i + heard.size])]
    print(f"heard {heard.size} of {samples.size} shaped references, from sample {offsets}")
    assert heard.size > 0 and offsets and offsets[0] <= 1
    # the 9 impulses (3 x 3) fall on 9 different samples: a staircase of 9 levels
    assert np.unique(samples).size == controller.shaper.times.size == 9
    assert run["exit"] == {"pd": 0, "simulator": 0}
