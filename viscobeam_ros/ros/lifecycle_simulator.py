"""The managed (lifecycle) simulator: the same simulator, brought up in steps.

``ros2 run viscobeam_ros lifecycle_simulator`` starts :class:`LifecycleSimulatorNode`, node
``viscobeam_simulator`` with rclpy's lifecycle interface (``~/change_state``,
``~/get_state``, ...).  Its parameters are declared at start; **configure** builds the model,
the interface and the loop thread (publishing the robot description), **activate** starts the
loop, **deactivate** pauses it, **cleanup** frees the model and the interface, **shutdown**
ends it.  Everything else is :class:`~viscobeam_ros.ros.simulator_node.SimulatorNode`'s
(:class:`~viscobeam_ros.ros.simulator_node.SimulationNode`, which composes the ROS-free core
and its loop).  docs/simulator.md, "Managed simulator".
"""

from __future__ import annotations

import sys
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from ..model.parameters import ParameterError
from .simulator_node import NODE_NAME, SimulationNode, run_simulator

#: Executable name (``ros2 run viscobeam_ros lifecycle_simulator``).
EXECUTABLE = "lifecycle_simulator"


class LifecycleSimulatorNode(SimulationNode, LifecycleNode):
    """The simulator as a lifecycle node (see the module docstring).

    Parameters
    ----------
    node_name : str, optional
        Node name (default ``viscobeam_simulator``).
    **kwargs
        Passed to :class:`rclpy.lifecycle.LifecycleNode`.

    Raises
    ------
    ParameterError
        If a parameter given at start has the wrong type or an invalid value (as the plain
        node).  An inconsistent model is found at configure, which then fails (the node
        stays unconfigured and logs why).

    Notes
    -----
    The per-tick and visualisation topics are lifecycle publishers (they publish only while
    active); ``robot_description`` and ``/diagnostics`` publish from configure on.  While
    inactive, ``~/pause`` (resume) and ``~/step`` are refused; ``~/reset`` works.  Simulation
    time and the stamps continue across deactivate and activate; cleanup and configure start
    again from tick 0.
    """

    #: Configure builds an inactive core; activate lets it tick.
    _starts_active = False

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._setup()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._build(self.create_lifecycle_publisher, self.destroy_lifecycle_publisher)
        except ParameterError as exc:
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # enables the lifecycle publishers
        self.core.set_active(True)
        self.get_logger().info("active: the loop runs" + (" (paused)" if self.paused else ""))
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.core.set_active(False)  # a tick in progress ends first
        self.get_logger().info(f"inactive at t = {self.ticks * self.dt:.6f} s")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.built:
            self.core.set_active(False)
        self._teardown()
        return super().on_shutdown(state)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run viscobeam_ros lifecycle_simulator``; the exit status.

    As the plain simulator's ``main``: 0 after SIGINT/SIGTERM, 2 with one line for a bad
    parameter at start.  The node starts unconfigured.
    """
    return run_simulator(args, EXECUTABLE, LifecycleSimulatorNode,
                         f"Lifecycle node {NODE_NAME}: the HIL simulator, managed "
                         f"(configure, activate, deactivate, cleanup; see docs/simulator.md).")


if __name__ == "__main__":
    sys.exit(main())
