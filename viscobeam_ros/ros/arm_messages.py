"""Message contents of the simulator node that depend on the model's options.

Kept apart from :mod:`~viscobeam_ros.ros.simulator_node` so that the node only copies them
into its messages: the ``joint_states`` arrays (the hub joint, and the motor-side joint of a
flexible joint) and the payload's sphere marker.  Topics and frames: docs/simulator.md.
"""

from __future__ import annotations

import array
import math

from geometry_msgs.msg import Point
from visualization_msgs.msg import Marker

from ..model.system import ArmSystem
from ..sim.sensors import SensorSample

#: Density of the sphere drawn for the payload, kg/m^3 (steel): its diameter shows the mass.
PAYLOAD_DENSITY = 7850.0
#: Smallest diameter drawn, m (a payload of rotary inertia only, or a few grams).
PAYLOAD_MIN_DIAMETER = 0.02
#: Marker id of the payload sphere (the beam's line strip is id 0, same namespace).
PAYLOAD_MARKER_ID = 1


def measured_joint_arrays(system: ArmSystem, sample: SensorSample, joint_name: str,
                          motor_joint_name: str) -> tuple[list[str], array.array, array.array,
                                                          array.array]:
    """``(name, position, velocity, effort)`` of ``joint_states`` for a sensor sample.

    The hub joint has the measured angle and rate; the actuator torque is ``N K_m i`` of
    the measured current (the hub joint's effort with a rigid joint, the motor-side joint's
    with a flexible one, whose other values come from
    :func:`~viscobeam_ros.rig.core.sensor_extra`).
    """
    torque = system.params.motor.torque_gain * sample.current
    if sample.extra is None:
        return ([joint_name], array.array("d", (sample.theta,)),
                array.array("d", (sample.omega,)), array.array("d", (torque,)))
    motor_angle, motor_rate, joint_torque = sample.extra
    return ([joint_name, motor_joint_name], array.array("d", (sample.theta, motor_angle)),
            array.array("d", (sample.omega, motor_rate)),
            array.array("d", (joint_torque, torque)))


def payload_diameter(mass: float) -> float:
    """Diameter (m) of a steel sphere of ``mass`` kg, at least :data:`PAYLOAD_MIN_DIAMETER`."""
    return max(PAYLOAD_MIN_DIAMETER, (6.0 * mass / (math.pi * PAYLOAD_DENSITY)) ** (1.0 / 3.0))


def has_payload(system: ArmSystem) -> bool:
    """Whether the arm carries a tip payload (mass or rotary inertia)."""
    payload = system.params.payload
    return payload.mass > 0.0 or payload.inertia > 0.0


def payload_marker(system: ArmSystem, template: Marker, tip: Point) -> Marker:
    """The payload's sphere at ``tip`` (the beam marker's last point), as a copy of the beam
    marker ``template`` (header, namespace) with its own id, shape and colour."""
    marker = Marker(header=template.header, ns=template.ns, id=PAYLOAD_MARKER_ID,
                    type=Marker.SPHERE, action=Marker.ADD)
    marker.pose.position.x, marker.pose.position.y = tip.x, tip.y
    marker.pose.orientation.w = 1.0
    size = payload_diameter(system.params.payload.mass)
    marker.scale.x = marker.scale.y = marker.scale.z = size
    marker.color.r, marker.color.g, marker.color.b, marker.color.a = 0.9, 0.4, 0.1, 1.0
    return marker
