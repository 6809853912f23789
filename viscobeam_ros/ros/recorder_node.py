"""ROS 2 node ``recorder``: topics of the ROS graph into a rosbag2 bag (no rosbag2 needed).

``ros2 run viscobeam_ros recorder [-o BAG] [TOPIC ...]`` records the topics of
:data:`~viscobeam_ros.io.topics.RECORDED` (or those given) with their types, type hashes and
offered QoS into a bag written by :class:`~viscobeam_ros.io.rosbag2.writer.BagWriter` (a kill
loses at most ``flush_interval``; a full disk stops it with exit 1 and a readable bag), adapting
its QoS as ``ros2 bag record`` does (its command line: :mod:`~viscobeam_ros.ros.recorder_main`).
Messages that never reached it (a writer's or its own history overwritten) are counted from the
publishers' sequence numbers and the DDS message-lost status, and reported. Behaviour, stamps,
loss, lossless settings, splitting and parameters: docs/recording.md.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import threading
import time
from dataclasses import dataclass
from typing import Any, Sequence

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rosbags.typesys import Stores, get_typestore

from ..io import topics
from ..io.rosbag2 import writer as bags
from ..io.rosbag2.storage import LOST_KEY
from ..model.parameters import ParameterError, ParameterSpec
from . import parameters as rp
from .composition import RECORDER_NODE
from .diagnostics import ERROR, OK, QOS_OVERRIDE_PREFIX, QOS_OVERRIDES, WARN, Diagnostics
from .messages import message_class

NODE_NAME = RECORDER_NODE
#: Period of the graph poll that finds the types of topics given without one, s (steady).
DISCOVERY_PERIOD = 0.1
#: Period of the recording status on ``/diagnostics`` (s, steady clock; also published when
#: a topic's first message is written).
STATUS_PERIOD = 1.0
#: ``qos_depth`` meaning "keep all": the subscriptions keep every message until it is taken,
#: up to DDS's resource limit (5000 samples with Fast DDS's defaults), beyond which the reader
#: refuses samples and does not acknowledge them -- a keep-all publisher then waits instead of
#: anything being lost (docs/recording.md, "Lost messages and lossless recording").
KEEP_ALL = 0
#: Default history of the subscriptions: keep all (a keep-last history of N loses the oldest
#: message whenever the recorder is starved for longer than N messages of a topic take).
DEFAULT_QOS_DEPTH = KEEP_ALL
#: Largest accepted ``qos_depth`` (1000 s of a 1 kHz topic; DDS allocates the history).
MAX_QOS_DEPTH = 1_000_000
#: Pause of the spin loop after a take with receive-time stamps, s: a 1 kHz topic then
#: gathers ~10 messages per wake-up of the executor (far below ``qos_depth``).
BATCH_PERIOD = 0.01
#: Most messages taken from one subscription in one drain (see ``_on_message``).
DRAIN_LIMIT = 1000
#: Messages taken from one subscription before the drain moves on to the next: a flooded
#: topic delays a 1 kHz one by at most this many writes (~0.5 ms) per round.
DRAIN_ROUND = 100
#: Run-time rule of every recorder parameter (in the descriptors).
READ_ONLY_TEXT = "read-only (set at start)"
_NS = 1_000_000_000

#: The recorder's scalar parameters: defaults, units and ranges (the split and flush limits
#: are the bag writer's; ``max_bag_size`` and ``max_bag_duration`` are 0 or at least their
#: minimum, checked by :func:`check_value`).
PARAMETER_SPECS = {spec.key: spec for spec in (
    ParameterSpec("output", "", str, "",
                  "bag directory to create (must not exist); empty: viscobeam_<date>-<time>"),
    ParameterSpec("storage", "mcap", str, "", "storage plugin", choices=tuple(bags.STORAGES)),
    ParameterSpec("max_bag_size", 0, int, "B",
                  f"split: a new file before one would exceed this many bytes of messages; "
                  f"0: no limit, else at least {bags.MIN_SPLIT_SIZE} (1 MiB)",
                  low=0, high=bags.MAX_SPLIT_SIZE),
    ParameterSpec("max_bag_duration", 0.0, float, "s",
                  f"split: a new file after this many seconds of messages; 0: no limit, else "
                  f"at least {bags.MIN_SPLIT_DURATION:g} s",
                  low=0.0, high=bags.MAX_SPLIT_DURATION),
    ParameterSpec("qos_depth", DEFAULT_QOS_DEPTH, int, "",
                  "history of each subscription: 0 keeps all (lossless, bounded by DDS's "
                  "resource limits), N keeps the last N messages", low=0, high=MAX_QOS_DEPTH),
    ParameterSpec("flush_interval", bags.DEFAULT_FLUSH_INTERVAL, float, "s",
                  "commit period of the bag: the most a kill (SIGKILL, crash) loses, max_loss",
                  low=bags.MIN_FLUSH_INTERVAL, high=bags.MAX_FLUSH_INTERVAL),
)}
#: Checks beyond a spec's range: the bag writer's split minimums (with their reasons).
EXTRA_CHECKS = {"max_bag_size": bags.check_split_size,
                "max_bag_duration": bags.check_split_duration}


class RecorderError(ValueError):
    """A parameter or the output path is not acceptable; the message names it."""


@dataclass
class _Recorded:
    """State of one recorded topic."""

    name: str
    msgtype: str | None
    subscription: Any = None
    reliable: bool = True
    topic_id: int | None = None
    last_ns: int = 0
    count: int = 0
    #: Publishers of the topic at the last graph poll (sequence gaps count only with one).
    writers: int = 0
    #: Publication sequence number of the last message taken (None: no baseline).
    last_seq: int | None = None
    #: Messages missing between consecutive sequence numbers of its single publisher.
    gaps: int = 0
    #: Messages the DDS message-lost status reported (any number of publishers).
    lost_events: int = 0

    @property
    def lost(self) -> int:
        """Messages known lost before they reached the recorder.

        The larger of the two counts: a writer that overwrote unacknowledged samples shows in
        both (a GAP, which DDS reports as lost), the recorder's own history overwritten only
        in the sequence numbers, a topic with several publishers only in the DDS status.
        """
        return max(self.gaps, self.lost_events)

    def sequence(self, seq: int | None) -> None:
        """Account for publication sequence number ``seq`` of the message just taken."""
        if seq is None or self.writers != 1:
            self.last_seq = None  # several publishers interleave theirs: no baseline
            return
        if self.last_seq is not None:
            if seq > self.last_seq + 1:
                self.gaps += seq - self.last_seq - 1
            elif seq <= self.last_seq:  # another writer, or a restarted one: new baseline
                self.writers = 0  # until the next graph poll tells how many there are
                seq = None
        self.last_seq = seq


def default_output() -> str:
    """``viscobeam_YYYY_MM_DD-HH_MM_SS`` (local time), as rosbag2 names its default bags."""
    return time.strftime("viscobeam_%Y_%m_%d-%H_%M_%S")


def parse_types(items: Sequence[str]) -> dict[str, str]:
    """``["TOPIC=pkg/msg/Type", ...]`` as a dict; raises :class:`RecorderError` if malformed."""
    types = {}
    for item in items:
        topic, sep, msgtype = item.partition("=")
        topic, msgtype = topic.strip(), msgtype.strip()
        if not sep or not topic or msgtype.count("/") != 2:
            raise RecorderError(f"parameter types: {item!r} is not TOPIC=pkg/msg/Type (e.g. "
                                f"motor/voltage=std_msgs/msg/Float64)")
        types[topic] = msgtype
    return types


def check_value(name: str, value: Any) -> Any:
    """``value`` of recorder parameter ``name`` checked by its spec and the writer's limits.

    Raises
    ------
    ParameterError
        One line naming the parameter and what is allowed.
    """
    value = PARAMETER_SPECS[name].check(value)
    if name in EXTRA_CHECKS:
        try:
            EXTRA_CHECKS[name](value)
        except ValueError as exc:
            raise ParameterError(f"{name} {exc}") from None
    return value


def offered_qos(endpoints) -> list:
    """The QoS profiles of publisher ``endpoints`` (``TopicEndpointInfo``) for the bag."""
    profiles = []
    for info in endpoints:
        p = info.qos_profile
        profiles.append(bags.qos(
            reliability=p.reliability.name, durability=p.durability.name,
            history=p.history.name, depth=p.depth,
            deadline_ns=p.deadline.nanoseconds, lifespan_ns=p.lifespan.nanoseconds,
            liveliness=p.liveliness.name, lease_ns=p.liveliness_lease_duration.nanoseconds,
            avoid_ros_namespace_conventions=p.avoid_ros_namespace_conventions))
    return profiles


def adapted_qos(endpoints, depth: int) -> QoSProfile:
    """The subscription QoS ``ros2 bag record`` would request from publishers ``endpoints``
    (reliability and durability adapted as it does); ``depth`` :data:`KEEP_ALL` (0) keeps
    all, else the last ``depth`` messages."""
    profiles = [info.qos_profile for info in endpoints]
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    transient = bool(profiles) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                       for p in profiles)
    history = HistoryPolicy.KEEP_ALL if depth == KEEP_ALL else HistoryPolicy.KEEP_LAST
    return QoSProfile(history=history, depth=max(depth, 1),
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient
                      else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Records topics into a rosbag2 bag (see the module docstring).

    Parameters
    ----------
    node_name : str, optional
        Node name (default ``recorder``).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ``cli_args``, ...).

    Raises
    ------
    RecorderError, ParameterError
        For a bad parameter, an unknown message type or an output path that exists; the bag
        is created last, so nothing is created then (and the node is destroyed again).

    Attributes
    ----------
    bag : viscobeam_ros.io.rosbag2.writer.BagWriter
        The bag being written (closed by :meth:`close_bag` and :meth:`destroy_node`).
    failure : viscobeam_ros.io.rosbag2.writer.BagWriteError or None
        Why the recording stopped early (a full disk, an I/O error); ``None`` while it runs.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        try:
            self._start()
        except BaseException:
            super().destroy_node()  # its subscriptions, timers and publisher
            raise

    def _start(self) -> None:
        values = self._declare_parameters()
        self._depth = values["qos_depth"]
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._lock = threading.Lock()
        self._closed = False
        self._batching = True
        self.failure: bags.BagWriteError | None = None
        self.summary: bags.BagSummary | None = None
        types = {self._resolve(k, "types"): v for k, v in values["types"].items()}
        self._topics: dict[str, _Recorded] = {}
        self._subscribed: list[_Recorded] = []
        for topic in values["topics"]:
            name = self._resolve(topic, "topics")
            if name not in self._topics:
                self._topics[name] = _Recorded(name, types.pop(name, None))
        for name, msgtype in types.items():  # a typed topic not in the list: record it too
            self._topics[name] = _Recorded(name, msgtype)
        self._typestore = get_typestore(Stores.ROS2_JAZZY)
        for topic in self._topics.values():  # check the given types before creating files
            if topic.msgtype is not None:
                if topic.msgtype not in self._typestore.fielddefs:
                    raise RecorderError(f"parameter types: {topic.msgtype!r} of topic "
                                        f"{topic.name} is not a message type rosbags knows "
                                        f"(ROS 2 Jazzy's standard messages)")
                _message_class(topic.msgtype)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag = Diagnostics(self, "recording", "viscobeam_ros recorder")
        self._discovery = self.create_timer(DISCOVERY_PERIOD, self._discover, clock=steady)
        self._status_timer = self.create_timer(STATUS_PERIOD, self.publish_status, clock=steady)
        for topic in self._topics.values():
            if topic.msgtype is not None:
                self._subscribe(topic, self.get_publishers_info_by_topic(topic.name))
        self._discover()
        # last, after everything that can fail: no callback runs before the node spins
        self.bag = self._create_bag(values)
        self.get_logger().info(
            f"recording {len(self._topics)} topics into {self.bag.path} "
            f"({self.bag.storage}{self._split_text(values)}; a kill loses at most the last "
            f"{self.bag.max_loss:g} s; stamps: "
            f"{'simulation time' if self._sim_time else 'receive time'})")

    def _create_bag(self, values: dict[str, Any]) -> bags.BagWriter:
        try:
            return bags.BagWriter(
                values["output"], values["storage"], values["max_bag_size"],
                values["max_bag_duration"], self._typestore,
                custom_data={"recorder": "viscobeam_ros recorder",
                             "timestamps": "simulation time (/clock) when taken"
                             if self._sim_time else "DDS receive time (system clock)"},
                flush_interval=values["flush_interval"])
        except bags.BagExistsError as exc:
            raise RecorderError(f"output {exc}") from None
        except (OSError, ValueError) as exc:
            raise RecorderError(f"output {values['output']}: {exc}") from None

    # -- parameters -------------------------------------------------------------------------
    def _declare_parameters(self) -> dict[str, Any]:
        values = {name: self._declare(spec) for name, spec in PARAMETER_SPECS.items()}
        for name in EXTRA_CHECKS:
            try:
                check_value(name, values[name])
            except ParameterError as exc:
                raise RecorderError(f"parameter {exc}") from None
        names = self._declare_array("topics", list(topics.RECORDED),
                                    "topics to record (relative names resolve in the node's "
                                    "namespace)")
        types = self._declare_array("types", [],
                                    "TOPIC=pkg/msg/Type entries: subscribe at once with this "
                                    "type instead of waiting for the graph to show the topic")
        if not names and not types:
            raise RecorderError("parameter topics: no topic to record")
        values.update(output=values["output"] or default_output(), topics=names,
                      types=parse_types(types))
        return values

    def _declare(self, spec: ParameterSpec) -> Any:
        """Declare ``spec`` read-only; its value checked (one line naming it if bad)."""
        param = rp.RosParameter(spec, rp.READ_ONLY)
        descriptor = param.descriptor()
        descriptor.additional_constraints = (f"allowed: {rp.allowed_text(spec)}; at run "
                                             f"time: {READ_ONLY_TEXT}")
        return rp.declare(self, param, descriptor=descriptor)

    def _declare_array(self, name: str, default: list[str], description: str) -> list[str]:
        """Declare string-array parameter ``name`` read-only; its value."""
        try:
            value = self.declare_parameter(
                name, default or Parameter.Type.STRING_ARRAY,
                ParameterDescriptor(description=description, read_only=True)).value
        except InvalidParameterTypeException:
            given = self._parameter_overrides[name].value
            raise RecorderError(f"parameter {name} = {given!r} has type "
                                f"{rp.ros_type_name(given)}, expected a string array"
                                ) from None
        return list(value or [])

    def _resolve(self, topic: str, parameter: str) -> str:
        try:
            return self.resolve_topic_name(topic)
        except Exception:  # rclpy raises several kinds for an invalid name
            raise RecorderError(f"parameter {parameter}: {topic!r} is not a valid topic "
                                f"name") from None

    @staticmethod
    def _split_text(values: dict[str, Any]) -> str:
        parts = []
        if values["max_bag_size"]:
            parts.append(f"{values['max_bag_size']} bytes")
        if values["max_bag_duration"]:
            parts.append(f"{values['max_bag_duration']:g} s")
        return f", split every {' or '.join(parts)}" if parts else ""

    # -- subscriptions ----------------------------------------------------------------------
    def _discover(self) -> None:
        """Subscribe to every untyped topic the graph now shows; adapt reliable ones."""
        graph = None
        for topic in self._topics.values():
            if topic.subscription is False:  # unrecordable type
                continue
            if topic.subscription is not None:
                endpoints = self.get_publishers_info_by_topic(topic.name)
                if len(endpoints) != topic.writers:  # the sequence baseline is void
                    topic.writers, topic.last_seq = len(endpoints), None
                if topic.reliable:
                    self._adapt(topic, endpoints)
                continue
            if graph is None:
                graph = dict(self.get_topic_names_and_types())
            types = graph.get(topic.name)
            if not types:
                continue
            endpoints = self.get_publishers_info_by_topic(topic.name)
            if not endpoints:
                continue  # only subscribers so far: wait for a publisher's QoS
            if len(types) > 1:
                self.get_logger().warn(f"{topic.name} has several types {types}; recording "
                                       f"{types[0]}")
            if types[0] not in self._typestore.fielddefs:
                self.get_logger().error(f"not recording {topic.name}: its type {types[0]} "
                                        f"is not a message type rosbags knows")
                topic.subscription = False
                continue
            topic.msgtype = types[0]
            try:
                self._subscribe(topic, endpoints)
            except RecorderError as exc:  # its Python message package is not installed
                self.get_logger().error(f"not recording {topic.name}: {exc}")
                topic.subscription = False

    def _overridden(self, topic: _Recorded) -> list:
        """The QoS policies of ``topic``'s subscription given as ``qos_overrides`` parameters."""
        given = getattr(self, "_parameter_overrides", {})
        prefix = f"{QOS_OVERRIDE_PREFIX}{topic.name}.subscription."
        return [kind for kind in QOS_OVERRIDES.policy_kinds
                if f"{prefix}{kind.name.lower()}" in given]

    def _adapt(self, topic: _Recorded, endpoints) -> None:
        """Re-subscribe best effort if a best-effort publisher of ``topic`` (among its
        publishers' ``endpoints``) has appeared (unless its reliability is given as a QoS
        override)."""
        if any(kind.name == "RELIABILITY" for kind in self._overridden(topic)):
            return
        if all(e.qos_profile.reliability == ReliabilityPolicy.RELIABLE for e in endpoints):
            return
        self.drain()
        old = topic.subscription
        self._subscribed.remove(topic)
        self.destroy_subscription(old)
        self.get_logger().info(f"{topic.name}: a publisher offers best effort; subscribing "
                               f"again to match it")
        self._subscribe(topic, endpoints)

    def _subscribe(self, topic: _Recorded, endpoints) -> None:
        msg_class = _message_class(topic.msgtype)
        qos = adapted_qos(endpoints, self._depth)
        # the override parameters are declared by the first subscription; a re-subscription
        # applies only those the user gave (the declared defaults are the old adaptation)
        options = QOS_OVERRIDES if topic.subscription is None \
            else QoSOverridingOptions(self._overridden(topic))
        events = SubscriptionEventCallbacks(
            message_lost=lambda status, t=topic: self._on_lost(t, status))
        topic.subscription = self.create_subscription(
            msg_class, topic.name, lambda data, info, t=topic: self._on_message(t, data, info),
            qos, raw=True, qos_overriding_options=options, event_callbacks=events)
        topic.writers, topic.last_seq = len(endpoints), None
        topic.reliable = topic.subscription.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        self._subscribed.append(topic)
        profile = topic.subscription.qos_profile
        history = "keep all" if profile.history == HistoryPolicy.KEEP_ALL \
            else f"depth {profile.depth}"
        self.get_logger().info(f"subscribed to {topic.name} ({topic.msgtype}, "
                               f"{profile.reliability.name.lower()}, {history})")

    def _on_lost(self, topic: _Recorded, status) -> None:
        """The DDS message-lost status of ``topic``'s subscription changed."""
        topic.lost_events += status.total_count_change
        self.get_logger().warn(
            f"{topic.name}: {status.total_count_change} message(s) lost before the recorder "
            f"(DDS message-lost status; {topic.lost} on this topic so far)",
            throttle_duration_sec=STATUS_PERIOD)

    def _on_message(self, topic: _Recorded, data: bytes, info: dict) -> None:
        """Write the message the executor took, then every message already waiting."""
        self._write(topic, data, info)
        self.drain()

    def drain(self) -> int:
        """Take and write every message waiting in the subscriptions; return how many.

        One executor wake-up then writes many messages (the executor's own cost per message
        is several times that of taking it); the executable
        (:mod:`~viscobeam_ros.ros.recorder_main`) also calls it once more after a signal,
        before the bag is closed.  The subscriptions are taken in rounds, at most
        :data:`DRAIN_ROUND` messages of each per round and :data:`DRAIN_LIMIT` per drain, so
        a flooded topic never keeps the others waiting.  If taking fails (an rclpy without
        this interface), that is logged once and the executor alone delivers the messages
        from then on.
        """
        written = 0
        if not self._batching:
            return written
        budget = {id(topic): DRAIN_LIMIT for topic in self._subscribed}
        waiting = list(self._subscribed)
        while waiting:
            for topic in list(waiting):
                taken = self._take(topic, min(DRAIN_ROUND, budget[id(topic)]))
                if taken < 0:
                    return written - taken - 1
                written += taken
                budget[id(topic)] -= taken
                if taken < DRAIN_ROUND or not budget[id(topic)]:
                    waiting.remove(topic)  # empty, or its share of this drain is taken
        return written

    def _take(self, topic: _Recorded, limit: int) -> int:
        """Take and write up to ``limit`` messages of ``topic``: how many (``-1 - n`` after
        ``n`` if taking failed: batching is then off)."""
        sub = topic.subscription
        for n in range(limit):
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
            except Exception as exc:  # noqa: BLE001 - logged, then the executor takes
                self._batching = False
                self.get_logger().warn(
                    f"taking messages in batches failed ({type(exc).__name__}: {exc}); "
                    f"the executor delivers them one by one from now on (more CPU)")
                return -1 - n
            if taken is None:
                return n
            self._write(topic, taken[0], taken[1])
        return limit

    def _write(self, topic: _Recorded, data: bytes, info: dict) -> None:
        if self._sim_time:
            stamp = self.get_clock().now().nanoseconds
        else:
            stamp = info.get("received_timestamp") or time.time_ns()
        if stamp <= topic.last_ns:
            stamp = topic.last_ns + 1
        topic.last_ns = stamp
        with self._lock:
            if self._closed or self.failure is not None:
                return
            try:
                if topic.topic_id is None:
                    topic.topic_id = self.bag.add_topic(
                        topic.name, topic.msgtype,
                        offered_qos(self.get_publishers_info_by_topic(topic.name)))
                # publish_time: the publisher's source timestamp, as rosbag2 records it
                self.bag.write(topic.topic_id, stamp, data,
                               info.get("source_timestamp") or None)
            except bags.BagWriteError as exc:
                self._stop_on(exc)
                return
        topic.count += 1
        topic.sequence(info.get("publication_sequence_number"))
        if topic.count == 1:  # tell at once that this topic is being recorded
            self.publish_status()

    def _stop_on(self, error: bags.BagWriteError) -> None:
        """The bag failed (full disk, I/O error): log it once; the spin loop then stops."""
        if self.failure is None:
            self.failure = error
            self.get_logger().error(f"the bag failed, stopping: {error}")

    def check_bag(self) -> bool:
        """Whether the recording has failed (also when the writer's background commit did,
        while no message came); logs it the first time."""
        if self.failure is None and self.bag.failed:
            with self._lock:
                self._stop_on(self.bag.error)
        return self.failure is not None

    @property
    def batch_period(self) -> float:
        """Seconds the spin loop pauses after a take, so that one wake-up takes many messages.

        :data:`BATCH_PERIOD` with receive-time stamps (DDS stamps each message on arrival, so
        the pause does not move them); 0 with ``use_sim_time`` (a message is stamped with the
        simulation time at which it is taken).
        """
        return 0.0 if self._sim_time else BATCH_PERIOD

    @property
    def lost(self) -> dict[str, int]:
        """Messages known lost before they reached the recorder, per topic that lost any
        (see :attr:`_Recorded.lost` and docs/recording.md, "Lost messages")."""
        return {t.name: t.lost for t in self._topics.values() if t.lost}

    def _lost_text(self) -> str:
        lost = self.lost
        if not lost:
            return ""
        return (f"; {sum(lost.values())} messages lost before the recorder ("
                + ", ".join(f"{name} {n}" for name, n in lost.items()) + ")")

    def publish_status(self) -> None:
        """Publish the recording status on ``/diagnostics`` (messages per topic so far, and
        the messages lost: level WARN once any is); return freed heap to the system."""
        failed = self.check_bag()
        with self._lock:
            closed = self._closed
            files = self.bag.file_count
        committed = self.bag.summary().message_count
        counts = {t.name: t.count for t in self._topics.values()}
        lost = self.lost
        if lost:
            self.bag.set_custom_data(LOST_KEY, _lost_value(lost))
        total = sum(counts.values())
        state = "failed" if failed else "closed" if closed else "recording"
        message = (f"{state}: {total} messages in {files} file{'s' if files != 1 else ''} of "
                   f"{self.bag.path}{self._lost_text()}")
        self._diag.publish(ERROR if failed else WARN if lost else OK,
                           f"{message}: {self.failure}" if failed else message,
                           {"bag": str(self.bag.path), "files": str(files),
                            "committed": str(committed), "max_loss": f"{self.bag.max_loss:g}",
                            "lost": str(sum(lost.values())), **counts,
                            **{f"{t.name} lost": str(t.lost) for t in self._topics.values()}})
        release_free_heap()

    # -- closing ----------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(t.count for t in self._topics.values())

    def close_bag(self) -> bags.BagSummary:
        """Stop recording, complete the bag (last file, ``metadata.yaml``); idempotent.

        After a failure (:attr:`failure`) the bag is closed as the writer left it: readable,
        its metadata counting what its files hold.

        Returns
        -------
        viscobeam_ros.io.rosbag2.writer.BagSummary
        """
        self.check_bag()
        lost = self.lost
        if lost and not self._closed:
            self.bag.set_custom_data(LOST_KEY, _lost_value(lost))
        with self._lock:
            first = not self._closed
            if first:
                self._closed = True
                try:
                    self.summary = self.bag.close()
                except bags.BagWriteError as exc:  # completing the last file failed
                    self._stop_on(exc)
                    self.summary = exc.summary
                counts = ", ".join(f"{name} {n}" for name, n in
                                   self.summary.topic_counts.items()) or "no messages"
                files = len(self.summary.files)
                self.get_logger().info(
                    f"closed {self.bag.path}{' after the failure' if self.failure else ''}: "
                    f"{self.summary.message_count} messages in {files} "
                    f"file{'s' if files != 1 else ''} ({counts})")
                silent = [t.name for t in self._topics.values() if t.count == 0]
                if silent and self.failure is None:
                    self.get_logger().warn(f"no message recorded on {', '.join(silent)}")
                if lost:
                    self.get_logger().warn(
                        f"{self._lost_text()[2:]}: they are not in the bag (its metadata "
                        f"custom_data {LOST_KEY} says so too); see docs/recording.md, "
                        f"\"Lost messages and lossless recording\"")
        if first and self.context.ok():
            self.publish_status()  # the final state: closed, or failed (ERROR)
        return self.summary

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        if hasattr(self, "bag"):
            self.close_bag()
        super().destroy_node()


def _lost_value(lost: dict[str, int]) -> str:
    """The bag's ``custom_data`` value of :data:`LOST_KEY`: ``"/a 3, /b 1"``."""
    return ", ".join(f"{name} {n}" for name, n in lost.items())


def _load_trim():
    """glibc's ``malloc_trim`` (``None`` elsewhere, e.g. musl)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


_MALLOC_TRIM = _load_trim()


def release_free_heap() -> None:
    """Give the free pages of every malloc arena back to the system (glibc ``malloc_trim``).

    The recorder frees everything it takes (a message's bytes, a committed chunk), but the
    allocator keeps freed pages inside its arenas: without this the resident set keeps the
    high-water mark of every burst (a flood) and of the arenas' fragmentation
    (docs/recording.md, "Memory").  0.2 ms after a burst (measured), once per status
    period.
    """
    if _MALLOC_TRIM is not None:
        _MALLOC_TRIM(0)


def _message_class(msgtype: str):
    """The Python class of ``pkg/msg/Type`` (from the installed message package).

    Raises
    ------
    RecorderError
        If the package or type is not installed.
    """
    return message_class(msgtype, RecorderError)
