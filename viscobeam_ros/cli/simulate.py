"""``viscobeam simulate``: run the model for a given input; summary and optional CSV.

Inputs, drives and the CSV columns: docs/model.md and ``viscobeam simulate --help``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from ..io.tables import write_table
from ..model.parameters import ParameterError
from ..model.system import ArmSystem
from ..sim.integrators import INTEGRATORS, IntegrationError, explicit_stability_limit
from ..sim.signals import (Chirp, Multisine, Prbs, SpinUpProfile, TorquePulse, VoltageSquare,
                           off_grid_switches)
from ..sim.sensors import MEASURED_COLUMNS
from ..sim.simulator import (CURRENT_COMMAND_COLUMN, MOTOR_SIDE_COLUMNS, RESULT_COLUMNS,
                             StreamedRun, power_balance_warning, simulate_stream)
from ..model.limits import MAX_SUBSTEPS
from .base import CliError, Command, EXIT_FAILURE, EXIT_OK
from .inputs import add_input_options, hub_profile, input_signal
from .options import (DEFAULT_DT, MAX_DURATION, add_model_options, duration_type, model_parameters,
                      run_steps, step_type, substeps_type)
from .outputs import finite_result, fmt, output_path, print_rows, progress, warn, write_error

__all__ = ["COMMAND", "hub_profile"]

#: Most steps of one run: about three hours of the compiled loop at n = 8
#: (docs/benchmarks.md), and a CSV of 2 TB.
MAX_RUN_STEPS = 1e10
#: Bytes of one CSV row of a run, about (11 numbers of up to 20 characters).
CSV_ROW_BYTES = 200


def _simulate_arguments(parser: argparse.ArgumentParser) -> None:
    add_model_options(parser)
    add_input_options(parser)
    run = parser.add_argument_group("run")
    run.add_argument("--duration", metavar="T", type=duration_type, required=True,
                     help=f"simulated time, s (at most {MAX_DURATION:g})")
    run.add_argument("--dt", metavar="DT", type=step_type, default=DEFAULT_DT,
                     help=f"step (and CSV row interval), s (default {DEFAULT_DT:g})")
    run.add_argument("--integrator", choices=INTEGRATORS, default=INTEGRATORS[0],
                     help="time integrator (default %(default)s; central-difference is the "
                          "paper's explicit scheme, conditionally stable)")
    run.add_argument("--substeps", metavar="N", type=substeps_type, default=1,
                     help=f"integrator substeps per step, 1 to {MAX_SUBSTEPS} (default "
                          f"%(default)s)")
    run.add_argument("--output", metavar="FILE.csv", type=Path,
                     help="write one CSV row per step (header, SI units); default: no file")


def _describe_signal(signal) -> str:
    if isinstance(signal, TorquePulse):
        return f"torque pulse {fmt(signal.amplitude)} N m for {fmt(signal.width)} s"
    if isinstance(signal, VoltageSquare):
        return (f"voltage square wave +/-{fmt(signal.amplitude)} V, half period "
                f"{fmt(signal.half_period)} s")
    if isinstance(signal, SpinUpProfile):
        return (f"prescribed spin-up to {fmt(signal.omega)} rad/s in {fmt(signal.period)} s "
                f"(Kane, Ryan & Banerjee)")
    if isinstance(signal, (Chirp, Prbs, Multisine)):
        return _describe_excitation(signal)
    return f"voltage table ({len(signal.times)} breakpoints)"


def _describe_excitation(signal) -> str:
    unit = "V" if signal.drive == "motor" else "N m"
    offset = f" on {fmt(signal.offset)} {unit}" if signal.offset else ""
    if isinstance(signal, Chirp):
        sweep = "logarithmic" if signal.log else "linear"
        what = (f"{sweep} chirp {fmt(signal.amplitude)} {unit}, {fmt(signal.f_start)} to "
                f"{fmt(signal.f_end)} Hz")
    elif isinstance(signal, Prbs):
        what = (f"PRBS +/-{fmt(signal.amplitude)} {unit}, bit {fmt(signal.bit_period)} s, "
                f"period 2^{signal.register_order}-1 bits, seed {signal.seed}")
    else:
        what = (f"multisine peak {fmt(signal.amplitude)} {unit}, {signal.harmonics.size} "
                f"lines {fmt(signal.frequencies[0])} to {fmt(signal.frequencies[-1])} Hz, "
                f"seed {signal.seed}")
    return what + offset


def run_simulate(args: argparse.Namespace) -> int:
    """``viscobeam simulate``: run, summarise on stdout, optionally write the CSV.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`_simulate_arguments`.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK`, or ``EXIT_FAILURE`` if the integration
        diverged.

    Raises
    ------
    CliError
        For bad parameters, input or output path (status 2).
    """
    params = model_parameters(args)
    signal = input_signal(args)
    output = output_path(args.output, (".csv",))
    try:
        system = ArmSystem(params, signal.drive)
    except ValueError as exc:  # ParameterError: e.g. parameters give no definite mass
        raise CliError(str(exc)) from None
    n_steps = _step_count(args, system)
    _warn_off_grid(args, signal, n_steps)
    limit = _explicit_limit(args, system)
    start = time.perf_counter()
    run, columns = _run(args, system, signal, n_steps, limit, output)
    wall = time.perf_counter() - start
    summary = run.summary.result()
    balance = power_balance_warning(summary)
    if balance is not None:
        warn(args, balance)
    _print_simulation_summary(args, signal, system, summary, n_steps, wall, output, columns)
    return EXIT_OK


def _step_count(args: argparse.Namespace, system: ArmSystem) -> int:
    """Steps of ``--duration`` at ``--dt``, at most :data:`MAX_RUN_STEPS` (the run streams:
    its memory does not grow with its length)."""
    steps = args.duration / args.dt
    if not steps <= MAX_RUN_STEPS:
        raise CliError(f"argument --duration: {steps:.3g} steps of {fmt(args.dt)} s are more "
                       f"than {MAX_RUN_STEPS:.0e} (hours of computing, and "
                       f"{steps * CSV_ROW_BYTES / 1e9:.3g} GB of CSV with --output); shorten "
                       f"--duration or increase --dt")
    return run_steps(args, 0)


def _warn_off_grid(args: argparse.Namespace, signal, n_steps: int) -> None:
    """Warn about input switches between steps (they take effect at the next step)."""
    off_grid = off_grid_switches(signal, args.dt, n_steps * args.dt)
    if off_grid:
        more = f" (and {len(off_grid) - 1} more)" if len(off_grid) > 1 else ""
        warn(args, f"input switches at t = {fmt(off_grid[0])} s{more}, not a multiple of "
                   f"dt = {fmt(args.dt)} s: inputs are sampled at each step start and held, "
                   f"so the switch takes effect at the next step")


def _explicit_limit(args: argparse.Namespace, system: ArmSystem) -> float | None:
    """The explicit scheme's stability limit (s), with a warning if the step exceeds it;
    ``None`` for the other integrators."""
    if args.integrator != "central-difference":
        return None
    limit = explicit_stability_limit(system)
    if args.dt / args.substeps > limit:
        warn(args, f"central-difference step dt/substeps = {fmt(args.dt / args.substeps)} s "
                   f"exceeds its stability limit {fmt(limit)} s; expect divergence "
                   f"(use --substeps {math.ceil(args.dt / limit)} or --integrator midpoint)")
    return limit


def _run(args: argparse.Namespace, system: ArmSystem, signal, n_steps: int,
         limit: float | None, output: Path | None) -> tuple[StreamedRun, int]:
    """The run, streamed in chunks to ``output`` (one vectorised CSV call per chunk) or
    only summarised, with a progress bar on a terminal; returns it and its column count.
    A non-finite value or a divergence is one line and leaves no file."""
    dt = args.dt
    try:
        # a diverging run overflows in the energy book-keeping a few steps before the
        # integrator raises IntegrationError; that error (one line) is the report
        with progress(args._parser.prog) as bar, np.errstate(over="ignore", invalid="ignore"):
            run = simulate_stream(system, signal, n_steps * dt, dt, args.integrator,
                                  args.substeps, progress=bar)
            if output is None:
                for _ in _checked(run.chunks()):
                    pass
            else:
                try:
                    write_table(output, _checked(run.chunks(ahead=True)))
                except OSError as exc:
                    raise write_error(output, exc) from None
            return run, len(run.names)
    except ParameterError as exc:  # the step's matrices cannot be built for this dt
        raise CliError(str(exc)) from None
    except IntegrationError as exc:
        hint = ""
        if limit is not None:
            hint = (f"; the step dt/substeps = {fmt(dt / args.substeps)} s vs stability limit "
                    f"{fmt(limit)} s")
        raise CliError(f"integration failed: {exc}{hint}", status=EXIT_FAILURE) from None


def _checked(chunks):
    """The chunks, each refused (:func:`finite_result`) if it holds a non-finite value."""
    for columns in chunks:
        finite_result(columns)
        yield columns


def _print_simulation_summary(args, signal, system, s, n_steps, wall, output,
                              columns) -> None:
    balance = s["input_work"] - s["dissipated_energy"]
    rtf = s["t_end"] / wall if wall > 0 else math.inf
    steps = f"{n_steps} of {fmt(args.dt)} s, {args.integrator}"
    if args.substeps > 1:
        steps += f", {args.substeps} substeps each"
    if output is None:
        csv_line = "not written (use --output FILE.csv)"
    else:
        csv_line = f"{output} ({n_steps + 1} rows, {columns} columns)"
    rows = [
        ("input", f"{_describe_signal(signal)} (drive {system.drive}, "
                  f"{system.params.beam.segments} segments)"),
        ("final state", f"t = {fmt(s['t_end'])} s: theta = {fmt(s['theta_end'])} rad, "
                        f"theta_dot = {fmt(s['omega_end'])} rad/s"),
        ("peak tip deflection", f"{fmt(s['tip_peak'])} m at t = {fmt(s['tip_peak_time'])} s"),
        ("energy balance", f"E_end - E_0 = {fmt(s['energy_end'] - s['energy_start'])} J, "
                           f"input work - dissipated = {fmt(balance)} J, relative residual "
                           f"{s['energy_residual_relative']:.2e}"),
        ("steps", steps),
        ("wall time", f"{wall:.3g} s (real-time factor {rtf:.3g}: simulated s per wall s)"),
        ("csv", csv_line),
    ]
    print_rows(rows)


COMMAND = Command(
    "simulate",
    description="Simulate the arm at a fixed step and print a summary: final angle and "
                "rate, peak tip deflection, energy balance, cost.  With --output, write every "
                "step to a CSV file (columns: " + ", ".join(RESULT_COLUMNS) + ", "
                + ", ".join(MEASURED_COLUMNS) + " (the sensors' samples, sensors.*), "
                + ", ".join(MOTOR_SIDE_COLUMNS) + " with a flexible joint, "
                + CURRENT_COMMAND_COLUMN + " in current mode; SI units).  With "
                "--set actuator.mode=current the voltage inputs (--voltage-square, "
                "--voltage-table) are the current command in A of the current-mode drive.",
    add_arguments=_simulate_arguments, run=run_simulate)
