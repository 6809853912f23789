"""Run tables: one CSV writer (:func:`write_table`, full float precision) and one reader.

Every CSV the package writes (``simulate``, ``control``, ``export``, ``sweep``, the figures'
data) is a header line of column names (optionally below ``#`` comment lines) and one row per
sample, SI units, empty cells for unknown values; :func:`read_table` reads any of them back,
and :class:`RunTable` is the table of a recorded run that ``plot`` and ``export`` work on.
Columns: docs/recording.md.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
from array import array
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Iterable, Iterator, Mapping, Sequence, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import RunLogError as RunLogError  # noqa: F401 - re-exported
from ..sim.signals import InputError, VoltageTable
from . import float_text, topics
from .files import (MAX_TABLE_BYTES, MAX_VOLTAGE_TABLE_BYTES, InputFileError, atomic_output,
                    decode_error, open_input)

if TYPE_CHECKING:
    from _csv import Reader  # the type of csv.reader(), named only in typeshed

#: Columns of a :class:`RunTable` (and of ``viscobeam export``), in order.
COLUMNS = ("t", "theta", "omega", "tip_deflection", "voltage", "current")
#: SI unit of each column.
UNITS = {"t": "s", "theta": "rad", "omega": "rad/s", "tip_deflection": "m", "voltage": "V",
         "current": "A", topics.REFERENCE_NAME: "rad"}
#: Start of a comment line above the header of a table (:func:`write_table`).
COMMENT = "#"
#: Rows of a chunk from which :func:`write_table` makes its text in two halves at once, on
#: two cores: 1,024 rows of 15 columns take 0.76 ms in one thread and 0.52 ms in two, 4,096
#: rows 3.2 and 2.1 ms; below ~300 rows handing half over costs more than it saves.
SPLIT_ROWS = 1024

_Scalar = TypeVar("_Scalar", bound=np.generic)


def write_table(path: str | Path,
                columns: Mapping[str, ArrayLike] | Iterable[Mapping[str, ArrayLike]],
                comments: Sequence[str] = ()) -> None:
    """Write equal-length columns as CSV: comment lines, a header line, one row per sample.

    Number cells are the shortest decimal that reads back as the same float64 (positional
    from 1e-6 to below 1e10, e.g. ``0.00001``, ``3``, ``1234567890``; scientific beyond,
    ``1e-7``, ``1.5e+10``); ``nan`` and infinities are empty cells.  Integer and boolean
    columns are written as integers (``1``/``0`` for booleans), text columns (``str``
    values) as CSV text cells, quoted where they hold a comma or a quote.  Numeric tables
    are formatted by one compiled call per chunk (:mod:`~viscobeam_ros.io.float_text`: half
    the time of Arrow's CSV writer, a fourteenth of Python's ``repr``; docs/benchmarks.md).

    Parameters
    ----------
    path : str or Path
        File to write.
    columns : mapping of str to array_like, each shape (N,), or an iterable of them
        Column name to values; or chunks of rows with the same names (e.g.
        ``StreamedRun.chunks()`` of sim/simulator.py), written as they come, so a table
        of any length is never held whole.
    comments : sequence of str, optional
        Lines written above the header, each as ``# <line>`` (read back by
        :func:`read_records`; :func:`read_table` skips them).

    Raises
    ------
    ValueError
        If the columns differ in length (or a chunk's names from the first's), a name holds
        a comma or a line break, or a comment or text cell holds a line break.
    OSError
        If the file cannot be written; it is written to a temporary name and renamed when
        complete (:func:`~viscobeam_ros.io.files.atomic_output`), so ``path`` is then
        unchanged -- also if the producer of the chunks raises.
    """
    chunks = iter([columns]) if isinstance(columns, Mapping) else iter(columns)
    first = next(chunks, None)
    if first is None:
        raise ValueError("a table needs its columns (got no chunk)")
    names = list(first)
    if any("," in name or "\n" in name for name in names):
        raise ValueError(f"column names must not contain commas or line breaks: {names}")
    if any("\n" in line or "\r" in line for line in comments):
        raise ValueError("comment lines must not contain line breaks")
    with atomic_output(path, binary=True) as fh, _helper_thread() as helper:
        head = "".join(f"{COMMENT}{' ' if line else ''}{line}\n" for line in comments)
        fh.write((head + ",".join(names) + "\n").encode())
        formatter = _NumericRows(helper)
        chunk: Mapping[str, ArrayLike] | None = first
        while chunk is not None:
            if list(chunk) != names:
                raise ValueError(f"a chunk's columns {list(chunk)} differ from the "
                                 f"table's {names}")
            _write_rows(fh, names, chunk, formatter)
            chunk = next(chunks, None)


def _write_rows(fh: IO[bytes], names: list[str], columns: Mapping[str, ArrayLike],
                formatter: "_NumericRows") -> None:
    """Append the rows of one chunk of ``columns`` to the binary file ``fh``."""
    arrays = [np.asarray(columns[name]) for name in names]
    lengths = {a.reshape(-1).shape[0] if a.ndim else 1 for a in arrays}
    if len(lengths) > 1:
        raise ValueError(f"columns of one table differ in length: "
                         f"{dict(zip(names, (len(np.atleast_1d(a)) for a in arrays)))}")
    if lengths == {0}:
        return
    if all(a.dtype.kind in "biuf" for a in arrays):
        for part in formatter.text(arrays):
            fh.write(part)
        return
    cells = [_column_cells(name, columns[name]) for name in names]
    fh.write("".join(",".join(row) + "\n" for row in zip(*cells)).encode())


@contextmanager
def _helper_thread() -> Iterator[ThreadPoolExecutor | None]:
    """A thread for the second half of each chunk's text, if this process may use two
    cores."""
    if len(os.sched_getaffinity(0)) < 2:
        yield None
        return
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="viscobeam-csv") as pool:
        yield pool


class _NumericRows:
    """The text of numeric chunks, one compiled call each (float columns as the shortest
    round-trip decimal, non-finite values as empty cells; integers and booleans as
    integers); the buffers are kept for the next chunk (fresh pages cost more than
    formatting them).  With a ``helper`` thread, a chunk of :data:`SPLIT_ROWS` rows or
    more is made in two halves at once (the formatter releases the GIL)."""

    def __init__(self, helper: ThreadPoolExecutor | None = None) -> None:
        self._helper = helper
        self._floats = np.empty((0, 0))
        self._ints = np.empty((0, 0), dtype=np.int64)
        self._out = np.empty(0, dtype=np.uint8)

    def text(self, arrays: list[np.ndarray]) -> list[memoryview]:
        """The CSV rows of equal-length numeric columns ``arrays``, in order, as one or two
        parts (valid until the next call)."""
        rows = arrays[0].reshape(-1).shape[0] if arrays[0].ndim else 1
        is_float = np.array([a.dtype.kind == "f" for a in arrays])
        kinds = np.where(is_float, float_text.FLOAT_COLUMN, float_text.INT_COLUMN)
        index = np.where(is_float, np.cumsum(is_float) - 1, np.cumsum(~is_float) - 1)
        kinds, index = kinds.astype(np.int64), index.astype(np.int64)
        floats = self._buffer("_floats", (rows, int(is_float.sum())), np.float64)
        ints = self._buffer("_ints", (rows, int((~is_float).sum())), np.int64)
        for a, kind, k in zip(arrays, kinds, index):
            (floats if kind == float_text.FLOAT_COLUMN else ints)[:, k] = a.reshape(-1)
        row_bytes = len(arrays) * float_text.CELL_BYTES
        out = self._buffer("_out", (rows * row_bytes,), np.uint8)
        bits = floats.view(np.uint64)
        if self._helper is None or rows < SPLIT_ROWS:
            return [out[:float_text.format_rows(bits, ints, kinds, index, out)].data]
        half = rows // 2
        second = out[half * row_bytes:]
        later = self._helper.submit(float_text.format_rows, bits[half:], ints[half:], kinds,
                                    index, second)
        first = float_text.format_rows(bits[:half], ints[:half], kinds, index, out)
        return [out[:first].data, second[:later.result()].data]

    def _buffer(self, name: str, shape: tuple[int, ...],
                dtype: type[_Scalar]) -> NDArray[_Scalar]:
        """A C-contiguous ``shape`` view of the kept buffer ``name``, grown if needed."""
        kept: NDArray[_Scalar] = getattr(self, name)
        size = math.prod(shape)
        if kept.size < size:
            kept = np.empty(size, dtype=dtype)
            setattr(self, name, kept)
        return kept.reshape(-1)[:size].reshape(shape)


def _column_cells(name: str, values: ArrayLike) -> list[str]:
    """The CSV cells of one column (see :func:`write_table`)."""
    array = np.asarray(values)
    if array.dtype.kind in "US" or array.dtype == object and any(
            isinstance(v, str) for v in array.reshape(-1)):
        text = [str(v) for v in array.reshape(-1)]
        if any("\n" in v or "\r" in v for v in text):
            raise ValueError(f"text cells of column {name} must not contain line breaks")
        return [f'"{v.replace(chr(34), chr(34) * 2)}"' if ("," in v or '"' in v) else v
                for v in text]
    if array.dtype.kind in "biu":
        return [str(int(v)) for v in array.reshape(-1).tolist()]
    return [repr(v) if math.isfinite(v) else ""
            for v in np.asarray(array, dtype=float).reshape(-1).tolist()]


@contextmanager
def _csv_file(path: Path, what: str, limit: int) -> Iterator[tuple[list[str], list[str],
                                                                   Iterator[list[str]]]]:
    """``(comments, header, rows)`` of a CSV file read through
    :func:`~viscobeam_ros.io.files.open_input`; ``rows`` yields the cells of each line.

    Every failure (not a regular file, too large, not UTF-8, not CSV, unreadable) is a
    :class:`RunLogError` naming the file.
    """
    try:
        with open_input(path, what, limit, text=False) as fh:
            lines = _text_lines(fh, path, what)
            comments = []
            first = next(lines, "")
            while first.startswith(COMMENT):
                comments.append(first[len(COMMENT):].rstrip("\r\n").removeprefix(" "))
                first = next(lines, "")
            reader = csv.reader(itertools.chain([first] if first else [], lines))
            header = [h.strip() for h in next(reader, [])]
            yield comments, header, _rows(reader, header, path, what)
    except InputFileError as exc:
        raise RunLogError(str(exc)) from None
    except OSError as exc:
        raise RunLogError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except csv.Error as exc:
        raise RunLogError(f"{what} {path} is not readable CSV text: {exc}") from None


def _rows(reader: Reader, header: list[str], path: Path, what: str) -> Iterator[list[str]]:
    """The non-empty rows of ``reader``, each checked to be as long as the header."""
    for row in reader:
        if not row:
            continue
        if len(row) != len(header):
            raise RunLogError(f"{what} {path}: line {reader.line_num} has {len(row)} cells, "
                              f"the header {len(header)} names")
        yield row


def _text_lines(fh: IO[bytes], path: Path, what: str) -> Iterator[str]:
    """The lines of a binary file as text; a byte that is not UTF-8 is named with its
    offset (:class:`RunLogError`)."""
    offset = 0
    for raw in fh:
        try:
            yield raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise RunLogError(str(decode_error(path, what, exc, offset))) from None
        offset += len(raw)


def read_records(path: str | Path, what: str = "CSV file",
                 limit: int = MAX_TABLE_BYTES) -> tuple[list[str], list[str], list[list[str]]]:
    """Read a CSV written by :func:`write_table` as text: comments, header, rows of cells.

    Parameters
    ----------
    path : str or Path
        A regular UTF-8 file of at most ``limit`` bytes.
    what : str, optional
        What the file is, named in messages.
    limit : int, optional
        Largest size accepted, bytes.

    Returns
    -------
    comments : list of str
        The leading ``#`` lines, without the ``# ``.
    header : list of str
        Column names.
    rows : list of list of str
        The cells of every non-empty row, each as long as the header.

    Raises
    ------
    RunLogError
        If the file is not a readable regular file, too large, not UTF-8 CSV text, has no
        data rows, or a row's length differs from the header's; the message names the file.
    """
    path = Path(path)
    with _csv_file(path, what, limit) as (comments, header, lines):
        rows = list(lines)
    if not rows:
        raise RunLogError(f"{what} {path}: no data rows")
    return comments, header, rows


def read_table(path: str | Path, what: str = "CSV file",
               limit: int = MAX_TABLE_BYTES) -> tuple[list[str], np.ndarray]:
    """Read a CSV written by :func:`write_table` (or any header-plus-numbers CSV).

    Leading ``#`` comment lines are skipped.  A regular UTF-8 file of at most ``limit``
    bytes; rows are parsed one at a time into float64 columns (8 bytes per cell in memory).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str, optional
        What the file is, named in messages.
    limit : int, optional
        Largest size accepted, bytes (default
        :data:`~viscobeam_ros.io.files.MAX_TABLE_BYTES`).

    Returns
    -------
    header : list of str
        Column names.
    data : ndarray, shape (rows, len(header))
        The cells; empty cells are ``nan``.

    Raises
    ------
    RunLogError
        If the file is not a readable regular file, too large, not UTF-8 CSV text, has no
        data rows, or a cell is not a number; the message names the file.
    """
    path = Path(path)
    cells = array("d")
    count = 0
    with _csv_file(path, what, limit) as (_, header, rows):
        for count, row in enumerate(rows, start=1):
            try:
                cells.extend(float(c) if c.strip() else math.nan for c in row)
            except ValueError:
                raise RunLogError(f"{what} {path}: data row {count}: every cell must be a "
                                  f"number") from None
    if not count:
        raise RunLogError(f"{what} {path}: no data rows")
    return header, np.frombuffer(cells, dtype=float).reshape(count, len(header))


@dataclass(frozen=True)
class RunTable:
    """One run as a table: the columns :data:`COLUMNS` (plus ``reference`` if recorded).

    Attributes
    ----------
    columns : dict of str to ndarray
        Equal-length float arrays keyed by column name, SI units (:data:`UNITS`); a quantity
        the log does not hold is all ``nan``.
    source : Path
        The file or bag directory read.
    kind : str
        ``"bag"`` (directory), ``"mcap"``/``"db3"`` (single storage file) or ``"csv"``.
    t0 : float
        Absolute time of ``t = 0``, s: the first ``joint_states`` stamp of a bag (the bag's
        first message time if it has none), 0 for a CSV.
    topics : dict of str to tuple
        For a bag: ``{topic: (message type, message count)}`` of every topic in it.
    received : dict of str to tuple of int
        For a bag: ``{key: (messages, first, last bag timestamp in ns)}`` of each quantity's
        topic found (keys of :data:`~viscobeam_ros.io.topics.RECORDED`, and ``reference``).
    gaps : int
        Missing samples in the ``joint_states`` stamps: steps longer than 1.5 times the
        median step (messages not recorded, or not published).
    notes : tuple of str
        What a reader should know (missing topics, gaps in the stamps, ...).
    """

    columns: dict[str, np.ndarray]
    source: Path
    kind: str
    t0: float = 0.0
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)
    received: dict[str, tuple[int, int, int]] = field(default_factory=dict)
    gaps: int = 0
    notes: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.columns["t"].size)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def t(self) -> np.ndarray:
        """Time since :attr:`t0`, s."""
        return self.columns["t"]

    def has(self, name: str) -> bool:
        """``True`` if column ``name`` exists and holds at least one finite value."""
        values = self.columns.get(name)
        return values is not None and bool(np.any(np.isfinite(values)))

    def window(self, start: float, origin: float = 0.0) -> "RunTable":
        """The samples with ``t >= start``, their time axis moved to ``t - origin``.

        Parameters
        ----------
        start : float
            First time kept, s (on this table's axis).
        origin : float
            Time that becomes ``t = 0``, s (on this table's axis); :attr:`t0` moves with it.
        """
        keep = self.t >= start
        columns = {name: values[keep] for name, values in self.columns.items()}
        columns["t"] = columns["t"] - origin
        return RunTable(columns, self.source, self.kind, self.t0 + origin, self.topics,
                        self.received, self.gaps, self.notes)

    def write_csv(self, path: str | Path) -> None:
        """Write the columns with :func:`write_table` (reads back with :func:`read_run
        <viscobeam_ros.io.runs.read_run>`)."""
        write_table(path, self.columns)


def table_from_csv(path: str | Path) -> RunTable:
    """Read a run CSV (``viscobeam simulate --output``, ``export``, ``control``).

    Column ``t`` is required; the other :data:`COLUMNS` are taken if present (``nan``
    otherwise); a ``reference`` column is kept too.

    Raises
    ------
    RunLogError
        If the file is not readable CSV text, has no ``t`` column, or a cell is not a number.
    """
    path = Path(path)
    header, data = read_table(path, "run file")
    if "t" not in header:
        raise RunLogError(f"{path}: the header line must name a column t (found "
                          f"{', '.join(header[:8]) or 'nothing'})")
    columns = {}
    notes = []
    for name in COLUMNS + (topics.REFERENCE_NAME,):
        if name in header:
            columns[name] = data[:, header.index(name)]
        elif name != topics.REFERENCE_NAME:
            columns[name] = np.full(len(data), math.nan)
            notes.append(f"no column {name}")
    columns, more = finite_columns(columns, path)
    return RunTable(columns, path, "csv", notes=tuple(notes + more))


def finite_columns(columns: Mapping[str, np.ndarray],
                   source: str | Path) -> tuple[dict[str, np.ndarray], list[str]]:
    """The samples of a run with a finite time, other non-finite values as gaps (``nan``).

    Parameters
    ----------
    columns : mapping of str to ndarray
        Equal-length columns, ``"t"`` among them.
    source : str or Path
        The file, named in the error.

    Returns
    -------
    columns : dict of str to ndarray
        Rows whose ``t`` is not finite removed; ``inf`` elsewhere replaced by ``nan``.
    notes : list of str
        One line per kind of value dropped.

    Raises
    ------
    RunLogError
        If no row has a finite time.
    """
    t = np.asarray(columns["t"], dtype=float)
    keep = np.isfinite(t)
    notes = []
    if not keep.all():
        if not keep.any():
            raise RunLogError(f"{source}: no sample has a finite time t")
        notes.append(f"{int((~keep).sum())} rows without a finite time t left out")
    out = {}
    for name, values in columns.items():
        values = np.asarray(values, dtype=float)[keep]
        infinite = np.isinf(values)
        if infinite.any():
            values = np.where(infinite, math.nan, values)
            notes.append(f"{int(infinite.sum())} infinite values of {name} left out")
        out[name] = values
    return out, notes


def read_voltage_table(path: str | Path) -> VoltageTable:
    """A piecewise-constant voltage from a CSV with columns ``t`` (s) and ``voltage`` (V).

    Raises
    ------
    InputError
        If the file cannot be read, lacks a column, names a column twice (which of the two
        is meant is unknowable), or its values are not finite or ``t`` does not increase;
        the message names the file.
    """
    path = Path(path)
    try:
        header, data = read_table(path, "voltage file", MAX_VOLTAGE_TABLE_BYTES)
    except RunLogError as exc:
        raise InputError(str(exc)) from None
    repeated = next((name for k, name in enumerate(header) if name in header[:k]), None)
    if repeated is not None:
        places = [str(k + 1) for k, name in enumerate(header) if name == repeated]
        raise InputError(f"voltage file {path}: the header names column {repeated!r} "
                         f"{len(places)} times (columns {', '.join(places)}); each column "
                         f"once")
    if not {"t", "voltage"} <= set(header):
        raise InputError(f"voltage file {path} needs a header with columns t and voltage")
    times = data[:, header.index("t")]
    volts = data[:, header.index("voltage")]
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(volts))):
        raise InputError(f"voltage file {path}: values must be finite")
    if np.any(np.diff(times) <= 0):
        raise InputError(f"voltage file {path}: t must be strictly increasing")
    return VoltageTable(times, volts)
