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
from ..sim.simulator import Simulator
from .controllers import Controller
from .design import Measurement

#: Default settling band of :func:`manoeuvre_metrics`, fraction of the step.
DEFAULT_SETTLING_BAND = 0.02
#: Relative tolerance for "the controller period is a whole number of simulator steps".
STEP_RATIO_TOLERANCE = 1e-6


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

    def table(self) -> np.ndarray:
        """The columns :attr:`COLUMNS` side by side, shape (N + 1, 7)."""
        return np.column_stack([getattr(self, name) for name in self.COLUMNS])

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of :attr:`COLUMNS` by name (for a run table)."""
        return {name: getattr(self, name) for name in self.COLUMNS}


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


def closed_loop(system: ArmSystem, controller: Controller, target: float, duration: float,
                dt: float = 1e-3, x0: np.ndarray | None = None,
                measurement_delay: int | Sequence[int] = 0,
                progress: Callable[[int, int], None] | None = None,
                track_energy: bool = False) -> ClosedLoopResult:
    """Close ``controller`` around the model: a reference step to ``target`` at ``t = 0``.

    The :class:`~viscobeam_ros.sim.simulator.Simulator` advances by ``dt``; every
    ``period / dt`` steps the controller is given the (noise-free) measurement of the state
    and its voltage is held until its next sample (zero-order hold).  No disturbance torque.

    Parameters
    ----------
    system : ArmSystem
        Plant (motor drive).
    controller : Controller
        Reset here (to the initial state) before the run.
    target : float
        Hub-angle reference from ``t = 0``, rad.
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

    Returns
    -------
    ClosedLoopResult

    Raises
    ------
    ValueError
        For a drive other than ``"motor"``, a non-positive duration, a negative delay, or a
        controller period that is not a whole number of steps.
    """
    if not system.layout.has_current:
        raise ValueError(f"the controllers drive the motor voltage: system.drive must be "
                         f"'motor', got {system.drive!r}")
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    every = controller_steps(controller.period, dt)
    n_steps = int(round(duration / dt))
    delays = _sample_delays(measurement_delay, n_steps // every + 1)
    sim = Simulator(system, dt, x0=x0, track_energy=track_energy)
    controller.reset(Measurement.from_state(system, sim.x))
    controller.set_reference(target)
    rows = np.empty((n_steps + 1, len(ClosedLoopResult.COLUMNS)))
    lay = system.layout
    voltage = 0.0
    report = max(1, n_steps // 200)
    states = np.empty((n_steps + 1, lay.size))
    dissipated = np.empty(n_steps + 1) if track_energy else None
    for k in range(n_steps + 1):
        x = states[k] = sim.x
        if k % every == 0:
            seen = states[max(k - delays[k // every], 0)]
            voltage = controller.update(sim.time, Measurement.from_state(system, seen))
        rows[k] = (sim.time, controller.reference, x[lay.theta], x[lay.omega], x[lay.tip],
                   x[0], voltage)
        if dissipated is not None:
            dissipated[k] = sim.ledger.dissipated
        if k < n_steps:
            sim.step((voltage, 0.0))
        if progress is not None and (k % report == 0 or k == n_steps):
            progress(k, n_steps)
    return ClosedLoopResult(*rows.T, dissipated_energy=dissipated)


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
