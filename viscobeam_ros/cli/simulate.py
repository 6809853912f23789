"""``viscobeam simulate``: run the model for a given input; summary and optional CSV.

Inputs, drives and the CSV columns: docs/model.md and ``viscobeam simulate --help``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from ..io.tables import read_voltage_table, write_table
from ..model.system import ArmSystem
from ..sim.integrators import INTEGRATORS, IntegrationError, explicit_stability_limit
from ..sim.signals import InputError, SpinUpProfile, TorquePulse, VoltageSquare, \
    off_grid_switches
from ..sim.simulator import RESULT_COLUMNS, simulate
from .common import (DEFAULT_DT, EXIT_OK, EXIT_FAILURE, MAX_DURATION, MAX_RATE, MAX_SUBSTEPS,
                     MAX_TORQUE, MAX_VOLTAGE, CliError, Command, add_model_options,
                     duration_type, finite_result, fmt, model_parameters, number_pair,
                     output_path, parse_number, progress, run_steps, step_type, substeps_type,
                     warn, write_error)


def _simulate_arguments(parser: argparse.ArgumentParser) -> None:
    add_model_options(parser)
    group = parser.add_argument_group(
        "input (exactly one)",
        "A torque pulse drives the beam and hub alone (drive 'torque', paper Section 5); a "
        "voltage drives the coupled DC-motor model (drive 'motor'); a hub-angle profile "
        "prescribes the hub motion (drive 'prescribed').  Inputs are sampled at the start "
        "of each step and held over it (a profile as its mean acceleration over the step, "
        "so the hub rate is exact at every step).")
    inputs = group.add_mutually_exclusive_group(required=True)
    inputs.add_argument("--torque-pulse", metavar="AMP,WIDTH",
                        type=number_pair("AMP", "WIDTH", "0.55,2", MAX_TORQUE, "N m"),
                        help="hub torque AMP (N m) for 0 <= t < WIDTH (s), then zero")
    inputs.add_argument("--voltage-square", metavar="AMP,HALF_PERIOD",
                        type=number_pair("AMP", "HALF_PERIOD", "6,0.5", MAX_VOLTAGE,
                                         "V"),
                        help="armature voltage +AMP (V) for HALF_PERIOD (s), then -AMP, "
                             "repeating")
    inputs.add_argument("--voltage-csv", metavar="FILE", type=Path,
                        help="piecewise-constant voltage from a CSV with header columns "
                             "t (s) and voltage (V)")
    inputs.add_argument("--hub-angle-profile", metavar="spinup:OMEGA,T", type=hub_profile,
                        help="prescribe the hub motion instead (drive 'prescribed'; the "
                             "hub_torque column is the torque it needs): spinup:OMEGA,T is "
                             "the spin-up of Kane, Ryan & Banerjee (1987), theta(t) = "
                             "(OMEGA/T)[t^2/2 + (T/2pi)^2 (cos(2pi t/T) - 1)] for t <= T, "
                             "then OMEGA (t - T/2): rate OMEGA (rad/s) reached smoothly in "
                             "T (s), e.g. spinup:6,15")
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


#: Prescribed hub-motion profiles of ``--hub-angle-profile NAME:ARGS``.
HUB_PROFILES = ("spinup",)


def hub_profile(text: str) -> SpinUpProfile:
    """argparse type for ``--hub-angle-profile``: ``spinup:OMEGA,T``.

    ``OMEGA`` is the final hub rate (rad/s, any finite number, negative turns the other
    way) and ``T`` the spin-up time (s, > 0).

    Raises
    ------
    argparse.ArgumentTypeError
        For an unknown profile name or a malformed or out-of-range value.
    """
    name, sep, rest = text.partition(":")
    name = name.strip().lower()
    if not sep or name not in HUB_PROFILES:
        known = ", ".join(f"{p}:OMEGA,T" for p in HUB_PROFILES)
        raise argparse.ArgumentTypeError(f"expected a profile of the form {known} (e.g. "
                                         f"spinup:6,15), got {text!r}")
    parts = rest.split(",")
    if len(parts) != 2 or not all(part.strip() for part in parts):
        raise argparse.ArgumentTypeError(f"expected spinup:OMEGA,T (two numbers separated "
                                         f"by a comma, e.g. spinup:6,15), got {text!r}")
    return SpinUpProfile(parse_number(parts[0], "OMEGA", -MAX_RATE, MAX_RATE, "rad/s"),
                         parse_number(parts[1], "T", 0.0, MAX_DURATION, "s", low_open=True))


def _input_signal(args: argparse.Namespace):
    """The input signal selected on the command line (drive given by ``signal.drive``)."""
    if args.hub_angle_profile is not None:
        return args.hub_angle_profile
    if args.torque_pulse is not None:
        return TorquePulse(*args.torque_pulse)
    if args.voltage_square is not None:
        return VoltageSquare(*args.voltage_square)
    try:
        table = read_voltage_table(args.voltage_csv)
    except InputError as exc:
        message = str(exc)
        if str(args.voltage_csv) not in message:
            message = f"voltage file {args.voltage_csv}: {message}"
        raise CliError(f"argument --voltage-csv: {message}") from None
    worst = float(np.max(np.abs(table.voltage)))
    if worst > MAX_VOLTAGE:
        raise CliError(f"argument --voltage-csv: voltage file {args.voltage_csv}: a voltage of "
                       f"{fmt(worst)} V; at most {fmt(MAX_VOLTAGE)} V in magnitude")
    if table.times[0] < -MAX_DURATION or table.times[-1] > MAX_DURATION:
        raise CliError(f"argument --voltage-csv: voltage file {args.voltage_csv}: times must "
                       f"be within [-{MAX_DURATION:g}, {MAX_DURATION:g}] s")
    return table


def _describe_signal(signal) -> str:
    if isinstance(signal, TorquePulse):
        return f"torque pulse {fmt(signal.amplitude)} N m for {fmt(signal.width)} s"
    if isinstance(signal, VoltageSquare):
        return (f"voltage square wave +/-{fmt(signal.amplitude)} V, half period "
                f"{fmt(signal.half_period)} s")
    if isinstance(signal, SpinUpProfile):
        return (f"prescribed spin-up to {fmt(signal.omega)} rad/s in {fmt(signal.period)} s "
                f"(Kane, Ryan & Banerjee)")
    return f"voltage table ({len(signal.times)} breakpoints)"


def run_simulate(args: argparse.Namespace) -> int:
    """``viscobeam simulate``: run, summarise on stdout, optionally write the CSV.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`_simulate_arguments`.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.common.EXIT_OK`, or ``EXIT_FAILURE`` if the integration
        diverged.

    Raises
    ------
    CliError
        For bad parameters, input or output path (status 2).
    """
    params = model_parameters(args)
    signal = _input_signal(args)
    output = output_path(args.output, (".csv",))
    try:
        system = ArmSystem(params, signal.drive)
    except ValueError as exc:  # ParameterError: e.g. parameters give no definite mass
        raise CliError(str(exc)) from None
    n_steps = _step_count(args, system)
    _warn_off_grid(args, signal, n_steps)
    limit = _explicit_limit(args, system)
    start = time.perf_counter()
    result = _run(args, system, signal, n_steps, limit)
    wall = time.perf_counter() - start
    finite_result(result.columns())
    if output is not None:
        try:
            write_table(output, result.columns())
        except OSError as exc:
            raise write_error(output, exc) from None
    _print_simulation_summary(args, signal, system, result, n_steps, wall, output)
    return EXIT_OK


def _step_count(args: argparse.Namespace, system: ArmSystem) -> int:
    """Steps of ``--duration`` at ``--dt``, checked against the memory limit of a run."""
    return run_steps(args, 8 * (system.layout.size + len(RESULT_COLUMNS)))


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
         limit: float | None):
    """The recorded run, with a progress bar on a terminal; divergence is one line."""
    dt = args.dt
    try:
        # a diverging run overflows in the energy book-keeping a few steps before the
        # integrator raises IntegrationError; that error (one line) is the report
        with progress(args._parser.prog) as bar, np.errstate(over="ignore", invalid="ignore"):
            return simulate(system, signal, n_steps * dt, dt, args.integrator,
                            args.substeps, progress=bar)
    except IntegrationError as exc:
        hint = ""
        if limit is not None:
            hint = (f"; the step dt/substeps = {fmt(dt / args.substeps)} s vs stability limit "
                    f"{fmt(limit)} s")
        raise CliError(f"integration failed: {exc}{hint}", status=EXIT_FAILURE) from None


def _print_simulation_summary(args, signal, system, result, n_steps, wall, output) -> None:
    s = result.summary()
    balance = s["input_work"] - s["dissipated_energy"]
    rtf = s["t_end"] / wall if wall > 0 else math.inf
    steps = f"{n_steps} of {fmt(args.dt)} s, {args.integrator}"
    if args.substeps > 1:
        steps += f", {args.substeps} substeps each"
    if output is None:
        csv_line = "not written (use --output FILE.csv)"
    else:
        csv_line = f"{output} ({n_steps + 1} rows, {len(RESULT_COLUMNS)} columns)"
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
    width = max(len(name) for name, _ in rows)
    for name, text in rows:
        print(f"{name + ':':<{width + 1}}  {text}")


COMMAND = Command(
    "simulate", help="run the model for a given input; summary and optional CSV",
    description="Simulate the arm at a fixed step and print a summary: final angle and "
                "rate, peak tip deflection, energy balance, cost.  With --output, write every "
                "step to a CSV file (columns: " + ", ".join(RESULT_COLUMNS) + "; SI units).",
    add_arguments=_simulate_arguments, run=run_simulate)
