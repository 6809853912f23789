"""``~/trajectory`` of the controller nodes: what the node makes of a JointTrajectory (real
rclpy in-process, private context).  The tracking itself is the offline controller's
(test/control/test_trajectory.py): the node hands the same trajectory object to it."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PointStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from viscobeam_ros.control.trajectory import PointTrajectory, ReferenceSample
from viscobeam_ros.ros.controller_nodes import ControllerNode

TIMEOUT = 20.0
THETA0 = 0.2
#: Interval of the probe's measurements, s (a 200 Hz sensor).
SENSOR_PERIOD = 0.005


@pytest.fixture
def rig(ros_context):
    ctx = ros_context
    node = ControllerNode("lqg", context=ctx, parameter_overrides=[
        Parameter("config_file", value="soft_arm.yaml")])
    probe = rclpy.create_node("probe", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    executor.add_node(probe)
    joint = probe.create_publisher(JointState, "joint_states", 10)
    tip = probe.create_publisher(PointStamped, "tip/position", 10)
    sent = {"ns": 0, "next": time.monotonic()}
    trajectories = probe.create_publisher(JointTrajectory, "lqg_controller/trajectory", 10)
    references = probe.create_publisher(Float64, "lqg_controller/reference", 10)

    def spin(predicate, measure=True, timeout=TIMEOUT):
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                return False
            if measure and time.monotonic() >= sent["next"]:
                # a 200 Hz sensor (slower than the executor drains it), stamped by tick
                sent["next"] += SENSOR_PERIOD
                sent["ns"] += 1_000_000
                stamp = Time(sec=sent["ns"] // 1_000_000_000, nanosec=sent["ns"] % 1_000_000_000)
                msg = JointState(name=["hub_joint"], position=[THETA0], velocity=[0.0])
                msg.header.stamp = stamp
                joint.publish(msg)
                point = PointStamped()
                point.header.stamp = stamp
                tip.publish(point)
            executor.spin_once(timeout_sec=0.005)
        return True

    yield node, spin, trajectories, references
    executor.shutdown()
    probe.destroy_node()
    node.destroy_node()


def message(stamp_s: float, names, points) -> JointTrajectory:
    sec = int(stamp_s)
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp = Time(sec=sec, nanosec=int(round((stamp_s - sec) * 1e9)))
    for t, pos, vel in points:
        msg.points.append(JointTrajectoryPoint(
            positions=list(pos), velocities=list(vel),
            time_from_start=Duration(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))))
    return msg


def test_trajectory_reaches_the_controller_as_sent(rig, capfd):
    node, spin, trajectories, references = rig
    assert spin(lambda: trajectories.get_subscription_count() > 0, measure=False)
    # before any measurement there is no hub angle to start from
    trajectories.publish(message(0.0, ["hub_joint"], [(1.0, [1.0], [0.0])]))
    assert spin(lambda: "no hub angle measured yet" in capfd.readouterr().err, measure=False)
    assert spin(lambda: node.samples >= 3 and node.reference == THETA0)
    # another joint first: the node takes the hub joint's column
    stamp = node.get_clock().now().nanoseconds / 1e9 + 0.5
    points = [(0.5, [9.0, 0.6], [0.0, 0.8]), (1.5, [9.0, 1.0], [0.0, 0.0])]
    trajectories.publish(message(stamp, ["wrist", "hub_joint"], points))
    assert spin(lambda: node.controller.trajectory is not None)
    expected = PointTrajectory(stamp, [0.5, 1.5], [0.6, 1.0], [0.8, 0.0], (),
                               ReferenceSample(THETA0))
    got = node.controller.trajectory
    for t in np.linspace(stamp - 0.2, stamp + 2.0, 23):
        assert got.sample(t).theta == pytest.approx(expected.sample(t).theta, abs=1e-12)
        assert got.sample(t).theta_dot == pytest.approx(expected.sample(t).theta_dot, abs=1e-12)
    assert got.end_time == pytest.approx(stamp + 1.5)
    # the node goes on sampling with the trajectory in force
    samples = node.samples
    assert spin(lambda: node.samples >= samples + 5)
    # a step on ~/reference replaces the trajectory
    references.publish(Float64(data=0.3))
    assert spin(lambda: node.controller.trajectory is None)
    assert node.reference == 0.3


@pytest.mark.parametrize("names, points, words", [
    (["wrist"], [(1.0, [1.0], [])], "lack the hub joint"),
    (["hub_joint"], [], "no point"),
    (["hub_joint"], [(1.0, [1.0], [0.0, 1.0])], "velocities"),
    (["hub_joint"], [(1.0, [1.0], []), (0.5, [2.0], [])], "increasing"),
    (["hub_joint"], [(1.0, [float("inf")], [])], "finite"),
])
def test_bad_trajectories_are_refused_naming_the_problem(rig, capfd, names, points, words):
    node, spin, trajectories, _ = rig
    assert spin(lambda: node.samples >= 3 and trajectories.get_subscription_count() > 0)
    trajectories.publish(message(0.0, names, points))
    text = ""

    def refused():
        nonlocal text
        text += capfd.readouterr().err
        return "rejected trajectory" in text
    assert spin(refused)
    assert words in text and node.controller.trajectory is None
