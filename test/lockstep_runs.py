"""A lock-step closed loop through ROS for the tests: the simulator and a controller as
separate processes, recorded by a node in the test process, and the offline twin.

:func:`lockstep_run` starts the simulator (lock-step, unpaced, ``/clock``), waits until its
recorder hears the first measurement set (re-sent while the simulator waits, so the
recorder is matched before anything moves), starts the controller (``lockstep``,
``reference``) and records ``joint_states`` (measured hub angle, rate, effort by stamp) and
``beam/deflection`` (true tip deflection by stamp) up to a simulated duration.
:func:`offline_run` is ``viscobeam control`` with the same keys, as a process, read back
from its CSV.  docs/simulator.md, "Lock-step"; docs/control.md, "Offline versus ROS".
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from viscobeam_ros.control.closed_loop import controller_steps
from viscobeam_ros.control.design import design_class

REPO = Path(__file__).resolve().parents[1]
SOFT_ARM = REPO / "config" / "soft_arm.yaml"
#: Simulator step, s, and in ns (its default rate, 1 kHz).
DT = 1e-3
DT_NS = 1_000_000
#: Depth of the recorder's subscriptions and of the simulator's publishers of the recorded
#: topics in these runs: a whole run, so a recorder that falls behind loses nothing.
RECORD_DEPTH = 10000
#: Wall-time guards, s (failures, not measurements: a run takes a few seconds).
START_TIMEOUT = 60.0
RUN_TIMEOUT = 300.0
EXIT_TIMEOUT = 10.0
#: Readers of motor/voltage a controller with a shaper waits for: the simulator, the recorder.
SHAPED_READERS = 2
#: Characters of a killed process's log printed with the failure.
LOG_TAIL = 3000


def env(domain: int) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")


def start(args: list[str], environment: dict, log: Path) -> subprocess.Popen:
    with open(log, "w") as fh:
        proc = subprocess.Popen([sys.executable, "-m", *args], env=environment, stdout=fh,
                                stderr=subprocess.STDOUT, cwd=REPO)
    proc.log = log  # type: ignore[attr-defined]  # printed by stop() when it has to kill
    return proc


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT) -> int | None:
    """Send ``sig``; the exit status (``None`` if it had to be killed: then its log's tail
    is printed, which pytest shows with the failure)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=EXIT_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        log = getattr(proc, "log", None)
        if log is not None:
            tail = Path(log).read_text(errors="replace")[-LOG_TAIL:]
            print(f"killed {proc.args[2]} after {EXIT_TIMEOUT:g} s; the end of {log}:\n{tail}")
        return None


class Recorder(Node):
    """Records joint_states and the tip of beam/deflection by stamp (ns), and the values of
    ``shaped`` (a controller's shaped-reference topic, unstamped) in order."""

    def __init__(self, shaped: str | None = None, **kwargs) -> None:
        super().__init__("lockstep_test_recorder", **kwargs)
        qos = QoSProfile(depth=RECORD_DEPTH)
        self.joint: dict[int, tuple[float, float, float]] = {}
        self.tip: dict[int, float] = {}
        self.shaped: list[float] = []
        self.commands: list[float] = []
        self.shaped_sub = None if shaped is None else self.create_subscription(
            Float64, shaped, lambda m: self.shaped.append(m.data), qos)
        #: Wall time (monotonic s) at which each joint_states stamp first arrived.
        self.arrival: dict[int, float] = {}
        self.create_subscription(JointState, "joint_states", self._on_joint, qos)
        self.create_subscription(JointState, "beam/deflection", self._on_profile, qos)

    def listen_to_commands(self) -> None:
        """Subscribe ``motor/voltage`` (a reader the controller may be told to wait for)."""
        self.create_subscription(Float64, "motor/voltage",
                                 lambda m: self.commands.append(m.data),
                                 QoSProfile(depth=RECORD_DEPTH))

    def _on_joint(self, msg: JointState) -> None:
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.joint[ns] = (msg.position[0], msg.velocity[0], msg.effort[0])
        self.arrival.setdefault(ns, time.monotonic())

    def _on_profile(self, msg: JointState) -> None:
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.tip[ns] = msg.position[-1]

    def complete(self, last: int, first: int = 0, delay: int = 0) -> bool:
        """Every stamp of ticks ``first .. last`` recorded on joint_states, and of ticks
        ``first + delay .. last`` on beam/deflection."""
        return (len(self.joint) > last - first and len(self.tip) > last - first - delay
                and all(k * DT_NS in self.joint for k in range(first, last + 1))
                and all(k * DT_NS in self.tip for k in range(first + delay, last + 1)))


def _spin_until(executor, condition, timeout: float, what: str, procs=()) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        for proc in procs:
            if proc.poll() is not None:
                raise AssertionError(f"{what}: a process exited with {proc.returncode}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        executor.spin_once(timeout_sec=0.01)


def lockstep_run(kind: str, domain: int, tmp: Path, duration: float, model_args: list[str],
                 target: float = 1.0, stop_signal: int = signal.SIGINT,
                 paced: bool = False, sensor_delay: int = 0,
                 controller_args: tuple[str, ...] = ()) -> dict:
    """One lock-step closed loop through ROS; the recorded arrays by tick and exit codes.

    Parameters
    ----------
    model_args : list of str
        ``-p key:=value`` arguments given to both nodes (``config_file``, model keys).
    sensor_delay : int
        The run's ``sensors.delay_ticks`` d: the simulator first waits at tick d (for the
        sample of tick 0), so the true profile of ticks 0 .. d - 1 (published before the
        recorder may have been matched, at rest: no command acts before tick d) is not
        required (``nan`` in ``tip`` where it was not heard).
    controller_args : tuple of str
        More ``-p key:=value`` arguments of the controller alone (e.g. ``shaper:=zvd``; its
        ``~/shaped_reference`` is then recorded, in order, as ``shaped``: the controller
        waits for two readers of ``motor/voltage``, the simulator and the recorder, whose
        subscription is made only once its ``~/shaped_reference`` subscription is matched,
        so that every reference after the first sample's is heard).
    paced : bool
        Instead, the simulator paced in real time (``real_time_factor`` 1) and the
        controller on its timer (the benchmark's baseline): only ``speed`` and the arrays
        of the ticks recorded after the controller started are meaningful.

    Returns
    -------
    dict
        ``t``, ``theta``, ``theta_dot``, ``effort``, ``tip`` (ticks ``0 .. duration / dt``;
        paced: from the first tick after the controller started), ``speed`` (simulated s
        per wall s between the first and the last of them, by arrival), ``wall``, ``exit``,
        ``shaped`` (the shaped references heard: the first sample's, written while the
        first command is held, may go out before the controller's writer matched the
        recorder).
    """
    ticks = int(round(duration / DT))
    period = controller_steps(design_class(kind)().period, DT)
    environment = env(domain)
    depth = [f"qos_overrides./{topic}.publisher.depth:={RECORD_DEPTH}"
             for topic in ("joint_states", "beam/deflection")]
    mode = (["-p", "real_time_factor:=1.0"] if paced else
            ["-p", "lockstep:=true", "-p", f"lockstep_period:={period}",
             "-p", "real_time_factor:=0.0"])
    sim_args = ["viscobeam_ros.ros.simulator_node", "--ros-args", *model_args, *mode,
                "-p", "publish_clock:=true", "-p", "marker_rate_hz:=0.0",
                "-p", "command_timeout:=0.0", *[a for p in depth for a in ("-p", p)]]
    ctl_args = ["viscobeam_ros.ros.controller_nodes", kind, "--ros-args", *model_args,
                "-p", f"lockstep:={str(not paced).lower()}",
                "-p", f"reference:={float(target)!r}", "-p", "use_sim_time:=true",
                *controller_args,
                *(["-p", f"wait_for_subscribers:={SHAPED_READERS}"] if controller_args else [])]
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    shaped = f"{kind}_controller/shaped_reference" if controller_args else None
    recorder = Recorder(shaped, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(recorder)
    out: dict = {"logs": tmp, "exit": {}}
    sim = start(sim_args, environment, tmp / f"simulator_{kind}.log")
    controller = None
    try:
        # the simulator re-sends its first awaited set (taken at tick 0, published at tick
        # d) while it waits: once heard, the recorder is matched
        # (both topics: each subscription is matched on its own)
        first_heard = (lambda: recorder.tip and recorder.joint) if paced else (
            lambda: 0 in recorder.joint and sensor_delay * DT_NS in recorder.tip)
        _spin_until(executor, first_heard, START_TIMEOUT, "the simulator's first measurements",
                    (sim,))
        wall = time.monotonic()
        controller = start(ctl_args, environment, tmp / f"{kind}.log")
        if recorder.shaped_sub is not None:  # matched, then the reader the controller awaits
            _spin_until(executor, lambda: recorder.shaped_sub.get_publisher_count() > 0,
                        START_TIMEOUT, "the controller's shaped reference", (sim, controller))
            recorder.listen_to_commands()
        first = 0
        if paced:  # from the first tick after the controller started
            _spin_until(executor, lambda: max(recorder.arrival.values()) > wall + 1.0,
                        START_TIMEOUT, "the paced run", (sim, controller))
            first = max(recorder.joint) // DT_NS
        _spin_until(executor, lambda: recorder.complete(first + ticks, first, sensor_delay),
                    RUN_TIMEOUT, f"{duration:g} s of the {kind} loop", (sim, controller))
        out["wall"] = time.monotonic() - wall
        span = recorder.arrival[(first + ticks) * DT_NS] - recorder.arrival[(first + 1) * DT_NS]
        out["speed"] = (ticks - 1) * DT / span
    finally:
        if controller is not None:
            out["exit"][kind] = stop(controller, stop_signal)
        out["exit"]["simulator"] = stop(sim)
        executor.shutdown()
        recorder.destroy_node()
        rclpy.try_shutdown(context=ctx)
    rows = range(first, first + ticks + 1)
    joint = np.array([recorder.joint[k * DT_NS] for k in rows])
    out.update(t=np.array(rows) * DT, theta=joint[:, 0], theta_dot=joint[:, 1],
               effort=joint[:, 2],
               tip=np.array([recorder.tip.get(k * DT_NS, np.nan) for k in rows]),
               shaped=np.array(recorder.shaped))
    return out


def offline_run(kind: str, tmp: Path, duration: float, cli_args: list[str],
                target: float = 1.0) -> dict[str, np.ndarray]:
    """``viscobeam control`` (a process) with the same keys; its CSV's columns."""
    out_csv = tmp / f"offline_{kind}.csv"
    proc = subprocess.run([sys.executable, "-m", "viscobeam_ros.cli.main", "control",
                           "--controller", kind, *cli_args, "--target", repr(float(target)),
                           "--duration", repr(float(duration)),
                           "--output", str(out_csv)],
                          capture_output=True, text=True, cwd=REPO, timeout=RUN_TIMEOUT)
    assert proc.returncode == 0, proc.stderr
    with open(out_csv, newline="") as fh:
        rows = list(csv.reader(fh))
    data = np.array(rows[1:], dtype=float)
    return {name: data[:, k] for k, name in enumerate(rows[0])}
