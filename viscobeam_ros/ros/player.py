"""Replaying a bag onto the ROS graph (``viscobeam play``): original timing, QoS and ``/clock``.

:class:`BagPlayer` publishes the serialized messages of a
:class:`~viscobeam_ros.io.playback.Playback` from one node, each topic with the QoS
:func:`~viscobeam_ros.io.playback.playback_qos` adapts from the recording, at its bag time
scaled by ``rate``; with ``clock`` it publishes ``/clock`` with the bag time of each message
just before it.  :func:`play` is the process around it (rclpy, signals).  docs/recording.md,
"Replaying a bag".
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from ..io import topics
from ..io.playback import Playback, PlaybackQos, release_offset_ns
from ..io.tables import RunLogError
from .messages import message_class

NODE_NAME = "viscobeam_player"
#: Sleeps longer than this (s) wait on the stop event, so a signal ends them at once.
LONG_SLEEP = 0.02
_NS = 1_000_000_000


class PlayerError(ValueError):
    """The bag or an option cannot be played (one line naming it)."""


def qos_profile(qos: PlaybackQos) -> QoSProfile:
    """The rclpy profile of a :class:`~viscobeam_ros.io.playback.PlaybackQos`."""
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


@dataclass
class PlayStats:
    """What a replay published."""

    messages: int = 0
    passes: int = 0
    clock: int = 0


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

    def __init__(self, playback: Playback, node: Node, clock: bool = False) -> None:
        self.playback = playback
        self.node = node
        self.publishers = {}
        for topic in playback.topics.values():
            self.publishers[topic.name] = node.create_publisher(
                message_class(topic.msgtype, PlayerError), topic.name,
                qos_profile(topic.qos))
        self.clock = node.create_publisher(Clock, topics.CLOCK, QoSProfile(depth=1)) \
            if clock else None
        self._clock_msg = Clock()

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
         say: Callable[[str], None] = print) -> PlayStats:
    """Replay the bag at ``path`` until it ends (or, with ``loop``, until SIGINT/SIGTERM).

    Runs its own node ``viscobeam_player`` in the environment's ROS domain; SIGINT and
    SIGTERM end the replay cleanly.  ``delay`` wall seconds pass between creating the
    publishers and the first message (discovery), as ``ros2 bag play --delay``.

    Raises
    ------
    PlayerError
        For a bag that cannot be read, a topic it does not have, a type that is not
        installed, or a start offset beyond its end.
    """
    stop = threading.Event()

    def _handler(signum, frame):
        stop.set()

    exclude = [topics.CLOCK] if clock else []
    try:
        playback = Playback(path, topic_names, exclude)
    except RunLogError as exc:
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
            player = BagPlayer(playback, node, clock)
            for topic in playback.topics.values():
                q = topic.qos
                say(f"{topic.name} ({topic.msgtype}, {topic.count} messages): {q.reliability}, "
                    f"{q.durability}, depth {q.depth}" + (f" ({q.note})" if q.note else ""))
            if clock:
                say(f"{topics.CLOCK}: the bag time of every message"
                    + (" (the bag's own /clock is not replayed)"
                       if topics.CLOCK in _all_topics(path) else ""))
            stop.wait(delay)
            return player.play(stop, rate, start_offset, loop)
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def _all_topics(path) -> set[str]:
    with Playback(path) as everything:
        return set(everything.topics)
