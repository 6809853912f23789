"""The storage files of a rosbag2 bag (ROS 2 Jazzy layout) and its ``metadata.yaml``.

What :class:`~viscobeam_ros.io.rosbag2.writer.BagWriter` writes and
:func:`~viscobeam_ros.io.rosbag2.recovery.recover` rewrites: the format constants, topics
(:class:`TopicInfo`, message definition, RIHS01 hash, offered QoS), the metadata mapping
(:func:`bag_metadata`), and one class per storage file -- :class:`McapFile` (the ``mcap``
package's public ``Writer`` on a :class:`SealedMcapStream`, a complete MCAP file after every
commit) and :class:`Sqlite3File` (stdlib ``sqlite3``, one short transaction per commit).
Format: docs/recording.md.
"""

from __future__ import annotations

import errno
import os
import sqlite3
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Iterable, Mapping, Protocol, Sequence, cast

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, IndexType, Writer as McapWriter
from mcap.writer import __version__ as MCAP_VERSION
from rosbags.interfaces import Qos, QosTime

from ...errors import UnknownTypeError as UnknownTypeError  # noqa: F401 - re-exported
from ..config import render_yaml
from ..files import TEMP_PREFIX, write_text_atomic

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

if not hasattr(McapWriter, "flush"):  # pragma: no cover - setup.py pins mcap >= 1.5
    raise ImportError(f"viscobeam_ros.io.rosbag2.storage needs mcap >= 1.5 (Writer.flush); mcap "
                      f"{MCAP_VERSION} is installed")

# -- format ---------------------------------------------------------------------------------
#: rosbag2 metadata version written (ROS 2 Jazzy's).
BAG_VERSION = 9
#: ``ros_distro`` written to the metadata and to the sqlite3 ``schema`` table.
ROS_DISTRO = "jazzy"
#: Storage plugin names (``ros2 bag record --storage``) and their file suffixes.
STORAGES = {"mcap": ".mcap", "sqlite3": ".db3"}
#: Name of a bag's metadata file.
METADATA_NAME = "metadata.yaml"
#: Top-level key of ``metadata.yaml``.
METADATA_KEY = "rosbag2_bagfile_information"
#: Key of the ``custom_data`` entry in which the recorder counts the messages lost before
#: the bag (``"/joint_states 28, ..."``; docs/recording.md, "Lost messages").
LOST_KEY = "lost_messages"
#: Serialization format of every topic (the CDR bytes as received).
SERIALIZATION_FORMAT = "cdr"
#: MCAP profile, schema encoding and message encoding of ROS 2 (MCAP's ``ros2`` profile).
MCAP_PROFILE = "ros2"
MCAP_SCHEMA_ENCODING = "ros2msg"
MCAP_MESSAGE_ENCODING = "cdr"
#: Library string of the MCAP header.
MCAP_LIBRARY = f"viscobeam_ros (mcap-python {MCAP_VERSION})"
#: MCAP chunk size, bytes: a chunk also closes when it exceeds this before a commit is due
#: (rosbag2's MCAP default, 768 KiB).
MCAP_CHUNK_SIZE = 768 * 1024
#: MCAP magic, at the start and at the end of a file.
MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Bytes of an MCAP record's opcode and length prefix.
MCAP_RECORD_PREFIX = 9
#: Provisional end written after the committed data of an open MCAP file: a ``DataEnd``
#: record (no CRC) and a ``Footer`` without summary (offsets 0, no CRC), then the magic.
MCAP_PROVISIONAL_END = (struct.pack("<BQI", Opcode.DATA_END, 4, 0)
                        + struct.pack("<BQQQI", Opcode.FOOTER, 20, 0, 0, 0) + MCAP_MAGIC)
#: Bytes an MCAP file holds per message besides its payload: the message record (prefix,
#: channel, sequence, two times: 31 bytes) and its message-index entry (16 bytes).
MCAP_MESSAGE_OVERHEAD = 47
#: Estimated bytes a sqlite3 file holds per message besides its payload (row header, rowid,
#: topic id, timestamp, cell pointer, and the ``timestamp_idx`` entry).
SQLITE_MESSAGE_OVERHEAD = 40
#: rosbag2 sqlite3 schema version written (Jazzy's: message definitions, type hashes).
SQLITE_SCHEMA_VERSION = 4
#: Journal mode of the sqlite3 files: a rollback journal keeps every committed transaction
#: in the database file itself, which readers opening it ``immutable`` (rosbags) need.
SQLITE_JOURNAL_MODE = "DELETE"
#: rosbag2's sqlite3 schema (Jazzy), as ``rosbags`` writes and reads it.
SQLITE_DDL = """
CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);
CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL,
                      metadata TEXT NOT NULL);
CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,
                    serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL,
                    type_description_hash TEXT NOT NULL);
CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL,
                                 encoding TEXT NOT NULL,
                                 encoded_message_definition TEXT NOT NULL,
                                 type_description_hash TEXT NOT NULL);
CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,
                      timestamp INTEGER NOT NULL, data BLOB NOT NULL);
CREATE INDEX timestamp_idx ON messages (timestamp ASC);
"""
#: rmw's infinite duration (``RMW_DURATION_INFINITE``) as (sec, nsec).
INFINITE_TIME = QosTime(9223372036, 854775807)


@dataclass(frozen=True)
class BagFileInfo:
    """One file of a bag.

    Attributes
    ----------
    path : Path
        The file.
    message_count : int
        Messages in it.
    starting_time_ns, duration_ns : int
        First timestamp and ``last - first``, ns (0 and 0 for an empty file).
    """

    path: Path
    message_count: int
    starting_time_ns: int
    duration_ns: int


def qos_dicts(profiles: Iterable[Qos]) -> list[dict[str, Any]]:
    """Offered QoS profiles in rosbag2's version-9 form (policy names in lower case).

    Parameters
    ----------
    profiles : iterable of rosbags.interfaces.Qos

    Returns
    -------
    list of dict
        As ``offered_qos_profiles`` of a topic in ``metadata.yaml``; durations as
        ``{sec, nsec}`` (rosbag2_storage's ``qos.cpp``).
    """
    def duration(value: QosTime) -> dict[str, int]:
        return {"sec": int(value.sec), "nsec": int(value.nsec)}

    return [{"history": q.history.name.lower(), "depth": int(q.depth),
             "reliability": q.reliability.name.lower(),
             "durability": q.durability.name.lower(),
             "deadline": duration(q.deadline), "lifespan": duration(q.lifespan),
             "liveliness": q.liveliness.name.lower(),
             "liveliness_lease_duration": duration(q.liveliness_lease_duration),
             "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)}
            for q in profiles]


@dataclass(frozen=True)
class TopicInfo:
    """A topic as the storage files and ``metadata.yaml`` describe it.

    Attributes
    ----------
    name, msgtype : str
        Topic name and ``pkg/msg/Type``.
    msgdef : str
        ``ros2msg`` message definition (dependencies after ``=====`` lines).
    type_hash : str
        RIHS01 type hash (``""`` if unknown).
    qos : list of dict
        Offered QoS profiles, version-9 form (:func:`qos_dicts`).
    """

    name: str
    msgtype: str
    msgdef: str
    type_hash: str
    qos: list[Any] = field(default_factory=list)

    @classmethod
    def from_typestore(cls, name: str, msgtype: str, typestore: Typestore,
                       offered_qos: Sequence[Qos] = ()) -> "TopicInfo":
        """The topic with definition and hash computed by a ``rosbags`` type store.

        Raises
        ------
        UnknownTypeError
            If the type store has no definition of ``msgtype``.
        """
        if msgtype not in typestore.fielddefs:
            raise UnknownTypeError(f"message type {msgtype!r} of topic {name} is not in the "
                                   f"rosbags type store (ROS 2 Jazzy's standard messages): "
                                   f"its definition and type hash are unknown")
        msgdef, _ = typestore.generate_msgdef(msgtype, ros_version=2)
        return cls(name, msgtype, msgdef, typestore.hash_rihs01(msgtype),
                   qos_dicts(offered_qos))

    @property
    def qos_text(self) -> str:
        """Offered QoS profiles as the YAML string of MCAP channels and sqlite3 ``topics``."""
        return render_yaml(self.qos).rstrip("\n")

    def metadata(self) -> dict[str, Any]:
        """``topic_metadata`` of this topic in ``metadata.yaml``."""
        return {"name": self.name, "type": self.msgtype,
                "serialization_format": SERIALIZATION_FORMAT,
                "offered_qos_profiles": self.qos, "type_description_hash": self.type_hash}


@dataclass
class MessageSpan:
    """Messages per topic id and their time range (of a file, or of what is pending)."""

    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None

    def add(self, topic_id: int, stamp_ns: int) -> None:
        """Count one message of ``topic_id`` stamped ``stamp_ns``."""
        self.counts[topic_id] = self.counts.get(topic_id, 0) + 1
        if self.start_ns is None or stamp_ns < self.start_ns:
            self.start_ns = stamp_ns
        if self.end_ns is None or stamp_ns > self.end_ns:
            self.end_ns = stamp_ns

    def merge(self, other: "MessageSpan") -> None:
        """Add the messages of ``other``."""
        for topic_id, count in other.counts.items():
            self.counts[topic_id] = self.counts.get(topic_id, 0) + count
        for stamp in (other.start_ns, other.end_ns):
            if stamp is not None:
                self.start_ns = stamp if self.start_ns is None else min(self.start_ns, stamp)
                self.end_ns = stamp if self.end_ns is None else max(self.end_ns, stamp)

    @property
    def count(self) -> int:
        """Messages counted."""
        return sum(self.counts.values())

    def info(self, path: Path) -> BagFileInfo:
        """The span as the description of file ``path``."""
        if self.start_ns is None or self.end_ns is None:  # (always set together)
            return BagFileInfo(path, 0, 0, 0)
        return BagFileInfo(path, self.count, self.start_ns, self.end_ns - self.start_ns)


# -- metadata -------------------------------------------------------------------------------
def bag_metadata(storage: str, files: Sequence[BagFileInfo], topics: Sequence[TopicInfo],
                 topic_counts: Sequence[int],
                 custom_data: Mapping[str, str] | None) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of ``metadata.yaml`` (version 9).

    Parameters
    ----------
    storage : {"mcap", "sqlite3"}
    files : sequence of BagFileInfo
        The bag's files in order (their names are written, relative to the bag).
    topics : sequence of TopicInfo
    topic_counts : sequence of int
        Messages of each topic in the whole bag.
    custom_data : mapping of str to str or None
        Written as a mapping (``{}`` if empty: rosbag2 reads it as a map of strings).
    """
    counted = [f for f in files if f.message_count]
    start = min((f.starting_time_ns for f in counted), default=0)
    end = max((f.starting_time_ns + f.duration_ns for f in counted), default=0)
    return {
        "version": BAG_VERSION,
        "storage_identifier": storage,
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [{"topic_metadata": t.metadata(), "message_count": n}
                                      for t, n in zip(topics, topic_counts)],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path.name for f in files],
        "files": [{"path": f.path.name,
                   "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                   "duration": {"nanoseconds": f.duration_ns},
                   "message_count": f.message_count} for f in files],
        "custom_data": {str(k): str(v) for k, v in (custom_data or {}).items()},
        "ros_distro": ROS_DISTRO,
    }


def metadata_text(info: Mapping[str, Any]) -> str:
    """``metadata.yaml`` of ``info`` (:func:`bag_metadata`)."""
    return render_yaml({METADATA_KEY: info})


def write_metadata(directory: Path, info: Mapping[str, Any], sync: bool) -> None:
    """Write ``metadata.yaml`` of ``info`` (:func:`bag_metadata`) atomically into a bag.

    ``sync``: fsync the file before its rename and the directory after it (at the start,
    at splits and at close; not at every commit, see docs/recording.md).
    """
    write_text_atomic(directory / METADATA_NAME, metadata_text(info), sync=sync)
    if sync:
        fsync_path(directory)


def temporary_metadata(directory: Path) -> list[Path]:
    """Temporary ``metadata.yaml`` files a kill during a rewrite may have left in a bag."""
    return list(directory.glob(f"{TEMP_PREFIX}{METADATA_NAME}.*"))


# -- file helpers ---------------------------------------------------------------------------
def fsync_path(path: Path) -> None:
    """fsync a file or a directory by its path."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def pwrite_all(fd: int, data: bytes | bytearray | memoryview, offset: int) -> None:
    """``os.pwrite`` all of ``data`` at ``offset`` (short writes continued)."""
    view = memoryview(data)
    while view:
        written = os.pwrite(fd, view, offset)
        view, offset = view[written:], offset + written


# -- storage files --------------------------------------------------------------------------
class SealedMcapStream:
    """Output stream of an :class:`mcap.writer.Writer` that is a complete MCAP file after
    every :meth:`flush`.

    Writes are held in memory.  :meth:`flush` writes them with one ``pwrite`` at the end of
    the committed data followed by :data:`MCAP_PROVISIONAL_END`, which the next flush
    overwrites; :meth:`finish` writes the real summary and footer instead.  :meth:`rollback`
    drops what was not flushed and restores the provisional end in place (in blocks the file
    already has, so that it succeeds on a full disk).  ``Writer`` calls only ``write``,
    ``tell`` and ``flush`` on a stream that is not a ``RawIOBase`` (mcap 1.5 and 1.6).
    """

    def __init__(self, path: Path, sync: bool) -> None:
        self.path = path
        self._sync = sync
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        self._pending = bytearray()
        self.committed = 0  # bytes of data on disk (the provisional end follows them)

    def write(self, data: bytes) -> int:
        self._pending += data
        return len(data)

    def tell(self) -> int:
        return self.committed + len(self._pending)

    def flush(self) -> None:
        """Commit what was written, then the provisional end (called by ``Writer.flush``)."""
        pwrite_all(self._fd, self._pending + MCAP_PROVISIONAL_END, self.committed)
        self.committed += len(self._pending)
        self._pending.clear()
        if self._sync:
            os.fdatasync(self._fd)

    def finish(self) -> None:
        """Commit the rest (the writer's summary, footer and magic), fsync and close."""
        end = self.committed + len(self._pending)
        pwrite_all(self._fd, self._pending, self.committed)
        os.ftruncate(self._fd, end)
        os.fsync(self._fd)
        self.committed = end
        self._pending.clear()
        self.close()

    def rollback(self) -> None:
        """Drop uncommitted data; end the file with the provisional end after the commit."""
        self._pending.clear()
        if self.committed and self._fd >= 0:
            os.ftruncate(self._fd, self.committed + len(MCAP_PROVISIONAL_END))
            pwrite_all(self._fd, MCAP_PROVISIONAL_END, self.committed)

    def close(self) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)


class PackedChunkIndexes:
    """The chunk indexes of an MCAP file being written, as their serialised records in one
    buffer (~110 bytes a chunk instead of ~470 as ``ChunkIndex`` objects).

    An :class:`McapFile` commits a chunk every ``flush_interval`` (4 a second by default), and
    the writer keeps a ``ChunkIndex`` per chunk for the summary: the one growing part of the
    recorder's memory (1 MB per 10 minutes as objects; docs/recording.md, "Memory").  Placed
    first in the writer's list of indexes, it writes them all where the writer writes its
    chunk indexes (``Writer.finish`` calls ``write`` on each entry).
    """

    __slots__ = ("records",)

    def __init__(self) -> None:
        self.records = bytearray()

    def add(self, indexes: Sequence[ChunkIndex]) -> None:
        """Serialise ``indexes`` (``ChunkIndex`` records) onto the buffer."""
        builder = RecordBuilder()
        for index in indexes:
            index.write(builder)
        self.records += builder.end()

    def write(self, stream: RecordBuilder) -> None:
        """Write every packed record to ``stream`` (the writer's summary builder)."""
        stream.write(self.records)


class McapFile:
    """One MCAP storage file being written: chunked, uncompressed, all indexes.

    The interface of every storage file: ``add_topic``, ``write``, ``commit``, ``finish``,
    ``rollback``, ``size`` (committed bytes) and ``overhead`` (bytes per message besides
    its payload).

    Parameters
    ----------
    path : Path
        File to create (it must not exist; it is removed again if the start fails).
    sync : bool
        fdatasync at every commit.
    """

    suffix = STORAGES["mcap"]
    overhead = MCAP_MESSAGE_OVERHEAD

    def __init__(self, path: Path, sync: bool) -> None:
        self.path = path
        self._out = SealedMcapStream(path, sync)
        # (the writer calls only write, tell and flush of its stream: SealedMcapStream's)
        self._writer = McapWriter(cast(IO[Any], self._out), chunk_size=MCAP_CHUNK_SIZE,
                                  compression=CompressionType.NONE,
                                  index_types=IndexType.ALL, repeat_channels=True,
                                  repeat_schemas=True, use_chunking=True, use_statistics=True,
                                  use_summary_offsets=True, enable_crcs=True)
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}
        # the writer's own list of chunk indexes, packed after every commit: the one private
        # mcap API the bag code uses (docs/recording.md, "Memory"; mcap 1.x; if another
        # version has none, the indexes simply stay objects, and test_bags.py fails loudly)
        self._indexes = getattr(self._writer, "_Writer__chunk_indices", None)
        self._packed = PackedChunkIndexes()
        if isinstance(self._indexes, list):
            self._indexes.append(self._packed)
        else:
            self._indexes = None
        try:
            self._writer.start(profile=MCAP_PROFILE, library=MCAP_LIBRARY)
            self._writer.flush()
        except BaseException:
            self._out.close()
            path.unlink(missing_ok=True)
            raise

    @property
    def size(self) -> int:
        """Bytes committed (the provisional end not counted)."""
        return self._out.committed

    def add_topic(self, topic_id: int, topic: TopicInfo) -> None:
        """Register ``topic`` (its schema once per type) as channel ``topic_id``."""
        schema_id = self._schemas.get(topic.msgtype)
        if schema_id is None:
            schema_id = self._writer.register_schema(topic.msgtype, MCAP_SCHEMA_ENCODING,
                                                     topic.msgdef.encode())
            self._schemas[topic.msgtype] = schema_id
        self._channels[topic_id] = self._writer.register_channel(
            topic.name, MCAP_MESSAGE_ENCODING, schema_id,
            {"offered_qos_profiles": topic.qos_text, "topic_type_hash": topic.type_hash})

    def write(self, topic_id: int, stamp_ns: int, data: bytes, publish_ns: int) -> None:
        """Add one message (log time ``stamp_ns``, publish time ``publish_ns``)."""
        self._writer.add_message(self._channels[topic_id], stamp_ns, data, publish_ns)

    def commit(self) -> None:
        """Write what was added (one chunk) and the provisional end; pack its index."""
        self._writer.flush()
        if self._indexes is not None and len(self._indexes) > 1:
            self._packed.add(self._indexes[1:])
            del self._indexes[1:]

    def finish(self, metadata: str) -> None:
        """Write the summary (with rosbag2's ``serialized_metadata`` record), fsync, close."""
        self._writer.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._writer.finish()
        self._out.finish()

    def rollback(self) -> None:
        """Drop what was not committed, restore the provisional end, close."""
        try:
            self._out.rollback()
        finally:
            self._out.close()


class Sqlite3File:
    """One sqlite3 storage file being written (rosbag2's Jazzy schema).

    Rows are held in memory and inserted at :meth:`commit` in one short transaction, so that
    between commits the database file alone is complete (no open transaction, no hot
    journal).  Same interface as :class:`McapFile`.
    """

    suffix = STORAGES["sqlite3"]
    overhead = SQLITE_MESSAGE_OVERHEAD

    def __init__(self, path: Path, sync: bool) -> None:
        if path.exists():
            raise FileExistsError(errno.EEXIST, "storage file exists", str(path))
        self.path = path
        self._conn: sqlite3.Connection | None = sqlite3.connect(
            path, isolation_level=None, check_same_thread=False)
        self._types: set[str] = set()
        self._rows: list[tuple[int, int, bytes]] = []
        self._topics: list[tuple[int, str, str, str, str, str]] = []
        self._definitions: list[tuple[str, str, str, str]] = []
        self.size = 0
        try:
            self._conn.execute(f"PRAGMA journal_mode={SQLITE_JOURNAL_MODE}")
            self._conn.execute(f"PRAGMA synchronous={'FULL' if sync else 'OFF'}")
            self._conn.executescript(f"BEGIN;{SQLITE_DDL}INSERT INTO schema VALUES "
                                     f"({SQLITE_SCHEMA_VERSION}, '{ROS_DISTRO}');COMMIT;")
            self._update_size()
        except BaseException:
            self._conn.close()
            path.unlink(missing_ok=True)
            raise

    @property
    def _db(self) -> sqlite3.Connection:
        """The open connection; ``AttributeError`` once closed (as ``None.execute`` was)."""
        if self._conn is None:
            raise AttributeError(f"{self.path}: the database is closed")
        return self._conn

    def _update_size(self) -> None:
        pages = self._db.execute("PRAGMA page_count").fetchone()[0]
        self.size = pages * self._db.execute("PRAGMA page_size").fetchone()[0]

    def add_topic(self, topic_id: int, topic: TopicInfo) -> None:
        """Register ``topic`` (its definition once per type) as topic ``topic_id + 1``."""
        if topic.msgtype not in self._types:
            self._types.add(topic.msgtype)
            self._definitions.append((topic.msgtype, MCAP_SCHEMA_ENCODING, topic.msgdef,
                                      topic.type_hash))
        self._topics.append((topic_id + 1, topic.name, topic.msgtype, SERIALIZATION_FORMAT,
                             topic.qos_text, topic.type_hash))

    def write(self, topic_id: int, stamp_ns: int, data: bytes, publish_ns: int) -> None:
        """Add one message (rosbag2's sqlite3 schema has no publish time: not stored)."""
        self._rows.append((topic_id + 1, stamp_ns, data))

    def commit(self) -> None:
        """Insert the pending topics and messages in one transaction."""
        if not (self._rows or self._topics):
            return
        try:
            self._db.execute("BEGIN")
            self._db.executemany("INSERT INTO message_definitions (topic_type, encoding, "
                                 "encoded_message_definition, type_description_hash) "
                                 "VALUES (?, ?, ?, ?)", self._definitions)
            self._db.executemany("INSERT INTO topics VALUES (?, ?, ?, ?, ?, ?)",
                                 self._topics)
            self._db.executemany("INSERT INTO messages (topic_id, timestamp, data) "
                                 "VALUES (?, ?, ?)", self._rows)
            self._db.execute("COMMIT")
        except BaseException:
            if self._db.in_transaction:
                self._db.rollback()
            raise
        self._definitions.clear()
        self._topics.clear()
        self._rows.clear()
        self._update_size()

    def finish(self, metadata: str) -> None:
        """Commit, store the bag metadata (rosbag2's ``metadata`` table), fsync, close."""
        self.commit()
        self._db.execute("INSERT INTO metadata (metadata_version, metadata) VALUES (?, ?)",
                         (BAG_VERSION, metadata))
        self._db.close()
        self._conn = None
        fsync_path(self.path)

    def rollback(self) -> None:
        """Drop what was not committed and close (the database keeps its commits)."""
        self._rows.clear()
        if self._conn is None:
            return
        conn, self._conn = self._conn, None
        try:
            if conn.in_transaction:
                conn.rollback()
        finally:
            conn.close()


class StorageFile(Protocol):
    """What the bag writer needs of a storage file (rosbags' ``StorageWriter`` is the model):
    every storage plugin's class provides it (:data:`STORAGE_FILES`).

    Attributes
    ----------
    path : Path
        The file.
    size : int
        Bytes committed so far (what a split by size counts).
    overhead : int
        Bytes a message takes in the file besides its data.
    """

    path: Path
    overhead: int

    def __init__(self, path: Path, sync: bool) -> None:
        """Create the file ``path``; ``sync``: fsync at each commit."""

    @property
    def size(self) -> int: ...

    def add_topic(self, topic_id: int, topic: TopicInfo) -> None:
        """Register ``topic`` under ``topic_id`` (before its first message)."""

    def write(self, topic_id: int, stamp_ns: int, data: bytes, publish_ns: int) -> None:
        """Add one serialised message (receive time ``stamp_ns``, publish time
        ``publish_ns``, ns); durable only after the next :meth:`commit`."""

    def commit(self) -> None:
        """Make everything written so far durable: after it, a kill leaves a readable file
        holding it."""

    def finish(self, metadata: str) -> None:
        """Commit, store the bag's ``metadata`` (YAML text), make the file complete, close."""

    def rollback(self) -> None:
        """Drop what was written since the last commit and close (after a write failure)."""


#: Storage file class of each storage plugin.
STORAGE_FILES: dict[str, type[StorageFile]] = {"mcap": McapFile, "sqlite3": Sqlite3File}


def is_write_error(exc: BaseException) -> bool:
    """Whether ``exc`` is a storage write failure (``OSError``, a sqlite error)."""
    return isinstance(exc, (OSError, sqlite3.DatabaseError))


def errno_of(exc: BaseException) -> int | None:
    """The ``errno`` of a write failure (sqlite's ``SQLITE_FULL``: ``ENOSPC``), or ``None``."""
    if isinstance(exc, OSError):
        return exc.errno
    if getattr(exc, "sqlite_errorcode", None) == getattr(sqlite3, "SQLITE_FULL", 13):
        return errno.ENOSPC
    return None
