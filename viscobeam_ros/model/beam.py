"""Finite-difference Euler-Bernoulli link on a rotating hub: the structural matrices.

Nodes ``x_i = r + i h`` (``h = L / n``, node 0 clamped), lumped masses, the bending stiffness
``K = (EI / h^3) D^T W D`` (symmetric positive semi-definite by construction, root row by
``model.stencil``) and the geometric stiffness ``K_G`` of the centrifugal axial force, all
banded, O(n); a tip payload adds its mass, rotary inertia and axial force.  The
discretisation and its boundary rows: docs/model.md, "Discretisation" and "Extensions".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse
from scipy.linalg.blas import dsbmv

from .arrays import FloatArray
from .parameters import ArmParameters, ParameterError

#: Half-bandwidth of the bending stiffness matrix (five-point fourth difference).
STIFFNESS_BANDWIDTH = 2
#: Diagonals of the second-difference operator ``D`` (:func:`curvature_operator`).
_CURVATURE_OFFSETS = (0, -1, -2)


@dataclass(frozen=True, eq=False)
class SymmetricBanded:
    """Symmetric banded matrix stored by its diagonals.

    Attributes
    ----------
    diagonals : tuple of ndarray
        ``diagonals[k]`` is the ``k``-th super-diagonal, shape ``(n - k,)``.
    """

    diagonals: tuple[FloatArray, ...]
    #: LAPACK upper band storage (:meth:`upper_ab`), kept for the BLAS matrix-vector product.
    _ab: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_ab", self.upper_ab())

    @property
    def size(self) -> int:
        return self.diagonals[0].size

    def matvec(self, v: FloatArray) -> FloatArray:
        """Return ``A @ v`` in O(n bandwidth) operations (BLAS ``dsbmv``), shape ``(n,)``."""
        return dsbmv(len(self.diagonals) - 1, 1.0, self._ab, v)

    def dense(self) -> FloatArray:
        """Return the full ``(n, n)`` matrix."""
        a = np.diag(self.diagonals[0])
        for k, d in enumerate(self.diagonals[1:], start=1):
            a += np.diag(d, k) + np.diag(d, -k)
        return a

    def upper_ab(self) -> FloatArray:
        """Upper banded storage of LAPACK (``scipy.linalg.cholesky_banded``, lower=False)."""
        u = len(self.diagonals) - 1
        ab = np.zeros((u + 1, self.size))
        for k, d in enumerate(self.diagonals):
            ab[u - k, k:] = d
        return ab

    def scaled_sum(self, a: float, other: "SymmetricBanded", b: float) -> "SymmetricBanded":
        """Return ``a * self + b * other`` (bandwidth of the wider one)."""
        width = max(len(self.diagonals), len(other.diagonals))
        diags = []
        for k in range(width):
            d = np.zeros(self.size - k)
            if k < len(self.diagonals):
                d += a * self.diagonals[k]
            if k < len(other.diagonals):
                d += b * other.diagonals[k]
            diags.append(d)
        return SymmetricBanded(tuple(diags))


def curvature_operator(n: int, stencil: str,
                       tip_moment: bool = False) -> tuple[sparse.csr_matrix, FloatArray]:
    """Second-difference operator and quadrature weights of the bending energy.

    Parameters
    ----------
    n : int
        Number of segments.
    stencil : {"central", "paper"}
        Root condition, see the module docstring.
    tip_moment : bool, optional
        The tip carries a bending moment (a payload with rotary inertia): the trapezoid
        rule's tip term ``h/2 kappa_n^2`` is kept, with ``kappa_n`` taken as the last
        interior curvature (an O(h) error in a term of weight h/2, so the energy stays
        second order).  Without a tip moment ``kappa_n = 0`` exactly and the term is dropped.

    Returns
    -------
    D : scipy.sparse.csr_matrix, shape (n, n)
        ``h^2 kappa_i = (D w)_i`` for nodes ``i = 0..n-1`` (``kappa_n = 0``); three
        diagonals, O(n) storage.
    weights : ndarray, shape (n,)
        Quadrature weight of each node in units of ``h``.
    """
    weights = np.ones(n)
    # kappa_i h^2 = w_{i-1} - 2 w_i + w_{i+1}; column j holds w_{j+1}, w_0 = 0
    # the diagonals 0, -1, -2 as the rows of DIA storage (what sparse.diags builds; its stubs
    # take no list of arrays): diagonal -k holds entry (j + k, j) at column j
    bands = np.zeros((len(_CURVATURE_OFFSETS), n))
    bands[0] = 1.0
    bands[1, :-1] = -2.0
    bands[2, :-2] = 1.0
    # node 0: ghost node eliminated by the root condition
    bands[0, 0] = 2.0 if stencil == "central" else 1.0
    weights[0] = 0.5 if stencil == "central" else 1.0
    d = sparse.dia_matrix((bands, _CURVATURE_OFFSETS), shape=(n, n)).tocsr()
    if tip_moment:
        weights[-1] += 0.5
    return d, weights


def _banded_product(d: sparse.csr_matrix, weights: FloatArray,
                    bandwidth: int) -> SymmetricBanded:
    """``D^T diag(weights) D`` as a symmetric banded matrix, in O(n) (sparse product: each
    entry sums the same few products as the dense one, and here they are exact)."""
    product = (d.T @ sparse.diags(weights) @ d).tocsr()
    return SymmetricBanded(tuple(np.asarray(product.diagonal(k), dtype=float).copy()
                                 for k in range(bandwidth + 1)))


@dataclass(frozen=True, eq=False)
class BeamHubModel:
    """Structural matrices of the link and hub (no actuator).

    Attributes
    ----------
    n : int
        Number of segments (beam unknowns ``w_1..w_n``).
    h : float
        Node spacing, m.
    x : ndarray, shape (n,)
        Node positions ``x_1..x_n`` from the hub axis, m.
    mass : ndarray, shape (n,)
        Lumped nodal masses ``m_1..m_n`` (the payload mass added to the tip node), kg.
    coupling : ndarray, shape (n,)
        ``b = M_w x``: coupling of hub acceleration and nodal acceleration, kg m
        (``b_i = m_i x_i`` plus the payload's rotary term ``J_p c``).
    rigid_inertia : float
        ``I_H + I_b + m_p (r+L)^2 + J_p`` with the exact beam inertia
        ``I_b = rho ((r+L)^3 - r^3) / 3``, kg m^2.  The rigid-body mode is therefore exact at
        every ``n`` (docs/paper-notes.md, reference numbers).
    tip_inertia : float
        Payload moment of inertia ``J_p`` (kg m^2); 0 without one.
    tip_slope : ndarray, shape (n,)
        ``c`` with ``w'(L) = c^T w``: the second-order one-sided difference
        ``(3 w_n - 4 w_{n-1} + w_{n-2}) / (2h)``, 1/m.  ``c^T x = 1``, so ``M_w x = b``.
    stiffness : SymmetricBanded
        Bending stiffness ``K``, N/m, half-bandwidth 2.
    geometric : SymmetricBanded
        Geometric stiffness ``K_G`` per unit ``theta_dot^2``, kg m (zero if disabled).
    spin : SymmetricBanded
        ``S = diag(m) - K_G``, kg (the payload's rotary inertia does not turn with
        ``theta'^2``).
    damping_factor : float
        ``eta / E`` in s: Kelvin-Voigt damping ``C = (eta / E) K``.
    beam_mass : SymmetricBanded
        ``M_w = diag(m) + J_p c c^T``, kg: diagonal without a rotary payload, else
        half-bandwidth 2.
    """

    n: int
    h: float
    x: FloatArray
    mass: FloatArray
    coupling: FloatArray
    rigid_inertia: float
    stiffness: SymmetricBanded
    geometric: SymmetricBanded
    spin: SymmetricBanded
    damping_factor: float
    tip_inertia: float
    tip_slope: FloatArray
    beam_mass: SymmetricBanded
    # Sherman-Morrison pieces of M_w^-1 = (D + J_p c c^T)^-1, D = diag(m): D^-1 c
    # (1/(kg m)) and 1 + J_p c^T D^-1 c (dimensionless); sim/compiled.py reads them too
    _d_inv_c: FloatArray = field(init=False, repr=False)
    _sm_denominator: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        d_inv_c = self.tip_slope / self.mass
        object.__setattr__(self, "_d_inv_c", d_inv_c)
        object.__setattr__(self, "_sm_denominator",
                           1.0 + self.tip_inertia * float(self.tip_slope @ d_inv_c))

    @classmethod
    def from_parameters(cls, params: ArmParameters) -> "BeamHubModel":
        """Build the matrices of ``params`` (see :meth:`check_hub_inertia`)."""
        beam, payload = params.beam, params.payload
        n, h, r, rho = beam.segments, beam.step, beam.hub_radius, beam.mass_per_length
        x = r + h * np.arange(1, n + 1)
        mass = np.full(n, rho * h)
        mass[-1] = 0.5 * rho * h
        tip_inertia = payload.inertia
        d, weights = curvature_operator(n, params.model.stencil, tip_inertia > 0.0)
        unit = _banded_product(d, weights, STIFFNESS_BANDWIDTH)
        scale = beam.flexural_rigidity / h ** 3
        stiffness = SymmetricBanded(tuple(scale * diag for diag in unit.diagonals))
        geometric = _geometric_stiffness(n, h, r, beam.length, rho,
                                         params.model.geometric_stiffening, payload.mass)
        rigid = params.hub.inertia + rho * ((r + beam.length) ** 3 - r ** 3) / 3.0
        slope = np.zeros(n)
        slope[-3:] = np.array([1.0, -4.0, 3.0]) / (2.0 * h)
        if payload.mass > 0.0 or tip_inertia > 0.0:
            mass[-1] += payload.mass
            rigid += payload.mass * (r + beam.length) ** 2 + tip_inertia
        spin = SymmetricBanded((mass.copy(),)).scaled_sum(1.0, geometric, -1.0)
        coupling = mass * x
        beam_mass = SymmetricBanded((mass.copy(),))
        if tip_inertia > 0.0:
            coupling = coupling + tip_inertia * slope
            # diag(m) + J_p c c^T: c has three entries, so the band holds all of it
            beam_mass = SymmetricBanded(tuple(
                (mass if k == 0 else 0.0) + tip_inertia * (slope[:n - k] * slope[k:])
                for k in range(STIFFNESS_BANDWIDTH + 1)))
        model = cls(n=n, h=h, x=x, mass=mass, coupling=coupling, rigid_inertia=rigid,
                    stiffness=stiffness, geometric=geometric, spin=spin,
                    damping_factor=beam.viscosity / beam.youngs_modulus,
                    tip_inertia=tip_inertia, tip_slope=slope, beam_mass=beam_mass)
        return model

    def mass_matvec(self, v: FloatArray) -> FloatArray:
        """``M_w v`` in O(n), shape (n,)."""
        if self.tip_inertia == 0.0:
            return self.mass * v
        return self.mass * v + (self.tip_inertia * float(self.tip_slope @ v)) * self.tip_slope

    def mass_solve(self, r: FloatArray) -> FloatArray:
        """``M_w^-1 r`` in O(n) (Sherman-Morrison for the rotary payload), shape (n,)."""
        if self.tip_inertia == 0.0:
            return r / self.mass
        y = r / self.mass
        return y - (self.tip_inertia * float(self.tip_slope @ y) / self._sm_denominator) \
            * self._d_inv_c

    def check_hub_inertia(self, params: ArmParameters, extra: float = 0.0) -> None:
        """Raise ParameterError if ``M(0)`` with hub inertia ``rigid + extra`` is not
        positive definite (the lumped beam inertia exceeds the exact one by O(h^2))."""
        schur = self.rigid_inertia + extra - float(self.coupling @ self.x)
        if schur <= 0.0:
            raise ParameterError(
                f"hub.inertia = {params.hub.inertia:g} kg m^2 is too small for "
                f"beam.segments = {self.n}: the discretised mass matrix is not positive "
                f"definite (needs hub.inertia > {params.hub.inertia - schur:.4g} kg m^2; "
                f"raise hub.inertia or beam.segments)")

    @property
    def tip_index(self) -> int:
        """Index of the tip node in ``w`` (last node)."""
        return self.n - 1

    def mass_matrix(self, w: FloatArray, extra_hub_inertia: float = 0.0) -> FloatArray:
        """Dense mass matrix ``M(q)`` of ``q = [theta, w_1..w_n]``, shape (n+1, n+1)."""
        m = np.zeros((self.n + 1, self.n + 1))
        m[0, 0] = self.rigid_inertia + extra_hub_inertia + w @ self.spin.matvec(w)
        m[0, 1:] = m[1:, 0] = self.coupling
        m[1:, 1:] = self.beam_mass.dense()
        return m

    def natural_frequencies_clamped(self) -> FloatArray:
        """Frequencies of the beam with the hub held fixed (theta clamped), rad/s, ascending."""
        from scipy.linalg import eigh
        lam = eigh(self.stiffness.dense(), self.beam_mass.dense(), eigvals_only=True)
        return np.sqrt(np.clip(lam, 0.0, None))


def _geometric_stiffness(n: int, h: float, r: float, length: float, rho: float,
                         enabled: bool, tip_mass: float = 0.0) -> SymmetricBanded:
    """``K_G`` of the centrifugal axial force per unit theta_dot^2 (tridiagonal); a tip mass
    ``m_p`` adds its centrifugal pull ``m_p (r+L)`` along the whole link."""
    if not enabled:
        return SymmetricBanded((np.zeros(n), np.zeros(n - 1)))
    edges = r + h * np.arange(n + 1)
    a, b = edges[:-1], edges[1:]
    # mean of N(x) = rho ((r+L)^2 - x^2) / 2 over each segment [a, b]
    n_mean = 0.5 * rho * ((r + length) ** 2 - (a * a + a * b + b * b) / 3.0)
    if tip_mass > 0.0:
        n_mean = n_mean + tip_mass * (r + length)
    k = n_mean / h
    # segment j (1..n) has slope (w_j - w_{j-1}) / h with w_0 = 0
    diag = k.copy()
    diag[:-1] += k[1:]
    off = -k[1:]
    return SymmetricBanded((diag, off))
