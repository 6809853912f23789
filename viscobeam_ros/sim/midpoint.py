"""The implicit midpoint rule: its O(n) step map (banded solve, hub-row Schur complement).

docs/model.md, "Integrators".
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import cho_solve_banded, cholesky_banded

from ..model.system import ArmSystem
from .iterated import _IteratedStepper
from .stepping import DENSE_SOLVER_MAX_SEGMENTS, _StepMap

#: Beam size up to which the compiled midpoint step runs the tabulated (dense) map: beyond it
#: the banded solve is faster (recorded step, us: n = 8 dense 1.23 / banded 1.38, n = 16
#: 2.33 / 2.13, n = 64 19.7 / 6.5; docs/benchmarks.md, "Speed of the compiled core").  The
#: numpy reference keeps :data:`DENSE_SOLVER_MAX_SEGMENTS` (its call overhead moves the
#: crossover to n = 64).
COMPILED_DENSE_MAX_SEGMENTS = 12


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
        How the linear map is evaluated (same results to rounding; ``auto`` picks by ``n``
        and the engine: :data:`COMPILED_DENSE_MAX_SEGMENTS`, :data:`DENSE_SOLVER_MAX_SEGMENTS`).
    """

    name = "midpoint"

    def _build(self, system: ArmSystem, h: float, solver: str) -> tuple[_StepMap, str]:
        if solver == "auto":
            largest = (COMPILED_DENSE_MAX_SEGMENTS if self.engine == "compiled"
                       else DENSE_SOLVER_MAX_SEGMENTS)
            solver = "dense" if system.beam.n <= largest else "banded"
        return _MidpointMap(system, h), solver
