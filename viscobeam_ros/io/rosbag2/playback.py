"""What a bag replay publishes, and when: topics, their QoS and the message schedule, ROS-free.

:func:`open_playback` reads a rosbag2 bag (directory, ``.mcap`` or ``.db3``, ours or any
``ros2 bag record`` bag of known message types) with ``rosbags``: each topic with its type and
the QoS to offer, adapted from the recorded ``offered_qos_profiles`` as ``ros2 bag play``
adapts them (:func:`playback_qos`).  :meth:`Playback.messages` yields the serialized messages
in bag-time order; :func:`release_offset_ns` places them on the wall clock.  The player node
is :mod:`viscobeam_ros.ros.player`; docs/recording.md, "Replaying a bag".
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Iterator, Sequence

from rosbags.typesys import Stores, get_typestore

from ...errors import BagError

if TYPE_CHECKING:
    from rosbags.interfaces import Connection, Qos, QosTime

#: History depth offered when the recording does not know it (a discovered publisher: 0),
#: rclcpp's default depth, as rosbag2's default profile has.
DEFAULT_DEPTH = 10
#: The durations rmw calls infinite (``RMW_DURATION_INFINITE``) and unset, ns.
INFINITE_NS = 9223372036 * 1_000_000_000 + 854775807
_NS = 1_000_000_000


@dataclass(frozen=True)
class PlaybackQos:
    """QoS a replayed topic is published with (policy names in lower case, durations ns;
    ``None``: the rmw default, i.e. infinite)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    depth: int = DEFAULT_DEPTH
    deadline_ns: int | None = None
    lifespan_ns: int | None = None
    liveliness: str = "system_default"
    lease_ns: int | None = None
    #: Why the recorded profiles were not used as they are ("" if they were).
    note: str = ""


@dataclass(frozen=True)
class PlaybackTopic:
    """One topic of the bag: name, ``pkg/msg/Type``, message count and the QoS to offer."""

    name: str
    msgtype: str
    count: int
    qos: PlaybackQos


def _duration(t: QosTime) -> int | None:
    ns = int(t.sec) * _NS + int(t.nsec)
    return None if ns in (0, INFINITE_NS) or ns >= INFINITE_NS else ns


def _name(policy: Enum) -> str:
    return policy.name.lower()


def playback_qos(offered: Sequence[Qos]) -> PlaybackQos:
    """The QoS to replay a topic with, from its recorded offers (``rosbags`` ``Qos`` values).

    As rosbag2's ``Rosbag2QoS::adapt_offer_to_recorded_offers``: if every recorded publisher
    offered the same reliability, durability, deadline, liveliness and lease duration (history
    and lifespan are local to a publisher), that profile, with keep-last history and the
    recorded depth (:data:`DEFAULT_DEPTH` where unknown); otherwise, and without a recorded
    profile, rosbag2's default (reliable, volatile), with a note saying why.
    """
    if not offered:
        return PlaybackQos(note="no QoS recorded: reliable, volatile")
    keys = {(_name(q.reliability), _name(q.durability), _duration(q.deadline),
             _name(q.liveliness), _duration(q.liveliness_lease_duration)) for q in offered}
    if len(keys) > 1:
        return PlaybackQos(note=f"{len(offered)} publishers offered different QoS: reliable, "
                                f"volatile")
    reliability, durability, deadline, liveliness, lease = keys.pop()
    first = offered[0]
    depth = max((int(q.depth) for q in offered), default=0) or DEFAULT_DEPTH
    return PlaybackQos(
        reliability if reliability in ("reliable", "best_effort") else "reliable",
        durability if durability in ("volatile", "transient_local") else "volatile",
        depth, deadline, _duration(first.lifespan), liveliness, lease)


def release_offset_ns(stamp_ns: int, origin_ns: int, rate: float) -> int:
    """Wall-clock time (ns after the start of a pass) at which the message stamped
    ``stamp_ns`` is published: ``(stamp - origin) / rate``."""
    return int(round((stamp_ns - origin_ns) / rate))


class Playback:
    """An open bag for replay (use as a context manager).

    Parameters
    ----------
    path : str or Path
        Bag directory, ``.mcap`` or ``.db3`` file.
    topics : sequence of str, optional
        Topics to replay (with or without the leading ``/``); default: all.
    exclude : sequence of str, optional
        Topics never replayed (the player excludes the bag's ``/clock`` when it publishes its
        own).

    Raises
    ------
    BagError
        If the path is not a readable bag or a named topic is not in it (the message lists
        the bag's topics).
    """

    def __init__(self, path: str | Path, topics: Sequence[str] = (),
                 exclude: Sequence[str] = ()) -> None:
        from rosbags.highlevel import AnyReader
        from rosbags.highlevel.anyreader import AnyReaderError
        from rosbags.rosbag2.errors import ReaderError
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"{self.path} does not exist")
        self._errors = (AnyReaderError, ReaderError, OSError, KeyError, ValueError)
        try:
            self._reader = AnyReader([self.path],
                                     default_typestore=get_typestore(Stores.ROS2_JAZZY))
            self._reader.open()
        except self._errors as exc:
            raise self._read_error(exc) from None
        by_topic: dict[str, list[Connection]] = {}
        for conn in self._reader.connections:
            by_topic.setdefault(conn.topic, []).append(conn)
        wanted = {("/" + t.lstrip("/")) for t in topics}
        missing = sorted(wanted - set(by_topic))
        if missing:
            self.close()
            raise BagError(f"bag {self.path} has no topic {', '.join(missing)} (it has "
                           f"{', '.join(sorted(by_topic)) or 'none'})")
        excluded = {("/" + t.lstrip("/")) for t in exclude}
        chosen = [name for name in by_topic if (not wanted or name in wanted)
                  and name not in excluded]
        self._connections = [c for name in chosen for c in by_topic[name]]
        self.topics = {}
        for name in chosen:
            conns = by_topic[name]
            offered = [q for c in conns for q in getattr(c.ext, "offered_qos_profiles", [])]
            self.topics[name] = PlaybackTopic(name, conns[0].msgtype,
                                              sum(c.msgcount for c in conns),
                                              playback_qos(offered))
        self.start_ns = int(self._reader.start_time)
        self.end_ns = int(self._reader.end_time)

    @property
    def duration(self) -> float:
        """Bag duration, s (first to last message of any topic)."""
        return max(0, self.end_ns - self.start_ns) / _NS

    def messages(self, start_ns: int | None = None) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, bag time ns, serialized message)`` in bag-time order from ``start_ns``.

        Raises
        ------
        BagError
            If the bag cannot be read further (a chunk fails its CRC, a file is cut): the
            message names ``viscobeam bag-recover``, which keeps every other chunk.
        """
        try:
            for conn, stamp, data in self._reader.messages(connections=self._connections,
                                                           start=start_ns):
                yield conn.topic, int(stamp), bytes(data)
        except self._errors as exc:
            raise self._read_error(exc) from None

    def _read_error(self, exc: Exception) -> BagError:
        """The error of a bag that cannot be read, with the repair that keeps what is
        intact."""
        return BagError(f"cannot read bag {self.path}: {exc} ('viscobeam bag-recover "
                        f"{self.path}' keeps every intact message of a cut or corrupted "
                        f"bag)")

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> "Playback":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
