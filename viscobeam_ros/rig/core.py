"""The simulator core without ROS: plant, sensors, actuator, command latch, tick, reset, pause,
the lock-step gate and the status numbers.

:class:`SimulatorCore` is what the simulator nodes (``viscobeam_ros/ros/simulator_node.py``)
translate messages, parameters and services into; :class:`~viscobeam_ros.rig.loop.LoopRunner`
ticks it.  Locks, commands, the watchdog and failures: docs/simulator.md, "How the loop is
driven" and "Failures, start-up errors, signals".
"""

from __future__ import annotations

import math
import threading
from contextlib import contextmanager
from dataclasses import dataclass, fields
from typing import Any, Callable, Iterator, Mapping, NamedTuple, Protocol

import numpy as np

from ..model.arrays import FloatArray
from ..model.parameters import ArmParameters
from ..model.system import ArmSystem, StateLayout
from ..sim.actuators import ActuatorModel
from ..sim.integrators import IntegrationError, make_stepper
from ..sim.sensors import SensorModel, SensorSample
from ..sim.simulator import Simulator
from .lockstep import LockstepGate
from .loop_stats import LoopCounters, LoopStats, LoopWindow

#: Lock-step: a command instant waited for longer than this (wall time, s) is a stall, said
#: in a warning (throttled) and in the diagnostics status; a round trip to a running
#: lock-step controller takes 1-5 ms here.
STALL_AFTER = 1.0
#: Answer of a resume or a step while the core is inactive (a lifecycle node, inactive).
INACTIVE_TEXT = "inactive: activate the node first (lifecycle transition activate)"
#: Slack (in ticks) when ``command_timeout`` is turned into ticks: 0.01 s at 1 kHz is 10.
_TICKS_ROUNDING = 1e-9
NS = 1_000_000_000


@dataclass(frozen=True)
class RigSettings:
    """The run settings of the core (validated values, named as the node's parameters).

    Attributes
    ----------
    rate_hz : int
        Tick rate, Hz (``dt = 1 / rate_hz``).
    integrator : str
        Integrator name (:data:`~viscobeam_ros.sim.integrators.INTEGRATORS`).
    substeps : int
        Integrator substeps per tick.
    initial_angle : float
        Hub angle of the rest state at start and reset, rad.
    start_paused : bool
        Whether the core starts paused.
    real_time_factor : float
        Simulated seconds per wall second; 0 runs as fast as possible.
    command_timeout : float
        Simulation seconds without a valid command after which it is 0 (0: never), s.
    voltage_limit : float
        Bound of the voltage command, V.
    disturbance_limit : float
        Bound of the disturbance torque command, N m.
    publish_every : int
        Unpaced: publish the per-tick outputs every this many ticks.
    lockstep : bool
        Wait at every command instant for its command.
    lockstep_period : int
        Ticks between command instants.
    lockstep_timeout : float
        Wall seconds to wait for a command (0: for ever), s.
    """

    rate_hz: int
    integrator: str
    substeps: int
    initial_angle: float
    start_paused: bool
    real_time_factor: float
    command_timeout: float
    voltage_limit: float
    disturbance_limit: float
    publish_every: int
    lockstep: bool
    lockstep_period: int
    lockstep_timeout: float

    @classmethod
    def of(cls, values: Mapping[str, Any]) -> RigSettings:
        """The settings among ``values`` (a mapping of more names, e.g. every parameter)."""
        return cls(**{f.name: values[f.name] for f in fields(cls)})


class Answer(NamedTuple):
    """The outcome of a request (reset, pause, step): whether it was done, and one line."""

    success: bool
    message: str


class Publication(NamedTuple):
    """What one tick publishes: state ``x``, input ``u`` (V or A, N m), the tick, the sensor
    sample due now (or ``None``) and whether the per-tick topics are due."""

    x: FloatArray
    u: FloatArray
    tick: int
    sample: SensorSample | None
    sensors: bool = True


class Stall(NamedTuple):
    """A stalled lock-step wait: seconds waited (wall), the command instant (tick) and the
    ``lockstep_timeout`` (s, 0: for ever)."""

    waited: float
    instant: int
    timeout: float


class GateCounts(NamedTuple):
    """Counters of the lock-step gate (docs/simulator.md, "Diagnostics keys")."""

    awaiting: bool
    waits: int
    missed: int
    resent: int
    waited_ns: int


class CoreStatus(NamedTuple):
    """The status numbers, read in one go (:meth:`SimulatorCore.status`); SI units."""

    ticks: int
    paused: bool
    failure: str | None
    active: bool
    fatal: str | None
    applied: tuple[float, float]
    rtf: float
    watchdog: bool
    theta: float
    omega: float
    tip: float
    mean_iterations: float
    unconverged: int
    window: LoopWindow
    counters: LoopCounters
    mode: str
    ideal: bool
    lockstep: GateCounts | None


class RigEvents(Protocol):
    """What the core reports as it happens (the node turns each into one log line)."""

    def building(self, model: ArmParameters, settings: RigSettings) -> None:
        """The model is valid; its simulator (step kernel) is made now."""

    def command_rejected(self, what: str, value: float, count: int) -> None:
        """A non-finite command ``value`` was refused (``count`` so far)."""

    def command_clipped(self, what: str, value: float, clipped: float, unit: str,
                        count: int) -> None:
        """A command was clipped to its limit (``count`` so far)."""

    def watchdog_tripped(self, timeout: float) -> None:
        """No valid command for ``timeout`` s of simulation time: a non-zero one is now 0."""

    def commands_resumed(self) -> None:
        """A valid command arrived after the watchdog tripped."""

    def integration_stopped(self, failure: str) -> None:
        """The state became non-finite (``failure`` says where); the last finite is kept."""


def sensor_extra(system: ArmSystem, x: FloatArray) -> tuple[float, float, float] | None:
    """What ``joint_states`` carries besides the measured channels, taken with the sample
    (and delayed with it): a flexible joint's motor-side angle (rad) and rate (rad/s) and the
    joint torque on the hub (N m; ideal: no second encoder is modelled); ``None`` for a rigid
    joint."""
    lay = system.layout
    if not lay.flexible_joint:
        return None
    return (float(x[lay.motor_angle]), float(x[lay.motor_rate]), system.joint_torque(x))


def check_model(model: ArmParameters, settings: RigSettings, rebuild: bool) -> None:
    """Check what a core would make of ``model`` without making it (raises ParameterError or
    ValueError): the system, and with ``rebuild`` the step (central-difference has no Coulomb
    step)."""
    system = ArmSystem(model, drive="motor")
    if rebuild:
        make_stepper(system, 1.0 / settings.rate_hz, settings.integrator, settings.substeps)


@dataclass
class Prepared:
    """Values built by :meth:`SimulatorCore.prepare`, swapped in by
    :meth:`SimulatorCore.swap`."""

    settings: RigSettings
    model: ArmParameters
    simulator: Simulator | None = None
    actuator: ActuatorModel | None = None


class SimulatorCore:
    """The simulated rig: model, motor drive, sensors, latched commands, tick, lock-step gate.

    Parameters
    ----------
    model : ArmParameters
        The model (``ParameterError`` names an inconsistent key).
    settings : RigSettings
        Rate, integrator, limits, pacing, lock-step.
    events : RigEvents
        Told of rejected and clipped commands, the watchdog, integration failures.
    active : bool, optional
        Whether the core may tick from the start (a lifecycle node starts inactive).

    Notes
    -----
    Locks: :attr:`state_lock` guards the simulation (simulator, actuator and sensor states,
    the publication order) and is held for a whole tick (:meth:`exclusive` takes it from
    outside the loop thread); :attr:`lock` guards commands, flags and counters and is only
    ever held briefly; the order is always state lock, then :attr:`lock`.
    """

    # The command latch (:meth:`_clear_commands` sets it): the mode's command (V or A), the
    # disturbance (N m), the tick of the last valid command, the watchdog, the last input.
    _voltage: float
    _disturbance: float
    _voltage_tick: int
    _watchdog_tripped: bool
    _applied: tuple[float, float]

    def __init__(self, model: ArmParameters, settings: RigSettings, events: RigEvents,
                 active: bool = True) -> None:
        system = ArmSystem(model, drive="motor")  # ParameterError names the key
        #: Commands, flags and counters (held briefly).
        self.lock = threading.RLock()
        #: The simulation (held for a whole tick).
        self.state_lock = threading.Lock()
        self._state_wanted = threading.Event()
        self._changed = threading.Event()
        self._events = events
        self.model = model
        self.settings = settings
        self.rate = settings.rate_hz
        self.dt = 1.0 / self.rate
        self.current_mode = model.actuator.mode == "current"
        self.actuator = ActuatorModel(model, self.dt, settings.voltage_limit)
        self._amplifier = self.actuator.new_state()
        self.sensors = SensorModel(model.sensors, self.dt)
        self._sensed = self.sensors.new_state()
        #: The lock-step gate, or ``None`` when not in lock-step.
        self.gate = LockstepGate(self.lock, settings.lockstep_period,
                                 settings.lockstep_timeout) if settings.lockstep else None
        events.building(model, settings)
        self.simulator = self._make_simulator(system, system.rest_state(settings.initial_angle),
                                              settings)
        self._ticks = 0
        self._paused = settings.start_paused
        self._active = active
        self._failure: str | None = None
        self._fatal: str | None = None
        self._reanchor = True
        #: Loop and command counters (written under :attr:`lock`).
        self.stats = LoopStats()
        #: The last publication made (lock-step re-sends it).
        self.last_publication: Publication | None = None
        self._rtf: float | None = None
        self._apply_settings(settings)
        self._clear_commands()

    # -- state --------------------------------------------------------------------------------
    @property
    def ticks(self) -> int:
        """Ticks integrated (simulation time is ``ticks * dt``, s)."""
        with self.lock:
            return self._ticks

    @property
    def state(self) -> FloatArray:
        """Copy of the state vector ``[i, theta, w, theta_dot, w_dot]`` (SI units)."""
        with self.exclusive():
            x: FloatArray = self.simulator.x.copy()
        return x

    @property
    def layout(self) -> StateLayout:
        """:class:`~viscobeam_ros.model.system.StateLayout` of :attr:`state`."""
        return self.simulator.system.layout

    @property
    def latched_input(self) -> tuple[float, float]:
        """Latched (validated, clipped) commands ``(voltage V, disturbance N m)``; in current
        mode ``(current command A, disturbance N m)``."""
        with self.lock:
            return self._voltage, self._disturbance

    @property
    def applied(self) -> tuple[float, float]:
        """Input of the last tick ``(motor voltage V, disturbance N m)``."""
        with self.lock:
            return self._applied

    @property
    def paused(self) -> bool:
        """Whether the loop is paused (``step`` still ticks)."""
        with self.lock:
            return self._paused

    @property
    def active(self) -> bool:
        """Whether the core may tick (a lifecycle node: between activate and deactivate)."""
        with self.lock:
            return self._active

    @property
    def failure(self) -> str | None:
        """Why integration stopped, or ``None`` while it runs."""
        with self.lock:
            return self._failure

    @property
    def fatal_error(self) -> str | None:
        """Why the loop itself ended (:meth:`fail_fatal`), or ``None``."""
        with self.lock:
            return self._fatal

    @contextmanager
    def exclusive(self) -> Iterator[None]:
        """Take the state lock from outside the loop thread.

        An unpaced loop re-takes the lock right after releasing it, so a plain ``acquire``
        could wait for a long time; :meth:`state_wanted` makes the loop step aside.
        """
        self._state_wanted.set()
        with self.state_lock:
            self._state_wanted.clear()
            yield

    def state_wanted(self) -> bool:
        """Whether someone waits in :meth:`exclusive` (the loop then steps aside)."""
        return self._state_wanted.is_set()

    def notify(self) -> None:
        """Wake :meth:`wait_change` (pause, reset, a new pace, activation, stop)."""
        self._changed.set()

    def wait_change(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for :meth:`notify` (then cleared)."""
        self._changed.wait(timeout)
        self._changed.clear()

    # -- commands -----------------------------------------------------------------------------
    def command(self, value: float) -> None:
        """Latch the mode's command (voltage V, or current A in current mode): a non-finite
        value is refused, one beyond the limit clipped (both counted and reported)."""
        if self.current_mode:
            checked = self._checked(value, self.model.actuator.current_limit, "current", "A")
        else:
            checked = self._checked(value, self._voltage_limit, "voltage", "V")
        if checked is None:
            return
        with self.lock:
            self._voltage = checked
            self._voltage_tick = self._ticks
            if self.gate is not None:
                self.gate.command_arrived()
            if self._watchdog_tripped:
                self._watchdog_tripped = False
                self._events.commands_resumed()

    def disturbance(self, value: float) -> None:
        """Latch the disturbance torque command (N m), refused or clipped as :meth:`command`."""
        checked = self._checked(value, self._disturbance_limit, "disturbance torque", "N m")
        if checked is not None:
            with self.lock:
                self._disturbance = checked

    def _checked(self, value: float, limit: float, what: str, unit: str) -> float | None:
        """``value`` clipped to ``limit``, or ``None`` when it is not finite."""
        if not math.isfinite(value):
            self.stats.rejected += 1
            self._events.command_rejected(what, value, self.stats.rejected)
            return None
        if abs(value) > limit:
            self.stats.clipped += 1
            clipped = math.copysign(limit, value)
            self._events.command_clipped(what, value, clipped, unit, self.stats.clipped)
            return clipped
        return value

    def _clear_commands(self) -> None:
        """Latched inputs back to zero (lock held or in __init__)."""
        self._voltage = 0.0
        self._disturbance = 0.0
        self._voltage_tick = self._ticks
        self._watchdog_tripped = False
        self._applied = (0.0, 0.0)

    # -- the tick -----------------------------------------------------------------------------
    def advance(self, from_loop: bool) -> Publication | None:
        """One tick (state lock held): latch the input, step by dt, sample the sensors.

        Returns what to publish, or ``None`` without ticking: after an integration failure
        (a non-finite state stops integration, reported) and -- ``from_loop`` -- when paused,
        inactive or while a lock-step command is awaited.
        """
        with self.lock:
            if self._failure is not None or (from_loop and (
                    self._paused or not self._active
                    or (self.gate is not None and self.gate.awaiting))):
                return None
            k = self._ticks
            command = self._voltage
            if self._timeout_ticks and k - self._voltage_tick >= self._timeout_ticks:
                if not self._watchdog_tripped and command != 0.0:
                    self._events.watchdog_tripped(self.settings.command_timeout)
                self._watchdog_tripped = True
                command = self._voltage = 0.0
            disturbance = self._disturbance
        acting = self.actuator.step(self._amplifier, command)
        sim = self.simulator
        if self.current_mode:
            lay = sim.system.layout
            acting = self.actuator.drive_voltage(acting, sim.x[0], sim.x[lay.output_rate])
        u = np.array([acting, disturbance])
        try:
            x = sim.step(u)
        except IntegrationError as exc:
            with self.lock:
                self._failure = f"{exc} at t = {k * self.dt:.6f} s"
            self._events.integration_stopped(self._failure)
            return None
        with self.lock:
            self._ticks = k + 1
            self._applied = (float(u[0]), float(u[1]))
        return self.publication(x, u, k + 1, self._sensors_due(k + 1))

    def publication(self, x: FloatArray, u: FloatArray, tick: int,
                    sensors: bool = True) -> Publication:
        """Sample the sensors at tick ``tick`` (state lock held) and arm the lock-step gate
        for the sample due now: the publication of the tick, kept as
        :attr:`last_publication`.  ``sensors=False`` leaves out the per-tick topics (the
        sensors are still sampled: their delay line runs on every tick)."""
        system = self.simulator.system
        lay = system.layout
        sample = self.sensors.measure(self._sensed, x[lay.theta], x[lay.omega], x[lay.tip],
                                      x[0], sensor_extra(system, x))
        if self.gate is not None:
            with self.lock:  # before publishing: the answer may come at once
                self.gate.arm(None if sample is None else sample.tick)
        self.last_publication = Publication(x, u, tick, sample, sensors)
        return self.last_publication

    def _sensors_due(self, tick: int) -> bool:
        """Whether tick ``tick`` publishes the per-tick topics: every tick when paced or in
        lock-step, every ``publish_every``-th when unpaced."""
        every = self.settings.publish_every
        return (every == 1 or self.gate is not None or self.settings.real_time_factor != 0.0
                or tick % every == 0)

    def fail(self, text: str) -> str:
        """Stop integration with the reason ``text`` (a tick or a swap that raised)."""
        with self.lock:
            self._failure = text
        return text

    def fail_fatal(self, text: str) -> None:
        """The loop itself ended (``text``): integration stopped, reset refused."""
        with self.lock:
            self._failure = text
            self._fatal = text

    # -- the loop's view ----------------------------------------------------------------------
    def runnable(self) -> bool:
        """Whether the loop may tick now (not paused, failed or inactive)."""
        with self.lock:
            return not self._paused and self._failure is None and self._active

    def schedule(self) -> tuple[bool, bool, int, float]:
        """``(runnable, re-anchor, ticks, period ns)`` for the loop's pacing; the re-anchor
        request (pause, reset, a new pace) is taken by the call."""
        with self.lock:
            runnable = not self._paused and self._failure is None and self._active
            reanchor = self._reanchor or not runnable
            self._reanchor = False
            rtf = self.settings.real_time_factor
            period = NS / self.rate / rtf if rtf > 0 else 0.0
            return runnable, reanchor, self._ticks, period

    def request_reanchor(self) -> None:
        """Make the loop pace on from now (a lock-step wait, a slip)."""
        with self.lock:
            self._reanchor = True

    def stall(self) -> Stall | None:
        """A stalled lock-step wait, or ``None``: not in lock-step, nothing awaited, waiting
        less than :data:`STALL_AFTER`, or not running (paused, failed, inactive)."""
        gate = self.gate
        if gate is None:
            return None
        with self.lock:
            waited = gate.waiting_for()
            if (waited < STALL_AFTER or self._paused or self._failure is not None
                    or not self._active or gate.instant is None):
                return None
            return Stall(waited, gate.instant, gate.timeout)

    # -- requests -----------------------------------------------------------------------------
    def reset(self) -> Answer:
        """Back to rest at ``initial_angle`` (time goes on), commands cleared, a stopped
        integration resumed; refused after :meth:`fail_fatal`."""
        fatal = self.fatal_error
        if fatal is not None:
            return Answer(False, f"{fatal}: restart the node")
        with self.exclusive(), self.lock:
            theta = self.settings.initial_angle
            system = self.simulator.system
            self.simulator = self._make_simulator(system, system.rest_state(theta),
                                                  self.settings)
            recovered = self._failure is not None
            self._failure = None
            self._clear_commands()
            self._amplifier = self.actuator.new_state()  # commands in its delay line too
            if self.gate is not None:
                self.gate.disarm()
            self._reanchor = True
            t = self._ticks * self.dt
        self.notify()
        return Answer(True, f"reset to rest at theta = {theta:g} rad, t = {t:.6f} s"
                      + (" (integration resumed)" if recovered else ""))

    def pause(self, paused: bool) -> Answer:
        """Pause or resume (resuming is refused while inactive); a tick in progress finishes
        first, none starts after the answer."""
        if not paused and not self.active:
            return Answer(False, INACTIVE_TEXT)
        with self.exclusive(), self.lock:
            self._paused = paused
            self._reanchor = True
            t = self._ticks * self.dt
            failure = self._failure
        self.notify()
        if self.gate is not None:
            self.gate.wake()
        message = f"{'paused' if paused else 'running'} at t = {t:.6f} s"
        if failure:
            message += f"; integration stopped ({failure}): call ~/reset"
        return Answer(True, message)

    def step_refusal(self) -> str | None:
        """Why a single step is refused now (inactive, not paused, failed), or ``None``."""
        with self.lock:
            if not self._active:
                return INACTIVE_TEXT
            if not self._paused:
                return "not paused: call ~/pause with data: true first"
            if self._failure is not None:
                return f"integration stopped ({self._failure}): call ~/reset"
        return None

    def set_active(self, active: bool) -> None:
        """Let the loop tick or not; deactivating waits for a tick in progress."""
        if active:
            with self.lock:
                self._active = True
                self._reanchor = True
            self.notify()
            return
        with self.exclusive(), self.lock:
            self._active = False

    # -- settings and rebuilds ------------------------------------------------------------------
    def prepare(self, model: ArmParameters, settings: RigSettings, model_changed: bool,
                rebuild: bool) -> Prepared:
        """Build what new settings and model need, outside the locks (the loop ticks on):
        the actuator for a new model or voltage limit, the simulator (compiled) for a
        rebuild.  Raises ParameterError or ValueError for what cannot be built."""
        prepared = Prepared(settings, model)
        if model_changed or settings.voltage_limit != self._voltage_limit:
            prepared.actuator = ActuatorModel(model, self.dt, settings.voltage_limit)
        if not (model_changed or rebuild):
            return prepared
        system = ArmSystem(model, drive="motor") if model_changed else self.simulator.system
        if rebuild:  # at rest for now; swapped in at the state of the tick it follows
            prepared.simulator = self._make_simulator(system, system.rest_state(), settings)
        return prepared

    def swap(self, prepared: Prepared, also: Callable[[], None] | None = None) -> None:
        """Swap in what :meth:`prepare` built, between two ticks; ``also()`` runs under the
        same locks (the node's outputs)."""
        with self.exclusive(), self.lock:
            self.model = prepared.model
            if prepared.simulator is not None:
                prepared.simulator.reset(self.simulator.x)
                self.simulator = prepared.simulator
            if prepared.actuator is not None:
                self.actuator = prepared.actuator
            self._apply_settings(prepared.settings)
            if also is not None:
                also()

    def _apply_settings(self, settings: RigSettings) -> None:
        """Take the live settings (lock held or in __init__)."""
        self.settings = settings
        if self._rtf != settings.real_time_factor:
            self._reanchor = True
            self.notify()
        self._rtf = settings.real_time_factor
        timeout = settings.command_timeout
        self._timeout_ticks = (math.ceil(timeout * self.rate - _TICKS_ROUNDING)
                               if timeout > 0 else 0)
        self._voltage_limit = settings.voltage_limit
        if self.gate is not None:
            self.gate.timeout = settings.lockstep_timeout
        self._disturbance_limit = settings.disturbance_limit

    def _make_simulator(self, system: ArmSystem, x0: FloatArray,
                        settings: RigSettings) -> Simulator:
        """The simulator, its step kernel compiled (or loaded from the disk cache) here, not
        in the loop thread's first tick."""
        sim = Simulator(system, self.dt, settings.integrator, settings.substeps, x0)
        sim.warm_up()
        return sim

    # -- status -------------------------------------------------------------------------------
    def status(self, now_ns: int) -> CoreStatus:
        """The status numbers in one go (state lock, then :attr:`lock`); the loop statistics
        window ends at ``now_ns`` (monotonic ns) and the next one starts."""
        with self.exclusive(), self.lock:
            x = self.simulator.x
            lay = self.simulator.system.layout
            iterations = self.simulator.stepper.stats
            gate = self.gate
            counts = None if gate is None else GateCounts(
                gate.awaiting, gate.waits, gate.missed, gate.resent, gate.waited_ns)
            return CoreStatus(
                self._ticks, self._paused, self._failure, self._active, self._fatal,
                self._applied, self.settings.real_time_factor, self._watchdog_tripped,
                float(x[lay.theta]), float(x[lay.omega]), float(x[lay.tip]),
                iterations.mean_iterations, iterations.unconverged,
                self.stats.take(now_ns, self._ticks, self.dt), self.stats.snapshot(),
                self.model.actuator.mode, self.sensors.ideal, counts)
