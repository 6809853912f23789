"""The controller nodes with an input shaper (parameters ``shaper``, ``shaper_modes``,
``shaper_tolerance``), in-process with real rclpy (a private context each): the shaped
reference on ``~/shaped_reference`` sample by sample, the plant model read for PD, and the
refusals.  Lock-step through ROS against the offline loop: test/ros/test_controller_nodes.py
and test/e2e/test_lockstep_determinism.py.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from lockstep_runs import REPO, START_TIMEOUT, env
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from viscobeam_ros.control.design import CONTROLLERS
from viscobeam_ros.control.shaping import shaper_for_model
from viscobeam_ros.io.config import load_config
from viscobeam_ros.model.parameters import ParameterError
from viscobeam_ros.ros.controller_nodes import ControllerNode

SOFT_ARM = Path(__file__).resolve().parents[2] / "config" / "soft_arm.yaml"
#: The controllers' default sample period, ns (100 Hz), and the samples sent: past the
#: ZVD shaper's last impulse (0.338 s on the soft arm).
PERIOD_NS = 10_000_000
SAMPLES = 40
#: Partial sums of three amplitudes: float rounding ~1e-16.
EXACT = 1e-12


class ShapedProbe(Node):
    """Sends measurement sets at rest stamped on the grid; records the shaped reference."""

    def __init__(self, kind: str, **kwargs) -> None:
        super().__init__("shaping_probe", **kwargs)
        qos = QoSProfile(depth=SAMPLES + 10)
        self.joint = self.create_publisher(JointState, "joint_states", qos)
        self.tip = self.create_publisher(PointStamped, "tip/position", qos)
        self.shaped: list[float] = []
        self.voltages: list[float] = []
        self.create_subscription(Float64, f"{kind}_controller/shaped_reference",
                                 lambda m: self.shaped.append(m.data), qos)
        self.create_subscription(Float64, "motor/voltage",
                                 lambda m: self.voltages.append(m.data), qos)

    def measure(self, stamp_ns: int) -> None:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        joint = JointState(name=["hub_joint"], position=[0.0], velocity=[0.0], effort=[0.0])
        joint.header.stamp.sec, joint.header.stamp.nanosec = sec, nanosec
        point = PointStamped()
        point.header.stamp.sec, point.header.stamp.nanosec = sec, nanosec
        self.joint.publish(joint)
        self.tip.publish(point)


def _spin_until(executor, condition, what: str) -> None:
    deadline = time.monotonic() + START_TIMEOUT  # a failure guard, not a measurement
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        executor.spin_once(timeout_sec=0.01)


@pytest.mark.parametrize("kind", CONTROLLERS)
def test_node_publishes_the_shaped_reference_of_each_sample(ros_context, kind):
    node = ControllerNode(kind, context=ros_context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("reference", value=1.0),
        Parameter("config_file", value=str(SOFT_ARM)), Parameter("shaper", value="zvd")])
    probe = ShapedProbe(kind, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(probe)
    try:
        expected_shaper = shaper_for_model(load_config(SOFT_ARM), "zvd", "1")
        np.testing.assert_array_equal(node.controller.shaper.times, expected_shaper.times)
        np.testing.assert_array_equal(node.controller.shaper.amplitudes,
                                      expected_shaper.amplitudes)
        assert node.model_parameters is not None  # PD reads the plant to design the shaper
        _spin_until(executor, lambda: probe.joint.get_subscription_count() > 0
                    and probe.tip.get_subscription_count() > 0
                    and node._shaped_pub.get_subscription_count() > 0, "discovery")
        for k in range(SAMPLES):
            probe.measure(k * PERIOD_NS)
            _spin_until(executor, lambda: len(probe.shaped) == k + 1, f"sample {k}")
        t = np.arange(SAMPLES) * PERIOD_NS / 1e9
        shaper = node.controller.shaper
        staircase = [shaper.amplitudes[shaper.times <= tk + 1e-12].sum() for tk in t]
        np.testing.assert_allclose(probe.shaped, staircase, rtol=0, atol=EXACT)
        assert node.samples == SAMPLES and node.reference == 1.0
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()


def test_no_shaper_no_shaped_topic(ros_context):
    node = ControllerNode("pd", context=ros_context)
    try:
        assert node.controller.shaper is None and node.model_parameters is None
        names = [n for n, _ in node.get_publisher_names_and_types_by_node(
            node.get_name(), node.get_namespace())]
        assert "/pd_controller/shaped_reference" not in names
        assert "/motor/voltage" in names
    finally:
        node.destroy_node()


@pytest.mark.parametrize("kind, overrides, needles", [
    ("pd", {"shaper": "zvx"}, ("shaper", "zvx", "one of none, zv, zvd, ei, ei2")),
    ("pd", {"shaper": "zvd", "config_file": str(SOFT_ARM), "shaper_modes": "40"},
     ("parameter shaper", "shaper_modes = '40'", "8 oscillating", "no mode 40")),
    ("lqg", {"shaper": "zv", "shaper_modes": "0"}, ("shaper_modes = '0'", ">= 1")),
    ("lqg", {"shaper": "ei", "shaper_tolerance": 0.5}, ("shaper_tolerance", "out of range")),
    # a link so viscous that no mode oscillates (4e11 Pa s), one damped beyond EI's fits
    ("pd", {"shaper": "zvd", "config_file": str(SOFT_ARM), "beam.viscosity": 4e11},
     ("0 oscillating", "no mode 1")),
    ("lqg", {"shaper": "ei", "config_file": str(SOFT_ARM), "beam.viscosity": 4e9},
     ("damping 0.54", "<= 0.3")),
])
def test_bad_shaper_parameter_is_refused_naming_it(ros_context, kind, overrides, needles):
    with pytest.raises(ParameterError) as info:
        ControllerNode(kind, context=ros_context, parameter_overrides=[
            Parameter(name, value=value) for name, value in overrides.items()])
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message


def test_bad_shaper_mode_exits_2_with_one_line(ros_domain):
    """The process: a mode the model lacks is one line on stderr and exit status 2."""
    proc = subprocess.run([sys.executable, "-m", "viscobeam_ros.ros.controller_nodes", "pd",
                           "--ros-args", "-p", "shaper:=zvd", "-p", "shaper_modes:='40'",
                           "-p", f"config_file:={SOFT_ARM}"],
                          env=env(ros_domain), capture_output=True, text=True,
                          timeout=START_TIMEOUT, cwd=REPO)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pd_controller: error:"), proc.stderr
    assert "no mode 40" in lines[0] and "Traceback" not in proc.stderr
