"""Benchmark of bag replay delivery: how many messages a reliable subscriber gets from a replay.

A bag of ``/joint_states`` at 1 kHz, with the QoS the recorder writes for the simulator's
stream (reliable, volatile, history unknown), is replayed by a player process to a reliable
depth-1000 subscriber spinning in its own thread in this process, started before the player.
Two players, interleaved in one run: *before*, the replay as ``viscobeam play`` made it before
issue 22.11 (the publishers created, the first message at once, the node destroyed right after
the last one: :meth:`~viscobeam_ros.ros.player.BagPlayer.play` alone, run by this file with
``--before``); *after*, ``viscobeam play BAG`` with its defaults (it starts once the graph's
subscriptions are matched and waits for the acknowledgements at the end).  Counted by stamp:
received of published, and where the lost ones were (start, middle, end); timed: the wall
time from starting the player process to the first message received.  docs/recording.md,
"Replaying a bag".

``python bench/bench_play.py [--quick]`` prints a Markdown section; :func:`run` returns it.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402

from viscobeam_ros.io.rosbag2.writer import BagWriter, qos  # noqa: E402
from viscobeam_ros.ros.domains import reserve_domain  # noqa: E402

#: Messages of the bag (full / --quick): the demo's 8 s of joint_states at 1 kHz.
MESSAGES = (8000, 1000)
#: Runs of each player (full / --quick), interleaved.
REPEATS = (5, 1)
#: Period of the bag's messages, ns (1 kHz).
PERIOD_NS = 1_000_000
#: History depth of the subscriber (the issue's "ordinary subscriber").
SUBSCRIBER_DEPTH = 1000
#: Longest a player run may take, s (a hang is reported, not waited for).
RUN_LIMIT = 120.0
#: How long the subscriber keeps spinning after the player has exited, s (messages in
#: flight when it ended; the after player has waited for their acknowledgements).
DRAIN = 0.5
TS = get_typestore(Stores.ROS2_JAZZY)
TOPIC = "/joint_states"
_NS = 1_000_000_000


def _joint_cdr(k: int) -> bytes:
    types = TS.types
    msg = types["sensor_msgs/msg/JointState"](
        header=types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](
            sec=k * PERIOD_NS // _NS, nanosec=k * PERIOD_NS % _NS), frame_id=""),
        name=["hub_joint"], position=np.array([k * 1e-3]), velocity=np.zeros(1),
        effort=np.zeros(1))
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def _write_bag(path: Path, count: int) -> None:
    """``count`` joint_states 1 ms apart, offered as the simulator offers them."""
    with BagWriter(path) as writer:
        topic = writer.add_topic(TOPIC, "sensor_msgs/msg/JointState",
                                 [qos("reliable", "volatile")])
        for k in range(count):
            writer.write(topic, 10 ** 18 + k * PERIOD_NS, _joint_cdr(k))


class _Subscriber:
    """The reliable depth-1000 subscriber, spinning in its own thread (own context)."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        self._rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("delivery_probe", context=self.ctx)
        self.ticks: list[int] = []
        self.first_at: float | None = None
        self.node.create_subscription(
            JointState, TOPIC, self._on_message,
            QoSProfile(depth=SUBSCRIBER_DEPTH, reliability=ReliabilityPolicy.RELIABLE))
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_message(self, msg) -> None:
        if self.first_at is None:
            self.first_at = time.monotonic()
        stamp = msg.header.stamp.sec * _NS + msg.header.stamp.nanosec
        self.ticks.append(stamp // PERIOD_NS)

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def reset(self) -> None:
        self.ticks, self.first_at = [], None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(RUN_LIMIT)
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.ctx)


def _player_command(kind: str, bag: Path) -> list[str]:
    if kind == "before":
        return [sys.executable, str(Path(__file__).resolve()), "--before", str(bag)]
    return [sys.executable, "-m", "viscobeam_ros.cli.main", "play", str(bag)]


def _one_run(kind: str, bag: Path, count: int, sub: _Subscriber, env: dict) -> dict:
    """One replay; what arrived, counted by stamp."""
    sub.reset()
    start = time.monotonic()
    proc = subprocess.run(_player_command(kind, bag), env=env, capture_output=True, text=True,
                          timeout=RUN_LIMIT)
    if proc.returncode != 0:
        raise RuntimeError(f"{kind} player failed ({proc.returncode}): {proc.stderr.strip()}")
    time.sleep(DRAIN)
    got = sorted(set(sub.ticks))
    first, last = (got[0], got[-1]) if got else (count, count - 1)  # none: all at the start
    return {"received": len(got), "duplicates": len(sub.ticks) - len(got),
            "lost_start": first, "lost_end": count - 1 - last,
            "lost_middle": last - first + 1 - len(got),
            "first_s": (sub.first_at - start) if sub.first_at is not None else float("nan")}


def _play_before(bag: str) -> int:
    """The replay as ``viscobeam play`` made it before issue 22.11 (no waits)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from viscobeam_ros.io.rosbag2.playback import Playback
    from viscobeam_ros.ros.player import BagPlayer
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("viscobeam_player")
    try:
        with Playback(bag) as playback:
            stats = BagPlayer(playback, node).play(threading.Event())
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(f"published {stats.messages} messages")
    return 0


def run(quick: bool = False) -> str:
    """Run the benchmark; return a Markdown section."""
    k = 1 if quick else 0
    count, repeats = MESSAGES[k], REPEATS[k]
    load_start = os.getloadavg()[0]
    runs: dict[str, list[dict]] = {"before": [], "after": []}
    with tempfile.TemporaryDirectory() as tmp, reserve_domain() as reservation:
        bag = Path(tmp) / "bag"
        _write_bag(bag, count)
        env = {**os.environ, "ROS_DOMAIN_ID": str(reservation.domain),
               "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        sub = _Subscriber(reservation.domain)
        try:
            for _ in range(repeats):
                for kind in runs:
                    runs[kind].append(_one_run(kind, bag, count, sub, env))
        finally:
            sub.close()
    load_end = os.getloadavg()[0]
    rows = []
    for kind, results in runs.items():
        for i, r in enumerate(results):
            rows.append((kind, i + 1, f"{r['received']} / {count}",
                         f"{100 * r['received'] / count:.1f} %", r["lost_start"],
                         r["lost_middle"], r["lost_end"], r["duplicates"],
                         common.fmt(r["first_s"])))
    total = {kind: sum(r["received"] for r in results) for kind, results in runs.items()}
    worst = {kind: min(r["received"] for r in results) for kind, results in runs.items()}
    complete = {kind: sum(r["received"] == count for r in results)
                for kind, results in runs.items()}
    first = {kind: common.median([r["first_s"] for r in results])
             for kind, results in runs.items()}
    ratio = total["after"] / total["before"] if total["before"] else float("inf")
    published = count * repeats

    def summary(kind: str) -> str:
        return (f"{kind} {total[kind]} of {published} ({100 * total[kind] / published:.1f} %; "
                f"{complete[kind]} of {repeats} runs complete, the worst {worst[kind]})")
    return "\n".join([
        "## Replay delivery: `viscobeam play` to a reliable subscriber (`bench/bench_play.py`)",
        "",
        f"How measured: a bag of {count} `{TOPIC}` messages at 1 kHz (offered reliable, "
        f"volatile, history unknown: what the recorder writes for the simulator's stream) "
        f"replayed at rate 1 by a player process to a reliable depth-{SUBSCRIBER_DEPTH} "
        f"subscriber spinning in its own thread in the benchmark's process, started before "
        f"the player; {repeats} run(s) of each player, interleaved, in a reserved domain on "
        f"loopback. *before*: the replay as it was before issue 22.11 (publishers created, the "
        f"first message at once, the node destroyed after the last one); *after*: `viscobeam "
        f"play BAG` (first message once another node is on the graph and the subscriptions it "
        f"shows are matched, both unchanged for 1 s; a wait for the acknowledgements at the "
        f"end). Counted by stamp; *lost at start / "
        f"middle / end*: before the first received, gaps, after the last; *first message*: "
        f"wall s from starting the player process to the first message received. Load "
        f"average {load_start:.2f} at the start, {load_end:.2f} at the end.",
        "",
        common.table(["player", "run", "received", "share", "lost at start", "lost in the "
                      "middle", "lost at end", "duplicates", "first message, s"], rows,
                     align="lrrrrrrrr"),
        "",
        f"Received in all runs: {summary('before')}, {summary('after')}; after / before = "
        f"{ratio:.3g}. Median wall time from the player's start to the first message: before "
        f"{common.fmt(first['before'])} s, after {common.fmt(first['after'])} s (both include "
        f"the process's start-up; after, the discovery wait and its 1 s of settling too).",
    ])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short bag, one run each")
    parser.add_argument("--before", metavar="BAG", default=None,
                        help=argparse.SUPPRESS)  # the player process of the *before* runs
    args = parser.parse_args()
    if args.before is not None:
        return _play_before(args.before)
    print(run(args.quick))
    return 0


if __name__ == "__main__":
    sys.exit(main())
