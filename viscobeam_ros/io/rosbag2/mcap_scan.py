"""Reading an MCAP storage file record by record, as far as it is intact: chunks checked by
their CRCs, a cut chunk kept up to its last complete record, damage skipped to the next intact
chunk (what :func:`~viscobeam_ros.io.rosbag2.recovery.recover` reads a file with).
docs/recording.md, "Recovery".
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable, Iterable, Mapping, Sequence, TypeVar

import lz4.frame  # type: ignore[import-untyped]  # lz4 ships neither stubs nor py.typed
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (Attachment, AttachmentIndex, Channel, ChunkIndex, DataEnd, Footer,
                          Header, Message, Metadata, MetadataIndex, Schema,
                          McapRecord, Statistics, SummaryOffset)

from .found import Found, parse_qos_text
from .storage import MCAP_MAGIC, MCAP_RECORD_PREFIX, TopicInfo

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
MCAP_RECORD_CLASSES: dict[int, type[McapRecord]] = {
    Opcode.HEADER: Header, Opcode.FOOTER: Footer, Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel, Opcode.MESSAGE: Message, Opcode.CHUNK_INDEX: ChunkIndex,
    Opcode.ATTACHMENT: Attachment, Opcode.ATTACHMENT_INDEX: AttachmentIndex,
    Opcode.STATISTICS: Statistics, Opcode.METADATA: Metadata,
    Opcode.METADATA_INDEX: MetadataIndex, Opcode.SUMMARY_OFFSET: SummaryOffset,
    Opcode.DATA_END: DataEnd}
#: Offset of a message index record's entries (after the channel id and their length) and
#: bytes of one entry (log time, offset).
MCAP_INDEX_ENTRIES_AT = 2 + 4
MCAP_INDEX_ENTRY = 16
#: Bytes searched at a time for the next intact chunk after damage in an MCAP data section.
RESYNC_BLOCK = 1024 * 1024
MCAP_READ_ERRORS = (McapError, ValueError, struct.error, EOFError, KeyError)
NS = 1_000_000_000

#: ``on_message(topic_id, log_time_ns, data, publish_time_ns)`` of a file being read.
OnMessage = Callable[[int, int, bytes, int], None]
_Record = TypeVar("_Record", bound=McapRecord)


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


def _decompressed(head: _ChunkHead, data: bytes | memoryview) -> bytes:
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
        records: bytes = lz4.frame.LZ4FrameDecompressor().decompress(data)
        return records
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


def _plausible(records: Sequence[tuple[int, memoryview]], head: _ChunkHead) -> int:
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


def _message_count(records: Iterable[tuple[int, memoryview]]) -> int:
    return sum(opcode == Opcode.MESSAGE for opcode, _ in records)


def _parse(record_class: type[_Record], body: bytes | memoryview) -> _Record:
    """An ``mcap.records`` record read from its body."""
    stream = ReadDataStream(io.BytesIO(body))
    # (each record class has its own ``read``; their base declares none)
    read: Callable[..., _Record] = getattr(record_class, "read")
    return read(stream, len(body)) if record_class is Message else read(stream)


def _channel_topic(channel: Channel, schemas: Mapping[int, Schema]) -> TopicInfo:
    """The topic of an MCAP channel record (rosbag2's channel metadata)."""
    schema = schemas.get(channel.schema_id)
    return TopicInfo(channel.topic, schema.name if schema else "",
                     schema.data.decode("utf-8", "replace") if schema else "",
                     channel.metadata.get("topic_type_hash", ""),
                     parse_qos_text(channel.metadata.get("offered_qos_profiles", "")))


@dataclass
class Copier:
    """Where the messages of an MCAP file being read go: ``found`` counts them and their
    topics, ``on_message`` gets each; channels are the file's own, or the summary's
    (``fallback``) for a channel whose record was in a chunk that is lost."""

    found: Found
    on_message: OnMessage
    fallback: "McapScan"
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, int] = field(default_factory=dict)  # channel id -> topic id
    skipped: int = 0  # messages of channels declared nowhere
    unreadable: int = 0  # records that do not parse

    def record(self, opcode: int, body: bytes | memoryview) -> None:
        """Read one schema, channel or message record (any other is ignored; one that does
        not parse is counted in :attr:`unreadable`)."""
        try:
            self._record(opcode, body)
        except MCAP_READ_ERRORS:
            self.unreadable += 1

    def _record(self, opcode: int, body: bytes | memoryview) -> None:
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
        span = (f" ({self.head.start_ns / NS:.3f} s to {self.head.end_ns / NS:.3f} s)"
                if self.head else "")
        return f"{count} messages in chunk at byte {self.pos} lost: {self.reason}{span}"


class McapScan:
    """One pass over the top-level records of an MCAP file (see :func:`recover`'s Notes).

    Parameters
    ----------
    path : Path
        The file.
    copier : Copier, optional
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

    def __init__(self, path: Path, copier: Copier | None = None) -> None:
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

    def run(self) -> "McapScan":
        """Walk the file; returns ``self``."""
        size = self.path.stat().st_size
        with open(self.path, "rb") as stream:
            magic = stream.read(len(MCAP_MAGIC))
            if magic != MCAP_MAGIC:  # empty, or cut in the magic (others are no MCAP)
                self._note("empty file" if not size else "cut in its magic", lost=bool(size))
                return self
            self._crc = zlib.crc32(magic)
            pos: int | None = len(MCAP_MAGIC)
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

    def _step(self, stream: BinaryIO, pos: int, size: int) -> int | None:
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
        opcode: int
        length: int
        opcode, length = struct.unpack("<BQ", prefix)
        end: int = pos + MCAP_RECORD_PREFIX + length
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

    def _pass_on(self, records: Iterable[tuple[int, memoryview]]) -> None:
        if self.copier is not None:
            for opcode, body in records:
                self.copier.record(opcode, body)

    def _footer(self, stream: BinaryIO, pos: int, prefix: bytes, body: bytes) -> None:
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


def _next_chunk(stream: BinaryIO, start: int, size: int) -> int | None:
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


def _is_chunk(stream: BinaryIO, pos: int, size: int) -> bool:
    """Whether a complete chunk record that passes its checks starts at byte ``pos``."""
    stream.seek(pos)
    start = stream.read(MCAP_RECORD_PREFIX + MCAP_CHUNK_HEAD + max(map(len, MCAP_COMPRESSIONS))
                        + MCAP_CHUNK_RECORDS_LENGTH)
    if len(start) < MCAP_RECORD_PREFIX:
        return False
    length: int = struct.unpack_from("<Q", start, 1)[0]
    head = _chunk_head(start[MCAP_RECORD_PREFIX:], length)
    if head is None or pos + MCAP_RECORD_PREFIX + length > size:
        return False
    stream.seek(pos + MCAP_RECORD_PREFIX + head.records_at)
    try:
        data = _decompressed(head, stream.read(length - head.records_at))
    except ValueError:
        return False
    return len(data) == head.size and (not head.crc or zlib.crc32(data) == head.crc)


def summary_content(path: Path) -> Found | None:
    """Topics and counts of a complete MCAP file from its summary (``None``: unusable)."""
    with open(path, "rb") as stream:
        try:
            summary = make_reader(stream).get_summary()
        except MCAP_READ_ERRORS:
            return None
    if summary is None or summary.statistics is None:
        return None
    found, stats = Found(), summary.statistics
    ids = {cid: found.topic_id(_channel_topic(channel, summary.schemas))
           for cid, channel in summary.channels.items()}
    for cid, count in stats.channel_message_counts.items():
        if cid in ids:
            found.span.counts[ids[cid]] = count
    if stats.message_count:
        found.span.start_ns, found.span.end_ns = stats.message_start_time, stats.message_end_time
    return found
