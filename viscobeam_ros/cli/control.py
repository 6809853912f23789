"""``viscobeam control``: a PD or LQG controller closed around the model offline.

The same controller objects as the ROS nodes, at their own rate around the simulator, the
voltage held between samples; metrics and design parameters: docs/control.md.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from ..control.closed_loop import (ClosedLoopResult, closed_loop, controller_steps,
                                   manoeuvre_metrics)
from ..control.controllers import make_controller
from ..control.design import CONTROLLERS
from ..control.shaping import DEFAULT_MODES, DEFAULT_TOLERANCE, NONE, SHAPER_TYPES
from ..control.trajectory import MinimumJerk, parse_profile
from ..io.tables import write_table
from ..model.parameters import ParameterError
from ..model.system import ArmSystem
from ..sim.integrators import IntegrationError
from ..sim.sensors import MEASURED_COLUMNS
from ..viz.spec import MM_PER_M
from .base import CliError, Command, EXIT_FAILURE, EXIT_OK
from .options import (DEFAULT_DT, MAX_DURATION, add_design_option, add_model_options,
                      add_target_option, add_window_options, design_values, duration_type,
                      model_parameters, model_shaper, residual_window, run_steps, step_type,
                      tolerance_type)
from .outputs import finite_result, output_path, print_rows, progress, write_error


def _control_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--controller", choices=CONTROLLERS, required=True,
                        help="pd: hub-angle PD (PID with --design ki=...); lqg: LQR on the "
                             "full state with a Kalman filter, designed from the model")
    add_model_options(parser)
    control = parser.add_argument_group("controller")
    add_design_option(control)
    control.add_argument("--shaper", choices=SHAPER_TYPES, default=NONE,
                         help="input shaper of the reference, designed on the model's modes "
                              "(docs/control.md, \"Input shaping\"; default %(default)s)")
    control.add_argument("--shaper-modes", metavar="N[,N...]", default=DEFAULT_MODES,
                         help="flexible modes the shaper cancels, 1-based (default "
                              "%(default)s: the first)")
    control.add_argument("--shaper-tolerance", metavar="V", type=tolerance_type,
                         default=DEFAULT_TOLERANCE,
                         help="vibration tolerance of the EI shapers (default %(default)g)")
    run = parser.add_argument_group("manoeuvre")
    add_target_option(run, required=True)
    run.add_argument("--duration", metavar="T", type=duration_type, required=True,
                     help=f"simulated time, s (at most {MAX_DURATION:g})")
    run.add_argument("--profile", metavar="PROFILE", default="step",
                     help="reference: step (to --target at t = 0, the default) or "
                          "minimum-jerk:T (a minimum-jerk move from 0 to --target in T s, "
                          "tracked with the model's feed-forward by the LQG)")
    run.add_argument("--dt", metavar="DT", type=step_type, default=DEFAULT_DT,
                     help=f"simulator step (and CSV row interval), s (default {DEFAULT_DT:g}); "
                          f"the controller period must be a multiple of it")
    add_window_options(run)
    out = parser.add_argument_group("output")
    out.add_argument("--output", metavar="FILE.csv", type=Path,
                     help="write one CSV row per step: "
                          + ", ".join(ClosedLoopResult.COLUMNS + MEASURED_COLUMNS)
                          + " (the sensors' samples, sensors.*)")
    out.add_argument("--plot", metavar="FILE.png", type=Path,
                     help="draw hub angle, tip deflection and voltage to a PNG file")


def run_control(args: argparse.Namespace) -> int:
    """``viscobeam control``: build, run, summarise, write the CSV and the plot.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of :func:`_control_arguments`.

    Returns
    -------
    int
        ``EXIT_OK``, or ``EXIT_FAILURE`` if the integration diverged.

    Raises
    ------
    CliError
        For bad parameters, design values, timing or output paths (status 2).
    """
    params = model_parameters(args)
    output = output_path(args.output, (".csv",))
    plot = output_path(args.plot, (".png",))
    if params.actuator.mode != "voltage":
        raise CliError(f"actuator.mode = {params.actuator.mode}: the controllers command a "
                       f"voltage; use actuator.mode=voltage (a current-mode drive is driven "
                       f"by viscobeam simulate or motor/current_command)")
    try:
        system = ArmSystem(params, drive="motor")
        controller = make_controller(args.controller, params,
                                     design_values(args))
        controller_steps(controller.period, args.dt)
    except ParameterError as exc:
        raise CliError(f"{args.controller} design: {exc}") from None
    except ValueError as exc:
        raise CliError(str(exc)) from None
    controller.set_shaper(model_shaper(params, args.shaper, args.shaper_modes,
                                       args.shaper_tolerance, "--shaper-modes"))
    residual_from = residual_window(args)
    # the recorded run: the states and the table's columns, float64
    run_steps(args, 8 * (system.layout.size + len(ClosedLoopResult.COLUMNS)))
    try:
        profile, move_time = parse_profile(args.profile)
    except ValueError as exc:
        raise CliError(f"argument --profile: {exc}") from None
    reference = args.target if move_time is None else MinimumJerk(0.0, args.target, move_time)
    start = time.perf_counter()
    try:
        with progress(args._parser.prog) as bar:
            result = closed_loop(system, controller, reference, args.duration, args.dt,
                                 progress=bar)
    except IntegrationError as exc:
        raise CliError(f"integration failed: {exc}", status=EXIT_FAILURE) from None
    wall = time.perf_counter() - start
    finite_result(result.columns())
    metrics = manoeuvre_metrics(result.t, result.theta, result.tip_deflection,
                                result.voltage, args.target, residual_from,
                                args.band)
    if output is not None:
        try:
            write_table(output, result.columns())
        except OSError as exc:
            raise write_error(output, exc) from None
    if plot is not None:
        from ..viz.runs import plot_manoeuvre  # matplotlib: loaded only to draw
        try:
            plot_manoeuvre(result, metrics, f"{args.controller.upper()} controller",
                           controller.voltage_limit, plot)
        except OSError as exc:
            raise CliError(f"argument --plot: cannot write {plot}: "
                           f"{exc.strerror or exc}") from None
    _print_summary(args, controller, metrics, result, wall, output, plot)
    return EXIT_OK


def _print_summary(args, controller, metrics, result, wall, output, plot) -> None:
    m = metrics
    settling = ("not settled" if math.isnan(m.settling_time)
                else f"{m.settling_time:.3f} s")
    design = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                       for k, v in controller.design.to_flat().items())
    shaper = controller.shaper
    rows = [
        ("controller", f"{args.controller} ({design})"),
        ("shaper", "none" if shaper is None else
         f"{shaper.kind} on {len(shaper.modes)} mode(s) ("
         + ", ".join(f"{m.frequency_hz:.4g} Hz" for m in shaper.modes)
         + f"), {shaper.times.size} impulses over {shaper.duration:.4g} s"),
        ("manoeuvre", f"0 -> {m.target:g} rad ({args.profile}) in {args.duration:g} s, "
                      f"simulator step {args.dt:g} s, controller every {controller.period:g} s"),
        ("final angle", f"{m.final_theta:.6f} rad (error {100 * m.final_error:.3g} % of the "
                        f"step)"),
        ("settling time", f"{settling} ({100 * m.band:g} % band)"),
        ("overshoot", f"{100 * m.overshoot:.3g} %"),
        ("peak tip deflection", f"{MM_PER_M * m.tip_peak:.4g} mm"),
        ("residual tip", f"RMS {MM_PER_M * m.residual_rms:.4g} mm, peak "
                         f"{MM_PER_M * m.residual_peak:.4g} mm for t >= {m.residual_from:g} s"),
        ("peak voltage", f"{m.voltage_peak:.4g} V (limit {controller.voltage_limit:g} V)"),
        ("wall time", f"{wall:.3g} s"),
        ("csv", "not written (use --output FILE.csv)" if output is None
         else f"{output} ({result.t.size} rows)"),
    ]
    if plot is not None:
        rows.append(("plot", str(plot)))
    print_rows(rows)


COMMAND = Command(
    "control",
    add_arguments=_control_arguments,
    description="Run a rest-to-rest hub manoeuvre offline: the controller of the ROS "
                "nodes (pd or lqg) at its own rate around the model stepping at --dt, "
                "voltage held between samples.  Prints settling time, overshoot, final "
                "error, peak and residual tip deflection and peak voltage; optionally "
                "writes a CSV (--output) and a plot (--plot).",
    run=run_control)
