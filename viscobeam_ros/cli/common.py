"""What every ``viscobeam`` subcommand shares: errors, exit codes, options, parsers, progress.

A subcommand module defines its options and ``run(args) -> int`` and exposes them as a
:class:`Command`; :mod:`viscobeam_ros.cli.main` lists the commands.  Subcommands import this
module only, never each other or ``main``.  Conventions (one-line errors, exit codes):
docs/recording.md and ``viscobeam --help``.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, Sequence

from tqdm import tqdm

from ..control.closed_loop import DEFAULT_SETTLING_BAND
from ..io.config import load_config, parse_overrides
from ..io.tables import read_voltage_table
from ..model.parameters import ArmParameters, ParameterError
from ..sim.signals import InputError, SpinUpProfile, TorquePulse, VoltageSquare

#: Name of the console script (``setup.py``: ``viscobeam = viscobeam_ros.cli.main:main``).
PROG = "viscobeam"
#: Exit status of a successful run.
EXIT_OK = 0
#: Exit status of a run that failed after its input was accepted (e.g. diverged).
EXIT_FAILURE = 1
#: Exit status of a bad command line or bad input (argparse's own convention).
EXIT_USAGE = 2
#: Exit status after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130
#: Default step of ``simulate`` and of nothing else, s.
DEFAULT_DT = 1e-3


#: Runs expected to take at most this long (s, wall time) show no progress bar.
PROGRESS_DELAY = 1.0
#: Shortest interval between two redraws of the progress bar, s.
PROGRESS_INTERVAL = 0.1
#: A leading "-" followed by a digit or ".digit" is a (negative) number, not an option.
NEGATIVE_NUMBER = re.compile(r"^-\.?\d")


class CliError(Exception):
    """A problem to report as one line on stderr; ends the command with ``status``.

    Parameters
    ----------
    message : str
        What is wrong, naming the option, key or file.
    status : int, optional
        Exit status (default :data:`EXIT_USAGE`).
    prog : str, optional
        Command name to print in front (default: the running subcommand's).
    """

    def __init__(self, message: str, status: int = EXIT_USAGE, prog: str | None = None):
        super().__init__(" ".join(str(message).split()))
        self.status = status
        self.prog = prog


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and raise :class:`CliError` (status 2)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        _accept_negative_pairs(self)

    def error(self, message: str):
        """Raise :class:`CliError` instead of printing the usage and exiting."""
        raise CliError(f"{message} (see '{self.prog} --help')", prog=self.prog)


def _accept_negative_pairs(parser: argparse.ArgumentParser) -> None:
    """Let "-0.5,2" be an option's value (``--torque-pulse -0.5,2``), as "-0.5" already is.

    argparse has no public switch for this: it decides what looks like a negative number by
    its private ``_negative_number_matcher`` (CPython 3.10-3.13; ``setup.py`` pins
    ``python_requires`` to them).  Without it only ``--torque-pulse=-0.5,2`` works, which is
    what happens if a future argparse drops the attribute.
    """
    if hasattr(parser, "_negative_number_matcher"):
        parser._negative_number_matcher = NEGATIVE_NUMBER


@dataclass(frozen=True)
class Command:
    """One subcommand.

    Attributes
    ----------
    name : str
        Subcommand word (``viscobeam <name>``).
    help : str
        One line for ``viscobeam --help``.
    description : str
        Paragraph for ``viscobeam <name> --help``.
    add_arguments : callable
        ``add_arguments(parser)`` declares the options.
    run : callable
        ``run(args) -> int`` does the work and returns the exit status; it raises
        :class:`CliError` for bad input.
    """

    name: str
    help: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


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
    key, sep, _ = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. beam.viscosity=0), "
                                         f"got {text!r}")
    return text


def parse_finite(text: str, what: str = "value") -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{what} must be a finite number, got {text!r}")
    return value


def parse_positive(text: str, what: str = "value") -> float:
    value = parse_finite(text, what)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"{what} must be > 0, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """argparse type: a finite float."""
    return parse_finite(text)


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0."""
    return parse_positive(text)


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


def number_pair(first: str, second: str, example: str) -> Callable[[str], tuple[float, float]]:
    """argparse type for ``FIRST,SECOND``: a finite number and a positive one.

    Parameters
    ----------
    first, second : str
        Names of the two numbers for messages (``"AMP"``, ``"WIDTH"``).
    example : str
        A valid value shown when the form is wrong.
    """
    def parse(text: str) -> tuple[float, float]:
        parts = text.split(",")
        if len(parts) != 2 or not all(p.strip() for p in parts):
            raise argparse.ArgumentTypeError(
                f"expected {first},{second} (two numbers separated by a comma, e.g. "
                f"{example}), got {text!r}")
        return parse_finite(parts[0], first), parse_positive(parts[1], second)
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
                        type=number_pair("AMP", "WIDTH", "0.55,2"),
                        help="hub torque AMP (N m) for 0 <= t < WIDTH (s), then zero")
    inputs.add_argument("--voltage-square", metavar="AMP,HALF_PERIOD",
                        type=number_pair("AMP", "HALF_PERIOD", "6,0.5"),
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
    return SpinUpProfile(parse_finite(parts[0], "OMEGA"), parse_positive(parts[1], "T"))


def input_signal(args: argparse.Namespace):
    """The open-loop input selected by :func:`add_input_options` (drive: ``signal.drive``);
    ``None`` if none was given.

    Raises
    ------
    CliError
        If the ``--voltage-csv`` file cannot be read or is not a voltage table.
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
        return read_voltage_table(args.voltage_csv)
    except InputError as exc:
        message = str(exc)
        if str(args.voltage_csv) not in message:
            message = f"voltage file {args.voltage_csv}: {message}"
        raise CliError(f"argument --voltage-csv: {message}") from None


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
    group.add_argument("--target", metavar="ANGLE", type=finite_float, required=required,
                       help="hub-angle reference from t = 0, rad (the arm starts at rest at 0)")


def add_window_options(group) -> None:
    """Add ``--residual-from T0`` and ``--band FRACTION`` (see :func:`residual_window`)."""
    group.add_argument("--residual-from", metavar="T0", type=finite_float,
                       help="start of the residual-vibration window, s (default: half the "
                            "duration)")
    group.add_argument("--band", metavar="FRACTION", type=positive_float,
                       default=DEFAULT_SETTLING_BAND,
                       help="settling band, fraction of the step (default %(default)g)")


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


def output_path(path: Path | None, suffixes: Sequence[str]) -> Path | None:
    """Check an ``--output`` path before the work starts (suffix, existing directory)."""
    if path is None:
        return None
    if path.suffix not in suffixes:  # exact: np.savez would append ".npz" to ".NPZ"
        raise CliError(f"argument --output: unknown suffix {path.suffix or '(none)'!r} of "
                       f"{path}; use one of {', '.join(suffixes)}")
    parent = path.parent
    if not parent.is_dir():
        raise CliError(f"argument --output: cannot write {path}: directory {parent} "
                       f"does not exist")
    if path.is_dir():
        raise CliError(f"argument --output: cannot write {path}: it is a directory")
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
