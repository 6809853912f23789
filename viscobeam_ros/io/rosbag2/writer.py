"""rosbag2 bags (ROS 2 Jazzy layout) that a crash, a kill or a full disk leaves readable.

:class:`BagWriter` writes a bag directory -- ``metadata.yaml`` version 9 and MCAP (default) or
sqlite3 files ``<name>_0.<ext>``, ``<name>_1.<ext>``, ... -- through public APIs (one
documented exception: :class:`~viscobeam_ros.io.rosbag2.storage.McapFile` packs the ``mcap``
writer's private chunk-index list, docs/recording.md, "Memory"): MCAP with
the ``mcap`` package's :class:`~mcap.writer.Writer` (``Writer.flush``, mcap >= 1.5), sqlite3
with the standard library, message definitions and RIHS01 type hashes with ``rosbags``'
``Typestore``.  Messages are committed every ``flush_interval`` seconds (the loss bound
``max_loss`` after SIGKILL), and ``metadata.yaml`` is rewritten with each commit, so the
directory is a readable bag whose metadata counts what its files hold at every moment.  The
guarantee, its bound, full disks and split limits: docs/recording.md; repairing a bag:
:mod:`viscobeam_ros.io.rosbag2.recovery`.
"""

from __future__ import annotations

import errno
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from enum import Enum
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence, TypeVar

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, \
    QosReliability, QosTime
from rosbags.typesys import Stores, get_typestore

from .storage import (BAG_VERSION, INFINITE_TIME, METADATA_NAME, STORAGE_FILES, STORAGES,
                      BagFileInfo, MessageSpan, StorageFile, TopicInfo,
                      UnknownTypeError, bag_metadata, errno_of, is_write_error, metadata_text,
                      pwrite_all, temporary_metadata, write_metadata)

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

#: A QoS policy enum of ``rosbags.interfaces`` (history, reliability, ...).
_Policy = TypeVar("_Policy", bound=Enum)

__all__ = ["BAG_VERSION", "STORAGES", "BagExistsError", "BagFileInfo", "BagSummary",
           "BagWriteError", "BagWriter", "UnknownTypeError", "check_flush_interval",
           "check_split_duration", "check_split_size", "qos"]

# -- behaviour ------------------------------------------------------------------------------
#: Default ``flush_interval``, s: the loss bound ``max_loss`` after SIGKILL (docs/recording.md).
DEFAULT_FLUSH_INTERVAL = 0.25
#: Range of ``flush_interval``, s: below 10 ms the commits (~1 ms each, a metadata rename)
#: would take a tenth of the time; above 10 s the bound means little.
MIN_FLUSH_INTERVAL = 0.01
MAX_FLUSH_INTERVAL = 10.0
#: Smallest ``max_file_size`` (other than 0, no limit), bytes.  A split costs a summary,
#: fsyncs and a metadata rewrite (4 ms MCAP, 28 ms sqlite3 measured); at 1 MiB a writer
#: running flat out (~10 MB/s of small messages) splits at most ~20 times a second, and a
#: file of the simulator's topics (~250 kB/s) spans ~4 s.
MIN_SPLIT_SIZE = 1024 * 1024
#: Largest ``max_file_size``, bytes (1 TiB; beyond it, use 0: no limit).
MAX_SPLIT_SIZE = 1024 ** 4
#: Smallest ``max_file_duration`` (other than 0, no limit), s: at most one split a second.
MIN_SPLIT_DURATION = 1.0
#: Largest ``max_file_duration``, s (one week; beyond it, use 0: no limit).
MAX_SPLIT_DURATION = 7 * 24 * 3600.0
#: Wall-clock seconds a file stays open before any split: at most 20 files a second
#: whatever the data rate (64 KiB messages reach ~200 MB/s) or the clock of the stamps
#: (simulation time may run fast); a file grows past ``max_file_size`` only while data comes
#: faster than ``max_file_size`` per this interval (20 MiB/s at the minimum size).
MIN_SPLIT_INTERVAL = 0.05
#: Most messages of one commit (one MCAP chunk): a burst commits early.  The ``mcap`` writer
#: keeps ~120 bytes of Python objects per message of the open chunk (its message index), and
#: the allocator keeps the high-water mark of that: at 2000 it stays below ~0.25 MB however
#: fast messages come (a 20,000 messages/s flood made 5000-message chunks otherwise).
MAX_COMMIT_MESSAGES = 2000
#: Bytes of the reserve file kept in the bag and deleted on a full disk, so that
#: ``metadata.yaml`` can still be rewritten (it needs ~1 kB per topic and file).
RESERVE_SIZE = 256 * 1024
#: Name of the reserve file inside the bag directory.
RESERVE_NAME = ".reserve"
_NS = 1_000_000_000


class BagExistsError(FileExistsError):
    """The output path of a bag exists already (bags are never overwritten)."""


class BagWriteError(OSError):
    """The recording stopped because a storage file could not be written.

    The bag is left readable and its ``metadata.yaml`` counts what its files hold (unless
    the message says it could not be rewritten).

    Attributes
    ----------
    summary : BagSummary
        What the bag holds.
    """

    def __init__(self, message: str, code: int | None, summary: "BagSummary") -> None:
        super().__init__(code, message)
        self.summary = summary

    def __str__(self) -> str:
        return str(self.strerror)  # the message: set by __init__


@dataclass(frozen=True)
class BagSummary:
    """What a bag holds (its committed content).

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


# -- limits ---------------------------------------------------------------------------------
def check_split_size(value: int) -> int:
    """``value`` as a split size in bytes, or :class:`ValueError` saying what is allowed.

    0 (no limit), or :data:`MIN_SPLIT_SIZE` to :data:`MAX_SPLIT_SIZE`; the message does not
    name the setting (callers prefix ``max_file_size``, ``--max-bag-size``, ...).
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"must be an integer number of bytes, got {value!r}")
    if value != 0 and not MIN_SPLIT_SIZE <= value <= MAX_SPLIT_SIZE:
        raise ValueError(f"must be 0 (no limit) or {MIN_SPLIT_SIZE} to {MAX_SPLIT_SIZE} "
                         f"bytes (1 MiB to 1 TiB: each split costs a summary and fsyncs, so "
                         f"smaller files would be split many times a second), got {value}")
    return value


def check_split_duration(value: float) -> float:
    """``value`` as a split duration in seconds, or :class:`ValueError` (see
    :func:`check_split_size`): 0 (no limit), or :data:`MIN_SPLIT_DURATION` to
    :data:`MAX_SPLIT_DURATION`."""
    value = float(value)
    if value != 0 and not MIN_SPLIT_DURATION <= value <= MAX_SPLIT_DURATION:
        raise ValueError(f"must be 0 (no limit) or {MIN_SPLIT_DURATION:g} to "
                         f"{MAX_SPLIT_DURATION:g} s (at most one split a second), got "
                         f"{value!r}")
    return value


def check_flush_interval(value: float) -> float:
    """``value`` as a flush interval in seconds, or :class:`ValueError`:
    :data:`MIN_FLUSH_INTERVAL` to :data:`MAX_FLUSH_INTERVAL`."""
    value = float(value)
    if not MIN_FLUSH_INTERVAL <= value <= MAX_FLUSH_INTERVAL:
        raise ValueError(f"must be {MIN_FLUSH_INTERVAL:g} to {MAX_FLUSH_INTERVAL:g} s (the "
                         f"most a kill may lose), got {value!r}")
    return value


# -- topics -----------------------------------------------------------------------------------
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
    def _enum(kind: type[_Policy], name: str) -> _Policy:
        try:
            return kind[name.upper()]
        except KeyError:
            return kind["UNKNOWN" if "UNKNOWN" in kind.__members__ else "SYSTEM_DEFAULT"]

    def _time(ns: int | None) -> QosTime:
        if ns is None or ns >= INFINITE_TIME.sec * _NS + INFINITE_TIME.nsec:
            return INFINITE_TIME
        return QosTime(*divmod(int(ns), _NS))

    return Qos(_enum(QosHistory, history), int(depth), _enum(QosReliability, reliability),
               _enum(QosDurability, durability), _time(deadline_ns), _time(lifespan_ns),
               _enum(QosLiveliness, liveliness), _time(lease_ns),
               bool(avoid_ros_namespace_conventions))


def _make_reserve(path: Path) -> None:
    """Create the reserve file of :data:`RESERVE_SIZE` allocated bytes."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
    try:
        try:
            os.posix_fallocate(fd, 0, RESERVE_SIZE)
        except OSError as exc:
            if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                raise
            pwrite_all(fd, bytes(RESERVE_SIZE), 0)
    finally:
        os.close(fd)


# -- the writer -----------------------------------------------------------------------------
class BagWriter:
    """A rosbag2 bag directory (Jazzy layout) written so that a kill loses <= ``max_loss``.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; it must not exist (its parent must).
    storage : {"mcap", "sqlite3"}, optional
        Storage plugin (default ``"mcap"``, the Jazzy default).
    max_file_size : int, optional
        Start a new file before a message would take the current one past this many bytes
        (payload plus a per-message overhead; an MCAP file's summary comes on top); 0
        (default): no limit, else :data:`MIN_SPLIT_SIZE` to :data:`MAX_SPLIT_SIZE`.
    max_file_duration : float, optional
        Start a new file with the first message stamped this many seconds or more after the
        first message of the current file, s; 0 (default): no limit, else
        :data:`MIN_SPLIT_DURATION` to :data:`MAX_SPLIT_DURATION`.  No file is split before
        it was open :data:`MIN_SPLIT_INTERVAL` s (wall clock) nor before it holds a message.
    typestore : rosbags.typesys.store.Typestore, optional
        Where message definitions and type hashes come from (default ``Stores.ROS2_JAZZY``).
    custom_data : mapping of str to str, optional
        Written to ``custom_data`` of the metadata.
    flush_interval : float, optional
        Seconds between commits (default :data:`DEFAULT_FLUSH_INTERVAL`), in
        [:data:`MIN_FLUSH_INTERVAL`, :data:`MAX_FLUSH_INTERVAL`]: the loss bound
        :attr:`max_loss` after SIGKILL (docs/recording.md).
    sync : bool, optional
        Also fsync at every commit (bounds the loss on a power failure too, at one fsync
        per commit).  Completed files and their metadata are fsynced in any case.

    Raises
    ------
    BagExistsError
        If ``path`` exists (nothing is touched).
    ValueError
        For an unknown storage or a bad limit or interval (the message names it).
    OSError
        If the directory, the reserve or the first file cannot be created (nothing is left).

    Notes
    -----
    Messages given to :meth:`write` are committed every ``flush_interval`` (monotonic clock):
    the open MCAP chunk is closed and written with one ``pwrite``, followed by a provisional
    end (``DataEnd``, a ``Footer`` without summary, magic) that the next commit overwrites;
    sqlite3 inserts the batch in one transaction.  ``metadata.yaml`` is then rewritten
    (temporary file and rename) with the committed counts, so it exists from the start and
    the directory is a readable bag at every moment.  A commit is made by the next
    :meth:`write` once it is due, and by a background thread when no message comes.

    A write error (``ENOSPC``, ``EDQUOT``, ``EIO``, sqlite's ``SQLITE_FULL``) stops the
    recording: the open file is rolled back to its last commit, a reserve file of
    :data:`RESERVE_SIZE` bytes kept in the bag since its start is deleted so that
    ``metadata.yaml`` can be rewritten with the counts really in the files, and
    :class:`BagWriteError` is raised (then by every :meth:`write`; :meth:`close` returns the
    summary).  Thread-safe.  Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", max_file_size: int = 0,
                 max_file_duration: float = 0.0, typestore: Typestore | None = None,
                 custom_data: Mapping[str, str] | None = None, *,
                 flush_interval: float = DEFAULT_FLUSH_INTERVAL, sync: bool = False) -> None:
        path = Path(path)
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        checks: tuple[tuple[str, Callable[[Any], object], object], ...] = (
            ("max_file_size", check_split_size, max_file_size),
            ("max_file_duration", check_split_duration, max_file_duration),
            ("flush_interval", check_flush_interval, flush_interval))
        for name, check, value in checks:
            try:
                check(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name} {exc}") from None
        if path.exists() or path.is_symlink():
            raise BagExistsError(f"{path} exists already; a bag is never overwritten "
                                 f"(choose another output path or remove it)")
        if not path.parent.is_dir():
            raise FileNotFoundError(f"cannot create bag {path}: directory {path.parent} "
                                    f"does not exist")
        self.path = path
        self.storage = storage
        self.max_file_size = int(max_file_size)
        self.max_file_duration_ns = int(round(float(max_file_duration) * _NS))
        self.flush_interval = float(flush_interval)
        self.sync = bool(sync)
        self.typestore = typestore if typestore is not None else get_typestore(Stores.ROS2_JAZZY)
        self.custom_data = dict(custom_data or {})
        self.error: BagWriteError | None = None
        self._topics: list[TopicInfo] = []
        self._written = 0
        self._done: list[tuple[Path, MessageSpan]] = []  # completed files, their content
        self._file: StorageFile | None = None
        self._file_path: Path | None = None
        self._committed = MessageSpan()  # content of the open file
        self._pending = MessageSpan()    # written to the open file, not yet committed
        self._pending_bytes = 0
        self._pending_count = 0          # messages of the open commit
        self._dirty = False              # something to commit (a message or a topic)
        self._closed = False
        self._opened = 0.0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._due = math.inf
        try:
            path.mkdir()
        except FileExistsError:  # created since the check: still never overwrite
            raise BagExistsError(f"{path} exists already; a bag is never overwritten") from None
        self._reserve = path / RESERVE_NAME
        try:
            _make_reserve(self._reserve)
            self._open_file()
            self._write_metadata(sync=True)
        except BaseException:
            self._abandon()
            raise
        self._thread = threading.Thread(target=self._flush_loop, daemon=True,
                                        name=f"bag flush {path.name}")
        self._thread.start()

    # -- topics and messages ----------------------------------------------------------------
    @property
    def max_loss(self) -> float:
        """Loss bound after SIGKILL, s: every message written longer ago than this is in the
        files and in ``metadata.yaml`` (plus the duration of one commit, ~1 ms)."""
        return self.flush_interval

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
            If ``name`` is registered already or the bag is closed.
        BagWriteError
            If the recording stopped.
        """
        topic = TopicInfo.from_typestore(name, msgtype, self.typestore, offered_qos)
        with self._lock:
            self._check_writable()
            if any(t.name == name for t in self._topics):
                raise ValueError(f"topic {name} is registered already")
            self._topics.append(topic)
            topic_id = len(self._topics) - 1
            self._current.add_topic(topic_id, topic)
            self._dirty = True
            return topic_id

    def write(self, topic_id: int, timestamp_ns: int, data: bytes | memoryview,
              publish_time_ns: int | None = None) -> None:
        """Write one serialised (CDR) message of topic ``topic_id``; committed within
        ``flush_interval`` s.

        Parameters
        ----------
        topic_id : int
            From :meth:`add_topic`.
        timestamp_ns : int
            The bag timestamp (rosbag2's receive time; MCAP ``log_time``), ns.
        data : bytes
            The serialised message.
        publish_time_ns : int, optional
            MCAP ``publish_time`` (when the source stamped or sent it), ns; default
            ``timestamp_ns``.  sqlite3 bags have no such column and do not keep it.

        Raises
        ------
        BagWriteError
            If the recording stopped (now or before) because a file could not be written.
        ValueError
            If the bag is closed or ``topic_id`` unknown.
        """
        publish_ns = timestamp_ns if publish_time_ns is None else publish_time_ns
        with self._lock:
            self._check_writable()
            if not 0 <= topic_id < len(self._topics):
                raise ValueError(f"unknown topic id {topic_id}")
            data = bytes(data)
            size = len(data) + self._current.overhead
            if self._split_due(timestamp_ns, size):
                self._guarded(self._split, "splitting")
            self._current.write(topic_id, timestamp_ns, data, publish_ns)
            self._pending.add(topic_id, timestamp_ns)
            self._pending_bytes += size
            self._written += 1
            self._dirty = True
            self._pending_count += 1
            if self._pending_count >= MAX_COMMIT_MESSAGES or time.monotonic() >= self._due:
                self._guarded(self._commit, "committing")

    def set_custom_data(self, key: str, value: str) -> None:
        """Set ``custom_data[key]`` of the metadata (written with the next commit and on
        :meth:`close`; a value equal to the current one changes nothing)."""
        with self._lock:
            if self.custom_data.get(key) != value:
                self.custom_data[key] = str(value)
                self._dirty = True

    def flush(self) -> None:
        """Commit now (what :meth:`write` and the background thread do when it is due)."""
        with self._lock:
            self._check_writable()
            self._guarded(self._commit, "committing")

    @property
    def message_count(self) -> int:
        """Messages accepted by :meth:`write` so far (committed or not)."""
        return self._written

    @property
    def file_count(self) -> int:
        """Files of the bag so far (the one being written included)."""
        return len(self._done) + (self._file is not None)

    @property
    def failed(self) -> bool:
        """Whether the recording stopped on a write error (see :attr:`error`)."""
        return self.error is not None

    # -- closing ----------------------------------------------------------------------------
    def close(self) -> BagSummary:
        """Commit, complete the open file and write ``metadata.yaml``; idempotent.

        Returns
        -------
        BagSummary
            What the bag holds.

        Raises
        ------
        BagWriteError
            If completing the bag failed (it is left readable, as after any write error); a
            later call returns the summary.
        """
        with self._lock:
            first = not self._closed
            self._closed = True
            self._wake.set()
        if threading.current_thread() is not self._thread:
            self._thread.join()
        with self._lock:
            if first and self.error is None:
                self._guarded(self._finish_file, "completing the file")
                self._guarded(lambda: self._write_metadata(sync=True), "writing metadata")
                self._reserve.unlink(missing_ok=True)
            return self._summary()

    def summary(self) -> BagSummary:
        """The files and counts committed so far."""
        with self._lock:
            return self._summary()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals (called with the lock held) ----------------------------------------------
    def _summary(self) -> BagSummary:
        counts = [0] * len(self._topics)
        for _, span in self._spans():
            for topic_id, count in span.counts.items():
                counts[topic_id] += count
        return BagSummary(self.path, tuple(span.info(p) for p, span in self._spans()),
                          {t.name: n for t, n in zip(self._topics, counts)})

    def _check_writable(self) -> None:
        if self.error is not None:
            raise self.error
        if self._closed:
            raise ValueError(f"bag {self.path} is closed")

    def _spans(self) -> list[tuple[Path, MessageSpan]]:
        """Every file of the bag with its committed content."""
        if self._file_path is None:
            return list(self._done)
        return self._done + [(self._file_path, self._committed)]

    def _split_due(self, stamp_ns: int, size: int) -> bool:
        starts = [s for s in (self._committed.start_ns, self._pending.start_ns)
                  if s is not None]
        if not starts or time.monotonic() - self._opened < MIN_SPLIT_INTERVAL:
            return False  # a file holds at least one message and lives a little
        return bool((self.max_file_size
                     and self._current.size + self._pending_bytes + size > self.max_file_size)
                    or (self.max_file_duration_ns
                        and stamp_ns - min(starts) >= self.max_file_duration_ns))

    @property
    def _current(self) -> StorageFile:
        """The open storage file; ``AttributeError`` if none is (as ``None.write`` was)."""
        if self._file is None:
            raise AttributeError(f"bag {self.path}: no storage file is open")
        return self._file

    def _open_file(self) -> None:
        path = self.path / f"{self.path.name}_{len(self._done)}{STORAGES[self.storage]}"
        self._file = STORAGE_FILES[self.storage](path, self.sync)
        self._file_path = path
        self._opened = time.monotonic()
        self._committed, self._pending, self._pending_bytes = MessageSpan(), MessageSpan(), 0
        self._pending_count = 0
        for topic_id, topic in enumerate(self._topics):
            self._file.add_topic(topic_id, topic)
        self._due = time.monotonic() + self.flush_interval

    def _commit_file(self) -> None:
        self._current.commit()
        self._committed.merge(self._pending)
        self._pending, self._pending_bytes, self._dirty = MessageSpan(), 0, False
        self._pending_count = 0
        self._due = time.monotonic() + self.flush_interval

    def _commit(self) -> None:
        if not self._dirty:  # idle: nothing to commit, no I/O
            self._due = time.monotonic() + self.flush_interval
            return
        self._commit_file()
        self._write_metadata(sync=self.sync)

    def _finish_file(self) -> None:
        self._commit_file()
        self._current.finish(metadata_text(self._metadata()))
        self._close_file()

    def _close_file(self) -> None:
        """The open file (completed or rolled back) becomes a completed file of the bag."""
        self._done.append((self._current.path, self._committed))
        self._file, self._file_path, self._committed = None, None, MessageSpan()
        self._pending, self._pending_bytes, self._pending_count = MessageSpan(), 0, 0

    def _split(self) -> None:
        self._finish_file()
        self._open_file()
        self._write_metadata(sync=True)

    def _metadata(self) -> dict[str, Any]:
        summary = self._summary()
        return bag_metadata(self.storage, summary.files, self._topics,
                            [summary.topic_counts[t.name] for t in self._topics],
                            self.custom_data)

    def _write_metadata(self, sync: bool) -> None:
        write_metadata(self.path, self._metadata(), sync)

    def _guarded(self, step: Callable[[], object], doing: str) -> None:
        """Run ``step``; a write error stops the recording (see :meth:`_fail`)."""
        try:
            step()
        except BaseException as exc:
            if not is_write_error(exc):
                raise
            self._fail(exc, doing)

    def _fail(self, exc: BaseException, doing: str) -> None:
        """Roll back to the last commit, free the reserve, rewrite the metadata, raise."""
        file_path, notes = self._file_path, []
        if self._file is not None:
            assert file_path is not None        # (set with the file)
            try:
                self._file.rollback()
            except Exception as again:  # noqa: BLE001 - reported in the message
                notes.append(f"rolling back {file_path.name} failed too ({again}): run "
                             f"viscobeam bag-recover")
            if self._done and self._committed.start_ns is None:
                file_path.unlink(missing_ok=True)  # a split's new file, nothing committed
                self._file, self._file_path = None, None
            else:
                self._close_file()
        self._reserve.unlink(missing_ok=True)
        try:
            self._write_metadata(sync=True)
        except Exception as again:  # noqa: BLE001 - reported in the message
            notes.append(f"{METADATA_NAME} could not be rewritten ({again}), its counts may "
                         f"be stale: run viscobeam bag-recover after freeing space")
        self._closed = True
        self._wake.set()
        summary = self._summary()
        code = errno_of(exc)
        reason = os.strerror(code) if code else f"{type(exc).__name__}: {exc}"
        where = f" {file_path.name}" if file_path else ""
        files = len(summary.files)
        self.error = BagWriteError(
            f"recording into {self.path} stopped: {reason} while {doing}{where}; the bag is "
            f"readable and its {METADATA_NAME} counts its {summary.message_count} messages in "
            f"{files} file{'s' if files != 1 else ''}" + "".join(f"; {n}" for n in notes),
            code, summary)
        raise self.error from exc

    def _abandon(self) -> None:
        """Undo a failed construction: remove what was created."""
        if self._file is not None:
            try:
                self._file.rollback()  # closes it
            except Exception:  # noqa: BLE001 - the start failed already; it is removed next
                pass
        for item in (self._reserve, self._file_path, self.path / METADATA_NAME,
                     *temporary_metadata(self.path)):
            if item is not None:
                item.unlink(missing_ok=True)
        for journal in self.path.glob("*-journal"):
            journal.unlink(missing_ok=True)
        try:
            self.path.rmdir()
        except OSError:  # someone else's file appeared in it: leave that
            pass

    def _flush_loop(self) -> None:
        """Background commits when the due time passes without a :meth:`write`."""
        while True:
            with self._lock:
                if self._closed or self.error is not None:
                    return
                delay = self._due - time.monotonic()
                if delay <= 0:
                    try:
                        self._commit()
                    except Exception as exc:  # noqa: BLE001 - a write error, or a bug:
                        try:                  # either stops the recording, never silently
                            self._fail(exc, "committing")
                        except BagWriteError:
                            return  # kept in self.error: the next write or close reports it
                    delay = self.flush_interval
            self._wake.wait(delay)
