"""A stepper on the compiled engine: its step program for sim/kernels.py and its memory.

:func:`step_program` describes a stepper's step -- sizes, flags, offsets, scalars and the
same matrices the numpy reference evaluates -- for the kernels; docs/model.md, "Compiled
core".
"""

from __future__ import annotations

import copy

import numpy as np

from .stepping import IntegrationError, _extended, _TabulatedEvaluator, failure_message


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

    def __init__(self, stepper) -> None:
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

    def fresh(self, stepper) -> "CompiledProgram":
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


def step_program(stepper) -> tuple[np.ndarray, np.ndarray]:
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
    exponential = m.exponential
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
        factor = m._factor.copy()
        factor[-1] = 1.0 / factor[-1]      # the kernel multiplies by the reciprocals
        put(k.O_CHOL, factor)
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
        put(k.O_FORMS, _symmetric(forms))
        if lay.has_current:
            put(k.O_CHARGE, m.charge_row(locked=False))
        if stepper._friction:
            put(k.O_FORMS_HELD, _symmetric(m.flow_forms(locked=True)))
            if lay.has_current:
                put(k.O_CHARGE_HELD, m.charge_row(locked=True))
    ints[k.I_SCRATCH:k.I_SCRATCH + 9] = k.scratch_layout(ints)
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
