"""Timing statistics of the simulator's loop thread: counters and per-window percentiles.

What the numbers mean (periods, lateness, overruns, slips) and how they are published on
``diagnostics``: docs/simulator.md, section "Timing".
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

_NS = 1_000_000_000


class LoopWindow:
    """Loop statistics over one diagnostics period."""

    def __init__(self, starts: np.ndarray, busy: np.ndarray, wall: float, ticks: int,
                 overruns: int, dt: float) -> None:
        periods = np.diff(starts) / _NS if starts.size > 1 else np.zeros(1)
        self.wall = wall
        self.ticks = ticks
        self.overruns = overruns
        self.rtf = ticks * dt / wall if wall > 0 else 0.0
        self.p50 = float(np.percentile(periods, 50))
        self.p99 = float(np.percentile(periods, 99))
        self.pmax = float(periods.max())
        self.busy = float(busy.mean()) / _NS if busy.size else 0.0


class LoopCounters(NamedTuple):
    """The counters of :class:`LoopStats` at one moment (lateness and slips in ns)."""

    overruns: int
    slips: int
    slipped_ns: int
    max_late_ns: int
    rejected: int
    clipped: int


class LoopStats:
    """Counters of the loop thread (written by it; read under the core's lock)."""

    def __init__(self) -> None:
        self.overruns = 0
        self.slips = 0
        self.slipped_ns = 0
        self.max_late_ns = 0
        self.rejected = 0
        self.clipped = 0
        self._starts: list[int] = []
        self._busy: list[int] = []
        self._last_ns = time.monotonic_ns()
        self._last_ticks = 0
        self._last_overruns = 0

    def snapshot(self) -> LoopCounters:
        """The counters now (call with the core's lock held)."""
        return LoopCounters(self.overruns, self.slips, self.slipped_ns, self.max_late_ns,
                            self.rejected, self.clipped)

    def record(self, start_ns: int, busy_ns: int) -> None:
        self._starts.append(start_ns)
        self._busy.append(busy_ns)

    def take(self, now_ns: int, ticks: int, dt: float) -> LoopWindow:
        """Statistics since the previous call (call with the core's lock held)."""
        starts, busy = self._starts, self._busy
        self._starts, self._busy = [], []
        window = LoopWindow(np.array(starts, dtype=np.int64), np.array(busy, dtype=np.int64),
                            (now_ns - self._last_ns) / _NS, ticks - self._last_ticks,
                            self.overruns - self._last_overruns, dt)
        self._last_ns, self._last_ticks, self._last_overruns = now_ns, ticks, self.overruns
        return window
