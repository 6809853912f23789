"""The view's ROS node (viscobeam_ros/ros/view_node.py) in-process, with real rclpy: a test
node plays the simulator's and a controller's side (docs/view.md).

Checked by messages and counts: the page waits for ``/joint_states`` naming the namespace,
draws the link from ``beam/joint_states`` (without it the measured angle with the tip along
the first mode shape), reads the sensor topics only while another node does, publishes no
``motor/voltage`` until the manual voltage is switched on (then the value, clipped to the
supply), and sends the reference to the controller it found.
"""

import struct

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from conftest import spin_until
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.io.urdf import virtual_joints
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


def link_joints(stamp_s: float, theta: float, omega: float, ws: np.ndarray) -> JointState:
    """beam/joint_states as the simulator publishes it for nodal deflections ``ws`` (nodes
    1..n) of the default arm."""
    h = ArmParameters().beam.length / ws.size
    angles, rates = virtual_joints(ws, np.zeros(ws.size), h)
    msg = joint(stamp_s, theta, np.r_[theta, angles])
    msg.velocity = [omega, *rates]
    return msg


def test_draws_the_link_from_beam_joint_states_and_reads_no_sensor_topic_alone(graph):
    view, peer, executor = graph
    qos = QoSProfile(depth=10)
    links = peer.create_publisher(JointState, "beam/joint_states", qos)
    joints = peer.create_publisher(JointState, "joint_states", qos)
    assert spin_until(executor, lambda: view.publishers_of_joint_states() == 1
                      and links.get_subscription_count() == 1)
    ws = np.linspace(0.0002, 0.002, 10)
    links.publish(link_joints(3.25, 0.4, 0.7, ws))
    assert spin_until(executor, lambda: view.received["beam/joint_states"] == 1)
    frame = view.frame()
    assert frame.theta == 0.4 and frame.stamp == pytest.approx(3.25, abs=1e-9)  # ns rounding
    # the chords give the nodes back to rounding (asin, sin and the sums: 1e-15 m on 2 mm)
    assert frame.from_profile and frame.ws[0] == 0.0
    assert frame.ws[1:] == pytest.approx(ws, rel=0, abs=1e-15)
    assert frame.xs[0] == ArmParameters().beam.hub_radius and frame.xs.size == 11
    plot = view.history.plot()
    assert plot.values["theta"][-1] == 0.4 and plot.values["omega"][-1] == 0.7
    assert plot.values["tip_true"][-1] == pytest.approx(0.002, rel=0, abs=1e-15)
    # nobody else reads the sensor topics: the view does not either (the simulator would
    # publish them for it alone), over several graph checks
    checks = view.graph_checks
    assert spin_until(executor, lambda: view.graph_checks >= checks + 3)
    assert view.shared == {} and joints.get_subscription_count() == 0


def test_the_sensor_topics_are_read_while_another_node_reads_them(graph):
    view, peer, executor = graph
    from geometry_msgs.msg import PointStamped
    qos = QoSProfile(depth=10)
    joints = peer.create_publisher(JointState, "joint_states", qos)
    tip = peer.create_publisher(PointStamped, "tip/position", qos)
    # a controller's subscriptions
    readers = [peer.create_subscription(kind, topic, lambda m: None, qos) for kind, topic in
               ((JointState, "joint_states"), (PointStamped, "tip/position"),
                (Float64, "motor/current"))]
    assert spin_until(executor, lambda: len(view.shared) == 3
                      and joints.get_subscription_count() == 2
                      and tip.get_subscription_count() == 2)
    joints.publish(joint(1.0, -0.2))
    point = PointStamped()
    point.header.stamp.sec, point.point.y = 1, 0.003
    tip.publish(point)
    assert spin_until(executor, lambda: view.received["tip/position"] == 1
                      and view.received["joint_states"] == 1)
    # without beam/joint_states: the measured angle, the tip along the first mode shape
    frame = view.frame()
    assert not frame.from_profile and frame.theta == -0.2 and frame.tip_measured == 0.003
    assert frame.ws == pytest.approx(0.003 * first_mode_shape(np.linspace(0, 1, 11)),
                                     abs=1e-18)
    view._diag = {"rate_hz": "1000"}  # a simulator's status arrived
    assert "measured tip and current" not in view.status()
    for reader in readers:
        peer.destroy_subscription(reader)
    assert spin_until(executor, lambda: view.shared == {})
    # the page says why the measured values stopped
    assert ("measured tip and current: read while another node reads joint_states, "
            "tip/position, motor/current") in view.status()


def test_measured_always_reads_the_sensor_topics_at_once(ros_context):
    view = ViewNode(History(), ArmParameters(), NS, context=ros_context,
                    measured="always")
    try:
        assert set(view.shared) == {"joint_states", "tip/position", "motor/current"}
    finally:
        view.destroy_node()
    with pytest.raises(ValueError, match="'sometimes' is not 'shared' or 'always'"):
        ViewNode(History(), ArmParameters(), NS, context=ros_context, measured="sometimes")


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


def test_the_drawn_profile_is_the_simulators_deflection_profile(ros_context):
    """A real simulator node, driven by the view's manual voltage: at every stamp the view
    drew, its profile (the chords of beam/joint_states' virtual joints) equals the
    simulator's beam/deflection (its state's nodal deflections) to the rounding of asin, sin
    and the sums, 1e-12 of the largest deflection."""
    import rclpy
    from rclpy.parameter import Parameter
    from viscobeam_ros.ros.simulator_node import SimulatorNode
    sim = SimulatorNode(context=ros_context, parameter_overrides=[
        Parameter("real_time_factor", value=0.0), Parameter("command_timeout", value=0.0)])
    view = ViewNode(History(), ArmParameters(), "", context=ros_context)
    probe = rclpy.create_node("profile_probe", context=ros_context)
    truth: dict[int, np.ndarray] = {}
    drawn: dict[int, np.ndarray] = {}

    def on_profile(msg):
        truth[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = np.array(msg.position)

    probe.create_subscription(JointState, "beam/deflection", on_profile, QoSProfile(depth=1000))
    real = view._on_link

    def on_link(data):
        real(data)
        sec, nanosec = struct.unpack_from("<iI", data, 4)  # the CDR header stamp
        drawn[sec * 10**9 + nanosec] = view._link[2]

    view._on_link = on_link
    view.destroy_subscription(next(s for s in view.subscriptions
                                   if s.topic_name == "/beam/joint_states"))
    view.create_subscription(JointState, "beam/joint_states", view._on_link,
                             QoSProfile(depth=10), raw=True)
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (sim, view, probe):
        executor.add_node(node)
    try:
        assert view.manual_voltage(5.0).startswith("manual voltage 5 V")
        assert spin_until(executor, lambda: len(set(drawn) & set(truth)) >= 20
                          and max(np.max(np.abs(w)) for w in drawn.values()) > 1e-4, 60.0)
    finally:
        view.manual_voltage(None)
        executor.shutdown()
        for node in (probe, view, sim):
            node.destroy_node()
    common = sorted(set(drawn) & set(truth))
    scale = max(np.max(np.abs(truth[k])) for k in common)
    for k in common:
        np.testing.assert_allclose(drawn[k], truth[k], rtol=0, atol=1e-12 * scale)
