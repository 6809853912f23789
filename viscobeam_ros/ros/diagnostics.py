"""Node status on ``/diagnostics`` as diagnostic_updater publishes it, and QoS overrides.

:class:`Diagnostics` publishes one ``diagnostic_msgs/DiagnosticStatus`` per call on the absolute
``/diagnostics`` topic, named ``<fully qualified node name>: <task>`` (diagnostic_updater's
``<node>: <task>`` with ``diagnostic_updater.use_fqn`` on), so two nodes of the same name in
different namespaces stay apart.  :data:`QOS_OVERRIDES` is what every publisher and
subscription of the package is created with: rclpy's ``qos_overrides.<topic>.<publisher|
subscription>.{history,depth,reliability}`` parameters.  docs/simulator.md, "Diagnostics" and
"QoS".
"""

from __future__ import annotations

from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions

from ..io import topics

#: History depth of the ``/diagnostics`` publisher.
DIAGNOSTICS_DEPTH = 10
#: Passed as ``qos_overriding_options`` to every publisher and subscription: the
#: ``qos_overrides.<topic>.<entity>.{history,depth,reliability}`` parameters (read-only, at
#: start) change its QoS.
QOS_OVERRIDES = QoSOverridingOptions.with_default_policies()
#: Override parameters that are not for this node are ignored without a warning (a shared
#: params file names the entities of several nodes).
QOS_OVERRIDE_PREFIX = "qos_overrides."
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


class Diagnostics:
    """Status publication of one task of ``node`` on ``/diagnostics``.

    Parameters
    ----------
    node : rclpy.node.Node
        The node whose status it is (its clock stamps the messages).
    task : str
        What the status describes (``"simulation loop"``).
    hardware_id : str
        ``hardware_id`` of the status.
    """

    def __init__(self, node: Node, task: str, hardware_id: str) -> None:
        self.node = node
        self.name = f"{node.get_fully_qualified_name()}: {task}"
        self.hardware_id = hardware_id
        self.publisher = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               QoSProfile(depth=DIAGNOSTICS_DEPTH),
                                               qos_overriding_options=QOS_OVERRIDES)

    def publish(self, level: int, message: str, values: Mapping[str, str]) -> None:
        """Publish the status (``level``: :data:`OK`, :data:`WARN`, :data:`ERROR`)."""
        status = DiagnosticStatus(level=level, name=self.name, message=message,
                                  hardware_id=self.hardware_id,
                                  values=[KeyValue(key=k, value=str(v))
                                          for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(msg)

    def destroy(self) -> None:
        """Destroy the publisher (a lifecycle node's cleanup)."""
        self.node.destroy_publisher(self.publisher)
