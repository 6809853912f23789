"""``viscobeam plot`` and ``viscobeam export``: a recorded run as a figure or one CSV table.

Reading: :func:`viscobeam_ros.io.runs.read_run` (bag, MCAP, CSV); drawing:
:func:`viscobeam_ros.viz.runs.plot_run`; columns and time axis: docs/recording.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import BagError
from ..io.runs import read_run
from ..io.tables import RunLogError, RunTable
from ..viz.runs import default_plot_path, plot_run, run_caption, undrawn_notes
from .base import CliError, Command, EXIT_OK
from .outputs import output_path, write_error


def _plot_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", metavar="PATH", type=Path,
                        help="bag directory, .mcap file, or CSV of 'viscobeam simulate' / "
                             "'viscobeam export'")
    parser.add_argument("--output", metavar="FILE.png", type=Path,
                        help="PNG to write (default: PATH with the suffix .png)")
    parser.add_argument("--title", metavar="TEXT", type=title_text,
                        help="figure title, plain text (default: the file name)")


#: Longest ``--title``, characters.
MAX_TITLE = 200


def title_text(text: str) -> str:
    """argparse type of ``--title``: one line of at most :data:`MAX_TITLE` printable
    characters (drawn as plain text: ``$`` is a dollar sign)."""
    if len(text) > MAX_TITLE:
        raise argparse.ArgumentTypeError(f"a title of {len(text)} characters; at most "
                                         f"{MAX_TITLE}")
    if not text.isprintable():
        raise argparse.ArgumentTypeError("a title must be one line of printable characters")
    return text


def read_input(path: Path) -> RunTable:
    """The run at ``path``; an unreadable one is a one-line :class:`CliError`."""
    try:
        return read_run(path)
    except (RunLogError, BagError) as exc:
        raise CliError(f"argument PATH: {exc}") from None


def run_plot(args: argparse.Namespace) -> int:
    """``viscobeam plot``: read ``PATH``, write the PNG, print where it is.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK`.

    Raises
    ------
    CliError
        For an unreadable input or an unwritable output (status 2).
    """
    output = output_path(args.output or default_plot_path(args.path), (".png",))
    run = read_input(args.path)
    try:
        written = plot_run(run, output, args.title or run.source.name, run_caption(run))
    except OSError as exc:
        raise write_error(output, exc) from None
    for note in run.notes + tuple(undrawn_notes(run)):
        print(f"{args._parser.prog}: note: {note}", file=sys.stderr)
    print(f"wrote {written} ({len(run)} samples, t = {run.t[0]:.6g} .. {run.t[-1]:.6g} s)")
    return EXIT_OK


def _export_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", metavar="BAG", type=Path,
                        help="bag directory or .mcap file (a CSV is accepted too)")
    parser.add_argument("--output", metavar="FILE.csv", type=Path, required=True,
                        help="CSV to write: header line, one row per joint_states sample")


def run_export(args: argparse.Namespace) -> int:
    """``viscobeam export``: read ``BAG``, write the CSV.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK`.

    Raises
    ------
    CliError
        For an unreadable input or an unwritable output (status 2).
    """
    output = output_path(args.output, (".csv",))
    run = read_input(args.path)
    try:
        run.write_csv(output)
    except OSError as exc:
        raise write_error(output, exc) from None
    for note in run.notes:
        print(f"{args._parser.prog}: note: {note}", file=sys.stderr)
    print(f"wrote {output} ({len(run)} rows, columns {', '.join(run.columns)})")
    return EXIT_OK


PLOT_COMMAND = Command(
    "plot",
    add_arguments=_plot_arguments,
    description="Draw hub angle, hub rate, tip deflection, motor voltage and current "
                "against time from a rosbag2 bag directory (recorder node, ros2 bag "
                "record), a single .mcap file, or a CSV of 'viscobeam simulate' or "
                "'viscobeam export'.",
    run=run_plot)


EXPORT_COMMAND = Command(
    "export",
    add_arguments=_export_arguments,
    description="Write the run in a bag (or .mcap file) as a CSV with the columns t, "
                "theta, omega, tip_deflection, voltage, current (SI units; plus "
                "reference if the bag has a controller reference); one row per "
                "joint_states message, empty cells where a value is unknown.  The "
                "file reads back with 'viscobeam plot'.",
    run=run_export)
