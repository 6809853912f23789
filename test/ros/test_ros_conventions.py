"""What a ROS user reaches for, with real rclpy in-process (private context per test): the
robot model on ``robot_description`` and ``beam/joint_states``, params files under a namespace,
``/diagnostics`` names, ``qos_overrides`` parameters, and the bag's ``publish_time``.

robot_state_publisher and RViz are not on PyPI: the test does their part of the work itself,
from the URDF as ROS's parser (``urdf_parser_py``) reads it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from conftest import spin_until
from diagnostic_msgs.msg import DiagnosticArray
from mcap.reader import make_reader
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from urdf_parser_py.urdf import URDF

from viscobeam_ros.io.urdf import BEAM_JOINT
from viscobeam_ros.ros import parameters as rp
from viscobeam_ros.ros.controller_nodes import ControllerNode
from viscobeam_ros.ros.recorder_node import RecorderNode
from viscobeam_ros.ros.simulator_node import SimulatorNode

ROOT = Path(__file__).resolve().parents[2]
PARAMS_FILE = ROOT / "config" / "params.yaml"
TIMEOUT = 20.0
NS = 1_000_000_000


@pytest.fixture
def ctx(ros_context):
    return ros_context


class Graph:
    """A probe node and one executor for it and the nodes under test."""

    def __init__(self, ctx, *nodes) -> None:
        self.node = rclpy.create_node("probe", context=ctx)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.nodes = [self.node, *nodes]
        for node in self.nodes:
            self.executor.add_node(node)

    def collect(self, msg_type, topic, qos=None, raw=False):
        got = []
        callback = (lambda msg, info: got.append((msg, info))) if raw else got.append
        self.node.create_subscription(msg_type, topic, callback,
                                      qos or QoSProfile(depth=1000), raw=raw)
        return got

    def spin_until(self, predicate, timeout=TIMEOUT) -> bool:
        return spin_until(self.executor, predicate, timeout)

    def close(self) -> None:
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()


def stamp(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


# -- robot model --------------------------------------------------------------------------
def fk_tip(robot, names, positions) -> np.ndarray:
    """Tip of the URDF's chain in the base frame for joint ``positions`` (planar)."""
    values = dict(zip(names, positions))
    position, heading = np.zeros(2), 0.0
    for name in robot.get_chain(robot.get_root(), "beam_tip", links=False):
        joint = robot.joint_map[name]
        ox, oy, _ = joint.origin.xyz
        position += [np.cos(heading) * ox - np.sin(heading) * oy,
                     np.sin(heading) * ox + np.cos(heading) * oy]
        if joint.type != "fixed":
            heading += values[name]
    return position


def test_robot_model_follows_the_bent_link(ctx):
    """The chain of robot_description, turned by the angles on beam/joint_states, ends where the
    published deflection puts the tip: across the link at the tip deflection, along it at
    the inextensible length, to 1 % of the deflection (measured: ~1e-15 m)."""
    sim = SimulatorNode(context=ctx, parameter_overrides=[
        Parameter("config_file", value="soft_arm.yaml"), Parameter("real_time_factor", value=0.0),
        Parameter("marker_rate_hz", value=100.0), Parameter("command_timeout", value=0.0)])
    graph = Graph(ctx, sim)
    try:
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        descriptions = graph.collect(String, "robot_description", latched)  # a late joiner
        robot_joints = graph.collect(JointState, "beam/joint_states")
        profiles = graph.collect(JointState, "beam/deflection")
        assert graph.spin_until(lambda: descriptions)
        robot = URDF.from_xml_string(descriptions[-1].data)
        assert robot.get_root() == "base_link"
        voltage = graph.node.create_publisher(Float64, "motor/voltage", 10)

        def bent():
            voltage.publish(Float64(data=8.0))
            by_stamp = {stamp(p): p for p in profiles}
            return sum(1 for m in robot_joints if stamp(m) in by_stamp
                       and abs(by_stamp[stamp(m)].position[-1]) > 0.01) >= 5
        assert graph.spin_until(bent), "the link never bent by 1 cm"
        by_stamp = {stamp(p): p for p in profiles}
        beam = sim.core.model.beam
        checked = 0
        for msg in robot_joints:
            profile = by_stamp.get(stamp(msg))
            if profile is None:
                continue
            assert list(msg.name) == ["hub_joint"] + [BEAM_JOINT.format(j)
                                                      for j in range(beam.segments)]
            w = np.asarray(profile.position)  # w_0 = 0 .. w_n
            theta = msg.position[0]
            along = beam.hub_radius + np.sum(np.sqrt(beam.step ** 2 - np.diff(w) ** 2))
            c, s = np.cos(theta), np.sin(theta)
            expected = np.array([c * along - s * w[-1], s * along + c * w[-1]])
            tip = fk_tip(robot, msg.name, msg.position)
            assert np.linalg.norm(tip - expected) <= 0.01 * max(abs(w[-1]), 1e-6)
            # in the hub frame the chain's tip is across the link exactly at w_n
            assert -s * tip[0] + c * tip[1] == pytest.approx(w[-1], rel=1e-9, abs=1e-12)
            checked += 1
        assert checked >= 5
        # a longer link: the URDF is published again with the new origins
        sim.set_parameters([Parameter("beam.length", value=1.0)])
        assert graph.spin_until(lambda: len(descriptions) >= 2)
        longer = URDF.from_xml_string(descriptions[-1].data)
        assert longer.joint_map[BEAM_JOINT.format(1)].origin.xyz[0] == pytest.approx(
            1.0 / beam.segments)
    finally:
        graph.close()


# -- params files under a namespace ---------------------------------------------------------
def test_params_file_applies_to_the_simulator_in_a_namespace_and_to_no_other_node(
        ctx, tmp_path, capfd):
    text = PARAMS_FILE.read_text(encoding="utf-8")
    assert f"\n{rp.PARAMS_FILE_KEY}:\n" in text
    changed = tmp_path / "params.yaml"
    changed.write_text(text.replace("rate_hz: 1000", "rate_hz: 500")
                       .replace("voltage_limit: 24.0", "voltage_limit: 12.0"), encoding="utf-8")
    args = ["--ros-args", "--params-file", str(changed), "-r", "__ns:=/arm1"]
    sim = SimulatorNode(context=ctx, cli_args=args)
    ctl = ControllerNode("lqg", context=ctx, cli_args=args)
    try:
        assert sim.get_fully_qualified_name() == "/arm1/viscobeam_simulator"
        assert sim.get_parameter("rate_hz").value == 500 and sim.dt == 1 / 500
        assert sim.get_parameter("voltage_limit").value == 12.0
        assert ctl.get_fully_qualified_name() == "/arm1/lqg_controller"
        # the controller's own rate_hz and voltage_limit, untouched by the simulator's section
        assert ctl.get_parameter("rate_hz").value == 100.0
        assert ctl.get_parameter("voltage_limit").value == 10.0
    finally:
        ctl.destroy_node()
        sim.destroy_node()
    assert "ignoring unknown parameter" not in capfd.readouterr().err


# -- diagnostics ----------------------------------------------------------------------------
def test_diagnostics_on_the_absolute_topic_name_each_node_fully(ctx, tmp_path):
    nodes = [SimulatorNode(context=ctx, namespace="/a",
                           parameter_overrides=[Parameter("beam.segments", value=4)]),
             SimulatorNode(context=ctx, namespace="/b",
                           parameter_overrides=[Parameter("beam.segments", value=4)]),
             ControllerNode("pd", context=ctx, namespace="/a"),
             RecorderNode(context=ctx, namespace="/b", parameter_overrides=[
                 Parameter("output", value=str(tmp_path / "bag"))])]
    graph = Graph(ctx, *nodes)
    try:
        arrays = graph.collect(DiagnosticArray, "/diagnostics")
        want = {"/a/viscobeam_simulator: simulation loop",
                "/b/viscobeam_simulator: simulation loop", "/a/pd_controller: controller",
                "/b/recorder: recording"}

        def names():
            return {s.name for a in arrays for s in a.status}
        assert graph.spin_until(lambda: want <= names()), names()
        ctl = next(s for a in arrays for s in a.status if s.name == "/a/pd_controller: controller")
        values = {kv.key: kv.value for kv in ctl.values}
        assert {"samples", "stale_samples", "missed_periods"} <= set(values)
    finally:
        graph.close()


# -- QoS overrides ------------------------------------------------------------------------
def test_qos_overrides_reach_publishers_and_subscriptions(ctx, tmp_path):
    best = "best_effort"
    sim = SimulatorNode(context=ctx, parameter_overrides=[
        Parameter("beam.segments", value=4),
        Parameter("qos_overrides./joint_states.publisher.reliability", value=best),
        Parameter("qos_overrides./joint_states.publisher.depth", value=7),
        Parameter("qos_overrides./motor/voltage.subscription.depth", value=3)])
    ctl = ControllerNode("pd", context=ctx, parameter_overrides=[
        Parameter("qos_overrides./motor/voltage.publisher.reliability", value=best),
        Parameter("qos_overrides./joint_states.subscription.depth", value=5)])
    rec = RecorderNode(context=ctx, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "bag")),
        Parameter("types", value=["tip_deflection=std_msgs/msg/Float64"]),
        Parameter("topics", value=["tip_deflection"]),
        Parameter("qos_overrides./tip_deflection.subscription.reliability", value=best)])
    graph = Graph(ctx, sim, ctl, rec)
    try:
        def endpoint(topic, node, publishers):
            get = (graph.node.get_publishers_info_by_topic if publishers
                   else graph.node.get_subscriptions_info_by_topic)
            found = [i.qos_profile for i in get(topic) if i.node_name == node]
            return found[0] if found else None
        assert graph.spin_until(lambda: endpoint("/tip_deflection", "recorder", False))
        assert endpoint("/joint_states", "viscobeam_simulator", True).reliability == \
            ReliabilityPolicy.BEST_EFFORT
        assert sim._out.joint.qos_profile.depth == 7  # the graph does not report depths
        assert endpoint("/motor/voltage", "pd_controller", True).reliability == \
            ReliabilityPolicy.BEST_EFFORT
        assert endpoint("/tip_deflection", "recorder", False).reliability == \
            ReliabilityPolicy.BEST_EFFORT
        # declared read-only parameters, as rclpy declares them
        for node, name in ((sim, "qos_overrides./motor/voltage.subscription.depth"),
                           (ctl, "qos_overrides./joint_states.subscription.depth"),
                           (sim, "qos_overrides./diagnostics.publisher.reliability")):
            assert node.has_parameter(name) and node.describe_parameter(name).read_only
        assert sim.get_parameter("qos_overrides./motor/voltage.subscription.depth").value == 3
        assert ctl.get_parameter("qos_overrides./joint_states.subscription.depth").value == 5
    finally:
        graph.close()


# -- publish_time ---------------------------------------------------------------------------
def test_recorder_writes_the_source_timestamp_as_publish_time(ctx, tmp_path):
    """Every MCAP message's publish_time is the publisher's source timestamp: the one the
    test's own raw subscription reports for the same message (matched by payload)."""
    bag = tmp_path / "bag"
    rec = RecorderNode(context=ctx, parameter_overrides=[
        Parameter("output", value=str(bag)), Parameter("topics", value=["values"]),
        Parameter("types", value=["values=std_msgs/msg/Float64"])])
    graph = Graph(ctx, rec)
    try:
        seen = graph.collect(Float64, "values", raw=True)
        pub = graph.node.create_publisher(Float64, "values", QoSProfile(depth=100))
        assert graph.spin_until(lambda: pub.get_subscription_count() >= 2)
        for k in range(50):
            pub.publish(Float64(data=float(k)))
            time.sleep(0.002)  # distinct source stamps
        assert graph.spin_until(lambda: len(seen) >= 50 and rec.message_count >= 50)
    finally:
        graph.close()  # closes the bag
    source = {bytes(data): info["source_timestamp"] for data, info in seen}
    with open(next(bag.glob("*.mcap")), "rb") as fh:
        messages = [m for _, _, m in make_reader(fh).iter_messages()]
    assert len(messages) == 50
    for m in messages:
        assert m.publish_time == source[bytes(m.data)]
        assert m.publish_time <= m.log_time  # sent before it was received
    assert len({m.publish_time for m in messages}) == 50
