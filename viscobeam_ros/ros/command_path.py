"""The command path of the controller nodes and the exciter: the command written on
``motor/voltage`` only once the readers it must reach are matched.

In lock-step the first command is held until the simulator's command subscription (and
every other reader the graph shows, and ``wait_for_subscribers`` readers) is matched, and a
command that reached no reader is written again on the first match; on a timer nothing is
sent until ``wait_for_subscribers`` readers are matched.  docs/simulator.md, "Lock-step";
docs/control.md, "Parameters".
"""

from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.qos import QoSCompatibility, qos_check_compatible
from std_msgs.msg import Float64

from ..model.parameters import ParameterSpec

#: Lock-step: poll period while the first command is held for the command path, and the
#: longest hold before it is written anyway (with a warning), s (steady clock).
HOLD_POLL = 0.01
HOLD_LIMIT = 5.0
#: Period of the "waiting for readers" log line, s.
WAIT_LOG_THROTTLE = 1.0
#: Most readers ``wait_for_subscribers`` may ask for.
MAX_WAIT_SUBSCRIBERS = 100
#: The parameter naming the readers to wait for (a node parameter of every controller node).
WAIT_SPEC = ParameterSpec(
    "wait_for_subscribers", 0, int, "",
    "commands begin only once motor/voltage has this many matched readers (e.g. 2: the "
    "simulator and a recorder, so that a recording misses no command); until then none is "
    "sent (lock-step: the first is held, the simulator waits), 0: at once",
    low=0, high=MAX_WAIT_SUBSCRIBERS)


class CommandPath:
    """Mixin of a :class:`rclpy.node.Node` that writes commands on ``self._pub``.

    The node sets ``lockstep`` and calls :meth:`_init_command_path` before its first
    command, creates ``self._pub`` (in lock-step with :meth:`_on_command_matched` as its
    matched-event callback) and sets ``self._measurement_topic`` (the resolved topic of the
    measurements: its publishers are the simulator).

    Attributes
    ----------
    held_commands : int
        Lock-step: first commands held until the command path was complete (see
        :meth:`_command_path_ready`).
    late_matches : int
        Lock-step: answers published while no reader was matched on the command topic yet,
        published again when the first one matched (so a simulator whose subscription the
        controller's writer matched late still gets its command, and only once).
    """

    def _init_command_path(self, wait_for: int) -> None:
        """The path's state, before any command: ``wait_for`` readers to wait for."""
        self._wait_for = wait_for
        #: Whether ``wait_for`` readers were matched once (then never waited for again).
        self._readers_met = wait_for == 0
        self.held_commands = self.late_matches = 0
        #: Lock-step: the last command, while it reached no reader (see ``late_matches``).
        self._unheard: float | None = None
        #: Lock-step: the command held for the command path, when its hold began (monotonic
        #: s), the poll timer, and whether the path was found complete once (then never again).
        self._held: float | None = None
        self._held_since = 0.0
        self._hold_timer = None
        self._path_ready = not self.lockstep

    def _readers_missing(self) -> bool:
        """Whether fewer than ``wait_for_subscribers`` readers of the command were matched
        so far (then said, throttled)."""
        if self._readers_met:
            return False
        readers = self._pub.get_subscription_count()
        if readers >= self._wait_for:
            self._readers_met = True
            return False
        self.get_logger().info(f"waiting for {self._wait_for} matched readers of "
                               f"{self._pub.topic_name} ({readers} now)",
                               throttle_duration_sec=WAIT_LOG_THROTTLE)
        return True

    def _send(self, volts: float) -> None:
        """Publish the command ``volts``.  In lock-step the first one waits until the
        command path is complete (:meth:`_command_path_ready`), and a command that reached
        no reader (none matched when it was written: the count is read after the write, so a
        reader matched in between is counted) is kept for :meth:`_on_command_matched`."""
        if not self._path_ready:
            if not self._command_path_ready():
                if self._held is None:
                    self.held_commands += 1
                    self._held_since = time.monotonic()
                    self._hold_timer = self.create_timer(
                        HOLD_POLL, self._on_hold_timer,
                        clock=Clock(clock_type=ClockType.STEADY_TIME))
                self._held = volts
                return
            self._release_path()
        self._pub.publish(Float64(data=volts))
        if self.lockstep:
            self._unheard = volts if self._pub.get_subscription_count() == 0 else None

    def _command_path_ready(self) -> bool:
        """Lock-step: whether ``wait_for_subscribers`` readers of the command are matched,
        this writer has matched the command subscription of the node that sends the
        measurements (the simulator), and every compatible reader of the command topic that
        the graph shows.  The simulator may see this writer before the
        writer sees the simulator's subscription; a command written then would reach the
        other readers (a recorder) but not the simulator, which would wait for ever."""
        if self._readers_missing():
            return False
        me = (self.get_namespace(), self.get_name())
        offered = [i.qos_profile for i in self.get_publishers_info_by_topic(self._pub.topic_name)
                   if (i.node_namespace, i.node_name) == me]
        if not offered:  # the graph does not show this writer yet (its QoS as DDS has it)
            return False
        senders = {(i.node_namespace, i.node_name)
                   for i in self.get_publishers_info_by_topic(self._measurement_topic)}
        readers = [i for i in self.get_subscriptions_info_by_topic(self._pub.topic_name)
                   if qos_check_compatible(offered[0], i.qos_profile)[0]
                   != QoSCompatibility.ERROR]
        return (any((i.node_namespace, i.node_name) in senders for i in readers)
                and self._pub.get_subscription_count() >= len(readers))

    def _on_hold_timer(self) -> None:
        """Lock-step: write the held command once the path is complete, or after
        :data:`HOLD_LIMIT` s (a sender without a command subscription of its own).  Readers
        asked for by ``wait_for_subscribers`` are waited for without a limit."""
        if self._readers_missing():
            return
        if not self._command_path_ready():
            if time.monotonic() - self._held_since < HOLD_LIMIT:
                return
            self.get_logger().warn(
                f"lock-step: no node that publishes {self._measurement_topic} subscribes "
                f"{self._pub.topic_name} after {HOLD_LIMIT:g} s; writing the command anyway")
        volts = self._held
        self._release_path()
        self._send(volts)

    def _release_path(self) -> None:
        """The command path is complete: no more holding (a held command is dropped: the
        caller writes it or a newer one; the poll timer goes)."""
        self._path_ready = True
        self._held = None
        if self._hold_timer is not None:
            self._hold_timer.cancel()
            self.destroy_timer(self._hold_timer)
            self._hold_timer = None

    def _on_command_matched(self, info) -> None:
        """Lock-step: the command publisher's matched readers changed.  Discovery is not
        symmetric: the simulator may see this writer (and send no more measurements, since
        the path looks complete) before the writer sees its subscription, and a command
        written then reached nobody.  Once a reader is matched it is written again, so the
        simulator gets it, and no reader gets it twice (docs/simulator.md, "Lock-step")."""
        if self._unheard is not None and info.current_count > 0:
            volts, self._unheard = self._unheard, None
            self.late_matches += 1
            self._pub.publish(Float64(data=volts))
