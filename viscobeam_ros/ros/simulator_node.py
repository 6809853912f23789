"""ROS 2 hardware-in-the-loop simulator node of the viscoelastic flexible arm.

``ros2 run viscobeam_ros simulator`` starts :class:`SimulatorNode`: the model core
(:class:`~viscobeam_ros.sim.simulator.Simulator`, motor drive) stepped at a fixed rate by a
loop thread on absolute deadlines, the motor voltage taken from ``motor/voltage`` and the
sensors published every tick.  Topics, services, parameters, threads and timing:
docs/simulator.md.
"""

from __future__ import annotations

import difflib
import math
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from ..io import topics
from ..model.parameters import ArmParameters, ParameterError
from ..model.system import ArmSystem
from ..sim.actuators import ActuatorModel
from ..sim.integrators import make_stepper
from ..sim.sensors import SensorModel
from ..sim.simulator import Simulator
from . import parameters as rp
from .diagnostics import QOS_OVERRIDE_PREFIX, QOS_OVERRIDES, Diagnostics
from ..rig.lockstep import LockstepGate
from ..rig.loop_stats import LoopStats
from .process import EXIT_BAD_PARAMETER, StartupError, guarded, plain_arguments, run_node
from .sim_outputs import OutputSettings, SimulatorOutputs
from .sim_loop import IDLE_POLL, SimulationLoop
from .sim_status import WARN_THROTTLE, SimulatorStatus

NODE_NAME = rp.NODE_NAME

# -- interface names (relative, so a namespace or remapping moves them) ---------------------
#: Absolute: use_sim_time nodes listen to /clock whatever their namespace.
SERVICE_RESET = "~/reset"
SERVICE_PAUSE = "~/pause"
SERVICE_STEP = "~/step"

# -- named constants ------------------------------------------------------------------------
#: History depth of the commands (only the newest matters: zero-order hold).
QUEUE_DEPTH = 10
#: Wall-clock period of the diagnostics message and of the overrun log check, s.
DIAGNOSTICS_PERIOD = 1.0
#: Task name of the diagnostics status (``<node>: simulation loop``).
DIAGNOSTICS_TASK = "simulation loop"
#: Answer of ~/pause (resume) and ~/step while a lifecycle simulator is inactive.
INACTIVE_TEXT = "inactive: activate the node first (lifecycle transition activate)"
#: Python thread switch interval set by main(): lets the loop thread take the GIL from the
#: executor thread within this time (the default, 5 ms, would be 5 ticks of jitter).
SWITCH_INTERVAL = 2.5e-4
#: Parameters rclpy declares itself, and override prefixes that are not parameters of ours
#: (QoS overrides of entities this node does not have may be meant for another node).
_FOREIGN_PARAMETERS = ("use_sim_time", "start_type_description_service")
_FOREIGN_PREFIXES = (QOS_OVERRIDE_PREFIX,)
_NS = 1_000_000_000


@dataclass
class _Prepared:
    """A parameter change built by the on-set callback, applied by the post-set one."""

    changes: dict[str, Any]
    model: ArmParameters
    rebuild: list[str]
    simulator: Simulator | None = None
    actuator: ActuatorModel | None = None


class SimulationMixin(SimulationLoop, SimulatorStatus):
    """The simulator's behaviour on any rclpy node class (plain or lifecycle).

    :meth:`_setup` declares the parameters; :meth:`_build` makes the model, the interface and
    the loop thread; :meth:`_teardown` undoes :meth:`_build`.  The loop ticks only while
    :attr:`_active` (always for :class:`SimulatorNode`; between activate and deactivate for
    the lifecycle node).
    """

    #: Whether the loop may tick (the lifecycle node clears it while inactive).
    _active = True

    # -- phases -----------------------------------------------------------------------------
    def _setup(self) -> None:
        """Locks and events, then every parameter declared with its descriptor."""
        self._params = rp.ros_parameters()
        # _state_lock: the simulation (Simulator object, tick count, publication order); held
        # for a whole tick by whoever ticks (loop thread, ~/step) and by reset and rebuilds.
        # _lock: commands, flags and counters; only ever held briefly.
        self._state_lock = threading.Lock()
        self._state_wanted = threading.Event()
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._sim: Simulator | None = None
        self._thread: threading.Thread | None = None
        self._values = self._declare_parameters()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

    def _build(self, create_publisher: Callable | None = None,
               destroy_publisher: Callable | None = None) -> None:
        """Model, simulator, interface, first publication, loop thread (from the parameters).

        Raises
        ------
        ParameterError
            If the model the parameters describe is inconsistent (names the key).
        """
        values = self._values
        if values["lockstep"] and not values["publish_clock"]:
            raise ParameterError("lockstep = true requires publish_clock = true: a lock-step "
                                 "run is on simulation time (stamps from 0, /clock), which "
                                 "the controller follows; set publish_clock:=true")
        self._model = ArmParameters().with_values(
            {k: v for k, v in values.items() if self._params[k].model})
        system = ArmSystem(self._model, drive="motor")  # ParameterError names the key
        self._rate = values["rate_hz"]
        self._dt = 1.0 / self._rate
        self._current_mode = self._model.actuator.mode == "current"
        self._actuator = ActuatorModel(self._model, self._dt, values["voltage_limit"])
        self._amplifier = self._actuator.new_state()
        self._sensors = SensorModel(self._model.sensors, self._dt)
        self._sensed = self._sensors.new_state()
        self._gate = LockstepGate(self._lock, values["lockstep_period"],
                                  values["lockstep_timeout"]) if values["lockstep"] else None
        self._last_publication = None
        #: Lock-step: the awaited topics' readers and the command's writers at the last send.
        self._paths: tuple[int, ...] | None = None
        self.get_logger().info(f"building the model: n = {self._model.beam.segments} "
                               f"segments, {values['integrator']} integrator (the step "
                               f"kernel compiles unless numba's cache has it)")
        self._sim = self._make_simulator(system, system.rest_state(values["initial_angle"]))
        self._ticks = 0
        self._origin_ns = 0 if values["publish_clock"] else self.get_clock().now().nanoseconds
        self._paused = values["start_paused"]
        self._failure: str | None = None
        self.fatal_error = None
        self._reanchor = True
        self._stats = LoopStats()
        self._out = SimulatorOutputs(self, values["publish_clock"], create_publisher,
                                     destroy_publisher)
        self._apply_live_values()
        self._clear_commands()
        self._make_interface()
        self._out.publish_description(self._model)
        self._publish(self._sim.x, np.zeros(2), 0)
        self._start_loop()
        self.get_logger().info(
            f"simulating n = {self._model.beam.segments} segments at {self._rate} Hz "
            f"(dt = {self._dt:g} s, {self._sim.stepper.name} integrator, "
            f"substeps {values['substeps']}), "
            f"real_time_factor {values['real_time_factor']:g}"
            f"{', paused' if self._paused else ''}, {self._model.actuator.mode} mode"
            + (f", lock-step every {self._gate.period} ticks" if self._gate else ""))
        if values["real_time_factor"] != 1.0 and not values["publish_clock"]:
            self.get_logger().warn("real_time_factor != 1 without publish_clock: nodes on "
                                   "the wall clock will see stamps drift from their time")

    def _teardown(self) -> None:
        """Stop and join the loop thread, then destroy the interface (the parameters
        stay)."""
        self._stop_loop()
        if self._sim is None:
            return
        for kind, handle in getattr(self, "_entities", ()):
            getattr(self, f"destroy_{kind}")(handle)
        self._entities = []
        for part in ("_out", "_diag"):
            if getattr(self, part, None) is not None:
                getattr(self, part).destroy()
                setattr(self, part, None)
        with self._state_lock, self._lock:
            self._sim = None

    @property
    def built(self) -> bool:
        """``True`` once the model and the interface exist (a lifecycle node: configured)."""
        return self._sim is not None

    # -- public helpers ---------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Simulation time step, s."""
        return self._dt

    @property
    def ticks(self) -> int:
        """Ticks integrated since start (simulation time is ``ticks * dt``)."""
        with self._lock:
            return self._ticks

    @property
    def state(self) -> np.ndarray:
        """Copy of the current state vector ``[i, theta, w, theta_dot, w_dot]``."""
        with self._exclusive_state():
            return self._sim.x.copy()

    @property
    def layout(self):
        """:class:`~viscobeam_ros.model.system.StateLayout` of :attr:`state`."""
        return self._sim.system.layout

    @property
    def latched_input(self) -> tuple[float, float]:
        """Latched (validated, clipped) commands ``(voltage V, disturbance N m)``; in
        current mode ``(current command A, disturbance N m)``."""
        with self._lock:
            return self._voltage, self._disturbance

    @property
    def paused(self) -> bool:
        with self._lock:
            return self._paused

    @property
    def failure(self) -> str | None:
        """Why integration stopped (non-finite state), or ``None`` while it runs."""
        with self._lock:
            return self._failure

    def stamp_ns(self, ticks: int) -> int:
        """Stamp (ns) of the messages of tick ``ticks``: ``origin + round(ticks * 1e9 / rate)``.

        Exactly ``dt`` apart when ``rate_hz`` divides 1e9 (1000 Hz does); otherwise within
        1 ns of ``ticks * dt``.
        """
        return self._origin_ns + (ticks * _NS + self._rate // 2) // self._rate

    @property
    def robot_description(self) -> str:
        """The URDF last published on ``robot_description``."""
        return self._out.description_text

    def destroy_node(self) -> None:
        """Stop the loop thread, then destroy the node."""
        if hasattr(self, "_stop"):
            self._teardown()
        super().destroy_node()

    # -- parameters -------------------------------------------------------------------------
    def _declare_parameters(self) -> dict[str, Any]:
        """Declare every parameter with its descriptor; return the validated values.

        ``config_file`` first: the model keys default to its values.
        """
        path = rp.declare(self, self._params[rp.CONFIG_FILE])
        defaults = rp.config_values(path)
        values = {name: path if name == rp.CONFIG_FILE else
                  rp.declare(self, param, defaults.get(name))
                  for name, param in self._params.items()}
        overrides = getattr(self, "_parameter_overrides", {})
        unknown = [k for k in overrides if k not in self._params and
                   k not in _FOREIGN_PARAMETERS and not k.startswith(_FOREIGN_PREFIXES)]
        for key in unknown:
            close = difflib.get_close_matches(key, list(self._params), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            self.get_logger().warn(f"ignoring unknown parameter '{key}'{hint}")
        return values

    def _validate_parameters(self, parameters: Sequence[Parameter]) -> SetParametersResult:
        """on-set callback: check the values with the core's specs and build everything
        they need (model, simulator with its compiled step, actuator) outside the locks --
        the loop keeps ticking meanwhile; :meth:`_apply_parameters` only swaps it in."""
        changes = {}
        for p in parameters:
            param = self._params.get(p.name)
            if param is None:
                continue
            try:
                changes[p.name] = param.spec.check(p.value)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if not changes:  # e.g. rclpy's qos_overrides.* declared with an entity
            return SetParametersResult(successful=True)
        try:
            prepared = self._prepare(changes)
        except (ParameterError, ValueError) as exc:
            reason = str(exc)
            if not any(name in reason for name in changes):  # e.g. another key's bound
                reason = (", ".join(f"{k} = {v!r}" for k, v in changes.items())
                          + f" refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)
        self._prepared = prepared  # the post-set callback of this very call takes it
        return SetParametersResult(successful=True)

    def _prepare(self, changes: dict[str, Any]) -> _Prepared:
        """What applying ``changes`` takes, built now (raises ParameterError/ValueError)."""
        values = {**self._values, **changes}
        model_changes = {k: v for k, v in changes.items() if self._params[k].model}
        rebuild = [k for k in changes if self._params[k].policy == rp.REBUILD]
        base = self._model if self.built else ArmParameters().with_values(
            {k: v for k, v in self._values.items() if self._params[k].model})
        model = base.with_values(model_changes) if model_changes else base
        prepared = _Prepared(changes, model, rebuild)
        if self.built and (model_changes or values["voltage_limit"] != self._voltage_limit):
            prepared.actuator = ActuatorModel(model, self._dt, values["voltage_limit"])
        if not (model_changes or rebuild):
            return prepared
        system = ArmSystem(model, drive="motor") if model_changes or not self.built \
            else self._sim.system
        if not self.built:  # the new step too: central-difference has no Coulomb step
            if rebuild:
                make_stepper(system, 1.0 / values["rate_hz"], values["integrator"],
                             values["substeps"])
            return prepared
        if rebuild:  # at rest for now; swapped in at the state of the tick it follows
            prepared.simulator = self._make_simulator(system, system.rest_state(), values)
        return prepared

    def _apply_parameters(self, parameters: Sequence[Parameter]) -> None:
        """post-set callback: swap in what :meth:`_validate_parameters` prepared, between two
        ticks.  Nothing here can fail in normal operation; if it does anyway, it is reported
        like a failed tick (diagnostics ERROR, one error line) instead of escaping into the
        executor."""
        prepared, self._prepared = getattr(self, "_prepared", None), None
        names = {p.name for p in parameters if p.name in self._params}
        if not names:
            return
        try:
            if prepared is None or set(prepared.changes) != names:
                raise RuntimeError(f"no prepared values for {', '.join(sorted(names))}")
            self._swap(prepared)
        except Exception as exc:  # noqa: BLE001 - reported, never into the executor
            text = f"applying {', '.join(sorted(names))} failed: {type(exc).__name__}: {exc}"
            if self.built:
                with self._lock:
                    self._failure = text
            self.get_logger().error(f"{text}; integration stopped, call ~/reset")
            return
        for key, value in prepared.changes.items():
            what = "model rebuilt at the current state" if key in prepared.rebuild else \
                rp.POLICY_TEXT[self._params[key].policy]
            self.get_logger().info(f"parameter {key} = {value!r} ({what})")

    def _swap(self, prepared: _Prepared) -> None:
        """Apply prepared values (at a tick boundary: the state lock is taken)."""
        if not self.built:  # a lifecycle node before configure: used when it is configured
            self._values.update(prepared.changes)
            return
        with self._exclusive_state(), self._lock:
            self._values.update(prepared.changes)
            self._model = prepared.model
            if prepared.simulator is not None:
                prepared.simulator.reset(self._sim.x)
                self._sim = prepared.simulator
            if prepared.actuator is not None:
                self._actuator = prepared.actuator
            self._apply_live_values()
            self._out.publish_description(self._model)

    @contextmanager
    def _exclusive_state(self):
        """Take the state lock from the executor side.

        An unpaced loop thread re-takes the lock right after releasing it, so a plain
        ``acquire`` could wait for a long time; :attr:`_state_wanted` makes the loop step aside.
        """
        self._state_wanted.set()
        with self._state_lock:
            self._state_wanted.clear()
            yield

    def _make_simulator(self, system: ArmSystem, x0: np.ndarray,
                        values: dict[str, Any] | None = None) -> Simulator:
        """The simulator, its step kernel compiled (or loaded from the disk cache) here,
        not in the loop thread's first tick."""
        values = self._values if values is None else values
        sim = Simulator(system, self._dt, values["integrator"], values["substeps"], x0)
        sim.warm_up()
        return sim

    def _apply_live_values(self) -> None:
        """Copy the live parameters into plain attributes (lock held or in __init__)."""
        v = self._values
        if getattr(self, "_rtf", None) != v["real_time_factor"]:
            self._reanchor = True
            self._wake.set()
        self._rtf = v["real_time_factor"]
        timeout = v["command_timeout"]
        self._timeout_ticks = math.ceil(timeout * self._rate - 1e-9) if timeout > 0 else 0
        self._voltage_limit = v["voltage_limit"]
        if self._gate is not None:
            self._gate.timeout = v["lockstep_timeout"]
        self._disturbance_limit = v["disturbance_limit"]
        marker_rate = v["marker_rate_hz"]
        self._out.configure(OutputSettings(
            v["joint_name"], v["frame_id"],
            max(1, round(self._rate / marker_rate)) if marker_rate > 0 else 0,
            v["marker_deflection_scale"], v["motor_joint_name"], v["hub_frame_id"]),
            self._model.beam.segments)

    # -- interface --------------------------------------------------------------------------
    def _make_interface(self) -> None:
        """Subscriptions, services and the diagnostics (publications: :attr:`_out`)."""
        # Best effort accepts reliable and best-effort publishers alike; in lock-step a
        # command must never be lost (docs/simulator.md, "Lock-step"): reliable.
        cmd_qos = QoSProfile(depth=QUEUE_DEPTH, reliability=(
            ReliabilityPolicy.RELIABLE if self._gate is not None
            else ReliabilityPolicy.BEST_EFFORT))
        self._command_sub = self.create_subscription(  # the mode's command (one of two)
            Float64, topics.CURRENT_COMMAND if self._current_mode else topics.VOLTAGE,
            self._on_current_command if self._current_mode else self._on_voltage,
            cmd_qos, qos_overriding_options=QOS_OVERRIDES)
        self._entities = [
            ("subscription", self._command_sub),
            ("subscription", self.create_subscription(
                Float64, topics.DISTURBANCE, self._on_disturbance, cmd_qos,
                qos_overriding_options=QOS_OVERRIDES)),
            ("service", self.create_service(Trigger, SERVICE_RESET, self._on_reset)),
            ("service", self.create_service(SetBool, SERVICE_PAUSE, self._on_pause)),
            ("service", self.create_service(Trigger, SERVICE_STEP, self._on_step)),
            # Steady clock: diagnostics report wall-clock behaviour even with use_sim_time.
            ("timer", self.create_timer(DIAGNOSTICS_PERIOD, self._on_diagnostics,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))),
        ]
        self._diag = Diagnostics(self, DIAGNOSTICS_TASK, "viscobeam_ros simulator")

    def _clear_commands(self) -> None:
        """Latched inputs back to zero (lock held or in __init__)."""
        self._voltage = 0.0
        self._disturbance = 0.0
        self._voltage_tick = self._ticks
        self._watchdog_tripped = False
        self._applied = (0.0, 0.0)

    def _command(self, value: float, limit: float, what: str, unit: str) -> float | None:
        """Validate one command: reject non-finite, clip to ``limit``; warn throttled."""
        if not math.isfinite(value):
            self._stats.rejected += 1
            self.get_logger().warn(f"rejected non-finite {what} command {value!r} "
                                   f"({self._stats.rejected} so far)",
                                   throttle_duration_sec=WARN_THROTTLE)
            return None
        if abs(value) > limit:
            self._stats.clipped += 1
            clipped = math.copysign(limit, value)
            self.get_logger().warn(f"{what} command {value:g} {unit} clipped to {clipped:g} "
                                   f"{unit} ({self._stats.clipped} so far)",
                                   throttle_duration_sec=WARN_THROTTLE)
            return clipped
        return value

    def _on_voltage(self, msg: Float64) -> None:
        self._latch(self._command(msg.data, self._voltage_limit, "voltage", "V"))

    def _on_current_command(self, msg: Float64) -> None:
        self._latch(self._command(msg.data, self._model.actuator.current_limit, "current",
                                  "A"))

    def _latch(self, value: float | None) -> None:
        """Latch a valid command of the mode (``_voltage``: V, or A in current mode)."""
        if value is None:
            return
        with self._lock:
            self._voltage = value
            self._voltage_tick = self._ticks
            if self._gate is not None:
                self._gate.command_arrived()
            if self._watchdog_tripped:
                self._watchdog_tripped = False
                self.get_logger().info("commands resumed")

    def _on_disturbance(self, msg: Float64) -> None:
        value = self._command(msg.data, self._disturbance_limit, "disturbance torque", "N m")
        if value is not None:
            with self._lock:
                self._disturbance = value

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        if self.fatal_error is not None:
            response.success = False
            response.message = f"{self.fatal_error}: restart the node"
            return response
        with self._exclusive_state(), self._lock:
            theta = self._values["initial_angle"]
            self._sim = self._make_simulator(self._sim.system,
                                             self._sim.system.rest_state(theta))
            recovered = self._failure is not None
            self._failure = None
            self._clear_commands()
            self._amplifier = self._actuator.new_state()  # commands in its delay line too
            if self._gate is not None:
                self._gate.disarm()
            self._reanchor = True
            t = self._ticks * self._dt
        self._wake.set()
        response.success = True
        response.message = (f"reset to rest at theta = {theta:g} rad, t = {t:.6f} s"
                            + (" (integration resumed)" if recovered else ""))
        self.get_logger().info(response.message)
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        if not request.data and not self._active:
            response.success = False
            response.message = INACTIVE_TEXT
            return response
        # The state lock: a tick in progress finishes first, none starts after the answer.
        with self._exclusive_state(), self._lock:
            self._paused = bool(request.data)
            self._reanchor = True
            t = self._ticks * self._dt
            failure = self._failure
        self._wake.set()
        if self._gate is not None:
            self._gate.wake()
        response.success = True
        response.message = f"{'paused' if request.data else 'running'} at t = {t:.6f} s"
        if failure:
            response.message += f"; integration stopped ({failure}): call ~/reset"
        return response

    def _on_step(self, request: Trigger.Request, response: Trigger.Response):
        with self._exclusive_state():
            with self._lock:
                paused, failure = self._paused, self._failure
            if not self._active:
                response.success = False
                response.message = INACTIVE_TEXT
            elif not paused:
                response.success = False
                response.message = "not paused: call ~/pause with data: true first"
            elif failure is not None:
                response.success = False
                response.message = f"integration stopped ({failure}): call ~/reset"
            else:
                response.success = self._tick(from_loop=False)
                response.message = (f"t = {self._ticks * self._dt:.6f} s" if response.success
                                    else f"integration stopped ({self._failure})")
        return response


class SimulatorNode(SimulationMixin, Node):
    """The simulator: the model core driven at a fixed rate on the ROS graph.

    Parameters
    ----------
    node_name : str, optional
        Node name (default ``viscobeam_simulator``).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``namespace``,
        ``parameter_overrides``, ``cli_args``, ...).

    Raises
    ------
    ParameterError
        If a parameter given at start (params file, ``-p``, ``parameter_overrides``) has the
        wrong type or an invalid value, or the model they describe is inconsistent; the message
        is one line that names the parameter.

    Notes
    -----
    The loop thread starts at the end of the constructor; :meth:`destroy_node` stops it.
    Simulation time is ``ticks * dt`` (``dt = 1 / rate_hz``); every message of one tick
    carries the stamp ``origin + ticks * dt`` where ``origin`` is 0 with ``publish_clock``
    and the node clock's time at start otherwise.
    """

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._setup()
        try:
            self._build()
        except BaseException:  # e.g. SIGINT while the kernel compiles: no thread left over
            self._stop_loop()
            raise


@guarded(NODE_NAME)
def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run viscobeam_ros simulator``; returns the exit status.

    SIGINT and SIGTERM stop the node cleanly (status 0); a bad parameter at start prints one
    line naming it and returns :data:`EXIT_BAD_PARAMETER`.
    """
    return run_simulator(args, "simulator", SimulatorNode,
                         f"Node {NODE_NAME}: HIL simulator of the viscoelastic flexible arm "
                         f"(see docs/simulator.md).")


def run_simulator(args: list[str] | None, executable: str, build: Callable[[], Node],
                  summary: str) -> int:
    """The process of a simulator executable: ``--help``, argument checks, then the node.

    Parameters
    ----------
    args : list of str or None
        Command line (``sys.argv`` if ``None``).
    executable : str
        Name in the usage line.
    build : callable
        Builds the node (:class:`SimulatorNode` or the lifecycle node).
    summary : str
        ``--help``'s description.
    """
    argv = list(sys.argv if args is None else args)
    try:
        plain = plain_arguments(argv)
    except StartupError as exc:  # e.g. a params file that does not parse
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    if any(a in ("-h", "--help") for a in plain):
        print(rp.usage_text(executable, summary, rp.ros_parameters().values()))
        return 0
    if plain:
        print(f"{NODE_NAME}: error: unexpected argument(s) {' '.join(plain)} (parameters go "
              f"after --ros-args, see --help)", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    sys.setswitchinterval(SWITCH_INTERVAL)
    return run_node(argv, NODE_NAME, build, errors=(ParameterError,), poll=IDLE_POLL)


if __name__ == "__main__":
    sys.exit(main())
