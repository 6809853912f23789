"""ROS tests of the controller nodes (:mod:`viscobeam_ros.ros.controller_nodes`).

End to end: the simulator and each controller run as separate processes (loopback discovery,
a ROS domain of this module's own), the controller on the simulator's ``/clock``
(``use_sim_time``), and a recorder node in this process sends the reference and records
``joint_states``, ``beam/deflection`` and ``motor/voltage``.  One simulator serves both
manoeuvres (``~/reset`` between them).  In-process tests (private ``Context``) cover stale
measurements and bad parameters; subprocess tests cover the exit status.

Offline vs ROS: the ROS run is compared with :func:`viscobeam_ros.control.closed_loop.closed_loop`
shifted to the sample at which the reference took effect.  They agree to rounding when each
voltage reaches the simulator before its next tick (the simulator at ``real_time_factor``
:data:`REAL_TIME_FACTOR` leaves a tick of wall time for the round trip); a command that misses
its tick is applied 1 ms late, which the tolerances below allow for.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from conftest import reserved_domain
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from viscobeam_ros.control.closed_loop import ClosedLoopResult, closed_loop, controller_steps
from viscobeam_ros.control.controllers import LQGController, make_controller
from viscobeam_ros.control.design import CONTROLLERS, DEFAULT_VOLTAGE_LIMIT, design_class
from viscobeam_ros.io.config import load_config, model_params_yaml
from viscobeam_ros.model.parameters import ParameterError
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.simulator import Simulator
from viscobeam_ros.ros.controller_nodes import ControllerNode, markdown_table

REPO = Path(__file__).resolve().parents[2]
SOFT_ARM = REPO / "config" / "soft_arm.yaml"
#: Rest-to-rest manoeuvre: reference step (rad) and recorded length after it (s).
TARGET = 1.0
DURATION = 4.0
#: Residual-vibration window starts this long after the reference step, s.
RESIDUAL_FROM = 2.0
#: Controller samples (at 0 V, holding) before the reference is sent.
WARM_UP_SAMPLES = 3
#: Wall time given to the simulator to latch a voltage, and to a controller to take the
#: reference, before the next step, s (2 ms was too short on a loaded 2-core machine: a
#: command then acted one sample late).
LATCH_WAIT = 0.02
REFERENCE_WAIT = 0.2
#: Simulator step, s (its default rate 1 kHz).
DT = 1e-3
#: Wall-time limits, s.
START_TIMEOUT = 20.0
EXIT_TIMEOUT = 5.0
#: Agreement with the offline loop: hub angle (rad) and tip deflection (m), max difference.
THETA_AGREEMENT = 1e-3
TIP_AGREEMENT = 1e-3
#: LQG must cut the residual tip RMS of PD by at least this factor (measured: ~25, see
#: docs/control.md).
RESIDUAL_FACTOR = 10.0


def _env(domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


def _start(args: list[str], env: dict, log: Path) -> subprocess.Popen:
    fh = open(log, "w")
    try:
        return subprocess.Popen([sys.executable, "-m", *args], env=env, stdout=fh,
                                stderr=subprocess.STDOUT, cwd=REPO)
    finally:
        fh.close()


def _stop(proc: subprocess.Popen, sig: int) -> int | None:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=EXIT_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


class Recorder(Node):
    """Sends the reference, records joint_states, tip (from the profile) and voltages."""

    def __init__(self, **kwargs) -> None:
        super().__init__("controller_test_recorder", **kwargs)
        sensor = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(JointState, "joint_states", self._on_joint, sensor)
        self.create_subscription(JointState, "beam/deflection", self._on_profile, sensor)
        self.create_subscription(Float64, "motor/voltage", self._on_voltage,
                                 QoSProfile(depth=1000))
        self.reset_client = self.create_client(Trigger, "viscobeam_simulator/reset")
        self.step_client = self.create_client(Trigger, "viscobeam_simulator/step")
        self.references = {kind: self.create_publisher(Float64, f"{kind}_controller/reference",
                                                       QoSProfile(depth=10))
                           for kind in CONTROLLERS}
        self.clear()

    def clear(self) -> None:
        self.joint: dict[int, tuple[float, float, float]] = {}
        self.tip: dict[int, float] = {}
        self.voltages: list[float] = []

    def _on_joint(self, msg: JointState) -> None:
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.joint[ns] = (msg.position[0], msg.velocity[0], msg.effort[0])

    def _on_profile(self, msg: JointState) -> None:
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.tip[ns] = msg.position[-1]

    def _on_voltage(self, msg: Float64) -> None:
        self.voltages.append(msg.data)

    @property
    def last_stamp(self) -> float:
        return max(self.joint) * 1e-9 if self.joint else -math.inf


def _spin_for(executor, seconds: float, action=None) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if action is not None:
            action()
        executor.spin_once(timeout_sec=min(0.002, seconds))


def _spin_until(executor, condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        executor.spin_once(timeout_sec=0.01)


def _call(recorder: Recorder, executor, client, request, what: str):
    future = client.call_async(request)
    _spin_until(executor, future.done, START_TIMEOUT, what)
    return future.result()


def _step(recorder: Recorder, executor, ticks: int) -> None:
    """``ticks`` calls of the paused simulator's ``~/step``, sent together, served in order."""
    futures = [recorder.step_client.call_async(Trigger.Request()) for _ in range(ticks)]
    _spin_until(executor, lambda: all(f.done() for f in futures), START_TIMEOUT, "~/step")
    for future in futures:
        assert future.result().success, future.result().message


def _lockstep_sample(recorder: Recorder, executor, ticks: int) -> None:
    """Step the paused simulator one controller period; wait for the controller's answer."""
    count = len(recorder.voltages)
    _step(recorder, executor, ticks)
    _spin_until(executor, lambda: len(recorder.voltages) > count, START_TIMEOUT,
                "the controller's voltage")
    # the simulator receives the voltage from the controller; give it time to latch it
    _spin_for(executor, LATCH_WAIT)


def _manoeuvre(recorder: Recorder, executor, kind: str) -> dict:
    """Reference step on a running controller in lock-step; the recorded arrays (stamps s)."""
    ticks = controller_steps(design_class(kind)().period, DT)
    recorder.clear()
    deadline = time.monotonic() + START_TIMEOUT
    while len(recorder.voltages) < WARM_UP_SAMPLES:  # until the controller answers
        assert time.monotonic() < deadline, "the controller never published a voltage"
        _step(recorder, executor, ticks)
        _spin_for(executor, 0.05)
    _lockstep_sample(recorder, executor, ticks)
    assert recorder.references[kind].get_subscription_count() > 0
    recorder.references[kind].publish(Float64(data=TARGET))
    _spin_for(executor, REFERENCE_WAIT)
    recorder.clear()
    for _ in range(int(round((DURATION + 0.1) / (ticks * DT)))):
        _lockstep_sample(recorder, executor, ticks)
    stamps = np.array(sorted(set(recorder.joint) & set(recorder.tip)), dtype=np.int64)
    joint = np.array([recorder.joint[s] for s in stamps])
    return {"t": stamps * 1e-9, "theta": joint[:, 0], "theta_dot": joint[:, 1],
            "effort": joint[:, 2], "tip": np.array([recorder.tip[s] for s in stamps]),
            "voltage": np.array(recorder.voltages), "ticks": np.diff(stamps)}


@pytest.fixture(scope="module")
def ros_runs(tmp_path_factory):
    """Both manoeuvres through ROS: {kind: recorded arrays}, plus exit codes and timings."""
    tmp = tmp_path_factory.mktemp("ros_closed_loop")
    params_file = tmp / "params.yaml"
    params_file.write_text(
        model_params_yaml(load_config(SOFT_ARM))
        + "viscobeam_simulator:\n  ros__parameters:\n    publish_clock: true\n"
        "    start_paused: true\n    marker_rate_hz: 0.0\n    command_timeout: 0.0\n"
        + "".join(f"{kind}_controller:\n  ros__parameters:\n    use_sim_time: true\n"
                  for kind in CONTROLLERS))
    with reserved_domain() as domain:
        env = _env(domain)
        ros_args = ["--ros-args", "--params-file", str(params_file)]
        sim = _start(["viscobeam_ros.ros.simulator_node", *ros_args], env, tmp / "simulator.log")
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        recorder = Recorder(context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(recorder)
        runs = {"exit": {}, "wall": {}, "logs": tmp}
        stop_signal = {"pd": signal.SIGTERM, "lqg": signal.SIGINT}
        try:
            for client in (recorder.reset_client, recorder.step_client):
                assert client.wait_for_service(timeout_sec=START_TIMEOUT), \
                    (tmp / "simulator.log").read_text()
            for kind in CONTROLLERS:
                _call(recorder, executor, recorder.reset_client, Trigger.Request(), "~/reset")
                wall = time.monotonic()
                proc = _start(["viscobeam_ros.ros.controller_nodes", kind, *ros_args], env,
                              tmp / f"{kind}.log")
                try:
                    runs[kind] = _manoeuvre(recorder, executor, kind)
                finally:
                    runs["exit"][kind] = _stop(proc, stop_signal[kind])
                runs["wall"][kind] = time.monotonic() - wall
        finally:
            executor.shutdown()
            recorder.destroy_node()
            rclpy.try_shutdown(context=ctx)
            runs["exit"]["simulator"] = _stop(sim, signal.SIGINT)
        return runs


def _aligned(run: dict) -> tuple[dict, float]:
    """The ROS run from the sample where the voltage first acted; its start time."""
    moved = np.nonzero(run["effort"] != 0.0)[0]
    assert moved.size, "the arm never moved"
    t0 = run["t"][moved[0]] - DT
    keep = (run["t"] >= t0 - 1e-9) & (run["t"] <= t0 + DURATION + 1e-9)
    aligned = {key: run[key][keep] for key in ("t", "theta", "theta_dot", "tip")}
    aligned["t"] = aligned["t"] - t0
    return aligned, t0


def _offline(kind: str) -> ClosedLoopResult:
    params = load_config(SOFT_ARM)
    return closed_loop(ArmSystem(params), make_controller(kind, params),
                       TARGET, DURATION, DT)


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_ros_manoeuvre_ends_on_target_and_matches_offline(ros_runs, kind):
    run, t0 = _aligned(ros_runs[kind])
    assert np.all(ros_runs[kind]["ticks"] == 1_000_000), "lost joint_states samples"
    period = design_class(kind)().period
    # the reference takes effect at a controller sample of the simulation-time grid
    assert abs(t0 / period - round(t0 / period)) < 1e-6, t0
    assert run["t"][-1] == pytest.approx(DURATION, abs=1e-6)
    final_error = abs(run["theta"][-1] - TARGET) / TARGET
    assert final_error < 0.01, final_error
    offline = _offline(kind)
    index = np.rint(run["t"] / DT).astype(int)
    d_theta = np.max(np.abs(run["theta"] - offline.theta[index]))
    d_tip = np.max(np.abs(run["tip"] - offline.tip_deflection[index]))
    print(f"{kind}: max |theta_ros - theta_offline| = {d_theta:.3g} rad, "
          f"max |tip_ros - tip_offline| = {d_tip:.3g} m, wall {ros_runs['wall'][kind]:.1f} s")
    assert d_theta < THETA_AGREEMENT
    assert d_tip < TIP_AGREEMENT
    assert np.max(np.abs(ros_runs[kind]["voltage"])) <= DEFAULT_VOLTAGE_LIMIT


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_ros_each_command_acts_on_its_own_sample(ros_runs, kind):
    """Lock-step check: replaying the controller's commands offline, each held on exactly
    its own sample period from the tick where the first one acted, reproduces the
    simulator's published hub angle, rate and torque to rounding (same core, same
    integrator); a command applied one tick early or late would not."""
    run = ros_runs[kind]
    _, t0 = _aligned(run)
    params = load_config(SOFT_ARM)
    ticks = controller_steps(design_class(kind)().period, DT)
    start = int(np.rint((t0 - run["t"][0]) / DT))
    samples = int(DURATION / (ticks * DT))
    commands = run["voltage"][np.nonzero(run["voltage"])[0][0]:][:samples]
    sim = Simulator(ArmSystem(params), DT)
    replay = []
    for command in np.repeat(commands, ticks):
        x = sim.step([command, 0.0])
        replay.append((x[sim.system.layout.theta], x[sim.system.layout.omega],
                       sim.system.hub_torque(x, [command, 0.0])))
    replay = np.array(replay)
    published = np.column_stack([run["theta"], run["theta_dot"], run["effort"]])
    published = published[start + 1:start + 1 + samples * ticks]
    np.testing.assert_allclose(published, replay, rtol=0, atol=1e-9)


def test_ros_lqg_cuts_residual_vibration(ros_runs):
    rms = {}
    for kind in CONTROLLERS:
        run, _ = _aligned(ros_runs[kind])
        window = run["t"] >= RESIDUAL_FROM
        rms[kind] = float(np.sqrt(np.mean(run["tip"][window] ** 2)))
    factor = rms["pd"] / rms["lqg"]
    print(f"residual tip RMS (t >= {RESIDUAL_FROM} s): PD {rms['pd']:.3g} m, "
          f"LQG {rms['lqg']:.3g} m, factor {factor:.3g}")
    assert factor > RESIDUAL_FACTOR


def test_ros_processes_exit_cleanly_on_signals(ros_runs):
    # pd_controller got SIGTERM, lqg_controller SIGINT
    assert ros_runs["exit"] == {"pd": 0, "lqg": 0, "simulator": 0}, ros_runs["exit"]


# -- in-process node tests ------------------------------------------------------------------
@pytest.fixture
def ros_context(ros_domain):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    yield ctx
    rclpy.try_shutdown(context=ctx)


class Probe(Node):
    """Publishes measurements and a reference; records the controller's voltages."""

    def __init__(self, kind: str, **kwargs) -> None:
        super().__init__("controller_probe", **kwargs)
        self.joint = self.create_publisher(JointState, "joint_states", 10)
        self.tip = self.create_publisher(Float64, "tip_deflection", 10)
        self.reference = self.create_publisher(Float64, f"{kind}_controller/reference", 10)
        self.voltages: list[tuple[float, float]] = []
        self.create_subscription(Float64, "motor/voltage",
                                 lambda m: self.voltages.append((time.monotonic(), m.data)),
                                 10)

    def measure(self, theta: float) -> None:
        self.joint.publish(JointState(name=["hub_joint"], position=[theta], velocity=[0.0],
                                      effort=[0.0]))
        self.tip.publish(Float64(data=0.0))


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_stale_measurement_publishes_zero_volts(ros_context, kind):
    stale_timeout = 0.1
    node = ControllerNode(kind, context=ros_context, parameter_overrides=[
        Parameter("stale_timeout", value=stale_timeout),
        Parameter("config_file", value=str(SOFT_ARM))] if kind == "lqg" else [
        Parameter("stale_timeout", value=stale_timeout)])
    probe = Probe(kind, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    try:
        _spin_until(executor, lambda: probe.reference.get_subscription_count() > 0
                    and len(probe.voltages) > 0, START_TIMEOUT, "discovery")
        # fresh measurements, 0.5 rad short of the reference: a positive voltage
        _spin_for(executor, 0.2, lambda: probe.measure(0.0))
        probe.reference.publish(Float64(data=0.5))
        _spin_for(executor, 0.3, lambda: probe.measure(0.0))
        assert node.reference == 0.5
        assert not node.stale
        assert probe.voltages[-1][1] > 1.0
        # silence: after stale_timeout only 0 V
        silent = time.monotonic()
        _spin_for(executor, 0.4)
        assert node.stale
        late = [v for t, v in probe.voltages if t > silent + stale_timeout + 0.05]
        assert late and all(v == 0.0 for v in late), late
        # measurements back: the controller resumes (reset at the measured angle)
        _spin_for(executor, 0.3, lambda: probe.measure(0.0))
        assert not node.stale
        assert probe.voltages[-1][1] > 1.0
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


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


@pytest.mark.parametrize("kind, name, value, needles", [
    ("pd", "kp", -1.0, ("kp", "out of range")),
    ("pd", "kp", 5, ("kp", "expected double", "5.0")),
    ("pd", "stale_timeout", 0.0, ("stale_timeout", ">= 0.001")),
    ("lqg", "tip_noise", 0.0, ("tip_noise", ">= 1e-12")),
    ("lqg", "beam.length", -0.5, ("beam.length",)),
    ("lqg", "config_file", "/nonexistent/arm.yaml", ("config_file", "/nonexistent/arm.yaml")),
])
def test_bad_parameter_raises_naming_it(ros_context, kind, name, value, needles):
    with pytest.raises(ParameterError) as info:
        ControllerNode(kind, context=ros_context,
                       parameter_overrides=[Parameter(name, value=value)])
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


def test_bad_parameter_exits_nonzero_naming_it(ros_domain, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "viscobeam_ros.ros.controller_nodes", "lqg",
                           "--ros-args", "-p", "voltage_weight:=-1.0"],
                          env=_env(ros_domain), capture_output=True, text=True,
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
        f"regenerate with: python -m viscobeam_ros.ros.controller_nodes {kind} --markdown"
