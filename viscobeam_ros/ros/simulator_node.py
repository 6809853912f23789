"""ROS 2 hardware-in-the-loop simulator node of the viscoelastic flexible arm.

``ros2 run viscobeam_ros simulator`` starts :class:`SimulatorNode`: the ROS-free core
(:class:`~viscobeam_ros.rig.core.SimulatorCore`) stepped at a fixed rate by its loop
(:class:`~viscobeam_ros.rig.loop.LoopRunner`, a thread on absolute deadlines), the motor
voltage taken from ``motor/voltage`` and the sensors published every tick; this module
translates messages, parameters and services to the core's API.  Topics, services,
parameters, threads and timing: docs/simulator.md.
"""

from __future__ import annotations

import difflib
import os
import sys
import time
import traceback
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
from ..rig.core import (NS as _NS, Answer, Prepared, Publication, RigSettings, SimulatorCore,
                        Stall, check_model)
from ..rig.loop import IDLE_POLL, LoopRunner
from . import parameters as rp
from .diagnostics import QOS_OVERRIDE_PREFIX, QOS_OVERRIDES, Diagnostics
from .process import (DEBUG_VARIABLE, EXIT_BAD_PARAMETER, StartupError, guarded,
                      plain_arguments, run_node)
from .sim_outputs import OutputSettings, SimulatorOutputs
from .sim_status import WARN_THROTTLE, diagnostics_status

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
#: Python thread switch interval set by main(): lets the loop thread take the GIL from the
#: executor thread within this time (the default, 5 ms, would be 5 ticks of jitter).
SWITCH_INTERVAL = 2.5e-4
#: Parameters rclpy declares itself, and override prefixes that are not parameters of ours
#: (QoS overrides of entities this node does not have may be meant for another node).
_FOREIGN_PARAMETERS = ("use_sim_time", "start_type_description_service")
_FOREIGN_PREFIXES = (QOS_OVERRIDE_PREFIX,)


@dataclass
class _Prepared:
    """A parameter change built by the on-set callback, applied by the post-set one."""

    changes: dict[str, Any]
    rebuild: list[str]
    core: Prepared | None = None


class _NodeEvents:
    """The core's and the loop's events as the node's log lines (each kind at a call site
    of its own, so that each is throttled on its own)."""

    def __init__(self, node: SimulationNode) -> None:
        self._node = node
        self._log = node.get_logger()

    def building(self, model: ArmParameters, settings: RigSettings) -> None:
        self._log.info(f"building the model: n = {model.beam.segments} segments, "
                       f"{settings.integrator} integrator (the step kernel compiles unless "
                       f"numba's cache has it)")

    def command_rejected(self, what: str, value: float, count: int) -> None:
        self._log.warn(f"rejected non-finite {what} command {value!r} ({count} so far)",
                       throttle_duration_sec=WARN_THROTTLE)

    def command_clipped(self, what: str, value: float, clipped: float, unit: str,
                        count: int) -> None:
        self._log.warn(f"{what} command {value:g} {unit} clipped to {clipped:g} {unit} "
                       f"({count} so far)", throttle_duration_sec=WARN_THROTTLE)

    def watchdog_tripped(self, timeout: float) -> None:
        topic = topics.CURRENT_COMMAND if self._node.core.current_mode else topics.VOLTAGE
        self._log.warn(f"watchdog: no valid {topic} command for {timeout:g} s of simulation "
                       f"time; command 0")

    def commands_resumed(self) -> None:
        self._log.info("commands resumed")

    def integration_stopped(self, failure: str) -> None:
        self._log.error(f"integration stopped: {failure}; the last finite state is kept, "
                        f"call ~/reset to recover")

    def tick_failed(self, failure: str, exc: BaseException) -> None:
        self._log.error(f"{failure}; integration stopped, call ~/reset to recover (run with "
                        f"VISCOBEAM_DEBUG=1 for details)")
        if os.environ.get(DEBUG_VARIABLE, "") not in ("", "0"):
            self._log.error("".join(traceback.format_exception(exc)).rstrip())

    def loop_failed(self, failure: str) -> None:
        self._log.error(f"{failure}; the simulation has stopped, the process ends with "
                        f"status 1")
        try:
            self._node._on_diagnostics()  # the ERROR status now, not at the next period
        except Exception as late:  # noqa: BLE001 - the node is going away
            self._log.debug(f"diagnostics after the failure: {late!r}")

    def lockstep_missed(self, timeout: float, missed: int) -> None:
        self._log.warn(f"lock-step: no command within lockstep_timeout {timeout:g} s; the "
                       f"held one acts ({missed} missed)", throttle_duration_sec=WARN_THROTTLE)

    def lockstep_stalled(self, stall: Stall) -> None:
        self._log.warn(self._node.stall_text(stall), throttle_duration_sec=WARN_THROTTLE)

    def still_stopping(self) -> None:
        self._log.warn("stopping: waiting for the loop thread to finish its tick")


class SimulationNode:
    """The simulator on any rclpy node class (plain or lifecycle): a
    :class:`~viscobeam_ros.rig.core.SimulatorCore` ticked by a
    :class:`~viscobeam_ros.rig.loop.LoopRunner`, translated to and from ROS here.

    :meth:`_setup` declares the parameters; :meth:`_build` makes the core, the interface and
    the loop; :meth:`_teardown` undoes :meth:`_build`.  The core ticks only while active
    (always for :class:`SimulatorNode`; between activate and deactivate for the lifecycle
    node).
    """

    #: Whether the core starts active (the lifecycle node's starts inactive).
    _starts_active = True

    # -- phases -----------------------------------------------------------------------------
    def _setup(self) -> None:
        """Every parameter declared with its descriptor (no core yet)."""
        self._params = rp.ros_parameters()
        self._core: SimulatorCore | None = None
        self._loop: LoopRunner | None = None
        self._entities: list[tuple[str, Any]] = []
        self._out: SimulatorOutputs | None = None
        self._diag: Diagnostics | None = None
        self._values = self._declare_parameters()
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

    def _build(self, create_publisher: Callable | None = None,
               destroy_publisher: Callable | None = None) -> None:
        """Core, interface, first publication, loop thread (from the parameters).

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
        events = _NodeEvents(self)
        self._core = core = SimulatorCore(self._model_of(values), RigSettings.of(values),
                                          events, active=self._starts_active)
        self._rate = core.rate
        self._origin_ns = 0 if values["publish_clock"] else self.get_clock().now().nanoseconds
        self._out = SimulatorOutputs(self, values["publish_clock"], create_publisher,
                                     destroy_publisher)
        self._configure_outputs()
        self._make_interface()
        self._out.publish_description(core.model)
        self._loop = LoopRunner(core, self._send, self._paths_now, events)
        with core.state_lock:
            self._loop.send(core.publication(core.simulator.x, np.zeros(2), 0))
        self._loop.start()
        self.get_logger().info(
            f"simulating n = {core.model.beam.segments} segments at {core.rate} Hz "
            f"(dt = {core.dt:g} s, {core.simulator.stepper.name} integrator, "
            f"substeps {values['substeps']}), "
            f"real_time_factor {values['real_time_factor']:g}"
            f"{', paused' if core.paused else ''}, {core.model.actuator.mode} mode"
            + (f", lock-step every {core.gate.period} ticks" if core.gate else ""))
        if values["real_time_factor"] != 1.0 and not values["publish_clock"]:
            self.get_logger().warn("real_time_factor != 1 without publish_clock: nodes on "
                                   "the wall clock will see stamps drift from their time")

    def _teardown(self) -> None:
        """Stop and join the loop thread, then destroy the interface (the parameters
        stay)."""
        self._stop_loop()
        if self._core is None:
            return
        for kind, handle in self._entities:
            getattr(self, f"destroy_{kind}")(handle)
        self._entities = []
        for part in (self._out, self._diag):
            if part is not None:
                part.destroy()
        self._out = self._diag = None
        with self._core.state_lock, self._core.lock:
            self._core = None

    def _stop_loop(self) -> None:
        if self._loop is not None:
            self._loop.stop()
            self._loop = None

    def _model_of(self, values: dict[str, Any]) -> ArmParameters:
        """The model the model keys among ``values`` describe."""
        return ArmParameters().with_values(
            {k: v for k, v in values.items() if self._params[k].model})

    # -- public helpers ---------------------------------------------------------------------
    @property
    def core(self) -> SimulatorCore:
        """The simulator core (configured lifecycle node; always for the plain node)."""
        if self._core is None:
            raise RuntimeError("the simulator is not configured")
        return self._core

    @property
    def loop(self) -> LoopRunner | None:
        """The loop runner while the loop exists, else ``None``."""
        return self._loop

    @property
    def built(self) -> bool:
        """``True`` once the model and the interface exist (a lifecycle node: configured)."""
        return self._core is not None

    @property
    def fatal_error(self) -> str | None:
        """Why the loop thread ended (it failed outside a tick), or ``None``; the process
        exits with status 1 when it is set (:func:`~viscobeam_ros.ros.process.run_node`)."""
        core = self._core
        return None if core is None else core.fatal_error

    @property
    def dt(self) -> float:
        """Simulation time step, s."""
        return self.core.dt

    @property
    def ticks(self) -> int:
        """Ticks integrated since start (simulation time is ``ticks * dt``)."""
        return self.core.ticks

    @property
    def state(self) -> np.ndarray:
        """Copy of the current state vector ``[i, theta, w, theta_dot, w_dot]``."""
        return self.core.state

    @property
    def layout(self):
        """:class:`~viscobeam_ros.model.system.StateLayout` of :attr:`state`."""
        return self.core.layout

    @property
    def latched_input(self) -> tuple[float, float]:
        """Latched (validated, clipped) commands ``(voltage V, disturbance N m)``; in
        current mode ``(current command A, disturbance N m)``."""
        return self.core.latched_input

    @property
    def paused(self) -> bool:
        """Whether the loop is paused."""
        return self.core.paused

    @property
    def failure(self) -> str | None:
        """Why integration stopped (non-finite state), or ``None`` while it runs."""
        return self.core.failure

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

    def stall_text(self, stall: Stall | None = None) -> str | None:
        """What a stalled lock-step wait waits for (one line), or ``None`` (no stall:
        :meth:`~viscobeam_ros.rig.core.SimulatorCore.stall`)."""
        stall = self.core.stall() if stall is None else stall
        if stall is None:
            return None
        writers = self._command_sub.get_publisher_count()
        until = "for ever (lockstep_timeout 0)" if not stall.timeout else \
            f"until lockstep_timeout {stall.timeout:g} s"
        return (f"lock-step: waiting {stall.waited:.1f} s at the command instant t = "
                f"{stall.instant * self.core.dt:.6f} s (tick {stall.instant}) for a command "
                f"on {self._command_sub.topic_name} from a controller running with "
                f"lockstep:=true ({writers} publisher(s) of it matched); waiting {until}")

    def destroy_node(self) -> None:
        """Stop the loop thread, then destroy the node."""
        if hasattr(self, "_loop"):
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
        settings = RigSettings.of({**self._values, **changes})
        model_changes = {k: v for k, v in changes.items() if self._params[k].model}
        rebuild = [k for k in changes if self._params[k].policy == rp.REBUILD]
        core = self._core
        base = core.model if core is not None else self._model_of(self._values)
        model = base.with_values(model_changes) if model_changes else base
        if core is None:  # checked now, used when a lifecycle node is configured
            if model_changes or rebuild:
                check_model(model, settings, bool(rebuild))
            return _Prepared(changes, rebuild)
        return _Prepared(changes, rebuild, core.prepare(model, settings, bool(model_changes),
                                                        bool(rebuild)))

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
            if self._core is not None:
                self._core.fail(text)
            self.get_logger().error(f"{text}; integration stopped, call ~/reset")
            return
        for key, value in prepared.changes.items():
            what = "model rebuilt at the current state" if key in prepared.rebuild else \
                rp.POLICY_TEXT[self._params[key].policy]
            self.get_logger().info(f"parameter {key} = {value!r} ({what})")

    def _swap(self, prepared: _Prepared) -> None:
        """Apply prepared values (at a tick boundary: the core takes the state lock)."""
        if prepared.core is None:  # a lifecycle node before configure: used at configure
            self._values.update(prepared.changes)
            return

        def outputs() -> None:
            self._values.update(prepared.changes)
            self._configure_outputs()
            self._out.publish_description(prepared.core.model)
        self.core.swap(prepared.core, outputs)

    def _configure_outputs(self) -> None:
        """The live parameters of the publications (state lock held, or at build)."""
        v = self._values
        marker_rate = v["marker_rate_hz"]
        self._out.configure(OutputSettings(
            v["joint_name"], v["frame_id"],
            max(1, round(self._rate / marker_rate)) if marker_rate > 0 else 0,
            v["marker_deflection_scale"], v["motor_joint_name"], v["hub_frame_id"]),
            self.core.model.beam.segments)

    # -- interface --------------------------------------------------------------------------
    def _make_interface(self) -> None:
        """Subscriptions, services and the diagnostics (publications: :attr:`_out`)."""
        core = self.core
        # Best effort accepts reliable and best-effort publishers alike; in lock-step a
        # command must never be lost (docs/simulator.md, "Lock-step"): reliable.
        cmd_qos = QoSProfile(depth=QUEUE_DEPTH, reliability=(
            ReliabilityPolicy.RELIABLE if core.gate is not None
            else ReliabilityPolicy.BEST_EFFORT))
        self._command_sub = self.create_subscription(  # the mode's command (one of two)
            Float64, topics.CURRENT_COMMAND if core.current_mode else topics.VOLTAGE,
            self._on_command, cmd_qos, qos_overriding_options=QOS_OVERRIDES)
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

    def _paths_now(self) -> tuple[int, ...]:
        """Matched readers of the awaited topics and matched writers of the command."""
        return self._out.readers() + (self._command_sub.get_publisher_count(),)

    def _send(self, publication: Publication) -> None:
        """Publish one tick's outputs with its stamps (state lock held)."""
        sample = publication.sample
        sample_stamp = divmod(self.stamp_ns(sample.tick), _NS) if sample is not None else (0, 0)
        self._out.publish(self._core.simulator.system, publication.x, publication.u,
                          publication.tick, *divmod(self.stamp_ns(publication.tick), _NS),
                          sample, sample_stamp, publication.sensors)

    def _on_command(self, msg: Float64) -> None:
        self.core.command(msg.data)

    def _on_disturbance(self, msg: Float64) -> None:
        self.core.disturbance(msg.data)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        return self._answer(self.core.reset(), response, log=True)

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        return self._answer(self.core.pause(bool(request.data)), response)

    def _on_step(self, request: Trigger.Request, response: Trigger.Response):
        return self._answer(self._loop.step(), response)

    def _answer(self, answer: Answer, response, log: bool = False):
        """Fill a service response from the core's answer (a success logged with ``log``)."""
        response.success, response.message = answer
        if log and answer.success:
            self.get_logger().info(answer.message)
        return response

    def _on_diagnostics(self) -> None:
        """Publish the status on ``/diagnostics`` (:mod:`~viscobeam_ros.ros.sim_status`)."""
        status = self.core.status(time.monotonic_ns())
        level, message, values, overruns = diagnostics_status(status, self.core.dt,
                                                              self._rate, self.stall_text())
        if overruns is not None:
            self.get_logger().warn(overruns, throttle_duration_sec=WARN_THROTTLE)
        self._diag.publish(level, message, values)


class SimulatorNode(SimulationNode, Node):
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
