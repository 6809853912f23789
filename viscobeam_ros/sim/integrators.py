"""Fixed-step integrators of the arm: exponential, implicit midpoint, explicit central difference.

:func:`make_stepper` builds one (``"auto"``: exponential for small ``n`` with a free hub,
midpoint otherwise).  The schemes, their accuracy, stability and energy book-keeping:
docs/model.md, section "Integrators".
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_solve_banded, cholesky_banded, eigh, expm

from ..model.parameters import NUMERIC_ERRORS, ParameterError, build_error
from ..model.statespace import linearize, second_order_matrices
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


#: Step engines: the compiled step program (sim/kernels.py) and the numpy reference.
ENGINES = ("compiled", "numpy")
#: The engine of every stepper unless asked otherwise (the numpy reference is for the
#: equivalence tests and the central-difference scheme, which has no compiled kernel).
DEFAULT_ENGINE = "compiled"
#: Relative tolerance of the banded path's Lanczos estimate of the iteration gain (the
#: largest eigenvalue of the symmetric velocity response): it only scales the stopping
#: test, where 1e-10 is far below any effect (the dense path's exact norm agrees to 1e-13).
GAIN_TOLERANCE = 1e-10


#: Relative tolerance of the Lanczos estimate of the highest mode in
#: :func:`explicit_stability_limit` beyond the dense size: the top modes cluster as n grows
#: (n = 4096: 0.2 s, and the limit within 1e-5 of a 1e-8 estimate that takes 7 s).
STABILITY_LIMIT_TOLERANCE = 1e-4


#: Why a step from a finite state and input can fail: the rotational forces (centrifugal,
#: Coriolis, ``w^T S w theta''``) are iterated as weak forces against the Schur complement
#: ``J_0 - b^T M_w^-1 b`` of the hub row; when ``w^T S w`` approaches it (e.g. a payload
#: thousands of times the link's mass on a light hub) the iteration diverges.
DIVERGED_HINT = ("; the iteration on the rotational forces diverged (w^T S w approaches the "
                 "hub's inertia J_0 - b^T M^-1 b: a payload too heavy for the hub inertia, "
                 "or a deflection too large for the model?)")
#: Friction modes of a step (:meth:`_IteratedStepper._friction_step`); sliding is +1 or -1.
_STICK, _STOP = 0, 2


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


class _MidpointMap(_StepMap):
    """One midpoint step as a linear map of ``z = [x_k, u_k]`` and the nonlinear force ``F``.

    With the nonlinear generalised force ``F`` (hub row: Coriolis and ``w^T S w theta''``;
    beam rows: centrifugal ``theta'^2 S w``) given, the midpoint equations are linear::

        A v_m = (2/h) M_0 v_k - K w_k + e_theta (N K_m i_m + T_dist) + F
        A = [[(2/h) J_0 + N K_m kappa + c_v, (2/h) b^T], [(2/h) b, P]],
        P = (2/h) M_w + (h/2 + eta/E) K   (banded, symmetric positive definite, constant)

    (the armature current ``i_m = g_V V + g_i i_k - kappa v0_m`` is eliminated exactly; a
    flexible joint adds the motor-side row, coupled to the hub row by the joint spring and
    damper: a 2 x 2 system after the beam).  :meth:`__call__` returns the stacked vector
    ``Z`` of everything the iteration needs: the new state, the midpoint velocities ``v_m``,
    deflections ``w_m``, ``S w_m`` and the hub acceleration ``theta''_m``; ``Z`` is linear in
    ``(z, F)``.  Cost O(n): one banded Cholesky solve and a Schur complement on the hub row.
    """

    def __init__(self, system: ArmSystem, h: float) -> None:
        super().__init__(system, h)
        lay, beam = system.layout, system.beam
        motor = system.params.motor
        self.prescribed = system.drive == "prescribed"
        self.flexible = system.flexible
        c = 2.0 / h
        if lay.has_current:
            denom = 2.0 * motor.inductance / h + motor.resistance
            self.gv, self.gi = 1.0 / denom, 2.0 * motor.inductance / h / denom
            self.kappa, self.gain = motor.torque_gain / denom, motor.torque_gain
        else:
            self.gv = self.gi = self.kappa = self.gain = 0.0
        p = beam.beam_mass.scaled_sum(c, beam.stiffness, 0.5 * h + beam.damping_factor)
        self._factor = cholesky_banded(p.upper_ab(), lower=False)
        self._b, self._mv, self._j0 = beam.coupling, beam.mass_matvec, system.hub_inertia
        self._m, self._diagonal = beam.mass, beam.tip_inertia == 0.0
        self._z = self._solve_p(self._b)
        hub_schur = c * self._j0 - c * c * float(self._b @ self._z)
        actuator = self.gain * self.kappa + system.viscous_friction
        if self.flexible:
            # joint spring and damper at the midpoint: k (phi_m - theta_m) + c_j (rates)
            self._k = system.joint_stiffness
            self._beta = 0.5 * h * system.joint_stiffness + system.joint_damping
            motor_row = c * system.motor_inertia + actuator
            self._s_motor = motor_row + self._beta
            self._s_hub = hub_schur + self._beta
            # (a + beta)(b + beta) - beta^2 without cancelling the stiff joint's beta^2
            self._det = self._beta * (motor_row + hub_schur) + motor_row * hub_schur
            self._jm = system.motor_inertia
        else:
            self._schur = c * self._j0 + self.gain * self.kappa \
                - c * c * float(self._b @ self._z)
            if system.viscous_friction:
                self._schur += system.viscous_friction
        self._spin, self._stiff = beam.spin.matvec, beam.stiffness.matvec
        if not (math.isfinite(self._s_hub if self.flexible else self._schur)):
            raise FloatingPointError("the midpoint map's hub row is not finite")

    def _solve_p(self, r: np.ndarray) -> np.ndarray:
        return cho_solve_banded((self._factor, False), r, check_finite=False)

    def __call__(self, z: np.ndarray, force: np.ndarray) -> np.ndarray:
        lay, h, c = self.lay, self.h, 2.0 / self.h
        x, u = z[:self.nx], z[self.nx:]
        w, v = x[lay.w], x[lay.v]
        hub = self.hub
        om, wd = v[hub], v[hub + 1:]
        out = np.empty(self.size)
        vm = out[self.v_m]
        if self.prescribed:
            # hub row replaced by theta''_m = u: only the beam rows are solved
            vm0 = om + 0.5 * h * u[0]
            vm[0] = vm0
            inertia = c * self._m * wd if self._diagonal else c * self._mv(wd)
            vm[1:] = self._solve_p(inertia - self._stiff(w) - self._b * u[0] + force[1:])
            rate0 = vm0
        else:
            r_theta = c * (self._j0 * om + float(self._b @ wd)) + force[hub]
            drive = 0.0
            if lay.has_current:
                drive = self.gain * (self.gv * u[0] + self.gi * x[0])
            elif not self.flexible:
                r_theta += u[0]
            r_w = c * (self._b * om + self._mv(wd)) - self._stiff(w) + force[hub + 1:]
            t = self._solve_p(r_w)
            if not self.flexible:
                if lay.has_current:
                    r_theta += drive + u[1]
                vm0 = (r_theta - c * float(self._b @ t)) / self._schur
                rate0 = vm0
            else:
                twist = self._k * (x[lay.motor_angle] - x[lay.theta])
                r_motor = c * self._jm * v[0] + force[0] - twist \
                    + (drive if lay.has_current else u[0])
                r_hub = r_theta + twist - c * float(self._b @ t)
                if lay.has_current:
                    r_hub += u[1]
                rate0 = (self._s_hub * r_motor + self._beta * r_hub) / self._det
                vm0 = (self._beta * r_motor + self._s_motor * r_hub) / self._det
                vm[0] = rate0
            vm[hub] = vm0
            vm[hub + 1:] = t - (c * vm0) * self._z
        new = out[self.x_new]
        new[lay.q] = x[lay.q] + h * vm
        new[lay.v] = 2.0 * vm - v
        if lay.has_current:
            i_m = self.gv * u[0] + self.gi * x[0] - self.kappa * rate0
            new[0] = 2.0 * i_m - x[0]
        w_m = out[self.w_m]
        w_m[:] = w + 0.5 * h * vm[hub + 1:]
        out[self.sw_m] = self._spin(w_m)
        out[self.theta_dd] = c * (vm0 - om)
        return out

    def locked(self, z: np.ndarray, force: np.ndarray) -> tuple[np.ndarray, float]:
        """The held output: the torque that zeroes its end rate makes its midpoint rate zero
        too (the start rate is zero), so it does not move over the step."""
        free = self(z, force)
        column = self.friction_column()
        reaction = -free[self.out_rate] / column[self.out_rate]
        return free + reaction * column, float(reaction)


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
        if self._charge[locked] is None:
            block = self._locked_block if locked else self._block
            size = block.shape[0]
            vl = np.zeros((2 * size, 2 * size))
            vl[:size, :size] = block * self.h
            vl[:size, size:] = np.eye(size) * self.h
            self._charge[locked] = expm(vl)[0, size:].copy()   # e_0^T int e^{s block} ds
        return self._charge[locked]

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


class _StructuredEvaluator:
    """Evaluate the map in O(n) each time (large n)."""

    def __init__(self, step_map: _StepMap, locked: bool = False) -> None:
        self._map = step_map
        self.friction = step_map.friction_column() if locked else None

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
        self._lin = np.column_stack([step_map(e, zero_f) for e in np.eye(zero_z.size)])
        self._resp = np.column_stack([step_map(zero_z, e) for e in np.eye(zero_f.size)])
        self._v_m = step_map.v_m
        self.friction = self._resp[:, 0].copy() if locked else None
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
        self._z0 = self._lin @ z
        self._z0_held = None              # the held map's part, when a step needs it

    def evaluate(self, force: np.ndarray) -> np.ndarray:
        return self._z0 + self._resp @ force

    def evaluate_locked(self, force: np.ndarray) -> tuple[np.ndarray, float]:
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


class _CompiledState:
    """A stepper on the compiled engine: its step program and mutable memory (force,
    previous force, energy flows; step counters), mirrored into the stepper's
    :class:`StepStatistics` and :class:`EnergyFlows` after every call."""

    def __init__(self, stepper: "_IteratedStepper") -> None:
        from . import kernels
        self.kernels = kernels
        self.stepper = stepper
        self.ints, self.floats = step_program(stepper)
        #: The compile-time switches of the kernels (``kernels.program_flags``).
        self.flags = kernels.program_flags(self.ints)
        nf = stepper._map.nf
        self.mem = np.zeros(2 * nf + kernels.N_FLOWS)
        self.flows = self.mem[2 * nf:]
        self.counts = np.zeros(3, dtype=np.int64)
        self.buf = np.empty(kernels.scratch_size(self.ints))
        self._shapes = (stepper._map.nx, stepper._map.nu)

    def fresh(self, stepper: "_IteratedStepper") -> "_CompiledState":
        """The same program for ``stepper`` with zeroed memory and counters."""
        other = copy.copy(self)
        other.stepper = stepper
        other.mem = np.zeros_like(self.mem)
        other.flows = other.mem[self.mem.size - self.kernels.N_FLOWS:]
        other.counts = np.zeros_like(self.counts)
        other.buf = np.empty_like(self.buf)
        return other

    def check(self, x: np.ndarray, u) -> tuple[np.ndarray, np.ndarray]:
        """``x`` and ``u`` as contiguous float arrays of the stepper's sizes."""
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        if x.shape != (self._shapes[0],) or u.shape != (self._shapes[1],):
            raise ValueError(f"state and input must have shapes ({self._shapes[0]},) and "
                             f"({self._shapes[1]},), got {x.shape} and {u.shape}")
        return x, u

    def advance(self, x: np.ndarray, u) -> np.ndarray:
        x, u = self.check(x, u)
        out = np.empty_like(x)
        status = self.kernels.advance(self.ints, self.floats, self.mem, self.counts, x, u,
                                      out, self.buf, *self.flags)
        self.sync()
        if status != self.kernels.OK:
            raise IntegrationError(failure_message(status == self.kernels.DIVERGED))
        return out

    def warm_up(self, x: np.ndarray) -> None:
        """One step from ``x`` at zero input on copies of the memory: compiles (or loads)
        the kernel of :meth:`advance` and changes nothing."""
        x, u = self.check(x, np.zeros(self._shapes[1]))
        self.kernels.advance(self.ints, self.floats, self.mem.copy(), self.counts.copy(), x,
                             u, np.empty_like(x), np.empty_like(self.buf), *self.flags)

    def sync(self) -> None:
        """Mirror counters and flows into the stepper's dataclasses."""
        stats, counts = self.stepper.stats, self.counts
        stats.steps, stats.iterations, stats.unconverged = (int(v) for v in counts)
        flows = self.stepper.flows
        if flows is not None:
            values = self.flows
            flows.input_work, flows.dissipated = float(values[0]), float(values[1])
            flows.joint, flows.friction = float(values[2]), float(values[3])


def failure_message(diverged: bool) -> str:
    """The :class:`IntegrationError` text of a failed step (with the divergence hint)."""
    return "state became non-finite" + (DIVERGED_HINT if diverged else "")


def step_program(stepper: "_IteratedStepper") -> tuple[np.ndarray, np.ndarray]:
    """The compiled kernels' description of ``stepper``'s step: ``(ints, floats)``, the
    sizes, flags and array offsets (slots ``I_*``, ``O_*`` of sim/kernels.py) and the
    scalars (``F_*``) and arrays they point to -- the same matrices the numpy reference
    evaluates."""
    from . import kernels as k
    system, m, ev = stepper.system, stepper._map, stepper._eval
    lay, beam = system.layout, system.beam
    motor = system.params.motor
    ints = np.zeros(k.N_INTS, dtype=np.int64)
    scalars = np.zeros(k.N_SCALARS)
    arrays: list[np.ndarray] = []
    offset = [k.N_SCALARS]

    def put(slot: int, array: np.ndarray) -> None:
        ints[slot] = offset[0]
        flat = np.ascontiguousarray(array, dtype=float).reshape(-1)
        arrays.append(flat)
        offset[0] += flat.size

    tabulated = isinstance(ev, _TabulatedEvaluator)
    exponential = isinstance(m, _ExponentialMap)
    ints[k.I_KIND] = k.TABULATED if tabulated else k.BANDED
    ints[k.I_FLOWS] = 1 if exponential else 0
    ints[k.I_NX], ints[k.I_NU], ints[k.I_NF], ints[k.I_N] = m.nx, m.nu, m.nf, m.n
    ints[k.I_SIZE], ints[k.I_HUB] = m.size, m.hub
    ints[k.I_SUBSTEPS], ints[k.I_MAXIT] = stepper.substeps, stepper.max_iterations
    ints[k.I_FRICTION] = stepper._friction
    ints[k.I_EXTENDED] = _extended(system)
    ints[k.I_DRIVE] = {"motor": k.MOTOR, "torque": k.TORQUE,
                       "prescribed": k.PRESCRIBED}[system.drive]
    ints[k.I_CURRENT], ints[k.I_FLEXIBLE] = lay.has_current, system.flexible
    ints[k.I_THETA], ints[k.I_OMEGA], ints[k.I_TIP] = lay.theta, lay.omega, lay.tip
    ints[k.I_W], ints[k.I_WDOT] = lay.w.start, lay.wdot.start
    ints[k.I_OUT_RATE], ints[k.I_OUT_ANGLE] = lay.output_rate, lay.output_angle
    ints[k.I_MOTOR_ANGLE] = lay.motor_angle if system.flexible else 0
    ints[k.I_MOTOR_RATE] = lay.motor_rate if system.flexible else 0
    ints[k.I_SET_VALUED] = system.set_valued_friction
    scalars[k.F_H], scalars[k.F_DT] = m.h, stepper.dt
    scalars[k.F_TOL], scalars[k.F_GAIN] = stepper.tol, stepper._gain
    scalars[k.F_MOBILITY] = stepper._mobility
    scalars[k.F_BREAKAWAY], scalars[k.F_COULOMB] = system.breakaway, system.coulomb
    scalars[k.F_VISCOUS] = system.viscous_friction
    scalars[k.F_JOINT_K], scalars[k.F_JOINT_C] = system.joint_stiffness, system.joint_damping
    scalars[k.F_MOTOR_J], scalars[k.F_HUB_J] = system.motor_inertia, system.hub_inertia
    scalars[k.F_ETA], scalars[k.F_TIP_J] = beam.damping_factor, beam.tip_inertia
    scalars[k.F_RESISTANCE], scalars[k.F_INDUCTANCE] = motor.resistance, motor.inductance
    scalars[k.F_TORQUE_GAIN] = motor.torque_gain
    scalars[k.F_SM_DEN] = beam._sm_denominator
    for slot, matrix in ((k.O_SPIN, beam.spin), (k.O_STIFF, beam.stiffness)):
        put(slot, matrix.upper_ab())
    ints[k.I_SPIN_BW] = len(beam.spin.diagonals) - 1
    ints[k.I_STIFF_BW] = len(beam.stiffness.diagonals) - 1
    for slot, vector in ((k.O_MASS, beam.mass), (k.O_COUPLING, beam.coupling),
                         (k.O_NODES, beam.x), (k.O_SLOPE, beam.tip_slope),
                         (k.O_DINVC, beam._d_inv_c)):
        put(slot, vector)
    if stepper._friction:
        put(k.O_FRICTION, ev.friction)
    if tabulated:
        # the new state's rows (the kernel derives the rest of Z)
        new = m.x_new
        put(k.O_L, ev._lin[new])
        put(k.O_H, ev._resp[new])
        if stepper._friction:
            put(k.O_LH, ev._lin_held[new])
            put(k.O_HH, ev._resp_held[new])
            put(k.O_RZ, ev._react_z)
            put(k.O_RF, ev._react_f)
    else:
        put(k.O_CHOL, m._factor)
        ints[k.I_CHOL_BW] = m._factor.shape[0] - 1
        put(k.O_ZB, m._z)
        scalars[k.F_GV], scalars[k.F_GI], scalars[k.F_KAPPA] = m.gv, m.gi, m.kappa
        if system.flexible:
            scalars[k.F_BETA], scalars[k.F_DET] = m._beta, m._det
            scalars[k.F_S_MOTOR], scalars[k.F_S_HUB] = m._s_motor, m._s_hub
        else:
            scalars[k.F_SCHUR] = m._schur
    if exponential:
        forms = m.flow_forms(locked=False)
        ints[k.I_NFORMS] = len(forms)
        put(k.O_FORMS, np.concatenate(forms))
        if lay.has_current:
            put(k.O_CHARGE, m.charge_row(locked=False))
        if stepper._friction:
            put(k.O_FORMS_HELD, np.concatenate(m.flow_forms(locked=True)))
            if lay.has_current:
                put(k.O_CHARGE_HELD, m.charge_row(locked=True))
    ints[k.I_SCRATCH:k.I_SCRATCH + 9] = k.scratch_layout(ints)
    floats = np.concatenate([scalars] + arrays)
    return ints, floats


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
                 max_iterations: int = DEFAULT_MAX_ITERATIONS, solver: str = "auto",
                 engine: str = DEFAULT_ENGINE) -> None:
        dt, substeps = _check_step(dt, substeps)
        self.system = system
        self.dt = dt
        self.substeps = substeps
        self.tol = tol
        self.max_iterations = max_iterations
        self.stats = StepStatistics()
        #: Set-valued friction: each step resolves stick, stop or slip (docs/model.md).
        self._friction = system.set_valued_friction and system.drive != "prescribed"
        step_map, solver = self._build(system, dt / substeps, solver)
        if solver == "dense":
            self._eval = _TabulatedEvaluator(step_map, self._friction)
        elif solver == "banded":
            self._eval = _StructuredEvaluator(step_map, self._friction)
        else:
            raise ValueError(f"solver must be auto, dense or banded, got {solver!r}")
        self.solver = solver
        self._map = step_map
        # velocity change per unit force change: bounds the iteration error from |dF|
        self._gain = (self._eval.velocity_gain() if solver == "dense"
                      else _banded_velocity_gain(step_map))
        self._mobility = 1.0
        if self._friction:
            # end rate of the gearbox output per unit friction torque (> 0)
            self._mobility = float(self._eval.friction[step_map.out_rate])
        self._force = np.zeros(system.layout.coordinates)
        self._force_old = self._force
        self._z = np.empty(step_map.nx + step_map.nu)
        self._omega = system.layout.omega
        self.flows: EnergyFlows | None = None
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
        #: ``"compiled"`` (the step program in sim/kernels.py) or ``"numpy"`` (the reference).
        self.engine = engine
        self._compiled: _CompiledState | None = None
        if engine == "compiled":
            self._compiled = _CompiledState(self)

    def enable_energy_ledger(self) -> EnergyFlows:
        """Start accumulating :class:`EnergyFlows` (in :attr:`flows`) at every substep."""
        self.flows = EnergyFlows()
        if self._compiled is not None:
            self._compiled.flows[:] = 0.0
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
        if self._compiled is not None:
            other._compiled = self._compiled.fresh(other)
        return other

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
        if self._compiled is not None:
            return self._compiled.advance(x, u)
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
            diverged = self.stats.unconverged > saved[2].unconverged and \
                math.isfinite(float(z @ z))
            self._restore(saved)  # the stepper stays usable: the failed step never happened
            raise IntegrationError(failure_message(diverged))
        return x

    def _save(self) -> tuple:
        return (self._force, self._force_old) + super()._save()

    def _restore(self, saved: tuple) -> None:
        self._force, self._force_old = saved[:2]
        super()._restore(saved[2:])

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
        m = self._map
        if mode == _STOP:
            torque = -free[m.out_rate] / self._mobility
            big = free + torque * self._eval.friction
            big[m.out_rate] = 0.0                   # exact rest (the rest is rounding)
            big[m.out_rate_m] = 0.5 * z[m.out_rate]
            return big, float(torque), mode
        torque = -self.system.coulomb * mode
        return (free + torque * self._eval.friction if torque else free), torque, mode

    def _hold(self, big: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Make the held output exactly still (its angle, end and midpoint rate)."""
        m = self._map
        big[m.out_rate] = 0.0
        big[m.out_angle] = z[m.out_angle]
        big[m.out_rate_m] = 0.0
        return big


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
    The armature current, when present, is advanced by forward Euler.  Payload, flexible
    joint and viscous friction come through the accelerations; Coulomb friction and
    stiction (set-valued) are refused.
    """

    name = "central-difference"
    order = 1
    engine = "numpy"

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
    if beam.n <= DENSE_SOLVER_MAX_SEGMENTS:
        mass, _, stiff = second_order_matrices(system, system.rest_state())
        lam = eigh(stiff, mass, eigvals_only=True)
        omega = np.sqrt(lam[lam > 1e-9 * lam.max()])
    else:
        # the bound falls with the frequency, so the highest mode sets it: one Lanczos
        # eigenvalue of the sparse (O(n)) pencil instead of the dense spectrum
        from scipy.sparse.linalg import eigsh
        mass, stiff = _sparse_mass_stiffness(system)
        lam = eigsh(stiff, k=1, M=mass, which="LA", tol=STABILITY_LIMIT_TOLERANCE,
                    v0=np.ones(mass.shape[0]), return_eigenvectors=False)
        omega = np.sqrt(lam)
    zeta = 0.5 * beam.damping_factor * omega
    return float(np.min(2.0 / omega * (np.sqrt(1.0 + zeta ** 2) - zeta)))


def _sparse_mass_stiffness(system: ArmSystem):
    """``M`` and ``K`` of :func:`~viscobeam_ros.model.statespace.second_order_matrices` at
    rest as sparse matrices (arrow mass matrix, banded stiffness): O(n) entries."""
    from scipy import sparse
    beam, n = system.beam, system.beam.n

    def banded(matrix) -> sparse.spmatrix:
        upper = sparse.diags(list(matrix.diagonals), list(range(len(matrix.diagonals))),
                             shape=(n, n))
        return upper + sparse.triu(upper, 1).T

    b = sparse.csr_matrix(beam.coupling[None, :])
    mass = sparse.bmat([[sparse.csr_matrix([[system.hub_inertia]]), b],
                        [b.T, banded(beam.beam_mass)]])
    stiff = sparse.block_diag((sparse.csr_matrix((1, 1)), banded(beam.stiffness)))
    if system.flexible:
        k = system.joint_stiffness
        mass = sparse.block_diag((sparse.csr_matrix([[system.motor_inertia]]), mass))
        joint = sparse.csr_matrix(([k, -k, -k, k], ([0, 0, 1, 1], [0, 1, 0, 1])),
                                  shape=(n + 2, n + 2))
        stiff = sparse.block_diag((sparse.csr_matrix((1, 1)), stiff)) + joint
    return sparse.csc_matrix(mass), sparse.csc_matrix(stiff)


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
                 substeps: int = 1, engine: str = DEFAULT_ENGINE):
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
        with np.errstate(over="raise", divide="raise", invalid="raise"):
            return _STEPPERS[name]()(system, dt, substeps, **options)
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
