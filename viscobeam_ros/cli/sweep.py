"""``viscobeam sweep``: parameter sweeps and Monte Carlo studies, in-process or on Dask.

Options are parsed and checked here; the definition, the runs, the execution and the result
files are :mod:`viscobeam_ros.sweep`, the plots :mod:`viscobeam_ros.viz.sweeps`.  Guide:
docs/studies.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..control.closed_loop import controller_steps
from ..control.controllers import make_controller
from ..control.design import CONTROLLERS
from ..model.parameters import ParameterError
from ..model.system import ArmSystem
from ..sweep.definition import DESIGN_MODELS, DefinitionError, SweepDefinition, make_vary
from ..sweep.engine import DaskExecutor, ExecutionError, InProcess, run_points
from ..sweep.output import (FORMATS, OutputError, ResultStore, SpecLine, parse_spec_line,
                            passed)
from ..sweep.runner import DIVERGED, ERROR, METRICS, run_batch
from .base import CliError, Command, EXIT_OK
from .inputs import add_open_loop_inputs, input_signal
from .options import (DEFAULT_DT, add_design_option, add_model_options, add_target_option,
                      add_window_options, design_values, duration_type, model_parameters,
                      nonnegative_int, positive_int, residual_window, step_type)
from .outputs import output_directory, output_path, print_rows, progress, warn

#: Runs per task unless ``--batch`` says otherwise (docs/benchmarks.md: at about 0.1 s of
#: work per run, ten runs make the scheduler's per-task cost negligible).
DEFAULT_BATCH = 10
#: Label of a dimensionless metric's axis.
FRACTION = "fraction of the step"


def _sweep_arguments(parser: argparse.ArgumentParser) -> None:
    add_model_options(parser)
    study = parser.add_argument_group("sweep")
    study.add_argument("--vary", metavar="KEY=SPEC", action="append", required=True,
                       help="a model key (beam.viscosity, motor.torque_constant, ...) or, "
                            "with --controller, a design key (design.kp) and its values: a "
                            "list v1,v2,..., a range start:stop:count (inclusive; log: "
                            "prefix for log spacing), or with --samples a distribution "
                            "uniform(a,b), normal(mu,sigma), lognormal(mu,sigma) "
                            "(repeatable: a full grid, or joint samples)")
    study.add_argument("--samples", metavar="N", type=positive_int,
                       help="Monte Carlo: N joint samples of the --vary distributions")
    study.add_argument("--seed", metavar="S", type=nonnegative_int, default=0,
                       help="seed of the samples (default %(default)s; the same seed gives "
                            "the same samples)")
    study.add_argument("--lhs", action="store_true",
                       help="Latin hypercube sampling instead of plain Monte Carlo")
    study.add_argument("--spec", metavar="METRIC<=VALUE", action="append", default=[],
                       type=_spec_line,
                       help="pass condition on a metric (<=, <, >=, >; repeatable), e.g. "
                            "settling_time<=2 or tip_rms<=1e-3: adds a 'passed' column "
                            "and the pass rate")
    group = parser.add_argument_group(
        "input (exactly one)", "An open-loop input as in 'viscobeam simulate', or a closed "
                               "loop as in 'viscobeam control'.")
    inputs = group.add_mutually_exclusive_group(required=True)
    add_open_loop_inputs(inputs)
    inputs.add_argument("--controller", choices=CONTROLLERS,
                        help="closed loop: a rest-to-rest manoeuvre to --target with the PD "
                             "or LQG controller (designed on each run's model)")
    loop = parser.add_argument_group("closed loop")
    add_target_option(loop, required=False)
    add_design_option(loop)
    loop.add_argument("--design-on", choices=DESIGN_MODELS, default=DESIGN_MODELS[0],
                      help="model the LQG controller is designed on: nominal (the --config / "
                           "--set model, one controller for every run: a robustness study; "
                           "default) or run (each run's own model)")
    run = parser.add_argument_group("each run")
    run.add_argument("--duration", metavar="T", type=duration_type, required=True,
                     help="simulated time, s")
    run.add_argument("--dt", metavar="DT", type=step_type, default=DEFAULT_DT,
                     help=f"step, s (default {DEFAULT_DT:g})")
    add_window_options(run)
    execution = parser.add_argument_group("execution")
    where = execution.add_mutually_exclusive_group()
    where.add_argument("--workers", metavar="N", type=nonnegative_int,
                       help="worker processes of the embedded Dask cluster (default: the "
                            "number of cores; 0: run in this process, no cluster)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="submit to an existing Dask scheduler, e.g. tcp://host:8786 "
                            "(its workers must run this version of viscobeam_ros)")
    execution.add_argument("--batch", metavar="B", type=positive_int, default=DEFAULT_BATCH,
                           help="runs per task (default %(default)s)")
    out = parser.add_argument_group("output")
    out.add_argument("--output", metavar="FILE", type=Path, required=True,
                     help="results, one row per run: " + " or ".join(
                         f"FILE{suffix}" for suffix in FORMATS))
    out.add_argument("--resume", action="store_true",
                     help="continue an interrupted sweep: skip the runs already in --output")
    out.add_argument("--plot", metavar="FILE.png", type=Path,
                     help="draw the results: a curve per metric (one varied key), a heat "
                          "map per metric (two), histograms with the --spec lines (Monte "
                          "Carlo)")
    out.add_argument("--keep-traces", metavar="DIR", type=Path,
                     help="also write each run's time history as DIR/run_NNNNNN.csv (on a "
                          "cluster: a directory every worker can write)")


def _spec_line(text: str) -> SpecLine:
    try:
        return parse_spec_line(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_definition(args: argparse.Namespace) -> SweepDefinition:
    """The sweep of the command line, checked: the nominal model and controller must build.

    Raises
    ------
    CliError
        For bad parameters, keys, SPECs, design values or timing (status 2).
    """
    params = model_parameters(args)
    signal = input_signal(args)
    controller = args.controller
    if controller is None and (args.target is not None or args.design):
        raise CliError("arguments --target and --design need --controller")
    if controller is not None and args.target is None:
        raise CliError("argument --controller: needs --target ANGLE")
    residual_from = residual_window(args)
    design = design_values(args) if controller else {}
    if int(round(args.duration / args.dt)) < 1:
        raise CliError(f"argument --duration: {args.duration:g} s is shorter than one step "
                       f"(--dt {args.dt:g} s)")
    try:
        if controller is None:
            ArmSystem(params, signal.drive)
        else:
            ArmSystem(params, drive="motor")
            controller_steps(make_controller(controller, params, design).period, args.dt)
    except ParameterError as exc:
        raise CliError(f"{controller} design: {exc}" if controller else str(exc)) from None
    except ValueError as exc:
        raise CliError(str(exc)) from None
    try:
        varies = []
        for item in args.vary:
            key, sep, text = item.partition("=")
            if not sep or not key.strip():
                raise DefinitionError(f"argument --vary: expected KEY=SPEC (e.g. "
                                      f"beam.viscosity=0:100:11), got {item!r}")
            varies.append(make_vary(key, text, controller))
        return SweepDefinition(base=params.to_flat(), varies=tuple(varies),
                               duration=args.duration, dt=args.dt, signal=signal,
                               controller=controller, target=args.target, design=design,
                               design_on=args.design_on,
                               samples=args.samples, seed=args.seed, lhs=args.lhs,
                               residual_from=residual_from, band=args.band)
    except DefinitionError as exc:
        raise CliError(str(exc)) from None


def run_sweep(args: argparse.Namespace) -> int:
    """``viscobeam sweep``: define, run (resuming), store, plot and summarise.

    Returns
    -------
    int
        ``EXIT_OK`` (failed runs are rows of the result, not a failure of the command).

    Raises
    ------
    CliError
        For bad input, an unusable output, or an unreachable scheduler (status 2); for a
        cluster failure during the sweep (status 1, the finished rows are kept).
    KeyboardInterrupt
        After Ctrl-C, once the finished rows are written.
    """
    workers = _workers(args)
    definition = build_definition(args)
    output = output_path(args.output, tuple(FORMATS))
    plot = output_path(args.plot, (".png",))
    if plot is not None and not definition.monte_carlo and len(definition.varies) > 2:
        raise CliError(f"argument --plot: draws one or two varied keys (curves or a heat "
                       f"map), this grid varies {len(definition.varies)}")
    traces = (None if args.keep_traces is None
              else output_directory(args.keep_traces, "--keep-traces"))
    try:
        store = ResultStore(output, definition, args.resume)
    except OutputError as exc:
        raise CliError(f"argument --output: {exc}") from None
    for note in store.notes:
        print(f"{args._parser.prog}: note: {note}", file=sys.stderr)
    if store.version_warning:
        warn(args, store.version_warning)
    total = definition.run_count()
    todo = [point for point in definition.points() if point.run not in store.done()]
    try:
        executor = _executor(args, workers, len(todo))
    except BaseException:
        store.discard()
        raise
    print(f"sweep: {total} runs ({total - len(todo)} already in {output}), {executor.description}"
          + (f", tasks of {args.batch} runs" if todo else ""))
    if executor.dashboard:
        print(f"dask dashboard: {executor.dashboard}")
    sys.stdout.flush()
    start = time.perf_counter()
    try:
        with progress(args._parser.prog, unit="run") as bar:
            bar(len(store.rows), total)

            def stored(rows: list) -> None:
                store.add(rows)
                bar(len(store.rows), total)

            run_points(todo, run_batch, definition.plan(_text(traces)), executor,
                       args.batch, on_rows=stored)
    except KeyboardInterrupt:
        print(f"stopped: {_stop(store, args.spec, total)} (--resume continues)",
              file=sys.stderr)
        raise
    except ExecutionError as exc:
        raise CliError(f"{exc}; {_stop(store, args.spec, total)} (--resume continues)",
                       status=1) from None
    except OutputError as exc:  # the journal cannot be written: a full disk, ...
        raise CliError(f"argument --output: {exc}; {_stop(store, args.spec, total)} "
                       f"(--resume continues once there is room)") from None
    finally:
        executor.close()
    wall = time.perf_counter() - start
    try:
        rows = store.finish(args.spec)
    except OutputError as exc:
        raise CliError(f"argument --output: {exc}; {store.kept_text(total)} (--resume "
                       f"writes {output} once there is room)") from None
    if plot is not None:
        _plot(plot, definition, rows, args.spec)
    _print_summary(rows, len(todo), wall, output, plot, args.spec)
    return EXIT_OK


def _stop(store: ResultStore, specs: list[SpecLine], total: int) -> str:
    """Write the finished rows of a sweep that stops; say where they are kept."""
    try:
        store.finish(specs)
    except OutputError as exc:
        return f"{store.kept_text(total)} ({exc})"
    return store.kept_text(total)


def _text(path: Path | None) -> str | None:
    return None if path is None else str(path.resolve())


def _workers(args: argparse.Namespace) -> int:
    """Worker processes of the embedded cluster (0: none), checked against this machine
    before anything else is built (:func:`~viscobeam_ros.sweep.engine.local_worker_limit`).

    Raises
    ------
    CliError
        If ``--workers`` is beyond the limit (the line names it and why).
    """
    if args.scheduler is not None or args.workers == 0:
        return 0
    from ..sweep.engine import local_worker_limit
    limit = local_worker_limit()
    if args.workers is None:
        cores = os.cpu_count() or 1
        if cores > limit.workers:
            warn(args, f"starting {limit.workers} worker processes, not one per core "
                       f"({cores}): this machine runs at most {limit.workers} "
                       f"({limit.reason})")
        return min(cores, limit.workers)
    if args.workers > limit.workers:
        raise CliError(f"argument --workers: {args.workers} worker processes are more than "
                       f"this machine runs: at most {limit.workers} ({limit.reason}); use "
                       f"fewer, or --scheduler ADDRESS for a larger cluster")
    return args.workers


def _executor(args: argparse.Namespace, workers: int, runs: int):
    """In-process, an embedded cluster of ``workers`` processes, or a client of
    ``--scheduler``."""
    if args.scheduler is not None:
        try:
            return DaskExecutor.connect(args.scheduler)
        except ExecutionError as exc:
            raise CliError(f"argument --scheduler: {exc}") from None
    if workers == 0 or runs == 0:
        return InProcess()
    try:
        return DaskExecutor.local(workers)
    except ExecutionError as exc:  # the memory went since _workers looked
        raise CliError(f"argument --workers: {exc}") from None


def _columns(rows: list[dict], names) -> dict[str, np.ndarray]:
    return {name: np.array([float(row[name]) for row in rows]) for name in names}


def _plot(path: Path, definition: SweepDefinition, rows: list[dict],
          specs: list[SpecLine]) -> None:
    varied = [(v.key, f"{v.key} [{v.parameter.unit}]" if v.parameter.unit else v.key)
              for v in definition.varies]
    metrics = [(name, f"{name} [{unit or FRACTION}]", 1.0) for name, (unit, _) in
               METRICS.items()]
    columns = _columns(rows, [key for key, _ in varied] + list(METRICS))
    lines = [(spec.metric, spec.text, spec.value,
              np.array([passed(row, (spec,)) for row in rows])) for spec in specs]
    kind = "Monte Carlo" if definition.monte_carlo else "sweep"
    caption = f"{len(rows)} runs of {', '.join(definition.keys)}"
    if specs:
        ok = sum(row["passed"] for row in rows)
        caption += (f"; {ok} of {len(rows)} ({100 * ok / len(rows):.1f} %) pass "
                    f"{' and '.join(spec.text for spec in specs)}")
    from ..viz.sweeps import plot_sweep  # matplotlib: loaded only to draw --plot
    try:
        plot_sweep(path, columns, varied, metrics, definition.monte_carlo, lines,
                   title=f"viscobeam {kind}", caption=caption)
    except ValueError as exc:
        raise CliError(f"argument --plot: {exc}", status=1) from None
    except OSError as exc:
        raise CliError(f"argument --plot: cannot write {path}: {exc.strerror or exc}") from None


def _print_summary(rows, new: int, wall: float, output: Path, plot: Path | None,
                   specs) -> None:
    failed = sum(1 for row in rows if row[ERROR])
    diverged = sum(1 for row in rows if row[DIVERGED])
    lines = [("runs", f"{len(rows)} in {output} ({new} made now in {wall:.3g} s, "
                      f"{new / wall if wall > 0 else float('nan'):.3g} runs/s)"),
             ("failed", f"{failed} (of which {diverged} diverged)")]
    if specs:
        ok = sum(row["passed"] for row in rows)
        lines.append(("pass rate", f"{ok} of {len(rows)} ({100 * ok / len(rows):.1f} %) "
                                   f"meet {' and '.join(spec.text for spec in specs)}"))
    if plot is not None:
        lines.append(("plot", str(plot)))
    print_rows(lines)


COMMAND = Command(
    "sweep",
    add_arguments=_sweep_arguments,
    description="Run the model (open loop, as 'simulate') or a closed-loop manoeuvre (as "
                "'control') over a grid of parameter values or Monte Carlo samples, one "
                "result row per run (its values and the metrics " + ", ".join(METRICS)
                + ", diverged, error), on an embedded Dask cluster, in this process "
                "(--workers 0) or on an existing cluster (--scheduler).  Results are "
                "Parquet or CSV with the sweep's definition in the metadata; Ctrl-C keeps "
                "the finished runs and --resume continues.  Guide: docs/studies.md.",
    run=run_sweep)
