"""The layout of a step program: the integer slots, array offsets and float scalars by which
the compiled kernels (:mod:`.kernels`) read a stepper's matrices, and its scratch.

The layout is declared once, :data:`FIELDS`; the slot constants (``I_*``, ``O_*``,
``F_*``) are numbered from it and :class:`ProgramView` reads a program by name.

Pure numpy (no numba): ``sim/compiled.py`` builds programs with it before any kernel is
compiled.  Docs: docs/model.md, "Compiled core".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# -- the layout, declared once -----------------------------------------------------------
#: Kinds of slot: an integer of the program (``I_*``), the offset of an array in its float
#: buffer (``O_*``, also in the integer part), the scratch offsets (``I_SCRATCH``, in the
#: integer part), an unused integer slot, a float scalar (``F_*``, before the arrays).
INT, OFFSET, SCRATCH, SPARE, FLOAT = "int", "offset", "scratch", "spare", "float"
#: Prefix of each kind's constants.
PREFIXES = {INT: "I_", OFFSET: "O_", SCRATCH: "I_", FLOAT: "F_"}
#: Scratch vectors of :func:`scratch_layout` (their offsets fill that many integer slots).
N_SCRATCH = 9


@dataclass(frozen=True)
class Field:
    """One slot (or run of slots) of a step program.

    Attributes
    ----------
    name : str
        Its constant's name without the kind's prefix (``"NX"``: :data:`I_NX`).
    kind : str
        :data:`INT`, :data:`OFFSET`, :data:`SCRATCH`, :data:`SPARE` or :data:`FLOAT`.
    meaning : str
        What it holds, with its unit.
    width : int
        Slots it takes.
    """

    name: str
    kind: str
    meaning: str
    width: int = 1

    @property
    def constant(self) -> str:
        """The module constant holding its (first) slot."""
        return PREFIXES[self.kind] + self.name


#: The step program, in slot order: integers, offsets and scratch fill the integer part
#: one after another, the float scalars the start of the float buffer.  The numbers come
#: out as the kernels were written against (a test pins them): numba freezes a module's
#: globals into the machine code it caches and its cache checks only the stamp of the
#: kernel's own file, so a renumbering here alone would leave the cached kernels on the
#: old slots -- clear ``NUMBA_CACHE_DIR`` (or the ``__pycache__`` of sim/) after one.
FIELDS: tuple[Field, ...] = (
    Field("KIND", INT, "how the map is evaluated: TABULATED Z = L z + H F, or BANDED solve"),
    Field("FLOWS", INT, "energy flows: 0 midpoint (average state), 1 exponential (forms)"),
    Field("NX", INT, "state size"),
    Field("NU", INT, "inputs"),
    Field("NF", INT, "generalised forces (= coordinates)"),
    Field("N", INT, "beam unknowns"),
    Field("SIZE", INT, "length of Z"),
    Field("HUB", INT, "position of theta in q"),
    Field("SUBSTEPS", INT, "substeps per advance"),
    Field("MAXIT", INT, "iterations after which a substep counts as unconverged"),
    Field("FRICTION", INT, "set-valued friction resolved per step"),
    Field("EXTENDED", INT, "joint damper or friction book their own dissipation"),
    Field("DRIVE", INT, "MOTOR, TORQUE or PRESCRIBED"),
    Field("CURRENT", INT, "armature current is state 0"),
    Field("FLEXIBLE", INT, "flexible joint"),
    Field("THETA", INT, "state index of the hub angle"),
    Field("OMEGA", INT, "state index of the hub rate"),
    Field("TIP", INT, "state index of the tip deflection"),
    Field("W", INT, "state index of the first deflection"),
    Field("WDOT", INT, "state index of the first deflection rate"),
    Field("OUT_RATE", INT, "state index of the gearbox output rate"),
    Field("OUT_ANGLE", INT, "state index of the gearbox output angle"),
    Field("MOTOR_ANGLE", INT, "state index of the motor-side angle (flexible joint, else 0)"),
    Field("MOTOR_RATE", INT, "state index of the motor-side rate (flexible joint, else 0)"),
    Field("NFORMS", INT, "dissipation forms of the exponential flows (1 or 3)"),
    Field("SPIN_BW", INT, "half-bandwidth of S"),
    Field("STIFF_BW", INT, "half-bandwidth of K"),
    Field("CHOL_BW", INT, "half-bandwidth of the banded Cholesky factor of P"),
    Field("SET_VALUED", INT, "Coulomb friction or stiction (sliding friction in the "
                             "accelerations)"),
    Field("", SPARE, "unused"),
    Field("L", OFFSET, "tabulated map: new-state rows of L (z -> Z)"),
    Field("H", OFFSET, "tabulated map: new-state rows of H (F -> Z)"),
    Field("LH", OFFSET, "tabulated map with the output held: rows of L"),
    Field("HH", OFFSET, "tabulated map with the output held: rows of H"),
    Field("RZ", OFFSET, "held map: reaction torque per z, N m"),
    Field("RF", OFFSET, "held map: reaction torque per F"),
    Field("FRICTION", OFFSET, "Z per unit friction torque on the gearbox output"),
    Field("FORMS", OFFSET, "exponential: the dissipation forms"),
    Field("FORMS_HELD", OFFSET, "exponential: the dissipation forms with the output held"),
    Field("SPIN", OFFSET, "S in LAPACK upper band storage"),
    Field("STIFF", OFFSET, "K in LAPACK upper band storage"),
    Field("MASS", OFFSET, "diagonal beam mass"),
    Field("COUPLING", OFFSET, "hub-beam coupling b"),
    Field("NODES", OFFSET, "node positions, m"),
    Field("SLOPE", OFFSET, "tip slope per deflection"),
    Field("DINVC", OFFSET, "D^-1 c of the payload's Sherman-Morrison update"),
    Field("CHOL", OFFSET, "banded Cholesky factor of P (reciprocal diagonal)"),
    Field("ZB", OFFSET, "banded map: its constant columns"),
    Field("CHARGE", OFFSET, "exponential: e_i^T int_0^h e^{sB} ds (the step's charge per y)"),
    Field("CHARGE_HELD", OFFSET, "exponential: the same with the output held"),
    Field("SCRATCH", SCRATCH, "offsets in buf of the scratch vectors (scratch_layout), stored "
                              "so the kernels read run-time integers (a literal offset "
                              "would compile a variant)", N_SCRATCH),
    Field("", SPARE, "unused"),
    Field("H", FLOAT, "substep, s"),
    Field("TOL", FLOAT, "relative tolerance of the iteration"),
    Field("GAIN", FLOAT, "velocity change per unit force change (iteration bound)"),
    Field("MOBILITY", FLOAT, "output end rate per unit friction torque, rad/s per N m"),
    Field("BREAKAWAY", FLOAT, "breakaway torque, N m"),
    Field("COULOMB", FLOAT, "Coulomb torque, N m"),
    Field("VISCOUS", FLOAT, "viscous friction, N m s"),
    Field("JOINT_K", FLOAT, "joint stiffness, N m/rad"),
    Field("JOINT_C", FLOAT, "joint damping, N m s"),
    Field("MOTOR_J", FLOAT, "N^2 J_m (flexible joint), kg m^2"),
    Field("HUB_J", FLOAT, "J_0, kg m^2"),
    Field("ETA", FLOAT, "eta / E, s"),
    Field("TIP_J", FLOAT, "payload rotary inertia, kg m^2"),
    Field("RESISTANCE", FLOAT, "armature resistance, ohm"),
    Field("INDUCTANCE", FLOAT, "armature inductance, H"),
    Field("TORQUE_GAIN", FLOAT, "N K_m, N m/A"),
    Field("SM_DEN", FLOAT, "Sherman-Morrison denominator of M_w^-1"),
    Field("GV", FLOAT, "banded midpoint map: current elimination"),
    Field("GI", FLOAT, "banded midpoint map: current elimination"),
    Field("KAPPA", FLOAT, "banded midpoint map: current elimination"),
    Field("SCHUR", FLOAT, "hub-row Schur complement (rigid joint)"),
    Field("BETA", FLOAT, "joint: h k / 2 + c"),
    Field("S_MOTOR", FLOAT, "flexible joint's elimination: motor row"),
    Field("S_HUB", FLOAT, "flexible joint's elimination: hub row"),
    Field("DET", FLOAT, "flexible joint's elimination: determinant"),
    Field("DT", FLOAT, "step of one advance, s"),
)


def _numbered(fields: tuple[Field, ...]) -> tuple[dict[str, int], int, int]:
    """Each field's first slot by constant name, and the lengths of the integer and the
    scalar part: the fields in order, each kind in its part."""
    slots: dict[str, int] = {}
    ints = scalars = 0
    for field in fields:
        if field.kind == FLOAT:
            slot, scalars = scalars, scalars + field.width
        else:
            slot, ints = ints, ints + field.width
        if field.kind != SPARE:
            if field.constant in slots:
                raise ValueError(f"step program field {field.constant} declared twice")
            slots[field.constant] = slot
    return slots, ints, scalars


#: Every slot by constant name (``SLOTS["I_NX"]``), and the part lengths.
SLOTS, N_INTS, N_SCALARS = _numbered(FIELDS)
# the I_*, O_*, F_* constants the kernels read (numba: compile-time globals)
globals().update(SLOTS)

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


# -- named access (the Python side) ---------------------------------------------------------
#: Where each slot lives, by accessor name (the constant's name in lower case): the part
#: (``"ints"`` or ``"floats"``) and the slot.
_ACCESSORS = {field.constant.lower(): ("floats" if field.kind == FLOAT else "ints",
                                       SLOTS[field.constant])
              for field in FIELDS if field.kind != SPARE}


class ProgramView:
    """A step program's slots by name: ``view.i_nx`` (:data:`I_NX`), ``view.o_mass``
    (:data:`O_MASS`, an offset in ``floats``), ``view.f_h`` (:data:`F_H`, s); read and
    written in place.  For the Python side only (the kernels index by the constants).

    Parameters
    ----------
    ints : ndarray of int64, shape (N_INTS,)
        The integer part.
    floats : ndarray, optional
        The float buffer (at least its :data:`N_SCALARS` scalars), for the ``f_*`` names.
    """

    __slots__ = ("ints", "floats")

    def __init__(self, ints: np.ndarray, floats: np.ndarray | None = None) -> None:
        object.__setattr__(self, "ints", ints)
        object.__setattr__(self, "floats", floats)

    def _where(self, name: str) -> tuple[np.ndarray, int]:
        try:
            part, slot = _ACCESSORS[name]
        except KeyError:
            raise AttributeError(f"a step program has no slot {name!r} (sim/program.py "
                                 f"FIELDS)") from None
        array = getattr(self, part)
        if array is None:
            raise AttributeError(f"slot {name!r} is a float scalar: this view has no floats")
        return array, slot

    def __getattr__(self, name: str) -> int | float:
        array, slot = self._where(name)
        value: int | float = array[slot].item()
        return value

    def __setattr__(self, name: str, value: int | float) -> None:
        array, slot = self._where(name)
        array[slot] = value

    def describe(self) -> dict[str, int | float]:
        """Every slot this view can read, by constant name (``{"I_KIND": 0, ...}``)."""
        return {name.upper(): getattr(self, name) for name, (part, _) in _ACCESSORS.items()
                if getattr(self, part) is not None}


# -- scratch layout --------------------------------------------------------------------------
def scratch_layout(ints: np.ndarray) -> tuple[int, ...]:
    """Offsets in ``buf`` of: z = [x_k, u_k], the saved memory, the new state, ``L_x z``,
    ``Z``, the held map's part (``size + 2``), the force iterate, the new force, work."""
    p = ProgramView(ints)
    nx, nu, nf, size = int(p.i_nx), int(p.i_nu), int(p.i_nf), int(p.i_size)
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


def program_flags(ints: np.ndarray) -> tuple[int | None, ...]:
    """The compile-time switches of a program's kernels, ``(fr, tb, bd, ex, mf, pr)``:
    set-valued friction, tabulated map, banded map, exponential flows, midpoint flows,
    prescribed drive -- ``1`` where the program has that path, ``None`` where it has not.

    numba compiles one variant per pattern of ``None`` and prunes every ``if flag is not
    None`` of a ``None`` flag before typing (it cannot prune on an integer's value, hence a
    switch per path), so a step compiles, and runs, only the code of its own kind."""
    p = ProgramView(ints)
    banded = p.i_kind == BANDED
    exponential = p.i_flows == 1
    return tuple(1 if on else None for on in (
        p.i_friction, not banded, banded, exponential, not exponential,
        p.i_drive == PRESCRIBED))


def scratch_size(ints: np.ndarray) -> int:
    """Scratch floats :func:`advance`, :func:`run` and :func:`run_batch` need (per arm)."""
    p = ProgramView(ints)
    size, nx, nu, nf, n = (int(v) for v in (p.i_size, p.i_nx, p.i_nu, p.i_nf, p.i_n))
    work = max(2 * (nx + nu + nf), nx + 3 * n)
    return (nx + nu) + (2 * nf + N_FLOWS) + nx + 2 * size + (size + 2) + 2 * nf + work
