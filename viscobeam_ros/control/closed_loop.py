"""The offline closed loop (a controller around the simulator) and manoeuvre metrics.

:func:`closed_loop` runs a reference step through a :class:`~viscobeam_ros.control.
controllers.Controller` and the :class:`~viscobeam_ros.sim.simulator.Simulator` with the
timing of the ROS nodes (zero-order hold at the controller rate); :func:`manoeuvre_metrics`
measures settling, overshoot and residual vibration.  Definitions: docs/control.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, ClassVar, Sequence

import numpy as np

from ..model.system import ArmSystem
from ..sim.actuators import SUPPLY_VOLTAGE_LIMIT, ActuatorModel
from ..sim.sensors import MEASURED_COLUMNS, SensorModel, SensorSample
from ..sim.simulator import Simulator
from .controllers import Controller
from .design import Measurement
from .trajectory import Trajectory

#: Default settling band of :func:`manoeuvre_metrics`, fraction of the step.
DEFAULT_SETTLING_BAND = 0.02
#: Relative tolerance for "the controller period is a whole number of simulator steps".
STEP_RATIO_TOLERANCE = 1e-6
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class ClosedLoopResult:
    """A recorded closed-loop run, one row per simulator step.

    Attributes
    ----------
    t : ndarray, shape (N + 1,)
        Time, s.
    reference, theta, theta_dot, tip_deflection, current, voltage : ndarray, shape (N + 1,)
        Hub-angle reference (rad), hub angle (rad), hub rate (rad/s), tip deflection (m),
        armature current (A) at ``t``, and the voltage (V) held on ``[t, t + dt)``.
    dissipated_energy : ndarray, shape (N + 1,), or None
        Energy dissipated from ``t = 0`` to ``t`` (J: beam damping, armature resistance), as
        the integrator accounts it; only if the run was made with ``track_energy=True``
        (not one of :attr:`COLUMNS`).
    measured : dict or None
        The sensors' samples taken at each ``t`` (:data:`~viscobeam_ros.sim.sensors.
        MEASURED_COLUMNS`; the true values with the models off), in :meth:`columns` after
        :attr:`COLUMNS`.  ``voltage`` is the voltage acting on the arm (after the DAC and
        the delay of the amplifier).
    shaped_reference : ndarray, shape (N + 1,), or None
        With an input shaper on the controller: the shaped reference it tracked at ``t``
        (rad, held between samples), in :meth:`columns` after ``reference``.
    """

    COLUMNS: ClassVar[tuple[str, ...]] = ("t", "reference", "theta", "theta_dot",
                                          "tip_deflection", "current", "voltage")
    UNITS: ClassVar[tuple[str, ...]] = ("s", "rad", "rad", "rad/s", "m", "A", "V")

    t: np.ndarray
    reference: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    tip_deflection: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    dissipated_energy: np.ndarray | None = None
    measured: dict | None = None
    shaped_reference: np.ndarray | None = None

    def table(self) -> np.ndarray:
        """The columns :attr:`COLUMNS` side by side, shape (N + 1, 7)."""
        return np.column_stack([getattr(self, name) for name in self.COLUMNS])

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of :attr:`COLUMNS` by name (for a run table; ``shaped_reference``
        after ``reference`` with a shaper), then the measured ones."""
        columns = {}
        for name in self.COLUMNS:
            columns[name] = getattr(self, name)
            if name == "reference" and self.shaped_reference is not None:
                columns["shaped_reference"] = self.shaped_reference
        return {**columns, **(self.measured or {})}


def controller_steps(controller_period: float, dt: float) -> int:
    """Simulator steps per controller sample, ``period / dt``, checked to be whole.

    Raises
    ------
    ValueError
        If the controller period is not a whole multiple (>= 1) of ``dt``.
    """
    ratio = controller_period / dt
    steps = int(round(ratio))
    if steps < 1 or abs(ratio - steps) > STEP_RATIO_TOLERANCE * ratio:
        raise ValueError(f"the controller period {controller_period:g} s is not a whole "
                         f"multiple of the simulator step dt = {dt:g} s; choose rate_hz so "
                         f"that 1 / (rate_hz dt) is an integer")
    return steps


def closed_loop(system: ArmSystem, controller: Controller, target: float | Trajectory,
                duration: float, dt: float = 1e-3, x0: np.ndarray | None = None,
                measurement_delay: int | Sequence[int] = 0,
                progress: Callable[[int, int], None] | None = None,
                track_energy: bool = False,
                voltage_limit: float = SUPPLY_VOLTAGE_LIMIT) -> ClosedLoopResult:
    """Close ``controller`` around the model: a reference step to ``target`` at ``t = 0``
    (or a trajectory, e.g. :class:`~viscobeam_ros.control.trajectory.MinimumJerk`).

    The timing is the ROS loop's in lock-step (docs/simulator.md, "Lock-step"): the
    :class:`~viscobeam_ros.sim.simulator.Simulator` advances by ``dt``; the sensors
    (``sensors.*`` of ``system.params``) sample every step and publish each sample
    ``sensors.delay_ticks`` steps later; the controller takes every sample stamped on its
    grid (``t = j period``) when it is published, reset with the first one, and its voltage
    is latched from that step on (zero-order hold) through the amplifier (``actuator.*``:
    supply limit, DAC, delay).  No disturbance torque.

    Parameters
    ----------
    system : ArmSystem
        Plant (motor drive).
    controller : Controller
        Reset here (to the initial state) before the run.
    target : float or Trajectory
        Hub-angle reference from ``t = 0``, rad, or the trajectory to track (sampled at the
        controller's sample times).
    duration : float
        Run length, s.
    dt : float, optional
        Simulator step, s (default 1 ms, the simulator node's rate).
    x0 : ndarray, optional
        Initial state (default: rest at ``theta = 0``).
    measurement_delay : int or sequence of int, optional
        The controller sees the state of this many simulator steps earlier (default 0; 1 is
        the sample a ROS controller gets when its timer runs before the measurement of the
        current tick has arrived); a sequence gives the delay of each controller sample
        (at least as many entries as samples).
    progress : callable, optional
        ``progress(done_steps, total_steps)``, called now and then.
    track_energy : bool, optional
        Also record the dissipated energy (the integrator's energy ledger; the trajectory
        is the same either way).
    voltage_limit : float, optional
        The amplifier's supply limit, V (the simulator node's ``voltage_limit``).

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ValueError
        For a drive other than ``"motor"`` or an amplifier in current mode, a
        non-positive duration, a negative delay, or a controller period that is not a
        whole number of steps.
    """
    _check_loop(system, duration)
    every = controller_steps(controller.period, dt)
    n_steps = int(round(duration / dt))
    delays = _sample_delays(measurement_delay, n_steps // every + 1)
    sim = Simulator(system, dt, x0=x0, track_energy=track_energy)
    sensors = SensorModel(system.params.sensors, dt)
    actuator = ActuatorModel(system.params, dt, voltage_limit)
    sensed, amplifier = sensors.new_state(), actuator.new_state()
    _set_target(controller, target)
    rows = np.empty((n_steps + 1, len(ClosedLoopResult.COLUMNS)))
    taken = np.empty((n_steps + 1, len(MEASURED_COLUMNS)))
    lay = system.layout
    gain = system.params.motor.torque_gain
    command, started, report = 0.0, False, max(1, n_steps // 200)
    dissipated = np.empty(n_steps + 1) if track_energy else None
    shaped = np.empty(n_steps + 1) if controller.shaper is not None else None
    for k in range(n_steps + 1):
        x = sim.x
        published = sensors.measure(sensed, x[lay.theta], x[lay.omega], x[lay.tip], x[0])
        taken[k] = sensed.last[1:5]
        if published is not None and published.tick % every == 0:
            sample = _delayed(published, delays[published.tick // every], taken)
            seen = measurement_of(sample, gain)
            if not started:
                controller.reset(seen)
                started = True
            command = controller.update(stamp_seconds(published.tick, dt), seen)
        voltage = actuator.step(amplifier, command)
        rows[k] = (sim.time, controller.reference, x[lay.theta], x[lay.omega], x[lay.tip],
                   x[0], voltage)
        if dissipated is not None:
            dissipated[k] = sim.ledger.dissipated
        if shaped is not None:
            shaped[k] = controller.shaped_reference
        if k < n_steps:
            sim.step((voltage, 0.0))
        if progress is not None and (k % report == 0 or k == n_steps):
            progress(k, n_steps)
    if not started:  # the run ended before the first sample was published
        controller.reset(Measurement.from_state(system, sim.x))
    return ClosedLoopResult(*rows.T, dissipated_energy=dissipated,
                            measured=dict(zip(MEASURED_COLUMNS, taken.T)),
                            shaped_reference=shaped)


def _check_loop(system: ArmSystem, duration: float) -> None:
    """Refuse a plant the controllers cannot drive, or a run of no length (ValueError)."""
    if not system.layout.has_current:
        raise ValueError(f"the controllers drive the motor voltage: system.drive must be "
                         f"'motor', got {system.drive!r}")
    if system.params.actuator.mode != "voltage":
        raise ValueError(f"the controllers command a voltage: actuator.mode must be "
                         f"'voltage', got {system.params.actuator.mode!r}")
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")


def _set_target(controller: Controller, target: float | Trajectory) -> None:
    if hasattr(target, "sample"):
        controller.set_trajectory(target)
    else:
        controller.set_reference(target)


def _delayed(published: SensorSample, extra: int, taken: np.ndarray) -> SensorSample:
    """The sample the controller sees ``extra`` steps before ``published`` (recorded rows
    ``taken`` of the measured columns)."""
    if not extra:
        return published
    tick = max(published.tick - extra, 0)
    return SensorSample(tick, *taken[tick])


def measurement_of(sample: SensorSample, torque_gain: float) -> Measurement:
    """The controller's :class:`Measurement` of a published sample, as the ROS controllers
    read it: the current through the ``joint_states`` effort ``N K_m i`` and back (the
    same float operations, so that offline and ROS runs agree to the last bit)."""
    return Measurement(theta=sample.theta, tip_deflection=sample.tip, theta_dot=sample.omega,
                       current=(torque_gain * sample.current) / torque_gain)


def stamp_seconds(tick: int, dt: float) -> float:
    """Time of tick ``tick`` as a ROS stamp carries it: whole nanoseconds, in s."""
    return round(tick * dt * NS_PER_S) / NS_PER_S


def _sample_delays(delay: int | Sequence[int], samples: int) -> np.ndarray:
    """Per-sample measurement delays (steps, >= 0), shape (samples,)."""
    values = np.asarray(delay)
    if values.dtype == bool or not np.issubdtype(values.dtype, np.integer) \
            or values.ndim > 1 or np.any(values < 0):
        raise ValueError(f"measurement_delay must be an integer number of steps >= 0 or a "
                         f"sequence of them, got {delay!r}")
    if values.ndim == 0:
        return np.full(samples, int(values))
    if values.size < samples:
        raise ValueError(f"measurement_delay has {values.size} entries for {samples} "
                         f"controller samples")
    return values[:samples]


@dataclass(frozen=True)
class ManoeuvreMetrics:
    """Headline numbers of a rest-to-rest manoeuvre (SI units).

    Attributes
    ----------
    target : float
        Hub-angle reference, rad.
    final_theta : float
        Hub angle at the end, rad.
    final_error : float
        ``|final_theta - target| / |step|`` (fraction of the step).
    settling_time : float
        First time from which ``|theta - target| <= band |step|`` to the end, s
        (``nan`` if it never settles).
    overshoot : float
        Largest excursion beyond the target in the step direction, fraction of the step.
    tip_peak : float
        Largest ``|tip deflection|``, m.
    residual_rms : float
        RMS tip deflection for ``t >= residual_from``, m.
    residual_peak : float
        Largest ``|tip deflection|`` for ``t >= residual_from``, m.
    voltage_peak : float
        Largest ``|V|``, V.
    band : float
        Settling band, fraction of the step.
    residual_from : float
        Start of the residual-vibration window, s.
    """

    target: float
    final_theta: float
    final_error: float
    settling_time: float
    overshoot: float
    tip_peak: float
    residual_rms: float
    residual_peak: float
    voltage_peak: float
    band: float
    residual_from: float

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def manoeuvre_metrics(t: np.ndarray, theta: np.ndarray, tip_deflection: np.ndarray,
                      voltage: np.ndarray, target: float, residual_from: float,
                      band: float = DEFAULT_SETTLING_BAND) -> ManoeuvreMetrics:
    """Settling, overshoot, tip and voltage figures of a step from ``theta[0]`` to ``target``.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Increasing sample times, s.
    theta, tip_deflection, voltage : ndarray, shape (N,)
        Hub angle (rad), tip deflection (m) and voltage (V) at ``t``.
    target : float
        Hub-angle reference, rad (different from ``theta[0]``).
    residual_from : float
        Start of the residual-vibration window, s (at least one sample must be in it).
    band : float, optional
        Settling band, fraction of the step (default 2 %).

    Raises
    ------
    ValueError
        For mismatched lengths, a zero step or an empty residual window.
    """
    t, theta, tip, volts = (np.asarray(a, dtype=float) for a in
                            (t, theta, tip_deflection, voltage))
    if not (t.shape == theta.shape == tip.shape == volts.shape) or t.ndim != 1 or t.size < 2:
        raise ValueError(f"t, theta, tip_deflection and voltage must be 1-D of one length "
                         f">= 2, got {t.shape}, {theta.shape}, {tip.shape}, {volts.shape}")
    step = float(target) - theta[0]
    if step == 0.0:
        raise ValueError("target equals the initial hub angle: no step to measure")
    window = t >= residual_from
    if not np.any(window):
        raise ValueError(f"residual_from = {residual_from:g} s is after the last sample "
                         f"(t = {t[-1]:g} s)")
    error = np.abs(theta - target)
    outside = np.nonzero(error > band * abs(step))[0]
    if outside.size == 0:
        settling = float(t[0])
    elif outside[-1] == t.size - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1])
    beyond = (theta - target) * math.copysign(1.0, step)
    return ManoeuvreMetrics(
        target=float(target), final_theta=float(theta[-1]),
        final_error=float(error[-1] / abs(step)), settling_time=settling,
        overshoot=float(max(0.0, beyond.max()) / abs(step)),
        tip_peak=float(np.abs(tip).max()),
        residual_rms=float(np.sqrt(np.mean(tip[window] ** 2))),
        residual_peak=float(np.abs(tip[window]).max()),
        voltage_peak=float(np.abs(volts).max()), band=float(band),
        residual_from=float(residual_from))


def measured_manoeuvre(system: ArmSystem, controller: Controller,
                       reference: float | Trajectory, target: float, duration: float,
                       residual_from: float, dt: float = 1e-3
                       ) -> tuple[ClosedLoopResult, ManoeuvreMetrics]:
    """:func:`closed_loop` to ``reference`` and the :func:`manoeuvre_metrics` of the step
    to ``target`` (residual window from ``residual_from``)."""
    result = closed_loop(system, controller, reference, duration, dt)
    return result, manoeuvre_metrics(result.t, result.theta, result.tip_deflection,
                                     result.voltage, target, residual_from)
