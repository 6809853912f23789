"""The fixed-step simulator and recorded runs.

:class:`Simulator` is the one loop of the offline commands and the ROS node: mutable state
(state vector, step count) around an immutable :class:`~viscobeam_ros.model.system.ArmSystem`,
advanced by exactly ``dt`` per :meth:`Simulator.step` with the input held over the step;
:func:`simulate` records a run (many at once: sim/batch.py).  Timing and integrators:
docs/model.md.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Iterator, Sequence

import numpy as np

from ..model.system import ArmSystem
from .actuators import SUPPLY_VOLTAGE_LIMIT, ActuatorModel
from .integrators import DEFAULT_ENGINE, make_stepper
from .sensors import MEASURED_COLUMNS, SensorModel
from .stepping import StepStatistics
from .signals import InputSignal, sample_inputs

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
#: Rows of a streamed run (:func:`simulate_stream`) per chunk: 2^16 rows of 13 columns are
#: 6.8 MB, few enough to stay in memory and many enough that a chunk costs one call.
STREAM_CHUNK_ROWS = 1 << 16
#: Progress reports per recorded run (the compiled loop returns to Python for each).
PROGRESS_REPORTS = 100
#: Fewest rows between two progress reports.
PROGRESS_MIN_ROWS = 4096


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
    engine : {"compiled", "numpy"}, optional
        The compiled step (default) or the numpy reference (sim/integrators.py ENGINES).
    """

    def __init__(self, system: ArmSystem, dt: float, integrator: str = "auto",
                 substeps: int = 1, x0: np.ndarray | None = None,
                 track_energy: bool = False, engine: str = DEFAULT_ENGINE) -> None:
        self.system = system
        self.stepper = make_stepper(system, dt, integrator, substeps, engine)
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

    def clone(self) -> "Simulator":
        """A simulator of the same system and step, at rest, sharing this one's step
        matrices (and compiled program) but with its own state, memory and ledger."""
        other = object.__new__(Simulator)
        other.system, other.dt, other.track_energy = self.system, self.dt, self.track_energy
        other.stepper = self.stepper.fresh()
        other.reset()
        return other

    def warm_up(self) -> None:
        """Compile the single-step kernel now, on a throw-away copy of the memory, rather
        than in the first :meth:`step` (once per process: numba loads it from its disk
        cache when present; nothing to do on the numpy engine)."""
        if self.stepper.program is not None:
            self.stepper.program.warm_up(self.x)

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
        self._book()
        self.x = x_new
        self.steps += 1
        return x_new

    def _book(self) -> None:
        if self.track_energy:
            flows, ledger = self._flows, self.ledger
            ledger.input_work, ledger.dissipated = flows.input_work, flows.dissipated
            ledger.joint_dissipated = flows.joint
            ledger.friction_dissipated = flows.friction

    def record(self, inputs: np.ndarray, data: np.ndarray, states: np.ndarray,
               last: int, drive: ActuatorModel | None = None) -> None:
        """Record ``len(data)`` rows from the current step on, stepping after each row up to
        step ``last`` (the run's final row only records).

        Parameters
        ----------
        inputs : ndarray, shape (rows, inputs)
            The input held on each row's step (:meth:`RunInputs.inputs`).
        data : ndarray, shape (rows, len(RESULT_COLUMNS) [+ 2 with a flexible joint])
            Filled: :data:`RESULT_COLUMNS` (then :data:`MOTOR_SIDE_COLUMNS`).
        states : ndarray, shape (rows, state size) or (0, state size)
            Filled with the states, unless it has no rows.
        last : int
            Index of the run's last step.
        drive : ActuatorModel, optional
            The current-mode drive: ``inputs[:, 0]`` is then the current command (A) and
            the drive's law gives each step's voltage from the state (one Python step per
            row, each a compiled kernel call).

        Raises
        ------
        IntegrationError
            If a step fails (the simulator stays at the state before it).
        """
        if not self.track_energy:
            raise ValueError("a recorded run needs track_energy=True (it books the energy)")
        rows, first = data.shape[0], self.steps
        steps = min(rows, last - first)
        program = self.stepper.program
        if program is None or drive is not None:
            self._record_stepwise(inputs, data, states, steps, drive)
            return
        x = np.array(self.x, dtype=float)
        taken, failure = program.record(x, inputs, steps, first, data, states)
        self.x = x
        self.steps += taken
        self._book()
        if failure is not None:
            raise failure

    def _record_stepwise(self, inputs: np.ndarray, data: np.ndarray, states: np.ndarray,
                         steps: int, drive: ActuatorModel | None) -> None:
        """:meth:`record` one :meth:`step` per row (the numpy reference, the current-mode
        drive)."""
        system, lay = self.system, self.system.layout
        keep = states.shape[0] > 0
        for k, u in enumerate(inputs):
            x = self.x
            if keep:
                states[k] = x
            if drive is not None:
                u = np.array([drive.drive_voltage(u[0], x[0], x[lay.output_rate]), u[1]])
            voltage, dist = (u[0], u[1]) if lay.has_current else (0.0, 0.0)
            data[k, :len(RESULT_COLUMNS)] = (
                self.time, x[lay.theta], x[lay.omega], x[lay.tip],
                x[0] if lay.has_current else 0.0, voltage, dist, system.hub_torque(x, u),
                system.energy(x), self.ledger.input_work, self.ledger.dissipated)
            if lay.flexible_joint:
                data[k, len(RESULT_COLUMNS):] = x[lay.motor_angle], x[lay.motor_rate]
            if k < steps:
                self.step(u)


class RunInputs:
    """The input and sensor stages of one recorded run, chunk by chunk.

    The signal sampled at each step (held over it), after the actuator of ``system.params``
    (voltage mode: the supply clip, DAC and delay; current mode: the delayed current
    command, which :attr:`drive` turns into each step's voltage); and the sensors' samples
    (:data:`~viscobeam_ros.sim.sensors.MEASURED_COLUMNS`) of the recorded rows.  Chunks
    must be asked for in order; together they give the numbers of one whole-run call.

    Parameters
    ----------
    system : ArmSystem
    signal : InputSignal
    dt : float
        Step, s.
    voltage_limit : float, optional
        Supply limit of the amplifier, V: voltage-mode inputs are clipped to it (default:
        none, the signal is the voltage), the current-mode drive saturates at it (default
        :data:`~viscobeam_ros.sim.actuators.SUPPLY_VOLTAGE_LIMIT`).
    """

    def __init__(self, system: ArmSystem, signal: InputSignal, dt: float,
                 voltage_limit: float | None = None) -> None:
        self.signal, self.dt = signal, dt
        self.actuator: ActuatorModel | None = None
        #: The current-mode drive (``None`` in voltage mode or without a motor).
        self.drive: ActuatorModel | None = None
        if system.layout.has_current:
            current_mode = system.params.actuator.mode == "current"
            limit = voltage_limit if voltage_limit is not None else (
                SUPPLY_VOLTAGE_LIMIT if current_mode else math.inf)
            actuator = ActuatorModel(system.params, dt, limit)
            if not actuator.identity:
                self.actuator, self._actuator_state = actuator, actuator.new_state()
            if current_mode:
                self.drive = actuator
        self.sensors = SensorModel(system.params.sensors, dt)
        self._sensor_state = self.sensors.new_state()

    @property
    def names(self) -> tuple[str, ...]:
        """The columns :meth:`measured` adds."""
        return MEASURED_COLUMNS + ((CURRENT_COMMAND_COLUMN,) if self.drive is not None else ())

    def inputs(self, first: int, rows: int) -> np.ndarray:
        """The inputs held on steps ``first .. first + rows - 1``, shape (rows, inputs)."""
        u = sample_inputs(self.signal, (first + np.arange(rows)) * self.dt, self.dt)
        if self.actuator is not None:
            u[:, 0] = self.actuator.transform(u[:, 0], self._actuator_state)
        return u

    def measured(self, columns: dict[str, np.ndarray],
                 inputs: np.ndarray) -> dict[str, np.ndarray]:
        """The sensors' samples of the recorded rows ``columns`` (the next in the run) and,
        in current mode, the current command of their ``inputs``."""
        out = self.sensors.measure_chunk(self._sensor_state, columns["theta"],
                                         columns["omega"], columns["tip_deflection"],
                                         columns["current"])
        if self.drive is not None:
            out[CURRENT_COMMAND_COLUMN] = np.array(inputs[:, 0])
        return out


@dataclass
class SimulationResult:
    """A recorded run: one row per step, columns :data:`RESULT_COLUMNS`.

    Attributes
    ----------
    data : ndarray, shape (N + 1, len(RESULT_COLUMNS) [+ 2])
        Row ``k`` is the state at ``t_k`` and the input held on ``[t_k, t_k + dt)``; with a
        flexible joint :data:`MOTOR_SIDE_COLUMNS` follow.
    states : ndarray, shape (N + 1, state size), or (0, state size)
        Full state vectors (none kept by :func:`simulate_batch` unless asked).
    """

    data: np.ndarray
    states: np.ndarray
    system: ArmSystem
    dt: float
    integrator: str
    extras: dict[str, StepStatistics] = field(default_factory=dict)
    #: The sensors' samples taken at each row's time (:data:`~viscobeam_ros.sim.sensors.
    #: MEASURED_COLUMNS`, shape (N + 1,) each; the true values with the models off), and
    #: in current mode the current command.
    measured: dict[str, np.ndarray] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        """Column ``name`` of :data:`RESULT_COLUMNS`, shape (N + 1,)."""
        return self.data[:, RESULT_COLUMNS.index(name)]

    def columns(self) -> dict[str, np.ndarray]:
        """Every column of :data:`RESULT_COLUMNS` by name (for a run table), then
        :data:`MOTOR_SIDE_COLUMNS` with a flexible joint."""
        names = RESULT_COLUMNS + (MOTOR_SIDE_COLUMNS if self.system.flexible else ())
        columns = {name: self.data[:, k] for k, name in enumerate(names)}
        columns.update(self.measured)
        return columns

    def power_balance_warning(self) -> str | None:
        """A sentence if the run's relative energy residual exceeds
        :data:`ENERGY_RESIDUAL_BOUND`, else ``None``."""
        return power_balance_warning(self.summary())

    def summary(self) -> dict[str, float]:
        """Headline numbers: final angle and rate, peak tip deflection, energy balance (see
        :class:`RunSummary`)."""
        summary = RunSummary()
        summary.add(self.columns())
        return summary.result()


def power_balance_warning(summary: dict[str, float]) -> str | None:
    """A sentence if a run's relative energy residual (its :meth:`RunSummary.result`)
    exceeds :data:`ENERGY_RESIDUAL_BOUND`, else ``None``."""
    residual = summary["energy_residual_relative"]
    if residual <= ENERGY_RESIDUAL_BOUND:
        return None
    return (f"the power balance misses by {residual:.2e} of the run's energy (bound "
            f"{ENERGY_RESIDUAL_BOUND:g}): the step or the integrator does not resolve "
            f"this run; reduce the step or use --integrator midpoint")


class RunSummary:
    """The headline numbers of a run, accumulated over its rows in order (one or many
    chunks of columns): final angle and rate, peak tip deflection, energy balance."""

    def __init__(self) -> None:
        self._first: dict[str, float] | None = None
        self._last: dict[str, float] = {}
        self._peak = (-1.0, 0.0, 0.0)        # |tip|, tip, t
        self._energy_scale = 0.0

    def add(self, columns: dict[str, np.ndarray]) -> None:
        """Take the next rows (columns by name, as :meth:`SimulationResult.columns`)."""
        if len(columns["t"]) == 0:
            return
        if self._first is None:
            self._first = {name: float(values[0]) for name, values in columns.items()}
        self._last = {name: float(values[-1]) for name, values in columns.items()}
        tip = columns["tip_deflection"]
        k = int(np.argmax(np.abs(tip)))
        if abs(tip[k]) > self._peak[0]:
            self._peak = (abs(float(tip[k])), float(tip[k]), float(columns["t"][k]))
        self._energy_scale = max(self._energy_scale, float(np.abs(columns["energy"]).max()))

    def result(self) -> dict[str, float]:
        """The numbers (keys as before: ``t_end``, ``theta_end``, ..., ``energy_residual``,
        ``energy_residual_relative``)."""
        first, last = self._first, self._last
        if first is None:
            raise ValueError("a run summary needs at least one row")
        residual = (last["energy"] - first["energy"] - last["input_work"]
                    + last["dissipated_energy"])
        scale = max(self._energy_scale, last["input_work"], 1e-300)
        return {"t_end": last["t"], "theta_end": last["theta"], "omega_end": last["omega"],
                "tip_peak": self._peak[1], "tip_peak_time": self._peak[2],
                "tip_end": last["tip_deflection"],
                "energy_start": first["energy"], "energy_end": last["energy"],
                "input_work": last["input_work"],
                "dissipated_energy": last["dissipated_energy"],
                "energy_residual": float(residual),
                "energy_residual_relative": float(abs(residual) / scale)}


def _check_duration(duration: float) -> None:
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")


def _recorded_width(system: ArmSystem) -> int:
    """Columns the recording loop writes: :data:`RESULT_COLUMNS` and the motor side."""
    return len(RESULT_COLUMNS) + (len(MOTOR_SIDE_COLUMNS) if system.flexible else 0)


def _chunk_rows(total: int, progress: Callable[[int, int], None] | None, limit: int) -> int:
    """Rows per call of the recording loop: at most ``limit``, and small enough for
    :data:`PROGRESS_REPORTS` reports if someone watches."""
    if progress is None:
        return limit
    return max(1, min(limit, max(PROGRESS_MIN_ROWS, total // PROGRESS_REPORTS)))


def simulate(system: ArmSystem, signal: InputSignal, duration: float, dt: float,
             integrator: str = "auto", substeps: int = 1,
             x0: np.ndarray | None = None,
             progress: Callable[[int, int], None] | None = None,
             engine: str = DEFAULT_ENGINE,
             voltage_limit: float | None = None) -> SimulationResult:
    """Run ``system`` for ``duration`` s driven by ``signal(t)`` (sampled at each ``t_k``).

    The whole loop -- steps and every recorded column -- runs in the compiled kernel
    (sim/kernels.py) unless ``engine="numpy"``, the central-difference scheme or the
    current-mode drive ask for one step per row (the same numbers to rounding).  The
    actuator and the sensors act as :class:`RunInputs` says: the ``measured_*`` columns are
    the samples taken at each row's time; in current mode the signal's first input is the
    current command (A).

    Parameters
    ----------
    progress : callable, optional
        Called as ``progress(done_steps, total_steps)`` now and then.
    engine : {"compiled", "numpy"}, optional
        See :class:`Simulator`.
    voltage_limit : float, optional
        See :class:`RunInputs`.

    Returns
    -------
    SimulationResult
    """
    _check_duration(duration)
    sim = Simulator(system, dt, integrator, substeps, x0, track_energy=True, engine=engine)
    n_steps = int(round(duration / sim.dt))
    run_inputs = RunInputs(system, signal, sim.dt, voltage_limit)
    inputs = run_inputs.inputs(0, n_steps + 1)
    states = np.empty((n_steps + 1, system.layout.size))
    data = np.empty((n_steps + 1, _recorded_width(system)))
    rows = _chunk_rows(n_steps + 1, progress, n_steps + 1)
    for first in range(0, n_steps + 1, rows):
        end = min(first + rows, n_steps + 1)
        sim.record(inputs[first:end], data[first:end], states[first:end], n_steps,
                   run_inputs.drive)
        if progress is not None:
            progress(end - 1, n_steps)
    return _result(sim, data, states, integrator, run_inputs, inputs)


def _result(sim: Simulator, data: np.ndarray, states: np.ndarray, integrator: str,
            run_inputs: RunInputs, inputs: np.ndarray) -> SimulationResult:
    """The recorded run with its measured columns."""
    result = SimulationResult(data, states, sim.system, sim.dt, integrator,
                              {"stats": sim.stepper.stats})
    result.measured = run_inputs.measured(result.columns(), inputs)
    return result


class StreamedRun:
    """A recorded run handed over in chunks of rows (:func:`simulate_stream`): iterate
    :meth:`chunks` once; then :attr:`summary` holds the run's :class:`RunSummary`."""

    def __init__(self, sim: Simulator, run_inputs: RunInputs, n_steps: int, chunk_rows: int,
                 progress: Callable[[int, int], None] | None) -> None:
        self.simulator = sim
        self.steps = n_steps
        self.summary = RunSummary()
        self._inputs, self._progress = run_inputs, progress
        self._rows = _chunk_rows(n_steps + 1, progress, chunk_rows)
        self._no_states = np.empty((0, sim.system.layout.size))

    @property
    def names(self) -> tuple[str, ...]:
        """Column names of every chunk."""
        extra = MOTOR_SIDE_COLUMNS if self.simulator.system.flexible else ()
        return RESULT_COLUMNS + extra + self._inputs.names

    def chunks(self, ahead: bool = False) -> Iterator[dict[str, np.ndarray]]:
        """Yield the run's rows as ``{column name: values}``.

        Parameters
        ----------
        ahead : bool, optional
            Step the next chunk in a worker thread while the caller works on this one (the
            compiled loop releases the GIL): for a caller that writes each chunk.  The
            chunks are the same, bit for bit; a chunk's arrays are then reused by the chunk
            after the next, without it by the next one: copy what you keep.  (Off by
            default: the hand-over costs ~0.3 ms a chunk, more than a caller that only
            looks at the chunks saves.)

        Raises
        ------
        IntegrationError
            If a step fails (the rows before it have been yielded).
        """
        total = self.steps + 1
        buffers = [np.empty((min(self._rows, total), _recorded_width(self.simulator.system)))
                   for _ in range(2 if ahead else 1)]
        starts = range(0, total, self._rows)
        with (ThreadPoolExecutor(max_workers=1, thread_name_prefix="viscobeam-run")
              if ahead else contextlib.nullcontext()) as pool:
            # the worker steps in the caller's context: numpy's errstate is a context variable
            context, pending = contextvars.copy_context(), None
            for k, first in enumerate(starts):
                if pending is None:
                    columns = self._chunk(first, buffers[0])
                else:
                    columns = pending.result()
                if pool is not None and k + 1 < len(starts):
                    pending = pool.submit(context.run, self._chunk, starts[k + 1],
                                          buffers[(k + 1) % 2])
                self.summary.add(columns)
                if self._progress is not None:
                    self._progress(first + len(columns["t"]) - 1, self.steps)
                yield columns

    def _chunk(self, first: int, data: np.ndarray) -> dict[str, np.ndarray]:
        """Record the rows from step ``first`` on into ``data`` (as many as are left)."""
        sim, rows = self.simulator, min(data.shape[0], self.steps + 1 - first)
        inputs = self._inputs.inputs(first, rows)
        sim.record(inputs, data[:rows], self._no_states, self.steps, self._inputs.drive)
        columns = {name: data[:rows, k] for k, name in enumerate(self.names[:data.shape[1]])}
        columns.update(self._inputs.measured(columns, inputs))
        return columns


def simulate_stream(system: ArmSystem, signal: InputSignal, duration: float, dt: float,
                    integrator: str = "auto", substeps: int = 1,
                    x0: np.ndarray | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    engine: str = DEFAULT_ENGINE,
                    chunk_rows: int = STREAM_CHUNK_ROWS,
                    voltage_limit: float | None = None) -> StreamedRun:
    """:func:`simulate` that keeps only ``chunk_rows`` rows at a time (no states): for
    runs too long to hold, written as they go (``io/tables.py: write_table`` takes the
    chunks).  Parameters as :func:`simulate`."""
    _check_duration(duration)
    sim = Simulator(system, dt, integrator, substeps, x0, track_energy=True, engine=engine)
    return StreamedRun(sim, RunInputs(system, signal, sim.dt, voltage_limit),
                       int(round(duration / sim.dt)), int(chunk_rows), progress)
