"""A stepper on the compiled engine: its step program for sim/kernels.py and its memory.

:func:`step_program` describes a stepper's step -- sizes, flags, offsets, scalars and the
same matrices the numpy reference evaluates -- for the kernels; docs/model.md, "Compiled
core".
"""

from __future__ import annotations

import copy
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from .program import (BANDED, MOTOR, N_INTS, N_SCALARS, N_SCRATCH, PRESCRIBED, SLOTS,
                      TABULATED, TORQUE, ProgramView, scratch_layout)
from ..model.system import ArmSystem
from .stepping import (EnergyFlows, IntegrationError, StepStatistics, _extended,
                       _TabulatedEvaluator, failure_message)


class CompilableStepper(Protocol):
    """What a program reads of its stepper (sim/iterated.py's steppers have it).

    The map and its evaluator are the midpoint map's (sim/midpoint.py) or the tabulated
    one's; their private matrices are read by name, so they are ``Any`` here (importing
    their classes would close a cycle: iterated.py builds :class:`CompiledProgram`).
    """

    system: ArmSystem
    dt: float
    substeps: int
    tol: float
    max_iterations: int
    stats: StepStatistics
    flows: EnergyFlows | None
    _map: Any
    _eval: Any
    _friction: bool
    _gain: float
    _mobility: float


class CompiledProgram:
    """A stepper on the compiled engine: its step program and mutable memory (force,
    previous force, energy flows; step counters), mirrored into the stepper's
    :class:`StepStatistics` and :class:`EnergyFlows` after every call.

    The public ``program`` of a :class:`~viscobeam_ros.sim.stepper.Stepper` on that engine.

    Attributes
    ----------
    ints, floats : ndarray
        The step program (``step_program``): slots of sim/program.py and the arrays and
        scalars they point to.  Shared, read-only, by every :meth:`fresh` copy.
    flags : tuple
        The compile-time switches of the kernels (``program.program_flags``).
    mem : ndarray
        The force, the previous force and the energy flows (J), this stepper's own.
    counts : ndarray of int64
        Steps, iterations and unconverged steps, this stepper's own.
    buf : ndarray
        The kernels' scratch (``program.scratch_size`` floats).
    """

    def __init__(self, stepper: CompilableStepper) -> None:
        from . import kernels
        self.kernels = kernels
        self.stepper = stepper
        self.ints, self.floats = step_program(stepper)
        self.flags = kernels.program_flags(self.ints)
        nf = stepper._map.nf
        self.mem = np.zeros(2 * nf + kernels.N_FLOWS)
        self.flows = self.mem[2 * nf:]
        self.counts = np.zeros(3, dtype=np.int64)
        self.buf = np.empty(kernels.scratch_size(self.ints))
        self._shapes = (stepper._map.nx, stepper._map.nu)

    def fresh(self, stepper: CompilableStepper) -> CompiledProgram:
        """The same program for ``stepper`` with zeroed memory and counters."""
        other = copy.copy(self)
        other.stepper = stepper
        other.mem = np.zeros_like(self.mem)
        other.flows = other.mem[self.mem.size - self.kernels.N_FLOWS:]
        other.counts = np.zeros_like(self.counts)
        other.buf = np.empty_like(self.buf)
        return other

    def check(self, x: np.ndarray, u: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``x`` and ``u`` as contiguous float arrays of the stepper's sizes."""
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        if x.shape != (self._shapes[0],) or u.shape != (self._shapes[1],):
            raise ValueError(f"state and input must have shapes ({self._shapes[0]},) and "
                             f"({self._shapes[1]},), got {x.shape} and {u.shape}")
        return x, u

    def advance(self, x: np.ndarray, u: ArrayLike) -> np.ndarray:
        x, u = self.check(x, u)
        out = np.empty_like(x)
        status = self.kernels.advance(self.ints, self.floats, self.mem, self.counts, x, u, 0,
                                      out, self.buf, *self.flags)
        self.sync()
        if status != self.kernels.OK:
            raise IntegrationError(failure_message(status == self.kernels.DIVERGED))
        return out

    def record(self, x: np.ndarray, inputs: np.ndarray, steps: int, first: int,
               data: np.ndarray, states: np.ndarray) -> tuple[int, IntegrationError | None]:
        """The recorded loop (``kernels.run``): rows of ``data`` (and ``states``, if it
        has rows) from step ``first`` on, stepping ``x`` in place after each row, up to
        ``steps`` steps; the stepper's counters and flows follow.

        Returns
        -------
        taken : int
            Steps taken.
        failure : IntegrationError or None
            The error of a failed step (``x`` and the memory are those before it).
        """
        kernels = self.kernels
        status, taken = kernels.run(self.ints, self.floats, self.mem, self.counts, x,
                                    np.ascontiguousarray(inputs), steps, first, data, states,
                                    self.buf, *self.flags)
        self.sync()
        if status != kernels.OK:
            return int(taken), IntegrationError(failure_message(status == kernels.DIVERGED))
        return int(taken), None

    def warm_up(self, x: np.ndarray) -> None:
        """One step from ``x`` at zero input on copies of the memory: compiles (or loads)
        the kernel of :meth:`advance` and changes nothing."""
        x, u = self.check(x, np.zeros(self._shapes[1]))
        self.kernels.advance(self.ints, self.floats, self.mem.copy(), self.counts.copy(), x,
                             u, 0, np.empty_like(x), np.empty_like(self.buf), *self.flags)

    def sync(self) -> None:
        """Mirror counters and flows into the stepper's dataclasses."""
        stats, counts = self.stepper.stats, self.counts
        stats.steps, stats.iterations, stats.unconverged = (int(v) for v in counts)
        flows = self.stepper.flows
        if flows is not None:
            values = self.flows
            flows.input_work, flows.dissipated = float(values[0]), float(values[1])
            flows.joint, flows.friction = float(values[2]), float(values[3])


def step_program(stepper: CompilableStepper) -> tuple[np.ndarray, np.ndarray]:
    """The compiled kernels' description of ``stepper``'s step: ``(ints, floats)``, the
    sizes, flags and array offsets (slots ``I_*``, ``O_*`` of sim/program.py) and the
    scalars (``F_*``) and arrays they point to -- the same matrices the numpy reference
    evaluates."""
    system, m, ev = stepper.system, stepper._map, stepper._eval
    lay, beam = system.layout, system.beam
    motor = system.params.motor
    ints = np.zeros(N_INTS, dtype=np.int64)
    scalars = np.zeros(N_SCALARS)
    p = ProgramView(ints, scalars)
    arrays: list[np.ndarray] = []
    offset = [N_SCALARS]

    def put(name: str, array: np.ndarray) -> None:
        setattr(p, name, offset[0])
        flat = np.ascontiguousarray(array, dtype=float).reshape(-1)
        arrays.append(flat)
        offset[0] += flat.size

    tabulated = isinstance(ev, _TabulatedEvaluator)
    exponential = m.exponential
    p.i_kind = TABULATED if tabulated else BANDED
    p.i_flows = 1 if exponential else 0
    p.i_nx, p.i_nu, p.i_nf, p.i_n = m.nx, m.nu, m.nf, m.n
    p.i_size, p.i_hub = m.size, m.hub
    p.i_substeps, p.i_maxit = stepper.substeps, stepper.max_iterations
    p.i_friction = stepper._friction
    p.i_extended = _extended(system)
    p.i_drive = {"motor": MOTOR, "torque": TORQUE, "prescribed": PRESCRIBED}[system.drive]
    p.i_current, p.i_flexible = lay.has_current, system.flexible
    p.i_theta, p.i_omega, p.i_tip = lay.theta, lay.omega, lay.tip
    p.i_w, p.i_wdot = lay.w.start, lay.wdot.start
    p.i_out_rate, p.i_out_angle = lay.output_rate, lay.output_angle
    # (no motor side with a rigid joint: slot 0, never read)
    p.i_motor_angle = 0 if lay.motor_angle is None else lay.motor_angle
    p.i_motor_rate = 0 if lay.motor_rate is None else lay.motor_rate
    p.i_set_valued = system.set_valued_friction
    p.f_h, p.f_dt = m.h, stepper.dt
    p.f_tol, p.f_gain = stepper.tol, stepper._gain
    p.f_mobility = stepper._mobility
    p.f_breakaway, p.f_coulomb = system.breakaway, system.coulomb
    p.f_viscous = system.viscous_friction
    p.f_joint_k, p.f_joint_c = system.joint_stiffness, system.joint_damping
    p.f_motor_j, p.f_hub_j = system.motor_inertia, system.hub_inertia
    p.f_eta, p.f_tip_j = beam.damping_factor, beam.tip_inertia
    p.f_resistance, p.f_inductance = motor.resistance, motor.inductance
    p.f_torque_gain = motor.torque_gain
    p.f_sm_den = beam._sm_denominator
    for name, matrix in (("o_spin", beam.spin), ("o_stiff", beam.stiffness)):
        put(name, matrix.upper_ab())
    p.i_spin_bw = len(beam.spin.diagonals) - 1
    p.i_stiff_bw = len(beam.stiffness.diagonals) - 1
    for name, vector in (("o_mass", beam.mass), ("o_coupling", beam.coupling),
                         ("o_nodes", beam.x), ("o_slope", beam.tip_slope),
                         ("o_dinvc", beam._d_inv_c)):
        put(name, vector)
    if stepper._friction:
        put("o_friction", ev.friction)
    if tabulated:
        # the new state's rows (the kernel derives the rest of Z)
        new = m.x_new
        put("o_l", ev._lin[new])
        put("o_h", ev._resp[new])
        if stepper._friction:
            put("o_lh", ev._lin_held[new])
            put("o_hh", ev._resp_held[new])
            put("o_rz", ev._react_z)
            put("o_rf", ev._react_f)
    else:
        factor = m._factor.copy()
        factor[-1] = 1.0 / factor[-1]      # the kernel multiplies by the reciprocals
        put("o_chol", factor)
        p.i_chol_bw = m._factor.shape[0] - 1
        put("o_zb", m._z)
        p.f_gv, p.f_gi, p.f_kappa = m.gv, m.gi, m.kappa
        if system.flexible:
            p.f_beta, p.f_det = m._beta, m._det
            p.f_s_motor, p.f_s_hub = m._s_motor, m._s_hub
        else:
            p.f_schur = m._schur
    if exponential:
        forms = m.flow_forms(locked=False)
        p.i_nforms = len(forms)
        put("o_forms", _symmetric(forms))
        if lay.has_current:
            put("o_charge", m.charge_row(locked=False))
        if stepper._friction:
            put("o_forms_held", _symmetric(m.flow_forms(locked=True)))
            if lay.has_current:
                put("o_charge_held", m.charge_row(locked=True))
    first = SLOTS["I_SCRATCH"]
    ints[first:first + N_SCRATCH] = scratch_layout(ints)
    floats = np.concatenate([scalars] + arrays)
    return ints, floats


def _symmetric(forms: list[np.ndarray]) -> np.ndarray:
    """The dissipation forms, concatenated; the kernels read them by columns, which gives
    their row sums term for term only if every form is exactly symmetric (it is by
    construction, ``0.5 (W + W^T)``: this guards that)."""
    for form in forms:
        if not np.array_equal(form, form.T):
            raise RuntimeError("a dissipation form of the exponential step is not exactly "
                               "symmetric (sim/exponential.py builds them as 0.5 (W + W^T))")
    return np.concatenate(forms)
