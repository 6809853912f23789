"""The ``viscobeam`` command: the parser of every subcommand and the entry point.

Each subcommand lives in a module of its own and exposes a
:class:`~viscobeam_ros.cli.common.Command`; :data:`COMMANDS` lists them in ``--help`` order.
Errors are one line on stderr with exit status 2 (bad input) or 1 (a failed run; an
unexpected error too, its traceback only with ``VISCOBEAM_DEBUG=1``); usage:
``viscobeam --help`` and README.md.
"""

from __future__ import annotations

import os
import sys
import traceback
from typing import Sequence

import numpy as np

from .. import __version__
from ..io.files import InputFileError, error_text
from ..io.tables import RunLogError
from ..model.parameters import ParameterError
from ..sim.signals import InputError
from . import bag_recover, control, demo, play, reproduce, runs, simulate, statespace, sweep
from .common import (DEBUG_VARIABLE, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, PROG,
                     CliError, Command, Parser)

#: Errors of the package that always mean bad input (the message names it): exit status 2
#: even where a subcommand did not translate them into a CliError.
INPUT_ERRORS = (ParameterError, InputError, InputFileError, RunLogError)

#: Subcommands, in ``--help`` order.
COMMANDS: tuple[Command, ...] = (
    simulate.COMMAND, statespace.COMMAND, reproduce.REPRODUCE_COMMAND,
    reproduce.VALIDATE_COMMAND, reproduce.DISCREPANCIES_COMMAND, control.COMMAND,
    sweep.COMMAND, runs.PLOT_COMMAND, runs.EXPORT_COMMAND, play.COMMAND, bag_recover.COMMAND,
    demo.COMMAND)


def build_parser(command: str | None = None) -> Parser:
    """The top-level parser with one subparser per entry of :data:`COMMANDS`.

    Parameters
    ----------
    command : str, optional
        The subcommand a command line names: only its subparser is built (a line that
        names one needs no other).  argparse's set-up is most of a short run's time (a few
        ms for all of them, mostly its translation look-ups); ``None`` builds every
        subcommand (``--help``, an unknown or missing command).
    """
    parser = Parser(prog=PROG, description="Offline tools for the viscoelastic flexible "
                    "manipulator model (SI units throughout).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND",
                                required=True)
    for cmd in COMMANDS:
        if command is not None and cmd.name != command:
            continue
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description)
        cmd.add_arguments(p)
        p.set_defaults(_command=cmd, _parser=p)
    return parser


def _named_command(argv: Sequence[str] | None) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option), if any."""
    words = sys.argv[1:] if argv is None else argv
    names = {cmd.name for cmd in COMMANDS}
    for word in words:
        if not word.startswith("-"):
            return word if word in names else None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``viscobeam`` with ``argv`` (default ``sys.argv[1:]``); return the exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        Command-line words after the program name.

    Returns
    -------
    int
        ``EXIT_OK``, ``EXIT_FAILURE``, ``EXIT_USAGE`` (bad command line or input, reported
        as one line on stderr) or ``EXIT_INTERRUPTED``.  Nothing raises: an unexpected
        exception is one line on stderr and ``EXIT_FAILURE`` (with its traceback before it
        if the environment sets ``VISCOBEAM_DEBUG=1``).
    """
    parser = build_parser(_named_command(argv))
    prog = PROG
    try:
        try:
            args, extras = parser.parse_known_args(argv)
        except SystemExit as exc:  # --help, --version
            return exc.code if isinstance(exc.code, int) else EXIT_OK
        prog = args._parser.prog
        if extras:
            args._parser.error(f"unrecognized arguments: {' '.join(extras)}")
        # numpy's floating-point warnings would be lines of noise around the one-line
        # error: the commands check their results for finiteness themselves
        with np.errstate(all="ignore"):
            return args._command.run(args)
    except CliError as exc:
        print(f"{exc.prog or prog}: error: {exc}", file=sys.stderr)
        return exc.status
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # stdout closed early (``viscobeam ... | head``)
        _silence_stdout()
        return EXIT_FAILURE
    except INPUT_ERRORS as exc:
        print(f"{prog}: error: {error_text(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:  # noqa: BLE001 - the entry-point guard: nobody sees a traceback
        return unexpected_error(prog, exc)


def debugging() -> bool:
    """``True`` if ``VISCOBEAM_DEBUG`` asks for tracebacks (set and not ``0``/empty)."""
    return os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")


def unexpected_error(prog: str, exc: BaseException) -> int:
    """Report an exception nobody expected: one line (and the traceback when debugging).

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.common.EXIT_FAILURE`.
    """
    if debugging():
        traceback.print_exception(exc, file=sys.stderr)
    hint = "" if debugging() else f" (run with {DEBUG_VARIABLE}=1 for the traceback)"
    print(f"{prog}: error: unexpected {type(exc).__name__}: {error_text(exc)}{hint}",
          file=sys.stderr)
    return EXIT_FAILURE


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # not a real file (captured): nothing to do
        pass


if __name__ == "__main__":
    sys.exit(main())
