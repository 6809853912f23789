"""Helpers shared by the CLI test modules."""

from viscobeam_ros.cli import main as cli
from viscobeam_ros.io.tables import read_table


def run(capsys, *argv):
    """``main(argv)`` in-process; returns ``(status, stdout, stderr)``."""
    status = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def read_csv(path):
    """Header (list of str) and float rows (``nan`` for empty cells) of a CSV of the CLI."""
    return read_table(path)


def read_columns(path):
    """``{column name: float array}`` of a CSV written by the CLI."""
    header, data = read_csv(path)
    return {name: data[:, k] for k, name in enumerate(header)}
