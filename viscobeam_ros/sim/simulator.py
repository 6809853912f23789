"""The fixed-step simulator and recorded runs.

:class:`Simulator` is the one loop of the offline commands and the ROS node: mutable state
(state vector, step count) around an immutable :class:`~viscobeam_ros.model.system.ArmSystem`,
advanced by exactly ``dt`` per :meth:`Simulator.step` with the input held over the step;
:func:`simulate` records a run.  Timing and integrators: docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..model.system import ArmSystem
from .actuators import SUPPLY_VOLTAGE_LIMIT, ActuatorModel
from .integrators import make_stepper
from .sensors import SensorModel
from .signals import InputSignal, held_input

#: A run whose power balance ``E - E_0 - W_in + D`` misses by more than this fraction of its
#: energy scale is not resolved by its step or integrator and is reported (CLI warning, node
#: diagnostics).  Measured at dt = 1 ms: 1e-15..1e-8 for damped runs, up to 2e-5 for
#: undamped ones (the bounded O(dt^2) energy oscillation, docs/model.md); 2e-2 for the
#: exponential integrator chosen by hand at eta = 1e15 Pa s, where it loses accuracy.  With
#: payload, flexible joint, joint damping and friction: 1e-13..2e-10 (docs/validation.md).
ENERGY_RESIDUAL_BOUND = 1e-4

#: Columns of a recorded run (CSV header), all SI.
RESULT_COLUMNS = ("t", "theta", "omega", "tip_deflection", "current", "voltage",
                  "disturbance_torque", "hub_torque", "energy", "input_work",
                  "dissipated_energy")
RESULT_UNITS = ("s", "rad", "rad/s", "m", "A", "V", "N m", "N m", "J", "J", "J")


#: Columns added to a run's table with a flexible joint (motor-side angle and rate).
MOTOR_SIDE_COLUMNS = ("motor_angle", "motor_rate")
MOTOR_SIDE_UNITS = ("rad", "rad/s")
#: Column added in current mode (``actuator.mode: current``): the current command, A.
CURRENT_COMMAND_COLUMN = "current_command"


@dataclass
class EnergyLedger:
    """Energy book-keeping: ``E - E_0 = input_work - dissipated`` up to the integrator's
    error (the flows come from the integrator, see ``enable_energy_ledger``);
    ``joint_dissipated`` and ``friction_dissipated`` are the joint damper's and the
    friction's parts of ``dissipated``."""

    initial: float = 0.0
    input_work: float = 0.0
    dissipated: float = 0.0
    joint_dissipated: float = 0.0
    friction_dissipated: float = 0.0

    def residual(self, energy: float) -> float:
        """Balance error ``E - E_0 - W_in + D`` in J."""
        return energy - self.initial - self.input_work + self.dissipated


class Simulator:
    """Fixed-step simulation of an :class:`ArmSystem` (mutable state, immutable model).

    Parameters
    ----------
    system : ArmSystem
        The model.
    dt : float
        Step, s.
    integrator : str, optional
        One of :data:`~viscobeam_ros.sim.integrators.INTEGRATORS`; ``"auto"`` (default) is
        the exponential integrator for small ``n`` and the implicit midpoint rule above.
    substeps : int, optional
        Integrator substeps per step.
    x0 : ndarray, optional
        Initial state (default: rest).
    track_energy : bool, optional
        Keep an :class:`EnergyLedger` (costs three energy evaluations per step).
    """

    def __init__(self, system: ArmSystem, dt: float, integrator: str = "auto",
                 substeps: int = 1, x0: np.ndarray | None = None,
                 track_energy: bool = False) -> None:
        self.system = system
        self.stepper = make_stepper(system, dt, integrator, substeps)
        self.dt = self.stepper.dt
        self.track_energy = track_energy
        self.reset(x0)

    def reset(self, x0: np.ndarray | None = None) -> None:
        """Back to ``x0`` (default: rest) at ``t = 0``."""
        x = self.system.rest_state() if x0 is None else np.array(x0, dtype=float)
        if x.shape != (self.system.layout.size,):
            raise ValueError(f"x0 must have shape ({self.system.layout.size},), "
                             f"got {x.shape}")
        self.x = x
        self.steps = 0
        self.ledger = EnergyLedger(initial=self.system.energy(x))
        if self.track_energy:
            self._flows = self.stepper.enable_energy_ledger()

    @property
    def time(self) -> float:
        """Simulation time ``steps * dt``, s."""
        return self.steps * self.dt

    def step(self, u: Sequence[float] | np.ndarray) -> np.ndarray:
        """Advance by ``dt`` with ``u`` held; returns the new state.

        Raises
        ------
        IntegrationError
            If the state would become non-finite (the state is kept as it was).
        """
        x_new = self.stepper.advance(self.x, u)
        if self.track_energy:
            flows, ledger = self._flows, self.ledger
            ledger.input_work, ledger.dissipated = flows.input_work, flows.dissipated
            ledger.joint_dissipated = flows.joint
            ledger.friction_dissipated = flows.friction
        self.x = x_new
        self.steps += 1
        return x_new


@dataclass
class SimulationResult:
    """A recorded run: one row per step, columns :data:`RESULT_COLUMNS`.

    Attributes
    ----------
    data : ndarray, shape (N + 1, len(RESULT_COLUMNS))
        Row ``k`` is the state at ``t_k`` and the input held on ``[t_k, t_k + dt)``.
    states : ndarray, shape (N + 1, state size)
        Full state vectors.
    """

    data: np.ndarray
    states: np.ndarray
    system: ArmSystem
    dt: float
    integrator: str
    extras: dict = field(default_factory=dict)
    #: The sensors' samples taken at each row's time (:data:`~viscobeam_ros.sim.sensors.
    #: MEASURED_COLUMNS`, shape (N + 1,) each; the true values with the models off), and
    #: in current mode the current command.
    measured: dict = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        """Column ``name`` of :data:`RESULT_COLUMNS`, shape (N + 1,)."""
        return self.data[:, RESULT_COLUMNS.index(name)]

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of :data:`RESULT_COLUMNS` by name (for a run table), then
        :data:`MOTOR_SIDE_COLUMNS` with a flexible joint."""
        columns = {name: self.data[:, k] for k, name in enumerate(RESULT_COLUMNS)}
        lay = self.system.layout
        if lay.flexible_joint:
            columns["motor_angle"] = self.states[:, lay.motor_angle]
            columns["motor_rate"] = self.states[:, lay.motor_rate]
        columns.update(self.measured)
        return columns

    def power_balance_warning(self) -> str | None:
        """A sentence if the run's relative energy residual exceeds
        :data:`ENERGY_RESIDUAL_BOUND`, else ``None``."""
        residual = self.summary()["energy_residual_relative"]
        if residual <= ENERGY_RESIDUAL_BOUND:
            return None
        return (f"the power balance misses by {residual:.2e} of the run's energy (bound "
                f"{ENERGY_RESIDUAL_BOUND:g}): the step or the integrator does not resolve "
                f"this run; reduce the step or use --integrator midpoint")

    def summary(self) -> dict[str, float]:
        """Headline numbers: final angle and rate, peak tip deflection, energy balance."""
        tip = self.column("tip_deflection")
        energy = self.column("energy")
        residual = (energy[-1] - energy[0] - self.column("input_work")[-1]
                    + self.column("dissipated_energy")[-1])
        scale = max(abs(energy).max(), self.column("input_work")[-1], 1e-300)
        k = int(np.argmax(np.abs(tip)))
        return {"t_end": float(self.column("t")[-1]),
                "theta_end": float(self.column("theta")[-1]),
                "omega_end": float(self.column("omega")[-1]),
                "tip_peak": float(tip[k]), "tip_peak_time": float(self.column("t")[k]),
                "tip_end": float(tip[-1]),
                "energy_start": float(energy[0]), "energy_end": float(energy[-1]),
                "input_work": float(self.column("input_work")[-1]),
                "dissipated_energy": float(self.column("dissipated_energy")[-1]),
                "energy_residual": float(residual),
                "energy_residual_relative": float(abs(residual) / scale)}


def simulate(system: ArmSystem, signal: InputSignal, duration: float, dt: float,
             integrator: str = "auto", substeps: int = 1,
             x0: np.ndarray | None = None,
             progress: Callable[[int, int], None] | None = None,
             voltage_limit: float | None = None) -> SimulationResult:
    """Run ``system`` for ``duration`` s driven by ``signal(t)`` (sampled at each ``t_k``).

    The actuator (``actuator.*`` of ``system.params``, motor drive) acts on the input
    samples: in voltage mode its DAC and delay transform the whole voltage sequence before
    the loop; in current mode the signal's first input is the current command (A) and the
    drive's law gives the voltage of every step.  After the loop the sensors
    (``sensors.*``) add the ``measured_*`` columns (:data:`~viscobeam_ros.sim.sensors.
    MEASURED_COLUMNS`, the samples taken at each row's time).

    Parameters
    ----------
    progress : callable, optional
        Called as ``progress(done_steps, total_steps)`` now and then.
    voltage_limit : float, optional
        Supply limit of the amplifier, V: voltage-mode inputs are clipped to it (default:
        none, the signal is the voltage), the current-mode drive saturates at it (default
        :data:`~viscobeam_ros.sim.actuators.SUPPLY_VOLTAGE_LIMIT`).

    Returns
    -------
    SimulationResult
    """
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
    sim = Simulator(system, dt, integrator, substeps, x0, track_energy=True)
    n_steps = int(round(duration / sim.dt))
    lay = system.layout
    states = np.empty((n_steps + 1, lay.size))
    data = np.empty((n_steps + 1, len(RESULT_COLUMNS)))
    every = max(1, n_steps // 200)
    inputs, drive = _actuated_inputs(system, signal, n_steps, sim.dt, voltage_limit)
    for k in range(n_steps + 1):
        t = sim.time
        u = inputs[k]
        x = sim.x
        if drive is not None:  # current mode: the drive's voltage for this step
            u = np.array([drive.drive_voltage(u[0], x[0], x[lay.output_rate]), u[1]])
            inputs[k, 0] = u[0]
        states[k] = x
        voltage, dist = (u[0], u[1]) if lay.has_current else (0.0, 0.0)
        data[k] = (t, x[lay.theta], x[lay.omega], x[lay.tip],
                   x[0] if lay.has_current else 0.0, voltage, dist,
                   system.hub_torque(x, u), system.energy(x), sim.ledger.input_work,
                   sim.ledger.dissipated)
        if k < n_steps:
            sim.step(u)
        if progress is not None and (k % every == 0 or k == n_steps):
            progress(k, n_steps)
    result = SimulationResult(data, states, system, sim.dt, integrator,
                              {"stats": sim.stepper.stats})
    result.measured = SensorModel(system.params.sensors, sim.dt).measure_run(
        *(result.column(c) for c in ("theta", "omega", "tip_deflection", "current")))
    if drive is not None:
        result.measured[CURRENT_COMMAND_COLUMN] = drive.transform(
            [held_input(signal, k * sim.dt, sim.dt)[0] for k in range(n_steps + 1)])
    return result


def _actuated_inputs(system: ArmSystem, signal: InputSignal, n_steps: int, dt: float,
                     voltage_limit: float | None) -> tuple[np.ndarray, ActuatorModel | None]:
    """The input held on each step, shape (n_steps + 1, inputs), after the voltage-mode
    actuator; and the current-mode drive (``None`` in voltage mode or without a motor),
    whose first input column is then the (delayed) current command."""
    inputs = np.array([held_input(signal, k * dt, dt) for k in range(n_steps + 1)], dtype=float)
    if not system.layout.has_current:
        return inputs, None
    current_mode = system.params.actuator.mode == "current"
    limit = voltage_limit if voltage_limit is not None else (
        SUPPLY_VOLTAGE_LIMIT if current_mode else math.inf)
    actuator = ActuatorModel(system.params, dt, limit)
    if not actuator.identity:
        inputs[:, 0] = actuator.transform(inputs[:, 0])
    return inputs, actuator if current_mode else None
