"""Fixed-step integrators of the arm: exponential, implicit midpoint, explicit central difference.

:func:`make_stepper` builds one (``"auto"``: exponential for small ``n`` with a free hub,
midpoint otherwise); the integrators live in sim/exponential.py, sim/midpoint.py and
sim/central_difference.py, their shared machinery in sim/stepping.py, sim/iterated.py and
sim/compiled.py (the compiled engine).  The schemes, their accuracy, stability and energy
book-keeping: docs/model.md, section "Integrators".
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..model.parameters import NUMERIC_ERRORS, ParameterError, build_error
from ..model.system import ArmSystem
from .blas import one_blas_thread
from .central_difference import ExplicitCentralDifference, explicit_stability_limit
from .compiled import step_program
from .exponential import EXPONENTIAL_MAX_ROUNDING, ExponentialIntegrator, exponential_rounding
from .midpoint import ImplicitMidpoint
from .stepping import (DEFAULT_ENGINE, DEFAULT_MAX_ITERATIONS, DEFAULT_TOLERANCE,
                       DENSE_SOLVER_MAX_SEGMENTS, DIVERGED_HINT, ENGINES, MAX_SUBSTEPS,
                       EnergyFlows, IntegrationError, StepStatistics, _check_step,
                       failure_message)
from .stepper import Stepper

__all__ = ["INTEGRATORS", "DEFAULT_ENGINE", "DEFAULT_MAX_ITERATIONS", "DEFAULT_TOLERANCE",
           "DENSE_SOLVER_MAX_SEGMENTS", "DIVERGED_HINT", "ENGINES", "EXPONENTIAL_MAX_ROUNDING",
           "MAX_SUBSTEPS", "EnergyFlows", "Stepper", "ExplicitCentralDifference",
           "ExponentialIntegrator", "ImplicitMidpoint", "IntegrationError", "StepStatistics",
           "explicit_stability_limit", "exponential_rounding", "failure_message",
           "make_stepper", "resolve_integrator", "step_program"]

#: Integrator names accepted by :func:`make_stepper` and the CLI.
INTEGRATORS = ("auto", "exponential", "midpoint", "central-difference")


def resolve_integrator(system: ArmSystem, integrator: str = "auto",
                       h: float | None = None) -> str:
    """The integrator ``"auto"`` stands for: ``exponential`` where its dense matrices are
    cheap (``n <= DENSE_SOLVER_MAX_SEGMENTS``, free hub) and, for a step ``h`` (s), its
    rounding error is below :data:`EXPONENTIAL_MAX_ROUNDING`; else ``midpoint``."""
    if integrator != "auto":
        return integrator
    if (system.beam.n <= DENSE_SOLVER_MAX_SEGMENTS and system.drive != "prescribed"
            and (h is None or exponential_rounding(system, h) <= EXPONENTIAL_MAX_ROUNDING)):
        return "exponential"
    return "midpoint"


#: Each integrator's class, looked up when a stepper is made (constructor keywords vary).
_STEPPERS: dict[str, Callable[[], Callable[..., Stepper]]] = {
    "exponential": lambda: ExponentialIntegrator,
    "midpoint": lambda: ImplicitMidpoint,
    "central-difference": lambda: ExplicitCentralDifference}


def make_stepper(system: ArmSystem, dt: float, integrator: str = "auto",
                 substeps: int = 1, engine: str = DEFAULT_ENGINE) -> Stepper:
    """Build a stepper by name (see :data:`INTEGRATORS` and :func:`resolve_integrator`).

    ``engine`` (:data:`ENGINES`) selects the compiled step or the numpy reference of the
    exponential and midpoint integrators (the same results to rounding); the
    central-difference scheme is numpy only.

    Raises
    ------
    ValueError
        For an unknown integrator or a bad ``dt`` / ``substeps``.
    ParameterError
        If the step's matrices cannot be computed for these parameters and ``dt`` (the
        message names the parameters farthest from their defaults).
    """
    dt, substeps = _check_step(dt, substeps)
    name = resolve_integrator(system, integrator, dt / substeps)
    if name not in _STEPPERS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got "
                         f"{integrator!r}")
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    options = {} if name == "central-difference" else {"engine": engine}
    try:
        with np.errstate(over="raise", divide="raise", invalid="raise"), one_blas_thread():
            return _STEPPERS[name]()(system, dt, substeps, **options)
    except ParameterError:
        raise
    except NUMERIC_ERRORS as exc:
        raise build_error(system.params, f"the {name} step of dt = {dt:g} s", exc) from None
