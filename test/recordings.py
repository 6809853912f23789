"""Small recordings for the tests: CDR messages like the simulator's and a bag of them.

Messages are serialised with ``rosbags``' own CDR serialiser (no rclpy needed) and written by
:class:`~viscobeam_ros.io.bags.BagWriter`.
"""

import numpy as np
from rosbags.typesys import Stores, get_typestore

from viscobeam_ros.io.bags import BagWriter, qos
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
        ids = {name: bag.add_topic(f"/{name}", RECORDED_TYPES[name], [qos()])
               for name in DEFAULT_TOPICS}
        for k in range(n):
            recv = t0 + k * dt_ns + 100_000
            bag.write(ids["joint_states"], recv, joint_cdr(k, k * dt_ns))
            bag.write(ids["tip_deflection"], recv + 20_000, float_cdr(1e-3 * k))
            bag.write(ids["motor/current"], recv + 30_000, float_cdr(0.1 * k))
            if k % 10 == 5:
                bag.write(ids["motor/voltage"], recv + 50_000, float_cdr(float(k)))
    return bag.summary()
