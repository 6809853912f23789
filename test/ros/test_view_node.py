"""The view's ROS node (viscobeam_ros/ros/view_node.py) in-process, with real rclpy: a test
node plays the simulator's and a controller's side (docs/view.md).

Checked by messages and counts: the page waits for ``/joint_states`` naming the namespace,
draws the newest joint state with the newest deflection profile (or the tip with the first
mode shape), publishes no ``motor/voltage`` until the manual voltage is switched on (then the
value, clipped to the supply), and sends the reference to the controller it found.
"""

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from conftest import spin_until
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.ros.view_node import ViewNode
from viscobeam_ros.sim.actuators import SUPPLY_VOLTAGE_LIMIT
from viscobeam_ros.view.live import History, first_mode_shape

NS = "/viewtest"


@pytest.fixture
def graph(ros_context):
    """The view node and a peer node in the namespace, on one executor."""
    import rclpy
    view = ViewNode(History(), ArmParameters(), NS, context=ros_context)
    peer = rclpy.create_node("peer", namespace=NS, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(view)
    executor.add_node(peer)
    yield view, peer, executor
    executor.shutdown()
    view.destroy_node()
    peer.destroy_node()


def joint(stamp_s: float, theta: float, positions=None) -> JointState:
    msg = JointState(name=["hub_joint"] if positions is None else
                     [f"w_{i}" for i in range(len(positions))])
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp_s), int(stamp_s % 1 * 1e9)
    msg.position = [theta] if positions is None else list(positions)
    return msg


def test_waits_for_joint_states_naming_the_namespace(graph):
    view, _, _ = graph
    assert view.frame() is None
    assert f"no publisher of `/joint_states` in namespace `{NS}`" in view.status()


def test_draws_the_newest_joint_state_and_profile(graph):
    view, peer, executor = graph
    qos = QoSProfile(depth=10)
    joints = peer.create_publisher(JointState, "joint_states", qos)
    profile = peer.create_publisher(JointState, "beam/deflection", qos)
    assert spin_until(executor, lambda: view.publishers_of_joint_states() == 1)
    assert spin_until(executor, lambda: joints.get_subscription_count() == 1
                      and profile.get_subscription_count() == 1)
    joints.publish(joint(3.25, 0.4))
    assert spin_until(executor, lambda: view.received["joint_states"] == 1)
    frame = view.frame()
    assert frame.theta == 0.4 and frame.stamp == pytest.approx(3.25, abs=1e-9)  # ns rounding
    assert not frame.from_profile and np.all(frame.ws == 0.0)  # no tip yet: a straight link
    ws = np.linspace(0.0, 0.002, 11)
    profile.publish(joint(3.25, 0.0, ws))
    assert spin_until(executor, lambda: view.received["beam/deflection"] == 1)
    frame = view.frame()
    assert frame.from_profile and list(frame.ws) == list(ws)
    assert frame.xs[0] == ArmParameters().beam.hub_radius
    # the histories: the profile's tip, the hub angle, at their stamps
    plot = view.history.plot()
    assert plot.values["theta"][-1] == 0.4 and plot.values["tip_true"][-1] == 0.002


def test_without_a_profile_the_tip_is_spread_by_the_first_mode_shape(graph):
    view, peer, executor = graph
    from geometry_msgs.msg import PointStamped
    qos = QoSProfile(depth=10)
    joints = peer.create_publisher(JointState, "joint_states", qos)
    tip = peer.create_publisher(PointStamped, "tip/position", qos)
    assert spin_until(executor, lambda: joints.get_subscription_count() == 1
                      and tip.get_subscription_count() == 1)
    joints.publish(joint(1.0, -0.2))
    point = PointStamped()
    point.header.stamp.sec, point.point.y = 1, 0.003
    tip.publish(point)
    assert spin_until(executor, lambda: view.received["tip/position"] == 1
                      and view.received["joint_states"] == 1)
    frame = view.frame()
    assert not frame.from_profile and frame.tip_measured == 0.003
    assert frame.ws == pytest.approx(0.003 * first_mode_shape(np.linspace(0, 1, 11)),
                                     abs=1e-18)


def test_manual_voltage_is_off_until_switched_on_and_clipped(graph):
    view, peer, executor = graph
    got = []
    peer.create_subscription(Float64, "motor/voltage", lambda m: got.append(m.data),
                             QoSProfile(depth=10))
    for _ in range(20):
        executor.spin_once(timeout_sec=0.01)
    assert peer.count_publishers(f"{NS}/motor/voltage") == 0  # off: not even a publisher
    assert view.manual_voltage(1e9).startswith(f"manual voltage {SUPPLY_VOLTAGE_LIMIT:g} V")
    assert spin_until(executor, lambda: SUPPLY_VOLTAGE_LIMIT in got)
    view.manual_voltage(None)
    assert spin_until(executor, lambda: got and got[-1] == 0.0)
    assert "not a number" in view.manual_voltage(float("nan"))


def test_the_reference_goes_to_the_controller_found_on_the_graph(graph):
    view, peer, executor = graph
    assert "no controller" in view.send_reference(0.3)
    got = []
    peer.create_subscription(Float64, f"{NS}/lqg_controller/reference",
                             lambda m: got.append(m.data), QoSProfile(depth=10))
    assert spin_until(executor, lambda: f"{NS}/lqg_controller/reference"
                      in view._reference_subs)
    # sent again until the new publisher has matched (a volatile topic keeps nothing)
    assert spin_until(executor, lambda: view.send_reference(0.3).startswith("reference 0.3")
                      and 0.3 in got)
