"""The loop that ticks a :class:`~viscobeam_ros.rig.core.SimulatorCore`: a thread pacing
ticks on absolute deadlines, lock-step waits, and what happens when a tick or the thread
fails.

:class:`LoopRunner` receives its clock and its publish function; the simulator nodes
(``viscobeam_ros/ros/simulator_node.py``) give it theirs.  Pacing, overruns, slips and
failures: docs/simulator.md, "How the loop is driven" and "Failures, start-up errors,
signals".
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Protocol

from .core import NS, Answer, Publication, SimulatorCore, Stall

#: A backlog longer than this (wall time, s) is not caught up: the schedule is re-anchored
#: at the current time and the lost time counted as a slip (e.g. after a SIGSTOP).  Shorter
#: stalls (the scheduler of a loaded machine: tens of ms) are caught up, so no drift.
MAX_BACKLOG = 1.0
#: Sleeps longer than this (s) wait on the core's change event, so a stop never waits.
LONG_SLEEP = 0.02
#: How long an unpaced loop steps aside when someone waits for the state lock, s.
YIELD_SLEEP = 5e-5
#: Poll period of an idle (paused or stopped) loop thread, s.
IDLE_POLL = 0.05
#: How long :meth:`LoopRunner.stop` waits for the thread between two reports, s.
JOIN_WARN = 5.0


class LoopEvents(Protocol):
    """What the loop reports as it happens (the node turns each into log lines)."""

    def tick_failed(self, failure: str, exc: BaseException) -> None:
        """A tick raised ``exc``: integration stopped (``failure`` is the reason)."""

    def loop_failed(self, failure: str) -> None:
        """The loop itself raised: the thread has ended (``failure`` is the reason)."""

    def lockstep_missed(self, timeout: float, missed: int) -> None:
        """No command within ``timeout`` s: the held one acts (``missed`` so far)."""

    def lockstep_stalled(self, stall: Stall) -> None:
        """A lock-step wait is a stall (every re-send interval while it lasts)."""

    def still_stopping(self) -> None:
        """:meth:`LoopRunner.stop` waits for a tick that takes long to finish."""


class LoopRunner:
    """Tick a core in a thread of its own, paced on absolute deadlines.

    Parameters
    ----------
    core : SimulatorCore
        What is ticked.
    publish : callable
        ``publish(publication)``: send one tick's outputs (called with the state lock held).
    paths : callable
        ``paths()``: the lock-step paths (matched readers of the awaited topics, then matched
        writers of the command, last); a re-send happens when they changed.
    events : LoopEvents
        Told of failures, missed commands, stalls.
    clock : callable, optional
        Monotonic time, integer ns (default :func:`time.monotonic_ns`).
    """

    def __init__(self, core: SimulatorCore, publish: Callable[[Publication], None],
                 paths: Callable[[], tuple[int, ...]], events: LoopEvents,
                 clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.core = core
        self._publish = publish
        self._paths_now = paths
        self._events = events
        self._clock = clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        #: Lock-step: the paths at the last send.
        self._paths: tuple[int, ...] | None = None

    # -- thread -------------------------------------------------------------------------------
    def start(self) -> None:
        """Start the loop thread."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="viscobeam-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop thread and wait until it has ended (it finishes the tick it is in:
        nothing it uses goes away while it runs)."""
        self._stop.set()
        self.core.notify()
        if self.core.gate is not None:
            self.core.gate.wake()
        thread, self._thread = self._thread, None
        if thread is None or thread is threading.current_thread() or not thread.is_alive():
            return  # (not started: a signal interrupted the build right before its start)
        thread.join(JOIN_WARN)
        while thread.is_alive():
            self._events.still_stopping()
            thread.join(JOIN_WARN)

    @property
    def alive(self) -> bool:
        """Whether the loop thread runs."""
        thread = self._thread
        return thread is not None and thread.is_alive()

    def join(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the thread to end (it ends by itself only when the
        loop failed); whether it has ended."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
        return not self.alive

    def _run(self) -> None:
        """Thread body.  A tick's exception stops integration (:meth:`tick`); one that
        escapes the loop itself ends the thread: the core's fatal error is set and
        reported."""
        try:
            self._loop()
        except Exception as exc:  # noqa: BLE001 - reported, never silent
            if self._stop.is_set():  # shutting down: what it reports to may be gone
                return
            text = f"loop thread failed: {type(exc).__name__}: {exc}"
            self.core.fail_fatal(text)
            self._events.loop_failed(text)

    def _loop(self) -> None:
        """Pace ticks on absolute monotonic deadlines, step, publish.

        Tick ``k`` after an anchor ``(t_a, k_a)`` is released at ``t_a + (k - k_a) dt / rtf``
        (integer nanoseconds, no accumulated rounding).  Its deadline is the next release: a
        tick that starts after it is an overrun.  Late ticks run back to back until the
        schedule is caught up; a backlog above :data:`MAX_BACKLOG` re-anchors the schedule at
        the current time and counts a slip instead.  Pausing, resuming, a reset or a new
        ``real_time_factor`` re-anchor too.
        """
        core, clock = self.core, self._clock
        stats = core.stats
        release = anchor_ns = anchor_tick = 0
        period = 0.0
        while not self._stop.is_set():
            if self._waited():
                continue
            runnable, reanchor, ticks, new_period = core.schedule()
            if reanchor:
                anchor_ns, anchor_tick, period = clock(), ticks, new_period
                release = anchor_ns + round(period)
            if not runnable:
                core.wait_change(IDLE_POLL)
                continue
            if period > 0.0:
                remaining = (release - clock()) / NS
                if remaining > LONG_SLEEP:
                    core.wait_change(remaining - LONG_SLEEP / 2)
                    continue  # re-evaluate: woken for a change, or close to the release
                if remaining > 0:
                    time.sleep(remaining)
            start = clock()
            with core.state_lock:
                ticked = self.tick(from_loop=True)
            busy = clock() - start
            if core.state_wanted():
                time.sleep(YIELD_SLEEP)  # let reset/rebuild/step take the state lock
            if not ticked:
                continue
            with core.lock:
                if period > 0.0:
                    late = start - release
                    if late > MAX_BACKLOG * NS:
                        stats.slips += 1
                        stats.slipped_ns += late
                        core.request_reanchor()
                    elif late >= period:
                        stats.overruns += 1
                    stats.max_late_ns = max(stats.max_late_ns, late)
                    release = anchor_ns + round((core.ticks - anchor_tick + 1) * period)
                stats.record(start, busy)

    def _waited(self) -> bool:
        """Lock-step: wait for the awaited command; whether a wait ended (by its command or
        its timeout: the loop then paces on from now)."""
        gate = self.core.gate
        if gate is None or not gate.awaiting:
            return False
        missed = gate.missed
        if not gate.wait(self._runnable, self._while_waiting):
            return False
        self.core.request_reanchor()  # waiting is not lateness
        if gate.missed > missed:
            self._events.lockstep_missed(gate.timeout, gate.missed)
        return True

    def _runnable(self) -> bool:
        """Whether the loop may tick now (not stopping, paused, failed or inactive)."""
        return not self._stop.is_set() and self.core.runnable()

    def _while_waiting(self) -> None:
        """Lock-step, every re-send interval of a wait: re-send if needed (:meth:`_resend`)
        and, once the wait is a stall, report it."""
        self._resend()
        stall = self.core.stall()
        if stall is not None:
            self._events.lockstep_stalled(stall)

    def _resend(self) -> None:
        """Lock-step: publish the awaited measurement set (and /clock) again if it may not
        have reached the controller -- no command writer was matched, or a reader joined or
        left since the last send.  With both paths matched, reliable delivery has carried
        it and its command (a slow controller is waited for); a re-send then would be
        answered twice, and the late copy taken for the next instant's command."""
        with self.core.state_lock:
            publication = self.core.last_publication
            if publication is None:
                return
            paths = self._paths_now()
            if paths[-1] and paths == self._paths:
                return
            self._paths = paths
            self._publish(publication)

    # -- ticks --------------------------------------------------------------------------------
    def tick(self, from_loop: bool) -> bool:
        """One tick and its publication (state lock held); whether it ticked.

        Any exception stops integration as a non-finite state does (reported, ``reset``
        recovers); none escapes.
        """
        core = self.core
        try:
            publication = core.advance(from_loop)
            if publication is None:
                return False
            self.send(publication)
            return True
        except Exception as exc:  # noqa: BLE001 - reported; the thread lives on
            if self._stop.is_set():  # shutting down: what it publishes to may be gone
                return False
            failure = core.fail(f"tick failed at t = {core.ticks * core.dt:.6f} s: "
                                f"{type(exc).__name__}: {exc}")
            self._events.tick_failed(failure, exc)
            return False

    def send(self, publication: Publication) -> None:
        """Publish ``publication`` (state lock held); at a lock-step command instant, note
        the paths it went out on first (what a re-send compares against)."""
        gate = self.core.gate
        if gate is not None and gate.awaiting:
            self._paths = self._paths_now()
        self._publish(publication)

    def step(self) -> Answer:
        """One tick while paused (the ``~/step`` service): refused while inactive, running or
        failed."""
        core = self.core
        with core.exclusive():
            refusal = core.step_refusal()
            if refusal is not None:
                return Answer(False, refusal)
            if self.tick(from_loop=False):
                return Answer(True, f"t = {core.ticks * core.dt:.6f} s")
            return Answer(False, f"integration stopped ({core.failure})")
