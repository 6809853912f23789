"""rosbag2 bags written with ``rosbags``, ROS-free (the ``recorder`` node's storage).

A bag directory in the format of ROS 2 Jazzy's ``ros2 bag record``: metadata version 9, MCAP
(default) or sqlite3 storage, each topic with its type, RIHS01 type hash, message definition
and offered QoS profiles, optionally split by size or duration.  Format and guarantees:
docs/recording.md; how files are produced: :class:`BagWriter`.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from io import BytesIO, StringIO
from pathlib import Path
from typing import Mapping, Sequence

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, \
    QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import (Channel, McapWriter, write_channel, write_record,
                                          write_string, write_uint16, write_uint32,
                                          write_uint64)
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

#: rosbag2 metadata version written (ROS 2 Jazzy's).
BAG_VERSION = 9
#: Storage plugin names (``ros2 bag record --storage``) and their file suffixes.
STORAGES = {"mcap": ".mcap", "sqlite3": ".db3"}
#: Bytes an MCAP file holds per message besides its payload: the message record (opcode,
#: length, channel, sequence, two times: 31 bytes) and its message-index entry (16 bytes).
MESSAGE_OVERHEAD = 47
#: Smallest ``max_file_size`` accepted, bytes (rosbag2's minimum split size of MCAP files).
MIN_SPLIT_SIZE = 1024
#: Name of the hidden directory in the bag where a file is written before it is moved in.
STAGING_DIR = ".incomplete"
#: Line width of the written ``metadata.yaml`` (no folded scalars).
YAML_WIDTH = 4096
#: ``ros_distro`` written to the metadata.
ROS_DISTRO = "jazzy"
#: MCAP record opcode of a message, and the chunk size at which ``rosbags`` closes a chunk.
MESSAGE_OPCODE = 0x05
CHUNK_SIZE = 2 ** 20
_NS = 1_000_000_000
#: rmw's infinite duration (``RMW_DURATION_INFINITE``) as (sec, nsec).
INFINITE_TIME = QosTime(9223372036, 854775807)


class BagExistsError(FileExistsError):
    """The output path of a bag exists already (bags are never overwritten)."""


class UnknownTypeError(ValueError):
    """A message type has no definition in the ``rosbags`` type store used."""


@dataclass(frozen=True)
class BagFileInfo:
    """One file of a written bag.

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


@dataclass(frozen=True)
class BagSummary:
    """What :meth:`BagWriter.close` wrote.

    Attributes
    ----------
    path : Path
        Bag directory.
    files : tuple of BagFileInfo
        Its files, in order.
    topic_counts : dict of str to int
        Messages per topic.
    """

    path: Path
    files: tuple[BagFileInfo, ...]
    topic_counts: dict[str, int]

    @property
    def message_count(self) -> int:
        """Messages in the bag."""
        return sum(self.topic_counts.values())


def qos(reliability: str = "reliable", durability: str = "volatile", history: str = "unknown",
        depth: int = 0, deadline_ns: int | None = None, lifespan_ns: int | None = None,
        liveliness: str = "automatic", lease_ns: int | None = None,
        avoid_ros_namespace_conventions: bool = False) -> Qos:
    """A ``rosbags`` :class:`~rosbags.interfaces.Qos` from policy names (rmw's short names).

    Parameters
    ----------
    reliability, durability, history, liveliness : str
        Policy names as ``ros2 topic info -v`` and rosbag2 spell them in lower case
        (``"reliable"``, ``"best_effort"``, ``"volatile"``, ``"transient_local"``,
        ``"keep_last"``, ``"keep_all"``, ``"unknown"``, ``"automatic"``, ...).
    depth : int
        History depth (0 where unknown, as for a discovered remote publisher).
    deadline_ns, lifespan_ns, lease_ns : int or None
        Durations, ns; ``None`` for infinite (rmw's ``RMW_DURATION_INFINITE``).
    avoid_ros_namespace_conventions : bool
        As the profile says.

    Returns
    -------
    rosbags.interfaces.Qos
    """
    def _enum(kind, name: str):
        try:
            return kind[name.upper()]
        except KeyError:
            return kind.UNKNOWN if hasattr(kind, "UNKNOWN") else kind.SYSTEM_DEFAULT

    def _time(ns: int | None) -> QosTime:
        if ns is None or ns >= INFINITE_TIME.sec * _NS + INFINITE_TIME.nsec:
            return INFINITE_TIME
        return QosTime(*divmod(int(ns), _NS))

    return Qos(_enum(QosHistory, history), int(depth), _enum(QosReliability, reliability),
               _enum(QosDurability, durability), _time(deadline_ns), _time(lifespan_ns),
               _enum(QosLiveliness, liveliness), _time(lease_ns),
               bool(avoid_ros_namespace_conventions))


class _McapStorage(McapWriter):
    """``rosbags``' MCAP storage that also writes ``topic_type_hash`` into channel metadata.

    rosbag2's MCAP plugin writes two channel metadata entries, ``offered_qos_profiles`` and
    ``topic_type_hash``, and reads both back when a single ``.mcap`` file is opened without its
    ``metadata.yaml``; ``rosbags`` writes only the first.  Everything else is ``rosbags``'.
    """

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        """Add a channel (as ``McapWriter.add_connection``, with the type hash)."""
        metadata = BytesIO()
        write_string(metadata, "offered_qos_profiles")
        write_string(metadata, offered_qos_profiles)
        write_string(metadata, "topic_type_hash")
        write_string(metadata, connection.digest)
        channel = Channel(connection.id, connection.msgtype, connection.topic,
                          connection.ext.serialization_format, metadata.getvalue())
        self.channels.append(channel)
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, channel, self.schemas)

    def write(self, connection, timestamp: int, data: bytes | memoryview,
              publish_time: int | None = None) -> None:
        """Write a message record (as ``McapWriter.write``) with its own ``publish_time``.

        rosbag2 (Jazzy) writes the receive time as ``log_time`` and the publisher's source
        timestamp as ``publish_time``; ``rosbags`` writes the one timestamp as both.
        """
        self.message_start_time = min(timestamp, self.message_start_time)
        self.message_end_time = max(timestamp, self.message_end_time)
        self.channel_stats[connection.id] += 1
        chunk = self.chunk
        chunk.message_start_time = min(timestamp, chunk.message_start_time)
        chunk.message_end_time = max(timestamp, chunk.message_end_time)
        chunk.msgs[connection.id].append((timestamp, chunk.bio.tell()))
        rec = BytesIO()
        write_uint16(rec, connection.id)
        write_uint32(rec, 0)  # sequence: 0, as rosbag2 writes it
        write_uint64(rec, timestamp)
        write_uint64(rec, timestamp if publish_time is None else publish_time)
        rec.write(data)
        write_record(chunk.bio, MESSAGE_OPCODE, rec)
        if chunk.bio.tell() > CHUNK_SIZE:
            self.close_chunk()


class _FileWriter(Writer):
    """``rosbags``' rosbag2 writer with :class:`_McapStorage` for MCAP (and publish times)."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _McapStorage}

    def write(self, connection, timestamp: int, data: bytes | memoryview,
              publish_time: int | None = None) -> None:
        """``Writer.write``; an MCAP file also gets ``publish_time`` (sqlite3 has no field).

        The bag is never compressed here, so ``Writer.write`` reduces to the storage's write
        and its counts, done the same way.
        """
        if publish_time is None or not isinstance(self.storage, _McapStorage) \
                or connection not in self.connections:
            super().write(connection, timestamp, data)  # and its errors
            return
        self.storage.write(connection, timestamp, data, publish_time)
        self.counts[connection.id] += 1
        self.min_timestamp = min(timestamp, self.min_timestamp)
        self.max_timestamp = max(timestamp, self.max_timestamp)


@dataclass
class _Topic:
    name: str
    msgtype: str
    offered_qos: tuple[Qos, ...]
    count: int = 0


class BagWriter:
    """A rosbag2 bag directory written with ``rosbags``, optionally split into several files.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; it must not exist (its parent must).
    storage : {"mcap", "sqlite3"}, optional
        Storage plugin (default ``"mcap"``, the Jazzy default).
    max_file_size : int, optional
        Start a new file before a message would take the current one past this many bytes
        (payload plus :data:`MESSAGE_OVERHEAD` per message; the file's summary comes on top);
        0 (default): no size limit.  At least :data:`MIN_SPLIT_SIZE`.
    max_file_duration : float, optional
        Start a new file with the first message stamped this many seconds or more after the
        first message of the current file; 0 (default): no duration limit.
    typestore : rosbags.typesys.store.Typestore, optional
        Where message definitions and type hashes come from (default
        ``Stores.ROS2_JAZZY``).
    custom_data : mapping of str to str, optional
        Written to ``custom_data`` of the metadata.

    Raises
    ------
    BagExistsError
        If ``path`` exists (nothing is touched).
    ValueError
        For an unknown storage or a bad limit (the message names it).
    OSError
        If the directory cannot be created.

    Notes
    -----
    ``rosbags``' :class:`~rosbags.rosbag2.Writer` writes a bag of exactly one file and names it
    after the bag directory.  So each file ``<name>_<k>.<ext>`` of this bag is written by one
    such writer as the one-file bag ``<path>/.incomplete/<name>_<k>/``; when the file is
    complete (at a split, or at :meth:`close`) it is moved to ``<path>/<name>_<k>.<ext>`` and
    its metadata is merged into the bag's ``metadata.yaml``, which :meth:`close` writes last.
    Every file is a complete storage file of its own (MCAP summary, or committed sqlite3
    database) carrying its connections again, as rosbag2's split files do.  A process killed
    with SIGKILL leaves the current file in ``.incomplete`` and no ``metadata.yaml``.

    Use as a context manager, or call :meth:`close` on every exit path.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", max_file_size: int = 0,
                 max_file_duration: float = 0.0, typestore=None,
                 custom_data: Mapping[str, str] | None = None) -> None:
        path = Path(path)
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        if not (max_file_size == 0 or max_file_size >= MIN_SPLIT_SIZE):
            raise ValueError(f"max_file_size must be 0 (no limit) or >= {MIN_SPLIT_SIZE} "
                             f"bytes, got {max_file_size!r}")
        if not (math.isfinite(max_file_duration) and max_file_duration >= 0):
            raise ValueError(f"max_file_duration must be >= 0 s (0: no limit), got "
                             f"{max_file_duration!r}")
        if path.exists() or path.is_symlink():
            raise BagExistsError(f"{path} exists already; a bag is never overwritten "
                                 f"(choose another output path or remove it)")
        if not path.parent.is_dir():
            raise FileNotFoundError(f"cannot create bag {path}: directory {path.parent} "
                                    f"does not exist")
        self.path = path
        self.storage = storage
        self.max_file_size = int(max_file_size)
        self.max_file_duration_ns = int(round(max_file_duration * _NS))
        self.typestore = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self.custom_data = dict(custom_data or {})
        self._topics: list[_Topic] = []
        self._writer: _FileWriter | None = None
        self._connections: dict[int, object] = {}
        self._file_bytes = 0
        self._file_start_ns: int | None = None
        self._files: list[dict] = []
        self._topic_meta: dict[int, dict] = {}
        self._closed = False
        try:
            path.mkdir()
        except FileExistsError:  # created since the check: still never overwrite
            raise BagExistsError(f"{path} exists already; a bag is never overwritten") from None
        self._open_file()

    # -- topics and messages ----------------------------------------------------------------
    def add_topic(self, name: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> int:
        """Register topic ``name`` of type ``msgtype``; return its id for :meth:`write`.

        Parameters
        ----------
        name : str
            Topic name as it is to appear in the bag (fully qualified, ``/joint_states``).
        msgtype : str
            ``pkg/msg/Type``.
        offered_qos : sequence of rosbags.interfaces.Qos
            QoS profiles offered by its publishers (see :func:`qos`).

        Raises
        ------
        UnknownTypeError
            If the type store has no definition of ``msgtype``.
        ValueError
            If ``name`` is registered already.
        """
        self._check_open()
        if msgtype not in self.typestore.fielddefs:
            raise UnknownTypeError(f"message type {msgtype!r} of topic {name} is not in the "
                                   f"rosbags type store (ROS 2 Jazzy's standard messages): "
                                   f"its definition and type hash are unknown")
        if any(t.name == name for t in self._topics):
            raise ValueError(f"topic {name} is registered already")
        self._topics.append(_Topic(name, msgtype, tuple(offered_qos)))
        topic_id = len(self._topics) - 1
        self._connect(topic_id)
        return topic_id

    def write(self, topic_id: int, timestamp_ns: int, data: bytes | memoryview,
              publish_time_ns: int | None = None) -> None:
        """Write one serialised (CDR) message of topic ``topic_id`` stamped ``timestamp_ns``.

        ``publish_time_ns`` (the publisher's source timestamp, as rosbag2 records it) goes
        into an MCAP message's ``publish_time``; without it that is ``timestamp_ns`` too.
        """
        self._check_open()
        size = len(data) + MESSAGE_OVERHEAD
        if self._file_start_ns is not None and (
                (self.max_file_size and self._file_bytes + size > self.max_file_size)
                or (self.max_file_duration_ns
                    and timestamp_ns - self._file_start_ns >= self.max_file_duration_ns)):
            self._finish_file()
            self._open_file()
        if self._file_start_ns is None:
            self._file_start_ns = timestamp_ns
        self._writer.write(self._connections[topic_id], timestamp_ns, data, publish_time_ns)
        self._file_bytes += size
        self._topics[topic_id].count += 1

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(t.count for t in self._topics)

    @property
    def file_count(self) -> int:
        """Files of the bag so far (the one being written included)."""
        return len(self._files) + (self._writer is not None)

    # -- closing ----------------------------------------------------------------------------
    def close(self) -> BagSummary:
        """Finish the current file and write ``metadata.yaml``; idempotent.

        Returns
        -------
        BagSummary
        """
        if not self._closed:
            self._closed = True
            try:
                if self._writer is not None:
                    self._finish_file()
            finally:
                self._write_metadata()
        return self.summary()

    def summary(self) -> BagSummary:
        """The files and counts written so far (complete after :meth:`close`)."""
        files = tuple(BagFileInfo(self.path / f["path"], f["message_count"],
                                  f["starting_time"]["nanoseconds_since_epoch"],
                                  f["duration"]["nanoseconds"]) for f in self._files)
        return BagSummary(self.path, files, {t.name: t.count for t in self._topics})

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals --------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.path} is closed")

    def _file_stem(self, index: int) -> str:
        return f"{self.path.name}_{index}"

    def _open_file(self) -> None:
        stem = self._file_stem(len(self._files))
        staging = self.path / STAGING_DIR
        staging.mkdir(exist_ok=True)
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        writer = _FileWriter(staging / stem, version=BAG_VERSION, storage_plugin=plugin)
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        writer.open()
        self._writer = writer
        self._connections = {}
        self._file_bytes = 0
        self._file_start_ns = None
        for topic_id in range(len(self._topics)):
            self._connect(topic_id)

    def _connect(self, topic_id: int) -> None:
        topic = self._topics[topic_id]
        self._connections[topic_id] = self._writer.add_connection(
            topic.name, topic.msgtype, typestore=self.typestore,
            offered_qos_profiles=list(topic.offered_qos))

    def _finish_file(self) -> None:
        """Close the current file's writer, move the file into the bag, keep its metadata."""
        writer, self._writer = self._writer, None
        writer.close()
        staged = writer.path
        info = YAML(typ="safe").load((staged / "metadata.yaml").read_text(encoding="utf-8"))
        info = info["rosbag2_bagfile_information"]
        name = info["relative_file_paths"][0]
        (staged / name).replace(self.path / name)
        shutil.rmtree(staged)
        staging = self.path / STAGING_DIR
        if staging.is_dir() and not any(staging.iterdir()):
            staging.rmdir()
        entry = info["files"][0]
        if entry["message_count"] == 0:  # rosbags' "no message yet" start is 2**63 - 1
            entry["starting_time"]["nanoseconds_since_epoch"] = 0
            entry["duration"]["nanoseconds"] = 0
        self._files.append(entry)
        for item in info["topics_with_message_count"]:
            meta = item["topic_metadata"]
            index = next(i for i, t in enumerate(self._topics) if t.name == meta["name"])
            self._topic_meta.setdefault(index, meta)

    def _write_metadata(self) -> None:
        """Write the bag's ``metadata.yaml`` from the files' metadata (rosbags' layout)."""
        counted = [f for f in self._files if f["message_count"]]
        start = min((f["starting_time"]["nanoseconds_since_epoch"] for f in counted),
                    default=0)
        end = max((f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
                   for f in counted), default=0)
        topics = [{"topic_metadata": self._topic_meta.get(i) or self._fallback_meta(t),
                   "message_count": t.count} for i, t in enumerate(self._topics)]
        info = {
            "version": BAG_VERSION,
            "storage_identifier": self.storage,
            "relative_file_paths": [f["path"] for f in self._files],
            "duration": {"nanoseconds": max(0, end - start)},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f["message_count"] for f in self._files),
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "files": self._files,
            "custom_data": self.custom_data or None,
            "ros_distro": ROS_DISTRO,
        }
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        yaml.width = YAML_WIDTH  # keep every scalar (type hashes) on its key's line
        text = StringIO()
        yaml.dump({"rosbag2_bagfile_information": info}, text)
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(text.getvalue(), encoding="utf-8")
        tmp.replace(self.path / "metadata.yaml")

    def _fallback_meta(self, topic: _Topic) -> dict:
        """Topic metadata of a topic no finished file holds (only if every file failed)."""
        from rosbags.rosbag2.metadata import dump_qos_v9
        return {"name": topic.name, "type": topic.msgtype, "serialization_format": "cdr",
                "offered_qos_profiles": dump_qos_v9(list(topic.offered_qos)),
                "type_description_hash": self.typestore.hash_rihs01(topic.msgtype)}
