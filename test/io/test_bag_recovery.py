"""Tests of :func:`viscobeam_ros.io.rosbag2.recovery.recover` and ``viscobeam bag-recover``.

Damage is made by hand (a cut, garbage, an interrupted sqlite transaction, a WAL never
checkpointed, a bag without metadata); what is kept is checked against what was written by
the sequence numbers in the payloads and, for MCAP, against the chunk index of the file
before it was damaged; every reader of :mod:`recordings` must read the result.  A real
SIGKILL'd recording: test/ros/test_recorder.py.
"""

from __future__ import annotations

import shutil
import sqlite3
import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import MessageIndex
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from recordings import NS, float_cdr, assert_readable, metadata, survey, write_run
from cli_helpers import assert_usage_error, run
from viscobeam_ros.io.rosbag2 import storage as bag_files, writer as bags
from viscobeam_ros.io.rosbag2.recovery import DAMAGED_SUFFIX, RECOVERING_SUFFIX, RecoveryError, \
    recover
from viscobeam_ros.io.rosbag2.writer import BagWriter
from viscobeam_ros.io.rosbag2.playback import Playback
from viscobeam_ros.io.runs import read_run
from viscobeam_ros.errors import BagError


def sequence(messages) -> list[int]:
    return [int(struct.unpack_from("<d", data, 4)[0]) for _, _, data in messages]


def write_chunks(bag, chunks: int, per_chunk: int, storage: str = "mcap") -> None:
    """``chunks`` commits of ``per_chunk`` messages ``/seq`` = 0, 1, 2, ..."""
    with BagWriter(bag, storage, flush_interval=bags.MAX_FLUSH_INTERVAL) as writer:
        topic = writer.add_topic("/seq", "std_msgs/msg/Float64")
        writer.add_topic("/silent", "std_msgs/msg/Float64")  # no message: listed all the same
        for index in range(chunks * per_chunk):
            writer.write(topic, NS + index * 1_000_000, float_cdr(float(index)))
            if index % per_chunk == per_chunk - 1:
                writer.flush()


#: Bytes of a ``/seq`` message record: opcode and length (9), channel id, sequence, log and
#: publish time (22), the CDR of a Float64 (12).
SEQ_RECORD = 9 + 22 + 12
#: Bytes of random data written over a complete bag (issue 22: 4 KiB).
CORRUPT_BYTES = 4096


def chunk_indexes(path):
    """The chunk indexes of a complete MCAP file, in file order."""
    with open(path, "rb") as stream:
        return make_reader(stream).get_summary().chunk_indexes


def message_records(path) -> list[int]:
    """Byte offsets of the ``/seq`` message records of a complete uncompressed MCAP file, in
    file order, from its chunk indexes and message indexes (mcap's own reader)."""
    with open(path, "rb") as stream:
        indexes = [r for r in StreamReader(stream, emit_chunks=True).records
                   if isinstance(r, MessageIndex)]
    offsets = []
    for chunk, index in zip(chunk_indexes(path), indexes):
        records = chunk.chunk_start_offset + 9 + 8 + 8 + 8 + 4 + 4 + len(chunk.compression) + 8
        offsets += sorted(records + offset for _, offset in index.records)
    return offsets


def complete_before(path, cut: int) -> int:
    """``/seq`` messages of an uncompressed MCAP file whose records end at or before byte
    ``cut``."""
    return sum(offset + SEQ_RECORD <= cut for offset in message_records(path))


def test_an_mcap_cut_mid_chunk_keeps_every_intact_message(tmp_path):
    bag = tmp_path / "bag"
    write_chunks(bag, 10, 400)
    path = bag / "bag_0.mcap"
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) == 10  # one per commit, 400 messages each
    middle = chunks[7]  # cut inside the 8th chunk
    cut = middle.chunk_start_offset + middle.chunk_length // 2
    intact = complete_before(path, cut)  # the complete records of the 8th chunk too
    assert 7 * 400 < intact < 8 * 400
    with open(path, "r+b") as stream:
        stream.truncate(cut)
    before = survey(bag)
    assert before.readings["rosbags"].error and before.readings["mcap-seeking"].error
    report = recover(bag)
    (item,) = report.files
    assert "cut" in item.damage and item.kept_as == bag / f"bag_0.mcap{DAMAGED_SUFFIX}"
    assert item.message_count == intact and item.topic_counts == {"/seq": intact,
                                                                  "/silent": 0}
    found = assert_readable(bag, intact)
    for reading in found.readings.values():
        assert sequence(reading.messages) == list(range(intact))
    topics = [t["topic_metadata"]["name"] for t in metadata(bag)["topics_with_message_count"]]
    assert topics == ["/seq", "/silent"]
    assert recover(bag).files[0].action.startswith("complete")  # idempotent
    assert not list(bag.glob(f"*{RECOVERING_SUFFIX}*"))


def test_garbage_after_the_data_is_cut_off(tmp_path):
    """Zeros where the provisional end was (a crashed file system): the chunks before are
    kept whole."""
    bag = tmp_path / "bag"
    write_chunks(bag, 3, 100)
    path = bag / "bag_0.mcap"
    data = path.read_bytes()
    end = data.rindex(bag_files.MCAP_PROVISIONAL_END[:9])  # the DataEnd record
    path.write_bytes(data[:end] + bytes(4096))
    report = recover(bag)
    assert "invalid record" in report.files[0].damage
    found = assert_readable(bag, 300)
    assert sequence(found.readings["rosbags"].messages) == list(range(300))


def test_an_mcap_file_without_summary_is_completed_in_place(tmp_path):
    """What a kill leaves (the provisional end after the last commit): readable as it is,
    rewritten with a summary, nothing lost, so no damaged copy is kept."""
    bag = tmp_path / "bag"
    write_chunks(bag, 2, 100)
    path = bag / "bag_0.mcap"
    data = path.read_bytes()
    footer = len(data) - len(bag_files.MCAP_MAGIC) - 29  # opcode, length, 2 offsets, CRC
    summary_start = struct.unpack_from("<BQQ", data, footer)[2]
    data_end = summary_start - 13  # the DataEnd record (opcode, length, CRC) before it
    path.write_bytes(data[:data_end] + bag_files.MCAP_PROVISIONAL_END)
    assert_readable(bag, 200)  # the bag opens as it is
    (item,) = recover(bag).files
    assert item.damage.startswith("no summary") and item.kept_as is None
    with open(path, "rb") as stream:
        assert make_reader(stream).get_summary().statistics.message_count == 200
    assert_readable(bag, 200)


@pytest.mark.parametrize("damage", ["cut", "garbage"])
def test_a_corrupt_database_keeps_the_rows_sqlite_can_read(tmp_path, damage):
    bag = tmp_path / "bag"
    write_chunks(bag, 4, 2000, "sqlite3")
    path = bag / "bag_0.db3"
    size = path.stat().st_size
    with open(path, "r+b") as stream:
        if damage == "cut":
            stream.truncate(size // 2)
        else:
            stream.seek(size // 2)
            stream.write(bytes(range(256)) * 32)
    conn = sqlite3.connect(path)
    try:
        with pytest.raises(sqlite3.DatabaseError):
            check = conn.execute("PRAGMA quick_check").fetchone()[0]
            if check != "ok":
                raise sqlite3.DatabaseError(check)
    finally:
        conn.close()
    (item,) = recover(bag).files
    assert item.damage.startswith("database damaged") and item.kept_as is not None
    assert (2000 if damage == "cut" else 6000) < item.message_count < 8000
    found = assert_readable(bag, item.message_count)
    kept = sequence(found.readings["sqlite"].messages)
    assert kept == sorted(set(kept)) and set(kept) <= set(range(8000))
    assert not list(bag.glob(f"*{RECOVERING_SUFFIX}*"))


def _open_copy(tmp_path, journal_mode: str):
    """A database of 5,000 committed rows and 5,000 more in an open transaction (rollback
    journal) or never checkpointed (WAL), copied with its side file while it is open: what
    a kill leaves."""
    source = tmp_path / "live.db3"
    conn = sqlite3.connect(source, isolation_level=None)
    conn.execute(f"PRAGMA journal_mode={journal_mode}")
    conn.execute("PRAGMA cache_size=1")  # spill the open transaction into the file
    conn.executescript(bag_files.SQLITE_DDL)
    conn.execute("INSERT INTO topics VALUES (1, '/seq', 'std_msgs/msg/Float64', 'cdr', '', '')")
    rows = [(1, NS + k, float_cdr(float(k))) for k in range(10_000)]
    insert = "INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)"
    conn.execute("BEGIN")
    conn.executemany(insert, rows[:5000])
    conn.execute("COMMIT")
    if journal_mode == "DELETE":
        conn.execute("BEGIN")
    else:
        conn.execute("PRAGMA wal_autocheckpoint=0")
    conn.executemany(insert, rows[5000:])
    bag = tmp_path / "bag"
    bag.mkdir()
    for suffix in ("", "-journal", "-wal"):
        if source.with_name(source.name + suffix).exists():
            shutil.copyfile(source.with_name(source.name + suffix),
                            bag / f"bag_0.db3{suffix}")
    conn.close()
    return bag


@pytest.mark.parametrize("journal_mode, kept", [("DELETE", 5000), ("WAL", 10_000)])
def test_an_interrupted_database_gets_its_last_complete_transaction(tmp_path, journal_mode,
                                                                    kept):
    """A hot journal is rolled back (the open transaction was never committed); a WAL is
    folded in (its rows were committed).  Then immutable readers (rosbags) see them."""
    bag = _open_copy(tmp_path, journal_mode)
    report = recover(bag)
    assert report.metadata_written and "no metadata.yaml" in report.notes[0]
    assert report.files[0].damage.startswith("left-over")
    found = assert_readable(bag, kept)
    assert sequence(found.readings["sqlite-immutable"].messages) == list(range(kept))


def test_a_directory_of_split_files_without_metadata_becomes_a_bag(tmp_path, monkeypatch):
    monkeypatch.setattr(bags, "MIN_SPLIT_INTERVAL", 0.0)
    bag = tmp_path / "bag"
    with BagWriter(bag, max_file_duration=bags.MIN_SPLIT_DURATION) as writer:
        topic = writer.add_topic("/seq", "std_msgs/msg/Float64")
        for index in range(12):  # stamps 0.25 s apart: 3 files
            writer.write(topic, NS + index * NS // 4, float_cdr(float(index)))
    (bag / "metadata.yaml").unlink()
    report = recover(bag)
    assert [f.path.name for f in report.files] == ["bag_0.mcap", "bag_1.mcap", "bag_2.mcap"]
    assert all(f.action.startswith("complete") for f in report.files)
    found = assert_readable(bag, 12)
    assert sequence(found.readings["rosbags"].messages) == list(range(12))


def test_bad_paths_are_refused(tmp_path):
    with pytest.raises(RecoveryError, match="no such bag"):
        recover(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RecoveryError, match="no storage file"):
        recover(tmp_path / "empty")
    (tmp_path / "x.txt").write_text("x")
    with pytest.raises(RecoveryError, match="not a storage file"):
        recover(tmp_path / "x.txt")


def test_the_command_reports_what_it_kept_and_refuses_bad_input(tmp_path, capsys):
    bag = tmp_path / "bag"
    write_chunks(bag, 4, 100)
    path = bag / "bag_0.mcap"
    with open(path, "r+b") as stream:
        stream.truncate(path.stat().st_size - 100)  # into the summary: data intact
    status, out, err = run(capsys, "bag-recover", bag)
    assert status == 0 and err == ""
    lines = out.splitlines()
    assert lines[0] == f"{bag}: 400 messages in 1 file"
    assert lines[1].startswith("  bag_0.mcap: 400 messages, 1.000 s + 0.399 s: ")
    assert "rewritten with summary" in lines[1] and lines[-1] == "  metadata.yaml written"
    assert_readable(bag, 400)
    for target, words in ((tmp_path / "none", "no such bag"),
                          (tmp_path, "no storage file")):
        status, out, err = run(capsys, "bag-recover", target)
        assert status == 2 and out == "" and len(err.strip().splitlines()) == 1
        assert err.startswith("viscobeam bag-recover: error: argument BAG: ") and words in err


# -- issue 22: cut and corrupted chunks, files that are not bags ----------------------------
@pytest.mark.parametrize("chunk, fraction, as_file", [(0, 0.75, False), (1, 0.5, False),
                                                      (1, 0.5, True)])
def test_a_cut_chunk_keeps_every_complete_message_of_it(tmp_path, chunk, fraction, as_file):
    """Issue 22.1: a bag of three chunks cut inside one (the first at three quarters, the
    second at half, as a directory or a lone file): every message whose record is complete
    before the cut is kept, not only those of the chunks before."""
    bag = tmp_path / "bag"
    write_chunks(bag, 3, 2000)
    path = bag / "bag_0.mcap"
    cut_chunk = chunk_indexes(path)[chunk]
    cut = cut_chunk.chunk_start_offset + int(cut_chunk.chunk_length * fraction)
    kept = complete_before(path, cut)
    assert 2000 * chunk < kept < 2000 * (chunk + 1)  # a part of the cut chunk
    with open(path, "r+b") as stream:
        stream.truncate(cut)
    target = path if as_file else bag
    (item,) = recover(target).files
    assert f"CHUNK record at byte {cut_chunk.chunk_start_offset} cut" in item.damage
    assert f"{kept - 2000 * chunk} messages of it kept" in item.damage
    assert item.message_count == kept and item.kept_as is not None
    found = assert_readable(target, kept)
    for reading in found.readings.values():
        assert sequence(reading.messages) == list(range(kept))


def recompressed(source, target, compression, **options) -> None:
    """``source`` rewritten by mcap's own writer in chunks of ~512 KiB compressed with
    ``compression`` (what another recorder may write; ``options`` for the writer)."""
    with open(source, "rb") as stream, open(target, "wb") as out:
        reader = make_reader(stream)
        summary = reader.get_summary()
        writer = Writer(out, chunk_size=512 * 1024, compression=CompressionType[compression],
                        **options)
        writer.start(profile="ros2")
        for schema in summary.schemas.values():
            writer.register_schema(schema.name, schema.encoding, schema.data)
        for channel in summary.channels.values():
            writer.register_channel(channel.topic, channel.message_encoding,
                                    channel.schema_id, channel.metadata)
        for _, channel, message in reader.iter_messages():
            writer.add_message(channel.id, message.log_time, message.data,
                               message.publish_time)
        writer.finish()


@pytest.mark.parametrize("compression", ["ZSTD", "LZ4"])
def test_a_cut_compressed_chunk_keeps_what_its_stream_decompresses(tmp_path, compression):
    """Issue 22.1: a compressed chunk cut at half keeps the complete records of what the
    streaming decompressor gives for its first half (zstd and lz4 decompress by blocks of
    64 to 128 KiB: chunks of 512 KiB)."""
    write_chunks(tmp_path / "source", 1, 30_000)
    path = tmp_path / "other.mcap"
    recompressed(tmp_path / "source" / "source_0.mcap", path, compression)
    chunks = chunk_indexes(path)
    assert len(chunks) >= 3 and all(c.compression == compression.lower() for c in chunks)
    with open(path, "rb") as stream:  # the messages of the first chunk, kept whole
        first = sum(message.log_time < chunks[1].message_start_time
                    for _, _, message in make_reader(stream).iter_messages())
    assert 0 < first < 30_000
    cut = chunks[1].chunk_start_offset + chunks[1].chunk_length // 2
    with open(path, "r+b") as stream:
        stream.truncate(cut)
    (item,) = recover(path).files
    assert "CHUNK record at byte" in item.damage and "messages of it kept" in item.damage
    assert first < item.message_count < 30_000
    found = assert_readable(path, item.message_count)
    assert sequence(found.readings["rosbags"].messages) == list(range(item.message_count))


def corrupt(path, offset: int) -> None:
    """:data:`CORRUPT_BYTES` random bytes written into ``path`` at ``offset``."""
    noise = np.random.default_rng(22).bytes(CORRUPT_BYTES)
    with open(path, "r+b") as stream:
        stream.seek(offset)
        stream.write(noise)


@pytest.mark.parametrize("spot", ["inside a chunk", "a chunk's end and its index",
                                  "an index and the next chunk"])
def test_a_corrupted_chunk_is_lost_alone(tmp_path, spot):
    """Issue 22.2: random bytes inside a complete bag fail its chunks' CRCs: what they hit is
    reported lost, every other chunk is kept (reading resumes at the next intact chunk), and
    the file is rewritten, not called intact."""
    bag = tmp_path / "bag"
    write_chunks(bag, 4, 500)
    path = bag / "bag_0.mcap"
    chunks = chunk_indexes(path)
    second = chunks[1].chunk_start_offset
    lost = f"in chunk at byte {second} lost: CRC mismatch"
    if spot == "inside a chunk":
        corrupt(path, second + chunks[1].chunk_length // 2 - CORRUPT_BYTES // 2)
        kept, words = [*range(500), *range(1000, 2000)], [f"500 messages {lost}"]
    elif spot == "a chunk's end and its index":
        corrupt(path, second + chunks[1].chunk_length - CORRUPT_BYTES // 2)
        kept, words = [*range(500), *range(1000, 2000)], [lost, "unreadable"]
    else:  # the message index of the second chunk (8 kB) and the start of the third
        corrupt(path, chunks[2].chunk_start_offset - CORRUPT_BYTES // 2)
        kept, words = [*range(1000), *range(1500, 2000)], ["unreadable"]
    assert survey(bag).errors()  # the readers fail on it
    (item,) = recover(bag).files
    for needle in words:
        assert needle in item.damage
    assert f"{2000 - len(kept)} messages lost in all (the summary counts 2000)" in item.damage
    assert item.message_count == len(kept) and item.kept_as is not None
    assert item.topic_counts == {"/seq": len(kept), "/silent": 0}
    found = assert_readable(bag, len(kept))
    for reading in found.readings.values():
        assert sequence(reading.messages) == kept
    assert recover(bag).files[0].action.startswith("complete")  # idempotent


def test_damage_outside_the_chunks_fails_the_data_section_crc(tmp_path):
    """A message index entry changed (outside every chunk): the chunks pass their CRCs, the
    data section's CRC (a writer may store one) does not; every message is kept, the file
    rewritten with new indexes and the original kept."""
    write_chunks(tmp_path / "source", 1, 3000)
    path = tmp_path / "crc.mcap"
    recompressed(tmp_path / "source" / "source_0.mcap", path, "NONE", enable_data_crcs=True)
    data = path.read_bytes()
    chunk = chunk_indexes(path)[0]
    index_at = chunk.chunk_start_offset + chunk.chunk_length
    assert data[index_at] == 0x07  # the chunk's message index follows it
    with open(path, "r+b") as stream:
        stream.seek(index_at + 9 + 2 + 4 + 8)  # the offset of its first entry
        stream.write(b"\xff\xff")
    (item,) = recover(path).files
    assert item.damage == "data section CRC mismatch (outside the chunks, which pass theirs)"
    assert item.message_count == 3000 and item.kept_as is not None
    found = assert_readable(path, 3000)
    assert sequence(found.readings["mcap-seeking"].messages) == list(range(3000))


def test_a_corrupted_first_chunk_loses_its_messages_only(tmp_path):
    """The first chunk carries the schema and channel records: with it lost, the other
    chunks' messages keep their topic through the summary's channels."""
    bag = tmp_path / "bag"
    write_chunks(bag, 3, 500)
    path = bag / "bag_0.mcap"
    first = chunk_indexes(path)[0]
    corrupt(path, first.chunk_start_offset + first.chunk_length - CORRUPT_BYTES - 100)
    (item,) = recover(bag).files
    assert f"500 messages in chunk at byte {first.chunk_start_offset} lost" in item.damage
    found = assert_readable(bag, 1000)
    assert sequence(found.readings["rosbags"].messages) == list(range(500, 1500))


def test_readers_refuse_a_corrupted_chunk_with_a_hint_that_works(tmp_path, capsys):
    """Issue 22.2: ``export``/``plot`` (read_run) and ``play`` (Playback) refuse a bag whose
    chunk fails its CRC, naming ``bag-recover``; after it they read every other chunk."""
    bag = tmp_path / "run"
    summary = write_run(bag, n=3000)  # 9300 messages: commits of 2000 (5 chunks)
    path = bag / "run_0.mcap"
    chunks = chunk_indexes(path)
    assert len(chunks) >= 3
    corrupt(path, chunks[1].chunk_start_offset + chunks[1].chunk_length // 2)
    with pytest.raises(BagError, match="bag-recover"):
        read_run(bag)
    with pytest.raises(BagError, match="bag-recover"):
        with Playback(bag) as playback:
            for _ in playback.messages():
                pass
    status, out, err = run(capsys, "bag-recover", bag)
    assert status == 0 and err == "" and "lost: CRC mismatch" in out, out
    (item,) = recover(bag).files
    table = read_run(bag)
    assert 0 < item.message_count < summary.message_count
    assert len(table.t) == item.topic_counts["/joint_states"] < 3000
    with Playback(bag) as playback:
        assert sum(1 for _ in playback.messages()) == item.message_count


#: Files that are no bag, by name: random bytes, a CSV table, a text, a sqlite3 database of
#: something else.
NOT_BAGS = {"random.mcap": np.random.default_rng(3).bytes(20_000),
            "table.mcap": b"t,theta\n0,0.1\n0.001,0.2\n",
            "notes.mcap": "A note about the run.\n".encode(),
            "random.db3": np.random.default_rng(4).bytes(20_000),
            "table.db3": b"t,theta\n0,0.1\n"}


def _other_database(path) -> None:
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE readings (t REAL, theta REAL)")
    conn.execute("INSERT INTO readings VALUES (0.0, 0.1)")
    conn.commit()
    conn.close()


@pytest.mark.parametrize("as_directory", [False, True])
@pytest.mark.parametrize("name", [*NOT_BAGS, "other.db3"])
def test_files_that_are_not_bags_are_refused_untouched(tmp_path, capsys, name, as_directory):
    """Issue 22.3: no bag, as a file or as a directory of it: one line, exit 2, nothing
    written, renamed or removed."""
    folder = tmp_path / "bag"
    folder.mkdir()
    path = folder / name
    if name in NOT_BAGS:
        path.write_bytes(NOT_BAGS[name])
    else:
        _other_database(path)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    status, out, err = run(capsys, "bag-recover", folder if as_directory else path)
    assert_usage_error(status, out, err, name, "not a")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_a_bag_with_a_file_that_is_no_bag_is_refused_before_any_change(tmp_path, capsys):
    """A stray file among the bag's own (after the damaged one in the order): refused by
    name before the damaged file is rewritten or the metadata touched."""
    bag = tmp_path / "bag"
    write_chunks(bag, 2, 100)
    path = bag / "bag_0.mcap"
    with open(path, "r+b") as stream:
        stream.truncate(path.stat().st_size - 100)
    (bag / "bag_1.mcap").write_bytes(NOT_BAGS["notes.mcap"])
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    status, out, err = run(capsys, "bag-recover", bag)
    assert_usage_error(status, out, err, "bag_1.mcap", "nothing was changed")
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_an_empty_storage_file_is_a_bag_file_with_nothing(tmp_path, storage):
    """What a kill right after a split may leave: an empty next file, recovered with 0
    messages beside the others (not refused as no bag)."""
    bag = tmp_path / "bag"
    write_chunks(bag, 1, 100, storage)
    (bag / f"bag_1{bags.STORAGES[storage]}").touch()
    report = recover(bag)
    assert [f.message_count for f in report.files] == [100, 0]
    assert_readable(bag, 100)


def test_a_cut_chunk_keeps_its_records_up_to_the_first_implausible_one(tmp_path):
    """A cut chunk has no CRC to check: its records are kept up to the first implausible
    one, here a message whose log time was overwritten (stamped outside the chunk)."""
    bag = tmp_path / "bag"
    write_chunks(bag, 3, 2000)
    path = bag / "bag_0.mcap"
    second = chunk_indexes(path)[1]
    damaged = message_records(path)[2500]  # the 501st message of the second chunk
    with open(path, "r+b") as stream:
        stream.seek(damaged + 9 + 2 + 4)  # its log time
        stream.write(struct.pack("<Q", second.message_end_time + NS))
        stream.truncate(second.chunk_start_offset + second.chunk_length * 3 // 4)
    (item,) = recover(bag).files
    assert "500 messages of it kept, the" in item.damage
    assert "records after them implausible (damaged: dropped)" in item.damage
    found = assert_readable(bag, 2500)
    assert sequence(found.readings["rosbags"].messages) == list(range(2500))


@pytest.mark.parametrize("record", ["metadata", "message index"])
def test_a_damaged_record_outside_the_chunks_is_not_called_intact(tmp_path, record):
    """Our files store no data section CRC: a record outside the chunks that a reader fails
    on (rosbag2's metadata record no longer UTF-8: mcap's stream reader) or would seek
    wrong by (a message index pointing beyond its chunk: readers that read by index, not
    those of the tests) is found by parsing and checking it; nothing is lost, the file is
    rewritten."""
    bag = tmp_path / "bag"
    write_chunks(bag, 2, 300)
    path = bag / "bag_0.mcap"
    data = bytearray(path.read_bytes())
    if record == "metadata":
        at = data.index(b"serialized_metadata") + len("serialized_metadata") + 8
        data[at] = 0xff  # into its value
        words = "unreadable METADATA record at byte"
    else:
        first = chunk_indexes(path)[0]
        at = first.chunk_start_offset + first.chunk_length + 9 + 2 + 4 + 8
        data[at:at + 4] = b"\xff\xff\xff\x7f"  # the offset of the first entry
        words = "does not fit its chunk"
    path.write_bytes(bytes(data))
    assert bool(survey(bag).errors()) == (record == "metadata")
    (item,) = recover(bag).files
    assert words in item.damage and item.message_count == 600
    found = assert_readable(bag, 600)
    assert sequence(found.readings["mcap-stream"].messages) == list(range(600))
