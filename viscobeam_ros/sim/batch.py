"""Many independent recorded runs in one compiled call: :func:`simulate_batch`.

Arms are grouped by state layout and program flags (one ``kernels.run_batch`` call a
group); arms that share one tabulated step program step as a block (sim/block.py).  Each
arm's result is that of :func:`~viscobeam_ros.sim.simulator.simulate`, bit for bit.
Measurements: docs/benchmarks.md; the compiled core: docs/model.md, "Compiled core".
"""

from __future__ import annotations

from typing import Sequence, Union

import numpy as np

from ..model.parameters import ArmParameters
from ..model.system import ArmSystem
from .compiled import CompiledProgram
from .integrators import IntegrationError, failure_message
from .memory import populated_empty
from .signals import DrivenSignal
from .simulator import (RunInputs, SimulationResult, Simulator, _check_duration,
                        _recorded_width, _result)


#: An arm of a batch: a built system, or parameters built with its signal's drive.
Arm = Union[ArmSystem, ArmParameters]
#: Arms grouped by what one compiled call needs them to share (``simulate_batch``).
_GroupKey = tuple[object, ...]
_GroupArm = tuple[int, Simulator, RunInputs]


def simulate_batch(systems_or_parameter_sets: Sequence[Arm],
                   signals: DrivenSignal | Sequence[DrivenSignal], duration: float, dt: float,
                   integrator: str = "auto", substeps: int = 1,
                   keep_states: bool = False) -> list[SimulationResult | Exception]:
    """Many independent runs in one compiled call per state layout: for sweeps and Monte
    Carlo studies.

    Each arm's results are those of :func:`simulate` of the same system, signal, duration
    and step, bit for bit (the same step programs, inputs and kernel; tested).

    Parameters
    ----------
    systems_or_parameter_sets : sequence of ArmSystem or ArmParameters
        The arms; parameter sets are built with their signal's drive (equal parameter sets
        share one set-up).
    signals : InputSignal or sequence of them
        One signal for every arm, or one per arm.
    duration, dt : float
        Simulated time and step, s (the same for every arm).
    integrator : str, optional
        As :func:`simulate`; central-difference and current-mode arms run one by one.
    substeps : int, optional
        Integrator substeps per step.
    keep_states : bool, optional
        Keep every arm's full states (``SimulationResult.states``); by default only the
        recorded columns (memory: arms x steps x 11 floats).

    Returns
    -------
    list of SimulationResult or Exception
        Per arm, in order: its result, or the exception that stopped it -- an
        :class:`~viscobeam_ros.sim.integrators.IntegrationError` for a diverged arm (the
        others go on), or the error of an arm that cannot be built.
    """
    _check_duration(duration)
    items = list(systems_or_parameter_sets)
    per_arm: list[DrivenSignal]
    if isinstance(signals, (list, tuple)):
        per_arm = list(signals)
        if len(per_arm) != len(items):
            raise ValueError(f"simulate_batch needs one signal or one per arm: {len(items)} "
                             f"arms, {len(per_arm)} signals")
    else:
        assert not isinstance(signals, Sequence)
        per_arm = [signals] * len(items)
    results: list[SimulationResult | Exception | None] = [None] * len(items)
    groups: dict[_GroupKey, list[_GroupArm]] = {}
    shared: dict[_GroupKey, Simulator] = {}
    for k, (item, signal) in enumerate(zip(items, per_arm)):
        try:
            sim = _batch_arm(item, signal, dt, integrator, substeps, shared)
            run_inputs = RunInputs(sim.system, signal, sim.dt)
        except Exception as exc:  # noqa: BLE001 - the arm's result is its failure
            results[k] = exc
            continue
        compiled = sim.stepper.program
        if compiled is None or run_inputs.drive is not None:   # this arm runs alone
            results[k] = _single(sim, run_inputs, duration, integrator)
            continue
        key = (sim.system.layout, len(compiled.mem), sim.system.flexible, compiled.flags)
        groups.setdefault(key, []).append((k, sim, run_inputs))
    for arms in _shared_blocks(groups):
        for k, result in zip((k for k, _, _ in arms),
                             _run_group(arms, duration, keep_states, integrator)):
            results[k] = result
    return [result for result in results if result is not None]   # (every arm has one)


def _shared_blocks(groups: dict[_GroupKey, list[_GroupArm]]) -> list[list[_GroupArm]]:
    """The groups of :func:`simulate_batch` with the arms that share one step program (a
    tabulated map without set-valued friction: ``block.block_eligible``) split off into
    groups of their own, which :func:`_run_group` steps as a block."""
    from .block import block_eligible
    result = []
    for arms in groups.values():
        shared: dict[int | None, list[_GroupArm]] = {}
        for arm in arms:
            compiled = _program(arm[1])
            key = id(compiled.floats) if block_eligible(compiled.flags) else None
            shared.setdefault(key, []).append(arm)
        rest = shared.pop(None, [])
        for together in shared.values():
            if len(together) > 1:
                result.append(together)
            else:
                rest.extend(together)
        if rest:
            result.append(rest)
    return result


def _program(sim: Simulator) -> CompiledProgram:
    """The compiled program of an arm grouped by :func:`simulate_batch` (it has one)."""
    program = sim.stepper.program
    assert program is not None
    return program


def _batch_arm(item: Arm, signal: DrivenSignal, dt: float, integrator: str, substeps: int,
               shared: dict[_GroupKey, Simulator]) -> Simulator:
    """An arm's simulator; arms of equal parameters and drive share the step program (and
    the system: an equal parameter set is not built again)."""
    system = item if isinstance(item, ArmSystem) else None
    key: _GroupKey | None = None
    if system is None:
        key = (item, signal.drive)
    elif isinstance(system.params, ArmParameters):
        key = (system.params, system.drive)
    try:
        prototype = shared.get(key) if key is not None else None
    except TypeError:               # parameters that cannot be compared by hash
        key, prototype = None, None
    if prototype is None:
        if system is None:
            assert isinstance(item, ArmParameters)
            system = ArmSystem(item, signal.drive)
        sim = Simulator(system, dt, integrator, substeps, track_energy=True)
        if key is not None:
            shared[key] = sim
        return sim
    return prototype.clone()


def _single(sim: Simulator, run_inputs: RunInputs, duration: float,
            integrator: str) -> SimulationResult | Exception:
    n_steps = int(round(duration / sim.dt))
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            inputs = run_inputs.inputs(0, n_steps + 1)
            data = np.empty((n_steps + 1, _recorded_width(sim.system)))
            states = np.empty((n_steps + 1, sim.system.layout.size))
            sim.record(inputs, data, states, n_steps, run_inputs.drive)
    except Exception as exc:  # noqa: BLE001 - the arm's result is its failure
        return exc
    return _result(sim, data, states, integrator, run_inputs, inputs)


def _run_group(arms: list[tuple[int, Simulator, RunInputs]], duration: float,
               keep_states: bool, integrator: str) -> list[SimulationResult | Exception]:
    """One compiled call for arms of one layout and program flags: ``block.run_block`` if
    they share one step program (:func:`_shared_blocks`), else ``kernels.run_batch``."""
    from . import block, kernels
    sims = [sim for _, sim, _ in arms]
    first = sims[0]
    dt, nx = first.dt, first.system.layout.size
    n_steps = int(round(duration / dt))
    programs = [_program(sim) for sim in sims]
    first_program = programs[0]
    width = _recorded_width(first.system)
    count = len(sims)
    mem = np.stack([p.mem for p in programs])
    counts = np.stack([p.counts for p in programs])
    x = np.stack([sim.x for sim in sims])
    held = arms[0][2].inputs(0, n_steps + 1)
    inputs = populated_empty((count, *held.shape))
    inputs[0] = held
    for b, (_, _, run_inputs) in enumerate(arms[1:], 1):
        inputs[b] = run_inputs.inputs(0, n_steps + 1)
    data = populated_empty((count, n_steps + 1, width))
    states = populated_empty((count, n_steps + 1 if keep_states else 0, nx))
    status = np.zeros(count, dtype=np.int64)
    taken = np.zeros(count, dtype=np.int64)
    flags = programs[0].flags
    if count > 1 and block.block_eligible(flags) and \
            all(p.floats is first_program.floats for p in programs):
        block.run_block(first_program.ints, first_program.floats, mem, counts, x, inputs,
                        n_steps, data, states, status, taken, np.empty_like(first_program.buf),
                        *flags[3:])
    else:
        floats = np.zeros((count, max(p.floats.size for p in programs)))
        buf = np.zeros((count, max(p.buf.size for p in programs)))
        for b, p in enumerate(programs):
            floats[b, :p.floats.size] = p.floats
        ints = np.stack([p.ints for p in programs])
        kernels.run_batch(ints, floats, mem, counts, x, inputs, n_steps, data, states, buf,
                          status, taken, *flags)
    results: list[SimulationResult | Exception] = []
    for b, (sim, (_, _, run_inputs)) in enumerate(zip(sims, arms)):
        p = programs[b]
        p.mem[:], p.counts[:] = mem[b], counts[b]
        p.sync()
        if status[b] != kernels.OK:
            results.append(IntegrationError(failure_message(status[b] == kernels.DIVERGED)))
            continue
        results.append(_result(sim, data[b], states[b], integrator, run_inputs, inputs[b]))
    return results
