"""Fixed-step integrators of the arm: exponential, implicit midpoint, explicit central difference.

:func:`make_stepper` builds one (``"auto"``: exponential for small ``n`` with a free hub,
midpoint otherwise).  The schemes, their accuracy, stability and energy book-keeping:
docs/model.md, section "Integrators".
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve_banded, cholesky_banded, eigh, expm

from ..model.beam import SymmetricBanded
from ..model.parameters import NUMERIC_ERRORS, ParameterError, build_error
from ..model.statespace import linearize
from ..model.system import ArmSystem

#: Integrator names accepted by :func:`make_stepper` and the CLI.
INTEGRATORS = ("auto", "exponential", "midpoint", "central-difference")
#: Relative tolerance of the iteration on the midpoint velocities.  The error left after
#: the accepting iteration is about h |theta_dot| times smaller still: measured 5e-8 of each
#: state's range after 2 s of +/-12 V (n = 8 and 64), against a truncation error (dt versus
#: dt / 2) of 5e-2 at the tip -- six orders of magnitude below what the step size costs.
DEFAULT_TOLERANCE = 1e-6
#: Iterations after which a step counts as unconverged (it is still taken, and counted).
DEFAULT_MAX_ITERATIONS = 30
#: Most substeps per step of one stepper: the bound of ``viscobeam simulate --substeps`` and
#: of the simulator node's ``substeps`` (1,000 substeps of a 1 ms tick are 1 us steps).
MAX_SUBSTEPS = 1000
#: Beam size from which the banded solver is faster than the dense inverse (bench/).
DENSE_SOLVER_MAX_SEGMENTS = 64
#: Largest rounding error of the exponential integrator that ``auto`` accepts.  Scaling and
#: squaring loses about ``eps * ||h A||_1`` of the matrix exponential (measured on the
#: coupled arm, 1 s of +-5 V: relative energy residual 5.7e-17 ||h A||_1, hub-angle error of
#: the same order), so very stiff damping (``eta / E`` of 1e2 s and more) or very fine
#: beams make the "exact" flow inexact; the midpoint rule has no such loss.  At 1e-7 the
#: exponential integrator stays the default for the Table 1 arm up to n = 64 at 1 ms
#: (``eps ||h A||_1`` = 9e-8) and hands over long before its error reaches the midpoint
#: rule's truncation error (2e-5 m at the tip, docs/model.md).
EXPONENTIAL_MAX_ROUNDING = 1e-7


class IntegrationError(RuntimeError):
    """The state became non-finite; the step was not taken."""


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
        Work done by the inputs (``V i + T_dist theta'``, or hub torque times rate).
    dissipated : float
        Energy dissipated by Kelvin-Voigt damping and armature resistance (>= 0).
    """

    input_work: float = 0.0
    dissipated: float = 0.0


def _midpoint_flows(system: ArmSystem, flows: EnergyFlows, x: np.ndarray, u: np.ndarray,
                    x_new: np.ndarray, h: float) -> None:
    """Add one step's flows with power and dissipation taken at the average state
    (exact for the linear part of the implicit midpoint rule)."""
    mid = 0.5 * (x + x_new)
    flows.input_work += h * system.input_power(mid, u)
    flows.dissipated += h * system.dissipation(mid)


class _StepMap:
    """Layout of ``Z``, the stacked output of a step map (see :class:`_MidpointMap`)."""

    def __init__(self, system: ArmSystem, h: float) -> None:
        lay = system.layout
        self.lay, self.h, self.n = lay, h, system.beam.n
        self.nx, self.nu = lay.size, system.n_inputs
        n, nx = self.n, self.nx
        self.x_new = slice(0, nx)
        self.v_m = slice(nx, nx + n + 1)
        self.w_m = slice(nx + n + 1, nx + 2 * n + 1)
        self.sw_m = slice(nx + 2 * n + 1, nx + 3 * n + 1)
        self.theta_dd = nx + 3 * n + 1
        self.size = nx + 3 * n + 2
        # w_dot_m and w_m are adjacent: both dot products with S w_m in one call
        self.rates_and_deflections = slice(nx + 1, nx + 2 * n + 1)
        self.omega_m = nx
        self.system = system

    def add_flows(self, flows: EnergyFlows, z: np.ndarray, force: np.ndarray,
                  x_new: np.ndarray) -> None:
        """Add the energy flows of the step ``z = [x_k, u_k] -> x_new`` to ``flows``."""
        _midpoint_flows(self.system, flows, z[:self.nx], z[self.nx:], x_new, self.h)


class _MidpointMap(_StepMap):
    """One midpoint step as a linear map of ``z = [x_k, u_k]`` and the nonlinear force ``F``.

    With the nonlinear generalised force ``F`` (hub row: Coriolis and ``w^T S w theta''``;
    beam rows: centrifugal ``theta'^2 S w``) given, the midpoint equations are linear::

        A v_m = (2/h) M_0 v_k - K w_k + e_theta (N K_m i_m + T_dist) + F
        A = [[(2/h) J_0 + N K_m kappa, (2/h) b^T], [(2/h) b, P]],
        P = (2/h) M_w + (h/2 + eta/E) K   (banded, symmetric positive definite, constant)

    (the armature current ``i_m = g_V V + g_i i_k - kappa theta_dot_m`` is eliminated
    exactly).  :meth:`__call__` returns the stacked vector ``Z`` of everything the iteration
    needs: the new state, the midpoint velocities ``v_m``, deflections ``w_m``, ``S w_m`` and
    the hub acceleration ``theta''_m``; ``Z`` is linear in ``(z, F)``.  Cost O(n): one banded
    Cholesky solve and a Schur complement on the hub row.
    """

    def __init__(self, system: ArmSystem, h: float) -> None:
        super().__init__(system, h)
        lay, beam = system.layout, system.beam
        motor = system.params.motor
        self.prescribed = system.drive == "prescribed"
        c = 2.0 / h
        if lay.has_current:
            denom = 2.0 * motor.inductance / h + motor.resistance
            self.gv, self.gi = 1.0 / denom, 2.0 * motor.inductance / h / denom
            self.kappa, self.gain = motor.torque_gain / denom, motor.torque_gain
        else:
            self.gv = self.gi = self.kappa = self.gain = 0.0
        p = SymmetricBanded((c * beam.mass,)).scaled_sum(
            1.0, beam.stiffness, 0.5 * h + beam.damping_factor)
        self._factor = cholesky_banded(p.upper_ab(), lower=False)
        self._b, self._m, self._j0 = beam.coupling, beam.mass, system.hub_inertia
        self._z = self._solve_p(self._b)
        self._schur = (c * self._j0 + self.gain * self.kappa
                       - c * c * float(self._b @ self._z))
        self._spin, self._stiff = beam.spin.matvec, beam.stiffness.matvec

    def _solve_p(self, r: np.ndarray) -> np.ndarray:
        return cho_solve_banded((self._factor, False), r, check_finite=False)

    def __call__(self, z: np.ndarray, force: np.ndarray) -> np.ndarray:
        lay, h, c = self.lay, self.h, 2.0 / self.h
        x, u = z[:self.nx], z[self.nx:]
        w, v = x[lay.w], x[lay.v]
        om, wd = v[0], v[1:]
        out = np.empty(self.size)
        vm = out[self.v_m]
        if self.prescribed:
            # hub row replaced by theta''_m = u: only the beam rows are solved
            vm0 = om + 0.5 * h * u[0]
            vm[0] = vm0
            vm[1:] = self._solve_p(c * self._m * wd - self._stiff(w) - self._b * u[0]
                                   + force[1:])
        else:
            r_theta = c * (self._j0 * om + float(self._b @ wd)) + force[0]
            if lay.has_current:
                r_theta += self.gain * (self.gv * u[0] + self.gi * x[0]) + u[1]
            else:
                r_theta += u[0]
            r_w = c * (self._b * om + self._m * wd) - self._stiff(w) + force[1:]
            t = self._solve_p(r_w)
            vm0 = (r_theta - c * float(self._b @ t)) / self._schur
            vm[0] = vm0
            vm[1:] = t - (c * vm0) * self._z
        new = out[self.x_new]
        new[lay.q] = x[lay.q] + h * vm
        new[lay.v] = 2.0 * vm - v
        if lay.has_current:
            i_m = self.gv * u[0] + self.gi * x[0] - self.kappa * vm0
            new[0] = 2.0 * i_m - x[0]
        w_m = out[self.w_m]
        w_m[:] = w + 0.5 * h * vm[1:]
        out[self.sw_m] = self._spin(w_m)
        out[self.theta_dd] = c * (vm0 - om)
        return out


class _ExponentialMap(_StepMap):
    """One step of the exponential integrator as a linear map of ``z`` and ``F``.

    With the linearisation at rest ``x' = A x + B u + E F`` (``E`` puts the nonlinear
    generalised force through ``M_0^-1`` into the velocity rows), the variation-of-constants
    formula with ``u`` held and ``F`` taken at the step midpoint gives::

        x_{k+1} = e^{hA} x_k + (int_0^h e^{sA} ds) (B u_k + E F_m)

    -- the linear flow (bending, damping, motor) is exact; ``F_m`` is evaluated at
    ``(x_k + x_{k+1}) / 2`` like the midpoint rule's.  The three matrices come from one
    block matrix exponential (Van Loan).  Dense: cost O(n^2) per evaluation.
    """

    def __init__(self, system: ArmSystem, h: float) -> None:
        super().__init__(system, h)
        if system.drive == "prescribed":
            raise ValueError("the exponential integrator needs a free hub (drive motor or "
                             "torque); use midpoint for a prescribed hub motion")
        lay, beam = system.layout, system.beam
        lin = linearize(system, 0.0)
        nx, nu, nf = self.nx, self.nu, self.n + 1
        mass = beam.mass_matrix(np.zeros(self.n), system.hub_inertia - beam.rigid_inertia)
        block = np.zeros((nx + nu + nf, nx + nu + nf))
        block[:nx, :nx] = lin.A
        block[:nx, nx:nx + nu] = lin.B
        block[lay.v, nx + nu:] = np.linalg.inv(mass)
        e = expm(block * h)
        self._phi, self._gamma, self._pi = e[:nx, :nx], e[:nx, nx:nx + nu], e[:nx, nx + nu:]
        self._spin = beam.spin.dense()
        self._block = block
        self._flow_forms: tuple[np.ndarray, np.ndarray] | None = None

    def add_flows(self, flows: EnergyFlows, z: np.ndarray, force: np.ndarray,
                  x_new: np.ndarray) -> None:
        """Exact integrals over the step of input power and dissipation along the linear flow
        with ``u`` and ``F`` held: quadratic forms in ``y = [x_k, u_k, F]``."""
        if self._flow_forms is None:
            self._flow_forms = self._quadratic_integrals()
        y = np.concatenate((z, force))
        work, dissipated = self._flow_forms
        flows.input_work += float(y @ work @ y)
        flows.dissipated += float(y @ dissipated @ y)

    def _quadratic_integrals(self) -> tuple[np.ndarray, np.ndarray]:
        """``int_0^h e^{s Ab^T} Q e^{s Ab} ds`` for the power and dissipation forms ``Q``
        of the augmented state ``y' = Ab y``, ``Ab`` = the block matrix above."""
        system, lay, nx = self.system, self.lay, self.nx
        size = self._block.shape[0]
        q_work = np.zeros((size, size))
        q_diss = np.zeros((size, size))
        beam = system.beam
        q_diss[lay.wdot, lay.wdot] = beam.damping_factor * beam.stiffness.dense()
        if lay.has_current:
            q_diss[0, 0] = system.params.motor.resistance
            pairs = ((0, nx), (lay.omega, nx + 1))        # V i, T_dist theta'
        else:
            pairs = ((lay.omega, nx),)                     # T theta'
        for a, b in pairs:
            q_work[a, b] = q_work[b, a] = 0.5
        work, dissipated = _integrated_quadratic_forms(self._block, (q_work, q_diss), self.h)
        return work, dissipated

    def __call__(self, z: np.ndarray, force: np.ndarray) -> np.ndarray:
        lay = self.lay
        x, u = z[:self.nx], z[self.nx:]
        out = np.empty(self.size)
        new = out[self.x_new]
        new[:] = self._phi @ x + self._gamma @ u + self._pi @ force
        out[self.v_m] = 0.5 * (x[lay.v] + new[lay.v])
        out[self.w_m] = 0.5 * (x[lay.w] + new[lay.w])
        out[self.sw_m] = self._spin @ out[self.w_m]
        out[self.theta_dd] = (new[lay.omega] - x[lay.omega]) / self.h
        return out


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


class _StructuredEvaluator:
    """Evaluate the map in O(n) each time (large n)."""

    def __init__(self, step_map: _StepMap) -> None:
        self._map = step_map

    def begin(self, z: np.ndarray) -> None:
        self._zk = z

    def evaluate(self, force: np.ndarray) -> np.ndarray:
        return self._map(self._zk, force)


class _TabulatedEvaluator:
    """The same map as two precomputed matrices ``Z = L z + H F`` (small n: fewer calls)."""

    def __init__(self, step_map: _StepMap) -> None:
        zero_f = np.zeros(step_map.n + 1)
        zero_z = np.zeros(step_map.nx + step_map.nu)
        self._lin = np.column_stack([step_map(e, zero_f) for e in np.eye(zero_z.size)])
        self._resp = np.column_stack([step_map(zero_z, e) for e in np.eye(zero_f.size)])

    def begin(self, z: np.ndarray) -> None:
        self._z0 = self._lin @ z

    def evaluate(self, force: np.ndarray) -> np.ndarray:
        return self._z0 + self._resp @ force


class _Rollback:
    """A failed step leaves a stepper as it was: counters and energy flows are restored (in
    place: owners hold references to them), so the next valid step gives what it would have."""

    stats: StepStatistics
    flows: EnergyFlows | None

    def _save(self) -> tuple:
        flows = self.flows
        return (dataclasses.replace(self.stats),
                None if flows is None else dataclasses.replace(flows))

    def _restore(self, saved: tuple) -> None:
        stats, flows = saved
        self.stats.__dict__.update(stats.__dict__)
        if flows is not None:
            self.flows.__dict__.update(flows.__dict__)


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
                 max_iterations: int = DEFAULT_MAX_ITERATIONS, solver: str = "auto") -> None:
        dt, substeps = _check_step(dt, substeps)
        self.system = system
        self.dt = dt
        self.substeps = substeps
        self.tol = tol
        self.max_iterations = max_iterations
        self.stats = StepStatistics()
        step_map, solver = self._build(system, dt / substeps, solver)
        if solver == "dense":
            self._eval = _TabulatedEvaluator(step_map)
        elif solver == "banded":
            self._eval = _StructuredEvaluator(step_map)
        else:
            raise ValueError(f"solver must be auto, dense or banded, got {solver!r}")
        self.solver = solver
        self._map = step_map
        # velocity change per unit force change: bounds the iteration error from |dF|
        resp = _TabulatedEvaluator(step_map)._resp if solver == "banded" else self._eval._resp
        self._gain = float(np.linalg.norm(resp[step_map.v_m], 2))
        self._force = np.zeros(system.beam.n + 1)
        self._force_old = self._force
        self._z = np.empty(step_map.nx + step_map.nu)
        self._omega = system.layout.omega
        self.flows: EnergyFlows | None = None

    def enable_energy_ledger(self) -> EnergyFlows:
        """Start accumulating :class:`EnergyFlows` (in :attr:`flows`) at every substep."""
        self.flows = EnergyFlows()
        return self.flows

    def _build(self, system: ArmSystem, h: float, solver: str) -> tuple[_StepMap, str]:
        raise NotImplementedError

    def advance(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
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
        z = self._z
        nx = x.shape[0]
        saved = self._save()
        with np.errstate(over="ignore", invalid="ignore"):
            z[nx:] = u
            for _ in range(self.substeps):
                z[:nx] = x
                x = self._substep(z, abs(x[self._omega]))
            finite = math.isfinite(float(x @ x))
        if not finite:
            self._restore(saved)  # the stepper stays usable: the failed step never happened
            raise IntegrationError("state became non-finite")
        return x

    def _save(self) -> tuple:
        return (self._force, self._force_old) + super()._save()

    def _restore(self, saved: tuple) -> None:
        self._force, self._force_old = saved[:2]
        super()._restore(saved[2:])

    def _substep(self, z: np.ndarray, omega: float) -> np.ndarray:
        m, ev = self._map, self._eval
        ev.begin(z)
        # predictor: the force extrapolated linearly from the last two steps
        force = 2.0 * self._force - self._force_old
        limit = (self.tol * (1.0 + omega) / self._gain) ** 2
        iterations, converged = 0, False
        while iterations < self.max_iterations:
            iterations += 1
            big = ev.evaluate(force)
            sw = big[m.sw_m]
            om_m = big[m.omega_m]
            # [w_dot_m . S w_m, w_m . S w_m]
            coriolis, inertia = big[m.rates_and_deflections].reshape(2, -1) @ sw
            new = np.empty_like(force)
            np.multiply(sw, om_m * om_m, out=new[1:])
            new[0] = -2.0 * om_m * coriolis - inertia * big[m.theta_dd]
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
        x_new = ev.evaluate(force)[m.x_new]
        if self.flows is not None:
            m.add_flows(self.flows, z, force, x_new)
        return x_new


class ImplicitMidpoint(_IteratedStepper):
    """Implicit midpoint rule on ``system`` with a fixed step (any drive, O(n) for large n).

    Parameters
    ----------
    system : ArmSystem
        The model.
    dt : float
        Step advanced by one call of :meth:`advance`, s.
    substeps : int, optional
        Midpoint steps of ``dt / substeps`` per call.
    tol : float, optional
        Relative tolerance of the iteration, on the midpoint velocities.
    max_iterations : int, optional
        Iterations after which a step is taken as is and counted in
        :attr:`stats.unconverged <StepStatistics.unconverged>`.
    solver : {"auto", "dense", "banded"}, optional
        How the linear map is evaluated (same results to rounding; ``auto`` picks by ``n``).
    """

    name = "midpoint"

    def _build(self, system: ArmSystem, h: float, solver: str) -> tuple[_StepMap, str]:
        if solver == "auto":
            solver = "dense" if system.beam.n <= DENSE_SOLVER_MAX_SEGMENTS else "banded"
        return _MidpointMap(system, h), solver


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
    The armature current, when present, is advanced by forward Euler.
    """

    name = "central-difference"
    order = 1

    def __init__(self, system: ArmSystem, dt: float, substeps: int = 1) -> None:
        dt, substeps = _check_step(dt, substeps)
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

    def advance(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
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
    m = beam.n + 1
    mass = beam.mass_matrix(np.zeros(beam.n), system.hub_inertia - beam.rigid_inertia)
    stiff = np.zeros((m, m))
    stiff[1:, 1:] = beam.stiffness.dense()
    lam = eigh(stiff, mass, eigvals_only=True)
    omega = np.sqrt(lam[lam > 1e-9 * lam.max()])
    zeta = 0.5 * beam.damping_factor * omega
    return float(np.min(2.0 / omega * (np.sqrt(1.0 + zeta ** 2) - zeta)))


def exponential_rounding(system: ArmSystem, h: float) -> float:
    """Estimated relative rounding error ``eps ||h A||_1`` of the exponential integrator's
    step ``h`` (s) on ``system`` (see :data:`EXPONENTIAL_MAX_ROUNDING`)."""
    with np.errstate(over="ignore", invalid="ignore"):
        norm = float(np.linalg.norm(linearize(system, 0.0).A, 1)) * h
    return float(np.finfo(float).eps) * norm if math.isfinite(norm) else math.inf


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


_STEPPERS = {"exponential": lambda: ExponentialIntegrator,
             "midpoint": lambda: ImplicitMidpoint,
             "central-difference": lambda: ExplicitCentralDifference}


def make_stepper(system: ArmSystem, dt: float, integrator: str = "auto",
                 substeps: int = 1):
    """Build a stepper by name (see :data:`INTEGRATORS` and :func:`resolve_integrator`).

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
    try:
        with np.errstate(over="raise", divide="raise", invalid="raise"):
            return _STEPPERS[name]()(system, dt, substeps)
    except ParameterError:
        raise
    except NUMERIC_ERRORS as exc:
        raise build_error(system.params, f"the {name} step of dt = {dt:g} s", exc) from None


def _check_step(dt: float, substeps: int) -> tuple[float, int]:
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0.0:
        raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
    if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    return dt, int(substeps)
