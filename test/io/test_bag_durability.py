"""What :class:`~viscobeam_ros.io.rosbag2.writer.BagWriter` keeps readable: commits, splits, full
disks.

Every check opens the bag with every reader of :mod:`recordings` (rosbags, mcap's seeking
and stream readers, mcap_ros2, sqlite normal and immutable) and compares the messages with
what was written, by count and by the sequence numbers in the payloads.  SIGKILL of a real
recording: test/ros/test_recorder.py.  The full-disk tests mount a small tmpfs (root only).
"""

from __future__ import annotations

import errno
import os
import struct
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from recordings import NS, TS, float_cdr, assert_readable, metadata, small_disk, survey
from viscobeam_ros.io.rosbag2 import storage as bag_files, writer as bags
from viscobeam_ros.io.rosbag2.writer import BagWriteError, BagWriter, qos

STORAGES = tuple(bags.STORAGES)
#: Size of the full-disk tmpfs, bytes (the reserve takes 256 KiB of it).
DISK_SIZE = 2 * 1024 * 1024
#: Longest wait for the writer's background commit (a hang guard, not a timing check), s.
COMMIT_TIMEOUT = 20.0
JointState = TS.types["sensor_msgs/msg/JointState"]
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]
TOPICS = (("/joint_states", "sensor_msgs/msg/JointState"), ("/seq", "std_msgs/msg/Float64"))


def joint_cdr(joints: int) -> bytes:
    return bytes(TS.serialize_cdr(JointState(
        header=Header(stamp=Time(sec=1, nanosec=2), frame_id=""), name=["j"] * joints,
        position=np.full(joints, 0.5), velocity=np.zeros(joints), effort=np.zeros(joints)),
        "sensor_msgs/msg/JointState"))


#: A one-joint JointState (84 bytes) and one of 40 joints (~1 kB: fills a file sooner).
JOINT, BIG_JOINT = joint_cdr(1), joint_cdr(40)


def sequence(messages) -> list[int]:
    """The sequence numbers of the ``/seq`` messages of a reading, in bag order."""
    return [int(struct.unpack_from("<d", data, 4)[0]) for topic, _, data in messages
            if topic == "/seq"]


def add_topics(writer: BagWriter) -> list[int]:
    return [writer.add_topic(name, msgtype, [qos()]) for name, msgtype in TOPICS]


def write_ticks(writer: BagWriter, ids, first: int, ticks: int, period_ns: int = 1_000_000,
                check=None, joint: bytes = JOINT) -> None:
    """Ticks ``first .. first + ticks - 1``: a JointState and ``/seq`` = the tick each."""
    for tick in range(first, first + ticks):
        writer.write(ids[0], NS + tick * period_ns, joint)
        writer.write(ids[1], NS + tick * period_ns + 1, float_cdr(float(tick)))
        if check is not None:
            check(tick)


@pytest.mark.parametrize("storage", STORAGES)
def test_every_reader_reads_what_was_written(tmp_path, storage):
    bag = tmp_path / "bag"
    with BagWriter(bag, storage, custom_data={"run": "7: a 'quoted' \"test\"\n"}) as writer:
        write_ticks(writer, add_topics(writer), 0, 500)
    found = assert_readable(bag, 1000)
    for reading in found.readings.values():
        assert sequence(reading.messages) == list(range(500))
    info = metadata(bag)
    assert info["custom_data"] == {"run": "7: a 'quoted' \"test\"\n"}
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0" + bags.STORAGES[storage],
                                                     "metadata.yaml"]  # no reserve left


def test_mcap_publish_time_is_kept(tmp_path):
    bag = tmp_path / "bag"
    with BagWriter(bag) as writer:
        topic = writer.add_topic("/seq", "std_msgs/msg/Float64")
        writer.write(topic, 5 * NS, float_cdr(1.0), publish_time_ns=4 * NS)
        writer.write(topic, 6 * NS, float_cdr(2.0))  # default: the log time
    with open(bag / "bag_0.mcap", "rb") as stream:
        times = [(m.log_time, m.publish_time) for _, _, m in make_reader(stream).iter_messages()]
    assert times == [(5 * NS, 4 * NS), (6 * NS, 6 * NS)]


@pytest.mark.parametrize("storage", STORAGES)
def test_the_background_commit_makes_messages_readable_without_a_write(tmp_path, storage):
    """Messages followed by silence are committed by the writer's own thread: the open bag
    then holds them for every reader (waited for by count, not for a time)."""
    bag = tmp_path / "bag"
    writer = BagWriter(bag, storage, flush_interval=bags.MIN_FLUSH_INTERVAL)
    try:
        write_ticks(writer, add_topics(writer), 0, 10)
        deadline = time.monotonic() + COMMIT_TIMEOUT
        while metadata(bag)["message_count"] < 20:
            assert time.monotonic() < deadline, "no background commit"
            time.sleep(0.01)
        found = assert_readable(bag, 20)  # the open bag, no recovery
        assert sequence(found.readings["rosbags"].messages) == list(range(10))
    finally:
        writer.close()


@pytest.mark.parametrize("storage", STORAGES)
def test_metadata_counts_what_the_files_hold_at_every_commit_and_split(tmp_path, storage,
                                                                       monkeypatch):
    """Between commits and splits the directory is a bag counting exactly its messages.

    The writer commits only when told (its interval exceeds the test) so that no commit
    lands while a check reads; the test writes faster than real time, so the wall-clock
    split guard is off.
    """
    monkeypatch.setattr(bags, "MIN_SPLIT_INTERVAL", 0.0)
    bag = tmp_path / "bag"
    size = bags.MIN_SPLIT_SIZE
    writer = BagWriter(bag, storage, max_file_size=size, flush_interval=bags.MAX_FLUSH_INTERVAL)
    checked = []

    def check(tick):
        if tick % 250 == 249:
            writer.flush()
        if tick % 1000 == 600:  # between commits: the last commit is what counts
            found = assert_readable(bag)
            kept = sequence(found.readings["rosbags"].messages)
            assert kept == list(range(len(kept))) and len(kept) >= tick - 250
            assert all((bag / name).exists() for name in metadata(bag)["relative_file_paths"])
            checked.append(len(metadata(bag)["files"]))

    with writer:
        write_ticks(writer, add_topics(writer), 0, 4000, check=check, joint=BIG_JOINT)
    summary = writer.summary()
    assert len(summary.files) >= 3 and max(checked) >= 2  # checked across splits
    assert summary.message_count == 8000
    assert [f.path.name for f in summary.files] == [f"bag_{k}{bags.STORAGES[storage]}"
                                                    for k in range(len(summary.files))]
    for item in summary.files[:-1]:  # the summary of an MCAP file comes on top
        assert 0.7 * size < item.path.stat().st_size <= size + 64 * 1024
    found = assert_readable(bag, 8000)
    assert sequence(found.readings["rosbags"].messages) == list(range(4000))
    assert [f["message_count"] for f in metadata(bag)["files"]] == \
        [f.message_count for f in summary.files]


def test_split_by_duration_gives_complete_files(tmp_path, monkeypatch):
    """Stamps 3.5 s apart written in a moment: four files, each complete (its own summary)."""
    monkeypatch.setattr(bags, "MIN_SPLIT_INTERVAL", 0.0)
    bag = tmp_path / "bag"
    with BagWriter(bag, max_file_duration=bags.MIN_SPLIT_DURATION) as writer:
        write_ticks(writer, add_topics(writer), 0, 3500)
    files = writer.summary().files
    assert [f.message_count for f in files] == [2000, 2000, 2000, 1000]
    assert all(f.duration_ns < NS for f in files)
    for item in files:
        with open(item.path, "rb") as stream:
            stats = make_reader(stream).get_summary().statistics
        assert stats.message_count == item.message_count
    found = assert_readable(bag, 7000)
    assert sequence(found.readings["mcap-stream"].messages) == list(range(3500))


def test_large_messages_written_flat_out_split_at_most_20_files_a_second(tmp_path):
    """64 KiB messages (~25 MiB as fast as the writer goes) at the minimum split size: the
    split guard, not the data rate, bounds the number of files (no "484 files in 4 s")."""
    blob = TS.types["std_msgs/msg/ByteMultiArray"](
        layout=TS.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
        data=np.zeros(64 * 1024, dtype=np.uint8))
    big = bytes(TS.serialize_cdr(blob, "std_msgs/msg/ByteMultiArray"))
    bag = tmp_path / "bag"
    start = time.monotonic()
    with BagWriter(bag, max_file_size=bags.MIN_SPLIT_SIZE) as writer:
        topic = writer.add_topic("/blob", "std_msgs/msg/ByteMultiArray")
        for index in range(400):
            writer.write(topic, NS + index * 1_000_000, big)
    elapsed = time.monotonic() - start
    files = writer.summary().files
    assert len(files) <= elapsed / bags.MIN_SPLIT_INTERVAL + 1
    assert len(files) <= 26  # nor more than the size limit asks for (25 MiB / 1 MiB)
    assert_readable(bag, 400)


def test_fast_simulation_stamps_split_at_most_20_files_a_second(tmp_path):
    """Stamps 100 x faster than the wall clock with the 1 s minimum duration: every file
    stays open at least MIN_SPLIT_INTERVAL of wall clock, and no message is lost."""
    bag = tmp_path / "bag"
    start = time.monotonic()
    with BagWriter(bag, max_file_duration=bags.MIN_SPLIT_DURATION) as writer:
        topic = writer.add_topic("/seq", "std_msgs/msg/Float64")
        for index in range(300):  # 30 s of stamps
            writer.write(topic, NS + index * 100_000_000, float_cdr(float(index)))
            time.sleep(0.001)
    elapsed = time.monotonic() - start
    files = writer.summary().files
    assert 2 <= len(files) <= elapsed / bags.MIN_SPLIT_INTERVAL + 1
    found = assert_readable(bag, 300)
    assert sequence(found.readings["rosbags"].messages) == list(range(300))


# -- failures -------------------------------------------------------------------------------
@pytest.mark.parametrize("storage", STORAGES)
def test_a_failed_start_leaves_nothing(tmp_path, storage, monkeypatch):
    """The first file cannot be created: no directory, reserve or metadata is left."""
    class Broken:
        def __init__(self, path, sync):
            raise OSError(errno.EIO, os.strerror(errno.EIO), str(path))

    monkeypatch.setitem(bags.STORAGE_FILES, storage, Broken)
    with pytest.raises(OSError, match="Input/output error"):
        BagWriter(tmp_path / "bag", storage)
    assert list(tmp_path.iterdir()) == []


def test_enospc_in_the_middle_of_a_commit_rolls_back_to_the_last_one(tmp_path, monkeypatch):
    """A commit cut short by ENOSPC (half its bytes written): the file is rolled back to the
    previous commit, which every reader reads, and the metadata says so (no root needed)."""
    bag = tmp_path / "bag"
    writer = BagWriter(bag, flush_interval=bags.MAX_FLUSH_INTERVAL)
    ids = add_topics(writer)
    write_ticks(writer, ids, 0, 100)
    writer.flush()
    original, armed = bag_files.pwrite_all, [True]

    def half_then_enospc(fd, data, offset):
        if armed[0] and len(data) > len(bag_files.MCAP_PROVISIONAL_END):
            armed[0] = False
            original(fd, bytes(data)[:len(data) // 2], offset)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        original(fd, data, offset)

    monkeypatch.setattr(bag_files, "pwrite_all", half_then_enospc)
    write_ticks(writer, ids, 100, 100)
    with pytest.raises(BagWriteError, match="No space left on device while committing"):
        writer.flush()
    assert writer.failed and writer.error.errno == errno.ENOSPC
    with pytest.raises(BagWriteError):
        write_ticks(writer, ids, 200, 1)
    assert writer.close().message_count == 200
    found = assert_readable(bag, 200)
    assert sequence(found.readings["mcap-seeking"].messages) == list(range(100))


def fill(writer: BagWriter, ids) -> BagWriteError:
    """Write until the writer stops on a full disk; return its error."""
    with pytest.raises(BagWriteError) as info:
        for block in range(10 ** 6):
            write_ticks(writer, ids, block * 250, 250)
            writer.flush()
    return info.value


@pytest.mark.parametrize("storage", STORAGES)
def test_a_full_disk_stops_with_a_readable_bag_and_truthful_metadata(tmp_path, storage):
    with small_disk(tmp_path / "disk", DISK_SIZE) as disk:
        bag = disk / "bag"
        writer = BagWriter(bag, storage)
        error = fill(writer, add_topics(writer))
        assert error.errno == errno.ENOSPC and writer.failed
        assert "No space left on device" in str(error) and "readable" in str(error)
        summary = writer.close()
        assert summary == error.summary and summary.message_count > 0
        assert f"counts its {summary.message_count} messages" in str(error)
        assert sorted(p.name for p in bag.iterdir()) == [f"bag_0{bags.STORAGES[storage]}",
                                                         "metadata.yaml"]  # no temporary
        found = assert_readable(bag, summary.message_count)  # metadata == content
        kept = sequence(found.readings["rosbags"].messages)
        assert kept == list(range(len(kept)))  # a prefix of what was written, no hole
        assert metadata(bag)["topics_with_message_count"][1]["message_count"] == len(kept)


def test_a_full_disk_while_splitting_keeps_the_completed_files(tmp_path):
    """ENOSPC in a split (the summary of the old file, or the new file): the files written
    before stay listed, readable and counted."""
    with small_disk(tmp_path / "disk", DISK_SIZE) as disk:
        bag = disk / "bag"
        writer = BagWriter(bag, max_file_size=bags.MIN_SPLIT_SIZE)
        error = fill(writer, add_topics(writer))
        summary = writer.close()
        assert error.summary == summary and len(summary.files) >= 1
        names = [f.path.name for f in summary.files]
        assert [f["path"] for f in metadata(bag)["files"]] == names
        found = survey(bag)
        assert not found.errors() and found.counts() == {summary.message_count}, found
