"""The simulator's loop thread: pacing on absolute deadlines, the tick, its failures.

:class:`SimulationLoop` is a base of the simulator node's behaviour
(:class:`~viscobeam_ros.ros.simulator_node.SimulationMixin`, which owns the ROS interface);
the thread runs :meth:`SimulationLoop._run`.  Pacing, overruns, slips, the locks and what
happens when a tick or the thread itself fails: docs/simulator.md, "How the loop is driven"
and "Failures, start-up errors, signals".
"""

from __future__ import annotations

import os
import threading
import time
import traceback

import numpy as np

from ..io import topics
from ..sim.integrators import IntegrationError
from . import arm_messages
from .process import DEBUG_VARIABLE
from .sim_status import WARN_THROTTLE

#: A backlog longer than this (wall time, s) is not caught up: the schedule is re-anchored
#: at the current time and the lost time counted as a slip (e.g. after a SIGSTOP).  Shorter
#: stalls (the scheduler of a loaded machine: tens of ms) are caught up, so no drift.
MAX_BACKLOG = 1.0
#: Sleeps longer than this (s) wait on the stop event, so shutdown never waits for them.
LONG_SLEEP = 0.02
#: How long an unpaced loop steps aside when the executor waits for the state lock, s.
YIELD_SLEEP = 5e-5
#: Poll period of an idle (paused or stopped) loop thread and of main()'s spin loop, s.
IDLE_POLL = 0.05
#: How long teardown waits for the loop thread between two warnings that it still runs, s.
JOIN_WARN = 5.0
#: Lock-step: a command instant waited for longer than this (wall time, s) is a stall, said
#: in a warning (throttled) and in the diagnostics status; a round trip to a running
#: lock-step controller takes 1-5 ms here.
STALL_AFTER = 1.0
_NS = 1_000_000_000


class SimulationLoop:
    """The loop thread's body and the tick (a mixin of the simulator node classes).

    Locks (created by the node's ``_setup``): ``_state_lock`` guards the simulation (the
    :class:`~viscobeam_ros.sim.simulator.Simulator`, the actuator and sensor states, the
    publication order) and is held for a whole tick; ``_lock`` guards commands, flags and
    counters and is only ever held briefly; the order is always state lock, then ``_lock``.
    """

    #: Why the loop thread ended (it failed outside a tick), or ``None``; the process exits
    #: with status 1 when it is set (:func:`~viscobeam_ros.ros.process.run_node`).
    fatal_error: str | None = None

    def _start_loop(self) -> None:
        """Start the loop thread (the model and the interface exist)."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="viscobeam-loop", daemon=True)
        self._thread.start()

    def _stop_loop(self) -> None:
        """Stop the loop thread and wait until it has ended (it finishes the tick it is in:
        nothing it uses goes away while it runs)."""
        self._stop.set()
        self._wake.set()
        if getattr(self, "_gate", None) is not None:
            self._gate.wake()
        thread, self._thread = self._thread, None
        if thread is None or thread is threading.current_thread() or not thread.is_alive():
            return  # (not started: a signal interrupted the build right before its start)
        thread.join(JOIN_WARN)
        while thread.is_alive():
            self.get_logger().warn("stopping: waiting for the loop thread to finish its tick")
            thread.join(JOIN_WARN)

    def _run(self) -> None:
        """Loop thread body.  A tick's exception stops integration (:meth:`_tick`); one that
        escapes the loop itself ends the thread: reported (diagnostics ERROR, one error line)
        and :attr:`fatal_error` set, so that ``main()`` exits with status 1."""
        try:
            self._loop()
        except Exception as exc:  # noqa: BLE001 - reported, never silent
            if self._stop.is_set():  # shutting down: the context may be gone already
                return
            text = f"loop thread failed: {type(exc).__name__}: {exc}"
            with self._lock:
                self._failure = text
                self.fatal_error = text
            self.get_logger().error(f"{text}; the simulation has stopped, the process ends "
                                    f"with status 1")
            try:
                self._on_diagnostics()  # the ERROR status now, not at the next period
            except Exception as late:  # noqa: BLE001 - the node is going away
                self.get_logger().debug(f"diagnostics after the failure: {late!r}")

    def _loop(self) -> None:
        """Pace ticks on absolute monotonic deadlines, step, publish.

        Tick ``k`` after an anchor ``(t_a, k_a)`` is released at ``t_a + (k - k_a) dt / rtf``
        (integer nanoseconds, no accumulated rounding).  Its deadline is the next release: a
        tick that starts after it is an overrun.  Late ticks run back to back until the
        schedule is caught up; a backlog above :data:`MAX_BACKLOG` re-anchors the schedule at
        the current time and counts a slip instead.  Pausing, resuming, a reset or a new
        ``real_time_factor`` re-anchor too.
        """
        stats = self._stats
        release = anchor_ns = anchor_tick = 0
        period = 0.0
        while not self._stop.is_set():
            gate = self._gate
            missed = gate.missed if gate is not None else 0
            if gate is not None and gate.awaiting and gate.wait(self._runnable,
                                                                self._while_waiting):
                with self._lock:  # waiting is not lateness: pace on from now
                    self._reanchor = True
                if gate.missed > missed:
                    self.get_logger().warn(
                        f"lock-step: no command within lockstep_timeout "
                        f"{gate.timeout:g} s; the held one acts ({gate.missed} missed)",
                        throttle_duration_sec=WARN_THROTTLE)
                continue
            with self._lock:
                runnable = not self._paused and self._failure is None and self._active
                if self._reanchor or not runnable:
                    self._reanchor = False
                    anchor_ns, anchor_tick = time.monotonic_ns(), self._ticks
                    period = _NS / self._rate / self._rtf if self._rtf > 0 else 0.0
                    release = anchor_ns + round(period)
            if not runnable:
                self._wake.wait(IDLE_POLL)
                self._wake.clear()
                continue
            if period > 0.0:
                remaining = (release - time.monotonic_ns()) / _NS
                if remaining > LONG_SLEEP:
                    self._wake.wait(remaining - LONG_SLEEP / 2)
                    self._wake.clear()
                    continue  # re-evaluate: woken for a change, or close to the release
                if remaining > 0:
                    time.sleep(remaining)
            start = time.monotonic_ns()
            with self._state_lock:
                ticked = self._tick(from_loop=True)
            busy = time.monotonic_ns() - start
            if self._state_wanted.is_set():
                time.sleep(YIELD_SLEEP)  # let reset/rebuild/~/step take the state lock
            if not ticked:
                continue
            with self._lock:
                if period > 0.0:
                    late = start - release
                    if late > MAX_BACKLOG * _NS:
                        stats.slips += 1
                        stats.slipped_ns += late
                        self._reanchor = True
                    elif late >= period:
                        stats.overruns += 1
                    stats.max_late_ns = max(stats.max_late_ns, late)
                    release = anchor_ns + round((self._ticks - anchor_tick + 1) * period)
                stats.record(start, busy)

    def _runnable(self) -> bool:
        """Whether the loop may tick now (not stopping, paused, failed or inactive)."""
        with self._lock:
            return (not self._stop.is_set() and not self._paused and self._failure is None
                    and self._active)

    def _paths_now(self) -> tuple[int, ...]:
        """Matched readers of the awaited topics and matched writers of the command."""
        return self._out.readers() + (self._command_sub.get_publisher_count(),)

    def _while_waiting(self) -> None:
        """Lock-step, every re-send interval of a wait: re-send if needed (:meth:`_resend`)
        and, once the wait is a stall, warn (throttled) with what it waits for."""
        self._resend()
        stall = self.stall_text()
        if stall is not None:
            self.get_logger().warn(stall, throttle_duration_sec=WARN_THROTTLE)

    def stall_text(self) -> str | None:
        """What a stalled lock-step wait waits for (one line), or ``None``: not in
        lock-step, nothing awaited, waiting less than :data:`STALL_AFTER`, or not running
        (paused, failed, an inactive lifecycle node)."""
        gate = self._gate
        if gate is None:
            return None
        with self._lock:
            waited = gate.waiting_for()
            if (waited < STALL_AFTER or self._paused or self._failure is not None
                    or not self._active):
                return None
            instant, timeout = gate.instant, gate.timeout
        writers = self._command_sub.get_publisher_count()
        until = "for ever (lockstep_timeout 0)" if not timeout else \
            f"until lockstep_timeout {timeout:g} s"
        return (f"lock-step: waiting {waited:.1f} s at the command instant t = "
                f"{instant * self._dt:.6f} s (tick {instant}) for a command on "
                f"{self._command_sub.topic_name} from a controller running with "
                f"lockstep:=true ({writers} publisher(s) of it matched); waiting {until}")

    def _resend(self) -> None:
        """Lock-step: publish the awaited measurement set (and /clock) again if it may not
        have reached the controller -- no command writer was matched, or a reader joined or
        left since the last send.  With both paths matched, reliable delivery has carried
        it and its command (a slow controller is waited for); a re-send then would be
        answered twice, and the late copy taken for the next instant's command."""
        with self._state_lock:
            if self._last_publication is None:
                return
            paths = self._paths_now()
            if paths[-1] and paths == self._paths:
                return
            self._paths = paths
            self._send(*self._last_publication)

    def _tick(self, from_loop: bool) -> bool:
        """One tick (state lock held): latch the input, step by dt, publish.

        Returns False, without ticking, after an integration failure and -- for the loop
        thread -- when paused meanwhile or while a lock-step command is awaited.  Any
        exception stops integration as a non-finite state does (one error line, diagnostics
        ERROR, ``~/reset`` recovers); none escapes.
        """
        try:
            return self._tick_once(from_loop)
        except Exception as exc:  # noqa: BLE001 - reported; the thread lives on
            if self._stop.is_set():  # shutting down: the context may be gone already
                return False
            with self._lock:
                t = self._ticks * self._dt
                self._failure = f"tick failed at t = {t:.6f} s: {type(exc).__name__}: {exc}"
                failure = self._failure
            self.get_logger().error(f"{failure}; integration stopped, call ~/reset to "
                                    f"recover (run with VISCOBEAM_DEBUG=1 for details)")
            if os.environ.get(DEBUG_VARIABLE, "") not in ("", "0"):
                self.get_logger().error("".join(traceback.format_exception(exc)).rstrip())
            return False

    def _tick_once(self, from_loop: bool) -> bool:
        with self._lock:
            if self._failure is not None or (from_loop and (
                    self._paused or not self._active
                    or (self._gate is not None and self._gate.awaiting))):
                return False
            k = self._ticks
            command = self._voltage
            if self._timeout_ticks and k - self._voltage_tick >= self._timeout_ticks:
                if not self._watchdog_tripped and command != 0.0:
                    topic = topics.CURRENT_COMMAND if self._current_mode else topics.VOLTAGE
                    self.get_logger().warn(
                        f"watchdog: no valid {topic} command for "
                        f"{self._values['command_timeout']:g} s of simulation time; "
                        f"command 0")
                self._watchdog_tripped = True
                command = self._voltage = 0.0
            disturbance = self._disturbance
        acting = self._actuator.step(self._amplifier, command)
        if self._current_mode:
            x, lay = self._sim.x, self._sim.system.layout
            acting = self._actuator.drive_voltage(acting, x[0], x[lay.output_rate])
        u = np.array([acting, disturbance])
        try:
            x = self._sim.step(u)
        except IntegrationError as exc:
            with self._lock:
                self._failure = f"{exc} at t = {k * self._dt:.6f} s"
            self.get_logger().error(f"integration stopped: {self._failure}; the last finite "
                                    f"state is kept, call ~/reset to recover")
            return False
        with self._lock:
            self._ticks = k + 1
            self._applied = (float(u[0]), float(u[1]))
        self._publish(x, u, k + 1, self._sensors_due(k + 1))
        return True

    def _sensors_due(self, tick: int) -> bool:
        """Whether tick ``tick`` publishes the per-tick topics: every tick when paced or in
        lock-step, every ``publish_every``-th when unpaced."""
        every = self._values["publish_every"]
        return (every == 1 or self._gate is not None or self._values["real_time_factor"] != 0.0
                or tick % every == 0)

    def _publish(self, x: np.ndarray, u: np.ndarray, tick: int, sensors: bool = True) -> None:
        """Sample the sensors at tick ``tick`` and publish every output (state lock held):
        the tick's stamp, and the sensor sample due now with the stamp it was taken at;
        ``sensors=False`` leaves out the per-tick topics (the sensors are still sampled:
        their delay line runs on every tick)."""
        system = self._sim.system
        lay = system.layout
        sample = self._sensors.measure(self._sensed, x[lay.theta], x[lay.omega], x[lay.tip],
                                       x[0], arm_messages.sensor_extra(system, x))
        if self._gate is not None:
            with self._lock:  # before publishing: the answer may come at once
                self._gate.arm(None if sample is None else sample.tick)
            if self._gate.awaiting:  # a command instant: what _resend compares against
                self._paths = self._paths_now()
        self._last_publication = (x, u, tick, sample)
        self._send(x, u, tick, sample, sensors)

    def _send(self, x: np.ndarray, u: np.ndarray, tick: int, sample,
              sensors: bool = True) -> None:
        sample_stamp = divmod(self.stamp_ns(sample.tick), _NS) if sample is not None else (0, 0)
        self._out.publish(self._sim.system, x, u, tick, *divmod(self.stamp_ns(tick), _NS),
                          sample, sample_stamp, sensors)
