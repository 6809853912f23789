"""ROS 2 nodes ``pd_controller`` and ``lqg_controller``: the controllers of
:mod:`viscobeam_ros.control` on the ROS graph, driving the arm only through topics.

:class:`ControllerNode` samples ``joint_states`` and ``tip_deflection`` (``motor/current``
for an LQG that uses it) on its clock's grid, takes the reference on ``~/reference`` and
publishes ``motor/voltage``; a stale measurement gives 0 V.  Interface, timing and
parameters: docs/control.md.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Sequence

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ..control.controllers import make_controller
from ..control.design import CONTROLLERS, Measurement, design_class
from ..io import topics
from ..io.config import find_config, load_config
from ..model.parameters import ArmParameters, ParameterError, ParameterSpec, parameter_specs
from . import parameters as rp
from .process import EXIT_BAD_PARAMETER, StartupError, guarded, plain_arguments, run_node


# -- named constants -------------------------------------------------------------------------
#: History depth of the voltage publication and the reference subscription.
QUEUE_DEPTH = 10
#: History depth of the measurement subscriptions: a controller wants the newest sample
#: only, and rclpy's executor takes one message per subscription per wait, so a deeper
#: queue would hand it old samples after a burst.
SENSOR_DEPTH = 1
#: Minimum interval between two warnings of the same kind, s (steady clock).
WARN_THROTTLE = 2.0
#: Poll period of main()'s spin loop (the latency of a signal), s.
SPIN_POLL = 0.05
NS_PER_S = 1_000_000_000
#: Run-time rule of every parameter of the controller nodes (in their descriptors).
READ_ONLY_TEXT = "read-only (set at start: the controller is designed once)"
#: Name of the ROS parameter naming a core YAML model config (LQG node).
CONFIG_FILE = "config_file"
#: Parameters rclpy declares itself, and override prefixes that are not parameters of ours.
_FOREIGN_PARAMETERS = ("use_sim_time", "start_type_description_service")
_FOREIGN_PREFIXES = ("qos_overrides.",)

#: The node's own parameters besides the design and the model.
NODE_SPECS = (
    ParameterSpec("stale_timeout", 0.1, float, "s",
                  "publish 0 V (and warn) when a measurement topic has been silent this "
                  "long on the node clock", low=1e-3, high=3600.0),
    ParameterSpec("joint_name", "hub_joint", str, "", "hub joint in joint_states"),
)
_CONFIG_SPEC = ParameterSpec(CONFIG_FILE, "", str, "",
                             "core YAML model config (e.g. config/soft_arm.yaml: a path, or a "
                             "file name in share/viscobeam_ros/config); empty: the core "
                             "defaults; the dotted model keys override it")


def default_node_name(kind: str) -> str:
    """Default node name of controller ``kind``: ``pd_controller`` or ``lqg_controller``."""
    return f"{kind}_controller"


class ControllerNode(Node):
    """A controller of :mod:`viscobeam_ros.controllers` on the ROS graph.

    Parameters
    ----------
    kind : {"pd", "lqg"}
        Controller.
    node_name : str, optional
        Node name (default :func:`default_node_name` of ``kind``).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ``cli_args``, ...).

    Raises
    ------
    ParameterError
        For a bad parameter at start (wrong type, out of range, unreadable ``config_file``,
        a design the Riccati equations cannot solve); the message is one line naming it.

    Attributes
    ----------
    controller : viscobeam_ros.control.controllers.Controller
        The controller object (the same code as offline).
    samples : int
        Samples at which the controller's voltage was published.
    stale_samples : int
        Samples at which 0 V was published because a measurement was stale or missing.
    missed_periods : int
        Sample periods without a timer call (the timer ran late by a period or more).
    old_measurements : int
        Samples whose ``joint_states`` stamp was older than the sample time (meaningful with
        ``use_sim_time``: the measurement of the current tick had not arrived yet).
    """

    def __init__(self, kind: str, node_name: str | None = None, **kwargs: Any) -> None:
        if kind not in CONTROLLERS:
            raise ValueError(f"kind must be one of {', '.join(CONTROLLERS)}, got {kind!r}")
        super().__init__(node_name or default_node_name(kind), **kwargs)
        self.kind = kind
        self._overrides = dict(getattr(self, "_parameter_overrides", {}))
        self._declared: set[str] = set()
        design = {name: self._declare(spec)
                  for name, spec in design_class(kind).specs().items()}
        node_values = {spec.key: self._declare(spec) for spec in NODE_SPECS}
        params = self._declare_model() if kind == "lqg" else None
        self._warn_unknown()
        self.controller = make_controller(kind, params, design)  # ParameterError: named
        self.model_parameters = params
        self._timeout = node_values["stale_timeout"]
        self._joint_name = node_values["joint_name"]
        self._reference: float | None = None
        self._need_reset = True
        self.samples = self.stale_samples = self.missed_periods = self.old_measurements = 0
        self._last_sample_ns: int | None = None
        self._joint_stamp_ns = 0
        self._latest: dict[str, float] = {}
        self._received: dict[str, int] = {}
        self._required = [topics.JOINT_STATES, topics.TIP]
        uses_current = kind == "lqg" and self.controller.design.use_current
        if uses_current:
            self._required.append(topics.CURRENT)
        self._make_interface(uses_current)
        self._start_ns = self.get_clock().now().nanoseconds
        self.get_logger().info(
            f"{kind.upper()} controller at {self.controller.design.rate_hz:g} Hz, voltage "
            f"limit {self.controller.voltage_limit:g} V, stale after {self._timeout:g} s"
            + (f", plant n = {params.beam.segments} segments" if params is not None else ""))

    # -- parameters --------------------------------------------------------------------------
    def _declare(self, spec: ParameterSpec, default: Any = None) -> Any:
        """Declare ``spec`` (read-only) with its descriptor; return the checked value.

        ``default`` replaces ``spec.default`` as the value used without an override.
        """
        param = rp.RosParameter(spec, rp.READ_ONLY)
        self._declared.add(spec.key)
        descriptor = param.descriptor()
        descriptor.additional_constraints = (f"allowed: {rp.allowed_text(spec)}; at run "
                                             f"time: {READ_ONLY_TEXT}")
        return rp.declare(self, param, default, descriptor)

    def _declare_model(self) -> ArmParameters:
        """``config_file`` and the dotted model keys (file values as defaults)."""
        path = self._declare(_CONFIG_SPEC)
        try:
            base = load_config(find_config(path)) if path else ArmParameters()
        except ParameterError as exc:
            raise ParameterError(f"parameter {CONFIG_FILE}: {exc}") from None
        values = base.to_flat()
        declared = {key: self._declare(spec, values[key])
                    for key, spec in parameter_specs().items()}
        return base.with_values(declared)

    def _warn_unknown(self) -> None:
        # the PD node needs no plant model: model keys shared with the simulator (a "/**"
        # section of a params file) are not unknown to it
        plant = set(parameter_specs()) | {CONFIG_FILE}
        for key in self._overrides:
            if key not in self._declared and key not in plant and key not in _FOREIGN_PARAMETERS \
                    and not key.startswith(_FOREIGN_PREFIXES):
                self.get_logger().warn(f"ignoring unknown parameter '{key}'")

    # -- interface ---------------------------------------------------------------------------
    def _make_interface(self, uses_current: bool) -> None:
        # Best effort subscriptions match reliable and best-effort sensor publishers alike.
        sensor_qos = QoSProfile(depth=SENSOR_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._pub = self.create_publisher(Float64, topics.VOLTAGE, QoSProfile(depth=QUEUE_DEPTH))
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_states,
                                 sensor_qos)
        self.create_subscription(Float64, topics.TIP, self._on_tip, sensor_qos)
        if uses_current:
            self.create_subscription(Float64, topics.CURRENT, self._on_current, sensor_qos)
        self.create_subscription(Float64, topics.REFERENCE, self._on_reference,
                                 QoSProfile(depth=QUEUE_DEPTH))
        self._timer = self.create_timer(self.controller.period, self._on_timer)

    def _stamp(self, topic: str) -> None:
        self._received[topic] = self.get_clock().now().nanoseconds

    def _on_joint_states(self, msg: JointState) -> None:
        try:
            index = list(msg.name).index(self._joint_name) if msg.name else 0
            theta = float(msg.position[index])
        except (ValueError, IndexError):
            self.get_logger().warn(f"{topics.JOINT_STATES} without a position of joint "
                                   f"'{self._joint_name}' ignored",
                                   throttle_duration_sec=WARN_THROTTLE)
            return
        self._latest["theta"] = theta
        self._joint_stamp_ns = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        self._latest["theta_dot"] = (float(msg.velocity[index]) if len(msg.velocity) > index
                                     else math.nan)
        self._stamp(topics.JOINT_STATES)

    def _on_tip(self, msg: Float64) -> None:
        self._latest["tip_deflection"] = float(msg.data)
        self._stamp(topics.TIP)

    def _on_current(self, msg: Float64) -> None:
        self._latest["current"] = float(msg.data)
        self._stamp(topics.CURRENT)

    def _on_reference(self, msg: Float64) -> None:
        try:
            self.controller.set_reference(msg.data)
        except ValueError as exc:
            self.get_logger().warn(f"rejected reference: {exc}",
                                   throttle_duration_sec=WARN_THROTTLE)
            return
        self._reference = self.controller.reference
        self.get_logger().info(f"reference {self._reference:g} rad")

    @property
    def reference(self) -> float | None:
        """Hub-angle reference in use, rad (``None`` before the first measurement)."""
        return self._reference

    @property
    def stale(self) -> bool:
        """``True`` while a required measurement is missing or older than ``stale_timeout``."""
        return self._missing(self.get_clock().now().nanoseconds) is not None

    def _missing(self, now_ns: int) -> str | None:
        """The first required topic that is missing or stale at ``now_ns``, else ``None``."""
        limit = self._timeout * NS_PER_S
        for topic in self._required:
            stamp = self._received.get(topic)
            if stamp is None or now_ns - stamp > limit:
                return topic
        return None

    def _on_timer(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self._last_sample_ns is not None:
            periods = round((now - self._last_sample_ns) / (self.controller.period * NS_PER_S))
            self.missed_periods += max(periods - 1, 0)
        self._last_sample_ns = now
        missing = self._missing(now)
        if missing is None:
            measurement = Measurement(**self._latest)
            if self._need_reset:
                self.controller.reset(measurement)
                if self._reference is None:  # hold where it is until told otherwise
                    self.controller.set_reference(measurement.theta)
                    self._reference = self.controller.reference
                self._need_reset = False
            try:
                voltage = self.controller.update(now / NS_PER_S, measurement)
            except ValueError as exc:  # a required value missing or not finite
                self._zero(f"{exc}")
                return
            self._pub.publish(Float64(data=voltage))
            self.samples += 1
            if self._joint_stamp_ns < now:
                self.old_measurements += 1
            return
        waited = (now - self._start_ns) / NS_PER_S
        if missing in self._received or waited > self._timeout:
            age = ("never received" if missing not in self._received else
                   f"silent for {(now - self._received[missing]) / NS_PER_S:.3f} s")
            self._zero(f"stale measurement: {missing} {age} (stale_timeout "
                       f"{self._timeout:g} s)")
        else:
            self._zero(None)  # start-up grace: waiting for the first messages

    def destroy_node(self) -> None:
        """Log the sample statistics, then destroy the node."""
        self.get_logger().info(
            f"{self.samples} samples, {self.stale_samples} at 0 V (stale or missing "
            f"measurements), {self.missed_periods} missed periods, {self.old_measurements} "
            f"with a joint_states stamp older than the sample time")
        super().destroy_node()

    def _zero(self, reason: str | None) -> None:
        """Publish 0 V; warn (throttled) with ``reason`` unless it is ``None``."""
        self.stale_samples += 1
        self._need_reset = True
        self._pub.publish(Float64(data=0.0))
        if reason is not None:
            self.get_logger().warn(f"{reason}: publishing 0 V",
                                   throttle_duration_sec=WARN_THROTTLE)


def main(kind: str, args: Sequence[str] | None = None) -> int:
    """Run controller node ``kind`` until SIGINT/SIGTERM; return the exit status.

    Returns 0 after a signal, :data:`EXIT_BAD_PARAMETER` (after one line on stderr naming the
    parameter or the malformed ROS argument) for a bad start, ``EXIT_FAILURE`` after one
    line for anything unexpected (:func:`~viscobeam_ros.ros.process.guarded`).
    """
    return guarded(default_node_name(kind))(_main)(kind, args)


def _main(kind: str, args: Sequence[str] | None) -> int:
    argv = list(sys.argv if args is None else args)
    name = default_node_name(kind)
    try:
        plain = plain_arguments(argv)
    except StartupError as exc:  # e.g. a params file that does not parse
        print(f"{name}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    if any(a in ("-h", "--help") for a in plain):
        print(_usage(kind))
        return 0
    return run_node(argv, name, lambda: ControllerNode(kind), errors=(ParameterError,),
                    poll=SPIN_POLL)


def main_pd(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run viscobeam_ros pd_controller``."""
    return main("pd", args)


def main_lqg(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run viscobeam_ros lqg_controller``."""
    return main("lqg", args)


def _node_specs(kind: str) -> list[ParameterSpec]:
    """Specs of every parameter node ``kind`` declares except the model keys."""
    return (list(design_class(kind).specs().values()) + list(NODE_SPECS)
            + ([_CONFIG_SPEC] if kind == "lqg" else []))


def _node_parameters(kind: str, model: bool = False) -> list[rp.RosParameter]:
    """The parameters node ``kind`` declares (the model keys only with ``model``)."""
    specs = _node_specs(kind) + (list(parameter_specs().values()) if model else [])
    return [rp.RosParameter(spec, rp.READ_ONLY) for spec in specs]


def markdown_table(kind: str) -> str:
    """Markdown table of the parameters of node ``kind`` (docs/control.md), model keys aside."""
    return rp.markdown_table(_node_parameters(kind), runtime=False)


def _usage(kind: str) -> str:
    return rp.usage_text(default_node_name(kind),
                         f"Node {default_node_name(kind)}: {kind.upper()} controller of the "
                         f"flexible arm (see docs/control.md).",
                         _node_parameters(kind, model=kind == "lqg"))


if __name__ == "__main__":
    # python -m viscobeam_ros.ros.controller_nodes {pd,lqg} [--ros-args ...]: run a node;
    # ... {pd,lqg} --markdown: print its parameter table (docs/control.md)
    _kind = sys.argv[1] if len(sys.argv) > 1 and sys.argv[1] in CONTROLLERS else None
    if _kind is None:
        print(f"usage: python -m viscobeam_ros.ros.controller_nodes {{{','.join(CONTROLLERS)}}} "
              f"[--markdown | --ros-args ...]", file=sys.stderr)
        sys.exit(EXIT_BAD_PARAMETER)
    if sys.argv[2:3] == ["--markdown"]:
        sys.stdout.write(markdown_table(_kind))
        sys.exit(0)
    sys.exit(main(_kind, [sys.argv[0]] + sys.argv[2:]))
