"""The simulator's lock-step gate: do not integrate past a command instant until its command
has arrived (deterministic hardware in the loop, like PX4's SITL lock-step).

:class:`LockstepGate` is armed when the simulator publishes a measurement set stamped on the
command grid (every ``lockstep_period`` ticks); the loop thread then waits in
:meth:`LockstepGate.wait` (outside the state lock, so services and parameters stay served)
until a command arrives after that publication, re-sending the set now and then (a
controller that was not matched yet, or a lost best-effort command) and giving up after
``lockstep_timeout`` wall seconds (a missed command: the held one acts).  Plain threading,
no rclpy.  The protocol step by step: docs/simulator.md, "Lock-step".
"""

from __future__ import annotations

import threading
import time
from typing import Callable

#: Wall time between two re-sends of the awaited measurement set, s: long enough not to
#: load a controller that is merely slow (a round trip takes 1-5 ms here), short enough that
#: a start-up discovery race costs little.
RESEND_INTERVAL = 0.1
#: Longest single wait on the condition, s (re-checks pause and shutdown).
WAIT_POLL = 0.05


class LockstepGate:
    """Wait for the command of each command instant.

    Parameters
    ----------
    lock : threading.RLock
        The core's command lock (the command latch holds it when it calls
        :meth:`command_arrived`).
    period : int
        Ticks between command instants (``lockstep_period``).
    timeout : float
        Wall seconds to wait for a command; 0 waits for ever.

    Attributes
    ----------
    missed : int
        Command instants that timed out (the held command acted).
    resent : int
        Re-sends of an awaited measurement set.
    waits : int
        Command instants waited for.
    waited_ns : int
        Wall time spent waiting, ns.
    instant : int or None
        Tick at which the awaited set was taken (the command instant), while :attr:`awaiting`.
    """

    def __init__(self, lock: threading.RLock, period: int, timeout: float) -> None:
        self._cond = threading.Condition(lock)
        self.period = period
        self.timeout = timeout
        self.awaiting = False
        self._fresh = False
        self.missed = self.resent = self.waits = 0
        self.waited_ns = 0
        self.instant: int | None = None
        self._armed_at = 0.0

    def is_instant(self, sample_tick: int | None) -> bool:
        """Whether the set taken at ``sample_tick`` is on the command grid."""
        return sample_tick is not None and sample_tick % self.period == 0

    def arm(self, sample_tick: int | None) -> None:
        """Before publishing the set taken at ``sample_tick`` (lock held): wait after it if
        it is on the grid; a command from now on is the one for it."""
        self.awaiting = self.is_instant(sample_tick)
        self._fresh = False
        if self.awaiting:
            self.instant = sample_tick
            self._armed_at = time.monotonic()

    def waiting_for(self) -> float:
        """Wall seconds since the awaited set was published (0 when nothing is awaited or its
        command has arrived; lock held)."""
        if not self.awaiting or self._fresh:
            return 0.0
        return time.monotonic() - self._armed_at

    def disarm(self) -> None:
        """Stop waiting for the current instant (reset, lock held)."""
        self.awaiting = False
        self._cond.notify_all()

    def command_arrived(self) -> None:
        """A valid command arrived (lock held)."""
        self._fresh = True
        self._cond.notify_all()

    def wake(self) -> None:
        """Make a waiting :meth:`wait` re-check (pause, stop, parameter change)."""
        with self._cond:
            self._cond.notify_all()

    def wait(self, runnable: Callable[[], bool], resend: Callable[[], None]) -> bool:
        """Block until the awaited command arrived (``True``), the timeout passed (``True``,
        counted in :attr:`missed`) or ``runnable()`` turned false (``False``: paused,
        stopped, shutting down; still armed).  ``resend()`` is called without the lock
        every :data:`RESEND_INTERVAL`."""
        start = time.monotonic()
        next_resend = start + RESEND_INTERVAL
        while True:
            with self._cond:
                while self.awaiting and not self._fresh:
                    if not runnable():
                        return False
                    now = time.monotonic()
                    if self.timeout and now - start >= self.timeout:
                        self.missed += 1
                        return self._done(start)
                    if now >= next_resend:
                        break
                    limit = next_resend if not self.timeout else min(next_resend,
                                                                     start + self.timeout)
                    self._cond.wait(min(limit - now, WAIT_POLL))
                else:
                    return self._done(start)
            resend()
            self.resent += 1
            next_resend = time.monotonic() + RESEND_INTERVAL

    def _done(self, start: float) -> bool:
        self.awaiting = False
        self.waits += 1
        self.waited_ns += int((time.monotonic() - start) * 1e9)
        return True
