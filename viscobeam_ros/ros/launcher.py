"""Starting the product's processes on a local ROS graph and watching them (the demo's launcher).

:func:`demo_processes` makes the processes of :func:`~viscobeam_ros.ros.composition.
control_system` (the composition ``launch/control.launch.py`` starts too); :func:
`run_manoeuvre` starts them (localhost discovery, a domain of their own), waits until the
graph is complete, commands a hub reference and stops them in order.  The sequence:
docs/recording.md, section "The demo".
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64

from ..io import topics
from ..io.config import config_folders
from . import composition
from .composition import RECORDER_NODE, SIMULATOR_NODE
from .dds_memory import PROFILES_ENV

#: Longest wait for the processes to appear on the graph, s.
STARTUP_TIMEOUT = 60.0
#: Waits after SIGINT, then after SIGTERM, before escalating, s.
STOP_TIMEOUTS = (10.0, 5.0)
#: The demo's controller (its node name; the recorder's and simulator's are the composition's).
CONTROLLER = "lqg"
CONTROLLER_NODE = composition.controller_node(CONTROLLER)
#: Topics the recorder must be writing before the manoeuvre starts.
RECORDED_AT_START = tuple(f"/{name}" for name in topics.RECORDED)
#: Lines of a failed process's log shown in an error.
LOG_TAIL = 8
#: Environment variable naming the Fast DDS XML profiles file.
PROFILES_VARIABLE = PROFILES_ENV
#: The shipped Fast DDS profile that binds the demo's receiving sockets to 127.0.0.1.
LOOPBACK_PROFILE = "fastdds_loopback.xml"


def loopback_environment() -> dict[str, str]:
    """What the demo's processes (and its own node) add to the environment: localhost
    discovery and, unless the user names a Fast DDS profile of their own
    (``FASTRTPS_DEFAULT_PROFILES_FILE`` set: left alone), the shipped loopback profile."""
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    if not os.environ.get(PROFILES_VARIABLE):
        shipped = [folder / LOOPBACK_PROFILE for folder in config_folders()]
        profile = next((path for path in shipped if path.is_file()), None)
        if profile is not None:
            env[PROFILES_VARIABLE] = str(profile)
    return env


#: prctl(2) option: the signal the kernel sends this process when its parent dies.
PR_SET_PDEATHSIG = 1
#: What a child whose prctl failed writes (once, into its own log) before it runs on.
PDEATHSIG_FAILED = (b"viscobeam demo: prctl(PR_SET_PDEATHSIG) failed: this process is not "
                    b"stopped if the demo dies abruptly\n")
_prctl_state: dict[str, Callable | None] = {}


def _prctl() -> Callable | None:
    """libc's ``prctl`` (looked up once, in the demo's process), or ``None``: then one
    warning on stderr and the children start without it (the demo still stops them on
    every exit path it sees; only its own SIGKILL would orphan them)."""
    if "prctl" not in _prctl_state:
        try:
            _prctl_state["prctl"] = ctypes.CDLL(None, use_errno=True).prctl
        except (OSError, AttributeError) as exc:
            _prctl_state["prctl"] = None
            print(f"viscobeam demo: warning: prctl unavailable ({exc}): the demo's processes "
                  f"are not stopped if the demo itself is killed", file=sys.stderr)
    return _prctl_state["prctl"]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    """Ask Linux to SIGTERM this child if the demo process dies (prctl PR_SET_PDEATHSIG).

    Runs between fork and exec, where only async-signal-safe calls belong: a failure
    (non-zero return) writes one line to the child's stderr (its log) with ``os.write``
    and the child runs on without it.
    """
    if _prctl_state["prctl"](PR_SET_PDEATHSIG, int(signal.SIGTERM)) != 0:
        os.write(2, PDEATHSIG_FAILED)


def _preexec() -> Callable[[], None] | None:
    """The children's ``preexec_fn``: :func:`_die_with_parent` where prctl exists."""
    if not sys.platform.startswith("linux") or _prctl() is None:
        return None
    return _die_with_parent


@dataclass
class Child:
    """One process of the demo."""

    name: str
    argv: list[str]
    log: Path
    process: subprocess.Popen | None = None
    status: int | None = None
    escalated: str = ""

    def start(self, env: dict[str, str], cwd: Path) -> None:
        with open(self.log, "wb") as fh:
            self.process = subprocess.Popen(
                self.argv, env=env, cwd=cwd, stdin=subprocess.DEVNULL, stdout=fh,
                stderr=subprocess.STDOUT, start_new_session=True,
                preexec_fn=_preexec())

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def stop(self) -> int | None:
        """SIGINT, wait; SIGTERM, wait; SIGKILL.  Returns the exit status."""
        if self.process is None:
            return None
        for sig, wait in ((signal.SIGINT, STOP_TIMEOUTS[0]), (signal.SIGTERM, STOP_TIMEOUTS[1]),
                          (signal.SIGKILL, None)):
            if self.process.poll() is not None:
                break
            if sig != signal.SIGINT:
                self.escalated = sig.name
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        self.status = self.process.wait()
        return self.status

    def tail(self) -> str:
        try:
            lines = self.log.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-LOG_TAIL:])


class GraphWatcher:
    """The launcher's own ROS node: watches the graph and publishes the reference."""

    def __init__(self, domain: int) -> None:
        self.context = rclpy.context.Context()
        extra = loopback_environment()  # read by rcl_init and Fast DDS
        saved = {key: os.environ.get(key) for key in extra}
        os.environ.update(extra)
        try:
            rclpy.init(context=self.context, domain_id=domain)
            self.node = rclpy.create_node("viscobeam_demo", context=self.context)
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
        self.reference_topic = f"/{CONTROLLER_NODE}/reference"
        self.publisher = self.node.create_publisher(Float64, self.reference_topic,
                                                    QoSProfile(depth=10))
        self.recorded: dict[str, int] = {}  # messages per topic, from the recorder's status
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_status,
                                      QoSProfile(depth=10))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _on_status(self, msg) -> None:
        for status in msg.status:
            if status.name.startswith(f"/{RECORDER_NODE}:"):  # "<fully qualified name>: ..."
                self.recorded = {kv.key: int(kv.value) for kv in status.values
                                 if kv.key.startswith("/") and kv.value.isdigit()}

    def spin(self, seconds: float) -> None:
        """Serve the node's subscription for about ``seconds``."""
        self.executor.spin_once(timeout_sec=seconds)

    def _nodes(self, topic: str, publishers: bool) -> set[str]:
        get = (self.node.get_publishers_info_by_topic if publishers
               else self.node.get_subscriptions_info_by_topic)
        return {info.node_name for info in get(topic)}

    def missing(self) -> list[str]:
        """What the graph does not show yet (empty when the demo can start)."""
        want = [("/clock", True, SIMULATOR_NODE), ("/clock", False, CONTROLLER_NODE),
                ("/joint_states", True, SIMULATOR_NODE),
                ("/joint_states", False, CONTROLLER_NODE), ("/joint_states", False, RECORDER_NODE),
                ("/tip/position", False, CONTROLLER_NODE),
                ("/tip_deflection", False, RECORDER_NODE),
                ("/motor/current", False, RECORDER_NODE),
                ("/motor/voltage", True, CONTROLLER_NODE),
                ("/motor/voltage", False, SIMULATOR_NODE),
                ("/motor/voltage", False, RECORDER_NODE),
                (self.reference_topic, False, CONTROLLER_NODE),
                (self.reference_topic, False, RECORDER_NODE)]
        gaps = [f"{node} {'publishing' if pub else 'subscribed to'} {topic}"
                for topic, pub, node in want if node not in self._nodes(topic, pub)]
        if not gaps and self.publisher.get_subscription_count() < 2:
            gaps.append("reference publisher matched with controller and recorder")
        # subscribed is not matched: wait until the recorder writes every topic
        gaps += [f"recorder receiving {topic}" for topic in RECORDED_AT_START
                 if not self.recorded.get(topic)]
        return gaps

    def send_reference(self, value: float) -> None:
        self.publisher.publish(Float64(data=float(value)))

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def demo_processes(params_file: Path, bag: Path, logs: Path,
                   real_time_factor: float) -> list[Child]:
    """Recorder, simulator and LQG controller of the demo, in start order.

    The nodes of :func:`~viscobeam_ros.ros.composition.control_system` (controller ``lqg``,
    recording, simulation time), each run as ``python -m viscobeam_ros.ros.composition
    EXECUTABLE ...``.

    Parameters
    ----------
    params_file : Path
        ROS params file of the plant, for the simulator and the controller.
    bag : Path
        Bag directory the recorder creates.
    logs : Path
        Directory of the processes' log files.
    real_time_factor : float
        Pacing of the simulator (the controller follows its ``/clock``).
    """
    specs = composition.control_system(CONTROLLER, params_file=str(params_file),
                                       real_time_factor=real_time_factor, use_sim_time=True,
                                       record=True, bag=str(bag))
    return [Child(spec.executable, spec.command(sys.executable), logs / f"{spec.executable}.log")
            for spec in specs]


def launch_environment(domain: int) -> dict[str, str]:
    """The environment of launched processes: localhost discovery in ``domain``, receiving
    sockets on 127.0.0.1 (:func:`loopback_environment`)."""
    return dict(os.environ, **loopback_environment(), ROS_DOMAIN_ID=str(domain),
                PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")


def run_manoeuvre(children: Sequence[Child], domain: int, lead: float, duration: float,
                  target: float, say: Callable[[str], None] = lambda text: None) -> str:
    """Start ``children``, wait for the graph, step the reference, wait, stop them all.

    Parameters
    ----------
    children : sequence of Child
        Processes in start order; they are stopped in the same order.
    domain : int
        ROS domain of the processes and of the watcher.
    lead, duration : float
        Wall-clock seconds at rest before the reference step, and after it.
    target : float
        Hub-angle reference published on ``/<controller>/reference``, rad.
    say : callable, optional
        Progress lines for the user.

    Returns
    -------
    str
        ``""`` on success, else what failed (a process died, the graph did not come up).

    Raises
    ------
    KeyboardInterrupt
        On Ctrl-C or SIGTERM, after every process has been stopped.
    """
    watcher = None
    previous = signal.signal(signal.SIGTERM, _interrupt)  # SIGTERM: stop as Ctrl-C does
    try:
        for child in children:
            child.start(launch_environment(domain), Path.cwd())
        watcher = GraphWatcher(domain)
        failure = _wait_ready(watcher, children) or _sleep_watching(lead, children)
        if not failure:
            watcher.send_reference(target)
            say(f"hub reference 0 -> {target:g} rad; recording {duration:g} s")
            failure = _sleep_watching(duration, children)
        return failure
    finally:
        try:
            for child in children:  # recorder first: the bag ends in closed loop
                child.stop()
            if watcher is not None:
                watcher.close()
        finally:
            signal.signal(signal.SIGTERM, previous)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _wait_ready(launcher: GraphWatcher, children: Sequence[Child]) -> str:
    """Wait until the graph is complete; return a failure description or ``""``."""
    deadline = time.monotonic() + STARTUP_TIMEOUT
    while True:
        dead = [c for c in children if not c.alive()]
        if dead:
            return f"{dead[0].name} exited at start with status {dead[0].process.returncode}"
        missing = launcher.missing()
        if not missing:
            return ""
        if time.monotonic() > deadline:
            return f"after {STARTUP_TIMEOUT:g} s still no {missing[0]}"
        launcher.spin(0.1)


def _sleep_watching(seconds: float, children: Sequence[Child]) -> str:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        dead = [c for c in children if not c.alive()]
        if dead:
            return f"{dead[0].name} exited with status {dead[0].process.returncode}"
        time.sleep(min(0.1, max(0.0, end - time.monotonic())))
    return ""
