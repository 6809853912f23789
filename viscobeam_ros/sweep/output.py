"""Result files of a sweep: Parquet (or CSV), their metadata, the journal, ``--resume``.

Finished rows go to a journal beside the output (``<output>.part``, one JSON line per row,
written unbuffered after every task; created with its metadata line before the first run, so
an output that cannot be written is refused at once) as they arrive, so an interrupted sweep
loses no finished run, and a full disk leaves it ending after a complete line; when
the sweep ends (or stops) the journal is merged with the rows already in the output, sorted
by ``run`` and written atomically to the output file, and the journal removed.  The output
holds the sweep definition (JSON) and the package version: Parquet in the schema metadata,
CSV in ``#`` lines above the header.  ``--resume`` reads both files back, refuses a
different definition, and skips the runs already there.  Layout: docs/studies.md.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from ..errors import OutputError as OutputError  # noqa: F401 - re-exported
from .. import __version__
from ..io.files import atomic_output
from ..io.tables import RunLogError, read_records, write_table
from .definition import SweepDefinition, differences
from .runner import DIVERGED, ERROR, METRICS

#: Output suffixes and their formats.
FORMATS = {".parquet": "parquet", ".csv": "csv"}
#: Suffix of the journal beside the output file.
JOURNAL_SUFFIX = ".part"
#: Start of a journal's first line, ``{"meta": {...}}`` (bytes): a journal cut before the
#: end of that line holds no row.
JOURNAL_HEAD = b'{"meta": '
#: Metadata keys (Parquet schema metadata; CSV comment lines ``# key: value``).
META_DEFINITION = "viscobeam_ros.sweep"
META_VERSION = "viscobeam_ros.version"
META_SPECS = "viscobeam_ros.specs"
#: Column of the pass/fail verdict against the ``--spec`` lines.
PASSED = "passed"
#: ``METRIC<=VALUE`` (or ``<``, ``>=``, ``>``) of a ``--spec``.
_SPEC_LINE = re.compile(r"^\s*([A-Za-z_][\w.]*)\s*(<=|>=|<|>)\s*(\S+)\s*$")


@dataclass(frozen=True)
class SpecLine:
    """A pass condition ``metric op value`` of ``--spec`` (``settling_time<=2``)."""

    metric: str
    op: str
    value: float

    @property
    def text(self) -> str:
        return f"{self.metric}{self.op}{self.value:g}"

    def passes(self, value: float) -> bool:
        """``True`` if ``value`` meets the line (``nan`` never does)."""
        if not math.isfinite(value):
            return False
        return {"<=": value <= self.value, "<": value < self.value,
                ">=": value >= self.value, ">": value > self.value}[self.op]


def parse_spec_line(text: str) -> SpecLine:
    """Parse ``METRIC<=VALUE`` (``<``, ``>=``, ``>``) for a metric of :data:`METRICS`.

    Raises
    ------
    ValueError
        For another form, an unknown metric or a value that is not a finite number.
    """
    match = _SPEC_LINE.match(text)
    if match is None:
        raise ValueError(f"expected METRIC<=VALUE or METRIC>=VALUE (e.g. settling_time<=2), "
                         f"got {text!r}")
    metric, op, number = match.groups()
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; metrics: {', '.join(METRICS)}")
    try:
        value = float(number)
    except ValueError:
        raise ValueError(f"{number!r} is not a number (in {text!r})") from None
    if not math.isfinite(value):
        raise ValueError(f"the limit must be finite (in {text!r})")
    return SpecLine(metric, op, value)


def passed(row: Mapping[str, Any], specs: Sequence[SpecLine]) -> bool:
    """A run passes if it finished, did not diverge, and meets every spec line."""
    return (not row[ERROR] and not row[DIVERGED]
            and all(spec.passes(float(row[spec.metric])) for spec in specs))


def columns_of(definition: SweepDefinition, with_passed: bool) -> list[tuple[str, type, str]]:
    """``(name, kind, unit)`` of every result column, in file order."""
    columns = [("run", int, "")]
    columns += [(v.key, v.parameter.kind, v.parameter.unit) for v in definition.varies]
    columns += [(name, float, unit) for name, (unit, _) in METRICS.items()]
    columns += [(DIVERGED, bool, ""), (ERROR, str, "")]
    if with_passed:
        columns.append((PASSED, bool, ""))
    return columns


def output_format(path: Path) -> str:
    """``"parquet"`` or ``"csv"`` by suffix.

    Raises
    ------
    OutputError
        For another suffix.
    """
    try:
        return FORMATS[path.suffix]
    except KeyError:
        raise OutputError(f"unknown suffix {path.suffix or '(none)'!r} of {path}; use "
                          f"{' or '.join(FORMATS)}") from None


@dataclass(frozen=True)
class _Journal:
    """What a journal on disk holds (:meth:`ResultStore._scan_journal`).

    ``meta`` is ``None`` if no complete first line was written (an empty journal, or one
    cut inside its first line: it holds no row); ``size`` is the length in bytes of its
    complete lines; ``cut`` says that bytes after them were left out (a line cut when the
    sweep stopped while writing it).
    """

    meta: Mapping[str, str] | None
    rows: list
    size: int
    cut: bool


class ResultStore:
    """The rows of one sweep on disk (see the module docstring).

    The journal is opened (created, with its first line) when the store is made, so an
    output that cannot be written is refused before any run; a journal left by a sweep that
    stopped is taken up: one that holds no row (empty, cut inside its first line, or that
    line alone) is removed, a line cut at its end is left out (:attr:`notes` says so).

    Parameters
    ----------
    path : Path
        Output file (``.parquet`` or ``.csv``).
    definition : SweepDefinition
        The sweep; its JSON is compared with the file's on resume.
    resume : bool
        Continue an existing output (and journal) instead of refusing it.

    Raises
    ------
    OutputError
        If the output or a journal with rows exists without ``resume``, or belongs to
        another definition, or cannot be read, or the journal cannot be written.
    """

    def __init__(self, path: Path, definition: SweepDefinition, resume: bool) -> None:
        self.path = Path(path)
        self.format = output_format(self.path)
        self.definition = definition
        self.journal = self.path.with_name(self.path.name + JOURNAL_SUFFIX)
        self.columns = columns_of(definition, with_passed=False)
        self.version_warning: str | None = None
        #: What was done to a journal left by an earlier sweep, one line each.
        self.notes: list[str] = []
        self.rows: dict[int, dict] = {}
        self._fh = None
        self._created = False
        self._in_output: set[int] = set()
        self._in_journal: set[int] = set()
        found = self._scan_journal() if self.journal.exists() else None
        if found is not None and not found.rows:
            self._remove_journal()
            self.notes.append(f"removed {self.journal}: a sweep journal without a finished "
                              f"run (its sweep stopped before writing one); nothing is lost")
            found = None
        existing = [p for p in (self.path, self.journal if found else None)
                    if p is not None and p.exists()]
        if existing and not resume:
            raise OutputError(f"{existing[0]} exists; use --resume to continue that sweep "
                              f"or choose another --output")
        if self.path.exists():
            self._adopt(*self._read_output())
            self._in_output = set(self.rows)
        if found is not None:
            self._adopt(self.journal, found.meta, found.rows)
            self._in_journal = {int(row["run"]) for row in found.rows}
            if found.cut:
                self.notes.append(f"{self.journal}: left out its end, cut when its sweep "
                                  f"stopped; {len(found.rows)} finished runs taken from it")
        self._open_journal(found.size if found is not None else None)

    # -- reading ------------------------------------------------------------------------------
    def _adopt(self, source: Path, meta: Mapping[str, str], rows: Iterable[dict]) -> None:
        text = meta.get(META_DEFINITION)
        if text is None:
            raise OutputError(f"cannot resume {source}: it holds no viscobeam sweep "
                              f"definition")
        try:
            stored = json.loads(text)
        except json.JSONDecodeError:
            raise OutputError(f"cannot resume {source}: its sweep definition is not valid "
                              f"JSON") from None
        current = json.loads(self.definition.to_json())
        changed = differences(stored, current) if isinstance(stored, dict) else ["all"]
        if changed:
            raise OutputError(f"cannot resume {source}: it was made by a different sweep "
                              f"definition (differs in {', '.join(changed)}); use another "
                              f"--output")
        version = meta.get(META_VERSION)
        if version != __version__:
            self.version_warning = (f"{source} was made by viscobeam_ros {version}, this is "
                                    f"{__version__}; its rows are kept as they are")
        names = [name for name, _, _ in self.columns]
        for row in rows:
            self.rows[int(row["run"])] = {name: row[name] for name in names}

    def _read_output(self) -> tuple[Path, dict, list[dict]]:
        try:
            meta, rows = read_results(self.path)
        except OutputError as exc:
            raise OutputError(f"cannot resume: {exc}") from None
        return self.path, meta, rows

    def _scan_journal(self) -> _Journal:
        """The journal's metadata and complete rows (a line without its line break at the end
        was cut: it is left out, as is everything from a line that is not JSON).

        Raises
        ------
        OutputError
            If it cannot be read or is not a journal (a first line that is not the metadata,
            or text that is not the start of one).
        """
        try:
            data = self.journal.read_bytes()
        except OSError as exc:
            raise OutputError(f"cannot resume {self.journal}: {exc.strerror or exc}") from None
        *lines, tail = data.split(b"\n")
        if not lines:  # no complete line: empty, or cut inside the metadata line
            if JOURNAL_HEAD.startswith(tail) or tail.startswith(JOURNAL_HEAD):
                return _Journal(None, [], 0, bool(tail))
            raise OutputError(f"cannot resume {self.journal}: not a viscobeam sweep journal")
        records, size = [], 0
        for line in lines:
            try:
                record = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                break
            if records and not (isinstance(record, dict) and "run" in record):
                break  # not a row: the journal is taken up to here
            records.append(record)
            size += len(line) + 1
        if not records or not isinstance(records[0], dict) or "meta" not in records[0]:
            raise OutputError(f"cannot resume {self.journal}: not a viscobeam sweep journal")
        return _Journal(records[0]["meta"], records[1:], size, size < len(data))

    # -- writing ------------------------------------------------------------------------------
    def _open_journal(self, size: int | None) -> None:
        """Open the journal to append rows: a new one with its metadata line (``size``
        ``None``), or the one found, its cut end (after ``size`` bytes) dropped."""
        try:
            if size is None:
                self._fh = open(self.journal, "xb", buffering=0)
                self._created = True
                self._append(json.dumps({"meta": self._meta([])}).encode() + b"\n")
            else:
                self._fh = open(self.journal, "r+b", buffering=0)
                self._fh.truncate(size)
                self._fh.seek(size)
        except OSError as exc:
            self.discard()
            raise OutputError(f"cannot write {self.journal}: {exc.strerror or exc}") from None

    def _append(self, data: bytes) -> int:
        """Write ``data`` (complete lines) at the journal's end; return the lines written.

        Raises
        ------
        OSError
            If a write fails (a full disk); the journal then ends after the last complete
            line written (a cut one is dropped) and the exception's ``lines`` attribute
            counts those of ``data``.
        """
        view, written = memoryview(data), 0
        try:
            while written < len(data):
                written += self._fh.write(view[written:])
        except OSError as exc:
            complete = data.rfind(b"\n", 0, written) + 1
            exc.lines = data.count(b"\n", 0, complete)
            try:  # a cut line would end the journal there: drop it (frees space, too)
                self._fh.truncate(self._fh.tell() - (written - complete))
            except OSError:
                pass
            raise
        return data.count(b"\n")

    def done(self) -> set[int]:
        """Run indices already stored."""
        return set(self.rows)

    @property
    def kept(self) -> int:
        """Runs kept on disk: in the output or the journal (a later ``--resume`` has them)."""
        return len(self._in_output | self._in_journal)

    def kept_text(self, total: int) -> str:
        """:attr:`kept` of ``total`` runs and where, in words (``"2 of 4 runs kept in
        r.csv.part"``)."""
        files = [str(p) for p, runs in ((self.path, self._in_output),
                                        (self.journal, self._in_journal)) if runs]
        return f"{self.kept} of {total} runs kept" + (f" in {' and '.join(files)}" if files
                                                      else "")

    def add(self, rows: Sequence[dict]) -> None:
        """Store finished rows: in memory and, at once, in the journal.

        Raises
        ------
        OutputError
            If the journal cannot be written (a full disk): the journal then holds the rows
            written before (:attr:`kept`), ending after its last complete line.
        """
        if self._fh is None:
            raise OutputError(f"{self.journal} is closed")
        for row in rows:
            self.rows[int(row["run"])] = row
        try:
            self._append(b"".join(json.dumps(row).encode() + b"\n" for row in rows))
        except OSError as exc:
            self._in_journal.update(int(row["run"]) for row in rows[:exc.lines])
            self.discard()
            raise OutputError(f"cannot write {self.journal}: {exc.strerror or exc}") from None
        self._in_journal.update(int(row["run"]) for row in rows)

    def _close_journal(self) -> None:
        if self._fh is not None:
            fh, self._fh = self._fh, None
            try:
                fh.close()
            except OSError:  # unbuffered: nothing is left to write
                pass

    def _remove_journal(self) -> None:
        try:
            self.journal.unlink(missing_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot remove {self.journal}: {exc.strerror or exc}") from None

    def discard(self) -> None:
        """Close the journal; remove it if this store created it and added no row to it
        (the sweep did not start)."""
        self._close_journal()
        if self._created and not self._in_journal:
            self._created = False
            try:
                self.journal.unlink(missing_ok=True)
            except OSError:  # it holds no row: a later sweep removes it
                pass

    def finish(self, specs: Sequence[SpecLine] = ()) -> list[dict]:
        """Write every stored row, sorted by ``run``, to the output; remove the journal.

        Returns
        -------
        list of dict
            The rows, with a ``passed`` column if ``specs`` are given.

        Raises
        ------
        OutputError
            If the output cannot be written (a full disk): it is then as it was, with no
            temporary file beside it, and the journal is kept.
        """
        self._close_journal()
        rows = [dict(self.rows[run]) for run in sorted(self.rows)]
        for row in rows:
            row.pop(PASSED, None)
            if specs:
                row[PASSED] = passed(row, specs)
        columns = columns_of(self.definition, with_passed=bool(specs))
        try:
            if self.format == "parquet":
                with atomic_output(self.path, binary=True) as fh:
                    _write_parquet(fh, rows, columns, self._meta(specs))
            else:
                write_table(self.path, {name: [_csv_value(kind, row[name]) for row in rows]
                                        for name, kind, _ in columns},
                            comments=[f"{key}: {value}" for key, value in
                                      self._meta(specs).items()])
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._in_output, self._in_journal = set(self.rows), set()
        self._remove_journal()
        self._created = False
        return rows

    def _meta(self, specs: Sequence[SpecLine]) -> dict[str, str]:
        return {META_VERSION: __version__, META_DEFINITION: self.definition.to_json(),
                META_SPECS: json.dumps([spec.text for spec in specs])}


def _cell(kind: type, text: str):
    """A CSV cell back as a value of ``kind``."""
    if kind is str:
        return text
    if kind is bool:
        return text.strip() not in ("", "0")
    if kind is int:
        return int(text)
    return float(text) if text.strip() else math.nan


def _csv_value(kind: type, value):
    return value if kind in (str, bool, int) else float(value)


def _write_parquet(sink, rows: Sequence[dict], columns, meta: Mapping[str, str]) -> None:
    """Write the rows as Parquet to ``sink`` (a path or a binary file object)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    types = {int: pa.int64(), float: pa.float64(), bool: pa.bool_(), str: pa.string()}
    schema = pa.schema([pa.field(name, types[kind], metadata={"unit": unit} if unit else None)
                        for name, kind, unit in columns],
                       metadata={k: v for k, v in meta.items()})
    table = pa.Table.from_pylist([{name: row[name] for name, _, _ in columns} for row in rows],
                                 schema=schema)
    pq.write_table(table, sink)


def read_results(path: Path) -> tuple[dict[str, str], list[dict]]:
    """The metadata and rows of a sweep result file (Parquet or CSV).

    Returns
    -------
    meta : dict of str to str
        The metadata (:data:`META_DEFINITION`, :data:`META_VERSION`, :data:`META_SPECS`);
        empty for a file that no sweep wrote.
    rows : list of dict
        One dict per row, values typed as the columns (int, float, bool, str).

    Raises
    ------
    OutputError
        If the file cannot be read, or is a CSV whose sweep definition cannot be read.
    """
    path = Path(path)
    if output_format(path) == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise OutputError(f"{path} is not a readable Parquet file ({exc})") from None
        meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
        return meta, table.to_pylist()
    try:
        comments, header, cells = read_records(path)
    except RunLogError as exc:
        raise OutputError(str(exc)) from None
    meta = dict(line.split(": ", 1) for line in comments if ": " in line)
    if META_DEFINITION not in meta:
        return meta, []
    try:
        definition = SweepDefinition.from_dict(json.loads(meta[META_DEFINITION]))
        kinds = {name: kind for name, kind, _ in columns_of(definition, PASSED in header)}
        return meta, [{name: _cell(kinds.get(name, float), cell)
                       for name, cell in zip(header, row)} for row in cells]
    except ValueError as exc:  # bad JSON, definition or cell
        raise OutputError(f"{path}: {exc}") from None
