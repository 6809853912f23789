"""The simulator's publications: sensors every tick, the bent link at the visualisation rate,
the robot description and ``/clock``.

:class:`SimulatorOutputs` owns the publishers and reuses one message of each; the simulator
node calls :meth:`SimulatorOutputs.publish` once per tick (state lock held).  Topics, message
layouts and QoS: docs/simulator.md, "Publications" and "Robot model".
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from geometry_msgs.msg import Point, PointStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
from visualization_msgs.msg import Marker

from ..io import topics
from ..io.urdf import robot_description, virtual_joint_names, virtual_joints
from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from ..sim.sensors import SensorSample
from . import arm_messages
from .diagnostics import QOS_OVERRIDES

#: History depth of the per-tick sensor publications: 0.1 s at 1 kHz, so a reliable
#: subscriber that falls behind for a moment (a loaded machine, a recorder) loses nothing.
SENSOR_QUEUE_DEPTH = 100
#: Bytes of the root deflection (w_0 = 0, clamped) prepended to the profile arrays.
_ZERO_DOUBLE = bytes(8)


@dataclass(frozen=True)
class OutputSettings:
    """The live parameters the publications depend on."""

    joint_name: str
    frame_id: str
    #: Publish the marker and ``beam/joint_states`` every this many ticks (0: never).
    visual_every: int
    marker_scale: float
    #: The motor-side joint on ``joint_states`` with a flexible joint (after the hub's).
    motor_joint_name: str = "motor_joint"
    #: Frame of ``tip/position`` (turns with the hub).
    hub_frame_id: str = "hub_link"


class SimulatorOutputs:
    """Publishers and messages of the simulator node.

    Parameters
    ----------
    node : rclpy.node.Node
        The simulator.
    publish_clock : bool
        Create the ``/clock`` publisher.
    create_publisher, destroy_publisher : callable, optional
        ``create_publisher(type, topic, qos, qos_overriding_options=...)`` and its
        counterpart for the per-tick and visualisation topics (a lifecycle node passes
        ``create_lifecycle_publisher``, ``destroy_lifecycle_publisher``); the node's plain
        ones by default.
    """

    def __init__(self, node: Node, publish_clock: bool,
                 create_publisher: Callable | None = None,
                 destroy_publisher: Callable | None = None) -> None:
        create = create_publisher or node.create_publisher
        self._destroy = destroy_publisher or node.destroy_publisher
        qos = QoSProfile(depth=SENSOR_QUEUE_DEPTH)

        def publisher(msg_type, topic, profile=qos, make=create):
            return make(msg_type, topic, profile, qos_overriding_options=QOS_OVERRIDES)

        self._node = node
        self.joint = publisher(JointState, topics.JOINT_STATES)
        self.tip = publisher(Float64, topics.TIP)
        self.tip_position = publisher(PointStamped, topics.TIP_POSITION)
        self.current = publisher(Float64, topics.CURRENT)
        self.profile = publisher(JointState, topics.PROFILE)
        self.marker = publisher(Marker, topics.MARKER)
        self.robot_joints = publisher(JointState, topics.ROBOT_JOINT_STATES)
        # transient local, depth 1, as robot_state_publisher offers it: late joiners get it
        self.description = publisher(
            String, topics.ROBOT_DESCRIPTION,
            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL),
            node.create_publisher)
        self.clock = publisher(ClockMsg, topics.CLOCK, QoSProfile(depth=1)) \
            if publish_clock else None
        self._description_text = ""
        self._msg_joint = JointState()
        self._msg_tip = Float64()
        self._msg_tip_position = PointStamped()
        self._msg_current = Float64()
        self._msg_clock = ClockMsg()
        self._msg_profile = JointState()
        self._msg_robot = JointState()
        self._msg_marker = Marker(ns="viscobeam", id=0, type=Marker.LINE_STRIP,
                                  action=Marker.ADD)
        self._msg_marker.pose.orientation.w = 1.0
        self._msg_marker.scale.x = 0.01
        self._msg_marker.color.r, self._msg_marker.color.g = 0.1, 0.6
        self._msg_marker.color.b, self._msg_marker.color.a = 0.9, 1.0
        self._settings: OutputSettings | None = None
        self._segments = -1

    def configure(self, settings: OutputSettings, segments: int) -> None:
        """Use ``settings`` from the next publication; ``segments`` sizes the name lists."""
        if settings != self._settings or segments != self._segments:
            self._msg_joint.name = [settings.joint_name]
            self._msg_profile.name = [f"w_{i}" for i in range(segments + 1)]
            self._msg_robot.name = [settings.joint_name, *virtual_joint_names(segments)]
            self._msg_tip_position.header.frame_id = settings.hub_frame_id
            self._settings, self._segments = settings, segments

    def readers(self) -> tuple[int, ...]:
        """Matched subscriptions of the lock-step's awaited topics (``joint_states``,
        ``tip/position``, ``/clock``): a change means a reader joined or left since."""
        pubs = (self.joint, self.tip_position) + ((self.clock,) if self.clock else ())
        return tuple(pub.get_subscription_count() for pub in pubs)

    def publish_description(self, params: ArmParameters) -> bool:
        """Publish the URDF of ``params`` on ``robot_description`` if it changed."""
        s = self._settings
        text = robot_description(params, s.frame_id, s.joint_name)
        if text == self._description_text:
            return False
        self._description_text = text
        self.description.publish(String(data=text))
        return True

    @property
    def description_text(self) -> str:
        """The URDF last published."""
        return self._description_text

    def publish(self, system: ArmSystem, x: np.ndarray, u: np.ndarray, tick: int, sec: int,
                nanosec: int, sample: SensorSample | None = None,
                sample_stamp: tuple[int, int] = (0, 0), sensors: bool = True) -> None:
        """Publish every output of state ``x`` (tick ``tick``) with the stamp ``sec.nanosec``,
        the sensor topics from ``sample`` with its own stamp ``sample_stamp`` (the tick it
        was taken at; none while the sensors' delay line fills).  ``sensors=False`` leaves
        out the per-tick topics (sensors, profile, /clock: the node's ``publish_every``); the
        visualisation keeps its own tick grid.

        Messages are reused (rclpy serialises them in ``publish``); a topic without any
        subscriber is skipped, which costs nothing observable and saves the serialisation.
        """
        if sensors:
            self._publish_per_tick(system, x, sec, nanosec, sample, sample_stamp)
        every = self._settings.visual_every
        if every and tick % every == 0:
            if self.marker.get_subscription_count():
                self._publish_marker(system, x, sec, nanosec)
            if self.robot_joints.get_subscription_count():
                self._publish_robot_joints(system, x, sec, nanosec)

    def _publish_per_tick(self, system: ArmSystem, x: np.ndarray, sec: int, nanosec: int,
                          sample: SensorSample | None, sample_stamp: tuple[int, int]) -> None:
        """The sensors (their own stamp), the deflection profile and /clock."""
        lay = system.layout
        if sample is not None:
            self._publish_sensors(system, sample, *sample_stamp)
        if self.profile.get_subscription_count():
            profile = self._msg_profile
            profile.header.stamp.sec, profile.header.stamp.nanosec = sec, nanosec
            profile.position = array.array("d", _ZERO_DOUBLE + x[lay.w].tobytes())
            profile.velocity = array.array("d", _ZERO_DOUBLE + x[lay.wdot].tobytes())
            self.profile.publish(profile)
        if self.clock is not None and self.clock.get_subscription_count():
            clock = self._msg_clock
            clock.clock.sec, clock.clock.nanosec = sec, nanosec
            self.clock.publish(clock)

    def _publish_sensors(self, system: ArmSystem, sample: SensorSample, sec: int,
                         nanosec: int) -> None:
        """``joint_states``, ``tip/position``, ``tip_deflection``, ``motor/current``."""
        if self.joint.get_subscription_count():
            js = self._msg_joint
            js.header.stamp.sec, js.header.stamp.nanosec = sec, nanosec
            s = self._settings
            js.name, js.position, js.velocity, js.effort = arm_messages.measured_joint_arrays(
                system, sample, s.joint_name, s.motor_joint_name)
            self.joint.publish(js)
        if self.tip_position.get_subscription_count():
            msg = self._msg_tip_position
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
            msg.point.x = system.params.beam.hub_radius + system.params.beam.length
            msg.point.y = sample.tip
            self.tip_position.publish(msg)
        if self.tip.get_subscription_count():
            self._msg_tip.data = sample.tip
            self.tip.publish(self._msg_tip)
        if self.current.get_subscription_count():
            self._msg_current.data = sample.current
            self.current.publish(self._msg_current)

    def _publish_marker(self, system: ArmSystem, x: np.ndarray, sec: int, nanosec: int) -> None:
        xs, ws = system.deflection_profile(x)
        theta = x[system.layout.theta]
        c, s = math.cos(theta), math.sin(theta)
        ws = ws * self._settings.marker_scale
        marker = self._msg_marker
        marker.header.stamp.sec, marker.header.stamp.nanosec = sec, nanosec
        marker.header.frame_id = self._settings.frame_id
        marker.points = [Point(x=float(c * a - s * b), y=float(s * a + c * b), z=0.0)
                         for a, b in zip(xs, ws)]
        self.marker.publish(marker)
        if arm_messages.has_payload(system):
            self.marker.publish(arm_messages.payload_marker(system, marker, marker.points[-1]))

    def _publish_robot_joints(self, system: ArmSystem, x: np.ndarray, sec: int,
                              nanosec: int) -> None:
        lay = system.layout
        angles, rates = virtual_joints(x[lay.w], x[lay.wdot], system.params.beam.step)
        msg = self._msg_robot
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.position = array.array("d", (x[lay.theta], *angles))
        msg.velocity = array.array("d", (x[lay.omega], *rates))
        self.robot_joints.publish(msg)

    def destroy(self) -> None:
        """Destroy every publisher (a lifecycle node's cleanup)."""
        for pub in (self.joint, self.tip, self.tip_position, self.current, self.profile,
                    self.marker,
                    self.robot_joints, self.clock):
            if pub is not None:
                self._destroy(pub)
        self._node.destroy_publisher(self.description)
