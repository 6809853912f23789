"""The ``viscobeam`` command: the table of subcommands, their parsers and the entry point.

Each subcommand lives in a module of its own and exposes a
:class:`~viscobeam_ros.cli.base.Command`; :data:`COMMANDS` names them in ``--help`` order
without importing them, and a command line imports only the module of the command it names
(``viscobeam --help`` none: start-up, docs/benchmarks.md).  Errors are one line on stderr
with exit status 2 (bad input) or 1 (a failed run; an unexpected error too, its traceback
only with ``VISCOBEAM_DEBUG=1``); usage: ``viscobeam --help`` and README.md.
"""

from __future__ import annotations

import os
import sys
import traceback
from dataclasses import dataclass
from importlib import import_module
from typing import Sequence

from ..errors import InvalidInputError
from ..io.files import error_text
from .base import (DEBUG_VARIABLE, EXIT_FAILURE, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, PROG,
                   CliError, Command, Parser)


@dataclass(frozen=True)
class CommandEntry:
    """A subcommand as ``viscobeam --help`` lists it, before its module is imported.

    Attributes
    ----------
    name : str
        Subcommand word; the loaded :class:`~viscobeam_ros.cli.base.Command` has the same.
    help : str
        Its line of ``viscobeam --help``.
    module : str or None
        The module of :mod:`viscobeam_ros.cli` that defines it (``None``: this one).
    attribute : str
        The module's name of the :class:`~viscobeam_ros.cli.base.Command`.
    """

    name: str
    help: str
    module: str | None
    attribute: str = "COMMAND"


#: Subcommands, in ``--help`` order.
COMMANDS: tuple[CommandEntry, ...] = (
    CommandEntry("simulate", "run the model for a given input; summary and optional CSV",
                 "simulate"),
    CommandEntry("statespace", "linearise the model and write A, B, C, D (and Ad, Bd)",
                 "statespace"),
    CommandEntry("reproduce", "regenerate the paper's figures (PNG + CSV each)", "reproduce",
                 "REPRODUCE_COMMAND"),
    CommandEntry("validate", "compare the model with published and closed-form results",
                 "reproduce", "VALIDATE_COMMAND"),
    CommandEntry("discrepancies", "measure where the paper's printed model is wrong",
                 "reproduce", "DISCREPANCIES_COMMAND"),
    CommandEntry("control", "close a PD or LQG controller around the model; manoeuvre "
                 "metrics", "control"),
    CommandEntry("sweep", "parameter sweeps and Monte Carlo studies (Dask, in-process or a "
                 "cluster)", "sweep"),
    CommandEntry("plot", "plot a recorded run (bag, .mcap or CSV) to a PNG", "runs",
                 "PLOT_COMMAND"),
    CommandEntry("export", "write a recorded bag as one CSV table", "runs", "EXPORT_COMMAND"),
    CommandEntry("play", "replay a bag onto the ROS graph (timing, QoS, optional /clock)",
                 "play"),
    CommandEntry("bag-recover", "rebuild a bag's metadata and MCAP summaries after a crash "
                 "(reindex)", "bag_recover"),
    CommandEntry("demo", "simulator + LQG controller + recorder on ROS: a hub manoeuvre, its "
                 "bag, plot and summary", "demo"),
    CommandEntry("frf", "frequency response of a recorded run (H1, coherence) and its modes",
                 "frf"),
    CommandEntry("view", "the arm live in a browser (ROS graph), or a recording played back",
                 "view"),
    CommandEntry("warm-up", "compile the kernels of the commands' runs into numba's cache "
                 "(once per install)", None, "WARM_UP_COMMAND"),
    CommandEntry("shaper", "input shaper (ZV, ZVD, EI, 2-hump EI) of the model's modes: "
                 "impulses, insensitivity, sensitivity plot", "shaper"),
    CommandEntry("identify", "fit model keys to a recorded run (grey-box output error); the "
                 "fitted config and report", "identify"),
)

#: The short runs of ``viscobeam warm-up``: between them every kernel a default
#: ``simulate`` (any drive, with a CSV), ``control``, ``sweep`` and the simulator node use
#: (its step is ``control``'s; test/cli/test_startup.py checks that they add none).
#: ``{dir}`` is a temporary directory.
WARM_UP_LINES = (
    ("simulate", "--torque-pulse", "0.55,2", "--duration", "0.002", "--output",
     "{dir}/simulate.csv"),
    ("simulate", "--hub-angle-profile", "spinup:6,15", "--duration", "0.002"),
    ("control", "--controller", "lqg", "--target", "0.5", "--duration", "0.002"),
    ("sweep", "--vary", "beam.viscosity=1e5,2e5", "--torque-pulse", "0.55,2", "--duration",
     "0.002", "--workers", "0", "--output", "{dir}/sweep.csv"),
)


def load_command(entry: CommandEntry) -> Command:
    """Import ``entry``'s module and return its :class:`~viscobeam_ros.cli.base.Command`."""
    if entry.module is None:
        return globals()[entry.attribute]
    return getattr(import_module(f".{entry.module}", __package__), entry.attribute)


def _version() -> str:
    from .. import __version__
    return __version__


def build_parser(command: str | None = None) -> Parser:
    """The top-level parser with one subparser per entry of :data:`COMMANDS`.

    Parameters
    ----------
    command : str, optional
        The subcommand a command line names: only its module is imported and only its
        subparser gets its options (a line that names one needs no other).  ``None``
        (``--help``, an unknown or missing command) lists every subcommand by its
        :attr:`CommandEntry.help` and imports none.
    """
    parser = Parser(prog=PROG, description="Offline tools for the viscoelastic flexible "
                    "manipulator model (SI units throughout).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(title="commands", dest="command", metavar="COMMAND",
                                required=True)
    for entry in COMMANDS:
        if command is None:
            sub.add_parser(entry.name, help=entry.help)
        elif entry.name == command:
            cmd = load_command(entry)
            p = sub.add_parser(cmd.name, help=entry.help, description=cmd.description)
            cmd.add_arguments(p)
            p.set_defaults(_command=cmd, _parser=p)
    return parser


def _named_command(argv: Sequence[str] | None) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option), if any."""
    words = sys.argv[1:] if argv is None else argv
    names = {entry.name for entry in COMMANDS}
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
    prog = PROG
    try:
        parser = build_parser(_named_command(argv))
        try:
            args, extras = parser.parse_known_args(argv)
        except SystemExit as exc:  # --help, --version
            return exc.code if isinstance(exc.code, int) else EXIT_OK
        prog = args._parser.prog
        if extras:
            args._parser.error(f"unrecognized arguments: {' '.join(extras)}")
        # numpy's floating-point warnings would be lines of noise around the one-line
        # error: the commands check their results for finiteness themselves (numpy is
        # imported here, once a command that uses it is known: its module has loaded it)
        import numpy as np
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
    except Exception as exc:  # noqa: BLE001 - the entry-point guard: nobody sees a traceback
        if isinstance(exc, InvalidInputError):  # the package's bad-input errors (errors.py)
            print(f"{prog}: error: {error_text(exc)}", file=sys.stderr)
            return EXIT_USAGE
        return unexpected_error(prog, exc)


def run_warm_up(args) -> int:
    """``viscobeam warm-up``: run :data:`WARM_UP_LINES` in this process, one line each.

    numba compiles a kernel the first time a process calls it and writes it to its cache
    (``cache=True``: ``__pycache__`` beside the kernels' modules if writable, else the user's
    cache directory, or ``NUMBA_CACHE_DIR``); every later process of the install that finds
    it there loads it instead.  Run once after installing, the first real run is then as
    quick as any later one (costs: docs/benchmarks.md, "What a user waits for").

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK`, or the status of the first line that failed
        (its own one-line error printed).
    """
    import contextlib
    import io
    import tempfile
    import time
    with tempfile.TemporaryDirectory(prefix="viscobeam-warm-up-") as tmp:
        begin = time.perf_counter()
        for line in WARM_UP_LINES:
            words = [word.format(dir=tmp) for word in line]
            start = time.perf_counter()
            with contextlib.redirect_stdout(io.StringIO()):
                status = main(words)
            if status != EXIT_OK:
                return status
            print(f"{' '.join(line[:2]):<30}  {time.perf_counter() - start:6.2f} s")
        print(f"{'all':<30}  {time.perf_counter() - begin:6.2f} s (compiled, or loaded "
              f"from numba's cache where it had them)")
    return EXIT_OK


WARM_UP_COMMAND = Command(
    "warm-up",
    description="Compile the kernels that the default runs of simulate (every drive, with a "
                "CSV), control, sweep and the simulator node use, by running each for two "
                "steps, into numba's cache, from which every later process of this install "
                "loads them (a minute of compiling once, instead of 5-15 s in each "
                "command's first run; other configurations compile at their first use).",
    add_arguments=lambda parser: None, run=run_warm_up)


def debugging() -> bool:
    """``True`` if ``VISCOBEAM_DEBUG`` asks for tracebacks (set and not ``0``/empty)."""
    return os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")


def unexpected_error(prog: str, exc: BaseException) -> int:
    """Report an exception nobody expected: one line (and the traceback when debugging).

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_FAILURE`.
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
