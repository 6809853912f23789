"""Tests of :mod:`viscobeam_ros.io.rosbag2.writer` and :mod:`viscobeam_ros.io.runs` without a ROS
graph: bags written by :class:`~viscobeam_ros.io.rosbag2.writer.BagWriter` read back by
``rosbags`` and, independently, by the ``mcap`` package with its ROS 2 decoder; the metadata
rosbag2 needs; splitting; the reader of bags and CSV files into one table.  What survives crashes
and full disks: test_bag_durability.py; repairs: test_bag_recovery.py.

Messages are serialised with ``rosbags``' own CDR serialiser here (no rclpy needed);
``test_recorder.py`` records what rclpy publishers send.
"""

import csv
import math
import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from ruamel.yaml import YAML

from recordings import NS, TS, float_cdr, joint_cdr, write_run
from viscobeam_ros.io.rosbag2 import writer as bags
from viscobeam_ros.io.rosbag2.writer import BagExistsError, BagWriter, UnknownTypeError, qos
from viscobeam_ros.errors import BagError
from viscobeam_ros.io.runs import _deserialize, _float64_value, read_run
from viscobeam_ros.io.tables import COLUMNS, RunLogError, write_table
from viscobeam_ros.model.parameters import ArmParameters
from viscobeam_ros.model.system import ArmSystem
from viscobeam_ros.sim.signals import TorquePulse
from viscobeam_ros.sim.simulator import simulate

#: RIHS01 hashes of the two types as ROS 2 Jazzy computes them (rclpy's graph reports these
#: for publishers of the types; test_recorder.py checks that against a live publisher).
HASH_FLOAT64 = "RIHS01_705ba9c3d1a09df43737eb67095534de36fd426c0587779bda2bc51fe790182a"
HASH_JOINT_STATE = "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"


def read_rosbags(path):
    """``[(topic, msgtype, timestamp, message)]`` in bag order, via rosbags' AnyReader."""
    with AnyReader([path], default_typestore=TS) as reader:
        return [(c.topic, c.msgtype, t, reader.deserialize(d, c.msgtype))
                for c, t, d in reader.messages()]


def read_mcap(paths):
    """``[(topic, schema name, log time, decoded)]`` from MCAP files, via mcap + mcap_ros2."""
    out = []
    for path in paths:
        with open(path, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for schema, channel, message, decoded in reader.iter_decoded_messages():
                out.append((channel.topic, schema.name, message.log_time, decoded))
    return out


def metadata(path):
    return YAML(typ="safe").load((path / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]


# -- writing -------------------------------------------------------------------------------
def test_bag_holds_the_messages_for_rosbags_and_mcap_readers(tmp_path):
    bag = tmp_path / "run"
    summary = write_run(bag, n=40)
    assert summary.message_count == 40 * 3 + 4
    assert [f.path.name for f in summary.files] == ["run_0.mcap"]
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run_0.mcap"]

    for reader in (lambda: read_rosbags(bag), lambda: read_mcap([bag / "run_0.mcap"])):
        rows = reader()
        assert len(rows) == 124
        joints = [m for topic, ty, _, m in rows if topic == "/joint_states"]
        assert [round(m.position[0] / 0.01) for m in joints] == list(range(40))
        assert [m.header.stamp.nanosec for m in joints] == [k * 1_000_000 for k in range(40)]
        tips = [m.data for topic, _, _, m in rows if topic == "/tip_deflection"]
        assert tips == pytest.approx([1e-3 * k for k in range(40)], abs=0)
        volts = [m.data for topic, _, _, m in rows if topic == "/motor/voltage"]
        assert volts == [5.0, 15.0, 25.0, 35.0]
        types = {topic: ty for topic, ty, _, _ in rows}
        assert types == {"/joint_states": "sensor_msgs/msg/JointState",
                         "/tip_deflection": "std_msgs/msg/Float64",
                         "/motor/current": "std_msgs/msg/Float64",
                         "/motor/voltage": "std_msgs/msg/Float64"}
        times = [t for _, _, t, _ in rows]
        assert times == sorted(times)


def test_metadata_is_rosbag2_version_9_with_hashes_and_qos(tmp_path):
    bag = tmp_path / "run"
    write_run(bag, n=10)
    info = metadata(bag)
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["run_0.mcap"]
    assert info["message_count"] == 31
    assert info["starting_time"]["nanoseconds_since_epoch"] == 5 * NS + 100_000
    assert info["duration"]["nanoseconds"] == 9 * 1_000_000 + 30_000
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["files"] == [{"path": "run_0.mcap", "message_count": 31,
                              "starting_time": info["starting_time"],
                              "duration": info["duration"]}]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {k: t["message_count"] for k, t in topics.items()} == {
        "/joint_states": 10, "/tip_deflection": 10, "/motor/current": 10, "/motor/voltage": 1}
    joint = topics["/joint_states"]["topic_metadata"]
    assert joint["type"] == "sensor_msgs/msg/JointState"
    assert joint["serialization_format"] == "cdr"
    assert joint["type_description_hash"] == HASH_JOINT_STATE
    assert topics["/tip_deflection"]["topic_metadata"]["type_description_hash"] == HASH_FLOAT64
    # version 9: a YAML list of profiles with policy names (rosbag2_storage qos.cpp)
    (profile,) = joint["offered_qos_profiles"]
    assert profile == {"history": "unknown", "depth": 0, "reliability": "reliable",
                       "durability": "volatile", "liveliness": "automatic",
                       "deadline": {"sec": 9223372036, "nsec": 854775807},
                       "lifespan": {"sec": 9223372036, "nsec": 854775807},
                       "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
                       "avoid_ros_namespace_conventions": False}
    # no folded scalars: every hash on its key's line
    text = (bag / "metadata.yaml").read_text()
    assert f'type_description_hash: "{HASH_JOINT_STATE}"' in text
    assert info["custom_data"] == {}  # a map, as rosbag2 reads it (not null)


def test_mcap_channels_carry_qos_and_type_hash_as_rosbag2_writes_them(tmp_path):
    bag = tmp_path / "run"
    with BagWriter(bag) as w:
        w.write(w.add_topic("/tip_deflection", "std_msgs/msg/Float64",
                            [qos("best_effort", depth=7, history="keep_last")]),
                NS, float_cdr(1.0))
    with open(bag / "run_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    (channel,) = summary.channels.values()
    assert channel.message_encoding == "cdr"
    assert channel.metadata["topic_type_hash"] == HASH_FLOAT64
    (profile,) = YAML(typ="safe").load(channel.metadata["offered_qos_profiles"])
    assert profile["reliability"] == "best_effort" and profile["history"] == "keep_last"
    assert profile["depth"] == 7
    (schema,) = summary.schemas.values()
    assert schema.name == "std_msgs/msg/Float64" and schema.encoding == "ros2msg"
    assert b"float64 data" in schema.data


def test_split_bag_lists_every_file_and_reads_in_order(tmp_path, monkeypatch):
    """Split by duration (stamps 0.25 s apart, written faster than real time: the wall-clock
    split guard is off here, see test_bag_durability.py for it)."""
    monkeypatch.setattr(bags, "MIN_SPLIT_INTERVAL", 0.0)
    bag = tmp_path / "split"
    summary = write_run(bag, n=60, dt_ns=NS // 4, max_file_duration=bags.MIN_SPLIT_DURATION)
    names = [f.path.name for f in summary.files]
    assert len(names) == 15  # 4 ticks (1 s of stamps) per file
    assert names == [f"split_{k}.mcap" for k in range(len(names))]
    info = metadata(bag)
    assert info["relative_file_paths"] == names
    assert [f["path"] for f in info["files"]] == names
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == 60 * 3 + 6
    assert sorted(p.name for p in bag.iterdir()) == sorted(names + ["metadata.yaml"])
    for f in info["files"]:
        assert f["duration"]["nanoseconds"] < NS
    rows = read_rosbags(bag)
    joints = [m.position[0] for topic, _, _, m in rows if topic == "/joint_states"]
    assert joints == pytest.approx([0.01 * k for k in range(60)])
    mcap_rows = read_mcap([bag / name for name in names])
    assert [r[0] for r in mcap_rows] == [r[0] for r in rows]


@pytest.mark.parametrize("limit, words", [
    ({"max_file_size": 1024}, "1 MiB"), ({"max_file_size": bags.MIN_SPLIT_SIZE - 1}, "1 MiB"),
    ({"max_file_size": -1}, "max_file_size"), ({"max_file_size": bags.MAX_SPLIT_SIZE + 1}, "TiB"),
    ({"max_file_duration": 0.012}, "one split a second"),
    ({"max_file_duration": math.nan}, "max_file_duration"),
    ({"max_file_duration": math.inf}, "max_file_duration"),
    ({"flush_interval": 0.0}, "flush_interval"), ({"flush_interval": 60.0}, "flush_interval")])
def test_split_and_flush_limits_are_refused_with_a_reason(tmp_path, limit, words):
    with pytest.raises(ValueError, match=words):
        BagWriter(tmp_path / "bag", **limit)
    assert not (tmp_path / "bag").exists()


def test_sqlite3_storage(tmp_path):
    bag = tmp_path / "db"
    summary = write_run(bag, n=20, storage="sqlite3")
    assert [f.path.name for f in summary.files] == ["db_0.db3"]
    info = metadata(bag)
    assert info["storage_identifier"] == "sqlite3" and info["version"] == 9
    rows = read_rosbags(bag)
    assert len(rows) == 20 * 3 + 2
    table = read_run(bag)
    assert len(table) == 20 and table.kind == "bag"


def test_existing_path_is_refused_and_untouched(tmp_path):
    bag = tmp_path / "old"
    bag.mkdir()
    (bag / "keep.txt").write_text("mine")
    with pytest.raises(BagExistsError, match="exists already"):
        BagWriter(bag)
    assert [p.name for p in bag.iterdir()] == ["keep.txt"]
    afile = tmp_path / "file"
    afile.write_text("x")
    with pytest.raises(FileExistsError):
        BagWriter(afile)
    assert afile.read_text() == "x"


def test_bad_arguments_and_unknown_types(tmp_path):
    with pytest.raises(ValueError, match="storage"):
        BagWriter(tmp_path / "a", storage="zip")
    with pytest.raises(ValueError, match="max_file_size"):
        BagWriter(tmp_path / "b", max_file_size=10)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        BagWriter(tmp_path / "no" / "such")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
    with BagWriter(tmp_path / "c") as bag:
        with pytest.raises(UnknownTypeError, match="my_pkg/msg/Thing"):
            bag.add_topic("/x", "my_pkg/msg/Thing")
        bag.add_topic("/y", "std_msgs/msg/Float64")
        with pytest.raises(ValueError, match="registered already"):
            bag.add_topic("/y", "std_msgs/msg/Float64")
    with pytest.raises(ValueError, match="closed"):
        bag.write(0, 1, float_cdr(1.0))


def test_empty_bag_is_complete(tmp_path):
    bag = tmp_path / "empty"
    BagWriter(bag).close()
    info = metadata(bag)
    assert info["message_count"] == 0 and info["relative_file_paths"] == ["empty_0.mcap"]
    assert info["starting_time"]["nanoseconds_since_epoch"] == 0
    assert read_rosbags(bag) == []


# -- reading -------------------------------------------------------------------------------
def test_bag_table_aligns_topics_on_joint_states(tmp_path):
    bag = tmp_path / "run"
    write_run(bag, n=30)
    table = read_run(bag)
    assert list(table.columns) == list(COLUMNS)
    assert len(table) == 30 and table.gaps == 0 and table.notes == ()
    np.testing.assert_allclose(table.t, 1e-3 * np.arange(30))
    np.testing.assert_allclose(table["theta"], 0.01 * np.arange(30))
    np.testing.assert_allclose(table["omega"], -0.5 * np.arange(30))
    # same-tick sensor topics: the nearest value; the command: held from its receipt
    np.testing.assert_allclose(table["tip_deflection"], 1e-3 * np.arange(30))
    np.testing.assert_allclose(table["current"], 0.1 * np.arange(30))
    volts = table["voltage"]
    assert np.all(np.isnan(volts[:6]))  # received 50 us after the joint_states of tick 5
    np.testing.assert_array_equal(volts[6:16], 5.0)
    np.testing.assert_array_equal(volts[16:26], 15.0)
    assert table.received["joint_states"][0] == 30
    # the single file reads the same
    single = read_run(bag / "run_0.mcap")
    assert single.kind == "mcap"
    np.testing.assert_array_equal(single["tip_deflection"], table["tip_deflection"])


def test_gaps_and_missing_topics_are_reported(tmp_path):
    bag = tmp_path / "gappy"
    with BagWriter(bag) as w:
        j = w.add_topic("/ns/joint_states", "sensor_msgs/msg/JointState")
        for k in [0, 1, 2, 3, 6, 7, 8, 9]:  # ticks 4 and 5 lost
            w.write(j, NS + k * 1_000_000, joint_cdr(k, k * 1_000_000, effort=False))
    table = read_run(bag)  # namespaced topic found by name; empty effort accepted
    assert table.gaps == 2
    assert any("2 samples missing" in n for n in table.notes)
    assert any("tip_deflection" in n for n in table.notes)
    assert np.all(np.isnan(table["tip_deflection"])) and not table.has("voltage")
    np.testing.assert_allclose(table.t, [0, 1e-3, 2e-3, 3e-3, 6e-3, 7e-3, 8e-3, 9e-3])


def test_lenient_joint_state_decoding_of_fast_cdr_padding():
    """Fast CDR 2 pads an empty double sequence: 4 trailing bytes rosbags alone rejects."""
    data = joint_cdr(3, 7, effort=False) + b"\x00" * 4
    with pytest.raises(Exception, match="size mismatch"):
        TS.deserialize_cdr(data, "sensor_msgs/msg/JointState")
    msg = _deserialize(TS, data, "sensor_msgs/msg/JointState")
    assert msg.position[0] == pytest.approx(0.03) and len(msg.effort) == 0
    assert _float64_value(float_cdr(-2.5)) == -2.5
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">d", 4.25)
    assert _float64_value(big_endian) == 4.25


def test_csv_of_simulate_and_export_roundtrip(tmp_path):
    system = ArmSystem(ArmParameters(), drive="torque")
    result = simulate(system, TorquePulse(0.5, 0.01), 0.05, 1e-3)
    path = tmp_path / "sim.csv"
    write_table(path, result.columns())
    table = read_run(path)
    assert table.kind == "csv" and len(table) == 51
    np.testing.assert_allclose(table["theta"], result.column("theta"), rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(table["current"], result.column("current"))
    out = tmp_path / "export.csv"
    table.write_csv(out)
    with open(out, newline="") as fh:
        header = next(csv.reader(fh))
    assert header == list(COLUMNS)
    again = read_run(out)
    for name in COLUMNS:
        np.testing.assert_allclose(again[name], table[name], rtol=1e-9, atol=1e-300)


def test_export_of_a_bag_writes_empty_cells_for_unknown_values(tmp_path):
    bag = tmp_path / "run"
    write_run(bag, n=12)
    out = tmp_path / "run.csv"
    read_run(bag).write_csv(out)
    rows = list(csv.reader(open(out, newline="")))
    assert rows[0] == list(COLUMNS)
    assert rows[1][COLUMNS.index("voltage")] == ""
    back = read_run(out)
    assert math.isnan(back["voltage"][0]) and back["voltage"][-1] == 5.0


@pytest.mark.parametrize("content, message", [
    ("a,b\n1,2\n", "column t"),
    ("t,theta\n1,x\n", "number"),
    ("t,theta\n", "no data rows"),
])
def test_bad_csv_files_are_named(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(RunLogError, match=message) as err:
        read_run(path)
    assert "bad.csv" in str(err.value)


def test_unreadable_inputs_are_named(tmp_path):
    with pytest.raises(RunLogError, match="does not exist"):
        read_run(tmp_path / "none")
    (tmp_path / "dir").mkdir()
    with pytest.raises(BagError, match="without metadata.yaml"):
        read_run(tmp_path / "dir")
    (tmp_path / "x.txt").write_text("")
    with pytest.raises(RunLogError, match="unknown kind"):
        read_run(tmp_path / "x.txt")
    (tmp_path / "broken.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(BagError, match="broken.mcap.*bag-recover"):
        read_run(tmp_path / "broken.mcap")
    write_run(tmp_path / "run", n=3)
    (tmp_path / "run" / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="without metadata.yaml.*bag-recover"):
        read_run(tmp_path / "run")


def test_mcap_chunk_indexes_are_kept_packed_and_summarise_every_commit(tmp_path):
    """Each commit is one chunk; its index is packed (the writer's list keeps one entry, the
    buffer), and the completed file's summary indexes every chunk, in order, with its first
    and last log time, so that a seeking reader finds every message through them."""
    path = tmp_path / "bag"
    commits = 40
    with BagWriter(path) as writer:
        topic = writer.add_topic("/x", "std_msgs/msg/Float64")
        for k in range(commits):
            for j in range(3):
                writer.write(topic, (10 * k + j + 1) * NS, float_cdr(float(3 * k + j)))
            writer.flush()
            assert len(writer._file._indexes) == 1  # white box: only the packed buffer
    with open(path / "bag_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        chunks = reader.get_summary().chunk_indexes
        assert [(c.message_start_time, c.message_end_time) for c in chunks] == [
            ((10 * k + 1) * NS, (10 * k + 3) * NS) for k in range(commits)]
        assert [m.log_time for _, _, m in reader.iter_messages()] == [
            (10 * k + j + 1) * NS for k in range(commits) for j in range(3)]


def test_a_burst_commits_every_max_commit_messages(tmp_path):
    """Messages written faster than the flush interval commit every MAX_COMMIT_MESSAGES (a
    chunk each: the writer's per-message index objects stay bounded); every message is in
    the completed file, in order."""
    path = tmp_path / "bag"
    total = 2 * bags.MAX_COMMIT_MESSAGES + 7
    with BagWriter(path, flush_interval=bags.MAX_FLUSH_INTERVAL) as writer:
        topic = writer.add_topic("/x", "std_msgs/msg/Float64")
        for k in range(total):
            writer.write(topic, (k + 1) * NS, float_cdr(float(k)))
        committed = writer.summary().message_count
    assert committed == 2 * bags.MAX_COMMIT_MESSAGES  # before close: the two full commits
    with open(path / "bag_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert [c.message_start_time for c in reader.get_summary().chunk_indexes] == [
            NS, (bags.MAX_COMMIT_MESSAGES + 1) * NS, (2 * bags.MAX_COMMIT_MESSAGES + 1) * NS]
        assert [m.log_time for _, _, m in reader.iter_messages()] == [
            (k + 1) * NS for k in range(total)]


def test_the_mcap_writer_still_has_the_private_chunk_index_list(tmp_path):
    """The one private mcap API the bag code uses (docs/recording.md, "Memory"): McapFile
    packs the writer's chunk-index list after each commit.  If an mcap release renames or
    drops it, recordings still work but their index memory grows 4x: fail here, loudly."""
    from viscobeam_ros.io.rosbag2.storage import McapFile, PackedChunkIndexes
    mcap_file = McapFile(tmp_path / "probe.mcap", sync=False)
    try:
        indexes = getattr(mcap_file._writer, "_Writer__chunk_indices", None)
        assert isinstance(indexes, list), \
            "mcap's Writer has no list _Writer__chunk_indices any more: update McapFile"
        assert mcap_file._indexes is indexes and isinstance(indexes[0], PackedChunkIndexes)
    finally:
        mcap_file.rollback()
