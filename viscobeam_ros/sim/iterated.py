"""The iterated stepper: a linear step map iterated on the rotational force (any map).

Subclasses choose the map: sim/midpoint.py, sim/exponential.py.  The iteration, its
predictor and stopping test, and the set-valued friction step: docs/model.md,
"Integrators".
"""

from __future__ import annotations

import copy
import math
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from ..model.arrays import FloatArray
from ..model.system import ArmSystem
from .compiled import CompiledProgram
from .stepping import (_STICK, _STOP, DEFAULT_ENGINE, DEFAULT_MAX_ITERATIONS,
                       DEFAULT_TOLERANCE, ENGINES, EnergyFlows, IntegrationError,
                       StepStatistics, _banded_velocity_gain, _check_step, _Rollback,
                       _StepMap, _StructuredEvaluator, _TabulatedEvaluator, failure_message)

#: What :meth:`_IteratedStepper._save_step` keeps: the force and the previous force, then
#: the counters and the flows (:meth:`_Rollback._save`).
_StepSaved: TypeAlias = "tuple[FloatArray, FloatArray, StepStatistics, EnergyFlows | None]"


class _IteratedStepper(_Rollback):
    """Fixed-step integrator: a linear step map iterated on the rotational force.

    Subclasses choose the map (:meth:`_build`).  One iteration evaluates the map with the
    current force guess and recomputes the force at the resulting midpoint state; the
    predictor extrapolates the force from the last two steps, so one iteration per step is
    typical.  The iteration is converged when the velocity change the last force update can
    cause is below ``tol * (1 + |theta_dot|)``.
    """

    name = ""
    order = 2

    def __init__(self, system: ArmSystem, dt: float, substeps: int = 1,
                 tol: float = DEFAULT_TOLERANCE,
                 max_iterations: int = DEFAULT_MAX_ITERATIONS, solver: str = "auto",
                 engine: str = DEFAULT_ENGINE) -> None:
        dt, substeps = _check_step(dt, substeps)
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
        #: ``"compiled"`` (the step program in sim/kernels.py) or ``"numpy"`` (the reference).
        self.engine = engine
        self.system = system
        self.dt = dt
        self.substeps = substeps
        self.tol = tol
        self.max_iterations = max_iterations
        self.stats = StepStatistics()
        #: Set-valued friction: each step resolves stick, stop or slip (docs/model.md).
        self._friction = system.set_valued_friction and system.drive != "prescribed"
        step_map, solver = self._build(system, dt / substeps, solver)
        self._eval: _TabulatedEvaluator | _StructuredEvaluator
        if solver == "dense":
            self._eval = _TabulatedEvaluator(step_map, self._friction)
        elif solver == "banded":
            self._eval = _StructuredEvaluator(step_map, self._friction)
        else:
            raise ValueError(f"solver must be auto, dense or banded, got {solver!r}")
        self.solver = solver
        self._map = step_map
        # velocity change per unit force change: bounds the iteration error from |dF|
        self._gain = (self._eval.velocity_gain() if isinstance(self._eval, _TabulatedEvaluator)
                      else _banded_velocity_gain(step_map))
        self._mobility = 1.0
        if self._friction:
            # end rate of the gearbox output per unit friction torque (> 0)
            friction = self._eval.friction
            assert friction is not None      # evaluator built with it (self._friction)
            self._mobility = float(friction[step_map.out_rate])
        self._force = np.zeros(system.layout.coordinates)
        self._force_old = self._force
        self._z = np.empty(step_map.nx + step_map.nu)
        self._omega = system.layout.omega
        self.flows: EnergyFlows | None = None
        #: The compiled step program (``None`` on the numpy engine; the
        #: :class:`~viscobeam_ros.sim.stepper.Stepper` protocol).
        self.program: CompiledProgram | None = None
        if engine == "compiled":
            self.program = CompiledProgram(self)

    def enable_energy_ledger(self) -> EnergyFlows:
        """Start accumulating :class:`EnergyFlows` (in :attr:`flows`) at every substep."""
        self.flows = EnergyFlows()
        if self.program is not None:
            self.program.flows[:] = 0.0
        return self.flows

    def fresh(self) -> "_IteratedStepper":
        """A stepper of the same matrices (and compiled program) with its own memory: no
        force history, counters or ledger (as just built)."""
        other = copy.copy(self)
        other.stats = StepStatistics()
        other.flows = None
        other._force = np.zeros(self.system.layout.coordinates)
        other._force_old = other._force
        other._z = np.empty_like(self._z)
        if self.program is not None:
            other.program = self.program.fresh(other)
        return other

    def _build(self, system: ArmSystem, h: float, solver: str) -> tuple[_StepMap, str]:
        raise NotImplementedError

    def advance(self, x: np.ndarray, u: ArrayLike) -> np.ndarray:
        """Return the state ``dt`` after ``x`` with input ``u`` held (zero-order hold).

        Parameters
        ----------
        x : ndarray, shape (state size,)
            State at ``t_k`` (not modified).
        u : array_like, shape (number of inputs,)
            Input held on ``[t_k, t_k + dt)``.

        Raises
        ------
        IntegrationError
            If the new state is not finite.
        """
        if self.program is not None:
            return self.program.advance(x, u)
        z = self._z
        nx = x.shape[0]
        saved = self._save_step()
        with np.errstate(over="ignore", invalid="ignore"):
            z[nx:] = u
            for _ in range(self.substeps):
                z[:nx] = x
                x = self._substep(z, abs(x[self._omega]))
            finite = math.isfinite(float(x @ x))
        if not finite:
            diverged = self.stats.unconverged > saved[2].unconverged and \
                math.isfinite(float(z @ z))
            self._restore_step(saved)  # the stepper stays usable: the failed step never happened
            raise IntegrationError(failure_message(diverged))
        return x

    def _save_step(self) -> _StepSaved:
        """The force history and what :meth:`_Rollback._save` keeps."""
        return (self._force, self._force_old) + self._save()

    def _restore_step(self, saved: _StepSaved) -> None:
        self._force, self._force_old = saved[0], saved[1]
        self._restore(saved[2:])

    def _substep(self, z: np.ndarray, omega: float) -> np.ndarray:
        """One step ``h``: the linear map iterated on the rotational force ``F`` (see the
        class docstring), with the friction mode of the step fixed at its first iteration."""
        m, ev = self._map, self._eval
        ev.begin(z)
        # predictor: the force extrapolated linearly from the last two steps
        force = 2.0 * self._force - self._force_old
        limit = (self.tol * (1.0 + omega) / self._gain) ** 2
        iterations, converged = 0, False
        hub = m.hub
        mode = None
        while iterations < self.max_iterations:
            iterations += 1
            if self._friction:
                big, _, mode = self._friction_step(z, force, mode)
            else:
                big = ev.evaluate(force)
            sw = big[m.sw_m]
            om_m = big[m.omega_m]
            # [w_dot_m . S w_m, w_m . S w_m]
            coriolis, inertia = big[m.rates_and_deflections].reshape(2, -1) @ sw
            new = np.empty_like(force)
            np.multiply(sw, om_m * om_m, out=new[hub + 1:])
            new[hub] = -2.0 * om_m * coriolis - inertia * big[m.theta_dd]
            if hub:
                new[0] = 0.0             # no rotational force on the motor side
            delta = new - force
            force = new
            if float(delta @ delta) <= limit:
                converged = True
                break
        self._force_old = self._force
        self._force = force
        stats = self.stats
        stats.steps += 1
        stats.iterations += iterations
        if not converged:
            stats.unconverged += 1
        if self._friction:
            big, friction, mode = self._friction_step(z, force, mode)
        else:
            big, friction = ev.evaluate(force), 0.0
        x_new = big[m.x_new]
        if self.flows is not None:
            m.add_flows(self.flows, z, force, x_new, friction if mode != _STICK else 0.0,
                        mode == _STICK)
        return x_new

    def _friction_step(self, z: np.ndarray, force: np.ndarray,
                       mode: int | None) -> tuple[np.ndarray, float, int]:
        """The step with set-valued friction on the gearbox output: ``(Z, T_f, mode)``.

        The mode (decided when ``mode`` is ``None``): a resting output (rate exactly 0)
        whose holding torque -- the mean reaction of the held step -- is within the
        breakaway torque sticks (:data:`_STICK`: held, rate and angle exactly unchanged); a
        moving one whose end rate the Coulomb torque can zero stops (:data:`_STOP`: the
        torque that zeroes it, rate exactly 0 at the end); otherwise it slides (``+1`` or
        ``-1``: the direction) against ``T_c``.  ``Z`` is linear in ``T_f``: the free map
        plus ``T_f`` times its response column.
        """
        m, ev, system = self._map, self._eval, self.system
        rate = z[m.out_rate]
        if mode is None:
            if rate == 0.0:
                big, reaction = ev.evaluate_locked(force)
                if abs(reaction) <= system.breakaway:
                    return self._hold(big, z), reaction, _STICK
                mode = -1 if reaction > 0.0 else 1          # breakaway against it
            else:
                free = ev.evaluate(force)
                stop = -free[m.out_rate] / self._mobility
                mode = _STOP if abs(stop) <= system.coulomb else \
                    (1 if free[m.out_rate] > 0.0 else -1)
                return self._apply(free, z, mode)
        if mode == _STICK:
            big, reaction = ev.evaluate_locked(force)
            return self._hold(big, z), reaction, _STICK
        return self._apply(ev.evaluate(force), z, mode)

    def _apply(self, free: np.ndarray, z: np.ndarray,
               mode: int) -> tuple[np.ndarray, float, int]:
        """Add the friction torque of a stopping or sliding step to the free map ``Z``."""
        m, column = self._map, self._eval.friction
        assert column is not None            # only steps with friction come here
        if mode == _STOP:
            torque = -free[m.out_rate] / self._mobility
            big = free + torque * column
            big[m.out_rate] = 0.0                   # exact rest (the rest is rounding)
            big[m.out_rate_m] = 0.5 * z[m.out_rate]
            return big, float(torque), mode
        torque = -self.system.coulomb * mode
        return (free + torque * column if torque else free), torque, mode

    def _hold(self, big: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Make the held output exactly still (its angle, end and midpoint rate)."""
        m = self._map
        big[m.out_rate] = 0.0
        big[m.out_angle] = z[m.out_angle]
        big[m.out_rate_m] = 0.0
        return big
