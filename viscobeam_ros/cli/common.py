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

from ..io.config import load_config, parse_overrides
from ..model.parameters import ArmParameters, ParameterError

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
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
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


def write_error(path: Path, exc: OSError) -> CliError:
    return CliError(f"argument --output: cannot write {path}: {exc.strerror or exc}")


def warn(args: argparse.Namespace, message: str) -> None:
    print(f"{args._parser.prog}: warning: {message}", file=sys.stderr)


def fmt(value: float) -> str:
    return f"{value:.6g}"


@contextmanager
def progress(label: str) -> Iterator[Callable[[int, int], None]]:
    """A ``progress(done, total)`` callback drawing a bar on stderr, if stderr is a terminal.

    ``tqdm`` decides: nothing is drawn to a pipe or a file, nor for a run finished within
    :data:`PROGRESS_DELAY`; the bar is removed when the block ends.
    """
    bar: tqdm | None = None

    def report(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=label, unit="step", unit_scale=True, leave=False,
                       delay=PROGRESS_DELAY, mininterval=PROGRESS_INTERVAL, disable=None,
                       file=sys.stderr, dynamic_ncols=True)
        bar.update(done - bar.n)

    try:
        yield report
    finally:
        if bar is not None:
            bar.close()
