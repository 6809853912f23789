"""Helpers shared by the CLI test modules."""

import errno
import os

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


def assert_usage_error(status, out, err, *needles):
    """Exit 2, nothing on stdout, one ``viscobeam <cmd>: error:`` line naming ``needles``."""
    assert status == 2, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("viscobeam") and ": error: " in lines[0], err
    for needle in needles:
        assert needle in lines[0], f"{needle!r} not in {lines[0]!r}"


class DiskFull:
    """``open`` of files whose disk fills during their ``fill``-th write (counted over every
    file opened through it): that write stores the first ``part`` bytes (a short write, as
    the kernel's at a full disk), each later one raises ENOSPC.  Patch it in as a module's
    ``open`` (``monkeypatch.setattr(module, "open", DiskFull(3, 40).open, raising=False)``)."""

    def __init__(self, fill, part):
        self.fill, self.part, self.calls = fill, part, 0

    def open(self, *args, **kwargs):
        fh = open(*args, **kwargs)
        write = fh.write

        def limited(data):
            self.calls += 1
            if self.calls == self.fill:
                return write(bytes(data[:self.part]))
            if self.calls > self.fill:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return write(data)
        fh.write = limited
        return fh
