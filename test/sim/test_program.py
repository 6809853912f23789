"""The step program's layout (sim/program.py): declared once in FIELDS, numbered from it,
read and written by name on the Python side (docs/model.md, "Compiled core")."""

import numpy as np
import pytest

from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim import program
from viscobeam_ros.sim.integrators import make_stepper
from viscobeam_ros.sim.program import FIELDS, FLOAT, SLOTS, SPARE, ProgramView


def test_the_slots_are_those_the_kernels_were_compiled_with():
    """numba's disk cache keeps the slot numbers frozen in the kernels and does not see a
    change of sim/program.py: the numbers generated from FIELDS are those of the
    hand-numbered layout they replaced (its part boundaries and last slots)."""
    assert (program.N_INTS, program.N_SCALARS) == (60, 26)
    assert (program.I_KIND, program.I_SET_VALUED, program.O_L) == (0, 28, 30)
    assert (program.O_CHARGE_HELD, program.I_SCRATCH) == (49, 50)
    assert (program.F_H, program.F_DT) == (0, 25)


@pytest.mark.parametrize("part", ["ints", "floats"])
def test_every_slot_has_a_place_of_its_own(part):
    taken = np.zeros(program.N_INTS if part == "ints" else program.N_SCALARS, dtype=int)
    for field in FIELDS:
        if field.kind != SPARE and (field.kind == FLOAT) == (part == "floats"):
            slot = SLOTS[field.constant]
            taken[slot:slot + field.width] += 1
            assert getattr(program, field.constant) == slot and field.meaning
    assert set(np.unique(taken)) <= {0, 1}          # no slot shared


def test_a_view_reads_and_writes_a_program_by_name():
    system = ArmSystem(ArmParameters().with_values({"beam.segments": 6}), "torque")
    compiled = make_stepper(system, 1e-3, "midpoint", substeps=2).program
    view = ProgramView(compiled.ints, compiled.floats)
    assert (view.i_nx, view.i_n) == (system.layout.size, system.beam.n)
    assert (view.f_dt, view.f_h) == (1e-3, 5e-4)            # stored as given: exact
    mass = view.o_mass
    assert np.array_equal(compiled.floats[mass:mass + view.i_n], system.beam.mass)
    copy = ProgramView(compiled.ints.copy())
    copy.i_maxit = 7
    assert copy.i_maxit == 7 and view.i_maxit != 7
    assert set(view.describe()) == set(SLOTS)
    assert set(copy.describe()) == {name for name in SLOTS if not name.startswith("F_")}


def test_a_view_names_an_unknown_or_unreachable_slot():
    view = ProgramView(np.zeros(program.N_INTS, dtype=np.int64))
    with pytest.raises(AttributeError, match="no slot 'i_speed'.*FIELDS"):
        view.i_speed
    with pytest.raises(AttributeError, match="'f_h' is a float scalar"):
        view.f_h = 1.0
