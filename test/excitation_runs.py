"""An excitation run on the ROS graph for the identification tests and benchmarks.

:func:`record_excitation` starts the simulator (lock-step, one command per tick, unpaced,
``/clock``; its model from a config file given as ``config_file``) and the recorder (its
default topics into an MCAP bag) as processes, waits until the recorder hears every topic,
then runs the exciter (``viscobeam-exciter``, lock-step, beginning once the simulator and the
recorder are matched as readers of its command, a signal of
:mod:`viscobeam_ros.sim.signals` by its parameters) until it exits at the end of its
duration, and stops the others once the recorder's status counts every tick of the run on
every recorded topic, so nothing of it is lost.  docs/identification.md, "Worked example".
"""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile

from lockstep_runs import DT, LOG_TAIL, RECORD_DEPTH, START_TIMEOUT, env, start, stop
from viscobeam_ros.io import topics

#: Wall-time guard of a run, s (a failure, not a measurement).
RUN_TIMEOUT = 900.0
#: Wall time the recorder's counts may stand still once the exciter has ended, s (a
#: failure guard: the recorder publishes its counts every second while it drains).
STALL_TIMEOUT = 60.0
#: The recorded topics the run waits for, as the recorder's status names them.
COUNTED = ("/" + topics.JOINT_STATES, "/" + topics.TIP, "/" + topics.VOLTAGE,
           "/" + topics.CURRENT)
#: Readers of the command in these runs: the simulator and the recorder.
COMMAND_READERS = 2
#: Safety limits of the exciter in these runs: a simulated hub has no end stop, and a PRBS
#: walks it about freely (the rig's limits are the checklist's business).
ANGLE_LIMIT, RATE_LIMIT = 100.0, 100.0


class Watcher:
    """Sees who subscribes to the recorded topics and what the recorder has counted."""

    def __init__(self, context: Context) -> None:
        self.node = rclpy.create_node("identify_test_watcher", context=context)
        self.recorded: dict[str, int] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_status,
                                      QoSProfile(depth=10))

    def recorder_ready(self) -> bool:
        """The recorder subscribes to every recorded topic, the simulator to the command."""
        return (self.node.count_subscribers(topics.VOLTAGE) >= 2
                and all(self.node.count_subscribers(t) >= 1
                        for t in (topics.JOINT_STATES, topics.TIP, topics.CURRENT)))

    def _on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if "recorder" in status.name:
                self.recorded.update({kv.key: int(kv.value) for kv in status.values
                                      if kv.key in COUNTED and kv.value.isdigit()})


def signal_parameters(kind: str, **values) -> list[str]:
    """The exciter's ``-p`` arguments for ``signal:=kind`` and ``values``."""
    return [f"signal:={kind}"] + [f"{k}:={v!r}" for k, v in values.items()]


def record_excitation(domain: int, tmp: Path, config: Path, signal: list[str],
                      duration: float, bag: Path) -> dict:
    """Record ``duration`` s of the exciter's ``signal`` (:func:`signal_parameters`) driving
    the simulator of ``config`` into ``bag``.

    Returns
    -------
    dict
        ``wall`` (s from the exciter's start to the last recorded tick), ``recorded``
        (messages per topic, the recorder's count), ``exit`` (exit statuses).
    """
    ticks = int(round(duration / DT))
    environment = env(domain)
    depth = [f"qos_overrides./{topic}.publisher.depth:={RECORD_DEPTH}"
             for topic in (topics.JOINT_STATES, topics.TIP, topics.CURRENT)]
    sim_args = ["viscobeam_ros.ros.simulator_node", "--ros-args",
                "-p", f"config_file:={config}", "-p", "lockstep:=true",
                "-p", "lockstep_period:=1", "-p", "real_time_factor:=0.0",
                "-p", "publish_clock:=true", "-p", "marker_rate_hz:=0.0",
                "-p", "command_timeout:=0.0", "-p", "voltage_limit:=10.0",
                *[a for p in depth for a in ("-p", p)]]
    exciter_args = ["viscobeam_ros.ros.exciter_node", "--ros-args", "-p", "lockstep:=true",
                    "-p", "use_sim_time:=true", "-p", f"duration:={duration!r}",
                    "-p", f"angle_limit:={ANGLE_LIMIT!r}", "-p", f"rate_limit:={RATE_LIMIT!r}",
                    # the excitation begins once the simulator and the recorder are matched
                    "-p", f"wait_for_subscribers:={COMMAND_READERS}",
                    # a history the loaded recorder's repairs can reach (lossless recording)
                    "-p", f"qos_overrides./{topics.VOLTAGE}.publisher.depth:={RECORD_DEPTH}",
                    *[a for p in signal for a in ("-p", p)]]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    watcher = Watcher(ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(watcher.node)
    out: dict = {"exit": {}}
    # every topic subscribed from the start (the command has no publisher yet)
    types = [a for topic, kind in topics.RECORDED_TYPES.items()
             for a in ("--type", f"{topic}={kind}")]
    recorder = start(["viscobeam_ros.ros.recorder_main", "-o", str(bag), *types],
                     environment, tmp / "recorder.log")
    sim = start(sim_args, environment, tmp / "simulator.log")
    exciter = None

    def spin_until(condition, timeout: float, what: str, procs) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            for proc in procs:
                if proc.poll() is not None:
                    raise AssertionError(f"{what}: a process exited with {proc.returncode}; "
                                         f"logs in {tmp}")
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}; logs in {tmp}")
            executor.spin_once(timeout_sec=0.05)

    try:
        # the simulator waits at its first command instant until the exciter answers
        # (re-sending that set to a reader that joins): the recorder is matched first
        spin_until(watcher.recorder_ready, START_TIMEOUT, "the recorder", (recorder, sim))
        wall = time.monotonic()
        exciter = start(exciter_args, environment, tmp / "exciter.log")
        try:
            out["exit"]["exciter"] = exciter.wait(timeout=RUN_TIMEOUT)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the exciter did not finish; logs in {tmp}") from None
        # every set and every command up to the end (the exciter began once the recorder
        # was matched: nothing of it may be missing)
        # (the exciter has ended: the recorder only drains now, so a count standing still
        # for STALL_TIMEOUT fails at once, naming the counts)
        progress = {"counts": None, "since": time.monotonic()}

        def recorded() -> bool:
            counts = dict(watcher.recorded)
            if counts != progress["counts"]:
                progress.update(counts=counts, since=time.monotonic())
            elif time.monotonic() - progress["since"] > STALL_TIMEOUT:
                tail = (tmp / "recorder.log").read_text(errors="replace")[-LOG_TAIL:]
                raise AssertionError(f"the recorder's counts {counts} stood still for "
                                     f"{STALL_TIMEOUT:g} s after the exciter's "
                                     f"{ticks + 1} ticks; logs in {tmp}; recorder:\n{tail}")
            return all(counts.get(t, 0) >= ticks + 1 for t in COUNTED)

        spin_until(recorded, RUN_TIMEOUT, f"{duration:g} s of excitation recorded",
                   (recorder, sim))
        out["wall"] = time.monotonic() - wall
        out["recorded"] = dict(watcher.recorded)
    finally:
        if exciter is not None and exciter.poll() is None:
            out["exit"]["exciter"] = stop(exciter)
        out["exit"]["simulator"] = stop(sim)
        out["exit"]["recorder"] = stop(recorder)
        executor.shutdown()
        watcher.node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    return out
