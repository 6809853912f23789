"""ROS 2 node ``exciter``: an excitation signal on ``motor/voltage`` for identification, safe
on a real rig (angle and rate limits, 0 V at the end), in lock-step or on its timer.

:class:`ExciterNode` is a :class:`~viscobeam_ros.ros.controller_nodes.ControllerNode` whose
controller is the :class:`~viscobeam_ros.control.excitation.ExcitationController`: the same
pairing of ``joint_states`` and ``tip/position`` by stamp, the same lock-step answers and
command path.  Parameters and behaviour: docs/identification.md, "Excitation and frequency
response"; the node list: docs/simulator.md.
"""

from __future__ import annotations

import sys
from typing import Any, Sequence

from rclpy.duration import Duration
from rclpy.node import Node

from ..control.design import Measurement
from ..control.excitation import ExcitationController, ExciterDesign
from ..model.parameters import ParameterError
from . import parameters as rp
from .command_path import WAIT_SPEC
from .controller_nodes import (_FOREIGN_PARAMETERS, _FOREIGN_PREFIXES, NODE_SPECS, SPIN_POLL,
                               ControllerNode)
from .diagnostics import ERROR, OK
from .process import (EXIT_BAD_PARAMETER, EXIT_FAILURE, EXIT_OK, StartupError, guarded,
                      plain_arguments, run_node)

#: Node (and executable) name.
NODE_NAME = "exciter"
#: Longest wall time the last (0 V) command waits to be acknowledged before the exit, s: a
#: reliable reader acknowledges within milliseconds; a best-effort one (the simulator's
#: command subscription) never does, so the wait ends here.
FINAL_ACK_TIMEOUT = 0.5


class ExciterNode(ControllerNode):
    """The exciter on the ROS graph.

    Parameters
    ----------
    node_name : str, optional
        Node name (default ``exciter``).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises
    ------
    ParameterError
        For a bad parameter at start (one line naming it).

    Attributes
    ----------
    exit_status : int or None
        ``None`` while exciting; :data:`~viscobeam_ros.ros.process.EXIT_OK` once the
        duration is over, ``EXIT_FAILURE`` (1) past a safety limit (then
        :attr:`fatal_error` says why).
    fatal_error : str or None
        Why the excitation stopped early (ends the process with status 1).
    """

    def __init__(self, node_name: str | None = None, **kwargs: Any) -> None:
        Node.__init__(self, node_name or NODE_NAME, **kwargs)
        self.kind = NODE_NAME
        self._overrides = dict(getattr(self, "_parameter_overrides", {}))
        self._declared: set[str] = set()
        values = {name: self._declare(spec) for name, spec in ExciterDesign.specs().items()}
        node_values = {spec.key: self._declare(spec) for spec in NODE_SPECS}
        self._warn_unknown()
        self.controller = ExcitationController(ExciterDesign().with_values(values))
        self.model_parameters = None
        self._timeout = node_values["stale_timeout"]
        self._joint_name = node_values["joint_name"]
        self._motor_joint = node_values["motor_joint_name"]
        self.lockstep = node_values["lockstep"]
        self._period_ns = self._grid_period_ns()
        self._reference: float | None = None  # the start angle, at the first sample
        self._init_sampling(node_values[WAIT_SPEC.key])
        self._uses_current = False
        self._torque_gain = 1.0
        self.exit_status: int | None = None
        self.fatal_error: str | None = None
        self._make_interface()
        self._start_ns = self.get_clock().now().nanoseconds
        d = self.controller.design
        self.get_logger().info(
            f"exciter: {d.signal} of {d.amplitude:g} V on {d.offset:g} V for {d.duration:g} s "
            + (f"then {d.rest:g} s of rest " if d.rest else "")
            + f"at {d.rate:g} Hz, limits {d.angle_limit:g} rad / {d.rate_limit:g} rad/s"
            + (f", hold kp {d.hold_kp:g} kd {d.hold_kd:g}" if d.hold_kp or d.hold_kd else "")
            + (", lock-step" if self.lockstep else "") + self._wait_text())

    def _warn_unknown(self) -> None:
        for key in self._overrides:
            if key not in self._declared and key not in _FOREIGN_PARAMETERS \
                    and not key.startswith(_FOREIGN_PREFIXES):
                self.get_logger().warn(f"ignoring unknown parameter '{key}'")

    def publish_status(self) -> None:
        """Publish the exciter's status on ``/diagnostics``."""
        d = self.controller.design
        if self.exit_status is not None:
            state = self.fatal_error or "finished: duration over, 0 V"
        else:
            readers = self._pub.get_subscription_count()
            begun = self.samples and self._held is None
            state = (f"exciting: {d.signal}" if begun else
                     f"waiting for {self._wait_for} readers of {self._pub.topic_name} "
                     f"({readers} matched)" if readers < self._wait_for else
                     "waiting for measurements")
        self._diag.publish(ERROR if self.fatal_error else OK, state, {
            "samples": self.samples, "stale_samples": self.stale_samples,
            "skipped_samples": self.skipped_samples, "repeated_samples": self.repeated_samples,
            "lockstep": str(self.lockstep).lower(), "signal": d.signal,
            "rate_hz": f"{d.rate:g}", "duration_s": f"{d.duration:g}", "rest_s": f"{d.rest:g}"})

    def _control(self, t_ns: int, stamp_ns: int, measurement: Measurement) -> bool:
        """The safety limits and the end of the duration, then the excitation."""
        if self.exit_status is not None:
            self._used_stamp = stamp_ns
            self._send(0.0)
            return False
        t = t_ns / 1e9
        reason = self.controller.limit_violation(measurement)
        if reason is not None:
            self._finish(stamp_ns, EXIT_FAILURE, reason)
            return False
        if self.controller.finished(t):
            self._finish(stamp_ns, EXIT_OK, None)
            return False
        return super()._control(t_ns, stamp_ns, measurement)

    def _finish(self, stamp_ns: int, status: int, reason: str | None) -> None:
        """Command 0 V, say why and set the exit status."""
        self._used_stamp = stamp_ns
        self._command = 0.0
        self._send(0.0)
        if reason is None:
            d = self.controller.design
            rest = f" and {d.rest:g} s of rest" if d.rest else ""
            self.get_logger().info(f"exciter: {d.duration:g} s of excitation{rest} done after "
                                   f"{self.samples} samples: 0 V")
        else:
            self.get_logger().error(f"exciter: {reason}: 0 V, stopping")
            self.fatal_error = f"stopped: {reason} (0 V commanded)"
        self.exit_status = status

    def wait_for_last_command(self) -> None:
        """Give the last command (0 V) time to reach the readers, at most
        :data:`FINAL_ACK_TIMEOUT` s."""
        self._pub.wait_for_all_acked(Duration(seconds=FINAL_ACK_TIMEOUT))


def _spin_step(executor, node: ExciterNode, stop) -> None:
    """One executor turn; at the end of the duration, the 0 V out, then stop (exit 0)."""
    executor.spin_once(timeout_sec=SPIN_POLL)
    if node.exit_status is not None:
        node.wait_for_last_command()
        if node.exit_status == EXIT_OK:
            stop.set()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run viscobeam_ros exciter``: 0 at the end of the duration (or
    after SIGINT/SIGTERM), 1 past a safety limit, 2 for a bad parameter."""
    return guarded(NODE_NAME)(_main)(args)


def _main(args: Sequence[str] | None) -> int:
    argv = list(sys.argv if args is None else args)
    try:
        plain = plain_arguments(argv)
    except StartupError as exc:
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    if any(a in ("-h", "--help") for a in plain):
        print(_usage())
        return 0
    return run_node(argv, NODE_NAME, ExciterNode, errors=(ParameterError,),
                    spin_step=_spin_step)


def _node_parameters() -> list[rp.RosParameter]:
    specs = list(ExciterDesign.specs().values()) + list(NODE_SPECS)
    return [rp.RosParameter(spec, rp.READ_ONLY) for spec in specs]


def markdown_table() -> str:
    """Markdown table of the exciter's parameters (docs/identification.md)."""
    return rp.markdown_table(_node_parameters(), runtime=False)


def _usage() -> str:
    return rp.usage_text(NODE_NAME, "Node exciter: an excitation on motor/voltage for "
                                    "identification (see docs/identification.md).",
                         _node_parameters())


if __name__ == "__main__":
    # python -m viscobeam_ros.ros.exciter_node [--markdown | --ros-args ...]
    if sys.argv[1:2] == ["--markdown"]:
        sys.stdout.write(markdown_table())
        sys.exit(0)
    sys.exit(main(sys.argv))
