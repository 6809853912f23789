"""The compiled stepping core (sim/kernels.py) against the numpy reference.

Every drive, integrator, evaluation (tabulated and banded), model extension and substeps:
the recorded runs of both engines agree to rounding; failures roll back the same way;
streamed runs give the same rows as held ones.
"""

import numpy as np
import pytest

from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.integrators import (IntegrationError, explicit_stability_limit,
                                           make_stepper)
from viscobeam_ros.sim.signals import SpinUpProfile, TorquePulse, VoltageSquare
from viscobeam_ros.sim.simulator import (RESULT_COLUMNS, Simulator, StreamedRun, simulate,
                                         simulate_stream)

PAYLOAD = {"payload.mass": 0.4, "payload.inertia": 0.02}
JOINT = {"joint.flexible": True, "joint.stiffness": 300.0, "joint.damping": 0.3}
# Coulomb friction and stiction large enough that the output stops and sticks after the
# input ends: every friction mode (slide, stop, stick, breakaway) occurs in the run
FRICTION = {"friction.coulomb": 0.05, "friction.stiction": 0.08, "friction.viscous": 0.02}
EXTENSIONS = {"base": {}, "payload": PAYLOAD, "joint": JOINT, "friction": FRICTION,
              "everything": {**PAYLOAD, **JOINT, **FRICTION}}
SIGNALS = {"torque": TorquePulse(0.3, 0.1), "motor": VoltageSquare(4.0, 0.3),
           "prescribed": SpinUpProfile(2.0, 0.5)}
#: Columns in joules, compared against the run's energy scale (the power balance's scale):
#: the dissipation is a small sum of quadratic forms of states that carry the hub angle.
ENERGY_COLUMNS = ("energy", "input_work", "dissipated_energy")
#: Agreement of the tabulated (n <= 64) runs: rounding of the same products in another
#: order (measured 1e-16 .. 1e-13 over 1000 steps).
DENSE_TOLERANCE = 1e-12
#: Agreement of the banded runs (n > 64): the midpoint step's banded solve and its hub-row
#: Schur complement amplify rounding by the conditioning of P (cond 1.6e5 at n = 70), so
#: two float64 solves of the same system differ by 2e-10 of the state's range after
#: 400 steps (measured: LAPACK's banded Cholesky against numpy's dense solve); the
#: compiled solve is within that spread of the reference (measured 5e-10).
BANDED_TOLERANCE = 1e-8


def make(drive, segments=8, **values):
    return ArmSystem(ArmParameters().with_values({"beam.segments": segments, **values}),
                     drive)


def relative_error(a, b):
    """Largest difference of two runs per column, relative to the column's scale (the
    energy columns to the run's energy scale)."""
    energy_scale = max(np.abs(a.column(name)).max() for name in ENERGY_COLUMNS)
    errors = {}
    for k, name in enumerate(RESULT_COLUMNS):
        scale = energy_scale if name in ENERGY_COLUMNS else np.abs(a.data[:, k]).max()
        errors[name] = float(np.abs(a.data[:, k] - b.data[:, k]).max() / max(scale, 1e-300))
    # a state's rounding is a fraction of the largest state its row mixes: compare each
    # group (current, coordinates, rates) to the group's scale
    lay = a.system.layout
    for name, group in (("coordinates", lay.q), ("rates", lay.v)):
        scale = np.abs(a.states[:, group]).max() + 1e-300
        errors[name] = float(np.abs(a.states[:, group] - b.states[:, group]).max() / scale)
    return errors


CASES = [(drive, integrator, segments, extension)
         for drive in ("torque", "motor")
         for integrator, segments in (("exponential", 8), ("midpoint", 8), ("midpoint", 70))
         for extension in EXTENSIONS] + \
    [("prescribed", "midpoint", segments, extension) for segments in (8, 70)
     for extension in ("base", "payload", "friction")]


@pytest.mark.parametrize("drive, integrator, segments, extension", CASES)
def test_compiled_runs_match_the_numpy_reference(drive, integrator, segments, extension):
    system = make(drive, segments, **EXTENSIONS[extension])
    signal = SIGNALS[drive]
    runs = [simulate(system, signal, 1.0, 1e-3, integrator, engine=engine)
            for engine in ("numpy", "compiled")]
    errors = relative_error(*runs)
    bound = DENSE_TOLERANCE if segments <= 64 else BANDED_TOLERANCE
    assert max(errors.values()) <= bound, errors
    ref, fast = (run.extras["stats"] for run in runs)
    assert fast.steps == ref.steps == 1000
    if segments <= 64:       # the same iterations (stopping test on the same values)
        assert (fast.iterations, fast.unconverged) == (ref.iterations, ref.unconverged)


def test_friction_cases_visit_every_mode():
    # the friction runs above are meant to stick, stop and slide: the output comes to rest
    # after the pulse and stays (exactly zero rate) to the end
    system = make("torque", 8, **FRICTION)
    run = simulate(system, SIGNALS["torque"], 1.0, 1e-3)
    omega = run.column("omega")
    assert np.any(omega[:400] > 0.0) and np.all(omega[-100:] == 0.0)


@pytest.mark.parametrize("integrator", ["exponential", "midpoint"])
def test_substeps_and_single_steps_match(integrator):
    system = make("motor", 8, **JOINT)
    a = Simulator(system, 2e-3, integrator, substeps=3, track_energy=True, engine="numpy")
    b = Simulator(system, 2e-3, integrator, substeps=3, track_energy=True)
    for k in range(300):
        u = [5.0 if k < 150 else -2.0, 0.05]
        xa, xb = a.step(u), b.step(u)
        assert np.allclose(xa, xb, rtol=0, atol=DENSE_TOLERANCE * np.abs(xa).max())
    assert a.ledger.dissipated == pytest.approx(b.ledger.dissipated, rel=1e-12)
    assert a.stepper.stats == b.stepper.stats


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_a_failed_step_rolls_back_on_both_engines(engine):
    system = make("torque", 8)
    sim = Simulator(system, 1e-3, "midpoint", track_energy=True, engine=engine)
    for _ in range(5):
        sim.step([0.5])
    x, ledger, stats = sim.x.copy(), sim.ledger, sim.stepper.stats
    saved = (ledger.input_work, ledger.dissipated, stats.steps, stats.iterations)
    with pytest.raises(IntegrationError, match="non-finite"):
        sim.step([np.inf])
    assert np.array_equal(sim.x, x) and sim.steps == 5
    assert (ledger.input_work, ledger.dissipated, stats.steps, stats.iterations) == saved
    # the next valid step is the one that would have been taken
    clean = Simulator(system, 1e-3, "midpoint", track_energy=True, engine=engine)
    for _ in range(6):
        clean.step([0.5])
    assert np.array_equal(sim.step([0.5]), clean.x)


def test_a_diverged_run_raises_with_the_hint_on_both_engines():
    # a very soft link under a large torque: the rotational-force iteration diverges
    # (test_integrators_extensions.py)
    system = make("torque", 8, **{"beam.youngs_modulus": 1e4})
    messages = []
    for engine in ("numpy", "compiled"):
        with pytest.raises(IntegrationError) as info:
            simulate(system, TorquePulse(1e3, 1.0), 0.1, 1e-3, "midpoint", engine=engine)
        messages.append(str(info.value))
    assert messages[0] == messages[1] and "rotational forces diverged" in messages[0]


def test_the_compiled_step_refuses_wrong_shapes():
    system = make("motor", 8)
    stepper = make_stepper(system, 1e-3)
    with pytest.raises(ValueError, match="shapes"):
        stepper.advance(system.rest_state(), [1.0])
    with pytest.raises(ValueError, match="shapes"):
        stepper.advance(system.rest_state()[:-1], [1.0, 0.0])


@pytest.mark.parametrize("ahead", [False, True])
@pytest.mark.parametrize("chunk", [1, 7, 4096])
def test_streamed_chunks_are_the_held_run(chunk, ahead):
    system = make("motor", 8, **JOINT)
    signal = SIGNALS["motor"]
    held = simulate(system, signal, 0.5, 1e-3)
    stream = simulate_stream(system, signal, 0.5, 1e-3, chunk_rows=chunk)
    # copied as they come: with ``ahead`` the worker fills the other buffer meanwhile
    rows = [np.column_stack(list(columns.values())) for columns in stream.chunks(ahead)]
    table = np.concatenate(rows)
    expected = np.column_stack(list(held.columns().values()))
    assert np.array_equal(table, expected)
    assert stream.summary.result() == held.summary()
    assert stream.names == tuple(held.columns())


def test_a_run_stepped_ahead_fails_after_the_rows_before_the_failure():
    """A step that fails in the worker is raised in order, after every chunk before it:
    the explicit scheme 5 % above its stability limit diverges after ~100 steps."""
    system = make("torque", 8)
    dt = 1.05 * explicit_stability_limit(system)
    chunks = {ahead: simulate_stream(system, TorquePulse(0.55, 2.0), 1.0, dt,
                                     "central-difference", chunk_rows=16)
              for ahead in (False, True)}
    seen = {}
    for ahead, stream in chunks.items():
        seen[ahead] = []
        with np.errstate(over="ignore", invalid="ignore"), pytest.raises(IntegrationError):
            for columns in stream.chunks(ahead):
                seen[ahead].append(columns["theta"].copy())
    assert len(seen[True]) == len(seen[False]) > 2
    assert all(np.array_equal(a, b) for a, b in zip(seen[True], seen[False]))


def test_the_chunks_stepped_ahead_run_under_the_callers_numpy_error_state(monkeypatch):
    """numpy's errstate is a context variable: the worker steps in a copy of the caller's
    context, so ``viscobeam simulate``'s ``errstate(over="ignore")`` holds there too."""
    seen = []
    chunk = StreamedRun._chunk

    def watched(self, first, data):
        seen.append(np.geterr()["over"])
        return chunk(self, first, data)

    monkeypatch.setattr(StreamedRun, "_chunk", watched)
    stream = simulate_stream(make("torque", 8), TorquePulse(0.55, 2.0), 0.1, 1e-3,
                             chunk_rows=20)
    with np.errstate(over="ignore"):
        assert len(list(stream.chunks(ahead=True))) == 6
    assert seen == ["ignore"] * 6
