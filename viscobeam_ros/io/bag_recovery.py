"""Repair of a bag after a crash, a kill or a full disk (``viscobeam bag-recover``).

:func:`recover` plays the role of ``ros2 bag reindex``: it reads every intact message of every
storage file of a bag, rewrites MCAP files that lack their summary or are damaged (through the
same :class:`~viscobeam_ros.io.bag_files.McapFile` the recorder writes with), opens sqlite3
files read-write (sqlite then applies or rolls back a left-over journal or WAL) and copies the
readable rows of a corrupt one, and writes a ``metadata.yaml`` that counts what the files hold.
What it keeps and what it reports: docs/recording.md.
"""

from __future__ import annotations

import os
import re
import shutil
import sqlite3
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from ..model.parameters import ParameterError
from .bag_files import (LOST_KEY, MCAP_MAGIC, MCAP_PROVISIONAL_END, MCAP_RECORD_PREFIX,
                        METADATA_KEY, METADATA_NAME, SQLITE_JOURNAL_MODE, STORAGES, BagFileInfo,
                        McapFile, MessageSpan, Sqlite3File, TopicInfo, bag_metadata,
                        fsync_path, metadata_text, temporary_metadata, write_metadata)
from .bags import RESERVE_NAME
from .config import read_yaml_text
from .files import MAX_METADATA_BYTES, read_input_text

#: Suffix given to a damaged original that :func:`recover` replaced (kept unless asked not).
DAMAGED_SUFFIX = ".damaged"
#: Suffix of a file that :func:`recover` is writing (renamed over the original when done).
RECOVERING_SUFFIX = ".recovering"
#: MCAP record opcodes a file may hold at its top level (MCAP specification).
MCAP_OPCODES = frozenset(int(op) for op in Opcode)
#: Bytes of an MCAP footer record (prefix, summary start, summary offset start, CRC).
MCAP_FOOTER_SIZE = MCAP_RECORD_PREFIX + 20
#: Messages that :func:`recover` copies between two commits of a rewritten file.
RECOVER_COMMIT_MESSAGES = 10_000
#: Row ids that :func:`recover` reads from a damaged database per query.
SALVAGE_BATCH = 1000
#: Bytes of the sqlite3 file header, its magic, and the page size its value 1 stands for.
SQLITE_HEADER_SIZE = 100
SQLITE_MAGIC = b"SQLite format 3\x00"
SQLITE_MAX_PAGE_SIZE = 65536
#: Fewest bytes a message row takes in a database (bounds the ids of a damaged one).
SQLITE_MIN_ROW_SIZE = 16
#: Errors of a damaged MCAP record while it is parsed.
MCAP_READ_ERRORS = (McapError, ValueError, struct.error, EOFError, KeyError)
_NS = 1_000_000_000

#: ``on_message(topic_id, log_time_ns, data, publish_time_ns)`` of a file being read.
OnMessage = Callable[[int, int, bytes, int], None]


class RecoveryError(ValueError):
    """A path cannot be recovered as a bag (the message says why)."""


@dataclass(frozen=True)
class FileRecovery:
    """What :func:`recover` found in, and did to, one storage file.

    Attributes
    ----------
    path : Path
        The storage file (after recovery).
    message_count : int
        Messages it holds now.
    starting_time_ns, duration_ns : int
        First timestamp and ``last - first`` of those messages, ns (0, 0 if none).
    topic_counts : dict of str to int
        Messages per topic.
    damage : str
        What was wrong (``""``: nothing).
    action : str
        What was done.
    kept_as : Path or None
        Where the damaged original was kept (``None``: not kept, or nothing was lost).
    """

    path: Path
    message_count: int
    starting_time_ns: int
    duration_ns: int
    topic_counts: dict[str, int]
    damage: str
    action: str
    kept_as: Path | None = None

    def info(self) -> BagFileInfo:
        """The file as the bag's metadata lists it."""
        return BagFileInfo(self.path, self.message_count, self.starting_time_ns,
                           self.duration_ns)


@dataclass(frozen=True)
class RecoveryReport:
    """The result of :func:`recover`.

    Attributes
    ----------
    path : Path
        The bag directory (or lone storage file) recovered.
    files : tuple of FileRecovery
        Its storage files, in the order of the new ``metadata.yaml``.
    metadata_written : bool
        Whether ``metadata.yaml`` was written (not for a lone file).
    notes : tuple of str
        Other findings (unlisted or missing files, an unreadable old metadata file).
    """

    path: Path
    files: tuple[FileRecovery, ...]
    metadata_written: bool
    notes: tuple[str, ...] = ()

    @property
    def message_count(self) -> int:
        """Messages in the recovered files."""
        return sum(f.message_count for f in self.files)

    def format(self) -> str:
        """The report as lines of text (what ``viscobeam bag-recover`` prints)."""
        lines = [f"{self.path}: {self.message_count} messages in {len(self.files)} file"
                 f"{'s' if len(self.files) != 1 else ''}"]
        for item in self.files:
            span = (f", {item.starting_time_ns / _NS:.3f} s + {item.duration_ns / _NS:.3f} s"
                    if item.message_count else "")
            lines.append(f"  {item.path.name}: {item.message_count} messages{span}: "
                         f"{item.damage or 'intact'}; {item.action}"
                         + (f" (original kept as {item.kept_as.name})" if item.kept_as
                            else ""))
        lines += [f"  note: {note}" for note in self.notes]
        if self.metadata_written:
            lines.append(f"  {METADATA_NAME} written")
        return "\n".join(lines)


@dataclass
class _Found:
    """Content of one storage file as it is read: topics, messages per topic, times."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    span: MessageSpan = field(default_factory=MessageSpan)
    names: list[str] = field(default_factory=list)  # topic name of each span topic id

    def topic_id(self, topic: TopicInfo) -> int:
        if topic.name not in self.topics:
            self.topics[topic.name] = topic
            self.names.append(topic.name)
        return self.names.index(topic.name)

    def result(self, path: Path, damage: str, action: str,
               kept_as: Path | None = None) -> FileRecovery:
        info = self.span.info(path)
        counts = {name: self.span.counts.get(i, 0) for i, name in enumerate(self.names)}
        return FileRecovery(path, info.message_count, info.starting_time_ns, info.duration_ns,
                            counts, damage, action, kept_as)


def _parse_qos_text(text: str) -> list:
    """Offered QoS profiles from a channel's or a database's YAML string (``[]`` if bad)."""
    try:
        value = read_yaml_text(text, "offered_qos_profiles") if text else []
    except ParameterError:
        return []
    return value if isinstance(value, list) else []


# -- MCAP -----------------------------------------------------------------------------------
class _PrefixStream:
    """Read stream of the first ``end`` bytes of a file followed by ``tail``."""

    def __init__(self, stream, end: int, tail: bytes) -> None:
        self._stream, self._end, self._tail, self._pos = stream, end, tail, 0

    def read(self, size: int = -1) -> bytes:
        total = self._end + len(self._tail)
        size = total - self._pos if size is None or size < 0 else size
        chunks = []
        if self._pos < self._end and size:
            self._stream.seek(self._pos)
            chunks.append(self._stream.read(min(size, self._end - self._pos)))
        start = max(0, self._pos + sum(map(len, chunks)) - self._end)
        chunks.append(self._tail[start:start + size - sum(map(len, chunks))])
        data = b"".join(chunks)
        self._pos += len(data)
        return data


def _mcap_layout(path: Path) -> tuple[int, bool, str, bool]:
    """Where the intact data records of an MCAP file end, and what is wrong after them.

    Walks the top-level records by their length prefixes (no payload is read).

    Returns
    -------
    data_end : int
        Byte offset after the last complete data record.
    summary : bool
        Whether a complete footer follows with a summary section.
    damage : str
        ``""`` if the file ends with a valid footer, else what is wrong.
    cut : bool
        Whether bytes that may hold messages follow ``data_end`` (a cut or invalid record).
    """
    size = path.stat().st_size
    with open(path, "rb") as stream:
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            return 0, False, ("empty file" if not size else "no MCAP magic at the start"), \
                bool(size)
        pos = len(MCAP_MAGIC)
        while True:
            head = stream.read(MCAP_RECORD_PREFIX)
            if len(head) < MCAP_RECORD_PREFIX:
                return pos, False, (f"no footer: the file ends at byte {size}" if not head
                                    else f"record at byte {pos} cut at the end of the file"
                                    ), bool(head)
            opcode, length = struct.unpack("<BQ", head)
            if opcode not in MCAP_OPCODES:
                return pos, False, f"invalid record (opcode {opcode:#04x}) at byte {pos}", True
            if pos + MCAP_RECORD_PREFIX + length > size:
                return pos, False, (f"{Opcode(opcode).name} record at byte {pos} cut: "
                                    f"{length} bytes declared, "
                                    f"{size - pos - MCAP_RECORD_PREFIX} present"), True
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                break
            stream.seek(length, os.SEEK_CUR)
            pos += MCAP_RECORD_PREFIX + length
        end_size = MCAP_FOOTER_SIZE + len(MCAP_MAGIC)
        if size - end_size < pos:
            return pos, False, "no footer after the data end", False
        stream.seek(size - end_size)
        end = stream.read()
    opcode, length, summary_start = struct.unpack("<BQQ", end[:17])
    if (opcode, length) != (Opcode.FOOTER, 20) or end[-len(MCAP_MAGIC):] != MCAP_MAGIC:
        return pos, False, "no valid footer after the data (summary section damaged)", False
    return pos, bool(summary_start), "", False


def _channel_topic(channel, schemas: Mapping[int, object]) -> TopicInfo:
    """The topic of an MCAP channel record (rosbag2's channel metadata)."""
    schema = schemas.get(channel.schema_id)
    return TopicInfo(channel.topic, schema.name if schema else "",
                     schema.data.decode("utf-8", "replace") if schema else "",
                     channel.metadata.get("topic_type_hash", ""),
                     _parse_qos_text(channel.metadata.get("offered_qos_profiles", "")))


def _read_mcap(path: Path, end: int, found: _Found, on_message: OnMessage) -> str:
    """Read the records of ``path`` up to byte ``end`` into ``found``; return the damage.

    ``on_message`` gets every message; reading stops at the first record that does not
    parse or fails its CRC (a chunk is kept whole or not at all).
    """
    schemas: dict[int, object] = {}
    channels: dict[int, int] = {}
    skipped = 0
    if not end:
        return ""  # not even the magic: nothing to read
    with open(path, "rb") as stream:
        reader = StreamReader(_PrefixStream(stream, end, MCAP_PROVISIONAL_END),
                              validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = found.topic_id(_channel_topic(record, schemas))
                elif isinstance(record, Message):
                    if record.channel_id not in channels:
                        skipped += 1
                        continue
                    topic_id = channels[record.channel_id]
                    found.span.add(topic_id, record.log_time)
                    on_message(topic_id, record.log_time, record.data, record.publish_time)
        except MCAP_READ_ERRORS as exc:
            return f"unreadable record in the data ({type(exc).__name__}: {exc})"
    return f"{skipped} messages of undeclared channels skipped" if skipped else ""


def _summary_content(path: Path) -> _Found | None:
    """Topics and counts of a complete MCAP file from its summary (``None``: unusable)."""
    with open(path, "rb") as stream:
        try:
            summary = make_reader(stream).get_summary()
        except MCAP_READ_ERRORS:
            return None
    if summary is None or summary.statistics is None:
        return None
    found, stats = _Found(), summary.statistics
    ids = {cid: found.topic_id(_channel_topic(channel, summary.schemas))
           for cid, channel in summary.channels.items()}
    for cid, count in stats.channel_message_counts.items():
        if cid in ids:
            found.span.counts[ids[cid]] = count
    if stats.message_count:
        found.span.start_ns, found.span.end_ns = stats.message_start_time, stats.message_end_time
    return found


def _free_name(path: Path) -> Path:
    """``path`` if free, else ``path.1``, ``path.2``, ..."""
    candidate, index = path, 0
    while candidate.exists():
        index += 1
        candidate = path.with_name(f"{path.name}.{index}")
    return candidate


def _replace_original(path: Path, new: Path, keep: bool) -> Path | None:
    """Put ``new`` in the place of ``path``; keep the original as ``<path>.damaged``."""
    kept = None
    if keep:
        kept = _free_name(path.with_name(path.name + DAMAGED_SUFFIX))
        os.replace(path, kept)
    os.replace(new, path)
    fsync_path(path.parent)
    return kept


def _file_metadata(path: Path, storage: str, found: _Found) -> str:
    """``serialized_metadata`` of a rewritten file: a one-file bag of its content."""
    topics = [found.topics[name] for name in found.names]
    counts = [found.span.counts.get(i, 0) for i in range(len(topics))]
    return metadata_text(bag_metadata(storage, [found.span.info(path)], topics, counts, None))


def _recover_mcap(path: Path, keep_damaged: bool) -> tuple[FileRecovery, _Found]:
    """Recover one MCAP file (see :func:`recover`)."""
    data_end, has_summary, damage, cut = _mcap_layout(path)
    if has_summary:
        found = _summary_content(path)
        if found is not None:
            return found.result(path, "", "complete (summary present): left as it is"), found
        damage = "summary unreadable"
    tmp = _free_name(path.with_name(path.name + RECOVERING_SUFFIX))
    found, out = _Found(), McapFile(tmp, sync=False)
    registered: set[int] = set()

    def copy(topic_id: int, stamp_ns: int, data: bytes, publish_ns: int) -> None:
        if topic_id not in registered:
            registered.add(topic_id)
            out.add_topic(topic_id, found.topics[found.names[topic_id]])
        out.write(topic_id, stamp_ns, data, publish_ns)
        if found.span.count % RECOVER_COMMIT_MESSAGES == 0:
            out.commit()

    try:
        read_damage = _read_mcap(path, data_end, found, copy)
        for topic_id in range(len(found.names)):  # channels that carried no message
            if topic_id not in registered:
                out.add_topic(topic_id, found.topics[found.names[topic_id]])
        out.finish(_file_metadata(path, "mcap", found))
    except BaseException:
        out.rollback()
        tmp.unlink(missing_ok=True)
        raise
    damage = "; ".join(d for d in (damage or "no summary (the provisional end of an open or "
                                   "stopped recording)", read_damage) if d)
    kept = _replace_original(path, tmp, keep_damaged and (cut or bool(read_damage)))
    return found.result(path, damage, "rewritten with summary and indexes", kept), found


# -- sqlite3 --------------------------------------------------------------------------------
def _db3_topics(conn: sqlite3.Connection) -> dict[int, TopicInfo]:
    """Topics of a rosbag2 database by id (definitions if it has ``message_definitions``)."""
    tables = {row[0] for row in conn.execute("SELECT name FROM sqlite_master "
                                             "WHERE type = 'table'")}
    definitions = dict(conn.execute("SELECT topic_type, encoded_message_definition FROM "
                                    "message_definitions")) \
        if "message_definitions" in tables else {}
    columns = {row[1] for row in conn.execute("PRAGMA table_info(topics)")}
    hashes = "type_description_hash" if "type_description_hash" in columns else "''"
    return {tid: TopicInfo(name, msgtype, definitions.get(msgtype, ""), digest or "",
                           _parse_qos_text(qos or ""))
            for tid, name, msgtype, qos, digest in conn.execute(
                f"SELECT id, name, type, offered_qos_profiles, {hashes} FROM topics")}


def _recover_db3(path: Path, keep_damaged: bool) -> tuple[FileRecovery, _Found]:
    """Recover one sqlite3 file (see :func:`recover`)."""
    leftovers = [p.name for p in (path.with_name(path.name + "-journal"),
                                  path.with_name(path.name + "-wal"))
                 if p.exists() and p.stat().st_size]
    conn = sqlite3.connect(path, isolation_level=None)
    try:
        check = conn.execute("PRAGMA quick_check").fetchone()[0]
        if check != "ok":
            raise sqlite3.DatabaseError(check)
        topics = _db3_topics(conn)
        found = _Found()
        ids = {tid: found.topic_id(topic) for tid, topic in topics.items()}
        for tid, count, first, last in conn.execute(
                "SELECT topic_id, count(*), min(timestamp), max(timestamp) FROM messages "
                "GROUP BY topic_id"):
            if tid in ids:
                found.span.counts[ids[tid]] = count
                found.span.merge(MessageSpan({}, first, last))
        conn.execute(f"PRAGMA journal_mode={SQLITE_JOURNAL_MODE}")  # folds a WAL in
    except sqlite3.DatabaseError as exc:
        conn.close()
        return _salvage_db3(path, f"database damaged ({exc})", keep_damaged)
    finally:
        conn.close()
    if leftovers:
        return found.result(path, f"left-over {' and '.join(leftovers)} (interrupted)",
                            "journal applied by sqlite: the last complete transaction kept"
                            ), found
    return found.result(path, "", "committed rows: left as they are"), found


def _salvage_db3(path: Path, damage: str,
                 keep_damaged: bool) -> tuple[FileRecovery, _Found]:
    """Copy the readable topics and rows of a damaged database into a new one.

    Rows are read by id ranges of :data:`SALVAGE_BATCH`, a failing range id by id, so that
    only rows on damaged pages are lost.  A file shorter than its header says (cut) is read
    from a copy padded with zeros to that size (sqlite refuses the short file as a whole).
    """
    tmp = _free_name(path.with_name(path.name + RECOVERING_SUFFIX))
    padded = _padded_copy(path)
    conn = sqlite3.connect(f"file:{padded or path}?mode=ro", uri=True)
    found, out = _Found(), Sqlite3File(tmp, sync=False)
    try:
        try:
            topics = _db3_topics(conn)
        except sqlite3.DatabaseError as exc:
            topics, damage = {}, f"{damage}; topics unreadable ({exc})"
        for tid, topic in topics.items():
            found.topic_id(topic)
            out.add_topic(tid - 1, topic)
        lost = 0
        for tid, stamp, data in _salvage_rows(conn, path.stat().st_size):
            if tid is None:
                lost += 1
            elif tid in topics:
                out.write(tid - 1, stamp, data, stamp)
                found.span.add(found.names.index(topics[tid].name), stamp)
                if found.span.count % RECOVER_COMMIT_MESSAGES == 0:
                    out.commit()
        if lost:
            damage = f"{damage}; {lost} row ids unreadable"
        out.finish(_file_metadata(path, "sqlite3", found))
    except BaseException:
        out.rollback()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        conn.close()
        if padded:
            padded.unlink(missing_ok=True)
    kept = _replace_original(path, tmp, keep_damaged)
    return found.result(path, damage, "readable rows copied into a new database", kept), found


def _padded_copy(path: Path) -> Path | None:
    """A copy of a database cut short, padded to its header's size (``None`` if not cut)."""
    with open(path, "rb") as stream:
        header = stream.read(SQLITE_HEADER_SIZE)
    if len(header) < SQLITE_HEADER_SIZE or not header.startswith(SQLITE_MAGIC):
        return None
    page_size = int.from_bytes(header[16:18], "big")
    page_size = SQLITE_MAX_PAGE_SIZE if page_size == 1 else page_size
    expected = int.from_bytes(header[28:32], "big") * page_size
    size = path.stat().st_size
    if expected <= size:
        return None
    copy = _free_name(path.with_name(path.name + RECOVERING_SUFFIX + ".padded"))
    shutil.copyfile(path, copy)
    with open(copy, "r+b") as stream:
        stream.truncate(expected)
    return copy


def _salvage_rows(conn: sqlite3.Connection, file_size: int):
    """``(topic_id, timestamp, data)`` of every readable row; ``(None, id, None)`` for an
    id whose row could not be read (ids up to ``max(id)``, or a bound from the file size)."""
    try:
        last = conn.execute("SELECT max(id) FROM messages").fetchone()[0] or 0
    except sqlite3.DatabaseError:
        last = file_size // SQLITE_MIN_ROW_SIZE
    query = "SELECT topic_id, timestamp, data FROM messages WHERE id >= ? AND id < ? " \
            "ORDER BY id"
    for first in range(1, last + 1, SALVAGE_BATCH):
        try:
            yield from conn.execute(query, (first, first + SALVAGE_BATCH)).fetchall()
            continue
        except sqlite3.DatabaseError:
            pass
        for row_id in range(first, min(first + SALVAGE_BATCH, last + 1)):
            try:
                yield from conn.execute(query, (row_id, row_id + 1)).fetchall()
            except sqlite3.DatabaseError:
                yield None, row_id, None


_RECOVER = {STORAGES["mcap"]: _recover_mcap, STORAGES["sqlite3"]: _recover_db3}


# -- bags -----------------------------------------------------------------------------------
def _split_index(path: Path) -> tuple[str, int, str]:
    """Sort key of a storage file: stem without ``_<k>``, ``k``, name."""
    match = re.fullmatch(r"(.*)_(\d+)", path.stem)
    return (match[1], int(match[2]), path.name) if match else (path.stem, -1, path.name)


def _old_metadata(directory: Path) -> tuple[dict, str]:
    """The bag's old ``rosbag2_bagfile_information`` (``{}`` if none) and a note."""
    meta = directory / METADATA_NAME
    if not meta.exists():
        return {}, f"no {METADATA_NAME}: rebuilt from the files"
    try:
        info = read_yaml_text(read_input_text(meta, "bag metadata file", MAX_METADATA_BYTES),
                              str(meta))
        return dict(info[METADATA_KEY]), ""
    except (OSError, UnicodeDecodeError, ParameterError, TypeError, KeyError,
            ValueError) as exc:
        return {}, f"old {METADATA_NAME} unreadable ({type(exc).__name__}): rebuilt"


def recorded_losses(directory: str | Path) -> str:
    """What the recorder wrote into bag ``directory``'s metadata as lost before the bag
    (``custom_data`` :data:`~viscobeam_ros.io.bag_files.LOST_KEY`, ``"/a 3, /b 1"``);
    ``""``: nothing lost, or no readable ``metadata.yaml``."""
    custom = _old_metadata(Path(directory))[0].get("custom_data")
    return str(custom.get(LOST_KEY, "")) if isinstance(custom, dict) else ""


def recover(path: str | Path, keep_damaged: bool = True) -> RecoveryReport:
    """Make a bag (or a lone ``.mcap``/``.db3`` file) readable again: ``bag-recover``.

    Parameters
    ----------
    path : str or Path
        Bag directory, or one storage file (then no ``metadata.yaml`` is written).
    keep_damaged : bool, optional
        Keep a damaged original next to its replacement as ``<name>.damaged`` (default); a
        rewrite that loses nothing (an MCAP file that only lacks its summary) replaces the
        original in any case.

    Returns
    -------
    RecoveryReport

    Raises
    ------
    RecoveryError
        If ``path`` is no bag directory or storage file, holds no storage file, or mixes
        storages.
    OSError
        If a file cannot be read or written (e.g. a disk still full; the bag is left as it
        was, no half-written file remains).

    Notes
    -----
    Per MCAP file: the top-level records are walked by their length prefixes up to the first
    cut or invalid one; a file with a valid footer and summary is left as it is (its summary
    gives the counts); any other is read with ``mcap``'s ``StreamReader`` (CRCs checked, up
    to the first record that fails) and rewritten into ``<name>.recovering``, then renamed
    over the original.  Per sqlite3 file: opened read-write, so that sqlite applies a
    left-over WAL or rolls back an interrupted transaction from its hot journal, then checked
    (``quick_check``) and counted; a corrupt database has its readable rows copied into a new
    one.  Then ``metadata.yaml`` is written from the files' real content, in the old
    metadata's file order (unlisted files follow by split index), with its ``custom_data``
    and the topics it listed.
    """
    path = Path(path)
    if path.is_file():
        if path.suffix not in _RECOVER:
            raise RecoveryError(f"{path}: not a storage file (.mcap or .db3)")
        return RecoveryReport(path, (_RECOVER[path.suffix](path, keep_damaged)[0],), False)
    if not path.is_dir():
        raise RecoveryError(f"{path}: no such bag directory or storage file")
    old, note = _old_metadata(path)
    notes = [note] if note else []
    found = {p.name: p for p in path.iterdir() if p.is_file() and p.suffix in _RECOVER}
    listed = [name for name in old.get("relative_file_paths") or () if isinstance(name, str)]
    notes += [f"{name} listed in the old metadata is missing" for name in listed
              if name not in found]
    order = [name for name in listed if name in found]
    order += [p.name for p in sorted(found.values(), key=_split_index) if p.name not in order]
    suffixes = {Path(name).suffix for name in order}
    if not order:
        raise RecoveryError(f"{path}: no storage file (.mcap or .db3) to recover")
    if len(suffixes) > 1:
        raise RecoveryError(f"{path}: mixes storages ({', '.join(sorted(suffixes))})")
    results = [_RECOVER[found[name].suffix](found[name], keep_damaged) for name in order]
    topics: dict[str, TopicInfo] = {}
    counts: dict[str, int] = {}
    for _, content in results:  # the files' own descriptions first
        for topic_id, name in enumerate(content.names):
            topics.setdefault(name, content.topics[name])
            counts[name] = counts.get(name, 0) + content.span.counts.get(topic_id, 0)
    for item in old.get("topics_with_message_count") or ():  # then topics without messages
        meta = item.get("topic_metadata") or {} if isinstance(item, dict) else {}
        if isinstance(meta, dict) and meta.get("name") and meta["name"] not in topics:
            topics[meta["name"]] = TopicInfo(str(meta["name"]), str(meta.get("type", "")), "",
                                             str(meta.get("type_description_hash", "")),
                                             list(meta.get("offered_qos_profiles") or []))
            counts[meta["name"]] = 0
    (suffix,) = suffixes
    storage = next(name for name, ext in STORAGES.items() if ext == suffix)
    files = tuple(item for item, _ in results)
    custom = old.get("custom_data")
    write_metadata(path, bag_metadata(storage, [f.info() for f in files], list(topics.values()),
                                      [counts[n] for n in topics],
                                      custom if isinstance(custom, dict) else None),
                   sync=True)
    for leftover in (path / RESERVE_NAME, *temporary_metadata(path),
                     *path.glob(f"*{RECOVERING_SUFFIX}*")):
        leftover.unlink(missing_ok=True)
    return RecoveryReport(path, files, True, tuple(notes))
