"""An excitation run on the ROS graph for the identification tests and benchmarks.

:func:`record_excitation` starts the simulator (lock-step, one command per tick, unpaced,
``/clock``; its model from a config file given as ``config_file``) and the recorder (its
default topics into an MCAP bag) as processes, and answers every measurement set from a
lock-step publisher in this process: the command for the set stamped ``t_j`` is
``signal(t_j)``, published on ``motor/voltage`` (reliable), as the package's exciter does
(paired by stamp).  It stops once the recorder's status counts every tick of ``duration``
on every recorded topic, so nothing of the run is lost.  docs/identification.md, "Worked
example".
"""

from __future__ import annotations

import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from lockstep_runs import DT_NS, RECORD_DEPTH, START_TIMEOUT, env, start, stop
from viscobeam_ros.io import topics

#: Wall-time guard of a run, s (a failure, not a measurement).
RUN_TIMEOUT = 900.0
#: The recorded topics the run waits for, as the recorder's status names them.
COUNTED = ("/" + topics.JOINT_STATES, "/" + topics.TIP, "/" + topics.VOLTAGE,
           "/" + topics.CURRENT)


class LockstepExciter:
    """Answers each new ``joint_states`` stamp with ``signal(t)`` on ``motor/voltage``."""

    def __init__(self, context: Context, signal) -> None:
        self.node = rclpy.create_node("identify_test_exciter", context=context)
        reliable = QoSProfile(depth=RECORD_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.signal = signal
        self.answered: set[int] = set()
        self.last = -1
        self.recorded: dict[str, int] = {}
        self.publisher = self.node.create_publisher(Float64, topics.VOLTAGE, reliable)
        self.node.create_subscription(JointState, topics.JOINT_STATES, self._on_joint,
                                      reliable)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_status,
                                      QoSProfile(depth=10))
        self.stop_after: int | None = None
        #: Answering (set once the graph is ready); before, the last set heard waits.
        self.armed = False
        self.pending: int | None = None

    def arm(self) -> None:
        """Start answering, first the set the simulator waits with."""
        self.armed = True
        if self.pending is not None:
            self._answer(self.pending)

    def ready(self) -> bool:
        """The simulator and the recorder both hear the command, the recorder every topic."""
        return (self.node.count_subscribers(topics.VOLTAGE) >= 2
                and self.node.count_subscribers(topics.JOINT_STATES) >= 2
                and self.node.count_subscribers(topics.TIP) >= 1
                and self.node.count_subscribers(topics.CURRENT) >= 1)

    def _on_joint(self, msg: JointState) -> None:
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if not self.armed:
            self.pending = ns
            return
        self._answer(ns)

    def _answer(self, ns: int) -> None:
        if ns in self.answered or (self.stop_after is not None and ns > self.stop_after):
            return          # a re-sent set is answered once; after the end, nothing
        self.answered.add(ns)
        self.last = max(self.last, ns)
        self.publisher.publish(Float64(data=float(self.signal(ns * 1e-9)[0])))

    def _on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if "recorder" in status.name:
                self.recorded.update({kv.key: int(kv.value) for kv in status.values
                                      if kv.key in COUNTED and kv.value.isdigit()})


def record_excitation(domain: int, tmp: Path, config: Path, signal, duration: float,
                      bag: Path) -> dict:
    """Record ``duration`` s of ``signal`` driving the simulator of ``config`` into ``bag``.

    Returns
    -------
    dict
        ``wall`` (s from the first command to the last recorded tick), ``recorded``
        (messages per topic, the recorder's count), ``exit`` (exit statuses).
    """
    ticks = int(round(duration / (DT_NS * 1e-9)))
    environment = env(domain)
    depth = [f"qos_overrides./{topic}.publisher.depth:={RECORD_DEPTH}"
             for topic in (topics.JOINT_STATES, topics.TIP, topics.CURRENT)]
    sim_args = ["viscobeam_ros.ros.simulator_node", "--ros-args",
                "-p", f"config_file:={config}", "-p", "lockstep:=true",
                "-p", "lockstep_period:=1", "-p", "real_time_factor:=0.0",
                "-p", "publish_clock:=true", "-p", "marker_rate_hz:=0.0",
                "-p", "command_timeout:=0.0", "-p", "voltage_limit:=10.0",
                *[a for p in depth for a in ("-p", p)]]
    rec_args = ["viscobeam_ros.ros.recorder_main", "-o", str(bag)]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    exciter = LockstepExciter(ctx, signal)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(exciter.node)
    out: dict = {"exit": {}}
    recorder = start(rec_args, environment, tmp / "recorder.log")
    sim = start(sim_args, environment, tmp / "simulator.log")
    procs = (recorder, sim)

    def spin_until(condition, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            for proc in procs:
                if proc.poll() is not None:
                    raise AssertionError(f"{what}: a process exited with {proc.returncode}; "
                                         f"logs in {tmp}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}; logs in {tmp}")
            executor.spin_once(timeout_sec=0.01)

    try:
        # nothing is answered before the recorder is matched: the simulator waits at its
        # first command instant (re-sending that set to a reader that joins)
        exciter.stop_after = ticks * DT_NS
        spin_until(lambda: exciter.ready() and exciter.pending is not None, START_TIMEOUT,
                   "the simulator and the recorder")
        wall = time.monotonic()
        exciter.arm()
        spin_until(lambda: all(exciter.recorded.get(t, 0) >= ticks + 1 for t in COUNTED),
                   RUN_TIMEOUT, f"{duration:g} s of excitation recorded")
        out["wall"] = time.monotonic() - wall
        out["recorded"] = dict(exciter.recorded)
    finally:
        out["exit"]["simulator"] = stop(sim)
        out["exit"]["recorder"] = stop(recorder)
        executor.shutdown()
        exciter.node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return out
