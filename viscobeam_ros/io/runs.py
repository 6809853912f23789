"""Reading recorded runs: a bag directory, a single ``.mcap``/``.db3`` file or a run CSV.

:func:`read_run` turns any of them into one :class:`~viscobeam_ros.io.tables.RunTable`
(``rosbags``' :class:`~rosbags.highlevel.AnyReader` for bags); how the topics of a bag are put
on one time axis: :func:`table_from_bag` and docs/recording.md.
"""

from __future__ import annotations

import math
import struct
from array import array
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence, cast

import numpy as np
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_typestore

from . import topics as tp
from .rosbag2.storage import STORAGES
from .config import read_yaml_text
from .files import (MAX_BAG_BYTES, MAX_METADATA_BYTES, InputFileError, check_input, error_text,
                    read_input_text)
from ..errors import BagError
from .tables import COLUMNS, RunLogError, RunTable, finite_columns, table_from_csv

if TYPE_CHECKING:
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import Connection
    from rosbags.typesys.store import Typestore
    from rosbags.typesys.stores.ros2_jazzy import sensor_msgs__msg__JointState as JointState

#: Topics a bag is searched for, and the keys of ``read_run``'s ``topics`` argument.
DEFAULT_TOPICS = tp.RECORDED
_NS = 1_000_000_000
#: Bytes of a CDR-serialised ``std_msgs/msg/Float64``: 4-byte encapsulation header, float64.
FLOAT64_BYTES = 12
#: Storage file suffixes read as a bag (those the recorder writes).
STORAGE_SUFFIXES = tuple(STORAGES.values())


def read_run(path: str | Path, topics: Mapping[str, str] | None = None) -> RunTable:
    """Read a bag directory, a single ``.mcap``/``.db3`` file or a CSV file.

    Parameters
    ----------
    path : str or Path
        What to read: a directory holding ``metadata.yaml``, a storage file, or a ``.csv``.
    topics : mapping of str to str, optional
        For a bag: topic names to use for ``joint_states``, ``tip_deflection``,
        ``motor/voltage``, ``motor/current`` (keys as in :data:`DEFAULT_TOPICS`); by default a
        topic is found by its name (the default name with any namespace in front).

    Returns
    -------
    RunTable

    Raises
    ------
    RunLogError
        If the path does not exist, is of an unknown kind, cannot be parsed or holds no
        usable data; the message names the file.
    BagError
        For a bag that cannot be read (damaged: the message names the repair).
    """
    path = Path(path)
    if not path.exists():
        raise RunLogError(f"{path} does not exist")
    try:
        if path.is_dir():
            return table_from_bag(path, topics)
        suffix = path.suffix.lower()
        if suffix in STORAGE_SUFFIXES:
            return table_from_bag(path, topics)
        if suffix == ".csv":
            return table_from_csv(path)
    except (RunLogError, BagError):
        raise
    except InputFileError as exc:  # the file itself (missing, too large, not text)
        raise RunLogError(str(exc)) from None
    raise RunLogError(f"{path}: unknown kind of file {suffix or '(no suffix)'!r}; expected a "
                      f"bag directory, a .mcap or .db3 file, or a .csv file")


def bag_files(path: Path) -> list[Path]:
    """The storage files of a bag (directory: those its ``metadata.yaml`` lists), each
    checked to be a regular file, all of them together at most
    :data:`~viscobeam_ros.io.files.MAX_BAG_BYTES`.

    Checked before ``rosbags`` opens anything, so a FIFO or a device in a bag is refused
    instead of blocking the reader.

    Raises
    ------
    RunLogError
        For a directory without a readable ``metadata.yaml``, metadata without a list of
        files, a listed file that is missing or not a regular file, or too many bytes.
    """
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.exists():
            stored = any(p.suffix in STORAGE_SUFFIXES for p in path.iterdir())
            raise BagError(f"{path} is a directory without metadata.yaml, not a rosbag2 bag"
                           + ("; it holds storage files: 'viscobeam bag-recover' rebuilds "
                              "the metadata" if stored else ""))
        try:
            info = read_yaml_text(read_input_text(meta, "bag metadata file",
                                                  MAX_METADATA_BYTES), f"bag metadata {meta}")
        except InputFileError as exc:  # ConfigError too: the YAML's
            raise BagError(str(exc)) from None
        names = info.get("rosbag2_bagfile_information") if isinstance(info, dict) else None
        names = names.get("relative_file_paths") if isinstance(names, dict) else None
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise BagError(f"bag metadata {meta}: no list of file names "
                           f"(rosbag2_bagfile_information.relative_file_paths)")
        files = [path / PurePath(name).name for name in names]  # as rosbags resolves them
    else:
        files = [path]
    total = 0
    for file in files:
        total += check_input(file, "bag storage file", MAX_BAG_BYTES).st_size
    if total > MAX_BAG_BYTES:
        raise BagError(f"bag {path}: its files hold {total / 1024 ** 3:.3g} GiB, more "
                       f"than the {MAX_BAG_BYTES / 1024 ** 3:.3g} GiB limit of a recording")
    return files


def _match_topic(names: Iterable[str], wanted: str) -> str | None:
    """The topic among ``names`` that is ``wanted`` or ends with ``/wanted``."""
    wanted = wanted.lstrip("/")
    candidates = [n for n in names if n.lstrip("/") == wanted or n.endswith("/" + wanted)]
    candidates.sort(key=lambda n: (n.count("/"), n))  # the least namespaced first
    return candidates[0] if candidates else None


def _float64_value(data: bytes) -> float:
    """``data`` of a CDR-serialised ``std_msgs/msg/Float64``.

    Raises
    ------
    ValueError
        If ``data`` is not :data:`FLOAT64_BYTES` long (up to 7 bytes of padding more) or
        its header is not that of plain CDR.
    """
    if not FLOAT64_BYTES <= len(data) < FLOAT64_BYTES + 8 or data[0] != 0 or data[1] > 1:
        raise ValueError(f"a std_msgs/msg/Float64 message of {len(data)} bytes (expected "
                         f"{FLOAT64_BYTES}: a CDR header and one float64)")
    endian = "<" if data[1] & 1 else ">"
    value: float = struct.unpack_from(endian + "d", data, 4)[0]  # after the 4-byte header
    return value


def table_from_bag(path: str | Path, topics: Mapping[str, str] | None = None) -> RunTable:
    """Read a bag (directory or single storage file) into a :class:`RunTable`.

    Time axis: the ``header.stamp`` of the ``joint_states`` messages (the simulator's
    simulation time), shifted so that the first is ``t = 0`` (:attr:`RunTable.t0`); ``theta``
    and ``omega`` are their first joint's position and velocity.  The ``std_msgs/Float64``
    topics carry no stamp, so they are placed by their bag timestamps (receive times) relative
    to those of the ``joint_states`` messages: ``tip_deflection`` and ``current``, published
    by the simulator in the same tick as ``joint_states``, take the value received nearest in
    time; ``voltage`` (and ``reference``), commands held until the next one, the last value
    received at or before (``nan`` before the first).  Without ``joint_states`` the bag
    timestamps of the most frequent topic are the time axis.

    Parameters
    ----------
    path : str or Path
        Bag directory or ``.mcap``/``.db3`` file.
    topics : mapping of str to str, optional
        See :func:`read_run`.

    Raises
    ------
    RunLogError
        If ``rosbags`` cannot open or decode it, or it holds none of the topics.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.highlevel.anyreader import AnyReaderError
    from rosbags.rosbag2.errors import ReaderError

    path = Path(path)
    kind = "bag" if path.is_dir() else path.suffix.lower().lstrip(".")
    chosen = dict(topics or {})
    bag_files(path)
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            by_topic: dict[str, list[Connection]] = {}
            for conn in reader.connections:
                by_topic.setdefault(conn.topic, []).append(conn)
            listing = {name: (conns[0].msgtype, sum(c.msgcount for c in conns))
                       for name, conns in by_topic.items()}
            found = {}
            for key in DEFAULT_TOPICS:
                name = chosen.get(key) or _match_topic(by_topic, key)
                if name is not None and name in by_topic:
                    found[key] = name
            ref = _match_topic([n for n, (ty, _) in listing.items() if ty == tp.FLOAT64],
                               tp.REFERENCE_NAME)
            if ref is not None and ref not in found.values():
                found[tp.REFERENCE_NAME] = ref
            series, decode_notes = _read_series(reader, by_topic, found, path)
    except BagError:
        raise
    except (AnyReaderError, ReaderError) as exc:
        raise BagError(f"cannot read bag {path}: {error_text(exc)} (if a crash cut it "
                       f"short, 'viscobeam bag-recover' repairs it)") from None
    except Exception as exc:  # noqa: BLE001 - any failure of the readers on corrupt data
        # rosbags' and mcap's readers meet corrupt bytes with whatever the decoding step
        # raises (IndexError, TypeError, OverflowError, MemoryError, sqlite3 errors, ...):
        # every one is a damaged recording, reported as such
        raise BagError(f"cannot read bag {path}: damaged or not a rosbag2 recording "
                       f"({type(exc).__name__}: {error_text(exc)}; 'viscobeam "
                       f"bag-recover' keeps what is intact)") from None
    return _align(series, found, listing, path, kind, decode_notes)


def _read_series(reader: AnyReader, by_topic: Mapping[str, Sequence[Connection]],
                 found: Mapping[str, str],
                 path: Path) -> tuple[dict[str, dict[str, NDArray[Any]]], list[str]]:
    """Per wanted topic: bag times (ns) and values, in bag-time order; notes on messages
    that could not be decoded (left out)."""
    wanted = {name: key for key, name in found.items()}
    conns = [c for name in wanted for c in by_topic[name]]
    # compact arrays, not lists of Python numbers: 8 bytes per value (int64 or float64 by
    # key, which the type of a dict cannot tell apart)
    raw: dict[str, dict[str, array[Any]]] = {
        key: {"recv": array("q"), "stamp": array("q"), "a": array("d"), "b": array("d")}
        for key in found}
    for name, key in wanted.items():
        msgtype = by_topic[name][0].msgtype
        expected = tp.RECORDED_TYPES.get(key, tp.FLOAT64)
        allowed = (tp.POINT_STAMPED,) if expected == tp.POINT_STAMPED else (tp.FLOAT64,
                                                                            tp.JOINT_STATE)
        if msgtype not in allowed:
            raise BagError(f"bag {path}: topic {name} has type {msgtype}, expected {expected}")
    undecodable: dict[str, int] = {}
    for conn, timestamp, data in reader.messages(connections=conns):
        out = raw[wanted[conn.topic]]
        try:
            values: tuple[float, ...]
            if conn.msgtype == tp.FLOAT64:
                values = (_float64_value(data),)
            elif conn.msgtype == tp.POINT_STAMPED:  # tip/position: the deflection is y
                point = _deserialize(reader.typestore, data, conn.msgtype)
                header = point.header  # type: ignore[attr-defined]
                values = (float(point.point.y),)  # type: ignore[attr-defined]
                out["stamp"].append(header.stamp.sec * _NS + header.stamp.nanosec)
            else:
                # a JointState: its type checked above (rosbags types its messages object)
                msg = cast("JointState", _deserialize(reader.typestore, data, conn.msgtype))
                stamp = msg.header.stamp.sec * _NS + msg.header.stamp.nanosec
                values = (float(msg.position[0]) if len(msg.position) else math.nan,
                          float(msg.velocity[0]) if len(msg.velocity) else math.nan)
                out["stamp"].append(stamp)
        except Exception:  # noqa: BLE001 - one damaged message: left out and counted
            undecodable[conn.topic] = undecodable.get(conn.topic, 0) + 1
            continue
        out["recv"].append(timestamp)
        for column, value in zip("ab", values):
            out[column].append(value)
    series = {key: {k: np.frombuffer(v, dtype=np.int64 if v.typecode == "q" else float)
                    for k, v in columns.items()} for key, columns in raw.items()}
    notes = [f"{n} messages of {topic} could not be decoded and were left out"
             for topic, n in undecodable.items()]
    return series, notes


def _deserialize(typestore: Typestore, data: bytes, msgtype: str) -> object:
    """``typestore.deserialize_cdr``, tolerant of trailing alignment padding.

    Fast CDR 2 (Jazzy) aligns an empty sequence of 8-byte elements, so a ``JointState``
    with an empty ``effort`` ends with 4 bytes of padding, one more than ``rosbags`` accepts
    after the last field; such a message is decoded with ``rosbags``' own field decoder.
    """
    from rosbags.serde import SerdeError
    try:
        return typestore.deserialize_cdr(data, msgtype)
    except SerdeError:
        if len(data) < 4 or bytes(data[:2]) not in (b"\x00\x00", b"\x00\x01"):
            raise
        msgdef = typestore.get_msgdef(msgtype)
        decode = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
        message, end = decode(data[4:], 0, msgdef.cls, typestore)
        if len(data) - 4 - end > 7:  # more than alignment padding: not this type
            raise
        return message


def _sample(recv: NDArray[np.int64], values: NDArray[np.float64], at: NDArray[np.int64],
            nearest: bool) -> NDArray[np.float64]:
    """``values`` (received at ``recv``, increasing) at the times ``at``."""
    if recv.size == 0:
        return np.full(at.size, math.nan)
    right = np.searchsorted(recv, at, side="right")
    if nearest:
        hi = np.clip(right, 0, recv.size - 1)
        lo = np.clip(right - 1, 0, recv.size - 1)
        pick: NDArray[np.intp] = np.where(np.abs(recv[hi] - at) < np.abs(at - recv[lo]), hi, lo)
        picked: NDArray[np.float64] = values[pick]
        return picked
    out: NDArray[np.float64] = values[np.clip(right - 1, 0, recv.size - 1)].copy()
    out[right == 0] = math.nan
    return out


def _align(series: Mapping[str, Mapping[str, NDArray[Any]]], found: Mapping[str, str],
           listing: dict[str, tuple[str, int]], path: Path, kind: str,
           decode_notes: Sequence[str] = ()) -> RunTable:
    # either tip topic gives the tip column: only both missing is worth a note
    tips = (tp.TIP, tp.TIP_POSITION)
    notes = [f"no topic {key} in the bag" for key in DEFAULT_TOPICS if key not in found
             and not (key in tips and any(k in found for k in tips))]
    notes += decode_notes
    received = {key: (int(s["recv"].size), int(s["recv"][0]), int(s["recv"][-1]))
                for key, s in series.items() if s["recv"].size}
    gaps = 0
    joint = series.get(tp.JOINT_STATES)
    if joint is not None and joint["recv"].size:
        base_recv = joint["recv"]
        t0_ns = int(joint["stamp"][0])
        t = (joint["stamp"] - t0_ns) / _NS
        theta, omega = joint["a"], joint["b"]
        steps = np.diff(joint["stamp"])
        if steps.size > 2:
            typical = float(np.median(steps))
            gaps = int(np.sum(np.round(steps[steps > 1.5 * typical] / typical) - 1)) \
                if typical > 0 else 0
            if gaps:
                notes.append(f"{gaps} samples missing in the joint_states stamps (not "
                             f"recorded, or not published)")
    else:
        others = [s for s in series.values() if s["recv"].size]
        if not others:
            raise BagError(f"bag {path} holds no message of the topics "
                           f"{', '.join(DEFAULT_TOPICS)} (it has: "
                           f"{', '.join(listing) or 'no topics'})")
        base_recv = max(others, key=lambda s: s["recv"].size)["recv"]
        t0_ns = int(base_recv[0])
        t = (base_recv - t0_ns) / _NS
        theta = omega = np.full(base_recv.size, math.nan)
    columns = {"t": t, "theta": theta, "omega": omega}
    for key, column, nearest in ((tp.TIP, "tip_deflection", True),
                                 (tp.VOLTAGE, "voltage", False),
                                 (tp.CURRENT, "current", True),
                                 (tp.REFERENCE_NAME, tp.REFERENCE_NAME, False)):
        s = series.get(key)
        if s is None:
            if column != tp.REFERENCE_NAME:
                columns[column] = np.full(t.size, math.nan)
            continue
        columns[column] = _sample(s["recv"], s["a"], base_recv, nearest)
    stamped = series.get(tp.TIP_POSITION)
    if stamped is not None and stamped["stamp"].size and joint is not None \
            and joint["recv"].size:
        # the stamped tip, paired with joint_states by stamp (exact when they share them)
        order = np.argsort(stamped["stamp"], kind="stable")
        columns["tip_deflection"] = _sample(stamped["stamp"][order], stamped["a"][order],
                                            joint["stamp"], True)
    columns = {name: columns[name] for name in COLUMNS + (tp.REFERENCE_NAME,) if name in columns}
    columns, more = finite_columns(columns, path)
    return RunTable(columns, path, kind, t0_ns / _NS, listing, received, gaps,
                    tuple(notes + more))
