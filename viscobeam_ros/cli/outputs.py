"""What the ``viscobeam`` subcommands share for their outputs: output paths checked before the
work starts, one-line write errors, warnings, summaries and the progress bar.  Conventions
(one-line errors, exit codes): docs/recording.md and ``viscobeam --help``.
"""

from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
from tqdm import tqdm

from .base import EXIT_FAILURE, CliError


#: Runs expected to take at most this long (s, wall time) show no progress bar.
PROGRESS_DELAY = 1.0
#: Shortest interval between two redraws of the progress bar, s.
PROGRESS_INTERVAL = 0.1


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
