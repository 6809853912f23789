"""``viscobeam bag-recover BAG``: make a bag readable again after a crash, a kill or a full disk.

The role of ``ros2 bag reindex``: :func:`viscobeam_ros.io.rosbag2.recovery.recover` rebuilds
``metadata.yaml`` and the MCAP summaries from whatever the files hold and reports, per file,
the messages kept, their time range, the damage found and what was done.  docs/recording.md.
"""

from __future__ import annotations

import argparse
import sqlite3
from pathlib import Path

from ..io.rosbag2.recovery import DAMAGED_SUFFIX, RecoveryError, recover
from .base import CliError, Command, EXIT_FAILURE, EXIT_OK


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", metavar="BAG", type=Path,
                        help="bag directory, or one .mcap or .db3 file")
    parser.add_argument("--discard-damaged", action="store_true",
                        help=f"delete a damaged original once its readable messages are "
                             f"copied (default: keep it as <name>{DAMAGED_SUFFIX}, which "
                             f"readers ignore)")


def run_bag_recover(args: argparse.Namespace) -> int:
    """``viscobeam bag-recover``: recover ``BAG`` and print the report.

    Returns
    -------
    int
        :data:`~viscobeam_ros.cli.base.EXIT_OK`.

    Raises
    ------
    CliError
        For a path that is no bag or storage file (status 2), or a file that cannot be read
        or written, e.g. on a disk still full (status 1; the bag is left as it was).
    """
    try:
        report = recover(args.bag, keep_damaged=not args.discard_damaged)
    except RecoveryError as exc:
        raise CliError(f"argument BAG: {exc}") from None
    except (OSError, sqlite3.Error) as exc:
        reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        raise CliError(f"cannot recover {args.bag}: {reason}{where}; the bag is left as it "
                       f"was", status=EXIT_FAILURE) from None
    print(report.format())
    return EXIT_OK


COMMAND = Command(
    "bag-recover",
    add_arguments=_arguments,
    description="Make a rosbag2 bag readable again after a crash, a kill or a full disk, as "
                "'ros2 bag reindex' does: every intact message of every file is kept (MCAP "
                "chunks are checked by their CRCs: one that fails is reported lost with its "
                "message count, every other is kept; of a cut chunk, every complete "
                "record), MCAP files without summary (or damaged) are rewritten with one, "
                "sqlite3 files have a left-over journal applied (or their readable rows "
                "copied), and metadata.yaml is written from what the files hold.  Prints, "
                "per file, the messages kept, their time range, the damage found and what "
                "was done.  A file that is no bag is refused (exit 2), nothing changed.",
    run=run_bag_recover)
