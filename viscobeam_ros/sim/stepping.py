"""The machinery every fixed-step integrator shares: step maps, evaluators, counters, flows.

A step map (:class:`_StepMap`) is one step as a linear map of ``z = [x_k, u_k]`` and the
rotational force ``F``; an evaluator runs it tabulated (small n) or structured (O(n)).  The
integrators built on them: sim/midpoint.py, sim/exponential.py (through sim/iterated.py),
sim/central_difference.py; docs/model.md, section "Integrators".
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np

from ..errors import IntegrationError as IntegrationError  # noqa: F401 - re-exported
# the steppers' bound, re-exported
from ..model.limits import MAX_SUBSTEPS as MAX_SUBSTEPS  # noqa: F401
from ..model.arrays import FloatArray
from ..model.system import ArmSystem

#: Relative tolerance of the iteration on the midpoint velocities.  The error left after
#: the accepting iteration is about h |theta_dot| times smaller still: measured 5e-8 of each
#: state's range after 2 s of +/-12 V (n = 8 and 64), against a truncation error (dt versus
#: dt / 2) of 5e-2 at the tip -- six orders of magnitude below what the step size costs.
DEFAULT_TOLERANCE = 1e-6
#: Iterations after which a step counts as unconverged (it is still taken, and counted).
DEFAULT_MAX_ITERATIONS = 30
#: Beam size from which the banded solver is faster than the dense inverse (bench/).
DENSE_SOLVER_MAX_SEGMENTS = 64
#: Step engines: the compiled step program (sim/kernels.py) and the numpy reference.
ENGINES = ("compiled", "numpy")
#: The engine of every stepper unless asked otherwise (the numpy reference is for the
#: equivalence tests and the central-difference scheme, which has no compiled kernel).
DEFAULT_ENGINE = "compiled"
#: Relative tolerance of the banded path's Lanczos estimate of the iteration gain (the
#: largest eigenvalue of the symmetric velocity response): it only scales the stopping
#: test, where 1e-10 is far below any effect (the dense path's exact norm agrees to 1e-13).
GAIN_TOLERANCE = 1e-10


#: Why a step from a finite state and input can fail: the rotational forces (centrifugal,
#: Coriolis, ``w^T S w theta''``) are iterated as weak forces against the Schur complement
#: ``J_0 - b^T M_w^-1 b`` of the hub row; when ``w^T S w`` approaches it (e.g. a payload
#: thousands of times the link's mass on a light hub) the iteration diverges.
DIVERGED_HINT = ("; the iteration on the rotational forces diverged (w^T S w approaches the "
                 "hub's inertia J_0 - b^T M^-1 b: a payload too heavy for the hub inertia, "
                 "or a deflection too large for the model?)")
#: Friction modes of a step (:meth:`_IteratedStepper._friction_step`); sliding is +1 or -1.
_STICK, _STOP = 0, 2


@dataclass
class StepStatistics:
    """Counters of an integrator (mutable, reset by the owner if wanted)."""

    steps: int = 0
    iterations: int = 0
    unconverged: int = 0

    @property
    def mean_iterations(self) -> float:
        return self.iterations / self.steps if self.steps else 0.0


@dataclass
class EnergyFlows:
    """Energy exchanged since the ledger was enabled, J.

    Attributes
    ----------
    input_work : float
        Work done by the inputs (``V i + T_dist theta'``, or the drive torque times rate).
    dissipated : float
        All energy dissipated (>= 0): Kelvin-Voigt damping, armature resistance, joint
        damper and friction.
    joint : float
        The part dissipated by the joint damper (flexible joint).
    friction : float
        The part dissipated by friction at the gearbox output (viscous and Coulomb).
    """

    input_work: float = 0.0
    dissipated: float = 0.0
    joint: float = 0.0
    friction: float = 0.0


def _extended(system: ArmSystem) -> bool:
    """``True`` if a joint damper or friction adds dissipation terms of their own."""
    return system.flexible or bool(system.viscous_friction) or system.set_valued_friction


def _midpoint_flows(system: ArmSystem, flows: EnergyFlows, x: np.ndarray, u: np.ndarray,
                    x_new: np.ndarray, h: float, friction: float = 0.0) -> None:
    """Add one step's flows with power and dissipation taken at the average state
    (exact for the linear part of the implicit midpoint rule); ``friction`` (N m) is the
    set-valued friction torque held over the step, whose work is booked exactly."""
    mid = 0.5 * (x + x_new)
    flows.input_work += h * system.input_power(mid, u)
    if not _extended(system):
        flows.dissipated += h * system.dissipation(mid)
        return
    # a prescribed hub's drive pays the Coulomb friction (hub_torque): it is in the power
    parts = system.dissipation_parts(mid, coulomb=system.drive == "prescribed")
    _book_extended(system, flows, h * sum(parts.values()), h * parts["joint"],
                   h * parts["friction"], friction, x, x_new)


def _book_extended(system: ArmSystem, flows: EnergyFlows, dissipated: float, joint: float,
                   friction: float, coulomb_torque: float, x: np.ndarray,
                   x_new: np.ndarray) -> None:
    """Book the dissipation of one step; the Coulomb torque held over the step does the
    work ``T_f (q0_new - q0)`` on the gearbox output (exact: ``q0' = v0``)."""
    output = system.layout.output_angle
    coulomb = -coulomb_torque * (x_new[output] - x[output]) if coulomb_torque else 0.0
    flows.dissipated += dissipated + coulomb
    flows.joint += joint
    flows.friction += friction + coulomb


class _StepMap:
    """Layout of ``Z``, the stacked output of a step map (see :class:`_MidpointMap`).

    Every map is linear in ``(z, F)``, ``z = [x_k, u_k]`` and ``F`` one generalised force
    per coordinate (the rotational forces, plus friction on ``q[0]``), and offers
    :meth:`locked`: the same step with the gearbox output ``q[0]`` held at rest.
    """

    def __init__(self, system: ArmSystem, h: float) -> None:
        lay = system.layout
        self.lay, self.h, self.n = lay, h, system.beam.n
        self.nx, self.nu = lay.size, system.n_inputs
        #: Number of generalised forces (= coordinates).
        self.nf = lay.coordinates
        n, nx, nf = self.n, self.nx, self.nf
        self.hub = lay.hub
        self.x_new = slice(0, nx)
        self.v_m = slice(nx, nx + nf)
        self.w_m = slice(nx + nf, nx + nf + n)
        self.sw_m = slice(nx + nf + n, nx + nf + 2 * n)
        self.theta_dd = nx + nf + 2 * n
        self.size = nx + nf + 2 * n + 1
        # w_dot_m and w_m are adjacent: both dot products with S w_m in one call
        self.rates_and_deflections = slice(nx + self.hub + 1, nx + nf + n)
        self.omega_m = nx + self.hub
        #: Gearbox output (where friction acts): its rate and angle in ``Z`` (= in x_new)
        #: and its midpoint rate.
        self.out_rate, self.out_angle = lay.output_rate, lay.output_angle
        self.out_rate_m = nx
        self.system = system

    #: ``True`` for the exponential integrator's map (its flows are exact quadratic forms).
    exponential = False

    def __call__(self, z: np.ndarray, force: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def friction_column(self) -> np.ndarray:
        """``Z`` per unit torque on the gearbox output (the response to ``F = e_0``)."""
        unit = np.zeros(self.nf)
        unit[0] = 1.0
        return self(np.zeros(self.nx + self.nu), unit)

    def locked(self, z: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, float]:
        """The step with the gearbox output held (its rate 0 over the step; needs
        ``z``'s output rate 0): ``Z`` and the mean reaction torque on the output (N m)."""
        raise NotImplementedError

    def add_flows(self, flows: EnergyFlows, z: np.ndarray, force: np.ndarray,
                  x_new: np.ndarray, friction: float = 0.0, locked: bool = False) -> None:
        """Add the energy flows of the step ``z = [x_k, u_k] -> x_new`` to ``flows``
        (``friction``: the set-valued friction torque held over it, N m)."""
        _midpoint_flows(self.system, flows, z[:self.nx], z[self.nx:], x_new, self.h, friction)


class _StructuredEvaluator:
    """Evaluate the map in O(n) each time (large n)."""

    def __init__(self, step_map: _StepMap, locked: bool = False) -> None:
        self._map = step_map
        self.friction: FloatArray | None = step_map.friction_column() if locked else None

    def begin(self, z: np.ndarray) -> None:
        self._zk = z

    def evaluate(self, force: np.ndarray) -> np.ndarray:
        return self._map(self._zk, force)

    def evaluate_locked(self, force: np.ndarray) -> tuple[np.ndarray, float]:
        return self._map.locked(self._zk, force)


class _TabulatedEvaluator:
    """The same map as two precomputed matrices ``Z = L z + H F`` (small n: fewer calls);
    with ``locked`` also the held-output map and its reaction row."""

    def __init__(self, step_map: _StepMap, locked: bool = False) -> None:
        zero_f = np.zeros(step_map.nf)
        zero_z = np.zeros(step_map.nx + step_map.nu)
        self._lin: FloatArray = np.column_stack([step_map(e, zero_f)
                                                 for e in np.eye(zero_z.size)])
        self._resp: FloatArray = np.column_stack([step_map(zero_z, e)
                                                  for e in np.eye(zero_f.size)])
        self._v_m = step_map.v_m
        self.friction: FloatArray | None = self._resp[:, 0].copy() if locked else None
        if locked:
            held = [step_map.locked(e, zero_f) for e in np.eye(zero_z.size)]
            held_f = [step_map.locked(zero_z, e) for e in np.eye(zero_f.size)]
            self._lin_held = np.column_stack([z for z, _ in held])
            self._resp_held = np.column_stack([z for z, _ in held_f])
            self._react_z = np.array([r for _, r in held])
            self._react_f = np.array([r for _, r in held_f])

    def velocity_gain(self) -> float:
        """``||dv_m / dF||_2``: the velocity change per unit force change."""
        return float(np.linalg.norm(self._resp[self._v_m], 2))

    def begin(self, z: np.ndarray) -> None:
        self._zk = z
        self._z0: FloatArray = self._lin @ z
        self._z0_held: FloatArray | None = None  # the held map's part, when a step needs it

    def evaluate(self, force: FloatArray) -> FloatArray:
        return self._z0 + self._resp @ force

    def evaluate_locked(self, force: FloatArray) -> tuple[FloatArray, float]:
        if self._z0_held is None:
            self._z0_held = self._lin_held @ self._zk
            self._r0_held = float(self._react_z @ self._zk)
        return (self._z0_held + self._resp_held @ force,
                self._r0_held + float(self._react_f @ force))


def _banded_velocity_gain(step_map: _StepMap) -> float:
    """``||dv_m / dF||_2`` of the midpoint map in O(n) per product: its velocity response
    ``A^-1`` is symmetric positive semi-definite, so the norm is its largest eigenvalue
    (Lanczos, from a fixed start: the same value on every run)."""
    from scipy.sparse.linalg import LinearOperator, eigsh
    nf = step_map.nf
    zero = np.zeros(step_map.nx + step_map.nu)

    def response(force: np.ndarray) -> np.ndarray:
        return step_map(zero, np.ravel(force))[step_map.v_m]

    op = LinearOperator((nf, nf), matvec=response, dtype=float)
    value = eigsh(op, k=1, which="LA", tol=GAIN_TOLERANCE, v0=np.ones(nf),
                  return_eigenvectors=False)
    return float(value[0])


def failure_message(diverged: bool) -> str:
    """The :class:`IntegrationError` text of a failed step (with the divergence hint)."""
    return "state became non-finite" + (DIVERGED_HINT if diverged else "")


#: What :meth:`_Rollback._save` keeps: copies of the counters and of the flows (if any).
_Saved: TypeAlias = "tuple[StepStatistics, EnergyFlows | None]"


class _Rollback:
    """A failed step leaves a stepper as it was: counters and energy flows are restored (in
    place: owners hold references to them), so the next valid step gives what it would have."""

    stats: StepStatistics
    flows: EnergyFlows | None

    def _save(self) -> _Saved:
        flows = self.flows
        return (dataclasses.replace(self.stats),
                None if flows is None else dataclasses.replace(flows))

    def _restore(self, saved: _Saved) -> None:
        stats, flows = saved
        self.stats.__dict__.update(stats.__dict__)
        if flows is not None:
            self.flows.__dict__.update(flows.__dict__)


def _check_step(dt: float, substeps: int) -> tuple[float, int]:
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
    if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    return dt, int(substeps)
