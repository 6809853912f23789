"""ROS 2 nodes ``pd_controller``, ``lqg_controller`` and ``mpc_controller``: the controllers of
:mod:`viscobeam_ros.control` on the ROS graph, driving the arm only through topics.

:class:`ControllerNode` pairs ``joint_states`` and ``tip/position`` by exact stamp
(:class:`~viscobeam_ros.ros.sync.ExactTimeSync`), samples them on its clock's grid (in
lock-step: every set stamped on it), takes the reference (``reference``, ``~/reference``) and
publishes ``motor/voltage``; a stale measurement gives 0 V.  Details: docs/control.md.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Sequence

from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory

from ..control.controllers import MPCController, make_controller
from ..control.design import CONTROLLERS, Measurement, design_class
from ..control.shaping import NONE, SHAPER_SPECS, shaper_for_model
from ..control.trajectory import PointTrajectory, ReferenceSample
from ..io import topics
from ..io.urdf import HUB_JOINT, MOTOR_JOINT
from ..model.parameters import ArmParameters, ParameterError, ParameterSpec, parameter_specs
from . import parameters as rp
from .command_path import WAIT_SPEC, CommandPath
from .composition import controller_node
from .diagnostics import OK, QOS_OVERRIDE_PREFIX, QOS_OVERRIDES, WARN, Diagnostics
from .process import EXIT_BAD_PARAMETER, StartupError, guarded, plain_arguments, run_node
from .sync import ExactTimeSync


# -- named constants -------------------------------------------------------------------------
#: History depth of the voltage publication and the reference subscription.
QUEUE_DEPTH = 10
#: History depth of the shaped-reference publication: 5 s of 100 Hz samples, so that a
#: recorder starved for a while loses none (as the lossless recording's depths).
SHAPED_DEPTH = 500
#: History depth of the measurement subscriptions.  A controller wants the newest sample,
#: and rclpy's executor takes one message per subscription per wait, so a deep queue hands
#: it old samples after a burst; with depth 1, though, a burst can overwrite one topic's
#: message before the other's of the same stamp is taken, and no set ever pairs.  5: a set
#: pairs while the topics are up to 5 ticks apart, and is at most 5 ticks old.
SENSOR_DEPTH = 5
#: Minimum interval between two warnings of the same kind, s (steady clock).
WARN_THROTTLE = 2.0
#: Poll period of main()'s spin loop (the latency of a signal), s.
SPIN_POLL = 0.05
NS_PER_S = 1_000_000_000
#: Period of the diagnostics status, s (steady clock).
DIAGNOSTICS_PERIOD = 1.0
#: Run-time rule of every parameter of the controller nodes (in their descriptors).
READ_ONLY_TEXT = "read-only (set at start: the controller is designed once)"
#: Name of the ROS parameter naming a core YAML model config (LQG node).
CONFIG_FILE = rp.CONFIG_FILE
#: Parameters rclpy declares itself, and override prefixes that are not parameters of ours
#: (QoS overrides of entities this node does not have may be meant for another node).
_FOREIGN_PARAMETERS = ("use_sim_time", "start_type_description_service")
_FOREIGN_PREFIXES = (QOS_OVERRIDE_PREFIX,)

#: The node's own parameters besides the design and the model.
NODE_SPECS = (
    ParameterSpec("stale_timeout", 0.1, float, "s",
                  "publish 0 V (and warn) when a measurement topic has been silent this "
                  "long on the node clock", low=1e-3, high=3600.0),
    ParameterSpec("joint_name", HUB_JOINT, str, "", "hub joint in joint_states"),
    ParameterSpec("motor_joint_name", MOTOR_JOINT, str, "",
                  "motor-side joint in joint_states with a flexible joint (its effort is "
                  "N K_m i); the hub joint's effort is used when it is absent"),
    ParameterSpec("lockstep", False, bool, "",
                  "one command per measurement set stamped on the sample grid (t = k / "
                  "rate_hz), no timer: for a simulator in lock-step (docs/simulator.md)"),
    WAIT_SPEC,
)
_CONFIG_SPEC = rp.CONFIG_SPEC
#: The hub-angle reference parameter (rad): unset holds the first measured angle.
REFERENCE_PARAMETER = "reference"
REFERENCE_DESCRIPTION = ("hub-angle reference from the first sample on (rad); unset: hold "
                         "the first measured angle (~/reference and ~/trajectory change it)")
#: Controllers designed on a plant model (they declare ``config_file`` and the model keys).
MODEL_BASED = ("lqg", "mpc")
#: Channels of a measurement set (exact-time pairing).
_JOINT, _TIP = "joint", "tip"


def default_node_name(kind: str) -> str:
    """Default node name of controller ``kind``: ``pd_controller``, ``lqg_controller``,
    ``mpc_controller``."""
    return controller_node(kind)


class ControllerNode(CommandPath, Node):
    """A controller of :mod:`viscobeam_ros.controllers` on the ROS graph.

    Parameters
    ----------
    kind : {"pd", "lqg", "mpc"}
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
        Samples whose measurement stamp was older than the sample time (meaningful with
        ``use_sim_time``: the measurement of the current tick had not arrived yet).
    skipped_samples : int
        Timer: samples without a new complete measurement set (nothing published, the
        simulator holds the voltage).  Lock-step: grid stamps that never came complete.
    repeated_samples : int
        Lock-step: sets of a stamp already answered (the simulator re-sent them while it
        waited), answered with the same command again.
    waiting_periods : int
        Timer: periods before ``wait_for_subscribers`` readers were matched (nothing sent).
    held_commands, late_matches : int
        Lock-step: see :class:`~viscobeam_ros.ros.command_path.CommandPath`.
    sync : ExactTimeSync
        The pairing; ``sync.dropped`` counts incomplete sets.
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
        shaping = {spec.key: self._declare(spec) for spec in SHAPER_SPECS}
        # the PD node reads the plant model only to design a shaper on its modes
        shaped = shaping["shaper"] != NONE
        params = self._declare_model() if kind in MODEL_BASED or shaped else None
        self._declared.add(REFERENCE_PARAMETER)  # declared below, once the controller exists
        self._warn_unknown()
        self.controller = make_controller(kind, params, design)  # ParameterError: named
        self.controller.set_shaper(self._design_shaper(params, shaping))
        self.model_parameters = params
        self._timeout = node_values["stale_timeout"]
        self._joint_name = node_values["joint_name"]
        self._motor_joint = node_values["motor_joint_name"]
        self.lockstep = node_values["lockstep"]
        if isinstance(self.controller, MPCController):
            # a time limit in real time; in lock-step the iteration budget only, so that the
            # run equals the offline loop on any machine (docs/control.md)
            self.controller.set_real_time(not self.lockstep)
        self._period_ns = self._grid_period_ns()
        self._reference: float | None = self._declare_reference()
        self._init_sampling(node_values[WAIT_SPEC.key])
        self._uses_current = getattr(self.controller.design, "use_current", False)
        self._torque_gain = params.motor.torque_gain if params is not None else 1.0
        self._make_interface()
        self._start_ns = self.get_clock().now().nanoseconds
        self.get_logger().info(
            f"{kind.upper()} controller at {self.controller.design.rate_hz:g} Hz, voltage "
            f"limit {self.controller.voltage_limit:g} V, stale after {self._timeout:g} s"
            + (f", plant n = {params.beam.segments} segments" if params is not None else "")
            + (", lock-step" if self.lockstep else "") + self._wait_text()
            + (f", reference {self._reference:g} rad" if self._reference is not None else ""))

    def _init_sampling(self, wait_for: int) -> None:
        """The counters, the pairing and the command path (``wait_for`` readers), before any
        sample (``self.lockstep`` set; shared with the exciter node)."""
        self._need_reset = True
        self.samples = self.stale_samples = self.missed_periods = self.old_measurements = 0
        self.skipped_samples = self.repeated_samples = self.waiting_periods = 0
        self._init_command_path(wait_for)
        self._last_sample_ns: int | None = None
        self._used_stamp: int | None = None  # stamp of the last set given to the controller
        self._command = 0.0
        self.sync = ExactTimeSync((_JOINT, _TIP))
        self._newest: tuple[int, Measurement] | None = None
        self._latest_theta: float | None = None
        self._received: dict[str, int] = {}
        self._required = [topics.JOINT_STATES, topics.TIP_POSITION]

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

    def _design_shaper(self, params: ArmParameters | None, values: dict[str, Any]):
        """The input shaper of parameters ``shaper*`` on the model's modes (or ``None``).

        Raises
        ------
        ParameterError
            For a mode the model lacks or a design outside a formula's range, naming the
            parameter.
        """
        if values["shaper"] == NONE:
            return None
        try:
            return shaper_for_model(params, values["shaper"], values["shaper_modes"],
                                    values["shaper_tolerance"])
        except ParameterError as exc:
            raise ParameterError(f"parameter shaper = {values['shaper']!r} with "
                                 f"shaper_modes = {values['shaper_modes']!r}: {exc}") from None

    def _declare_reference(self) -> float | None:
        """The optional ``reference`` parameter (read-only double, unset by default)."""
        descriptor = ParameterDescriptor(
            name=REFERENCE_PARAMETER, description=REFERENCE_DESCRIPTION,
            additional_constraints=f"allowed: any finite value (rad) or unset; at run time: "
                                   f"{READ_ONLY_TEXT}", read_only=True)
        try:
            value = self.declare_parameter(REFERENCE_PARAMETER, Parameter.Type.DOUBLE,
                                           descriptor).value
        except Exception as exc:  # rclpy's type errors: one line naming the parameter
            given = self._overrides.get(REFERENCE_PARAMETER)
            raise ParameterError(f"parameter {REFERENCE_PARAMETER} = "
                                 f"{getattr(given, 'value', given)!r}: {exc}; allowed: a "
                                 f"finite double (rad), e.g. 1.0") from None
        if value is None:
            return None
        try:
            self.controller.set_reference(value)
        except ValueError as exc:
            raise ParameterError(f"parameter {REFERENCE_PARAMETER}: {exc}") from None
        return self.controller.reference

    def _grid_period_ns(self) -> int:
        """The sample period in whole nanoseconds (lock-step samples on stamps ``k * it``)."""
        period_ns = self.controller.period * NS_PER_S
        if self.lockstep and abs(period_ns - round(period_ns)) > 1e-3:
            raise ParameterError(f"parameter lockstep: the sample period 1 / rate_hz = "
                                 f"{self.controller.period!r} s is not a whole number of "
                                 f"nanoseconds, so no stamp lies on its grid; choose a rate_hz "
                                 f"that divides 1e9 (e.g. 100.0)")
        return round(period_ns)

    def _declare_model(self) -> ArmParameters:
        """``config_file`` and the dotted model keys (file values as defaults)."""
        values = rp.config_values(self._declare(_CONFIG_SPEC))
        declared = {key: self._declare(spec, values[key])
                    for key, spec in parameter_specs().items()}
        return ArmParameters().with_values(declared)

    def _warn_unknown(self) -> None:
        # the PD node needs no plant model: model keys shared with the simulator (a "/**"
        # section of a params file) are not unknown to it
        plant = set(parameter_specs()) | {CONFIG_FILE}
        for key in self._overrides:
            if key not in self._declared and key not in plant and key not in _FOREIGN_PARAMETERS \
                    and not key.startswith(_FOREIGN_PREFIXES):
                self.get_logger().warn(f"ignoring unknown parameter '{key}'")

    # -- interface ---------------------------------------------------------------------------
    def _make_interface(self) -> None:
        # Best effort subscriptions match reliable and best-effort sensor publishers alike;
        # in lock-step no measurement may be lost (the simulator waits for its answer).
        sensor_qos = QoSProfile(depth=SENSOR_DEPTH, reliability=(
            ReliabilityPolicy.RELIABLE if self.lockstep else ReliabilityPolicy.BEST_EFFORT))
        qos = QoSProfile(depth=QUEUE_DEPTH)
        events = PublisherEventCallbacks(matched=self._on_command_matched) \
            if self.lockstep else None
        self._pub = self.create_publisher(Float64, topics.VOLTAGE, qos,
                                          qos_overriding_options=QOS_OVERRIDES,
                                          event_callbacks=events)
        # with a shaper: what the control law tracks, once per sample (docs/control.md)
        self._shaped_pub = None if self.controller.shaper is None else self.create_publisher(
            Float64, topics.SHAPED_REFERENCE, QoSProfile(depth=SHAPED_DEPTH),
            qos_overriding_options=QOS_OVERRIDES)
        subscriptions = [(JointState, topics.JOINT_STATES, self._on_joint_states, sensor_qos),
                         (PointStamped, topics.TIP_POSITION, self._on_tip, sensor_qos),
                         (Float64, topics.REFERENCE, self._on_reference, qos),
                         (JointTrajectory, topics.TRAJECTORY, self._on_trajectory, qos)]
        made = [self.create_subscription(msg_type, topic, callback, profile,
                                         qos_overriding_options=QOS_OVERRIDES)
                for msg_type, topic, callback, profile in subscriptions]
        self._measurement_topic = made[0].topic_name
        # lock-step samples on the measurements' stamps, not on a timer
        self._timer = None if self.lockstep else self.create_timer(self.controller.period,
                                                                   self._on_timer)
        self._diag = Diagnostics(self, "controller", f"viscobeam_ros {self.kind}_controller")
        self.create_timer(DIAGNOSTICS_PERIOD, self.publish_status,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish_status(self) -> None:
        """Publish the controller's status on ``/diagnostics`` (samples, stale samples)."""
        stale = self._missing(self.get_clock().now().nanoseconds)
        if stale and not self.lockstep:
            level, message = WARN, f"publishing 0 V: {stale} missing or stale"
        elif self.samples and self._reference is not None:
            level, message = OK, f"controlling, reference {self._reference:g} rad" + (
                " (lock-step)" if self.lockstep else "")
        else:
            level, message = OK, "waiting for measurements"
        self._diag.publish(level, message, {
            "samples": self.samples, "stale_samples": self.stale_samples,
            "missed_periods": self.missed_periods, "old_measurements": self.old_measurements,
            "skipped_samples": self.skipped_samples, "incomplete_sets": self.sync.dropped,
            "repeated_samples": self.repeated_samples, "held_commands": self.held_commands,
            "late_matches": self.late_matches, "lockstep": str(self.lockstep).lower(),
            "reference_rad": "" if self._reference is None else f"{self._reference:.9g}",
            "rate_hz": f"{self.controller.design.rate_hz:g}",
            "voltage_limit_v": f"{self.controller.voltage_limit:g}",
            **self.controller.diagnostics()})

    def _stamp(self, topic: str) -> None:
        self._received[topic] = self.get_clock().now().nanoseconds

    def _on_joint_states(self, msg: JointState) -> None:
        names = list(msg.name)
        try:
            index = names.index(self._joint_name) if names else 0
            theta = float(msg.position[index])
            rate = float(msg.velocity[index]) if len(msg.velocity) > index else math.nan
            motor = names.index(self._motor_joint) if self._motor_joint in names else index
            current = (float(msg.effort[motor]) / self._torque_gain
                       if len(msg.effort) > motor else math.nan)
        except (ValueError, IndexError):
            self.get_logger().warn(f"{topics.JOINT_STATES} without a position of joint "
                                   f"'{self._joint_name}' ignored",
                                   throttle_duration_sec=WARN_THROTTLE)
            return
        self._latest_theta = theta
        self._stamp(topics.JOINT_STATES)
        self._offer(_JOINT, msg.header.stamp, (theta, rate, current))

    def _on_tip(self, msg: PointStamped) -> None:
        self._stamp(topics.TIP_POSITION)
        self._offer(_TIP, msg.header.stamp, float(msg.point.y))

    def _offer(self, channel: str, stamp, value) -> None:
        """Pair by exact stamp; a complete set is the newest measurement (timer) or, on the
        grid, a sample (lock-step)."""
        stamp_ns = stamp.sec * NS_PER_S + stamp.nanosec
        if self.lockstep and stamp_ns % self._period_ns:
            return  # a tick between two samples: not the controller's
        complete = self.sync.add(channel, stamp_ns, value)
        if complete is None:
            return
        theta, rate, current = complete[1][_JOINT]
        measurement = Measurement(theta=theta, tip_deflection=complete[1][_TIP],
                                  theta_dot=rate,
                                  current=current if self._uses_current else math.nan)
        if self.lockstep:
            self._lockstep_sample(stamp_ns, measurement)
        elif self._newest is None or stamp_ns > self._newest[0]:
            self._newest = (stamp_ns, measurement)

    def _lockstep_sample(self, stamp_ns: int, measurement: Measurement) -> None:
        """One command for the set stamped ``stamp_ns`` (on the grid)."""
        last = self._used_stamp
        if last is not None and stamp_ns <= last:
            if stamp_ns == last:  # re-sent while the simulator waited: the same answer
                self.repeated_samples += 1
                self._send(self._command)
            else:
                self.old_measurements += 1
            return
        if last is not None:
            self.skipped_samples += max((stamp_ns - last) // self._period_ns - 1, 0)
        self._control(stamp_ns, stamp_ns, measurement)

    def _control(self, t_ns: int, stamp_ns: int, measurement: Measurement) -> bool:
        """Run the controller at ``t_ns`` on ``measurement`` (stamped ``stamp_ns``) and
        publish; ``False`` (0 V published) if the measurement is unusable."""
        if self._need_reset:
            self.controller.reset(measurement)
            if self._reference is None:  # hold where it is until told otherwise
                self.controller.set_reference(measurement.theta)
                self._reference = self.controller.reference
            self._need_reset = False
        try:
            voltage = self.controller.update(t_ns / NS_PER_S, measurement)
        except ValueError as exc:  # a required value missing or not finite
            self._zero(f"{exc}")
            return False
        self._used_stamp = stamp_ns
        self._command = voltage
        self._send(voltage)
        if self._shaped_pub is not None:
            self._shaped_pub.publish(Float64(data=self.controller.shaped_reference))
        self._reference = self.controller.reference  # moves along a trajectory
        self.samples += 1
        return True

    def _on_reference(self, msg: Float64) -> None:
        try:
            self.controller.set_reference(msg.data)
        except ValueError as exc:
            self.get_logger().warn(f"rejected reference: {exc}",
                                   throttle_duration_sec=WARN_THROTTLE)
            return
        self._reference = self.controller.reference
        self.get_logger().info(f"reference {self._reference:g} rad")

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        """Track the hub joint's points from ``header.stamp`` (0: now), see docs/control.md."""
        now = self.get_clock().now().nanoseconds
        try:
            trajectory = self._trajectory_of(msg, now)
        except ValueError as exc:
            self.get_logger().warn(f"rejected trajectory: {exc}",
                                   throttle_duration_sec=WARN_THROTTLE)
            return
        self.controller.set_trajectory(trajectory)
        self._reference = self.controller.raw_reference_sample(now / NS_PER_S).theta
        self.get_logger().info(
            f"trajectory of {len(msg.points)} points to {trajectory.sample(math.inf).theta:g} "
            f"rad, {trajectory.end_time - now / NS_PER_S:.3g} s from now")

    def _trajectory_of(self, msg: JointTrajectory, now_ns: int) -> PointTrajectory:
        """The hub joint's part of ``msg`` as a trajectory starting from the reference in
        force (or, before any, from the measured hub angle).

        Raises
        ------
        ValueError
            For a message without the hub joint or points, or bad points (named).
        """
        names = list(msg.joint_names)
        if self._joint_name not in names:
            raise ValueError(f"joint_names {names} lack the hub joint '{self._joint_name}' "
                             f"(parameter joint_name)")
        j, count = names.index(self._joint_name), len(names)
        fields = {"positions": [], "velocities": [], "accelerations": []}
        for k, point in enumerate(msg.points):
            for name, values in fields.items():
                given = getattr(point, name)
                if len(given) not in ((count,) if name == "positions" else (0, count)):
                    raise ValueError(f"point {k} has {len(given)} {name} for {count} joints")
                if len(given):
                    values.append(given[j])
        stamp = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        t0 = (stamp or now_ns) / NS_PER_S
        if self._reference is not None:
            start = self.controller.raw_reference_sample(now_ns / NS_PER_S)
        elif self._latest_theta is not None:
            start = ReferenceSample(self._latest_theta)
        else:
            raise ValueError("no hub angle measured yet to start from")
        times = [p.time_from_start.sec + p.time_from_start.nanosec / NS_PER_S
                 for p in msg.points]
        return PointTrajectory(t0, times, fields["positions"], fields["velocities"],
                               fields["accelerations"], start)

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

    def _wait_text(self) -> str:
        """The start-up log's words on ``wait_for_subscribers`` (empty for 0)."""
        return (f", beginning once {self._wait_for} readers of {self._pub.topic_name} are "
                f"matched" if self._wait_for else "")

    def _on_timer(self) -> None:
        if self._readers_missing():  # not begun: nothing is sent (lock-step holds instead)
            self.waiting_periods += 1
            return
        now = self.get_clock().now().nanoseconds
        if self._last_sample_ns is not None:
            periods = round((now - self._last_sample_ns) / (self.controller.period * NS_PER_S))
            self.missed_periods += max(periods - 1, 0)
        self._last_sample_ns = now
        missing = self._missing(now)
        if missing is None:
            if self._newest is None or self._newest[0] == self._used_stamp:
                self.skipped_samples += 1  # no new complete set: the voltage is held
                return
            if self._control(now, *self._newest) and self._newest[0] < now:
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
            f"with a measurement stamp older than the sample time, {self.skipped_samples} "
            f"skipped (no new complete set), {self.sync.dropped} incomplete sets dropped, "
            f"{self.repeated_samples} repeated, {self.held_commands} held for the command path, "
            f"{self.late_matches} sent again after a late match")
        super().destroy_node()

    def _zero(self, reason: str | None) -> None:
        """Publish 0 V; warn (throttled) with ``reason`` unless it is ``None``."""
        self.stale_samples += 1
        self._need_reset = True
        self._send(0.0)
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


def main_mpc(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run viscobeam_ros mpc_controller``."""
    return main("mpc", args)


def _node_specs(kind: str) -> list[ParameterSpec]:
    """Specs of every parameter node ``kind`` declares except the model keys."""
    return (list(design_class(kind).specs().values()) + list(NODE_SPECS) + list(SHAPER_SPECS)
            + ([_CONFIG_SPEC] if kind in MODEL_BASED else []))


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
                         _node_parameters(kind, model=kind in MODEL_BASED))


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
