"""The exponential integrator: the exact linear flow of a step, its exact energy flows.

docs/model.md, "Integrators".
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from ..model.statespace import linearize
from ..model.system import ArmSystem
from .iterated import _IteratedStepper
from .stepping import EnergyFlows, _book_extended, _extended, _StepMap

#: Largest rounding error of the exponential integrator that ``auto`` accepts.  Scaling and
#: squaring loses about ``eps * ||h A||_1`` of the matrix exponential (measured on the
#: coupled arm, 1 s of +-5 V: relative energy residual 5.7e-17 ||h A||_1, hub-angle error of
#: the same order), so very stiff damping (``eta / E`` of 1e2 s and more) or very fine
#: beams make the "exact" flow inexact; the midpoint rule has no such loss.  At 1e-7 the
#: exponential integrator stays the default for the Table 1 arm up to n = 64 at 1 ms
#: (``eps ||h A||_1`` = 9e-8) and hands over long before its error reaches the midpoint
#: rule's truncation error (2e-5 m at the tip, docs/model.md).
EXPONENTIAL_MAX_ROUNDING = 1e-7


class _ExponentialMap(_StepMap):
    """One step of the exponential integrator as a linear map of ``z`` and ``F``.

    With the linearisation at rest ``x' = A x + B u + E F`` (``E`` puts the nonlinear
    generalised force through ``M_0^-1`` into the velocity rows), the variation-of-constants
    formula with ``u`` held and ``F`` taken at the step midpoint gives::

        x_{k+1} = e^{hA} x_k + (int_0^h e^{sA} ds) (B u_k + E F_m)

    -- the linear flow (bending, damping, motor, joint, viscous friction) is exact; ``F_m``
    is evaluated at ``(x_k + x_{k+1}) / 2`` like the midpoint rule's.  The three matrices
    come from one block matrix exponential (Van Loan).  Dense: cost O(n^2) per evaluation.

    With a held gearbox output (:meth:`locked`, stiction) the flow is that of the
    constrained system, ``y' = P A_b y`` with the projector ``P = I - E e_0 e_v0^T / E_00``
    that removes the output's acceleration (the reaction ``-e_v0^T A_b y / E_00``), also
    exact; its mean reaction over the step is linear in ``y = [x_k, u_k, F]``.
    """

    exponential = True

    def __init__(self, system: ArmSystem, h: float) -> None:
        super().__init__(system, h)
        if system.drive == "prescribed":
            raise ValueError("the exponential integrator needs a free hub (drive motor or "
                             "torque); use midpoint for a prescribed hub motion")
        lay, beam = system.layout, system.beam
        lin = linearize(system, 0.0)
        nx, nu, nf = self.nx, self.nu, self.nf
        mass = system.mass_matrix(np.zeros(self.n))
        block = np.zeros((nx + nu + nf, nx + nu + nf))
        block[:nx, :nx] = lin.A
        block[:nx, nx:nx + nu] = lin.B
        block[lay.v, nx + nu:] = np.linalg.inv(mass)
        e = expm(block * h)
        self._phi, self._gamma, self._pi = e[:nx, :nx], e[:nx, nx:nx + nu], e[:nx, nx + nu:]
        self._spin = beam.spin.dense()
        self._block = block
        self._flow_forms: list[np.ndarray] | None = None
        self._charge: dict[bool, np.ndarray | None] = {False: None, True: None}
        self._locked_forms: list[np.ndarray] | None = None
        if system.set_valued_friction:
            self._locked_block, self._locked_step, self._reaction = self._locked_flow()

    def _locked_flow(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Block, step matrix ``[x_new rows of e^{h P A_b}]`` and mean-reaction row of the
        held output (see the class docstring)."""
        nx, nu, block = self.nx, self.nu, self._block
        size = block.shape[0]
        row = block[self.out_rate].copy()           # the output's free acceleration
        diagonal = row[nx + nu]                      # E_00 = (M_0^-1)_00 > 0
        locked = block.copy()
        locked[:nx] -= np.outer(block[:nx, nx + nu], row) / diagonal
        vl = np.zeros((2 * size, 2 * size))
        vl[:size, :size] = locked * self.h
        vl[:size, size:] = np.eye(size) * self.h
        e = expm(vl)                                 # [[e^{hL}, int_0^h e^{sL} ds], [0, I]]
        reaction = -(row @ e[:size, size:]) / (diagonal * self.h)
        return locked, e[:nx, :size], reaction

    def add_flows(self, flows: EnergyFlows, z: np.ndarray, force: np.ndarray,
                  x_new: np.ndarray, friction: float = 0.0, locked: bool = False) -> None:
        """Exact integrals over the step of input power and dissipation along the linear flow
        with ``u`` and ``F`` held (``F`` with the friction torque; the held flow when
        ``locked``): the input work in closed form (:meth:`input_work`), the dissipation as
        quadratic forms in ``y = [x_k, u_k, F]``."""
        y = np.concatenate((z, force))
        if friction and not locked:
            y[self.nx + self.nu] += friction
        flows.input_work += self.input_work(y, x_new, locked)
        values = [float(y @ form @ y) for form in self.flow_forms(locked)]
        if not _extended(self.system):
            flows.dissipated += values[0]
            return
        _book_extended(self.system, flows, values[0], values[1], values[2], friction,
                       z[:self.nx], x_new)

    def input_work(self, y: np.ndarray, x_new: np.ndarray, locked: bool = False) -> float:
        """The inputs' work over the step from ``y = [x_k, u_k, F]`` to ``x_new``, J:
        ``T (q0_{k+1} - q0_k)`` for the torque drive and ``V (c . y) + T_dist (theta_{k+1} -
        theta_k)`` for the motor, with the step's charge ``c . y = int i ds``
        (:meth:`charge_row`) -- exact along the flow (``q0' = v0``, ``theta' = omega``)."""
        lay, nx = self.lay, self.nx
        if lay.has_current:
            charge = float(self.charge_row(locked) @ y)
            return float(y[nx] * charge + y[nx + 1] * (x_new[lay.theta] - y[lay.theta]))
        out = lay.output_angle
        return float(y[nx] * (x_new[out] - y[out]))

    def flow_forms(self, locked: bool = False) -> list[np.ndarray]:
        """The dissipation forms of :meth:`add_flows` (of the held flow if ``locked``), made
        on first use."""
        if locked:
            if self._locked_forms is None:
                self._locked_forms = self._quadratic_integrals(self._locked_block)
            return self._locked_forms
        if self._flow_forms is None:
            self._flow_forms = self._quadratic_integrals(self._block)
        return self._flow_forms

    def charge_row(self, locked: bool = False) -> np.ndarray:
        """``c`` with ``c . y = int_0^h i ds`` (the armature charge of a step) along the
        free (or held) flow of ``y = [x_k, u_k, F]``, shape (len(y),); made on first use."""
        charge = self._charge[locked]
        if charge is None:
            block = self._locked_block if locked else self._block
            size = block.shape[0]
            vl = np.zeros((2 * size, 2 * size))
            vl[:size, :size] = block * self.h
            vl[:size, size:] = np.eye(size) * self.h
            charge = expm(vl)[0, size:].copy()   # e_0^T int e^{s block} ds
            self._charge[locked] = charge
        return charge

    def _quadratic_integrals(self, block: np.ndarray) -> list[np.ndarray]:
        """``int_0^h e^{s Ab^T} Q e^{s Ab} ds`` for the dissipation forms ``Q`` of the
        augmented state ``y' = Ab y``, ``Ab`` = ``block``: all dissipation and (extended
        models) the joint's and the friction's parts."""
        system, lay = self.system, self.lay
        size = block.shape[0]
        q_diss = np.zeros((size, size))
        beam = system.beam
        q_diss[lay.wdot, lay.wdot] = beam.damping_factor * beam.stiffness.dense()
        if lay.has_current:
            q_diss[0, 0] = system.params.motor.resistance
        forms = [q_diss]
        if _extended(system):
            q_joint = np.zeros((size, size))
            if system.flexible:
                assert lay.motor_rate is not None, "a flexible joint has a motor rate"
                rates = [lay.motor_rate, lay.omega]
                q_joint[np.ix_(rates, rates)] = system.joint_damping * np.array(
                    [[1.0, -1.0], [-1.0, 1.0]])
            q_friction = np.zeros((size, size))
            q_friction[lay.output_rate, lay.output_rate] = system.viscous_friction
            q_diss += q_joint + q_friction
            forms += [q_joint, q_friction]
        return _integrated_quadratic_forms(block, tuple(forms), self.h)

    def _outputs(self, x: np.ndarray, new_x: np.ndarray) -> np.ndarray:
        lay = self.lay
        out = np.empty(self.size)
        out[self.x_new] = new_x
        out[self.v_m] = 0.5 * (x[lay.v] + new_x[lay.v])
        out[self.w_m] = 0.5 * (x[lay.w] + new_x[lay.w])
        out[self.sw_m] = self._spin @ out[self.w_m]
        out[self.theta_dd] = (new_x[lay.omega] - x[lay.omega]) / self.h
        return out

    def __call__(self, z: np.ndarray, force: np.ndarray) -> np.ndarray:
        x, u = z[:self.nx], z[self.nx:]
        return self._outputs(x, self._phi @ x + self._gamma @ u + self._pi @ force)

    def locked(self, z: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, float]:
        y = np.concatenate((z, force))
        return self._outputs(z[:self.nx], self._locked_step @ y), float(self._reaction @ y)


def _integrated_quadratic_forms(a: np.ndarray, forms: tuple[np.ndarray, ...],
                                h: float) -> list[np.ndarray]:
    """``W_q = int_0^h e^{s a^T} Q e^{s a} ds`` for each ``Q`` in ``forms``.

    Van Loan's block exponential overflows for stiff damped ``a`` (it contains ``e^{-h a^T}``),
    so it is used only on a short interval ``tau = h / 2^k`` with ``|a| tau <= 1/2``, and the
    integral is doubled up: ``W(2 tau) = W(tau) + e^{tau a^T} W(tau) e^{tau a}``; every term
    stays bounded.
    """
    size = a.shape[0]
    norm = float(np.linalg.norm(a, 1)) * h
    halvings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    tau = h / 2 ** halvings
    step = expm(a * tau)
    result = []
    for q in forms:
        vl = np.zeros((2 * size, 2 * size))
        vl[:size, :size] = -a.T
        vl[:size, size:] = q
        vl[size:, size:] = a
        e = expm(vl * tau)
        w = e[size:, size:].T @ e[:size, size:]
        e_tau = step
        for _ in range(halvings):
            w = w + e_tau.T @ w @ e_tau
            e_tau = e_tau @ e_tau
        result.append(0.5 * (w + w.T))
    return result


class ExponentialIntegrator(_IteratedStepper):
    """Exponential integrator: exact linear flow, midpoint rule for the rotational force.

    Same parameters as :class:`ImplicitMidpoint` (``solver`` must be ``auto`` or ``dense``).
    The bending, damping and motor dynamics of the linearisation at rest are integrated
    exactly over each step with the input held (so the flexible modes have no phase or
    amplitude error at any step, and with ``eta = 0`` the linear energy is conserved
    exactly); only the weak centrifugal/Coriolis force is approximated, at second order.
    Dense matrices: cost O(n^2) per step, for ``n`` up to a few tens.  Drives ``motor`` and
    ``torque``.
    """

    name = "exponential"

    def _build(self, system: ArmSystem, h: float, solver: str) -> tuple[_StepMap, str]:
        if solver not in ("auto", "dense"):
            raise ValueError(f"the exponential integrator is dense only, got solver={solver!r}")
        return _ExponentialMap(system, h), "dense"


def exponential_rounding(system: ArmSystem, h: float) -> float:
    """Estimated relative rounding error ``eps ||h A||_1`` of the exponential integrator's
    step ``h`` (s) on ``system`` (see :data:`EXPONENTIAL_MAX_ROUNDING`)."""
    with np.errstate(over="ignore", invalid="ignore"):
        norm = float(np.linalg.norm(linearize(system, 0.0).A, 1)) * h
    return float(np.finfo(float).eps) * norm if math.isfinite(norm) else math.inf
