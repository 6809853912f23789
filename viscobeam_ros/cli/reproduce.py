"""``viscobeam reproduce``, ``validate`` and ``discrepancies``: the paper, regenerated and checked.

Options are parsed and results printed here; the studies are :mod:`viscobeam_ros.paper`, the
drawing :mod:`viscobeam_ros.viz.render`.  What each reproduces: docs/paper-notes.md and
docs/validation.md.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
import time
from pathlib import Path

from ..io.files import write_text_atomic
from ..io.tables import write_table
from ..paper.common import settings_for
from ..paper.discrepancies import DISCREPANCIES, discrepancy_rows
from ..paper.figures import FIGURES
from ..paper.validation import (VALIDATION_CASES, VALIDATION_HEADER, validation_markdown,
                                validation_rows)
from ..viz import render
from .base import CliError, Command, EXIT_FAILURE, EXIT_OK
from .outputs import output_directory, output_path

#: ``--figure`` values; ``all`` is every figure of :data:`viscobeam_ros.paper.figures.FIGURES`.
FIGURE_CHOICES = tuple(FIGURES) + ("all",)
#: Default output directory of ``reproduce``.
DEFAULT_OUTDIR = Path("figures")


def _quick_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="coarse grids and short sweeps (seconds; for tests, not for "
                             "the published numbers)")


def _print_summary(summary: dict, indent: str = "    ") -> None:
    width = max((len(key) for key in summary), default=0)
    for key, value in summary.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"{indent}{key + ':':<{width + 1}} {text}")


# -- reproduce -----------------------------------------------------------------------------
def _reproduce_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--figure", choices=FIGURE_CHOICES, action="append",
                        metavar="{" + ",".join(FIGURE_CHOICES) + "}",
                        help="figure to make (repeatable; default all): 3 pulse, 4 elastic "
                             "arm, 5 several η, 6 tip at 2 s against η, 7 DC motor alone, "
                             "coupled motor + beam (Section 7), spinup (Kane et al. 1987)")
    parser.add_argument("--outdir", metavar="DIR", type=Path, default=DEFAULT_OUTDIR,
                        help="directory for the PNG and CSV files (created if missing; "
                             "default %(default)s)")
    _quick_option(parser)


def selected_figures(choices: list[str] | None) -> list[str]:
    """Figure keys in :data:`~viscobeam_ros.FIGURES` order, without repeats."""
    if not choices or "all" in choices:
        return list(FIGURES)
    return [key for key in FIGURES if key in choices]


def run_reproduce(args: argparse.Namespace) -> int:
    """``viscobeam reproduce``: compute, draw and save the selected figures.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK`.

    Raises
    ------
    CliError
        If the output directory cannot be used or a file cannot be written (a full disk;
        status 2): the line names the file and the files written before it; a directory
        this command created and left empty is removed.
    """
    created = not args.outdir.exists()
    outdir = output_directory(args.outdir, "--outdir")
    settings = settings_for(args.quick)
    written: list[Path] = []
    for key in selected_figures(args.figure):
        start = time.perf_counter()
        data = FIGURES[key](settings)
        png, csv = outdir / f"{data.name}.png", outdir / f"{data.name}.csv"
        for path, write in ((png, lambda: render.render(data, png)),
                            (csv, lambda: write_table(csv, data.columns))):
            try:
                write()
            except OSError as exc:
                raise CliError(f"cannot write {path}: {exc.strerror or exc}; "
                               f"{_written(written, outdir, created)}") from None
            written.append(path)
        label = f"fig. {key}" if key.isdigit() else key
        print(f"{label}: {data.title}")
        rows = len(next(iter(data.columns.values())))
        print(f"    wrote {png} and {csv} ({rows} rows, {len(data.columns)} columns) "
              f"in {time.perf_counter() - start:.1f} s")
        _print_summary(data.summary)
        sys.stdout.flush()
    return EXIT_OK


def _written(written: list[Path], outdir: Path, created: bool) -> str:
    """What a failed ``reproduce`` leaves, in words; removes ``outdir`` if this command
    created it and nothing is in it."""
    if written:
        return f"wrote {', '.join(path.name for path in written)} in {outdir} before it"
    if created:
        try:
            outdir.rmdir()
        except OSError:  # not empty (another writer), or it cannot be removed: leave it
            pass
        else:
            return f"nothing written; removed the directory {outdir} it had created"
    return f"nothing written to {outdir}"


# -- validate ------------------------------------------------------------------------------
def _validate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--case", choices=tuple(VALIDATION_CASES), action="append",
                        metavar="CASE",
                        help="case group to run (repeatable; default all): "
                             + ", ".join(VALIDATION_CASES))
    parser.add_argument("--markdown", metavar="FILE", type=Path,
                        help="also write the table, the convergence tables and the "
                             "tolerance notes as Markdown (docs/validation.md)")
    _quick_option(parser)


def run_validate(args: argparse.Namespace) -> int:
    """``viscobeam validate``: print (and optionally write) the validation table.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK` if every row passes, else
        :data:`~viscobeam_ros.cli.base.EXIT_FAILURE`.
    """
    if args.markdown is not None:
        output_path(args.markdown, (".md", ".markdown"), "--markdown")
    settings = settings_for(args.quick)
    rows = validation_rows(settings, args.case)
    header = VALIDATION_HEADER
    cells = [row.cells() for row in rows]
    keep = [k for k in range(len(header)) if header[k] != "source"]
    widths = [max(len(header[k]), *(len(c[k]) for c in cells)) for k in keep]
    print("  ".join(f"{header[k]:<{w}}" for k, w in zip(keep, widths)).rstrip())
    for c in cells:
        print("  ".join(f"{c[k]:<{w}}" for k, w in zip(keep, widths)).rstrip())
    failed = [row for row in rows if not row.passed]
    print(f"{len(rows) - len(failed)} of {len(rows)} rows within tolerance"
          + (" (quick settings)" if args.quick else ""))
    if args.markdown is not None:
        text = validation_markdown(rows, settings, convergence=not args.case
                                   or "clamped" in args.case)
        try:
            write_text_atomic(args.markdown, text)
        except OSError as exc:
            raise CliError(f"argument --markdown: cannot write {args.markdown}: "
                           f"{exc.strerror or exc}") from None
        print(f"wrote {args.markdown}")
    return EXIT_FAILURE if failed else EXIT_OK


# -- discrepancies -------------------------------------------------------------------------
def _discrepancies_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--item", choices=tuple(DISCREPANCIES), action="append",
                        metavar="ITEM",
                        help="discrepancy to measure (repeatable; default all): "
                             + ", ".join(DISCREPANCIES))
    _quick_option(parser)


def run_discrepancies(args: argparse.Namespace) -> int:
    """``viscobeam discrepancies``: print one block per discrepancy.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK`.
    """
    for row in discrepancy_rows(settings_for(args.quick), args.item):
        print(f"{row.item}")
        print(textwrap.fill(f"paper: {row.paper}", width=96, initial_indent="    ",
                            subsequent_indent="      "))
        print(textwrap.fill(f"measured: {row.measured}", width=96, initial_indent="    ",
                            subsequent_indent="      "))
        print(f"    see: {row.source}")
    return EXIT_OK


REPRODUCE_COMMAND = Command(
    "reproduce",
    add_arguments=_reproduce_arguments,
    description="Regenerate Figs. 3-7 of Esfandiar & Daneshmand (2013), the coupled "
                "motor + beam response of Section 7 and the Kane-Ryan-Banerjee spin-up "
                "from the model: one PNG and one CSV per figure in --outdir, with the "
                "paper's runnable model (stencil paper, no stiffening) overlaid on the "
                "consistent default where it matters.  Prints the files and the "
                "headline numbers of each figure.",
    run=run_reproduce)


VALIDATE_COMMAND = Command(
    "validate",
    add_arguments=_validate_arguments,
    description="Run the validation cases (clamped and free-hub frequencies and their "
                "convergence in n for both root stencils, rotating-cantilever "
                "frequencies, the Kane-Ryan-Banerjee spin-up, energy conservation, the "
                "power balance, the DC motor against its closed form) and print "
                "reference, source, computed value, error and tolerance per row.  "
                "Exit status 1 if a row is outside its tolerance.",
    run=run_validate)


DISCREPANCIES_COMMAND = Command(
    "discrepancies",
    add_arguments=_discrepancies_arguments,
    description="Measure each discrepancy between the paper's printed model and the "
                "consistent model (docs/paper-notes.md): Table 1, the printed mass and "
                "stiffness matrices, the root stencil, the 'virtual damper', the η = 35 "
                "limit, the averaged motor coupling and the missing stiffening.",
    run=run_discrepancies)
