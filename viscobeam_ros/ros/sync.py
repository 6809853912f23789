"""Exact-time pairing of stamped measurements (the idea of message_filters' ExactTime policy).

A controller gets one message per topic and tick; :class:`ExactTimeSync` hands it a *set*
only when every channel has a message with the same stamp, so samples of different ticks
are never combined.  Written here (a few lines, no rclpy) because message_filters is not on
PyPI and a ROS-only dependency would make the pure-Python install harder.  Use:
docs/control.md, "Interface".
"""

from __future__ import annotations

from typing import Any, Sequence

#: Pending (incomplete) stamps kept before the oldest is dropped, as message_filters'
#: ``queue_size``: 0.05 s of 1 kHz ticks.
DEFAULT_QUEUE_SIZE = 50


class ExactTimeSync:
    """Collect values of several channels and emit each stamp's complete set once.

    Parameters
    ----------
    channels : sequence of str
        Names of the channels that make a set.
    queue_size : int, optional
        Incomplete stamps kept at most; beyond it the oldest is dropped (counted).

    Attributes
    ----------
    completed : int
        Sets emitted.
    dropped : int
        Incomplete sets discarded: a newer stamp completed first (a message of theirs was
        lost or comes too late to be used), or the queue overflowed.
    """

    def __init__(self, channels: Sequence[str], queue_size: int = DEFAULT_QUEUE_SIZE) -> None:
        if not channels:
            raise ValueError("ExactTimeSync needs at least one channel")
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        self.channels = tuple(channels)
        self.queue_size = queue_size
        self._pending: dict[int, dict[str, Any]] = {}
        self.completed = 0
        self.dropped = 0

    def add(self, channel: str, stamp_ns: int, value: Any) -> tuple[int, dict[str, Any]] | None:
        """Add ``value`` of ``channel`` stamped ``stamp_ns``.

        Returns
        -------
        (stamp_ns, {channel: value}) or None
            The set this message completed (every channel, one stamp), else ``None``.  A
            channel's second message for a pending stamp replaces the first.  Pending sets
            older than a completed one are dropped (message_filters does the same).
        """
        if channel not in self.channels:
            raise KeyError(f"unknown channel {channel!r}; channels: {', '.join(self.channels)}")
        entry = self._pending.setdefault(int(stamp_ns), {})
        entry[channel] = value
        if len(entry) == len(self.channels):
            del self._pending[stamp_ns]
            for old in [s for s in self._pending if s < stamp_ns]:
                del self._pending[old]
                self.dropped += 1
            self.completed += 1
            return int(stamp_ns), entry
        while len(self._pending) > self.queue_size:
            del self._pending[min(self._pending)]
            self.dropped += 1
        return None

    @property
    def pending(self) -> int:
        """Stamps waiting for a channel."""
        return len(self._pending)
