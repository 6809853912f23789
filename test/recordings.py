"""Small recordings for the tests: CDR messages like the simulator's, a bag of them, what
every reader makes of a bag, and a small full disk.

Messages are serialised with ``rosbags``' own CDR serialiser (no rclpy needed) and written by
:class:`~viscobeam_ros.io.rosbag2.writer.BagWriter`.  :func:`survey` opens a bag directory (or a
lone ``.mcap``/``.db3``) with each reader a user of the recorder has -- ``rosbags``'
:class:`~rosbags.highlevel.AnyReader` (what ``viscobeam plot``/``export`` use), ``mcap``'s
seeking reader (summary and chunk indexes) and its non-seeking reader (file order),
``mcap_ros2``'s decoder, and sqlite (read-only, and ``immutable`` as ``rosbags`` opens it) --
and returns what each read, or the error it raised.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader, SeekingReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

from viscobeam_ros.io.rosbag2.writer import BagWriter, qos
from viscobeam_ros.io.runs import DEFAULT_TOPICS
from viscobeam_ros.io.topics import RECORDED_TYPES

#: The ROS 2 Jazzy message types.
TS = get_typestore(Stores.ROS2_JAZZY)
JointState = TS.types["sensor_msgs/msg/JointState"]
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]
Float64 = TS.types["std_msgs/msg/Float64"]
NS = 1_000_000_000


def joint_cdr(k: int, stamp_ns: int, effort=True) -> bytes:
    """CDR of the simulator's ``joint_states`` number ``k`` (position 0.01 k rad)."""
    sec, nsec = divmod(stamp_ns, NS)
    msg = JointState(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=""),
                     name=["hub_joint"], position=np.array([0.01 * k]),
                     velocity=np.array([-0.5 * k]),
                     effort=np.array([2.0 * k] if effort else [], dtype=np.float64))
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def float_cdr(value: float) -> bytes:
    """CDR of a ``std_msgs/msg/Float64``."""
    return bytes(TS.serialize_cdr(Float64(data=value), "std_msgs/msg/Float64"))


def write_run(path, n=50, dt_ns=1_000_000, t0=5 * NS, **kwargs):
    """A bag like the simulator's: joint_states + tip + current per tick, voltage at 1/10."""
    with BagWriter(path, **kwargs) as bag:
        # the unstamped topics only (tip/position, recorded too since issue 24, is not
        # written here: test/io/test_tip_position.py covers it)
        ids = {name: bag.add_topic(f"/{name}", RECORDED_TYPES[name], [qos()])
               for name in DEFAULT_TOPICS if name != "tip/position"}
        for k in range(n):
            recv = t0 + k * dt_ns + 100_000
            bag.write(ids["joint_states"], recv, joint_cdr(k, k * dt_ns))
            bag.write(ids["tip_deflection"], recv + 20_000, float_cdr(1e-3 * k))
            bag.write(ids["motor/current"], recv + 30_000, float_cdr(0.1 * k))
            if k % 10 == 5:
                bag.write(ids["motor/voltage"], recv + 50_000, float_cdr(float(k)))
    return bag.summary()


@dataclass
class Reading:
    """What one reader read: the messages (topic, log time ns, raw bytes), or its error."""

    messages: list = field(default_factory=list)
    error: str = ""

    @property
    def count(self) -> int:
        return len(self.messages)

    def __str__(self) -> str:
        return f"{self.count}" + (f" (then {self.error})" if self.error else "")


@dataclass
class Survey:
    """Readings of one bag by reader name; ``metadata_count`` from its ``metadata.yaml``."""

    readings: dict = field(default_factory=dict)
    metadata_count: int | None = None

    def __str__(self) -> str:
        return ", ".join(f"{k}: {v}" for k, v in self.readings.items()) + \
            f", metadata: {self.metadata_count}"

    def counts(self) -> set:
        """The message counts the readers got (one value if they agree)."""
        return {r.count for r in self.readings.values()}

    def errors(self) -> dict:
        return {k: r.error for k, r in self.readings.items() if r.error}


def _error(exc: Exception) -> str:
    return f"{type(exc).__name__}: {exc}"[:200]


def _anyreader(path: Path) -> Reading:
    reading = Reading()
    try:
        with AnyReader([path], default_typestore=TS) as reader:
            for conn, stamp, raw in reader.messages():
                reader.deserialize(raw, conn.msgtype)
                reading.messages.append((conn.topic, stamp, bytes(raw)))
    except Exception as exc:  # noqa: BLE001 - every reader error is a finding
        reading.error = _error(exc)
    return reading


def _mcap(path: Path, reader_class, decode: bool) -> Reading:
    reading = Reading()
    try:
        with open(path, "rb") as stream:
            reader = reader_class(stream, decoder_factories=[DecoderFactory()])
            if decode:  # file order: a stream reader sorting by time reads all first
                for _, channel, message, _ in reader.iter_decoded_messages(
                        log_time_order=False):
                    reading.messages.append((channel.topic, message.log_time, message.data))
            else:
                for _, channel, message in reader.iter_messages(log_time_order=False):
                    reading.messages.append((channel.topic, message.log_time, message.data))
    except Exception as exc:  # noqa: BLE001
        reading.error = _error(exc)
    return reading


def _sqlite(path: Path, immutable: bool) -> Reading:
    reading = Reading()
    query = "?immutable=1" if immutable else "?mode=ro"
    try:
        conn = sqlite3.connect(f"file:{path}{query}", uri=True)
        try:
            for topic, stamp, data in conn.execute(
                    "SELECT topics.name, timestamp, data FROM messages JOIN topics "
                    "ON topics.id = messages.topic_id ORDER BY messages.id"):
                reading.messages.append((topic, stamp, bytes(data)))
        finally:
            conn.close()
    except Exception as exc:  # noqa: BLE001
        reading.error = _error(exc)
    return reading


def metadata(bag: Path) -> dict:
    """``rosbag2_bagfile_information`` of a bag's ``metadata.yaml``."""
    return YAML(typ="safe").load((Path(bag) / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]


def storage_files(path: Path) -> list[Path]:
    """The storage files of a bag in its metadata's order (or ``[path]`` for a file)."""
    path = Path(path)
    if path.is_file():
        return [path]
    try:
        return [path / name for name in metadata(path)["relative_file_paths"]]
    except (OSError, KeyError, TypeError):
        return sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))


def survey(path: Path) -> Survey:
    """Open ``path`` with every reader (module docstring); per-file readings summed."""
    path = Path(path)
    result = Survey()
    if path.is_dir():
        try:
            result.metadata_count = metadata(path)["message_count"]
        except Exception:  # noqa: BLE001 - no or unreadable metadata: None
            result.metadata_count = None
    result.readings["rosbags"] = _anyreader(path)
    readers = {"mcap-seeking": lambda p: _mcap(p, SeekingReader, False),
               "mcap-stream": lambda p: _mcap(p, NonSeekingReader, False),
               "mcap_ros2": lambda p: _mcap(p, SeekingReader, True),
               "sqlite": lambda p: _sqlite(p, False),
               "sqlite-immutable": lambda p: _sqlite(p, True)}
    for name, read in readers.items():
        files = [p for p in storage_files(path)
                 if (p.suffix == ".mcap") == name.startswith("mcap")]
        if files:
            total = Reading()
            for file in files:
                part = read(file)
                total.messages += part.messages
                total.error = total.error or part.error
            result.readings[name] = total
    return result


def assert_readable(bag: Path, count: int | None = None) -> Survey:
    """Every reader reads the same messages without error (``count`` of them if given), and
    a bag's metadata counts exactly those."""
    found = survey(bag)
    assert not found.errors(), found
    assert len(found.counts()) == 1, found
    if count is not None:
        assert found.counts() == {count}, found
    if Path(bag).is_dir():
        assert found.metadata_count == found.counts().pop(), found
    return found


@contextlib.contextmanager
def small_disk(where: Path, size: int):
    """A tmpfs of ``size`` bytes mounted at ``where`` for the block (skips if not root or
    mounting fails)."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("a full disk is made with a tmpfs mount, which needs root")
    where.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True, text=True, check=False)
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)
