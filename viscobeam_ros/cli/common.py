"""What every ``viscobeam`` subcommand shares: errors, exit codes, options, parsers, progress.

A subcommand module defines its options and ``run(args) -> int`` and exposes them as a
:class:`Command`; :mod:`viscobeam_ros.cli.main` lists the commands.  Subcommands import this
module only, never each other or ``main``.  Conventions (one-line errors, exit codes):
docs/recording.md and ``viscobeam --help``.
"""

from __future__ import annotations

import argparse
import math
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
from tqdm import tqdm

from ..control.closed_loop import DEFAULT_SETTLING_BAND
from ..io.config import load_config, parse_overrides
from ..io.tables import read_voltage_table
from ..model.limits import MAX_ANGLE, MAX_RATE, MAX_SUBSTEPS, MAX_TORQUE, MAX_VOLTAGE  # noqa: F401
from ..model.parameters import ArmParameters, ParameterError
from ..sim.signals import InputError, SpinUpProfile, TorquePulse, VoltageSquare
from .base import (  # noqa: F401 - the subcommands take these from here
    DEBUG_VARIABLE, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, NEGATIVE_NUMBER, PROG,
    CliError, Command, Parser)

#: Default step of ``simulate`` and of nothing else, s.
DEFAULT_DT = 1e-3

# -- bounds of the options: every subcommand takes its limits from here -------------------
#: Shortest step or sample time (``--dt``), s: 1 ns, the resolution of ROS time stamps.
MIN_STEP = 1e-9
#: Longest step or sample time, s: a step of 1 s already passes over every flexible mode of
#: an arm of the model's scale (the default arm's first mode: 0.2 s period).
MAX_STEP = 1.0
#: Longest simulated time of one run (``--duration``, profile times), s (11.6 days); the
#: memory of the recorded run (:data:`MAX_RESULT_BYTES`) usually bounds it first.
MAX_DURATION = 1e6
#: Largest memory a recorded run may need (states + CSV columns, float64), bytes.
MAX_RESULT_BYTES = 2 * 1024 ** 3
# the bounds of angles, rates, voltages, torques and substeps: model/limits.py, shared with
# the ROS parameters


#: Runs expected to take at most this long (s, wall time) show no progress bar.
PROGRESS_DELAY = 1.0
#: Shortest interval between two redraws of the progress bar, s.
PROGRESS_INTERVAL = 0.1


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """Add ``--config FILE`` and repeatable ``--set KEY=VALUE`` (see :func:`model_parameters`).

    Parameters
    ----------
    parser : argparse.ArgumentParser
        A subcommand's parser.
    """
    group = parser.add_argument_group("model parameters")
    group.add_argument("--config", metavar="FILE", type=Path,
                       help="YAML parameter file (default: built-in defaults, the paper's "
                            "Table 1; template: config/default.yaml)")
    group.add_argument("--set", metavar="KEY=VALUE", dest="overrides", action="append",
                       default=[], type=override_item,
                       help="override one parameter after --config, e.g. "
                            "beam.viscosity=0 or beam.segments=16 (repeatable)")


def model_parameters(args: argparse.Namespace) -> ArmParameters:
    """Parameters from ``args.config`` and ``args.overrides`` (later ``--set`` wins).

    Raises
    ------
    CliError
        For a missing or unreadable config file, bad YAML, an unknown key or a bad value;
        the message names the file or the ``--set`` item.
    """
    try:
        params = load_config(args.config)
    except ParameterError as exc:
        message = str(exc)
        if str(args.config) not in message:
            message = f"config file {args.config}: {message}"
        raise CliError(message) from None
    for item in args.overrides:  # one at a time, so the message names the bad item
        try:
            params = params.with_values(parse_overrides([item]))
        except ParameterError as exc:
            raise CliError(f"argument --set {item}: {exc}") from None
    return params


def override_item(text: str) -> str:
    """argparse type of ``--set``: ``KEY=VALUE`` with a non-empty key."""
    key, sep, _ = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. beam.viscosity=0), "
                                         f"got {text!r}")
    return text


def range_text(low: float, high: float, unit: str = "", low_open: bool = False,
               high_open: bool = False) -> str:
    """The allowed range in words, e.g. ``> 0 and <= 1e+06 s`` (infinite ends left out)."""
    parts = []
    if math.isfinite(low):
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if math.isfinite(high):
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    text = " and ".join(parts) or "finite"
    return f"{text} {unit}" if unit else text


def parse_number(text: str, what: str = "value", low: float = -math.inf,
                 high: float = math.inf, unit: str = "", low_open: bool = False,
                 high_open: bool = False) -> float:
    """A finite float within ``[low, high]`` (ends open as flagged).

    Raises
    ------
    argparse.ArgumentTypeError
        One line naming ``what``, the text and the allowed range.
    """
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{what} must be a finite number, got {text!r}")
    if (value < low or value > high or (low_open and value == low)
            or (high_open and value == high)):
        raise argparse.ArgumentTypeError(
            f"{what} must be {range_text(low, high, unit, low_open, high_open)}, got {text!r}")
    return value


def number(low: float, high: float, unit: str = "", low_open: bool = False,
           high_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite float within the range (see :func:`parse_number`)."""
    def parse(text: str) -> float:
        return parse_number(text, "value", low, high, unit, low_open, high_open)
    parse.__name__ = "number"
    return parse


def integer(low: int, high: int) -> Callable[[str], int]:
    """argparse type: an integer within ``[low, high]``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low} and <= {high}, "
                                             f"got {text!r}")
        return value
    parse.__name__ = "integer"
    return parse


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(text, 0)


def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}")
    return value


#: argparse type of a run's ``--duration``, s.
duration_type = number(0.0, MAX_DURATION, "s", low_open=True)
#: argparse type of a step or sample time ``--dt``, s.
step_type = number(MIN_STEP, MAX_STEP, "s")
#: argparse type of a hub-angle reference, rad.
angle_type = number(-MAX_ANGLE, MAX_ANGLE, "rad")
#: argparse type of a hub rate, rad/s.
rate_type = number(-MAX_RATE, MAX_RATE, "rad/s")
#: argparse type of ``--substeps``.
substeps_type = integer(1, MAX_SUBSTEPS)


def run_steps(args: argparse.Namespace, row_bytes: int) -> int:
    """Steps of ``args.duration`` at ``args.dt``, checked against the memory of the run.

    Parameters
    ----------
    args : argparse.Namespace
        With ``duration`` and ``dt`` (s).
    row_bytes : int
        Bytes the recorded run keeps per step.

    Raises
    ------
    CliError
        If the run would need more than :data:`MAX_RESULT_BYTES`, or is shorter than one
        step.  A duration that is not a multiple of the step is a warning.
    """
    duration, dt = args.duration, args.dt
    steps = duration / dt
    if not (steps + 1) * row_bytes <= MAX_RESULT_BYTES:
        raise CliError(f"argument --duration: {steps:.3g} steps of {fmt(dt)} s would need "
                       f"{(steps + 1) * row_bytes / 1e9:.3g} GB for the recorded run "
                       f"(limit {MAX_RESULT_BYTES / 1e9:.1f} GB); shorten --duration or "
                       f"increase --dt")
    n_steps = int(round(steps))
    if n_steps < 1:
        raise CliError(f"argument --duration: {fmt(duration)} s is shorter than one step "
                       f"(--dt {fmt(dt)} s)")
    if abs(n_steps * dt - duration) > 1e-9 * max(duration, dt):
        warn(args, f"duration {fmt(duration)} s is not a multiple of dt = {fmt(dt)} s; "
                   f"running {n_steps} steps to t = {fmt(n_steps * dt)} s")
    return n_steps


def number_pair(first: str, second: str, example: str, bound: float,
                unit: str = "") -> Callable[[str], tuple[float, float]]:
    """argparse type for ``FIRST,SECOND``: a number within ``[-bound, bound] unit`` and a
    time within ``(0, MAX_DURATION]`` s.

    Parameters
    ----------
    first, second : str
        Names of the two numbers for messages (``"AMP"``, ``"WIDTH"``).
    example : str
        A valid value shown when the form is wrong.
    bound : float
        Largest magnitude of the first number.
    unit : str
        Unit of the first number.
    """
    def parse(text: str) -> tuple[float, float]:
        parts = text.split(",")
        if len(parts) != 2 or not all(p.strip() for p in parts):
            raise argparse.ArgumentTypeError(
                f"expected {first},{second} (two numbers separated by a comma, e.g. "
                f"{example}), got {text!r}")
        return (parse_number(parts[0], first, -bound, bound, unit),
                parse_number(parts[1], second, 0.0, MAX_DURATION, "s", low_open=True))
    parse.__name__ = f"{first},{second}"
    return parse


#: Prescribed hub-motion profiles of ``--hub-angle-profile NAME:ARGS``.
HUB_PROFILES = ("spinup",)


def add_input_options(parser: argparse.ArgumentParser) -> None:
    """Add the open-loop inputs, exactly one required: ``--torque-pulse``,
    ``--voltage-square``, ``--voltage-csv``, ``--hub-angle-profile`` (see
    :func:`input_signal`)."""
    group = parser.add_argument_group(
        "input (exactly one)",
        "A torque pulse drives the beam and hub alone (drive 'torque', paper Section 5); a "
        "voltage drives the coupled DC-motor model (drive 'motor'); a hub-angle profile "
        "prescribes the hub motion (drive 'prescribed').  Inputs are sampled at the start "
        "of each step and held over it (a profile as its mean acceleration over the step, "
        "so the hub rate is exact at every step).")
    inputs = group.add_mutually_exclusive_group(required=True)
    add_open_loop_inputs(inputs)


def add_open_loop_inputs(inputs) -> None:
    """Add the four open-loop input options to a (mutually exclusive) group."""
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


def hub_profile(text: str) -> SpinUpProfile:
    """argparse type for ``--hub-angle-profile``: ``spinup:OMEGA,T``.

    ``OMEGA`` is the final hub rate (rad/s, at most :data:`MAX_RATE` in magnitude, negative
    turns the other way) and ``T`` the spin-up time (s, > 0, at most :data:`MAX_DURATION`).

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


def input_signal(args: argparse.Namespace):
    """The open-loop input selected by :func:`add_input_options` (drive: ``signal.drive``);
    ``None`` if none was given.

    Raises
    ------
    CliError
        If the ``--voltage-csv`` file cannot be read or is not a voltage table, or its
        voltages or times are beyond :data:`MAX_VOLTAGE` / :data:`MAX_DURATION`.
    """
    if args.hub_angle_profile is not None:
        return args.hub_angle_profile
    if args.torque_pulse is not None:
        return TorquePulse(*args.torque_pulse)
    if args.voltage_square is not None:
        return VoltageSquare(*args.voltage_square)
    if args.voltage_csv is None:
        return None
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


def add_design_option(group) -> None:
    """Add repeatable ``--design NAME=VALUE`` (see :func:`design_values`)."""
    group.add_argument("--design", metavar="NAME=VALUE", dest="design", action="append",
                       default=[],
                       help="design parameter of the controller, e.g. kp=5 or "
                            "tip_weight=1e5 or rate_hz=200 (repeatable; names and defaults: "
                            "viscobeam_ros.control.design.PDDesign / LQGDesign, docs/control.md)")


def design_values(args: argparse.Namespace) -> dict:
    """``{name: value}`` of the ``--design`` items (names are checked by the design).

    Raises
    ------
    CliError
        For an item that is not ``NAME=VALUE``.
    """
    values = {}
    for item in args.design:
        try:
            values.update(parse_overrides([item]))
        except ParameterError as exc:
            raise CliError(f"argument --design: {exc}") from None
    return values


def add_target_option(group, required: bool) -> None:
    """Add ``--target ANGLE``, the hub-angle reference of a closed-loop manoeuvre."""
    group.add_argument("--target", metavar="ANGLE", type=angle_type, required=required,
                       help="hub-angle reference from t = 0, rad (the arm starts at rest at 0)")


def add_window_options(group) -> None:
    """Add ``--residual-from T0`` and ``--band FRACTION`` (see :func:`residual_window`)."""
    group.add_argument("--residual-from", metavar="T0", type=number(0.0, MAX_DURATION, "s"),
                       help="start of the residual-vibration window, s (default: half the "
                            "duration)")
    group.add_argument("--band", metavar="FRACTION",
                       type=number(0.0, 1.0, low_open=True, high_open=True),
                       default=DEFAULT_SETTLING_BAND,
                       help="settling band, fraction of the step, in (0, 1) (default "
                            "%(default)g)")


def residual_window(args: argparse.Namespace) -> float:
    """Start of the residual-vibration window (s), ``--residual-from`` or half of
    ``--duration``, checked to lie within the run; a ``--target`` of 0 rad is refused.

    Raises
    ------
    CliError
        For a window outside ``[0, duration)`` or a zero step.
    """
    if getattr(args, "target", None) == 0.0:
        raise CliError("argument --target: must differ from the initial hub angle 0 rad")
    residual_from = args.duration / 2 if args.residual_from is None else args.residual_from
    if not 0.0 <= residual_from < args.duration:
        raise CliError(f"argument --residual-from: {residual_from:g} s is not within the run "
                       f"[0, {args.duration:g}) s")
    return residual_from


def finite_result(columns: dict) -> None:
    """Refuse a run whose recorded columns hold a value that is not finite (never written).

    Raises
    ------
    CliError
        With :data:`EXIT_FAILURE`, naming the first column and time.
    """
    t = columns.get("t")
    for name, values in columns.items():
        bad = np.flatnonzero(~np.isfinite(np.asarray(values, dtype=float)))
        if bad.size:
            when = f" at t = {fmt(float(t[bad[0]]))} s" if t is not None else ""
            raise CliError(f"the run produced a non-finite {name}{when}; nothing written "
                           f"(the model or the step is out of its range)",
                           status=EXIT_FAILURE)


def output_path(path: Path | None, suffixes: Sequence[str],
                option: str = "--output") -> Path | None:
    """Check an output path before the work starts (suffix, existing directory, not a
    directory, FIFO or device itself: outputs are regular files, replaced atomically)."""
    if path is None:
        return None
    if path.suffix not in suffixes:  # exact: np.savez would append ".npz" to ".NPZ"
        raise CliError(f"argument {option}: unknown suffix {path.suffix or '(none)'!r} of "
                       f"{path}; use one of {', '.join(suffixes)}")
    parent = path.parent
    if not parent.is_dir():
        raise CliError(f"argument {option}: cannot write {path}: directory {parent} "
                       f"does not exist")
    if path.is_dir():
        raise CliError(f"argument {option}: cannot write {path}: it is a directory")
    if path.exists() and not path.is_file():
        raise CliError(f"argument {option}: cannot write {path}: it is not a regular file")
    return path


def output_directory(path: Path, option: str) -> Path:
    """A directory to write into, created if missing (``option`` names it in errors).

    Raises
    ------
    CliError
        If ``path`` exists and is not a directory, or cannot be created.
    """
    if path.exists() and not path.is_dir():
        raise CliError(f"argument {option}: {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CliError(f"argument {option}: cannot create {path}: "
                       f"{exc.strerror or exc}") from None
    return path


def print_rows(rows: Sequence[tuple[str, str]]) -> None:
    """Print ``name: text`` lines with the texts aligned (a command's summary)."""
    width = max(len(name) for name, _ in rows)
    for name, text in rows:
        print(f"{name + ':':<{width + 1}}  {text}")


def write_error(path: Path, exc: OSError) -> CliError:
    return CliError(f"argument --output: cannot write {path}: {exc.strerror or exc}")


def warn(args: argparse.Namespace, message: str) -> None:
    print(f"{args._parser.prog}: warning: {message}", file=sys.stderr)


def fmt(value: float) -> str:
    return f"{value:.6g}"


@contextmanager
def progress(label: str, unit: str = "step") -> Iterator[Callable[[int, int], None]]:
    """A ``progress(done, total)`` callback drawing a bar on stderr, if stderr is a terminal.

    ``tqdm`` decides: nothing is drawn to a pipe or a file, nor for a run finished within
    :data:`PROGRESS_DELAY`; the bar (done / total, rate and ETA in ``unit``) is removed when
    the block ends.
    """
    bar: tqdm | None = None

    def report(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=label, unit=unit, unit_scale=True, leave=False,
                       delay=PROGRESS_DELAY, mininterval=PROGRESS_INTERVAL, disable=None,
                       file=sys.stderr, dynamic_ncols=True)
        bar.update(done - bar.n)

    try:
        yield report
    finally:
        if bar is not None:
            bar.close()
