"""``viscobeam play``: a recorded bag back onto the ROS graph, with its timing, QoS and clock.

The replay itself is :mod:`viscobeam_ros.ros.player` (imported only when the command runs, so
other commands do not load rclpy); options and behaviour: docs/recording.md, "Replaying a
bag".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .base import CliError, Command, EXIT_OK
from .options import MAX_DURATION, integer, number

#: Fastest and slowest playback speed, times real time.
MIN_RATE, MAX_RATE = 1e-3, 1e3
#: Longest start offset and start delay, s.
MAX_OFFSET = MAX_DURATION
#: Most subscriptions --wait-for-readers can ask for.
MAX_READERS = 10_000


def _play_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", metavar="BAG", type=Path,
                        help="bag directory, .mcap or .db3 file (ours or any ros2 bag)")
    parser.add_argument("--rate", metavar="R", type=number(MIN_RATE, MAX_RATE), default=1.0,
                        help="playback speed, times real time (default %(default)g)")
    parser.add_argument("--clock", action="store_true",
                        help="publish /clock with the bag time of each message, just before "
                             "it (for use_sim_time nodes; the bag's own /clock is not "
                             "replayed then)")
    parser.add_argument("--loop", action="store_true",
                        help="play again from the start until Ctrl-C or SIGTERM")
    parser.add_argument("--topics", metavar="TOPIC", nargs="+", default=[],
                        help="replay only these topics (default: all)")
    parser.add_argument("--start-offset", metavar="S", type=number(0.0, MAX_OFFSET, "s"),
                        default=0.0,
                        help="start S seconds of bag time after its first message")
    parser.add_argument("--delay", metavar="S", type=number(0.0, MAX_OFFSET, "s"), default=0.0,
                        help="wall seconds more between the subscriptions being matched "
                             "and the first message (default 0)")
    parser.add_argument("--wait-for-readers", metavar="N", type=integer(0, MAX_READERS),
                        default=0,
                        help="start once N subscriptions of the played topics are matched "
                             "(waits for ever for them, as ros2 topic pub -w); default 0: "
                             "once another node is on the graph and the subscriptions it "
                             "shows are matched, at most 10 s")
    parser.add_argument("--qos-profile-overrides-path", metavar="FILE", type=Path,
                        default=None,
                        help="YAML file of QoS profiles by topic, as ros2 bag play takes it "
                             "(history, depth, reliability, durability, ...); the topics it "
                             "names are offered these instead of their recorded QoS")


def run_play(args: argparse.Namespace) -> int:
    """``viscobeam play``: replay, then say what was published.

    Raises
    ------
    CliError
        For a bag that cannot be played or a bad option (status 2).
    """
    # rclpy is imported only when a bag is played, not by every viscobeam command
    from ..ros.player import PlayerError, play
    prog = args._parser.prog

    def say(text: str) -> None:
        print(f"{prog}: {text}", file=sys.stderr)
    try:
        stats = play(args.bag, args.rate, args.clock, args.loop, args.topics,
                     args.start_offset, args.delay, say, args.qos_profile_overrides_path,
                     args.wait_for_readers)
    except PlayerError as exc:
        raise CliError(str(exc)) from None
    print(f"published {stats.messages} messages in {stats.passes} full "
          f"pass{'es' if stats.passes != 1 else ''}"
          + (f", {stats.clock} /clock messages" if args.clock else ""))
    return EXIT_OK


COMMAND = Command(
    "play",
    add_arguments=_play_arguments,
    description="Publish the messages of a rosbag2 bag (ours or any ros2 bag of installed "
                "message types) with their original timing (scaled by --rate) and the QoS "
                "their publishers offered when recorded (or those of an overrides file), "
                "optionally with /clock from the bag, so that controllers or plots can be fed "
                "from a recording without ros2 bag. It starts once the subscriptions already "
                "on the graph are matched, and ends once reliable readers acknowledged every "
                "message.",
    run=run_play)
