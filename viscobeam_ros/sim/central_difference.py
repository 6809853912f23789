"""The paper's explicit central-difference scheme and its stability limit.

docs/model.md, "Integrators"; docs/paper-notes.md, item 7.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import eigh
from scipy.sparse import csc_array

from ..model.beam import SymmetricBanded
from ..model.parameters import ParameterError
from ..model.statespace import second_order_matrices
from ..model.system import ArmSystem
from .compiled import CompiledProgram
from .stepping import (DENSE_SOLVER_MAX_SEGMENTS, EnergyFlows, IntegrationError,
                       StepStatistics, _check_step, _midpoint_flows, _Rollback)

#: Relative tolerance of the Lanczos estimate of the highest mode in
#: :func:`explicit_stability_limit` beyond the dense size: the top modes cluster as n grows
#: (n = 4096: 0.2 s, and the limit within 1e-5 of a 1e-8 estimate that takes 7 s).
STABILITY_LIMIT_TOLERANCE = 1e-4


class ExplicitCentralDifference(_Rollback):
    """The paper's explicit central-difference scheme (lagged velocity).

    Parameters
    ----------
    system : ArmSystem
        The model.
    dt : float
        Step of one :meth:`advance` call, s.
    substeps : int, optional
        Explicit steps of ``dt / substeps`` per call.

    Notes
    -----
    Stable only for ``dt / substeps`` below :func:`explicit_stability_limit`; above it the
    state grows without bound (and :class:`IntegrationError` is raised once it overflows).
    The armature current, when present, is advanced by forward Euler.  Payload, flexible
    joint and viscous friction come through the accelerations; Coulomb friction and
    stiction (set-valued) are refused.
    """

    name = "central-difference"
    order = 1
    engine = "numpy"
    #: No compiled program: the scheme steps in Python (the ``Stepper`` protocol).
    program: CompiledProgram | None = None

    def __init__(self, system: ArmSystem, dt: float, substeps: int = 1) -> None:
        dt, substeps = _check_step(dt, substeps)
        if system.set_valued_friction and system.drive != "prescribed":
            raise ParameterError("the central-difference scheme has no set-valued friction "
                                 "step: friction.coulomb and friction.stiction must be 0 "
                                 "(viscous friction is fine); use midpoint or exponential")
        self.system = system
        self.dt = dt
        self.substeps = substeps
        self.stats = StepStatistics()
        self._h = dt / substeps
        self.flows: EnergyFlows | None = None

    def enable_energy_ledger(self) -> EnergyFlows:
        """Start accumulating :class:`EnergyFlows` (average-state approximation)."""
        self.flows = EnergyFlows()
        return self.flows

    def fresh(self) -> "ExplicitCentralDifference":
        """The same scheme with zeroed counters and no ledger (it keeps no other memory)."""
        return ExplicitCentralDifference(self.system, self.dt, self.substeps)

    def advance(self, x: np.ndarray, u: ArrayLike) -> np.ndarray:
        """Return the state ``dt`` after ``x`` (see class notes)."""
        u = np.asarray(u, dtype=float)
        lay, h, sys = self.system.layout, self._h, self.system
        saved = self._save()
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(self.substeps):
                new = np.empty_like(x)
                new[lay.v] = x[lay.v] + h * sys.accelerations(x, u)
                new[lay.q] = x[lay.q] + h * new[lay.v]
                if lay.has_current:
                    new[0] = x[0] + h * sys.f(0.0, x, u)[0]
                if self.flows is not None:
                    _midpoint_flows(sys, self.flows, x, u, new, h)
                x = new
                self.stats.steps += 1
        if not np.all(np.isfinite(x)):
            self._restore(saved)
            raise IntegrationError("state became non-finite (explicit step above its "
                                   "stability limit?)")
        return x


def explicit_stability_limit(system: ArmSystem) -> float:
    """Largest stable step of :class:`ExplicitCentralDifference` at rest, s.

    For each mode of the linearised system (frequency ``w_k``, damping ratio
    ``z_k = (eta/E) w_k / 2``) the lagged-damping central difference is stable for
    ``dt <= (2 / w_k) (sqrt(1 + z_k^2) - z_k)`` (docs/paper-notes.md, item 7); the limit is the
    minimum.
    """
    beam = system.beam
    if beam.n <= DENSE_SOLVER_MAX_SEGMENTS:
        mass, _, stiff = second_order_matrices(system, system.rest_state())
        lam = eigh(stiff, mass, eigvals_only=True)
        omega = np.sqrt(lam[lam > 1e-9 * lam.max()])
    else:
        # the bound falls with the frequency, so the highest mode sets it: one Lanczos
        # eigenvalue of the sparse (O(n)) pencil instead of the dense spectrum
        from scipy.sparse.linalg import eigsh
        sparse_mass, sparse_stiff = _sparse_mass_stiffness(system)
        lam = eigsh(sparse_stiff, k=1, M=sparse_mass, which="LA",
                    tol=STABILITY_LIMIT_TOLERANCE, v0=np.ones(sparse_mass.shape[0]),
                    return_eigenvectors=False)
        omega = np.sqrt(lam)
    zeta = 0.5 * beam.damping_factor * omega
    return float(np.min(2.0 / omega * (np.sqrt(1.0 + zeta ** 2) - zeta)))


def _sparse_mass_stiffness(system: ArmSystem) -> tuple[csc_array, csc_array]:
    """``M`` and ``K`` of :func:`~viscobeam_ros.model.statespace.second_order_matrices` at
    rest as sparse matrices (arrow mass matrix, banded stiffness): O(n) entries."""
    from scipy import sparse
    beam, n = system.beam, system.beam.n

    def banded(matrix: SymmetricBanded) -> csc_array:
        # (lists: the stubs take sequences, not arrays)
        upper = sparse.diags_array([d.tolist() for d in matrix.diagonals],
                                   offsets=list(range(len(matrix.diagonals))), shape=(n, n))
        return sparse.csc_array(upper + sparse.triu(upper, 1).T)

    def one(value: float) -> csc_array:
        return sparse.csc_array(np.array([[value]]))

    b = sparse.csc_array(beam.coupling[None, :])
    mass = sparse.csc_array(sparse.block_array([[one(system.hub_inertia), b],
                                                [sparse.csc_array(b.T), banded(beam.beam_mass)]]))
    stiff = sparse.csc_array(sparse.block_diag((one(0.0), banded(beam.stiffness))))
    if system.flexible:
        k = system.joint_stiffness
        mass = sparse.csc_array(sparse.block_diag((one(system.motor_inertia), mass)))
        joint = sparse.csc_array((np.array([k, -k, -k, k]),
                                  (np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1]))),
                                 shape=(n + 2, n + 2))
        stiff = sparse.csc_array(sparse.block_diag((one(0.0), stiff)) + joint)
    return mass, stiff
