"""The ROS side of ``viscobeam view``: a node that listens to a simulator and serves the page.

:class:`ViewNode` draws from the simulator's visualisation topic ``beam/joint_states`` (hub
angle, rate and the link's virtual joints at ``marker_rate_hz``, 30 Hz by default) and reads
``motor/voltage``, a controller's ``reference`` and ``/diagnostics``.  The per-tick sensor
topics (``joint_states``, ``tip/position``, ``motor/current``) it reads only while another
node subscribes to them, so that the simulator never publishes a per-tick topic for the view
alone.  It calls the simulator's ``reset``/``pause``/``step`` services, sends the
controller's reference and, switched on, a manual ``motor/voltage``.  docs/view.md.
"""

from __future__ import annotations

import math
import struct
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import GetParameters
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from ..io import topics
from ..io.urdf import chord_deflections
from ..model.parameters import ArmParameters
from ..sim.actuators import SUPPLY_VOLTAGE_LIMIT
from ..view.live import (MEASURED_ALWAYS, MEASURED_SHARED, Frame, History, LiveActions,
                         first_mode_shape, node_positions)
from .composition import SIMULATOR_NODE
from .simulator_node import SERVICE_PAUSE, SERVICE_RESET, SERVICE_STEP

#: The view's node name.
VIEW_NODE = "viscobeam_view"
#: The default QoS of a subscription: reliable, volatile, keep last 10.
DEFAULT_DEPTH = 10
#: Seconds a service call may take before the page says it timed out.
SERVICE_TIMEOUT = 2.0
#: Rate of the manual voltage's publication while switched on, Hz (the simulator's
#: watchdog drops a command that is not repeated).
MANUAL_VOLTAGE_HZ = 20.0
#: Period of the graph check (publishers, controllers' reference topics), s.
GRAPH_PERIOD = 0.5
#: The simulator's geometry parameters the view asks for.
GEOMETRY_PARAMETERS = ("beam.hub_radius", "beam.length", "voltage_limit")
#: The per-tick sensor topics, read only while another node subscribes to them (or always,
#: ``measured="always"``): their message type and the view's callback name.
SHARED_TOPICS = {topics.JOINT_STATES: (JointState, "_on_joint"),
                 topics.TIP_POSITION: (PointStamped, "_on_tip"),
                 topics.CURRENT: (Float64, "_on_current")}
#: Bytes before a CDR message's header stamp (the encapsulation header).
_CDR_HEADER = 4
_NS = 1e9


def cdr_stamp(data: bytes) -> float:
    """The ``header.stamp`` (s) of a CDR-serialised stamped message (its first field)."""
    endian = "<" if data[1] & 1 else ">"
    sec, nanosec = struct.unpack_from(endian + "iI", data, _CDR_HEADER)
    return sec + nanosec / _NS


def cdr_float64(data: bytes) -> float:
    """``data`` of a CDR-serialised ``std_msgs/msg/Float64``."""
    endian = "<" if data[1] & 1 else ">"
    value: float = struct.unpack_from(endian + "d", data, _CDR_HEADER)[0]
    return value


class ViewNode(Node):
    """Subscriptions, service clients and publishers of the view.

    Parameters
    ----------
    history : History
        Where the plotted samples go.
    params : ArmParameters
        Geometry until the simulator's parameters answer.
    namespace : str
        Namespace of the simulator (and of the view).
    context : rclpy.context.Context, optional
        The context to run in.
    measured : {"shared", "always"}
        When to read the per-tick sensor topics (:data:`SHARED_TOPICS`): while another node
        subscribes to them (the default: the view adds no per-tick publication), or always.
    """

    def __init__(self, history: History, params: ArmParameters, namespace: str = "",
                 context=None, measured: str = MEASURED_SHARED) -> None:
        super().__init__(VIEW_NODE, namespace=namespace, context=context)
        if measured not in (MEASURED_SHARED, MEASURED_ALWAYS):
            raise ValueError(f"measured: {measured!r} is not {MEASURED_SHARED!r} or "
                             f"{MEASURED_ALWAYS!r}")
        self.history = history
        self.hub_radius, self.length = params.beam.hub_radius, params.beam.length
        self.voltage_limit = SUPPLY_VOLTAGE_LIMIT
        self._lock = threading.Lock()
        self._joint: bytes | None = None
        #: The newest beam/joint_states as (stamp s, hub angle rad, deflections m).
        self._link: tuple[float, float, np.ndarray] | None = None
        self._tip: float | None = None
        self._tip_stamp = -math.inf
        self._diag: dict[str, str] = {}
        self._diag_level = 0
        self._diag_message = ""
        self._drawn_newest = -math.inf
        self.received = {"joint_states": 0, "beam/joint_states": 0, "tip/position": 0}
        self._qos = QoSProfile(depth=DEFAULT_DEPTH)
        self._always = measured == MEASURED_ALWAYS
        #: The shared sensor topics subscribed now, by relative name.
        self.shared: dict[str, object] = {}
        self.create_subscription(JointState, topics.ROBOT_JOINT_STATES, self._on_link,
                                 self._qos, raw=True)
        self.create_subscription(Float64, topics.VOLTAGE, self._on_voltage, self._qos, raw=True)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics,
                                 self._qos)
        simulator = SIMULATOR_NODE
        self._reset = self.create_client(Trigger, f"{simulator}/{SERVICE_RESET[2:]}")
        self._pause = self.create_client(SetBool, f"{simulator}/{SERVICE_PAUSE[2:]}")
        self._step = self.create_client(Trigger, f"{simulator}/{SERVICE_STEP[2:]}")
        self._parameters = self.create_client(GetParameters, f"{simulator}/get_parameters")
        self._status_name = f"{self.get_namespace().rstrip('/')}/{simulator}: simulation loop"
        self._reference_pubs: dict[str, object] = {}
        self._reference_subs: dict[str, object] = {}
        self._voltage_pub = None
        self._manual: float | None = None
        self._had_publisher = False
        self._geometry_pending = None
        #: Graph checks made (every :data:`GRAPH_PERIOD` s).
        self.graph_checks = 0
        self._follow_shared()
        self.create_timer(GRAPH_PERIOD, self._check_graph)
        self.create_timer(1.0 / MANUAL_VOLTAGE_HZ, self._publish_manual)

    # -- subscriptions ------------------------------------------------------------------
    def _on_joint(self, data: bytes) -> None:
        self.received["joint_states"] += 1
        self._joint = data
        if self._link is not None:
            return  # the drawn (true) angle and rate come from beam/joint_states
        stamp = cdr_stamp(data)
        if not self.history.channels["theta"].wants(stamp):
            return
        msg = deserialize_message(data, JointState)
        if len(msg.position):
            self.history.append("theta", stamp, float(msg.position[0]))
        if len(msg.velocity):
            self.history.append("omega", stamp, float(msg.velocity[0]))

    def _on_link(self, data: bytes) -> None:
        """beam/joint_states: the hub angle and rate and the virtual joints of the link,
        whose chords give the deflection profile exactly (docs/view.md)."""
        self.received["beam/joint_states"] += 1
        msg = deserialize_message(data, JointState)
        position = np.asarray(msg.position, dtype=float)
        if position.size < 2 or not np.all(np.isfinite(position)):
            return
        stamp = cdr_stamp(data)
        angles = position[1:]
        ws = chord_deflections(angles, self.length / angles.size)
        with self._lock:
            self._link = (stamp, float(position[0]), ws)
        self.history.append("theta", stamp, float(position[0]))
        if len(msg.velocity):
            self.history.append("omega", stamp, float(msg.velocity[0]))
        self.history.append("tip_true", stamp, float(ws[-1]))

    def _on_tip(self, data: bytes) -> None:
        self.received["tip/position"] += 1
        stamp = cdr_stamp(data)
        msg = deserialize_message(data, PointStamped)
        with self._lock:
            self._tip, self._tip_stamp = float(msg.point.y), stamp
        self.history.append("tip_measured", stamp, float(msg.point.y))

    def _on_current(self, data: bytes) -> None:
        self.history.append("current", self.history.newest, cdr_float64(data))

    def _on_voltage(self, data: bytes) -> None:
        self.history.append("voltage", self.history.newest, cdr_float64(data))

    def _on_reference(self, msg: Float64) -> None:
        self.history.append("reference", self.history.newest, float(msg.data))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == self._status_name:
                with self._lock:
                    self._diag = {kv.key: kv.value for kv in status.values}
                    self._diag_level = int.from_bytes(status.level, "little") \
                        if isinstance(status.level, bytes) else int(status.level)
                    self._diag_message = status.message

    # -- the graph ------------------------------------------------------------------------
    def publishers_of_joint_states(self) -> int:
        """Publishers of ``joint_states`` in the namespace."""
        return self.count_publishers(self.resolve_topic_name(topics.JOINT_STATES))

    def _check_graph(self) -> None:
        """Follow controllers appearing (their reference topics) and a (re)started simulator
        (its geometry)."""
        self.graph_checks += 1
        has = self.publishers_of_joint_states() > 0
        if has and not self._had_publisher:
            self._ask_geometry()
        self._had_publisher = has
        self._follow_shared()
        ns = self.get_namespace().rstrip("/")
        for name, types in self.get_topic_names_and_types():
            if (name.startswith(ns + "/") and name.endswith("/" + topics.REFERENCE_NAME)
                    and name.count("/") == ns.count("/") + 2 and topics.FLOAT64 in types
                    and name not in self._reference_subs):
                self._reference_subs[name] = self.create_subscription(
                    Float64, name, self._on_reference, QoSProfile(depth=DEFAULT_DEPTH))

    def _follow_shared(self) -> None:
        """Subscribe to a shared sensor topic while another node subscribes to it (the
        simulator publishes it then anyway), or always; leave it when the others have."""
        me = (self.get_name(), self.get_namespace())
        for topic, (kind, callback) in SHARED_TOPICS.items():
            name = self.resolve_topic_name(topic)
            others = self._always or any(
                (i.node_name, i.node_namespace) != me
                for i in self.get_subscriptions_info_by_topic(name))
            if others and topic not in self.shared:
                self.shared[topic] = self.create_subscription(
                    kind, topic, getattr(self, callback), self._qos, raw=True)
            elif not others and topic in self.shared:
                self.destroy_subscription(self.shared.pop(topic))

    def _ask_geometry(self) -> None:
        if not self._parameters.service_is_ready():
            self._had_publisher = False  # ask again at the next check
            return
        future = self._parameters.call_async(
            GetParameters.Request(names=list(GEOMETRY_PARAMETERS)))
        future.add_done_callback(self._on_geometry)

    def _on_geometry(self, future) -> None:
        result = future.result()
        if result is None or len(result.values) != len(GEOMETRY_PARAMETERS):
            return
        values = [v.double_value for v in result.values]
        if all(math.isfinite(v) for v in values) and values[1] > 0 and values[0] >= 0:
            self.hub_radius, self.length = values[0], values[1]
            if values[2] > 0:
                self.voltage_limit = values[2]

    # -- what the page shows --------------------------------------------------------------
    def frame(self) -> Frame | None:
        """The newest beam/joint_states (the true angle and profile); without it the newest
        joint state with the measured tip along the first mode shape."""
        with self._lock:
            link, tip = self._link, self._tip
        if link is not None:
            stamp, theta, ws = link
            from_profile = True
        else:
            joint = self._joint
            if joint is None:
                return None
            msg = deserialize_message(joint, JointState)
            if not len(msg.position) or not math.isfinite(msg.position[0]):
                return None
            stamp, theta = cdr_stamp(joint), float(msg.position[0])
            ws = (tip if tip is not None and math.isfinite(tip) else 0.0) * \
                first_mode_shape(np.linspace(0.0, 1.0, 11))
            from_profile = False
        xs = node_positions(self.hub_radius, self.length, ws.size - 1)
        newest = self.history.newest
        plots = self.history.plot() if newest != self._drawn_newest else None
        self._drawn_newest = newest
        return Frame(stamp, theta, xs, ws, from_profile, tip, plots,
                     topics.ROBOT_JOINT_STATES if from_profile else topics.JOINT_STATES)

    def status(self) -> str:
        """The status lines of the page (markdown)."""
        ns = self.get_namespace()
        if self.publishers_of_joint_states() == 0:
            return (f"**Waiting for a simulator**: no publisher of `/joint_states` in "
                    f"namespace `{ns}` yet (start one: `viscobeam-simulator`, "
                    f"`viscobeam demo`; or `--namespace`)")
        if self._link is None and self._joint is None:
            return (f"**Waiting** for the first `beam/joint_states` message in namespace "
                    f"`{ns}` (the simulator's visualisation topic; its `marker_rate_hz` 0 "
                    f"turns it off)")
        with self._lock:
            d, message = dict(self._diag), self._diag_message
        if not d:
            return "simulator publishing; waiting for its `/diagnostics` status"
        lockstep = ("waiting" if d.get("lockstep_waiting") == "true" else "on") \
            if "lockstep_waiting" in d else "off"
        sensors = "" if len(self.shared) == len(SHARED_TOPICS) else (
            f" · measured tip and current: read while another node reads "
            f"{', '.join(t for t in SHARED_TOPICS if t not in self.shared)} (a controller; "
            f"or `--measured always`)")
        return (f"**{message}** · rate {d.get('rate_hz', '?')} Hz · real-time factor "
                f"{d.get('real_time_factor_achieved', '?')} · overruns "
                f"{d.get('overruns_total', '?')} ({d.get('overruns_in_window', '?')} in the "
                f"last window) · lock-step {lockstep} · paused "
                f"<span id='vb-paused'>{d.get('paused', '?')}</span>{sensors}")

    # -- controls -------------------------------------------------------------------------
    def _call(self, client, request, what: str) -> str:
        if not client.service_is_ready():
            return f"{what}: no simulator service {client.srv_name}"
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda f: done.set())
        if not done.wait(SERVICE_TIMEOUT):
            return f"{what}: no answer from {client.srv_name} in {SERVICE_TIMEOUT:g} s"
        result = future.result()
        if result is None:
            return f"{what}: the call failed"
        return f"{what}: {'ok' if result.success else 'refused'}" + \
            (f" ({result.message})" if result.message else "")

    def reset(self) -> str:
        """Call the simulator's reset."""
        return self._call(self._reset, Trigger.Request(), "reset")

    def pause(self, on: bool) -> str:
        """Pause (``True``) or resume the simulator."""
        return self._call(self._pause, SetBool.Request(data=bool(on)),
                          "pause" if on else "resume")

    def step(self) -> str:
        """One tick of a paused simulator."""
        return self._call(self._step, Trigger.Request(), "step")

    def send_reference(self, value: float) -> str:
        """Publish ``value`` (rad) on every controller's reference topic in the namespace."""
        if not math.isfinite(value):
            return f"reference {value}: not a number, not sent"
        names = sorted(self._reference_subs)
        if not names:
            return "reference: no controller's reference topic in this namespace"
        for name in names:
            pub = self._reference_pubs.get(name)
            if pub is None:
                pub = self._reference_pubs[name] = self.create_publisher(
                    Float64, name, QoSProfile(depth=DEFAULT_DEPTH))
            pub.publish(Float64(data=float(value)))
        return f"reference {value:g} rad sent on {', '.join(names)}"

    def manual_voltage(self, value: float | None) -> str:
        """Publish ``value`` V on ``motor/voltage`` repeatedly (``None``: stop, after 0 V)."""
        if value is not None and not math.isfinite(value):
            return "manual voltage: not a number, not sent"
        if value is None:
            if self._voltage_pub is not None:
                self._voltage_pub.publish(Float64(data=0.0))
                self._manual = None
            return "manual voltage off"
        limit = self.voltage_limit
        value = max(-limit, min(limit, value))
        if self._voltage_pub is None:
            self._voltage_pub = self.create_publisher(Float64, topics.VOLTAGE,
                                                      QoSProfile(depth=DEFAULT_DEPTH))
        self._manual = value
        self._voltage_pub.publish(Float64(data=value))
        return f"manual voltage {value:g} V on {self._voltage_pub.topic_name}"

    def _publish_manual(self) -> None:
        if self._manual is not None and self._voltage_pub is not None:
            self._voltage_pub.publish(Float64(data=self._manual))

    def actions(self) -> LiveActions:
        """The page's controls bound to this node."""
        return LiveActions(self.reset, self.pause, self.step, self.send_reference,
                           self.manual_voltage, self.voltage_limit)


class ViewSpinner:
    """The node in its own context, spun by a background thread.

    Parameters
    ----------
    history, params, namespace, measured :
        As :class:`ViewNode`.
    domain : int, optional
        ROS domain (default: ``ROS_DOMAIN_ID``).
    """

    def __init__(self, history: History, params: ArmParameters, namespace: str = "",
                 domain: int | None = None, measured: str = MEASURED_SHARED) -> None:
        self.context = rclpy.context.Context()
        kwargs = {} if domain is None else {"domain_id": domain}
        rclpy.init(context=self.context, **kwargs)
        self.node = ViewNode(history, params, namespace, context=self.context,
                             measured=measured)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="view-ros", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except (ExternalShutdownException, KeyboardInterrupt):
            pass

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        started = time.monotonic()
        self.executor.shutdown(timeout_sec=0.5)
        rclpy.try_shutdown(context=self.context)
        self._thread.join(max(0.0, 1.0 - (time.monotonic() - started)))
