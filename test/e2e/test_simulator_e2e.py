"""End-to-end tests: the installed ``simulator`` executable as a subprocess, driven by a node.

The executable is ``<prefix>/lib/viscobeam_ros/simulator`` (where ``ros2 run`` looks) when
the package is installed there, else the environment's ``bin/viscobeam-simulator`` console
script, else ``python -m viscobeam_ros.ros.simulator_node`` (the same ``main()``);
``test_colcon_build.py`` runs the ``lib/`` one of a colcon install.  The subprocess inherits
the ``ros_domain`` fixture's ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``;
trajectories are matched to the offline :func:`~viscobeam_ros.sim.simulator.simulate` by stamp.
"""

import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import VoltageTable
from viscobeam_ros.sim.simulator import simulate

ROOT = Path(__file__).resolve().parents[2]
PARAMS_FILE = ROOT / "config" / "params.yaml"
NODE = "viscobeam_simulator"
DT = 1e-3
DT_NS = 1_000_000
TIMEOUT = 20.0


def simulator_command() -> list[str]:
    """The installed simulator executable (see the module docstring)."""
    for exe in (Path(sys.prefix) / "lib" / "viscobeam_ros" / "simulator",
                Path(sys.executable).parent / "viscobeam-simulator"):
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    return [sys.executable, "-m", "viscobeam_ros.ros.simulator_node"]


class Simulator:
    """The simulator subprocess; stdout/stderr go to files (no pipe can fill up)."""

    def __init__(self, tmp_path: Path, *ros_args: str) -> None:
        self.err_path = tmp_path / f"sim-{time.monotonic_ns()}.err"
        self._err = self.err_path.open("w")
        self.proc = subprocess.Popen([*simulator_command(), "--ros-args", *ros_args],
                                     stdout=subprocess.DEVNULL, stderr=self._err,
                                     env=dict(os.environ))

    @property
    def stderr(self) -> str:
        self._err.flush()
        return self.err_path.read_text()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._err.close()


class Driver:
    """Test-side node: records outputs, publishes commands, calls the services."""

    def __init__(self, domain: int) -> None:
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("e2e_driver", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.joint: list[JointState] = []
        self.profile: list[JointState] = []
        self.tip: list[float] = []
        self.node.create_subscription(JointState, "joint_states", self.joint.append, 1000)
        self.node.create_subscription(JointState, "beam/deflection", self.profile.append, 1000)
        self.node.create_subscription(Float64, "tip_deflection",
                                      lambda m: self.tip.append(m.data), 1000)
        self.voltage = self.node.create_publisher(Float64, "motor/voltage", 10)
        self.clients = {"reset": self.node.create_client(Trigger, f"{NODE}/reset"),
                        "pause": self.node.create_client(SetBool, f"{NODE}/pause"),
                        "step": self.node.create_client(Trigger, f"{NODE}/step")}

    def spin_until(self, predicate, timeout: float = TIMEOUT) -> bool:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def wait_running(self, sim: Simulator) -> None:
        ok = self.spin_until(lambda: len(self.joint) > 20 and self.profile and self.tip
                             or sim.proc.poll() is not None)
        assert ok and sim.proc.poll() is None, f"simulator not publishing:\n{sim.stderr}"

    def call(self, name: str, data: bool | None = None):
        client = self.clients[name]
        assert client.wait_for_service(timeout_sec=TIMEOUT), f"no ~/{name}"
        request = client.srv_type.Request()
        if data is not None:
            request.data = data
        future = client.call_async(request)
        assert self.spin_until(future.done), f"~/{name} did not answer"
        return future.result()

    def send_until_effect(self, value: float, retry: float = 3.0) -> int:
        """Publish ``value`` once the simulator's subscription matched (again only if it had
        no effect within ``retry`` s); return the index of the first joint_states with
        non-zero effort."""
        assert self.spin_until(lambda: self.voltage.get_subscription_count() > 0), \
            "the simulator does not subscribe to motor/voltage"
        start = len(self.joint)
        for _ in range(int(TIMEOUT / retry)):
            self.voltage.publish(Float64(data=value))
            if self.spin_until(lambda: any(m.effort[0] != 0.0 for m in self.joint[start:]),
                               retry):
                return next(i for i in range(start, len(self.joint))
                            if self.joint[i].effort[0] != 0.0)
        raise AssertionError(f"voltage {value} never reached the simulator")

    def clear(self) -> None:
        self.joint.clear()
        self.profile.clear()
        self.tip.clear()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def driver(ros_domain):
    d = Driver(ros_domain)
    yield d
    d.close()


@pytest.fixture
def start(tmp_path):
    started = []

    def factory(*ros_args: str) -> Simulator:
        sim = Simulator(tmp_path, *ros_args)
        started.append(sim)
        return sim

    yield factory
    for sim in started:
        sim.stop()


def stamp_of(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def check_against_offline(driver: Driver, first: int, signal_fn, model=None) -> int:
    """Compare every joint_states/profile message from the switch on with the offline model.

    ``first`` is the index of the first joint_states that reflects the command.  The command
    was applied from the tick before it (time 0 of ``signal_fn``) -- or, if the subscriber
    lost the very first messages under load, a few ticks earlier: the switch tick is the one
    whose offline angle matches.  Returns the number of messages compared.
    """
    system = ArmSystem(model or ArmParameters())
    lay = system.layout
    theta = driver.joint[first].position[0]
    start = simulate(system, signal_fn, 20 * DT, DT).states[:, lay.theta]
    lag = next((k for k in range(1, start.size)
                if math.isclose(start[k], theta, rel_tol=1e-9)), None)
    assert lag is not None, f"first angle {theta} is not on the offline trajectory"
    base = stamp_of(driver.joint[first]) - lag * DT_NS
    joint = [m for m in driver.joint if stamp_of(m) >= base]
    profile = {stamp_of(m): m.position[-1] for m in driver.profile if stamp_of(m) > base}
    offsets = [stamp_of(m) - base for m in joint]
    assert all(o % DT_NS == 0 for o in offsets), "stamps are not on the dt grid"
    steps = offsets[-1] // DT_NS
    ref = simulate(system, signal_fn, steps * DT, DT).states
    for msg, offset in zip(joint, offsets):
        k = offset // DT_NS
        assert msg.position[0] == pytest.approx(ref[k, lay.theta], rel=1e-9, abs=1e-14), k
        assert msg.velocity[0] == pytest.approx(ref[k, lay.omega], rel=1e-9, abs=1e-14), k
        if stamp_of(msg) in profile:
            assert profile[stamp_of(msg)] == pytest.approx(ref[k, lay.tip], rel=1e-9,
                                                           abs=1e-18), k
    # tip_deflection is unstamped: its values must be the offline tips, in order
    ref_tips = ref[:, lay.tip]
    j = 0
    for value in (t for t in driver.tip if t != 0.0):
        while j < ref_tips.size and not math.isclose(ref_tips[j], value, rel_tol=1e-9):
            j += 1
        assert j < ref_tips.size, f"tip_deflection {value} is not on the offline trajectory"
    return len(joint)


# -- trajectory -----------------------------------------------------------------------------
def test_voltage_step_matches_the_offline_model(driver, start):
    sim = start()
    driver.wait_running(sim)
    assert all(m.effort[0] == 0.0 and m.position[0] == 0.0 for m in driver.joint)
    first = driver.send_until_effect(3.0)
    driver.spin_until(lambda: len(driver.joint) > first + 400)
    compared = check_against_offline(driver, first,
                                     VoltageTable(np.array([0.0]), np.array([3.0])))
    assert compared > 300
    assert driver.joint[-1].velocity[0] > 0.0 and list(driver.joint[-1].name) == ["hub_joint"]


def test_watchdog_zeroes_the_voltage(driver, start):
    sim = start("-p", "command_timeout:=0.2")
    driver.wait_running(sim)
    first = driver.send_until_effect(3.0)
    driver.spin_until(lambda: len(driver.joint) > first + 500)
    signal_fn = VoltageTable(np.array([0.0, 0.2]), np.array([3.0, 0.0]))
    assert check_against_offline(driver, first, signal_fn) > 400
    assert "watchdog" in sim.stderr


def test_non_finite_and_huge_commands(driver, start):
    sim = start("-p", "voltage_limit:=5.0")
    driver.wait_running(sim)
    for _ in range(5):
        for bad in (math.nan, math.inf, -math.inf):
            driver.voltage.publish(Float64(data=bad))
        driver.spin_for(0.05)
    driver.spin_for(0.2)
    assert all(m.effort[0] == 0.0 and m.position[0] == 0.0 for m in driver.joint)
    first = driver.send_until_effect(1e308)
    driver.spin_until(lambda: len(driver.joint) > first + 300)
    check_against_offline(driver, first, VoltageTable(np.array([0.0]), np.array([5.0])))
    assert all(math.isfinite(m.position[0]) for m in driver.joint)
    err = sim.stderr
    assert "rejected non-finite voltage command" in err and "clipped to 5 V" in err


# -- services -------------------------------------------------------------------------------
def step_time_ns(driver: Driver) -> int:
    """Call ~/step; the simulation time (ns) its answer reports."""
    response = driver.call("step")
    assert response.success, response.message
    match = re.fullmatch(r"t = ([0-9.]+) s", response.message)
    assert match, response.message
    return round(float(match.group(1)) * 1e9)


def test_pause_step_reset(driver, start):
    sim = start()
    driver.wait_running(sim)
    driver.send_until_effect(2.0)
    assert driver.call("pause", True).success   # answered after the tick in flight
    driver.spin_for(0.2)
    driver.clear()
    driver.spin_for(0.2)
    while_paused = [stamp_of(m) for m in driver.joint]   # late repairs of older ticks only
    driver.clear()
    times = [step_time_ns(driver) for _ in range(3)]
    assert np.diff(times).tolist() == [DT_NS, DT_NS]    # exactly dt per tick
    assert driver.spin_until(lambda: len({stamp_of(m) for m in driver.joint}) >= 3)
    driver.spin_for(0.05)
    stamps = sorted({stamp_of(m) for m in driver.joint})
    origin = stamps[-1] - times[-1]
    assert [s - origin for s in stamps[-3:]] == times
    assert all(s < stamps[-3] for s in while_paused), "published while paused"
    assert max(driver.joint, key=stamp_of).velocity[0] != 0.0
    assert driver.call("reset").success
    driver.clear()
    t_reset = step_time_ns(driver)
    assert t_reset == times[-1] + DT_NS              # time goes on across a reset
    assert driver.spin_until(lambda: any(stamp_of(m) == origin + t_reset
                                         for m in driver.joint))
    msg = next(m for m in driver.joint if stamp_of(m) == origin + t_reset)
    assert (msg.position[0], msg.velocity[0], msg.effort[0]) == (0.0, 0.0, 0.0)
    assert driver.call("pause", False).success
    driver.clear()
    assert driver.spin_until(lambda: len(driver.joint) > 20)


# -- start-up errors and signals ------------------------------------------------------------
BAD_FILES = {
    "out of range": ("beam:\n      length: -1.0\n", "beam.length"),
    "open bound": ("motor:\n      resistance: 0.0\n", "motor.resistance"),
    "integer for a double": ("voltage_limit: 12\n", "voltage_limit"),
    "bad choice": ("integrator: rk4\n", "integrator"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_params_file_exits_non_zero_naming_the_parameter(start, tmp_path, ros_domain,
                                                             case):
    body, name = BAD_FILES[case]
    path = tmp_path / "bad.yaml"
    path.write_text(f"{NODE}:\n  ros__parameters:\n    {body}")
    sim = start("--params-file", str(path))
    assert sim.proc.wait(timeout=TIMEOUT) == 2
    lines = [line for line in sim.stderr.splitlines() if "error" in line]
    assert len(lines) == 1 and name in lines[0], sim.stderr


def test_unparsable_params_file_and_bad_value_exit_non_zero(start, tmp_path, ros_domain):
    path = tmp_path / "broken.yaml"
    path.write_text(f"{NODE}:\n  ros__parameters:\n    beam: {{length: [1, \n")
    sim = start("--params-file", str(path))
    assert sim.proc.wait(timeout=TIMEOUT) == 2
    assert "params file" in sim.stderr and "Traceback" not in sim.stderr
    sim = start("-p", "beam.segments:=2")
    assert sim.proc.wait(timeout=TIMEOUT) == 2
    assert "beam.segments" in sim.stderr and "Traceback" not in sim.stderr


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_exits_zero_cleanly(driver, start, signum):
    """A stop signal while running: status 0, no traceback.  How fast it exits is a timing
    figure, measured by ``bench/bench_soak.py`` (docs/benchmarks.md), not asserted here; the
    wait's timeout only keeps a hang from blocking the suite."""
    sim = start("--params-file", str(PARAMS_FILE))
    driver.wait_running(sim)
    sim.proc.send_signal(signum)
    assert sim.proc.wait(timeout=TIMEOUT) == 0, sim.stderr
    assert "Traceback" not in sim.stderr and "error" not in sim.stderr.lower(), sim.stderr


def test_a_signal_during_start_up_ends_it_cleanly_before_it_finishes(
        start, tmp_path, ros_domain, monkeypatch):
    """SIGINT while the node builds (a cold numba cache: the step kernel compiles for many
    seconds): status 0, no traceback, and the process ended inside the build -- the line
    logged when the node runs never comes."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cold-numba-cache"))
    sim = start()
    end = time.monotonic() + TIMEOUT
    while "building the model" not in sim.stderr:
        assert sim.proc.poll() is None and time.monotonic() < end, sim.stderr
        time.sleep(0.01)
    sim.proc.send_signal(signal.SIGINT)
    assert sim.proc.wait(timeout=TIMEOUT) == 0, sim.stderr
    err = sim.stderr
    assert "simulating n =" not in err and "Traceback" not in err, err
    assert "error" not in err.lower(), err


def test_a_simulator_whose_name_is_taken_refuses_to_run(driver, start):
    """Issue 22.8: a simulator started while a node of its fully qualified name is on the
    graph (here the test's, which never gives way) ends with status 1 and one error line
    naming the name, before anything else goes wrong; the other node is untouched."""
    other = rclpy.create_node(NODE, context=driver.ctx)
    try:
        sim = start("-p", "beam.segments:=4")
        assert sim.proc.wait(timeout=3 * TIMEOUT) == 1, sim.stderr
    finally:
        other.destroy_node()
    lines = [line for line in sim.stderr.splitlines() if "error" in line]
    assert len(lines) == 1 and lines[0].startswith(f"{NODE}: error: another node named "
                                                   f"/{NODE} is on the graph"), sim.stderr
    assert "Traceback" not in sim.stderr
