"""Replaying a bag onto the ROS graph (``viscobeam play``): original timing, QoS and ``/clock``.

:class:`BagPlayer` publishes the serialized messages of a
:class:`~viscobeam_ros.io.rosbag2.playback.Playback` from one node, each topic with the QoS
:func:`~viscobeam_ros.io.rosbag2.playback.playback_qos` adapts from the recording (as ``ros2 bag
play`` does) or the one an overrides file gives it (:func:`load_qos_overrides`, the schema of
``ros2 bag play --qos-profile-overrides-path``), at its bag time scaled by ``rate``; with
``clock`` it publishes ``/clock`` with the bag time of each message just before it.
:func:`play` is the process around it (rclpy, signals): it starts once the subscriptions on
the graph are matched and, at the end, waits until reliable readers acknowledged every
message.  docs/recording.md, "Replaying a bag".
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import difflib
from pathlib import Path
from typing import Any, Mapping

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSCompatibility,
                       QoSProfile, ReliabilityPolicy, qos_check_compatible)
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from ..errors import BagError, ConfigError
from ..io import topics
from ..io.config import read_yaml_text
from ..io.files import error_text
from ..io.rosbag2.playback import DEFAULT_DEPTH, Playback, PlaybackQos, release_offset_ns
from .messages import message_class

NODE_NAME = "viscobeam_player"
#: Sleeps longer than this (s) wait on the stop event, so a signal ends them at once.
LONG_SLEEP = 0.02
#: Before the first message: another node must be on the graph, and the graph's
#: subscriptions of the played topics matched, both unchanged for this long (wall s), at
#: most :data:`READERS_LIMIT` s in all unless a number of subscriptions is asked for; polled
#: every :data:`READERS_POLL` s.  Another local process is seen 0.06-0.1 s after start, but
#: at a load of 6 on 2 cores often 1-3 s (docs/benchmarks.md, "Replay delivery").
READERS_SETTLE = 1.0
READERS_LIMIT = 10.0
READERS_POLL = 0.01
#: After the last message: how long reliable readers get to acknowledge everything, wall s.
ACK_LIMIT = 5.0
#: Policies of an overrides file (``ros2 bag play --qos-profile-overrides-path``): the enum
#: ones by their short keys, the durations as ``{sec, nsec}``.
_ENUM_POLICIES = {"history": HistoryPolicy, "reliability": ReliabilityPolicy,
                  "durability": DurabilityPolicy, "liveliness": LivelinessPolicy}
_DURATION_POLICIES = ("deadline", "lifespan", "liveliness_lease_duration")
_POLICIES = (*_ENUM_POLICIES, "depth", *_DURATION_POLICIES, "avoid_ros_namespace_conventions")
#: Short keys a publisher cannot offer.
_NOT_OFFERABLE = ("unknown", "best_available")
_NS = 1_000_000_000


class PlayerError(ValueError):
    """The bag or an option cannot be played (one line naming it)."""


def qos_profile(qos: PlaybackQos) -> QoSProfile:
    """The rclpy profile of a :class:`~viscobeam_ros.io.rosbag2.playback.PlaybackQos`."""
    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=qos.depth,
                         reliability=ReliabilityPolicy[qos.reliability.upper()],
                         durability=DurabilityPolicy[qos.durability.upper()])
    if qos.liveliness.upper() in LivelinessPolicy.__members__:
        profile.liveliness = LivelinessPolicy[qos.liveliness.upper()]
    for name, ns in (("deadline", qos.deadline_ns), ("lifespan", qos.lifespan_ns),
                     ("liveliness_lease_duration", qos.lease_ns)):
        if ns is not None:
            setattr(profile, name, Duration(nanoseconds=ns))
    return profile


def load_qos_overrides(path: str | Path) -> dict[str, QoSProfile]:
    """The QoS profiles of an overrides file, by topic (``ros2 bag play
    --qos-profile-overrides-path`` schema).

    The file maps topic names to policies: ``history`` (``keep_last``, ``keep_all``),
    ``depth``, ``reliability``, ``durability``, ``liveliness`` (short keys as ``ros2 topic``
    takes them), ``deadline``, ``lifespan``, ``liveliness_lease_duration`` (``{sec, nsec}``)
    and ``avoid_ros_namespace_conventions``.  As in rosbag2 a topic's entry replaces its
    recorded profile; a policy it does not give is rosbag2's default (keep last
    :data:`~viscobeam_ros.io.rosbag2.playback.DEFAULT_DEPTH`, reliable, volatile, no deadline,
    lifespan or lease).

    Raises
    ------
    PlayerError
        For a file that cannot be read or parsed, or an entry, policy or value it cannot be
        (one line naming the file, the topic and the policy).
    """
    path = Path(path)
    try:
        data = read_yaml_text(path.read_text(encoding="utf-8"), str(path))
    except OSError as exc:
        raise PlayerError(f"cannot read QoS overrides {path}: {error_text(exc)}") from None
    except ConfigError as exc:
        raise PlayerError(str(exc)) from None
    if not isinstance(data, Mapping):
        raise PlayerError(f"QoS overrides {path}: expected a mapping of topic names to "
                          f"policies, got {type(data).__name__}")
    return {"/" + str(topic).lstrip("/"): _override_profile(policies, f"{path}: {topic}")
            for topic, policies in data.items()}


def _override_profile(policies: Any, where: str) -> QoSProfile:
    """One topic's profile of an overrides file (``where`` names it in errors)."""
    if not isinstance(policies, Mapping):
        raise PlayerError(f"QoS overrides {where}: expected a mapping of policies, got "
                          f"{policies!r}")
    values = {"depth": DEFAULT_DEPTH}
    for name, value in policies.items():
        if name not in _POLICIES:
            close = difflib.get_close_matches(str(name), _POLICIES, n=1)
            raise PlayerError(f"QoS overrides {where}: unknown policy {name!r}"
                              + (f" (did you mean {close[0]}?)" if close else "")
                              + f"; known: {', '.join(_POLICIES)}")
        values[name] = _policy_value(name, value, f"{where}.{name}")
    if values.get("history", HistoryPolicy.KEEP_LAST) == HistoryPolicy.KEEP_LAST \
            and values["depth"] < 1:
        raise PlayerError(f"QoS overrides {where}: keep_last needs a depth >= 1")
    return QoSProfile(**values)


def _policy_value(name: str, value: Any, where: str) -> Any:
    """The rclpy value of policy ``name`` given as ``value`` in an overrides file."""
    if name in _ENUM_POLICIES:
        policy = _ENUM_POLICIES[name]
        keys = [k for k in policy.short_keys() if k not in _NOT_OFFERABLE]
        if not isinstance(value, str) or value not in keys:
            raise PlayerError(f"QoS overrides {where} = {value!r}: allowed {', '.join(keys)}")
        return policy.get_from_short_key(value)
    if name == "depth":
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise PlayerError(f"QoS overrides {where} = {value!r}: allowed an integer >= 0")
        return value
    if name == "avoid_ros_namespace_conventions":
        if not isinstance(value, bool):
            raise PlayerError(f"QoS overrides {where} = {value!r}: allowed true, false")
        return value
    parts = value if isinstance(value, Mapping) else {}
    sec, nsec = parts.get("sec"), parts.get("nsec")
    if set(parts) != {"sec", "nsec"} or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (sec, nsec)):
        raise PlayerError(f"QoS overrides {where} = {value!r}: allowed {{sec: S, nsec: N}} "
                          f"with integers >= 0 (both given)")
    return Duration(seconds=sec, nanoseconds=nsec)


def describe_qos(profile: QoSProfile) -> str:
    """``reliable, volatile, depth 10`` (``keep all`` instead of a depth)."""
    history = "keep all" if profile.history == HistoryPolicy.KEEP_ALL \
        else f"depth {profile.depth}"
    return f"{profile.reliability.name.lower()}, {profile.durability.name.lower()}, {history}"


@dataclass
class PlayStats:
    """What a replay published, and how its start and end went.

    Attributes
    ----------
    messages, passes, clock : int
        Messages published, full passes, ``/clock`` messages.
    matched : int
        Subscriptions matched when the first message went out (all publishers).
    unacknowledged : list of str
        Reliable topics whose readers had not acknowledged every message within
        :data:`ACK_LIMIT` s of the end.
    """

    messages: int = 0
    passes: int = 0
    clock: int = 0
    matched: int = 0
    unacknowledged: list = field(default_factory=list)


class BagPlayer:
    """Publishers for the topics of ``playback`` on ``node``, and the replay loop.

    Parameters
    ----------
    playback : Playback
        The open bag (its topics were chosen when it was opened).
    node : rclpy.node.Node
        The node that publishes.
    clock : bool
        Also publish ``/clock`` with the bag time of every message, just before it.

    Raises
    ------
    PlayerError
        If a topic's message type is not installed.
    """

    def __init__(self, playback: Playback, node: Node, clock: bool = False,
                 overrides: Mapping[str, QoSProfile] | None = None) -> None:
        self.playback = playback
        self.node = node
        self.publishers = {}
        self.profiles: dict[str, QoSProfile] = {}
        overrides = overrides or {}
        for topic in playback.topics.values():
            profile = overrides.get(topic.name) or qos_profile(topic.qos)
            msg_type = message_class(topic.msgtype, PlayerError)
            try:
                publisher = node.create_publisher(msg_type, topic.name, profile)
            except Exception as exc:  # noqa: BLE001 - rmw refuses the profile: one line
                raise PlayerError(f"{topic.name}: cannot publish with {describe_qos(profile)}"
                                  f": {error_text(exc)}") from None
            self.publishers[topic.name] = publisher
            self.profiles[topic.name] = profile
        self.clock = node.create_publisher(Clock, topics.CLOCK, QoSProfile(depth=1)) \
            if clock else None
        self._clock_msg = Clock()

    def _all_publishers(self) -> list:
        return list(self.publishers.values()) + ([self.clock] if self.clock else [])

    def others(self) -> int:
        """Nodes on the graph besides the player's."""
        me = (self.node.get_name(), self.node.get_namespace())
        return sum(1 for entry in self.node.get_node_names_and_namespaces()
                   if tuple(entry) != me)

    def readers(self) -> tuple[tuple[int, int], ...]:
        """Per publisher: compatible subscriptions the graph shows, and those it matched.

        Compatibility is judged on the offer as the graph shows it (rclpy's own profile
        spells an infinite deadline 0, the graph's the maximum: they would not compare);
        until the graph shows the offer every subscription counts.
        """
        me = (self.node.get_name(), self.node.get_namespace())
        counts = []
        for pub in self._all_publishers():
            offered = [i.qos_profile for i in
                       self.node.get_publishers_info_by_topic(pub.topic_name)
                       if (i.node_name, i.node_namespace) == me]
            shown = sum(1 for info in self.node.get_subscriptions_info_by_topic(pub.topic_name)
                        if not offered or qos_check_compatible(offered[0], info.qos_profile)[0]
                        != QoSCompatibility.ERROR)
            counts.append((shown, pub.get_subscription_count()))
        return tuple(counts)

    def wait_for_readers(self, stop: threading.Event, at_least: int = 0,
                         settle: float = READERS_SETTLE,
                         limit: float = READERS_LIMIT) -> tuple[int, bool]:
        """Wait (wall time) until another node is on the graph, every subscription the graph
        shows on a played topic is matched, at least ``at_least`` in all, and that picture
        has not changed for ``settle`` s, so that a subscriber already running gets the
        first message; at most ``limit`` s (with ``at_least`` 0), or until ``stop``.  (A
        graph without another node cannot tell a subscriber not yet discovered from none.)

        Returns
        -------
        matched : int
            Subscriptions matched (all publishers).
        settled : bool
            ``False`` if ``limit`` (or ``stop``) ended the wait first.
        """
        start = time.monotonic()
        last, since = None, start
        while True:
            others, counts = self.others(), self.readers()
            now = time.monotonic()
            if (others, counts) != last:
                last, since = (others, counts), now
            total = sum(m for _, m in counts)
            complete = others and all(matched >= shown for shown, matched in counts)
            if complete and total >= at_least and now - since >= settle:
                return total, True
            if (not at_least and now - start >= limit) or stop.wait(READERS_POLL):
                return total, False

    def wait_for_acks(self, limit: float = ACK_LIMIT) -> list[str]:
        """Wait up to ``limit`` s in all until the readers of every reliable publisher
        acknowledged everything; the topics still unacknowledged then."""
        end = time.monotonic() + limit
        missing = []
        for pub in self._all_publishers():
            if pub.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                continue
            left = max(0.0, end - time.monotonic())
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * _NS))):
                missing.append(pub.topic_name)
        return missing

    def play(self, stop: threading.Event, rate: float = 1.0, start_offset: float = 0.0,
             loop: bool = False, stats: PlayStats | None = None) -> PlayStats:
        """Publish the bag from ``start_offset`` s after its start, ``rate`` times real time.

        Message ``k`` of a pass goes out at ``pass start + (t_k - t_0) / rate`` on the
        monotonic clock (``t_0 = bag start + start_offset``), late messages at once, so the
        timing never drifts; with ``loop`` the passes repeat until ``stop`` is set.
        """
        stats = stats or PlayStats()
        origin = self.playback.start_ns + int(round(start_offset * _NS))
        while not stop.is_set():
            wall0 = time.monotonic_ns()
            for topic, stamp, data in self.playback.messages(origin):
                if not self._wait(stop, wall0 + release_offset_ns(stamp, origin, rate)):
                    return stats
                if self.clock is not None:
                    self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(stamp,
                                                                                      _NS)
                    self.clock.publish(self._clock_msg)
                    stats.clock += 1
                self.publishers[topic].publish(data)
                stats.messages += 1
            stats.passes += 1
            if not loop:
                break
        return stats

    @staticmethod
    def _wait(stop: threading.Event, release_ns: int) -> bool:
        """Sleep until ``release_ns`` (monotonic); ``False`` if ``stop`` was set meanwhile."""
        while True:
            remaining = (release_ns - time.monotonic_ns()) / _NS
            if stop.is_set():
                return False
            if remaining <= 0:
                return True
            if remaining > LONG_SLEEP:
                stop.wait(remaining - LONG_SLEEP / 2)
            else:
                time.sleep(remaining)


def play(path, rate: float = 1.0, clock: bool = False, loop: bool = False,
         topic_names: Sequence[str] = (), start_offset: float = 0.0, delay: float = 0.0,
         say: Callable[[str], None] = print,
         qos_overrides: str | Path | None = None, wait_for_readers: int = 0) -> PlayStats:
    """Replay the bag at ``path`` until it ends (or, with ``loop``, until SIGINT/SIGTERM).

    Runs its own node ``viscobeam_player`` in the environment's ROS domain; SIGINT and
    SIGTERM end the replay cleanly.  Each topic is offered its recorded QoS, or the profile
    the ``qos_overrides`` file gives it (:func:`load_qos_overrides`).  The first message
    goes out once another node is on the graph and the subscriptions the graph shows are
    matched, at least ``wait_for_readers`` of them (:meth:`BagPlayer.wait_for_readers`;
    at most :data:`READERS_LIMIT` s without ``wait_for_readers``), then ``delay`` more
    wall seconds (as ``ros2 bag play --delay``); a replay that ends by itself waits for
    reliable readers to acknowledge everything (:meth:`BagPlayer.wait_for_acks`).

    Raises
    ------
    PlayerError
        For a bag that cannot be read, a topic it does not have, a type that is not
        installed, a start offset beyond its end, or an overrides file it cannot use.
    """
    overrides = load_qos_overrides(qos_overrides) if qos_overrides is not None else {}
    stop = threading.Event()

    def _handler(signum, frame):
        stop.set()

    exclude = [topics.CLOCK] if clock else []
    try:
        playback = Playback(path, topic_names, exclude)
    except BagError as exc:
        raise PlayerError(str(exc)) from None
    with playback:
        if start_offset > playback.duration:
            raise PlayerError(f"start offset {start_offset:g} s is beyond the end of the bag "
                              f"({playback.duration:.6g} s)")
        if not playback.topics:
            raise PlayerError(f"bag {path} has nothing to play")
        previous = {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        context = rclpy.context.Context()
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(NODE_NAME, context=context)
        try:
            player = BagPlayer(playback, node, clock, overrides)
            for topic in playback.topics.values():
                source = f"override from {qos_overrides}" if topic.name in overrides else \
                    (topic.qos.note or "as recorded")
                say(f"{topic.name} ({topic.msgtype}, {topic.count} messages): "
                    f"{describe_qos(player.profiles[topic.name])} ({source})")
            for name in sorted(set(overrides) - set(playback.topics)):
                say(f"{name}: QoS override not used (the topic is not replayed)")
            if clock:
                say(f"{topics.CLOCK}: the bag time of every message"
                    + (" (the bag's own /clock is not replayed)"
                       if topics.CLOCK in _all_topics(path) else ""))
            if wait_for_readers:
                say(f"waiting for {wait_for_readers} subscription(s) of the played topics")
            matched, settled = player.wait_for_readers(stop, wait_for_readers)
            unsettled = "no other node on the graph" if not player.others() else \
                "discovery still changing"
            say(f"{matched} subscription(s) matched"
                + ("" if settled or stop.is_set() else
                   f" ({unsettled} after {READERS_LIMIT:g} s: starting anyway)"))
            stop.wait(delay)
            stats = player.play(stop, rate, start_offset, loop)
            stats.matched = matched
            if not stop.is_set():
                stats.unacknowledged = player.wait_for_acks()
                if stats.unacknowledged:
                    say(f"{', '.join(stats.unacknowledged)}: not every message acknowledged "
                        f"by its reliable readers within {ACK_LIMIT:g} s of the end")
            return stats
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def _all_topics(path) -> set[str]:
    with Playback(path) as everything:
        return set(everything.topics)
