"""Tests of the ``recorder`` node (:mod:`viscobeam_ros.ros.recorder_node`) with real rclpy.

End-to-end: the installed ``recorder`` executable (``lib/viscobeam_ros/recorder``, else the
environment's ``bin/viscobeam-recorder``, else ``python -m viscobeam_ros.ros.recorder_node``)
records what a test node publishes; the bag is read back by ``rosbags`` and by the
independent ``mcap`` reader with ``mcap_ros2``'s decoder.  In-process: the node in a private
context on simulation time.  Every process uses the ``ros_domain`` fixture's domain and
loopback discovery (conftest.py).
"""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rclpy
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from ruamel.yaml import YAML
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from viscobeam_ros.ros.recorder_node import RecorderNode

TS = get_typestore(Stores.ROS2_JAZZY)
TIMEOUT = 20.0
NS = 1_000_000_000


def recorder_command() -> list[str]:
    """The installed recorder executable (see the module docstring)."""
    for exe in (Path(sys.prefix) / "lib" / "viscobeam_ros" / "recorder",
                Path(sys.executable).parent / "viscobeam-recorder"):
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    return [sys.executable, "-m", "viscobeam_ros.ros.recorder_node"]


class Recorder:
    """The recorder subprocess; its output goes to a file."""

    def __init__(self, tmp_path: Path, *args: str) -> None:
        self.log_path = tmp_path / f"recorder-{time.monotonic_ns()}.log"
        self._log = self.log_path.open("w")
        self.proc = subprocess.Popen([*recorder_command(), *args], stdout=self._log,
                                     stderr=subprocess.STDOUT, env=dict(os.environ))

    @property
    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def stop(self, sig=signal.SIGINT, timeout=10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self._log.close()


class Talker:
    """Test-side node publishing on the recorder's topics."""

    def __init__(self, domain: int) -> None:
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("talker", context=self.ctx)

    def publisher(self, msg_type, topic: str, best_effort: bool = False, depth: int = 1000):
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT
                         if best_effort else ReliabilityPolicy.RELIABLE)
        return self.node.create_publisher(msg_type, topic, qos)

    def wait_matched(self, publishers, timeout: float = TIMEOUT) -> None:
        deadline = time.monotonic() + timeout
        while not all(p.get_subscription_count() >= 1 for p in publishers):
            assert time.monotonic() < deadline, "the recorder did not subscribe in time"
            time.sleep(0.02)

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def talker(ros_domain):
    t = Talker(ros_domain)
    yield t
    t.close()


def joint_state(k: int) -> JointState:
    msg = JointState(name=["hub_joint"], position=[0.001 * k], velocity=[-1.0 * k],
                     effort=[2.0 * k])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + k // 1000, (k % 1000) * 1_000_000
    return msg


def metadata(bag: Path) -> dict:
    return YAML(typ="safe").load((bag / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]


def read_rosbags(bag: Path) -> dict:
    """``{topic: [(timestamp, msgtype, message), ...]}`` via rosbags' AnyReader."""
    out: dict = {}
    with AnyReader([bag], default_typestore=TS) as reader:
        for conn, stamp, data in reader.messages():
            out.setdefault(conn.topic, []).append(
                (stamp, conn.msgtype, reader.deserialize(data, conn.msgtype)))
    return out


def read_mcap(bag: Path) -> dict:
    """``{topic: [(log_time, schema name, decoded), ...]}`` via mcap + mcap_ros2, file by file
    in the order metadata.yaml lists them."""
    out: dict = {}
    for name in metadata(bag)["relative_file_paths"]:
        with open(bag / name, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                out.setdefault(channel.topic, []).append(
                    (message.log_time, schema.name, decoded))
    return out


def test_bag_holds_exactly_the_published_messages(tmp_path, talker):
    bag = tmp_path / "run"
    # joint_states and tip_deflection by graph discovery, the others with a given type
    rec = Recorder(tmp_path, "-o", str(bag), "joint_states", "tip_deflection",
                   "--type", "motor/voltage=std_msgs/msg/Float64",
                   "--type", "motor/current=std_msgs/msg/Float64")
    try:
        pubs = {"joint_states": talker.publisher(JointState, "joint_states"),
                "tip_deflection": talker.publisher(Float64, "tip_deflection"),
                "motor/voltage": talker.publisher(Float64, "motor/voltage"),
                "motor/current": talker.publisher(Float64, "motor/current", best_effort=True)}
        talker.wait_matched(pubs.values())
        hashes = {f"/{t}": str(talker.node.get_publishers_info_by_topic(f"/{t}")[0]
                               .topic_type_hash) for t in pubs}
        n = 300
        start = time.time_ns()
        for k in range(n):
            pubs["joint_states"].publish(joint_state(k))
            pubs["tip_deflection"].publish(Float64(data=1e-4 * k))
            if k % 10 == 0:
                pubs["motor/voltage"].publish(Float64(data=-0.5 * k))
            if k % 30 == 0:
                pubs["motor/current"].publish(Float64(data=float(k)))
            time.sleep(0.0005)
        for topic in ("joint_states", "tip_deflection", "motor/voltage"):
            assert pubs[topic].wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        time.sleep(0.2)  # the best-effort samples
        end = time.time_ns()
        assert rec.stop(signal.SIGINT) == 0, rec.log
    finally:
        rec.stop()
    assert "closed" in rec.log

    expected = {"/joint_states": [0.001 * k for k in range(n)],
                "/tip_deflection": [1e-4 * k for k in range(n)],
                "/motor/voltage": [-0.5 * k for k in range(0, n, 10)]}
    types = {"/joint_states": "sensor_msgs/msg/JointState",
             "/tip_deflection": "std_msgs/msg/Float64", "/motor/voltage": "std_msgs/msg/Float64",
             "/motor/current": "std_msgs/msg/Float64"}

    def value(topic, msg):
        return msg.position[0] if topic == "/joint_states" else msg.data

    for rows in (read_rosbags(bag), read_mcap(bag)):
        assert set(rows) == set(types)
        for topic, values in expected.items():
            assert [value(topic, m) for _, _, m in rows[topic]] == values, topic
        # best effort over loopback: in order, a subset of what was sent
        current = [m.data for _, _, m in rows["/motor/current"]]
        sent = [float(k) for k in range(0, n, 30)]
        assert current == [v for v in sent if v in current] and len(current) >= 1
        for topic, items in rows.items():
            assert {ty for _, ty, _ in items} == {types[topic]}
            stamps = [s for s, _, _ in items]
            assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
            assert start <= stamps[0] and stamps[-1] <= end  # receive times, system clock
        joints = [m for _, _, m in rows["/joint_states"]]
        assert [m.header.stamp.nanosec for m in joints[:3]] == [0, 1_000_000, 2_000_000]
        assert list(joints[7].effort) == [14.0] and list(joints[7].name) == ["hub_joint"]

    info = metadata(bag)
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run_0.mcap"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    for topic, meta in topics.items():
        tm = meta["topic_metadata"]
        assert tm["type"] == types[topic]
        assert tm["type_description_hash"] == hashes[topic]  # as the ROS graph reports it
        (profile,) = tm["offered_qos_profiles"]
        assert profile["reliability"] == ("best_effort" if topic == "/motor/current"
                                          else "reliable")
        assert profile["durability"] == "volatile"
    assert topics["/joint_states"]["message_count"] == n


def test_sigterm_while_publishing_leaves_a_complete_split_bag(tmp_path, talker):
    bag = tmp_path / "split"
    rec = Recorder(tmp_path, "-o", str(bag), "--max-bag-duration", "0.25", "tip_deflection")
    stop = threading.Event()
    sent = []
    try:
        pub = talker.publisher(Float64, "tip_deflection")
        talker.wait_matched([pub])

        def publish():
            k = 0
            while not stop.is_set():
                pub.publish(Float64(data=float(k)))
                sent.append(k)
                k += 1
                time.sleep(0.001)

        thread = threading.Thread(target=publish)
        thread.start()
        time.sleep(1.2)
        assert rec.stop(signal.SIGTERM) == 0, rec.log  # while messages keep coming
    finally:
        stop.set()
        rec.stop()
    thread.join()
    info = metadata(bag)
    files = info["relative_file_paths"]
    assert len(files) >= 3
    assert files == [f"split_{k}.mcap" for k in range(len(files))]
    assert sorted(p.name for p in bag.iterdir()) == sorted(files + ["metadata.yaml"])
    for rows in (read_rosbags(bag), read_mcap(bag)):
        values = [m.data for _, _, m in rows["/tip_deflection"]]
        assert len(values) == info["message_count"] > 300
        first = int(values[0])
        assert values == [float(k) for k in range(first, first + len(values))]  # no gap
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"]


@pytest.mark.parametrize("case", ["existing", "unknown-type"])
def test_bad_output_or_type_exits_2_with_one_line(tmp_path, ros_domain, case):
    bag = tmp_path / "old"
    if case == "existing":
        bag.mkdir()
        (bag / "keep.txt").write_text("mine")
        args = ["-o", str(bag)]
        needle = "exists already"
    else:
        args = ["-o", str(bag), "--type", "x=my_pkg/msg/Thing"]
        needle = "my_pkg/msg/Thing"
    proc = subprocess.run([*recorder_command(), *args], capture_output=True, text=True,
                          timeout=TIMEOUT, env=dict(os.environ))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("recorder: error: ")
    assert needle in lines[0]
    if case == "existing":
        assert str(bag) in lines[0]
        assert [p.name for p in bag.iterdir()] == ["keep.txt"]
    else:
        assert not bag.exists()


def test_in_process_on_simulation_time_with_sqlite3(tmp_path, ros_domain):
    """Stamps are the /clock time at which each message was taken; sqlite3 storage."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    bag = tmp_path / "sim"
    try:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("use_sim_time", value=True), Parameter("output", value=str(bag)),
            Parameter("storage", value="sqlite3"), Parameter("topics", value=["ns/x"]),
            Parameter("types", value=["ns/x=std_msgs/msg/Float64"])])
        assert rec.batch_period == 0.0
        talker = rclpy.create_node("talker", context=ctx)
        clock_pub = talker.create_publisher(Clock, "/clock", 10)
        pub = talker.create_publisher(Float64, "ns/x", 10)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(rec)
        executor.add_node(talker)

        def spin_until(condition):
            deadline = time.monotonic() + TIMEOUT
            while not condition():
                assert time.monotonic() < deadline
                executor.spin_once(timeout_sec=0.01)

        spin_until(lambda: pub.get_subscription_count() >= 1
                   and clock_pub.get_subscription_count() >= 1)
        sim_ns = [100 * NS + k * 10_000_000 for k in range(15)]
        for k, t in enumerate(sim_ns):
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(t, NS)
            clock_pub.publish(msg)
            spin_until(lambda t=t: rec.get_clock().now().nanoseconds == t)
            pub.publish(Float64(data=float(k)))
            spin_until(lambda k=k: rec.message_count == k + 1)
        summary = rec.close_bag()
        assert summary.topic_counts == {"/ns/x": 15}
        rec.destroy_node()
        talker.destroy_node()
        executor.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert metadata(bag)["storage_identifier"] == "sqlite3"
    rows = read_rosbags(bag)["/ns/x"]
    assert [s for s, _, _ in rows] == sim_ns
    assert [m.data for _, _, m in rows] == [float(k) for k in range(15)]
    assert metadata(bag)["custom_data"]["timestamps"].startswith("simulation time")
