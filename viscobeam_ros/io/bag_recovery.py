"""Repair of a bag after a crash, a kill or a full disk (``viscobeam bag-recover``).

:func:`recover` plays the role of ``ros2 bag reindex``: it reads every intact message of every
storage file of a bag (MCAP chunks checked by their CRCs, a cut chunk read as far as it goes),
rewrites MCAP files that lack their summary or are damaged (through the same
:class:`~viscobeam_ros.io.bag_files.McapFile` the recorder writes with), opens sqlite3 files
read-write (sqlite then applies or rolls back a left-over journal or WAL) and copies the
readable rows of a corrupt one, refuses files that are no bag, and writes a ``metadata.yaml``
that counts what the files hold.  What it keeps and what it reports: docs/recording.md.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import sqlite3
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd, Footer,
                          Header, Message, Metadata, MetadataIndex, Schema,
                          Statistics, SummaryOffset)

from ..model.parameters import ParameterError
from .bag_files import (LOST_KEY, MCAP_MAGIC, MCAP_RECORD_PREFIX,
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
#: Bytes of an MCAP footer's fields before its CRC (summary start, summary offset start),
#: which the CRC covers with the summary section and the footer's prefix.
MCAP_FOOTER_CRC_AT = 16
#: Bytes of an MCAP chunk record's fields before its compression string: message start and
#: end time, uncompressed size, uncompressed CRC, the string's length.
MCAP_CHUNK_HEAD = 8 + 8 + 8 + 4 + 4
#: Bytes of the length of a chunk's records, after the compression string.
MCAP_CHUNK_RECORDS_LENGTH = 8
#: Compressions of an MCAP chunk (MCAP specification; ``""``: none).
MCAP_COMPRESSIONS = ("", "zstd", "lz4")
#: Records an MCAP chunk may hold (MCAP specification).
MCAP_CHUNK_OPCODES = frozenset((Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE))
#: Bytes of an MCAP message record's fields before its data (channel id, sequence, log
#: time, publish time), and the offset of its log time.
MCAP_MESSAGE_HEAD = 2 + 4 + 8 + 8
MCAP_MESSAGE_LOG_TIME_AT = 2 + 4
#: The ``mcap.records`` class of each top-level record but the chunk (read by its head) and
#: the message index (read as an array).
MCAP_RECORD_CLASSES = {Opcode.HEADER: Header, Opcode.FOOTER: Footer, Opcode.SCHEMA: Schema,
                       Opcode.CHANNEL: Channel, Opcode.MESSAGE: Message,
                       Opcode.CHUNK_INDEX: ChunkIndex,
                       Opcode.ATTACHMENT: Attachment,
                       Opcode.ATTACHMENT_INDEX: AttachmentIndex,
                       Opcode.STATISTICS: Statistics, Opcode.METADATA: Metadata,
                       Opcode.METADATA_INDEX: MetadataIndex,
                       Opcode.SUMMARY_OFFSET: SummaryOffset, Opcode.DATA_END: DataEnd}
#: Offset of a message index record's entries (after the channel id and their length) and
#: bytes of one entry (log time, offset).
MCAP_INDEX_ENTRIES_AT = 2 + 4
MCAP_INDEX_ENTRY = 16
#: Bytes searched at a time for the next intact chunk after damage in an MCAP data section.
RESYNC_BLOCK = 1024 * 1024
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
@dataclass(frozen=True)
class _ChunkHead:
    """The fields of an MCAP chunk record before its records (MCAP specification)."""

    start_ns: int
    end_ns: int
    size: int  # uncompressed bytes of the records
    crc: int  # CRC-32 of the uncompressed records (0: none)
    compression: str
    records_at: int  # offset of the records in the record's body


def _chunk_head(body: bytes, length: int) -> _ChunkHead | None:
    """The head of a chunk record from the first bytes of its ``body`` (``length`` bytes
    declared by its prefix); ``None`` if they are too few or do not fit together."""
    if len(body) < MCAP_CHUNK_HEAD:
        return None
    start, end, size, crc, name_length = struct.unpack_from("<QQQII", body)
    records_at = MCAP_CHUNK_HEAD + name_length + MCAP_CHUNK_RECORDS_LENGTH
    if name_length > max(map(len, MCAP_COMPRESSIONS)) or len(body) < records_at:
        return None
    compression = bytes(body[MCAP_CHUNK_HEAD:MCAP_CHUNK_HEAD + name_length]).decode("latin-1")
    (records_length,) = struct.unpack_from("<Q", body, records_at - MCAP_CHUNK_RECORDS_LENGTH)
    if compression not in MCAP_COMPRESSIONS or records_at + records_length != length \
            or start > end:
        return None
    return _ChunkHead(start, end, size, crc, compression, records_at)


def _decompressed(head: _ChunkHead, data: bytes) -> bytes:
    """The records of a chunk from its compressed bytes, or from the first of them as far as
    the stream decompresses (zstd and lz4 frames decode block by block).

    Raises
    ------
    ValueError
        If the bytes do not decompress.
    """
    if not head.compression:
        return bytes(data)
    try:
        if head.compression == "zstd":
            return zstandard.ZstdDecompressor().decompressobj().decompress(data)
        return lz4.frame.LZ4FrameDecompressor().decompress(data)
    except (zstandard.ZstdError, RuntimeError) as exc:  # lz4 raises RuntimeError
        raise ValueError(f"{head.compression} data that do not decompress ({exc})") from None


def _inner_records(data: bytes) -> tuple[list[tuple[int, memoryview]], bool]:
    """The complete records ``(opcode, body)`` at the start of a chunk's uncompressed
    records, and whether they take all of ``data``."""
    records, pos, view = [], 0, memoryview(data)
    while pos + MCAP_RECORD_PREFIX <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + MCAP_RECORD_PREFIX + length
        if end > len(data):
            break
        records.append((opcode, view[pos + MCAP_RECORD_PREFIX:end]))
        pos = end
    return records, pos == len(data)


def _plausible(records, head: _ChunkHead) -> int:
    """How many of the first ``records`` of a chunk whose CRC cannot be checked (it is cut)
    are plausible: schema, channel and message records only, each message stamped within
    the chunk's time range.  Damage in the chunk breaks this within a record or two."""
    for index, (opcode, body) in enumerate(records):
        if opcode not in MCAP_CHUNK_OPCODES:
            return index
        if opcode == Opcode.MESSAGE:
            if len(body) < MCAP_MESSAGE_HEAD:
                return index
            (stamp,) = struct.unpack_from("<Q", body, MCAP_MESSAGE_LOG_TIME_AT)
            if not head.start_ns <= stamp <= head.end_ns:
                return index
    return len(records)


def _message_count(records) -> int:
    return sum(opcode == Opcode.MESSAGE for opcode, _ in records)


def _parse(record_class, body: bytes):
    """An ``mcap.records`` record read from its body."""
    stream = ReadDataStream(io.BytesIO(body))
    return record_class.read(stream, len(body)) if record_class is Message \
        else record_class.read(stream)


def _channel_topic(channel, schemas: Mapping[int, object]) -> TopicInfo:
    """The topic of an MCAP channel record (rosbag2's channel metadata)."""
    schema = schemas.get(channel.schema_id)
    return TopicInfo(channel.topic, schema.name if schema else "",
                     schema.data.decode("utf-8", "replace") if schema else "",
                     channel.metadata.get("topic_type_hash", ""),
                     _parse_qos_text(channel.metadata.get("offered_qos_profiles", "")))


@dataclass
class _Copier:
    """Where the messages of an MCAP file being read go: ``found`` counts them and their
    topics, ``on_message`` gets each; channels are the file's own, or the summary's
    (``fallback``) for a channel whose record was in a chunk that is lost."""

    found: _Found
    on_message: OnMessage
    fallback: "_McapScan"
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, int] = field(default_factory=dict)  # channel id -> topic id
    skipped: int = 0  # messages of channels declared nowhere
    unreadable: int = 0  # records that do not parse

    def record(self, opcode: int, body: bytes) -> None:
        """Read one schema, channel or message record (any other is ignored; one that does
        not parse is counted in :attr:`unreadable`)."""
        try:
            self._record(opcode, body)
        except MCAP_READ_ERRORS:
            self.unreadable += 1

    def _record(self, opcode: int, body: bytes) -> None:
        if opcode == Opcode.SCHEMA:
            schema = _parse(Schema, body)
            self.schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            self.channel(_parse(Channel, body), self.schemas)
        elif opcode == Opcode.MESSAGE:
            message = _parse(Message, body)
            topic_id = self.channels.get(message.channel_id)
            if topic_id is None and message.channel_id in self.fallback.channels:
                topic_id = self.channel(self.fallback.channels[message.channel_id],
                                        self.fallback.schemas)
            if topic_id is None:
                self.skipped += 1
                return
            self.found.span.add(topic_id, message.log_time)
            self.on_message(topic_id, message.log_time, message.data, message.publish_time)

    def channel(self, channel: Channel, schemas: Mapping[int, Schema]) -> int:
        """Register ``channel`` (its schema from ``schemas``); its topic id."""
        topic_id = self.found.topic_id(_channel_topic(channel, schemas))
        self.channels[channel.id] = topic_id
        return topic_id

    def finish(self) -> None:
        """Register the summary's channels that no record of the data declared."""
        for cid, channel in self.fallback.channels.items():
            if cid not in self.channels:
                self.channel(channel, self.fallback.schemas)


@dataclass
class _LostChunk:
    """A chunk that fails its check, until its message indexes (which follow it) are read."""

    pos: int
    head: _ChunkHead | None  # None: its header is damaged
    reason: str
    counted: int  # message records found in it by their length prefixes
    counted_all: bool  # whether those prefixes spanned all of its records
    indexed: int | None = None  # messages its message indexes list

    def text(self) -> str:
        count = (f"{self.indexed}" if self.indexed is not None
                 else f"{self.counted}" if self.counted_all else f"at least {self.counted}")
        span = (f" ({self.head.start_ns / _NS:.3f} s to {self.head.end_ns / _NS:.3f} s)"
                if self.head else "")
        return f"{count} messages in chunk at byte {self.pos} lost: {self.reason}{span}"


class _McapScan:
    """One pass over the top-level records of an MCAP file (see :func:`recover`'s Notes).

    Parameters
    ----------
    path : Path
        The file.
    copier : _Copier, optional
        Gets every record of the data that is kept; without it the records are only checked.

    Attributes
    ----------
    damage : list of str
        What is wrong, in file order.
    lost : bool
        Whether bytes of the data section are dropped (the original is kept then).
    complete : bool
        Whether every record checked and a footer with a summary (its CRC checked) ends the
        file: it can be left as it is.
    schemas, channels : dict
        Schema and channel records of the summary section, by id.
    statistics : mcap.records.Statistics or None
        The summary's statistics record.
    """

    def __init__(self, path: Path, copier: _Copier | None = None) -> None:
        self.path, self.copier = path, copier
        self.damage: list[str] = []
        self.lost = False
        self.complete = False
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.statistics: Statistics | None = None
        self._lost_chunk: _LostChunk | None = None
        self._last_chunk: _ChunkHead | None = None  # the head of the last intact chunk
        self._summary_start = 0  # byte after the data end record (0: not reached)
        self._crc = 0  # CRC-32 of the data section read so far, then of the summary section

    def run(self) -> "_McapScan":
        """Walk the file; returns ``self``."""
        size = self.path.stat().st_size
        with open(self.path, "rb") as stream:
            magic = stream.read(len(MCAP_MAGIC))
            if magic != MCAP_MAGIC:  # empty, or cut in the magic (others are no MCAP)
                self._note("empty file" if not size else "cut in its magic", lost=bool(size))
                return self
            self._crc = zlib.crc32(magic)
            pos = len(MCAP_MAGIC)
            while pos is not None:
                pos = self._step(stream, pos, size)
        self._flush()
        return self

    def _note(self, text: str, lost: bool) -> None:
        self.damage.append(text)
        self.lost = self.lost or lost

    def _flush(self) -> None:
        """Report the chunk that failed its check, now that its indexes were read."""
        self._last_chunk = None
        if self._lost_chunk is not None:
            self._note(self._lost_chunk.text(), lost=True)
            self._lost_chunk = None

    def _step(self, stream, pos: int, size: int) -> int | None:
        """Read the record at ``pos``; the position of the next (``None``: the end)."""
        stream.seek(pos)
        prefix = stream.read(MCAP_RECORD_PREFIX)
        in_summary = bool(self._summary_start)
        if len(prefix) < MCAP_RECORD_PREFIX:
            self._flush()
            self._note(f"no footer: the file ends at byte {size}" if not prefix
                       else f"record at byte {pos} cut at the end of the file",
                       lost=bool(prefix) and not in_summary)
            return None
        opcode, length = struct.unpack("<BQ", prefix)
        end = pos + MCAP_RECORD_PREFIX + length
        if opcode in MCAP_OPCODES and end <= size:
            body = stream.read(length)
            if opcode == Opcode.FOOTER:
                self._footer(stream, pos, prefix, body)
                return None
            if opcode == Opcode.DATA_END and not self._summary_start:
                self._data_end(body, end)
                return end
            self._crc = zlib.crc32(body, zlib.crc32(prefix, self._crc))
            try:
                self._record(pos, opcode, body)
            except MCAP_READ_ERRORS as exc:
                self._note(f"unreadable {Opcode(opcode).name} record at byte {pos} "
                           f"({type(exc).__name__}: {exc})", lost=not self._summary_start)
            return end
        self._flush()
        what = (f"{Opcode(opcode).name} record at byte {pos} cut: {length} bytes declared, "
                f"{size - pos - MCAP_RECORD_PREFIX} present" if opcode in MCAP_OPCODES
                else f"invalid record (opcode {opcode:#04x}) at byte {pos}")
        if in_summary:  # the data are intact: the summary is rewritten
            self._note(f"summary section damaged: {what}", lost=False)
            return None
        resume = _next_chunk(stream, pos + 1, size)
        if resume is not None:
            self._note(f"{what}: bytes {pos} to {resume} unreadable (reading resumed at the "
                       f"chunk there)", lost=True)
            return resume
        stream.seek(pos + MCAP_RECORD_PREFIX)
        body = stream.read() if opcode == Opcode.CHUNK else b""
        head = _chunk_head(body, length) if body else None
        self._note(what if head is None else f"{what}; {self._cut_chunk(head, body)}",
                   lost=True)
        return None

    def _data_end(self, body: bytes, end: int) -> None:
        """Check the data section's CRC (if the writer stored one); the summary follows."""
        self._flush()
        expected = _parse(DataEnd, body).data_section_crc
        if expected and expected != self._crc and not self.damage:
            self._note("data section CRC mismatch (outside the chunks, which pass theirs)",
                       lost=True)
        self._summary_start, self._crc = end, 0

    def _record(self, pos: int, opcode: int, body: bytes) -> None:
        """Check and pass on one complete top-level record (not the footer, not the data
        end); every record is parsed, so that one a reader would fail on is found."""
        if opcode == Opcode.CHUNK and not self._summary_start:
            self._flush()
            self._chunk(pos, body)
            return
        record = _parse(MCAP_RECORD_CLASSES[opcode], body) if opcode in MCAP_RECORD_CLASSES \
            else None
        if self._summary_start:
            if isinstance(record, Schema):
                self.schemas[record.id] = record
            elif isinstance(record, Channel):
                self.channels[record.id] = record
            elif isinstance(record, Statistics):
                self.statistics = record
        elif opcode == Opcode.MESSAGE_INDEX:
            self._message_index(pos, body)
        elif self.copier is not None:
            self.copier.record(opcode, body)

    def _message_index(self, pos: int, body: bytes) -> None:
        """Count the messages of the lost chunk before message index ``body``, or check that
        it fits the intact chunk before it (a reader seeks by it).  Its entries (log time,
        offset: two little-endian uint64) are read as one array: 300,000 of them in ~10 ms,
        against ~0.2 s as ``mcap.records.MessageIndex``."""
        (length,) = struct.unpack_from("<I", body, MCAP_INDEX_ENTRIES_AT - 4)
        if MCAP_INDEX_ENTRIES_AT + length != len(body) or length % MCAP_INDEX_ENTRY:
            raise ValueError(f"{length} bytes of entries in a record of {len(body)}")
        entries = np.frombuffer(body, "<u8", offset=MCAP_INDEX_ENTRIES_AT).reshape(-1, 2)
        if self._lost_chunk is not None:
            self._lost_chunk.indexed = (self._lost_chunk.indexed or 0) + len(entries)
        elif self._last_chunk is not None and len(entries) and not (
                self._last_chunk.start_ns <= entries[:, 0].min()
                and entries[:, 0].max() <= self._last_chunk.end_ns
                and entries[:, 1].max() + MCAP_RECORD_PREFIX <= self._last_chunk.size):
            self._note(f"message index at byte {pos} does not fit its chunk (rewritten)",
                       lost=False)

    def _chunk(self, pos: int, body: bytes) -> None:
        """Check a complete chunk (decompresses, size, CRC) and pass on its records."""
        head = _chunk_head(body, len(body))
        if head is None:
            self._lost_chunk = _LostChunk(pos, None, "its header is damaged", 0, False)
            return
        data = b""
        try:
            data = _decompressed(head, memoryview(body)[head.records_at:])
            if len(data) != head.size:
                raise ValueError(f"{len(data)} bytes of records, {head.size} declared")
            if head.crc and zlib.crc32(data) != head.crc:
                raise ValueError("CRC mismatch")
        except ValueError as exc:
            records, whole = _inner_records(data)
            self._lost_chunk = _LostChunk(pos, head, str(exc), _message_count(records), whole)
            return
        self._last_chunk = head
        if self.copier is not None:  # (a check alone needs no records)
            self._pass_on(_inner_records(data)[0])

    def _cut_chunk(self, head: _ChunkHead, body: bytes) -> str:
        """Pass on the complete records of a chunk cut at the end of the file; what was
        kept."""
        try:
            data = _decompressed(head, memoryview(body)[head.records_at:])
        except ValueError as exc:
            return f"none of it kept: {exc}"
        records = _inner_records(data)[0]
        plausible = _plausible(records, head)
        self._pass_on(records[:plausible])
        kept = f"{_message_count(records[:plausible])} messages of it kept"
        if plausible == len(records):
            return kept
        return f"{kept}, the {len(records) - plausible} records after them implausible " \
               f"(damaged: dropped)"

    def _pass_on(self, records) -> None:
        if self.copier is not None:
            for opcode, body in records:
                self.copier.record(opcode, body)

    def _footer(self, stream, pos: int, prefix: bytes, body: bytes) -> None:
        """Check the footer (summary CRC, the magic after it): is the file complete?"""
        self._flush()
        footer = _parse(Footer, body)
        crc = zlib.crc32(body[:MCAP_FOOTER_CRC_AT], zlib.crc32(prefix, self._crc))
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            self._note("no MCAP magic after the footer", lost=False)
        elif not footer.summary_start:
            self._note("no summary (the provisional end of an open or stopped recording)",
                       lost=False)
        elif footer.summary_start != self._summary_start:
            self._note(f"the footer points at a summary at byte {footer.summary_start}, the "
                       f"data end at {self._summary_start}", lost=False)
        elif footer.summary_crc and footer.summary_crc != crc:
            self._note("summary section CRC mismatch", lost=False)
        self.complete = not self.damage


def _next_chunk(stream, start: int, size: int) -> int | None:
    """Byte offset of the first chunk record at or after ``start`` (``None``: none) whose
    head fits its length and whose records pass their CRC: where reading resumes after
    damage in the data section."""
    block_at = start
    while block_at < size:
        stream.seek(block_at)
        block = stream.read(RESYNC_BLOCK)
        hit = block.find(bytes([Opcode.CHUNK]))
        while hit >= 0:
            if _is_chunk(stream, block_at + hit, size):
                return block_at + hit
            hit = block.find(bytes([Opcode.CHUNK]), hit + 1)
        block_at += len(block)
    return None


def _is_chunk(stream, pos: int, size: int) -> bool:
    """Whether a complete chunk record that passes its checks starts at byte ``pos``."""
    stream.seek(pos)
    start = stream.read(MCAP_RECORD_PREFIX + MCAP_CHUNK_HEAD + max(map(len, MCAP_COMPRESSIONS))
                        + MCAP_CHUNK_RECORDS_LENGTH)
    if len(start) < MCAP_RECORD_PREFIX:
        return False
    length = struct.unpack_from("<Q", start, 1)[0]
    head = _chunk_head(start[MCAP_RECORD_PREFIX:], length)
    if head is None or pos + MCAP_RECORD_PREFIX + length > size:
        return False
    stream.seek(pos + MCAP_RECORD_PREFIX + head.records_at)
    try:
        data = _decompressed(head, stream.read(length - head.records_at))
    except ValueError:
        return False
    return len(data) == head.size and (not head.crc or zlib.crc32(data) == head.crc)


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
    check = _McapScan(path).run()
    if check.complete:
        found = _summary_content(path)
        if found is not None:
            return found.result(path, "", "complete (summary present, chunk CRCs checked): "
                                          "left as it is"), found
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
        copier = _Copier(found, copy, check)
        scan = _McapScan(path, copier).run()
        copier.finish()
        for topic_id in range(len(found.names)):  # channels that carried no message
            if topic_id not in registered:
                out.add_topic(topic_id, found.topics[found.names[topic_id]])
        out.finish(_file_metadata(path, "mcap", found))
    except BaseException:
        out.rollback()
        tmp.unlink(missing_ok=True)
        raise
    damage = scan.damage if scan.damage else ["summary unreadable"]
    if copier.skipped:
        damage.append(f"{copier.skipped} messages of undeclared channels skipped")
    if copier.unreadable:
        damage.append(f"{copier.unreadable} records of intact chunks unreadable, skipped")
    counted = check.statistics.message_count if check.statistics else 0
    if counted > found.span.count:
        damage.append(f"{counted - found.span.count} messages lost in all (the summary "
                      f"counts {counted})")
    lost = scan.lost or bool(copier.skipped or copier.unreadable)
    kept = _replace_original(path, tmp, keep_damaged and lost)
    return found.result(path, "; ".join(damage), "rewritten with summary and indexes",
                        kept), found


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


def _not_a_bag(path: Path) -> str:
    """Why storage file ``path`` is no file of its storage (``""``: it is one, maybe damaged,
    or it is empty or cut in its magic, as a crash may leave a file just created)."""
    with open(path, "rb") as stream:
        start = stream.read(len(SQLITE_MAGIC))
    mcap = path.suffix == STORAGES["mcap"]
    magic = MCAP_MAGIC if mcap else SQLITE_MAGIC
    if start.startswith(magic) if len(start) >= len(magic) else magic.startswith(start):
        return "" if mcap or len(start) < len(magic) else _not_rosbag2_database(path)
    return f"no {'MCAP magic' if mcap else 'sqlite3 header'} at its start"


def _not_rosbag2_database(path: Path) -> str:
    """Why sqlite3 database ``path`` is no rosbag2 file (``""``: it is one, or its tables
    cannot be read, which the salvage of a damaged database handles)."""
    try:
        conn = sqlite3.connect(f"file:{path}?immutable=1", uri=True)  # reads, writes nothing
    except sqlite3.Error:
        return ""
    try:
        tables = {row[0] for row in conn.execute("SELECT name FROM sqlite_master "
                                                 "WHERE type = 'table'")}
    except sqlite3.Error:
        return ""
    finally:
        conn.close()
    if tables and "messages" not in tables:
        return f"an sqlite3 database without rosbag2's messages table (it has " \
               f"{', '.join(sorted(tables))})"
    return ""


def _check_storage_files(paths) -> None:
    """Raise :class:`RecoveryError` for the first of ``paths`` that is no storage file
    (before anything is changed)."""
    for path in paths:
        reason = _not_a_bag(path)
        if reason:
            raise RecoveryError(f"{path} is not a rosbag2 storage file: {reason}; nothing "
                                f"was changed")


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
        If ``path`` is no bag directory or storage file, holds no storage file, mixes
        storages, or is (or holds) a file that is no storage file of its suffix: no MCAP
        magic, no sqlite3 header, a database without rosbag2's ``messages`` table (checked
        before anything is changed).
    OSError
        If a file cannot be read or written (e.g. a disk still full; the bag is left as it
        was, no half-written file remains).

    Notes
    -----
    Per MCAP file: the top-level records are walked by their length prefixes, each chunk
    decompressed and checked against its uncompressed size and CRC, the data section and the
    summary against their CRCs where the writer stored them.  A file in which everything
    checks and that ends with a footer and a summary is left as it is (its summary gives the
    counts).  Any other is read again and rewritten into ``<name>.recovering``, then renamed
    over the original: every chunk that checks is kept; one that fails is lost alone (its
    messages counted by the message indexes after it); after an invalid record, reading
    resumes at the next intact chunk; of a chunk cut at the end of the file every complete
    record up to the first implausible one is kept (of a compressed one, as far as its
    stream decompresses).  Every other record is parsed, each message index checked against
    its chunk.  A channel whose record was in a lost chunk is taken from the summary.

    Per sqlite3 file: opened read-write, so that sqlite applies a left-over WAL or rolls back
    an interrupted transaction from its hot journal, then checked (``quick_check``) and
    counted; a corrupt database has its readable rows copied into a new one.  Then
    ``metadata.yaml`` is written from the files' real content, in the old metadata's file
    order (unlisted files follow by split index), with its ``custom_data`` and the topics it
    listed.
    """
    path = Path(path)
    if path.is_file():
        if path.suffix not in _RECOVER:
            raise RecoveryError(f"{path}: not a storage file (.mcap or .db3)")
        _check_storage_files([path])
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
    _check_storage_files(found[name] for name in order)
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
