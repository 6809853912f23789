"""The layout of a step program: the integer slots, array offsets and float scalars by which
the compiled kernels (:mod:`.kernels`) read a stepper's matrices, and its scratch.

Pure numpy (no numba): ``sim/compiled.py`` builds programs with it before any kernel is
compiled.  Docs: docs/model.md, "Compiled core".
"""

from __future__ import annotations

import numpy as np

# -- integer slots of a step program --------------------------------------------------------
#: How the map is evaluated: tabulated ``Z = L z + H F`` or the banded midpoint solve.
I_KIND = 0
I_FLOWS = 1            # energy flows: 0 midpoint (average state), 1 exponential (forms)
I_NX = 2               # state size
I_NU = 3               # inputs
I_NF = 4               # generalised forces (= coordinates)
I_N = 5                # beam unknowns
I_SIZE = 6             # length of Z
I_HUB = 7              # position of theta in q
I_SUBSTEPS = 8
I_MAXIT = 9
I_FRICTION = 10        # set-valued friction resolved per step
I_EXTENDED = 11        # joint damper or friction book their own dissipation
I_DRIVE = 12           # 0 motor, 1 torque, 2 prescribed
I_CURRENT = 13         # armature current is state 0
I_FLEXIBLE = 14
I_THETA = 15
I_OMEGA = 16
I_TIP = 17
I_W = 18               # first deflection
I_WDOT = 19            # first deflection rate
I_OUT_RATE = 20
I_OUT_ANGLE = 21
I_MOTOR_ANGLE = 22
I_MOTOR_RATE = 23
I_NFORMS = 24          # dissipation forms of the exponential flows (1 or 3)
I_SPIN_BW = 25         # half-bandwidths of S and K
I_STIFF_BW = 26
I_CHOL_BW = 27         # of the banded Cholesky factor of P
I_SET_VALUED = 28      # Coulomb friction or stiction (sliding friction in the accelerations)
# offsets of arrays in the float buffer
O_L = 30
O_H = 31
O_LH = 32
O_HH = 33
O_RZ = 34
O_RF = 35
O_FRICTION = 36
O_FORMS = 37
O_FORMS_HELD = 38
O_SPIN = 39
O_STIFF = 40
O_MASS = 41
O_COUPLING = 42
O_NODES = 43
O_SLOPE = 44
O_DINVC = 45
O_CHOL = 46
O_ZB = 47
O_CHARGE = 48         # exponential: e_i^T int_0^h e^{sB} ds (the step's charge per y)
O_CHARGE_HELD = 49
#: First of the nine scratch offsets (:func:`scratch_layout`), stored in the program so the
#: kernels read them as run-time integers (a literal offset would compile a variant).
I_SCRATCH = 50
#: Length of the integer part of a program.
N_INTS = 60

# -- float scalar slots ---------------------------------------------------------------------
F_H = 0                # substep, s
F_TOL = 1
F_GAIN = 2             # velocity change per unit force change (iteration bound)
F_MOBILITY = 3         # output end rate per unit friction torque
F_BREAKAWAY = 4
F_COULOMB = 5
F_VISCOUS = 6
F_JOINT_K = 7
F_JOINT_C = 8
F_MOTOR_J = 9          # N^2 J_m (flexible joint)
F_HUB_J = 10           # J_0
F_ETA = 11             # eta / E, s
F_TIP_J = 12           # payload rotary inertia
F_RESISTANCE = 13
F_INDUCTANCE = 14
F_TORQUE_GAIN = 15     # N K_m
F_SM_DEN = 16          # Sherman-Morrison denominator of M_w^-1
F_GV = 17              # banded midpoint map: current elimination
F_GI = 18
F_KAPPA = 19
F_SCHUR = 20           # hub-row Schur complement (rigid joint)
F_BETA = 21            # joint: h k / 2 + c
F_S_MOTOR = 22
F_S_HUB = 23
F_DET = 24
F_DT = 25              # step of one advance, s
#: Number of float scalars before the arrays.
N_SCALARS = 26

#: Kinds of map evaluation (:data:`I_KIND`).
TABULATED, BANDED = 0, 1
#: Drives (:data:`I_DRIVE`).
MOTOR, TORQUE, PRESCRIBED = 0, 1, 2
#: Friction modes (as in the reference): stick, stop; sliding is +1 or -1; none yet.
STICK, STOP, UNDECIDED = 0, 2, 3
#: Step status: taken; non-finite; non-finite after an unconverged iteration from a finite
#: state (the rotational forces diverged).
OK, NON_FINITE, DIVERGED = 0, 1, 2
#: Slots of the stepper's mutable float memory after the two force vectors.
FLOW_WORK, FLOW_DISSIPATED, FLOW_JOINT, FLOW_FRICTION = 0, 1, 2, 3
#: Number of energy flows.
N_FLOWS = 4
#: Slots of the step counters.
C_STEPS, C_ITERATIONS, C_UNCONVERGED = 0, 1, 2
#: Columns recorded by :func:`run` (the first ones of sim/simulator.py RESULT_COLUMNS, in
#: order), then the motor-side angle and rate with a flexible joint.
N_RESULT_COLUMNS = 11


# Every array of a program lives in its float buffer ``fl`` and every scratch vector in the
# caller's ``buf``: the kernels index them by offset (``fl[o + i]``) and never make views,
# whose reference counting costs more than the arithmetic of a small arm's step.


# -- scratch layout --------------------------------------------------------------------------
def scratch_layout(ints: np.ndarray) -> tuple[int, ...]:
    """Offsets in ``buf`` of: z = [x_k, u_k], the saved memory, the new state, ``L_x z``,
    ``Z``, the held map's part (``size + 2``), the force iterate, the new force, work."""
    nx, nu, nf, size = (int(ints[k]) for k in (I_NX, I_NU, I_NF, I_SIZE))
    z = 0
    saved = z + nx + nu
    x_new = saved + 2 * nf + N_FLOWS
    z0 = x_new + nx
    big = z0 + size
    held = big + size
    trial = held + size + 2
    new = trial + nf
    work = new + nf
    return z, saved, x_new, z0, big, held, trial, new, work


def program_flags(ints: np.ndarray) -> tuple:
    """The compile-time switches of a program's kernels, ``(fr, tb, bd, ex, mf, pr)``:
    set-valued friction, tabulated map, banded map, exponential flows, midpoint flows,
    prescribed drive -- ``1`` where the program has that path, ``None`` where it has not.

    numba compiles one variant per pattern of ``None`` and prunes every ``if flag is not
    None`` of a ``None`` flag before typing (it cannot prune on an integer's value, hence a
    switch per path), so a step compiles, and runs, only the code of its own kind."""
    banded = ints[I_KIND] == BANDED
    exponential = ints[I_FLOWS] == 1
    return tuple(1 if on else None for on in (
        ints[I_FRICTION], not banded, banded, exponential, not exponential,
        ints[I_DRIVE] == PRESCRIBED))


def scratch_size(ints: np.ndarray) -> int:
    """Scratch floats :func:`advance`, :func:`run` and :func:`run_batch` need (per arm)."""
    size, nx, nu, nf, n = (int(ints[k]) for k in (I_SIZE, I_NX, I_NU, I_NF, I_N))
    work = max(2 * (nx + nu + nf), nx + 3 * n)
    return (nx + nu) + (2 * nf + N_FLOWS) + nx + 2 * size + (size + 2) + 2 * nf + work
