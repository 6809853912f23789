"""Bag replay: :mod:`viscobeam_ros.io.rosbag2.playback` (ROS-free) and
:mod:`viscobeam_ros.ros.player` with real rclpy (private context, reserved domain), and
``viscobeam play`` as a process.

Bags are written with :class:`~viscobeam_ros.io.rosbag2.writer.BagWriter` (the recorder's writer)
with the offered QoS a recording of the simulator holds.  The schedule is checked on the release
times the player computes (recorded by replacing its wait), never on wall-clock durations.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import rclpy
from cli_helpers import assert_usage_error, run
from rclpy.executors import SingleThreadedExecutor
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from viscobeam_ros.io.rosbag2.writer import BagWriter, qos
from viscobeam_ros.io.rosbag2.playback import Playback, playback_qos, release_offset_ns
from viscobeam_ros.errors import BagError
from viscobeam_ros.ros.player import BagPlayer, PlayerError, PlayStats, load_qos_overrides

TS = get_typestore(Stores.ROS2_JAZZY)
NS = 1_000_000_000
T0 = 1_700_000_000 * NS
#: Messages of the joint_states topic (1 kHz) and of the tip topic (every 10th tick).
TICKS = 200
TIMEOUT = 30.0


def joint_state_cdr(k: int) -> bytes:
    msg = TS.types["sensor_msgs/msg/JointState"](
        header=TS.types["std_msgs/msg/Header"](
            stamp=TS.types["builtin_interfaces/msg/Time"](sec=0, nanosec=k * 1_000_000),
            frame_id=""),
        name=["hub_joint"], position=np.array([k * 1e-3]), velocity=np.array([1.0]),
        effort=np.array([0.0]))
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def float_cdr(value: float) -> bytes:
    return bytes(TS.serialize_cdr(TS.types["std_msgs/msg/Float64"](data=value),
                                  "std_msgs/msg/Float64"))


@pytest.fixture
def bag(tmp_path):
    """joint_states (reliable) at 1 kHz, tip_deflection (best effort, transient local) at
    100 Hz, and a recorded /clock, 0.2 s in all."""
    path = tmp_path / "bag"
    with BagWriter(path) as writer:
        joint = writer.add_topic("/joint_states", "sensor_msgs/msg/JointState",
                                 [qos("reliable", "volatile")])
        tip = writer.add_topic("/tip_deflection", "std_msgs/msg/Float64",
                               [qos("best_effort", "transient_local")])
        clock = writer.add_topic("/clock", "rosgraph_msgs/msg/Clock", [qos()])
        for k in range(TICKS):
            stamp = T0 + k * 1_000_000
            writer.write(joint, stamp, joint_state_cdr(k))
            if k % 10 == 0:
                writer.write(tip, stamp + 1, float_cdr(k * 1e-4))
                writer.write(clock, stamp + 2, bytes(TS.serialize_cdr(
                    TS.types["rosgraph_msgs/msg/Clock"](clock=TS.types[
                        "builtin_interfaces/msg/Time"](sec=0, nanosec=k)),
                    "rosgraph_msgs/msg/Clock")))
    return path


# -- ROS-free -------------------------------------------------------------------------------
def test_playback_qos_is_adapted_as_rosbag2_adapts_it():
    same = playback_qos([qos("best_effort", "transient_local", depth=5)] * 2)
    assert (same.reliability, same.durability, same.depth, same.note) == \
        ("best_effort", "transient_local", 5, "")
    unknown_depth = playback_qos([qos("reliable", "volatile")])
    assert unknown_depth.depth == 10 and unknown_depth.deadline_ns is None
    mixed = playback_qos([qos("reliable"), qos("best_effort")])
    assert (mixed.reliability, mixed.durability) == ("reliable", "volatile")
    assert "different" in mixed.note
    assert "no QoS" in playback_qos([]).note
    deadline = playback_qos([qos(deadline_ns=5_000_000)])
    assert deadline.deadline_ns == 5_000_000


def test_release_times_scale_with_the_rate():
    assert release_offset_ns(T0 + 3 * NS, T0, 1.0) == 3 * NS
    assert release_offset_ns(T0 + 3 * NS, T0, 2.0) == 3 * NS // 2
    assert release_offset_ns(T0 + 3 * NS, T0 + NS, 0.5) == 4 * NS


def test_playback_reads_topics_types_counts_and_order(bag):
    with Playback(bag) as pb:
        assert {n: (t.msgtype, t.count) for n, t in pb.topics.items()} == {
            "/joint_states": ("sensor_msgs/msg/JointState", TICKS),
            "/tip_deflection": ("std_msgs/msg/Float64", TICKS // 10),
            "/clock": ("rosgraph_msgs/msg/Clock", TICKS // 10)}
        assert pb.topics["/tip_deflection"].qos.durability == "transient_local"
        stamps = [s for _, s, _ in pb.messages()]
        assert stamps == sorted(stamps) and len(stamps) == TICKS + 2 * TICKS // 10
    with Playback(next(bag.glob("*.mcap")), ["tip_deflection"]) as single:  # one .mcap file
        assert list(single.topics) == ["/tip_deflection"]
        assert [d for _, _, d in single.messages()][1] == float_cdr(10e-4)
    with Playback(bag, exclude=["/clock"]) as pb:
        assert "/clock" not in pb.topics
    with pytest.raises(BagError, match="no topic /nope .*it has /clock, /joint_states"):
        Playback(bag, ["nope"])
    with pytest.raises(BagError, match="does not exist"):
        Playback(bag.parent / "missing")


# -- the player node ------------------------------------------------------------------------
@pytest.fixture
def ctx(ros_context):
    return ros_context


def recorded_schedule(monkeypatch, stop_after: int | None = None):
    """Replace the player's wait: record each release time (ns after the pass start)."""
    releases = []

    def fake_wait(stop, release_ns):
        releases.append(release_ns - wall0[0])
        if stop_after is not None and len(releases) > stop_after:
            stop.set()
        return not stop.is_set()

    wall0 = [0]
    real = time.monotonic_ns
    monkeypatch.setattr("viscobeam_ros.ros.player.time.monotonic_ns",
                        lambda: wall0.__setitem__(0, real()) or wall0[0])
    monkeypatch.setattr(BagPlayer, "_wait", staticmethod(fake_wait))
    return releases


def test_schedule_follows_bag_time_rate_offset_and_loop(ctx, bag, monkeypatch):
    node = rclpy.create_node("player_test", context=ctx)
    try:
        with Playback(bag, exclude=["/clock"]) as pb:
            stamps = [s for _, s, _ in pb.messages()]
            releases = recorded_schedule(monkeypatch)
            stats = BagPlayer(pb, node).play(threading.Event(), rate=2.0)
            assert stats.messages == len(stamps) and stats.passes == 1
            assert releases == [round((s - stamps[0]) / 2.0) for s in stamps]
            releases.clear()
            BagPlayer(pb, node).play(threading.Event(), rate=1.0, start_offset=0.1)
            later = [s for s in stamps if s >= pb.start_ns + NS // 10]
            assert releases == [s - (pb.start_ns + NS // 10) for s in later]
            releases = recorded_schedule(monkeypatch, stop_after=int(1.5 * len(stamps)))
            looped = BagPlayer(pb, node).play(threading.Event(), loop=True)
            assert looped.passes == 1 and looped.messages == int(1.5 * len(stamps))
            assert releases[len(stamps)] == 0  # the second pass starts from the beginning
    finally:
        node.destroy_node()


def test_player_publishes_the_bag_with_its_qos_and_clock(ctx, bag):
    probe = rclpy.create_node("probe", context=ctx)
    player_node = rclpy.create_node("viscobeam_player", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(probe)
    got: dict[str, list] = {"/joint_states": [], "/tip_deflection": [], "/clock": []}

    def keep(topic):
        return lambda data: got[topic].append(bytes(data))
    probe.create_subscription(JointState, "/joint_states", keep("/joint_states"),
                              QoSProfile(depth=1000), raw=True)
    probe.create_subscription(Float64, "/tip_deflection", keep("/tip_deflection"),
                              QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT),
                              raw=True)
    probe.create_subscription(Clock, "/clock", keep("/clock"), QoSProfile(depth=1000),
                              raw=True)
    with Playback(bag, exclude=["/clock"]) as pb:
        player = BagPlayer(pb, player_node, clock=True)
        stamps = [(t, s) for t, s, _ in pb.messages()]
        expected = {t: [d for tt, _, d in pb.messages() if tt == t] for t in pb.topics}
        # the offered QoS of the recording
        info = {i.node_name: i.qos_profile for i in
                probe.get_publishers_info_by_topic("/tip_deflection")}
        assert info["viscobeam_player"].reliability == ReliabilityPolicy.BEST_EFFORT
        assert info["viscobeam_player"].durability == DurabilityPolicy.TRANSIENT_LOCAL
        deadline = time.monotonic() + TIMEOUT
        while min(player.publishers[t].get_subscription_count() for t in expected) < 1 or \
                player.clock.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "no match"
            executor.spin_once(timeout_sec=0.01)
        stop = threading.Event()
        result: list[PlayStats] = []
        thread = threading.Thread(target=lambda: result.append(player.play(stop, rate=4.0)))
        thread.start()
        try:
            total = len(stamps)
            while sum(len(v) for k, v in got.items() if k != "/clock") < total \
                    or len(got["/clock"]) < total:
                assert time.monotonic() < deadline, {k: len(v) for k, v in got.items()}
                executor.spin_once(timeout_sec=0.01)
        finally:
            stop.set()
            thread.join(TIMEOUT)
    executor.shutdown()
    probe.destroy_node()
    player_node.destroy_node()
    assert got["/joint_states"] == expected["/joint_states"]   # the bytes, in order
    assert got["/tip_deflection"] == expected["/tip_deflection"]
    clocks = [TS.deserialize_cdr(d, "rosgraph_msgs/msg/Clock").clock for d in got["/clock"]]
    assert [c.sec * NS + c.nanosec for c in clocks] == [s for _, s in stamps]
    assert result[0].clock == len(stamps)


def test_qos_overrides_file_as_ros2_bag_play_reads_it(tmp_path):
    """The --qos-profile-overrides-path schema: short keys, {sec, nsec} durations; a topic's
    entry replaces its profile, what it leaves out is rosbag2's default."""
    path = tmp_path / "overrides.yaml"
    path.write_text("/joint_states:\n  history: keep_all\n  reliability: best_effort\n"
                    "  deadline: {sec: 1, nsec: 500}\n"
                    "tip_deflection:\n  depth: 50\n  durability: transient_local\n"
                    "  avoid_ros_namespace_conventions: true\n", encoding="utf-8")
    got = load_qos_overrides(path)
    assert set(got) == {"/joint_states", "/tip_deflection"}
    joint, tip = got["/joint_states"], got["/tip_deflection"]
    assert joint.history == HistoryPolicy.KEEP_ALL
    assert joint.reliability == ReliabilityPolicy.BEST_EFFORT
    assert joint.durability == DurabilityPolicy.VOLATILE  # not given: rosbag2's default
    assert joint.deadline == Duration(seconds=1, nanoseconds=500)
    assert tip.history == HistoryPolicy.KEEP_LAST and tip.depth == 50
    assert tip.reliability == ReliabilityPolicy.RELIABLE
    assert tip.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert tip.avoid_ros_namespace_conventions is True


@pytest.mark.parametrize("text, words", [
    ("/a:\n  realiability: best_effort\n",
     ("/a", "unknown policy 'realiability'", "did you mean reliability")),
    ("/a:\n  reliability: sometimes\n", ("/a.reliability = 'sometimes'", "best_effort")),
    ("/a:\n  durability: unknown\n", ("/a.durability = 'unknown'", "transient_local")),
    ("/a:\n  depth: -1\n", ("/a.depth = -1", "integer >= 0")),
    ("/a:\n  depth: 0\n", ("/a", "keep_last needs a depth >= 1")),
    ("/a:\n  lifespan: {sec: 1}\n", ("/a.lifespan", "{sec: S, nsec: N}")),
    ("/a: best_effort\n", ("/a", "expected a mapping of policies")),
    ("- /a\n", ("expected a mapping of topic names",)),
    ("/a: {depth: [\n", ("not valid YAML",)),
])
def test_bad_qos_overrides_are_one_line_naming_the_problem(tmp_path, text, words):
    path = tmp_path / "overrides.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(PlayerError) as info:
        load_qos_overrides(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message, message
    for word in words:
        assert word in message, message


def test_the_player_waits_for_the_graph_s_subscriptions(ctx, bag):
    """wait_for_readers: settled once another node's subscription is matched (counted);
    with no other node on the graph it gives up at its limit, unsettled."""
    player_node = rclpy.create_node("viscobeam_player", context=ctx)
    try:
        with Playback(bag, ["/joint_states"]) as pb:
            player = BagPlayer(pb, player_node)
            stop = threading.Event()
            assert player.others() == 0
            assert player.wait_for_readers(stop, settle=0.05, limit=0.2) == (0, False)
            probe = rclpy.create_node("probe", context=ctx)
            try:
                probe.create_subscription(JointState, "/joint_states", lambda m: None,
                                          QoSProfile(depth=10))
                assert player.wait_for_readers(stop, at_least=1, settle=0.05) == (1, True)
                assert player.readers() == ((1, 1),) and player.others() == 1
            finally:
                probe.destroy_node()
    finally:
        player_node.destroy_node()


# -- viscobeam play as a process -------------------------------------------------------------
def run_cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "viscobeam_ros.cli.main", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def test_viscobeam_play_loops_until_sigint(ctx, bag):
    probe = rclpy.create_node("probe", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(probe)
    got = []
    probe.create_subscription(Float64, "/tip_deflection", lambda m: got.append(m.data),
                              QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    proc = subprocess.Popen([sys.executable, "-m", "viscobeam_ros.cli.main", "play", str(bag),
                             "--loop", "--rate", "5", "--topics", "/tip_deflection"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))
    try:
        n = TICKS // 10
        pass_values = [k * 1e-4 for k in range(0, TICKS, 10)]

        def full_pass():  # discovery may miss the first messages: wait for one whole pass
            for i in range(len(got) - n + 1):
                if got[i:i + n] == pass_values:
                    return True
            return False
        deadline = time.monotonic() + TIMEOUT
        while not full_pass():
            assert time.monotonic() < deadline and proc.poll() is None, got
            executor.spin_once(timeout_sec=0.01)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        executor.shutdown()
        probe.destroy_node()
    assert proc.returncode == 0, err
    assert "published" in out and "/tip_deflection (std_msgs/msg/Float64" in err
    assert "best_effort, transient_local" in err


def test_viscobeam_play_delivers_every_message_to_a_running_subscriber(ctx, bag, tmp_path):
    """Issue 22.11: a reliable depth-1000 subscriber spinning in its own thread before the
    replay starts (no --delay; --wait-for-readers 1, so that a slow discovery cannot fail
    the test) gets every joint_states message of the bag, in order, the last ones too (the
    player waits for the acknowledgements); the overrides file's profile is what the graph
    shows for the topic it names."""
    probe = rclpy.create_node("probe", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(probe)
    got = []
    probe.create_subscription(JointState, "/joint_states",
                              lambda m: got.append(m.header.stamp.nanosec),
                              QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    offered = {}

    def seen_offer():
        for info in probe.get_publishers_info_by_topic("/tip_deflection"):
            offered["tip"] = info.qos_profile
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.01)
            if not offered:
                seen_offer()
    thread = threading.Thread(target=spin)
    thread.start()
    overrides = tmp_path / "overrides.yaml"
    overrides.write_text("/tip_deflection:\n  reliability: reliable\n  depth: 50\n",
                         encoding="utf-8")
    try:
        out = run_cli("play", bag, "--qos-profile-overrides-path", overrides,
                      "--wait-for-readers", 1)
    finally:
        stop.set()
        thread.join(TIMEOUT)
        executor.shutdown()
        probe.destroy_node()
    assert out.returncode == 0, out.stderr
    assert got == [k * 1_000_000 for k in range(TICKS)], (len(got), out.stderr)
    assert "reliable, volatile, depth 10 (as recorded)" in out.stderr
    assert f"reliable, volatile, depth 50 (override from {overrides})" in out.stderr
    assert offered["tip"].reliability == ReliabilityPolicy.RELIABLE
    assert offered["tip"].durability == DurabilityPolicy.VOLATILE


def test_viscobeam_play_refuses_bad_input_in_one_line(bag, tmp_path):
    for args, words in (((tmp_path / "nope",), "does not exist"),
                        ((bag, "--topics", "/nope"), "no topic /nope"),
                        ((bag, "--start-offset", "5"), "beyond the end"),
                        ((bag, "--rate", "0"), "--rate"),
                        ((bag, "--delay", "-1"), "--delay")):
        out = run_cli("play", *args)
        assert out.returncode == 2, out
        assert words in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_viscobeam_play_refuses_a_bad_overrides_file_in_one_line(bag, tmp_path, capsys):
    """In-process (the file is read before rclpy starts): status 2, one line."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("/joint_states:\n  depth: many\n", encoding="utf-8")
    for path, words in ((tmp_path / "none.yaml", "cannot read QoS overrides"),
                        (bad, "/joint_states.depth = 'many'")):
        assert_usage_error(*run(capsys, "play", bag, "--qos-profile-overrides-path", path),
                           words)
    assert_usage_error(*run(capsys, "play", bag, "--wait-for-readers", -1),
                       "--wait-for-readers")


def test_other_commands_do_not_load_rclpy():
    out = subprocess.run([sys.executable, "-c", "import sys, viscobeam_ros.cli.main as m; "
                          "m.build_parser(); print('rclpy' in sys.modules)"],
                         capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out
