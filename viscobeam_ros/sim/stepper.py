"""What every fixed-step integrator of the arm provides: the :class:`Stepper` protocol.

:class:`~viscobeam_ros.sim.simulator.Simulator` and the batched runs (sim/batch.py) use a
stepper only through it; :func:`~viscobeam_ros.sim.integrators.make_stepper` builds one.
The integrators: docs/model.md, "Integrators"; the compiled program: "Compiled core".
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from .compiled import CompiledProgram
from .stepping import EnergyFlows, StepStatistics


@runtime_checkable
class Stepper(Protocol):
    """A fixed-step integrator of one :class:`~viscobeam_ros.model.system.ArmSystem`.

    Each :meth:`advance` takes the state exactly :attr:`dt` forward with the input held
    (zero-order hold) in :attr:`substeps` equal substeps.  A stepper owns mutable memory
    (force history, counters, energy flows) but never the state: the caller keeps it.

    Attributes
    ----------
    name : str
        The integrator, one of ``integrators.INTEGRATORS`` other than ``"auto"``.
    engine : str
        ``"compiled"`` (the step program of sim/kernels.py) or ``"numpy"`` (the reference).
    dt : float
        Step of one :meth:`advance`, s.
    substeps : int
        Substeps of ``dt / substeps`` s per :meth:`advance` (>= 1).
    stats : StepStatistics
        Counters of the substeps taken (updated in place by every :meth:`advance`).
    flows : EnergyFlows or None
        The energy flows since :meth:`enable_energy_ledger` (J), ``None`` before.
    program : CompiledProgram or None
        The compiled step program and its memory (``sim/compiled.py``), through which the
        recorded and batched runs call the compiled loops; ``None`` on the numpy engine and
        for the explicit scheme, which step in Python only.

    Methods
    -------
    advance(x, u)
        The state ``dt`` after ``x`` with ``u`` held.
    fresh()
        A stepper of the same matrices with its own, empty memory.
    enable_energy_ledger()
        Start booking the energy flows.
    """

    name: str
    engine: str
    dt: float
    substeps: int
    stats: StepStatistics
    flows: EnergyFlows | None
    program: CompiledProgram | None

    def advance(self, x: np.ndarray, u: ArrayLike) -> np.ndarray:
        """Return the state ``dt`` after ``x`` with input ``u`` held.

        Parameters
        ----------
        x : ndarray, shape (state size,)
            State at ``t_k`` (SI units of ``system.layout``; not modified).
        u : array_like, shape (number of inputs,)
            Input held on ``[t_k, t_k + dt)`` (V and N m, or N m, or rad/s^2).

        Returns
        -------
        ndarray, shape (state size,)
            A new array.

        Raises
        ------
        IntegrationError
            If the new state is not finite; the stepper is then as before the call.
        """
        ...

    def fresh(self) -> Stepper:
        """A stepper of the same system, step and matrices (and compiled program), with
        zeroed force history, counters and no ledger, as if just built."""
        ...

    def enable_energy_ledger(self) -> EnergyFlows:
        """Start (or restart from zero) booking :class:`EnergyFlows` at every substep;
        returns :attr:`flows`, updated in place from then on."""
        ...
