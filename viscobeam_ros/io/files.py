"""Opening the files the package reads and writing the files it produces, safely.

Reading (:func:`open_input`, :func:`read_input_text`, :func:`check_input`): regular files
only (a FIFO, a device or a directory is refused at once, never read or waited on), at
most a size limit per kind of file, UTF-8 decode errors named with their byte offset.
Writing (:func:`atomic_output`, :func:`write_text_atomic`): to a temporary name in the
destination's directory, renamed over the destination only once complete, so a full disk or
a crash never leaves a truncated or empty file.  Every message names the file.  The limits
and why: docs/recording.md, section "Files".
"""

from __future__ import annotations

import codecs
import os
import stat
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any, Iterator

from ..errors import InputFileError as InputFileError  # noqa: F401 - re-exported

_MIB = 1024 ** 2
_GIB = 1024 ** 3
#: Largest model config or ROS params file read, bytes.  The package's own are 5-14 kB
#: (config/params.yaml: 13.4 kB with the sensor and actuator keys); the pure-Python YAML
#: parser needs up to ~15 s per MB of dense YAML on a busy machine, so 512 kB (38 times the
#: largest) parses within seconds.
MAX_CONFIG_BYTES = 512 * 1024
#: Largest ``metadata.yaml`` of a bag read, bytes (~300 bytes per split file: a bag of
#: 3,000 files; the recorder's own are a few kB).
MAX_METADATA_BYTES = _MIB
#: Largest CSV read (a run table, a voltage table), bytes.  ``simulate`` keeps a run within
#: 2 GiB of float64 (its CSV: ~1 GB); ``export`` of the largest bag below gives ~2 GB; a
#: table is read into float64 columns (~0.4 bytes of memory per byte of text).
MAX_TABLE_BYTES = 4 * _GIB
#: Largest voltage table read (``simulate --voltage-csv``), bytes: ~3 million breakpoints;
#: the input signal lists its switch times as Python floats (~100 bytes each).
MAX_VOLTAGE_TABLE_BYTES = 64 * _MIB
#: Largest recording read by ``plot`` / ``export`` (all storage files of a bag), bytes: the
#: recorder writes ~1 GB per hour at 1 kHz; reading keeps ~80 bytes per sample in memory.
MAX_BAG_BYTES = 16 * _GIB
#: Largest state-space file read (``.npz``, ``.mat``, ``.json``), bytes: the largest model
#: (beam.segments at its maximum) is ~0.6 GB of float64 matrices, its JSON ~2.5x that.
MAX_MODEL_FILE_BYTES = 2 * _GIB
#: Prefix of the temporary files of :func:`atomic_output` (hidden, beside the destination).
TEMP_PREFIX = ".viscobeam-tmp-"

#: What a non-regular file is, by its stat mode.
_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def error_text(exc: BaseException, limit: int = 300) -> str:
    """The message of ``exc`` on one line of at most ``limit`` characters (its type's name
    if it has none): for the one-line errors of commands and nodes."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _size_text(size: int) -> str:
    if size >= _GIB:
        return f"{size / _GIB:.3g} GiB"
    if size >= _MIB:
        return f"{size / _MIB:.3g} MiB"
    return f"{size / 1024:.3g} KiB" if size >= 1024 else f"{size} bytes"


def _check_mode(st: os.stat_result, path: Path, what: str, limit: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        kind = next((name for test, name in _KINDS if test(st.st_mode)), "not a regular file")
        raise InputFileError(f"cannot read {what} {path}: it is {kind}, not a regular file")
    if st.st_size > limit:
        raise InputFileError(f"{what} {path} is {_size_text(st.st_size)}, more than the "
                             f"{_size_text(limit)} limit of a {what}")


def _os_error(path: Path, what: str, exc: OSError) -> InputFileError:
    return InputFileError(f"cannot read {what} {path}: {exc.strerror or exc}")


def check_input(path: str | Path, what: str, limit: int) -> os.stat_result:
    """Check that ``path`` is a regular file of at most ``limit`` bytes (symlinks followed).

    For files opened by another library (``rosbags``); files read here go through
    :func:`open_input`, which checks the opened file itself.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What it is for, named in messages (``"config file"``).
    limit : int
        Largest size accepted, bytes.

    Returns
    -------
    os.stat_result

    Raises
    ------
    InputFileError
        If it does not exist, cannot be examined, is not a regular file or is too large.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise _os_error(path, what, exc) from None
    _check_mode(st, path, what, limit)
    return st


@contextmanager
def open_input(path: str | Path, what: str, limit: int, text: bool = True,
               newline: str | None = None) -> Iterator[IO[Any]]:
    """Open a regular file of at most ``limit`` bytes for reading.

    The file is opened without blocking (``O_NONBLOCK``: a FIFO without a writer does not
    wait) and the *opened* file is checked (``fstat``), so swapping the path for a FIFO
    after a check cannot make the read block.

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        What it is for, named in messages.
    limit : int
        Largest size accepted, bytes.
    text : bool
        Text (UTF-8, strict) or binary.
    newline : str, optional
        ``newline`` of :func:`open` in text mode (``""`` for the csv module).

    Yields
    ------
    file object

    Raises
    ------
    InputFileError
        If it does not exist, cannot be opened, is not a regular file or is too large.
        Decode errors while reading stay :class:`UnicodeDecodeError`: use
        :func:`decode_error` to name them.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise _os_error(path, what, exc) from None
    try:
        _check_mode(os.fstat(fd), path, what, limit)
        os.set_blocking(fd, True)
        fh = (os.fdopen(fd, "r", encoding="utf-8", newline=newline) if text
              else os.fdopen(fd, "rb"))
    except BaseException:
        os.close(fd)
        raise
    with fh:
        yield fh


def decode_error(path: str | Path, what: str, exc: UnicodeDecodeError,
                 offset: int = 0) -> InputFileError:
    """One line for a file that is not UTF-8 text: the first bad byte and its offset.

    ``offset`` is the position in the file of the chunk that failed (0 for a whole file).
    """
    bad = exc.object[exc.start:exc.start + 1].hex() if exc.object else "?"
    return InputFileError(f"{what} {path} is not UTF-8 text: byte 0x{bad} at offset "
                          f"{offset + exc.start} cannot be decoded")


def read_input_text(path: str | Path, what: str, limit: int) -> str:
    """The text of a regular UTF-8 file of at most ``limit`` bytes (see :func:`open_input`).

    Raises
    ------
    InputFileError
        For every reason a file cannot be read as text; the message names the file.
    """
    with open_input(path, what, limit, text=False) as fh:
        data = _read(fh, path, what)
    try:
        return codecs.decode(data, "utf-8")
    except UnicodeDecodeError as exc:
        raise decode_error(path, what, exc) from None


def read_input_bytes(path: str | Path, what: str, limit: int) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (see :func:`open_input`)."""
    with open_input(path, what, limit, text=False) as fh:
        return _read(fh, path, what)


def _read(fh: IO[bytes], path: str | Path, what: str) -> bytes:
    try:
        return fh.read()
    except OSError as exc:
        raise _os_error(Path(path), what, exc) from None


@contextmanager
def atomic_output(path: str | Path, binary: bool = False,
                  newline: str | None = None, sync: bool = True) -> Iterator[IO[Any]]:
    """A file object whose content replaces ``path`` only if the block completes.

    The data go to a temporary file beside ``path`` (:data:`TEMP_PREFIX`, same directory,
    so the final rename is atomic), which is flushed to disk and renamed over ``path`` when
    the block ends; if the block or a write raises (a full disk, an error of the producer,
    Ctrl-C), the temporary file is removed, ``path`` is left as it was, and the exception
    propagates.  A new file gets the permissions ``open()`` would give it (umask).

    Parameters
    ----------
    path : str or Path
        Destination.
    binary : bool
        Binary (``"wb"``) or UTF-8 text (``"w"``) file object.
    newline : str, optional
        ``newline`` of :func:`open` in text mode.
    sync : bool
        fsync the data before the rename (default).  ``False`` for a file rewritten many
        times a second (a bag's ``metadata.yaml`` at every commit): the rename is still
        atomic for other processes and after a crash of this one, not after a power failure.

    Yields
    ------
    file object
    """
    path = Path(path)
    fd, temp = _create_temp(path)
    try:
        with (os.fdopen(fd, "wb") if binary
              else os.fdopen(fd, "w", encoding="utf-8", newline=newline)) as fh:
            yield fh
            fh.flush()
            if sync:
                os.fsync(fh.fileno())
        os.replace(temp, path)
    except BaseException:
        try:
            os.unlink(temp)
        except OSError:
            pass
        raise


def _create_temp(path: Path) -> tuple[int, Path]:
    """A new, empty temporary file beside ``path``: its descriptor and name."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC
    for attempt in range(100):
        temp = path.with_name(f"{TEMP_PREFIX}{path.name}.{os.getpid()}.{attempt}")
        try:
            return os.open(temp, flags, 0o666), temp
        except FileExistsError:
            continue
    raise FileExistsError(f"cannot create a temporary file beside {path}")


def write_text_atomic(path: str | Path, text: str, sync: bool = True) -> None:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_output` (``sync`` as there).

    Raises
    ------
    OSError
        If it cannot be written (``path`` is then unchanged and no temporary file remains).
    """
    with atomic_output(path, sync=sync) as fh:
        fh.write(text)
