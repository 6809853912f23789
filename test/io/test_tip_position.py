"""The stamped tip (``tip/position``) is recorded by default and read by stamp (issue 24):
identification pairs the measurements by stamp, not by the recorder's receive times."""

import numpy as np

from recordings import NS, TS, float_cdr, joint_cdr
from viscobeam_ros.io import topics
from viscobeam_ros.io.rosbag2.writer import BagWriter, qos
from viscobeam_ros.io.runs import read_run

PointStamped = TS.types["geometry_msgs/msg/PointStamped"]
Point = TS.types["geometry_msgs/msg/Point"]
Header = TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]


def _point_cdr(stamp_ns: int, y: float) -> bytes:
    sec, nsec = divmod(stamp_ns, NS)
    msg = PointStamped(header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id="hub"),
                       point=Point(x=0.5, y=y, z=0.0))
    return bytes(TS.serialize_cdr(msg, topics.POINT_STAMPED))


def test_the_recorder_records_the_stamped_measurements_and_the_command_by_default():
    for topic in (topics.JOINT_STATES, topics.TIP_POSITION, topics.VOLTAGE, topics.CURRENT):
        assert topic in topics.RECORDED
    assert topics.RECORDED_TYPES[topics.TIP_POSITION] == "geometry_msgs/msg/PointStamped"


def test_tip_position_is_paired_with_joint_states_by_stamp(tmp_path):
    bag = tmp_path / "run"
    n, dt_ns = 40, 1_000_000
    rng = np.random.default_rng(1)
    with BagWriter(bag) as w:
        ids = {name: w.add_topic(f"/{name}", topics.RECORDED_TYPES[name], [qos()])
               for name in topics.RECORDED}
        for k in range(n):
            recv = NS + k * dt_ns
            w.write(ids["joint_states"], recv, joint_cdr(k, k * dt_ns))
            # the unstamped tip arrives with the tick; the stamped one up to 3 ticks late
            w.write(ids["tip_deflection"], recv + 10, float_cdr(-1.0))
        late = sorted((NS + k * dt_ns + int(rng.integers(0, 3)) * dt_ns + 20, k)
                      for k in range(n))
        for recv, k in late:
            w.write(ids["tip/position"], recv, _point_cdr(k * dt_ns, 1e-4 * k))
    table = read_run(bag)
    # by stamp: exactly the deflection of each tick, whatever the arrival order
    np.testing.assert_array_equal(table["tip_deflection"], 1e-4 * np.arange(n))
    assert not any("tip" in note for note in table.notes)
