"""ROS 2 node ``recorder``: topics of the ROS graph into a rosbag2 bag (``rosbags``, no rosbag2).

``ros2 run viscobeam_ros recorder [-o BAG] [TOPIC ...]`` records the topics of
:data:`~viscobeam_ros.io.topics.RECORDED` (or those given) with their types, type hashes and
offered QoS into a bag written by :class:`~viscobeam_ros.io.bags.BagWriter`, adapting its QoS
as ``ros2 bag record`` does.  Behaviour, stamps, splitting and parameters: docs/recording.md.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rosbags.typesys import Stores, get_typestore

from ..io import bags, topics
from .composition import RECORDER_NODE
from .diagnostics import OK, QOS_OVERRIDE_PREFIX, QOS_OVERRIDES, Diagnostics
from .messages import message_class
from .process import (EXIT_BAD_PARAMETER, EXIT_FAILURE, EXIT_OK, StartupError,
                      plain_arguments, run_node)

NODE_NAME = RECORDER_NODE
#: Period of the graph poll that finds the types of topics given without one, s (steady).
DISCOVERY_PERIOD = 0.1
#: Topic of the recording status (``diagnostic_msgs/DiagnosticArray``) and its period (s,
#: steady clock; also published when a topic's first message is written).
TOPIC_STATUS = topics.DIAGNOSTICS
STATUS_PERIOD = 1.0
#: Default history depth of the subscriptions (1 s of a 1 kHz topic between two takes).
DEFAULT_QOS_DEPTH = 1000
#: Largest accepted ``qos_depth``.
MAX_QOS_DEPTH = 1_000_000
#: Pause of main()'s loop after a take with receive-time stamps, s: a 1 kHz topic then
#: gathers ~10 messages per wake-up of the executor (far below ``qos_depth``).
BATCH_PERIOD = 0.01
#: Most messages taken from one subscription in one drain (see ``_on_message``).
DRAIN_LIMIT = 1000
#: Poll period of main()'s spin loop: the latency of a signal, s.
SPIN_POLL = 0.05
_NS = 1_000_000_000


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


def _descriptor(description: str, **kwargs: Any) -> ParameterDescriptor:
    return ParameterDescriptor(description=description, read_only=True, **kwargs)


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
    """The subscription QoS ``ros2 bag record`` would request from publishers ``endpoints``."""
    profiles = [info.qos_profile for info in endpoints]
    reliable = all(p.reliability == ReliabilityPolicy.RELIABLE for p in profiles)
    transient = bool(profiles) and all(p.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                       for p in profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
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
    RecorderError
        For a bad parameter, an unknown message type or an output path that exists (nothing
        is created then).

    Attributes
    ----------
    bag : viscobeam_ros.io.bags.BagWriter
        The bag being written (closed by :meth:`close_bag` and :meth:`destroy_node`).
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        values = self._declare_parameters()
        self._depth = values["qos_depth"]
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._lock = threading.Lock()
        self._closed = False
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
        try:
            self.bag = bags.BagWriter(
                values["output"], values["storage"], values["max_bag_size"],
                values["max_bag_duration"], self._typestore,
                custom_data={"recorder": "viscobeam_ros recorder (rosbags)",
                             "timestamps": "simulation time (/clock) when taken"
                             if self._sim_time else "DDS receive time (system clock)"})
        except bags.BagExistsError as exc:
            raise RecorderError(f"output {exc}") from None
        except (OSError, ValueError) as exc:
            raise RecorderError(f"output {values['output']}: {exc}") from None
        for topic in self._topics.values():
            if topic.msgtype is not None:
                self._subscribe(topic, self.get_publishers_info_by_topic(topic.name))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery = self.create_timer(DISCOVERY_PERIOD, self._discover, clock=steady)
        self._diag = Diagnostics(self, "recording", "viscobeam_ros recorder")
        self._status_timer = self.create_timer(STATUS_PERIOD, self.publish_status, clock=steady)
        self._discover()
        self.get_logger().info(
            f"recording {len(self._topics)} topics into {self.bag.path} "
            f"({self.bag.storage}{self._split_text(values)}; stamps: "
            f"{'simulation time' if self._sim_time else 'receive time'})")

    # -- parameters -------------------------------------------------------------------------
    def _declare_parameters(self) -> dict[str, Any]:
        d = self.declare_parameter
        output = d("output", "", _descriptor(
            "bag directory to create (must not exist); empty: viscobeam_<date>-<time>")).value
        names = d("topics", list(topics.RECORDED), _descriptor(
            "topics to record (relative names resolve in the node's namespace)")).value
        types = d("types", Parameter.Type.STRING_ARRAY, _descriptor(
            "TOPIC=pkg/msg/Type entries: subscribe at once with this type instead of "
            "waiting for the graph to show the topic")).value
        storage = d("storage", "mcap", _descriptor(
            "storage plugin: mcap or sqlite3", additional_constraints="one of mcap, sqlite3"
        )).value
        max_size = d("max_bag_size", 0, _descriptor(
            "split: start a new file before one would exceed this many bytes of messages; "
            "0: no limit", integer_range=[IntegerRange(from_value=0, to_value=2 ** 62,
                                                       step=1)])).value
        max_duration = d("max_bag_duration", 0.0, _descriptor(
            "split: start a new file after this many seconds of messages; 0: no limit",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e9,
                                                     step=0.0)])).value
        depth = d("qos_depth", DEFAULT_QOS_DEPTH, _descriptor(
            "history depth of each subscription", integer_range=[
                IntegerRange(from_value=1, to_value=MAX_QOS_DEPTH, step=1)])).value
        if storage not in bags.STORAGES:
            raise RecorderError(f"parameter storage: {storage!r} is not one of "
                                f"{', '.join(bags.STORAGES)}")
        if 0 < max_size < bags.MIN_SPLIT_SIZE:
            raise RecorderError(f"parameter max_bag_size: {max_size} bytes is below the "
                                f"minimum {bags.MIN_SPLIT_SIZE} (0: no limit)")
        if not list(names or []) and not types:
            raise RecorderError("parameter topics: no topic to record")
        return {"output": output or default_output(), "topics": list(names or []),
                "types": parse_types(types or []), "storage": storage,
                "max_bag_size": int(max_size), "max_bag_duration": float(max_duration),
                "qos_depth": int(depth)}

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
                if topic.reliable:
                    self._adapt(topic)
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
            self._subscribe(topic, endpoints)

    def _overridden(self, topic: _Recorded) -> list:
        """The QoS policies of ``topic``'s subscription given as ``qos_overrides`` parameters."""
        given = getattr(self, "_parameter_overrides", {})
        prefix = f"{QOS_OVERRIDE_PREFIX}{topic.name}.subscription."
        return [kind for kind in QOS_OVERRIDES.policy_kinds
                if f"{prefix}{kind.name.lower()}" in given]

    def _adapt(self, topic: _Recorded) -> None:
        """Re-subscribe best effort if a best-effort publisher of ``topic`` has appeared
        (unless its reliability is given as a QoS override)."""
        if any(kind.name == "RELIABILITY" for kind in self._overridden(topic)):
            return
        endpoints = self.get_publishers_info_by_topic(topic.name)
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
        topic.subscription = self.create_subscription(
            msg_class, topic.name, lambda data, info, t=topic: self._on_message(t, data, info),
            qos, raw=True, qos_overriding_options=options)
        topic.reliable = topic.subscription.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        self._subscribed.append(topic)
        self.get_logger().info(f"subscribed to {topic.name} ({topic.msgtype}, "
                               f"{qos.reliability.name.lower()}, depth {qos.depth})")

    def _on_message(self, topic: _Recorded, data: bytes, info: dict) -> None:
        """Write the message the executor took, then every message already waiting."""
        self._write(topic, data, info)
        self.drain()

    def drain(self) -> int:
        """Take and write every message waiting in the subscriptions; return how many.

        One executor wake-up then writes many messages (the executor's own cost per message
        is several times that of taking it); main() also calls it once more after a signal,
        before the bag is closed.
        """
        written = 0
        for topic in self._subscribed:
            sub = topic.subscription
            for _ in range(DRAIN_LIMIT):
                try:
                    with sub.handle:
                        taken = sub.handle.take_message(sub.msg_type, True)
                except Exception:  # destroyed, or an rclpy without this interface
                    taken = None
                if taken is None:
                    break
                self._write(topic, taken[0], taken[1])
                written += 1
        return written

    def _write(self, topic: _Recorded, data: bytes, info: dict) -> None:
        if self._sim_time:
            stamp = self.get_clock().now().nanoseconds
        else:
            stamp = info.get("received_timestamp") or time.time_ns()
        if stamp <= topic.last_ns:
            stamp = topic.last_ns + 1
        topic.last_ns = stamp
        with self._lock:
            if self._closed:
                return
            if topic.topic_id is None:
                topic.topic_id = self.bag.add_topic(
                    topic.name, topic.msgtype,
                    offered_qos(self.get_publishers_info_by_topic(topic.name)))
            # publish_time: the publisher's source timestamp, as rosbag2 records it
            self.bag.write(topic.topic_id, stamp, data, info.get("source_timestamp") or None)
        topic.count += 1
        if topic.count == 1:  # tell at once that this topic is being recorded
            self.publish_status()

    @property
    def batch_period(self) -> float:
        """Seconds main() pauses after a take, so that one wake-up takes many messages.

        :data:`BATCH_PERIOD` with receive-time stamps (DDS stamps each message on arrival, so
        the pause does not move them); 0 with ``use_sim_time`` (a message is stamped with the
        simulation time at which it is taken).
        """
        return 0.0 if self._sim_time else BATCH_PERIOD

    def publish_status(self) -> None:
        """Publish the recording status on ``/diagnostics`` (messages per topic so far)."""
        with self._lock:
            closed = self._closed
            files = self.bag.file_count
        counts = {t.name: t.count for t in self._topics.values()}
        total = sum(counts.values())
        self._diag.publish(
            OK, f"{'closed' if closed else 'recording'}: {total} messages in {files} "
                f"file{'s' if files != 1 else ''} of {self.bag.path}",
            {"bag": str(self.bag.path), "files": str(files), **counts})

    # -- closing ----------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(t.count for t in self._topics.values())

    def close_bag(self) -> bags.BagSummary:
        """Stop recording, complete the bag (last file, ``metadata.yaml``); idempotent.

        Returns
        -------
        viscobeam_ros.io.bags.BagSummary
        """
        with self._lock:
            if not self._closed:
                self._closed = True
                self.summary = self.bag.close()
                counts = ", ".join(f"{name} {n}" for name, n in
                                   self.summary.topic_counts.items()) or "no messages"
                files = len(self.summary.files)
                self.get_logger().info(
                    f"closed {self.bag.path}: {self.summary.message_count} messages in "
                    f"{files} file{'s' if files != 1 else ''} ({counts})")
                silent = [t.name for t in self._topics.values() if t.count == 0]
                if silent:
                    self.get_logger().warn(f"no message recorded on {', '.join(silent)}")
        return self.summary

    def destroy_node(self) -> None:
        """Close the bag, then destroy the node."""
        if hasattr(self, "bag"):
            self.close_bag()
        super().destroy_node()


def _message_class(msgtype: str):
    """The Python class of ``pkg/msg/Type`` (from the installed message package).

    Raises
    ------
    RecorderError
        If the package or type is not installed.
    """
    return message_class(msgtype, RecorderError)


# -- command line ---------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=NODE_NAME, allow_abbrev=False,
        description="Record topics into a rosbag2 bag (MCAP by default). Stop with Ctrl-C "
                    "or SIGTERM: the bag is completed. ROS arguments follow --ros-args.")
    parser.add_argument("topics", nargs="*", metavar="TOPIC",
                        help="topics to record (default: " + ", ".join(topics.RECORDED)
                             + ")")
    parser.add_argument("-o", "--output", metavar="BAG",
                        help="bag directory to create; it must not exist (default "
                             "viscobeam_<date>-<time>)")
    parser.add_argument("-s", "--storage", choices=tuple(bags.STORAGES),
                        help="storage plugin (default mcap)")
    parser.add_argument("--type", metavar="TOPIC=TYPE", action="append", dest="types",
                        help="record TOPIC as pkg/msg/Type from the start instead of waiting "
                             "for the graph to show it (repeatable; the topic is added to "
                             "the list)")
    parser.add_argument("--max-bag-size", metavar="BYTES", type=int,
                        help="split: a new file before one exceeds BYTES of messages")
    parser.add_argument("--max-bag-duration", metavar="SECONDS", type=float,
                        help="split: a new file after SECONDS of messages")
    parser.add_argument("--qos-depth", metavar="N", type=int,
                        help=f"history depth of the subscriptions (default "
                             f"{DEFAULT_QOS_DEPTH})")
    return parser


def _overrides(args: argparse.Namespace) -> list[Parameter]:
    """Parameters set by the command-line options that were given."""
    params = []
    if args.topics:
        params.append(Parameter("topics", Parameter.Type.STRING_ARRAY, list(args.topics)))
    if args.types:
        params.append(Parameter("types", Parameter.Type.STRING_ARRAY, list(args.types)))
    for name, kind in (("output", Parameter.Type.STRING), ("storage", Parameter.Type.STRING),
                       ("max_bag_size", Parameter.Type.INTEGER),
                       ("max_bag_duration", Parameter.Type.DOUBLE),
                       ("qos_depth", Parameter.Type.INTEGER)):
        value = getattr(args, name)
        if value is not None:
            params.append(Parameter(name, kind, value))
    return params


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run viscobeam_ros recorder``; returns the exit status.

    0 after SIGINT/SIGTERM (bag complete), :data:`EXIT_BAD_PARAMETER` after one line on stderr
    for a bad option, parameter or an existing output path, :data:`EXIT_FAILURE` if recording
    failed (the bag is closed all the same).
    """
    argv = list(sys.argv if args is None else args)
    try:
        options = _parser().parse_args(plain_arguments(argv))
    except StartupError as exc:  # e.g. a params file that does not parse
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    except SystemExit as exc:  # --help, or a bad option (argparse printed it)
        return EXIT_OK if exc.code in (0, None) else EXIT_BAD_PARAMETER

    def spin_step(executor, node, stop):
        taken = node.message_count
        executor.spin_once(timeout_sec=SPIN_POLL)
        if node.batch_period and node.message_count != taken:
            stop.wait(node.batch_period)  # let messages gather; the next take drains them

    return run_node(argv, NODE_NAME,
                    lambda: RecorderNode(parameter_overrides=_overrides(options)),
                    errors=(RecorderError, ValueError), spin_step=spin_step,
                    finish=_close, catch_failures=True)


def _close(node: "RecorderNode") -> int:
    """Take the last messages and close the bag, whatever happened before; exit status."""
    status = EXIT_OK
    for what, step in (("taking the last messages", node.drain),
                       ("closing the bag", node.close_bag)):
        try:
            step()
        except Exception as exc:  # noqa: BLE001 - the bag must still be closed
            print(f"{NODE_NAME}: error: {what} failed: {type(exc).__name__}: {exc}",
                  file=sys.stderr)
            status = EXIT_FAILURE
    return status


if __name__ == "__main__":
    sys.exit(main())
