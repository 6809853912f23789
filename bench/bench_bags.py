"""Benchmark of the bag writer: the cost of the crash-tolerance, against its libraries alone.

What :class:`viscobeam_ros.io.rosbag2.writer.BagWriter` adds (commits every ``flush_interval``, a
provisional MCAP end, ``metadata.yaml`` rewritten per commit, the lock and bookkeeping) is
measured against the same messages written by the ``mcap`` package's ``Writer`` alone (one
chunk per 768 KiB, no flush) and by stdlib ``sqlite3`` alone (one ``executemany`` per batch,
no metadata); the metadata rewrite against ``ruamel.yaml``.  CPU time (``process_time``),
best of the repeats.

``python bench/bench_bags.py [--quick]`` prints a Markdown section; :func:`run` returns it.
"""

from __future__ import annotations

import io
import sqlite3
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

from viscobeam_ros.io.rosbag2 import storage as bag_files, writer as bags  # noqa: E402
from viscobeam_ros.io.config import render_yaml  # noqa: E402

#: Messages per run (full / --quick): ticks of the simulator's four 1 kHz-ish streams.
MESSAGES = (100_000, 20_000)
#: Messages per commit: 0.25 s (the default flush interval) of four 1 kHz topics.
PER_COMMIT = 1000
#: Repeats of each measurement (best reported).
REPEATS = (5, 2)
TOPICS = (("/joint_states", "sensor_msgs/msg/JointState"),
          ("/tip_deflection", "std_msgs/msg/Float64"),
          ("/motor/voltage", "std_msgs/msg/Float64"),
          ("/motor/current", "std_msgs/msg/Float64"))
TS = get_typestore(Stores.ROS2_JAZZY)


def _payloads() -> list[bytes]:
    types = TS.types
    joint = types["sensor_msgs/msg/JointState"](
        header=types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](
            sec=1, nanosec=2), frame_id=""), name=["hub_joint"], position=np.array([0.5]),
        velocity=np.zeros(1), effort=np.zeros(1))
    value = types["std_msgs/msg/Float64"](data=0.25)
    return [bytes(TS.serialize_cdr(joint, "sensor_msgs/msg/JointState"))] + \
        [bytes(TS.serialize_cdr(value, "std_msgs/msg/Float64"))] * 3


PAYLOADS = _payloads()


def _cpu(func) -> float:
    start = time.process_time()
    func()
    return time.process_time() - start


def _writer(storage: str, count: int, folder: Path) -> list[float]:
    """BagWriter, a commit every PER_COMMIT messages; returns the commit durations (s)."""
    commits = []
    bag = folder / f"bag-{storage}-{time.monotonic_ns()}"
    with bags.BagWriter(bag, storage, flush_interval=bags.MAX_FLUSH_INTERVAL) as writer:
        ids = [writer.add_topic(name, msgtype) for name, msgtype in TOPICS]
        for k in range(count):
            writer.write(ids[k % 4], 10 ** 18 + k * 250_000, PAYLOADS[k % 4])
            if k % PER_COMMIT == PER_COMMIT - 1:
                start = time.perf_counter()
                writer.flush()
                commits.append(time.perf_counter() - start)
    return commits


def _mcap_alone(count: int) -> None:
    writer = Writer(io.BytesIO(), chunk_size=bag_files.MCAP_CHUNK_SIZE,
                    compression=CompressionType.NONE)
    writer.start(profile="ros2", library="bench")
    ids = []
    for name, msgtype in TOPICS:
        msgdef, _ = TS.generate_msgdef(msgtype, ros_version=2)
        schema = writer.register_schema(msgtype, "ros2msg", msgdef.encode())
        ids.append(writer.register_channel(name, "cdr", schema))
    for k in range(count):
        stamp = 10 ** 18 + k * 250_000
        writer.add_message(ids[k % 4], stamp, PAYLOADS[k % 4], stamp)
    writer.finish()


def _sqlite_alone(count: int, folder: Path) -> None:
    conn = sqlite3.connect(folder / f"alone-{time.monotonic_ns()}.db3", isolation_level=None)
    conn.execute("PRAGMA synchronous=OFF")
    conn.executescript(bag_files.SQLITE_DDL)
    rows = []
    for k in range(count):
        rows.append((k % 4 + 1, 10 ** 18 + k * 250_000, PAYLOADS[k % 4]))
        if len(rows) == PER_COMMIT:
            conn.execute("BEGIN")
            conn.executemany("INSERT INTO messages (topic_id, timestamp, data) VALUES "
                             "(?, ?, ?)", rows)
            conn.execute("COMMIT")
            rows.clear()
    conn.close()


def _metadata() -> dict:
    topics = [bag_files.TopicInfo.from_typestore(n, t, TS, [bags.qos()]) for n, t in TOPICS]
    info = bag_files.bag_metadata("mcap", [bag_files.BagFileInfo(Path("b_0.mcap"), 1, 2, 3)],
                                  topics, [1, 2, 3, 4], {"recorder": "bench"})
    return {bag_files.METADATA_KEY: info}


def run(quick: bool = False) -> str:
    """Run the benchmark; return a Markdown section."""
    k = 1 if quick else 0
    count, repeats = MESSAGES[k], REPEATS[k]
    per = {}
    commits = {"mcap": [], "sqlite3": []}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for _ in range(repeats):  # interleaved, so that load changes hit all alike
            per.setdefault("mcap alone", []).append(_cpu(lambda: _mcap_alone(count)))
            for storage in ("mcap", "sqlite3"):
                times: list[float] = []
                per.setdefault(f"BagWriter {storage}", []).append(
                    _cpu(lambda: times.extend(_writer(storage, count, folder))))
                commits[storage] += times
            alone = _cpu(lambda: _sqlite_alone(count, folder))
            per.setdefault("sqlite3 alone", []).append(alone)
    us = {name: min(values) / count * 1e6 for name, values in per.items()}
    doc = _metadata()
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False

    def ruamel() -> None:
        yaml.dump(doc, io.StringIO())

    n = 200 if quick else 1000
    render = min(common.repeat_timed(lambda: [render_yaml(doc) for _ in range(n)], 5)[0]) / n
    slow = min(common.repeat_timed(lambda: [ruamel() for _ in range(n // 20)], 3)[0]) / (n // 20)
    rows = [
        ("MCAP", common.fmt(us["mcap alone"]), common.fmt(us["BagWriter mcap"]),
         f"{us['BagWriter mcap'] / us['mcap alone']:.2f}",
         common.fmt(1e3 * statistics.median(commits["mcap"])),
         common.fmt(1e3 * max(commits["mcap"]))),
        ("sqlite3", common.fmt(us["sqlite3 alone"]), common.fmt(us["BagWriter sqlite3"]),
         f"{us['BagWriter sqlite3'] / us['sqlite3 alone']:.2f}",
         common.fmt(1e3 * statistics.median(commits["sqlite3"])),
         common.fmt(1e3 * max(commits["sqlite3"]))),
    ]
    share = max(us["BagWriter mcap"], us["BagWriter sqlite3"]) * 4000 / 1e6
    return "\n".join([
        "## Bag writer: the cost of the crash-tolerance (`bench/bench_bags.py`)",
        "",
        f"How measured: {count} messages of the recorder's four streams (an 84-byte "
        f"JointState and three 12-byte Float64, round-robin), close included; CPU time per "
        f"message, best of {repeats} interleaved repeats. *BagWriter* commits every "
        f"{PER_COMMIT} messages (0.25 s of four 1 kHz topics: the default flush interval), "
        f"each commit rewriting `metadata.yaml`; *alone* is the same data through the "
        f"library alone: `mcap.writer.Writer` into memory (768 KiB chunks, no flush), stdlib "
        f"`sqlite3` with one `executemany` transaction per {PER_COMMIT} rows (no metadata, "
        f"no topics table). *commit* = wall time of one `BagWriter.flush()` (chunk or "
        f"transaction, provisional end, metadata rename), median and max.",
        "",
        common.table(["storage", "alone, us/msg", "BagWriter, us/msg", "ratio",
                      "commit median, ms", "commit max, ms"], rows),
        "",
        f"At 4000 messages/s (the simulator's topics) the writer takes {100 * share:.1f} % "
        f"of a core. `metadata.yaml` of four topics: `render_yaml` {1e3 * render:.3f} ms, "
        f"`ruamel.yaml` {1e3 * slow:.2f} ms ({slow / render:.0f}x).",
    ])


def main(argv: list[str] | None = None) -> int:
    return common.script_main(run, __doc__, "fewer messages and repeats", argv)


if __name__ == "__main__":
    sys.exit(main())
