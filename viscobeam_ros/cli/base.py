"""What ``viscobeam`` needs before it knows its subcommand: exit codes, errors, the parser.

:mod:`viscobeam_ros.cli.main` builds the top-level parser from this module alone, so
``viscobeam --help`` imports none of the libraries of the subcommands (numpy, numba, scipy,
matplotlib, Dask, rclpy); the subcommands share it with :mod:`.options`, :mod:`.inputs`
and :mod:`.outputs`.  Conventions (one-line errors, exit codes): docs/recording.md.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from typing import Callable

from ..errors import ViscobeamError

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
#: Environment variable that makes an unexpected error print its traceback (``=1``).
DEBUG_VARIABLE = "VISCOBEAM_DEBUG"

#: A leading "-" followed by a digit or ".digit" is a (negative) number, not an option.
NEGATIVE_NUMBER = re.compile(r"^-\.?\d")


class CliError(ViscobeamError):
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
        Subcommand word (``viscobeam <name>``; its one line of ``viscobeam --help`` is in
        :data:`viscobeam_ros.cli.main.COMMANDS`, which lists the commands without importing
        them).
    description : str
        Paragraph for ``viscobeam <name> --help``.
    add_arguments : callable
        ``add_arguments(parser)`` declares the options.
    run : callable
        ``run(args) -> int`` does the work and returns the exit status; it raises
        :class:`CliError` for bad input.
    """

    name: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
