"""The ``viscobeam`` command: the parser of every subcommand and the entry point.

Each subcommand lives in a module of its own and exposes a
:class:`~viscobeam_ros.cli.common.Command`; :data:`COMMANDS` lists them in ``--help`` order.
Errors are one line on stderr with exit status 2 (bad input) or 1 (a failed run); usage:
``viscobeam --help`` and README.md.
"""

from __future__ import annotations

import os
import sys
from typing import Sequence

from .. import __version__
from . import bag_recover, control, demo, reproduce, runs, simulate, statespace
from .common import EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, PROG, CliError, Command, Parser

#: Subcommands, in ``--help`` order.
COMMANDS: tuple[Command, ...] = (
    simulate.COMMAND, statespace.COMMAND, reproduce.REPRODUCE_COMMAND,
    reproduce.VALIDATE_COMMAND, reproduce.DISCREPANCIES_COMMAND, control.COMMAND,
    runs.PLOT_COMMAND, runs.EXPORT_COMMAND, bag_recover.COMMAND, demo.COMMAND)


def build_parser() -> Parser:
    """The top-level parser with one subparser per entry of :data:`COMMANDS`."""
    parser = Parser(prog=PROG, description="Offline tools for the viscoelastic flexible "
                    "manipulator model (SI units throughout).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND",
                                required=True)
    for cmd in COMMANDS:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description)
        cmd.add_arguments(p)
        p.set_defaults(_command=cmd, _parser=p)
    return parser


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
        as one line on stderr) or ``EXIT_INTERRUPTED``.
    """
    parser = build_parser()
    prog = PROG
    try:
        try:
            args, extras = parser.parse_known_args(argv)
        except SystemExit as exc:  # --help, --version
            return exc.code if isinstance(exc.code, int) else EXIT_OK
        prog = args._parser.prog
        if extras:
            args._parser.error(f"unrecognized arguments: {' '.join(extras)}")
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


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # not a real file (captured): nothing to do
        pass


if __name__ == "__main__":
    sys.exit(main())
