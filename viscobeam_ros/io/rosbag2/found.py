"""What a read of a storage file found (its topics and the span of its messages) and the
report of one recovered file; shared by the MCAP scan and the sqlite3 repair.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ...errors import ConfigError
from ..config import read_yaml_text
from .storage import BagFileInfo, MessageSpan, TopicInfo

#: Nanoseconds per second.
NS = 1_000_000_000


@dataclass(frozen=True)
class FileRecovery:
    """What :func:`recover` found in, and did to, one storage file.

    Attributes
    ----------
    path : Path
        The storage file (after recovery).
    message_count : int
        Messages it holds now.
    starting_time_ns, duration_ns : int
        First timestamp and ``last - first`` of those messages, ns (0, 0 if none).
    topic_counts : dict of str to int
        Messages per topic.
    damage : str
        What was wrong (``""``: nothing).
    action : str
        What was done.
    kept_as : Path or None
        Where the damaged original was kept (``None``: not kept, or nothing was lost).
    """

    path: Path
    message_count: int
    starting_time_ns: int
    duration_ns: int
    topic_counts: dict[str, int]
    damage: str
    action: str
    kept_as: Path | None = None

    def info(self) -> BagFileInfo:
        """The file as the bag's metadata lists it."""
        return BagFileInfo(self.path, self.message_count, self.starting_time_ns,
                           self.duration_ns)


@dataclass
class Found:
    """Content of one storage file as it is read: topics, messages per topic, times."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    span: MessageSpan = field(default_factory=MessageSpan)
    names: list[str] = field(default_factory=list)  # topic name of each span topic id

    def topic_id(self, topic: TopicInfo) -> int:
        if topic.name not in self.topics:
            self.topics[topic.name] = topic
            self.names.append(topic.name)
        return self.names.index(topic.name)

    def result(self, path: Path, damage: str, action: str,
               kept_as: Path | None = None) -> FileRecovery:
        info = self.span.info(path)
        counts = {name: self.span.counts.get(i, 0) for i, name in enumerate(self.names)}
        return FileRecovery(path, info.message_count, info.starting_time_ns, info.duration_ns,
                            counts, damage, action, kept_as)


def parse_qos_text(text: str) -> list[Any]:
    """Offered QoS profiles from a channel's or a database's YAML string (``[]`` if bad)."""
    try:
        value = read_yaml_text(text, "offered_qos_profiles") if text else []
    except ConfigError:
        return []
    return value if isinstance(value, list) else []
