"""Tests of the ``recorder`` node (:mod:`viscobeam_ros.ros.recorder_node`) with real rclpy.

End-to-end: the installed ``recorder`` executable (``lib/viscobeam_ros/recorder``, else the
environment's ``bin/viscobeam-recorder``, else ``python -m viscobeam_ros.ros.recorder_main``)
records what a test node publishes; the bag is read back by every reader of :mod:`recordings`
(rosbags, mcap's seeking and stream readers, mcap_ros2, sqlite).  What is lost or kept is
counted by the sequence numbers the test publishes, and the loss after SIGKILL by the publish
times of the messages missing at the end.  In-process: the node in a private context on
simulation time.  Every process uses the ``ros_domain`` fixture's domain and loopback
discovery (conftest.py).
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
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from recordings import NS, TS, assert_readable, metadata, small_disk, storage_files, survey
from viscobeam_ros.io.rosbag2 import writer as bags
from viscobeam_ros.io.rosbag2.recovery import recorded_losses, recover
from viscobeam_ros.ros import recorder_main, recorder_node
from viscobeam_ros.ros.dds_memory import DYNAMIC_HISTORY, PROFILES_ENV
from viscobeam_ros.ros.recorder_node import RecorderNode

TIMEOUT = 20.0
#: Slack of the SIGKILL loss bound beyond max_loss, s: DDS delivery, the recorder's batching
#: pause and one commit (~1 ms), and scheduling on a loaded 2-core machine.
LOSS_SLACK = 0.25
#: When the SIGKILL tests kill, s after the first split: not at a commit boundary.
KILL_DELAY = {"mcap": 0.13, "sqlite3": 0.37}
#: Size of the full-disk tmpfs, bytes (the bag's reserve takes 256 KiB of it).
DISK_SIZE = 2 * 1024 * 1024
#: Joints per JointState of the full-disk test (~1 kB a message: the disk fills in ~1 s).
BIG_JOINTS = 40


def recorder_command() -> list[str]:
    """The installed recorder executable (see the module docstring)."""
    for exe in (Path(sys.prefix) / "lib" / "viscobeam_ros" / "recorder",
                Path(sys.executable).parent / "viscobeam-recorder"):
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    return [sys.executable, "-m", "viscobeam_ros.ros.recorder_main"]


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


def spin_executor_until(executor, condition) -> None:
    """Spin ``executor`` until ``condition()`` holds (fails after :data:`TIMEOUT` s)."""
    deadline = time.monotonic() + TIMEOUT
    while not condition():
        assert time.monotonic() < deadline
        executor.spin_once(timeout_sec=0.01)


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
    # the executable's default, merged into the loopback profile of conftest.py
    profile = os.environ[PROFILES_ENV]
    assert f"{DYNAMIC_HISTORY} (freed once taken, merged into {profile})" in rec.log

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


class Sequence:
    """A publisher thread sending ``Float64`` 0, 1, 2, ... on ``seq`` at about 1 kHz, with
    the wall-clock time (``time.time_ns()``) just before each publish."""

    def __init__(self, talker: Talker) -> None:
        self.pub = talker.publisher(Float64, "seq")
        self.sent: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> "Sequence":
        self._thread.start()
        return self

    def _run(self) -> None:
        k = 0
        while not self._stop.is_set():
            self.sent.append(time.time_ns())
            self.pub.publish(Float64(data=float(k)))
            k += 1
            time.sleep(0.001)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def big_joint_state(k: int) -> JointState:
    """A JointState of :data:`BIG_JOINTS` joints whose positions are ``k``."""
    return JointState(name=["j"] * BIG_JOINTS, position=[float(k)] * BIG_JOINTS)


def seq_values(messages) -> list[int]:
    """The ``/seq`` values of a reading of :func:`recordings.survey`, in file order."""
    out = []
    for topic, _, data in messages:
        if topic == "/seq":
            out.append(int(TS.deserialize_cdr(bytes(data), "std_msgs/msg/Float64").data))
    return out


def wait_for(condition, what: str, timeout: float = TIMEOUT, poll: float = 0.01) -> None:
    """Poll ``condition`` until true (a hang guard: the timeout is no timing check)."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(poll)


def killed_inside_a_commit(bag: Path) -> bool:
    """Whether a kill landed inside a commit's write (~0.1 % of kills): an MCAP file that
    does not end with the magic, or a sqlite3 hot journal.  Readers then need bag-recover
    (docs/recording.md)."""
    for path in storage_files(bag):
        if path.suffix == ".mcap" and path.read_bytes()[-8:] != b"\x89MCAP0\r\n":
            return True
        journal = path.with_name(path.name + "-journal")
        if journal.exists() and journal.stat().st_size:
            return True
    return False


@pytest.mark.parametrize("storage", list(bags.STORAGES))
def test_sigkill_loses_at_most_max_loss_and_leaves_a_readable_split_bag(tmp_path, talker,
                                                                        storage):
    """kill -9 while recording (split by duration at the minimum): the bag opens in every
    reader as it is, holds 0, 1, ..., K-1 of what was published, and what is missing was
    published within max_loss (+ LOSS_SLACK) of the kill."""
    bag = tmp_path / "killed"
    rec = Recorder(tmp_path, "-o", str(bag), "-s", storage, "--max-bag-duration",
                   str(bags.MIN_SPLIT_DURATION), "--type", "seq=std_msgs/msg/Float64")
    source = Sequence(talker)
    try:
        talker.wait_matched([source.pub])
        source.start()
        second = bag / f"killed_1{bags.STORAGES[storage]}"
        wait_for(second.exists, "the first split")
        time.sleep(KILL_DELAY[storage])  # some moment of the recording
        killed = time.time_ns()
        rec.proc.kill()
        assert rec.stop() == -signal.SIGKILL
    finally:
        source.stop()
        rec.stop()
    inside = killed_inside_a_commit(bag)
    if inside:  # rare: the documented case that needs bag-recover first
        recover(bag)
    found = survey(bag)
    assert not found.errors() and len(found.counts()) == 1, found
    kept = found.counts().pop()
    values = seq_values(found.readings["rosbags"].messages)
    assert values == list(range(kept)), "a hole inside the recording"
    for reading in found.readings.values():
        assert seq_values(reading.messages) == values
    assert len(source.sent) > kept >= 1
    lost_span = (killed - source.sent[kept]) / NS  # the first message missing, to the kill
    assert lost_span <= bags.DEFAULT_FLUSH_INTERVAL + LOSS_SLACK, \
        f"the last {lost_span:.3f} s before the kill were lost ({rec.log[-500:]})"
    info = metadata(bag)
    assert len(info["relative_file_paths"]) >= 2
    assert all((bag / name).exists() for name in info["relative_file_paths"])
    assert info["message_count"] <= kept  # at most one commit behind the files
    report = recover(bag)  # then metadata and summaries are complete
    assert report.message_count == kept
    assert_readable(bag, kept)
    if storage == "mcap":
        for path in storage_files(bag):
            with open(path, "rb") as stream:
                assert make_reader(stream).get_summary() is not None


def test_split_by_duration_at_the_minimum_drops_nothing_and_honours_sigint(tmp_path, talker):
    bag = tmp_path / "split"
    # also: rmw_fastrtps's own reader histories (the option that keeps them)
    rec = Recorder(tmp_path, "-o", str(bag), "--max-bag-duration",
                   str(bags.MIN_SPLIT_DURATION), "--type", "seq=std_msgs/msg/Float64",
                   "--dds-history", "preallocated")
    source = Sequence(talker)
    try:
        talker.wait_matched([source.pub])
        source.start()
        wait_for((bag / "split_1.mcap").exists, "a split")
        assert rec.stop(signal.SIGINT) == 0, rec.log  # while messages keep coming
    finally:
        source.stop()
        rec.stop()
    assert DYNAMIC_HISTORY not in rec.log
    info = metadata(bag)
    files = info["relative_file_paths"]
    assert len(files) >= 2 and files == [f"split_{k}.mcap" for k in range(len(files))]
    assert sorted(p.name for p in bag.iterdir()) == sorted(files + ["metadata.yaml"])
    found = assert_readable(bag)
    for reading in found.readings.values():
        values = seq_values(reading.messages)
        assert values == list(range(len(values))), "a message dropped inside the recording"
    assert info["message_count"] == len(values)
    starts = [item["starting_time"]["nanoseconds_since_epoch"] for item in info["files"]]
    assert all(b - a >= bags.MIN_SPLIT_DURATION * NS for a, b in zip(starts, starts[1:]))
    for item in info["files"]:
        assert item["duration"]["nanoseconds"] < bags.MIN_SPLIT_DURATION * NS
        with open(bag / item["path"], "rb") as stream:  # every file complete on its own
            assert make_reader(stream).get_summary().statistics.message_count == \
                item["message_count"]


def test_a_full_disk_stops_with_exit_1_and_a_readable_truthful_bag(tmp_path, talker):
    with small_disk(tmp_path / "disk", DISK_SIZE) as disk:
        bag = disk / "full"
        rec = Recorder(tmp_path, "-o", str(bag), "--type", "big=sensor_msgs/msg/JointState")
        pub = talker.publisher(JointState, "big")
        try:
            talker.wait_matched([pub])
            k = 0
            while rec.proc.poll() is None:  # until the recorder stops by itself
                assert k < 100_000, "the disk never filled"
                pub.publish(big_joint_state(k))
                k += 1
                time.sleep(0.0005)
            status = rec.stop()
        finally:
            rec.stop()
        log = rec.log
        assert status == 1, log
        last = log.strip().splitlines()[-1]
        assert last.startswith(f"recorder: error: recording into {bag} stopped: No space left "
                               f"on device") and "readable" in last, log
        assert "Traceback" not in log
        found = assert_readable(bag)  # metadata.yaml counts exactly what the file holds
        values = [int(TS.deserialize_cdr(bytes(d), "sensor_msgs/msg/JointState").position[0])
                  for _, _, d in found.readings["rosbags"].messages]
        assert values and values == list(range(len(values)))
        assert f"counts its {len(values)} messages" in last
        assert sorted(p.name for p in bag.iterdir()) == ["full_0.mcap", "metadata.yaml"]


@pytest.mark.parametrize("args, words", [
    (["--qos-depth", "-1"], "argument --qos-depth: qos_depth = -1 is out of range"),
    (["--qos-depth", "99999999999"], "argument --qos-depth: qos_depth = 99999999999"),
    (["--qos-depth", "many"], "argument --qos-depth: 'many' is not an integer"),
    (["--max-bag-size", "-1"], "argument --max-bag-size: max_bag_size = -1 is out of range"),
    (["--max-bag-size", "1024"], "argument --max-bag-size: max_bag_size must be 0 (no limit) "
                                 "or 1048576"),
    (["--max-bag-duration", "nan"], "argument --max-bag-duration: max_bag_duration = nan is "
                                    "not finite"),
    (["--max-bag-duration", "-1"], "argument --max-bag-duration: max_bag_duration = -1.0 is "
                                   "out of range"),
    (["--max-bag-duration", "inf"], "argument --max-bag-duration: max_bag_duration = inf"),
    (["--max-bag-duration", "0.25"], "at most one split a second"),
    (["--flush-interval", "0"], "argument --flush-interval: flush_interval = 0.0 is out of "
                                "range"),
    (["--flush-interval", "1e400"], "argument --flush-interval: flush_interval = inf"),
    (["--dds-history", "static"], "argument --dds-history: invalid choice: 'static'"),
])
def test_bad_options_exit_2_with_one_line_naming_the_option(tmp_path, capsys, args, words):
    """Checked before rclpy starts (in this process: the parser is all that runs)."""
    status = recorder_main.run(["recorder", "-o", str(tmp_path / "bag"), *args])
    out, err = capsys.readouterr()
    assert status == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("recorder: error: ") and words in lines[0]
    assert not (tmp_path / "bag").exists()


def test_bad_parameters_output_or_type_exit_2_with_one_line(tmp_path, ros_domain):
    """Bad -p values, an existing output, an unknown type: one line, status 2, nothing
    created (the processes run side by side)."""
    existing = tmp_path / "old"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    bag = str(tmp_path / "new")
    cases = [
        (["-o", bag, "--ros-args", "-p", "qos_depth:=abc"],
         "parameter qos_depth = 'abc' has type string, expected integer"),
        (["-o", bag, "--ros-args", "-p", "max_bag_duration:=1e400"], "max_bag_duration"),
        (["-o", bag, "--ros-args", "-p", "max_bag_size:=1024"],
         "parameter max_bag_size must be 0 (no limit) or 1048576"),
        (["-o", bag, "--ros-args", "-p", "topics:=5"], "parameter topics = 5 has type integer"),
        (["-o", str(existing)], f"{existing} exists already"),
        (["-o", bag, "--type", "x=my_pkg/msg/Thing"], "my_pkg/msg/Thing"),
    ]
    procs = [subprocess.Popen([*recorder_command(), *args], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=dict(os.environ))
             for args, _ in cases]
    for proc, (args, words) in zip(procs, cases):
        out, err = proc.communicate(timeout=TIMEOUT * 3)
        assert proc.returncode == 2, (args, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("recorder: error: "), (args, err)
        assert words in lines[0], (args, err)
    assert [p.name for p in existing.iterdir()] == ["keep.txt"]
    assert not Path(bag).exists()


def stop_signals_held(pid: int) -> bool:
    """Whether process ``pid`` blocks SIGINT and SIGTERM (its SigBlk mask in /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigBlk:"):
            mask = int(line.split()[1], 16)
            return all(mask >> (sig - 1) & 1 for sig in (signal.SIGINT, signal.SIGTERM))
    return False


def test_sigint_during_start_up_stops_cleanly(tmp_path, ros_domain):
    """SIGINT while the recorder imports and starts: from the moment it holds the stop
    signals, and 0.1 s and 0.25 s later (three recorders side by side).  Each exits 0
    without a traceback, and any bag left is a complete one."""
    runs = []
    for delay in (0.0, 0.1, 0.25):
        bag, log = tmp_path / f"early{delay}", tmp_path / f"early{delay}.log"
        with open(log, "w") as out:
            proc = subprocess.Popen([*recorder_command(), "-o", str(bag)], stdout=out,
                                    stderr=subprocess.STDOUT, env=dict(os.environ))
        runs.append((delay, bag, log, proc))
    try:
        for delay, _, _, proc in runs:
            wait_for(lambda: proc.poll() is not None or stop_signals_held(proc.pid),
                     "the recorder to hold its stop signals", poll=0.001)
        for delay, _, _, proc in runs:
            threading.Timer(delay, proc.send_signal, (signal.SIGINT,)).start()
        for delay, bag, log, proc in runs:
            status = proc.wait(timeout=TIMEOUT)
            text = log.read_text()
            assert status == 0 and "Traceback" not in text, (delay, text)
            if bag.exists():
                assert_readable(bag, 0)
    finally:
        for _, _, _, proc in runs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_a_failed_bag_is_an_error_status_and_exit_1(tmp_path, ros_domain):
    """In process: the disk fills while recording; the node stops taking messages, its
    status turns ERROR with the reason, and closing returns exit status 1."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    try:
        with small_disk(tmp_path / "disk", DISK_SIZE) as disk:
            bag = disk / "full"
            rec = RecorderNode(context=ctx, parameter_overrides=[
                Parameter("output", value=str(bag)), Parameter("topics", value=["big"]),
                Parameter("types", value=["big=sensor_msgs/msg/JointState"])])
            talker = rclpy.create_node("talker", context=ctx)
            statuses = []
            talker.create_subscription(DiagnosticArray, "diagnostics",
                                       lambda msg: statuses.extend(msg.status), 10)
            pub = talker.create_publisher(JointState, "big", 10)
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(rec)
            executor.add_node(talker)
            deadline = time.monotonic() + TIMEOUT
            k = 0
            while not rec.check_bag():
                assert time.monotonic() < deadline, "the disk never filled"
                pub.publish(big_joint_state(k))
                k += 1
                executor.spin_once(timeout_sec=0.001)
            assert "No space left on device" in str(rec.failure)
            assert recorder_main.finish(rec) == 1
            while not any(s.level == DiagnosticStatus.ERROR for s in statuses):
                assert time.monotonic() < deadline, "no ERROR status"
                executor.spin_once(timeout_sec=0.01)
            error = next(s for s in statuses if s.level == DiagnosticStatus.ERROR)
            assert "failed" in error.message and "No space left on device" in error.message
            values = {kv.key: kv.value for kv in error.values}
            assert int(values["committed"]) == rec.summary.message_count > 0
            assert_readable(bag, rec.summary.message_count)
            rec.destroy_node()
            talker.destroy_node()
            executor.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)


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
            spin_executor_until(executor, condition)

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


#: Messages of the flood test: the 1 kHz-like topic and the flooded one.
PACED_COUNT = 2000
FLOOD_COUNT = 30000


def test_a_flood_on_one_topic_loses_nothing_of_it_nor_of_a_1khz_topic(tmp_path, talker):
    """One topic flooded as fast as this process can publish (reliable, keep all) while a
    ~1 kHz topic is published from another thread; the recorder with its defaults (keep-all
    subscriptions, taken in rounds).  The bag has every message of both, counted by their
    stamps and values, and the recorder counts nothing lost.  The paced publisher keeps its
    whole run (the writer-side history docs/recording.md recommends: a writer that
    overwrites unacknowledged samples loses them whatever the reader does)."""
    bag = tmp_path / "flood"
    rec = Recorder(tmp_path, "-o", str(bag), "--type", "paced=sensor_msgs/msg/JointState",
                   "--type", "flooded=std_msgs/msg/Float64")
    try:
        paced = talker.publisher(JointState, "paced", depth=PACED_COUNT)
        flooded = talker.node.create_publisher(
            Float64, "flooded", QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL))
        talker.wait_matched([paced, flooded])

        def publish_paced():
            for k in range(PACED_COUNT):
                paced.publish(joint_state(k))
                time.sleep(0.001)

        thread = threading.Thread(target=publish_paced)
        thread.start()
        k = 0
        while k < FLOOD_COUNT:
            try:
                flooded.publish(Float64(data=float(k)))
            except RuntimeError:  # the keep-all writer stayed full (the recorder's refusal)
                continue          # is back-pressure, not loss: publish it again
            k += 1
        thread.join()
        for pub in (paced, flooded):
            assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=60))
        assert rec.stop(signal.SIGINT) == 0, rec.log
    finally:
        rec.stop()
    rows = read_rosbags(bag)
    stamps = [m.header.stamp.sec * NS + m.header.stamp.nanosec for _, _, m in rows["/paced"]]
    assert stamps == [(100 + k // 1000) * NS + (k % 1000) * 1_000_000
                      for k in range(PACED_COUNT)]
    assert [m.data for _, _, m in rows["/flooded"]] == [float(k) for k in range(FLOOD_COUNT)]
    assert recorder_node.LOST_KEY not in metadata(bag)["custom_data"]
    assert recorded_losses(bag) == ""
    assert "lost" not in rec.log
    assert rec.log.count("reliable, keep all)") == 2  # the default history: keep all


def test_messages_lost_before_the_recorder_are_counted_and_reported(tmp_path, ros_domain):
    """A keep-last history of 5 that is not taken while 200 messages arrive keeps the last 5:
    the recorder counts the 195 others from the publisher's sequence numbers, and says so on
    /diagnostics (WARN), in its bag's metadata and when it closes."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    bag = tmp_path / "lossy"
    statuses = []
    try:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("output", value=str(bag)), Parameter("qos_depth", value=5),
            Parameter("topics", value=["x"]),
            Parameter("types", value=["x=std_msgs/msg/Float64"])])
        talker = rclpy.create_node("talker", context=ctx)
        talker.create_subscription(DiagnosticArray, "/diagnostics",
                                   lambda m: statuses.extend(m.status), 100)
        pub = talker.create_publisher(Float64, "x", QoSProfile(depth=1000))
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(rec)
        executor.add_node(talker)

        def spin_until(condition):
            spin_executor_until(executor, condition)

        spin_until(lambda: pub.get_subscription_count() >= 1 and rec._topics["/x"].writers)
        pub.publish(Float64(data=0.0))
        spin_until(lambda: rec.message_count == 1)  # the sequence baseline
        for k in range(1, 201):  # the recorder does not spin: its history keeps the last 5
            pub.publish(Float64(data=float(k)))
        assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        spin_until(lambda: rec.message_count == 6)
        assert rec.lost == {"/x": 195}
        rec.publish_status()
        spin_until(lambda: any(s.values and dict((v.key, v.value) for v in s.values)
                               .get("lost") == "195" for s in statuses))
        summary = rec.close_bag()
        rec.destroy_node()
        talker.destroy_node()
        executor.shutdown()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert summary.topic_counts == {"/x": 6}
    assert [m.data for _, _, m in read_rosbags(bag)["/x"]] == [0.0, *map(float, range(196, 201))]
    assert metadata(bag)["custom_data"][recorder_node.LOST_KEY] == "/x 195"
    assert recorded_losses(bag) == "/x 195"  # what the demo and the soak report
    lost = [s for s in statuses if dict((v.key, v.value) for v in s.values).get("lost")
            == "195"]
    assert lost and all(s.level == DiagnosticStatus.WARN and "195 messages lost" in s.message
                        for s in lost if s.level != DiagnosticStatus.STALE)


def test_sequence_gaps_count_only_with_a_single_publisher():
    """The loss bookkeeping of one topic: gaps of one publisher's sequence numbers count; a
    number that goes back (another writer, a restart) or several publishers void the
    baseline instead of counting."""
    topic = recorder_node._Recorded("/t", "std_msgs/msg/Float64", writers=1)
    for seq in (10, 11, 14, 15):
        topic.sequence(seq)
    assert topic.gaps == 2
    topic.sequence(3)  # goes back: no count, no baseline until the graph is polled again
    assert (topic.gaps, topic.last_seq, topic.writers) == (2, None, 0)
    topic.sequence(40)
    assert topic.gaps == 2
    topic.writers = 2
    for seq in (50, 60):
        topic.sequence(seq)
    assert topic.gaps == 2 and topic.lost == 2
    topic.lost_events = 7  # the DDS status counts what the sequence numbers cannot see
    assert topic.lost == 7
