"""``viscobeam identify RUN --config BASE.yaml --fit KEYS --output FITTED.yaml``: calibrate
the twin to a recorded run.

Reads the run (:func:`~viscobeam_ros.io.runs.read_run`: bag, ``.mcap``, CSV), checks it
(:func:`~viscobeam_ros.identify.data.fit_data`), fits (:func:`~viscobeam_ros.identify.fit.
identify`), prints the table and writes the fitted config, the report and the figure, each
replaced atomically, all of them only after the fit succeeded.  docs/identification.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..errors import BagError, ConfigError, ParameterError
from ..io.files import write_text_atomic
from ..io.runs import read_run
from ..io.tables import RunLogError
from .base import CliError, Command, EXIT_FAILURE, EXIT_OK
from .options import add_model_options, integer, model_parameters
from .outputs import output_path, warn

#: Longest ``--fit`` list (each key is one more arm in every batched Jacobian).
MAX_FIT_KEYS = 32
#: Panel labels of the figure, per channel.
PANEL_LABELS = {"theta": "hub angle [rad]", "omega": "hub rate [rad/s]",
                "tip": "tip deflection [m]", "current": "current [A]"}


def fit_list(text: str) -> list[str]:
    """argparse type of ``--fit``: comma-separated keys, at most :data:`MAX_FIT_KEYS`."""
    keys = [k.strip() for k in text.split(",")]
    if not all(keys):
        raise argparse.ArgumentTypeError(f"an empty key in {text!r}; give KEY[,KEY...]")
    if len(keys) > MAX_FIT_KEYS:
        raise argparse.ArgumentTypeError(f"{len(keys)} keys; at most {MAX_FIT_KEYS}")
    return keys


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", metavar="RUN", type=Path,
                        help="the recorded run: bag directory, .mcap file, or CSV "
                             "('viscobeam simulate --output', 'viscobeam export')")
    add_model_options(parser)
    group = parser.add_argument_group("identification")
    group.add_argument("--fit", metavar="KEY[,KEY...]", type=fit_list, required=True,
                       help="real-valued model keys to fit, e.g. beam.youngs_modulus,"
                            "beam.viscosity,hub.inertia,motor.torque_constant,"
                            "motor.resistance")
    group.add_argument("--output", metavar="FITTED.yaml", type=Path, required=True,
                       help="the fitted config (the base config with the fitted values)")
    group.add_argument("--validate", metavar="RUN2", type=Path,
                       help="a second run (another signal): the fitted twin's fit on it")
    group.add_argument("--report", metavar="REPORT.md", type=Path,
                       help="Markdown report; its figure (measured against fitted) is "
                            "written beside it as REPORT.png")
    group.add_argument("--plot", metavar="FILE.png", type=Path,
                       help="the figure of measured against fitted (default with --report: "
                            "REPORT.png)")
    group.add_argument("--estimate-bias", action="store_true",
                       help="estimate the strain-gauge zero and the current-sensor offset")
    group.add_argument("--estimate-delay", action="store_true",
                       help="estimate actuator.delay_ticks (0..5 ticks) from the commands")
    group.add_argument("--max-evaluations", metavar="N", type=integer(2, 10000), default=None,
                       help="most simulations of each stage of the fit (default 60)")


def _read(path: Path, option: str):
    from ..identify.data import DataError, fit_data
    try:
        return fit_data(read_run(path))
    except (RunLogError, BagError, DataError) as exc:
        raise CliError(f"argument {option}: {exc}") from None


def _figure(result, title: str, path: Path) -> Path:
    from ..viz.render import render
    from ..viz.spec import Curve, FigureData, Panel
    panels, columns = [], {}
    sets = [("estimation", result.measured, result.prediction)]
    if result.validation_measured is not None:
        sets.append(("validation", result.validation_measured, result.validation_prediction))
    for label, measured, predicted in sets:
        for channel, values in measured.items():
            t = np.arange(values.size) * result.dt
            fit = (result.fit if label == "estimation" else result.validation)[channel]
            panels.append(Panel(PANEL_LABELS[channel], (
                Curve(t, values, "measured", 0), Curve(t, predicted[channel], "fitted twin", 1,
                                                       "--")),
                title=f"{label}: {channel}, fit {fit:.2f} %"))
            columns[f"{label}_{channel}_measured"] = values
            columns[f"{label}_{channel}_fitted"] = predicted[channel]
    size = max(v.size for v in columns.values())
    columns = {k: np.pad(v, (0, size - v.size), constant_values=np.nan)
               for k, v in columns.items()}
    return render(FigureData("identify", path.stem, title, tuple(panels), columns), path)


def run_identify(args: argparse.Namespace) -> int:
    """``viscobeam identify``: read, fit, print, write.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK`.

    Raises
    ------
    CliError
        Status 2 for bad input (the run, the keys, the config, the outputs), 1 for a fit
        that failed; nothing is written then.
    """
    from ..identify.data import DataError
    from ..identify.fit import MAX_EVALUATIONS, FitError, identify
    from ..identify.report import fitted_yaml, markdown_report, terminal_lines
    output = output_path(args.output, (".yaml", ".yml"))
    report = output_path(args.report, (".md",), "--report")
    plot = output_path(args.plot, (".png",), "--plot") or \
        (report.with_suffix(".png") if report is not None else None)
    params = model_parameters(args)
    data = _read(args.run, "RUN")
    validation = _read(args.validate, "--validate") if args.validate else None
    try:
        result = identify(params, data, args.fit, validation, args.estimate_bias,
                          args.estimate_delay,
                          max_evaluations=args.max_evaluations or MAX_EVALUATIONS)
    except (ParameterError, DataError) as exc:
        raise CliError(f"argument --fit: {exc}" if isinstance(exc, ParameterError)
                       else str(exc)) from None
    except FitError as exc:
        raise CliError(str(exc), status=EXIT_FAILURE) from None
    config = str(args.config) if args.config else "(defaults)"
    yaml_text = fitted_yaml(result, str(args.run), config)
    try:
        from ..io.config import read_yaml_text
        read_yaml_text(yaml_text, "the fitted config")   # what --config will read
    except ConfigError as exc:
        raise CliError(f"the fitted config does not read back: {exc}",
                       status=EXIT_FAILURE) from None
    for line in terminal_lines(result):
        print(line)
    for note in result.notes:
        print(f"{args._parser.prog}: note: {note}", file=sys.stderr)
    for message in result.warnings:
        warn(args, message)
    written = []
    try:
        if plot is not None:
            written.append(_figure(result, f"identify {args.run.name}", plot))
        if report is not None:
            figure = None
            if plot is not None:
                figure = plot.name if plot.parent.resolve() == report.parent.resolve() \
                    else str(plot)
            write_text_atomic(report, markdown_report(
                result, str(args.run), config, args.fit,
                str(args.validate) if args.validate else None, figure))
            written.append(report)
        write_text_atomic(output, yaml_text)
        written.append(output)
    except OSError as exc:
        raise CliError(f"cannot write {getattr(exc, 'filename', None) or 'an output'}: "
                       f"{exc.strerror or exc}") from None
    print("wrote " + ", ".join(str(p) for p in written))
    return EXIT_OK


COMMAND = Command(
    "identify",
    add_arguments=_arguments,
    description="Calibrate the twin to a recorded run: a grey-box output-error fit.  The "
                "model of --config is re-simulated with the run's voltage commands as "
                "applied (through actuator.*: DAC, delay) and its sensors (sensors.*: "
                "filter, encoder rate, bias; without their noise), and the keys of --fit "
                "are chosen by bounded least squares in log coordinates so that the twin's "
                "channels match the measured ones, each weighted by its noise level; the "
                "hub's initial angle is estimated too.  Prints the estimates (initial, "
                "fitted, standard error, 95 % interval, change), the correlation matrix, "
                "the fit per channel ((1 - NRMSE) x 100, on --validate too) and warnings "
                "for what the data cannot identify; writes the fitted config (loads with "
                "--config and as the simulator's config_file), the report and the figure.  "
                "Exit 2 for bad input, 1 for a fit that failed; nothing is written then.",
    run=run_identify)
