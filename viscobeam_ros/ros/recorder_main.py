"""The ``recorder`` executable: its command line, safe to interrupt from its first instruction.

Importing the node (rclpy, rosbags, mcap: ~0.4 s) and starting rclpy happen before
:func:`~viscobeam_ros.ros.process.run_node` installs its SIGINT/SIGTERM handlers; a signal in
that window used to end the process with a ``KeyboardInterrupt`` traceback.  :func:`main`
holds (blocks) both signals before that import and releases them once the handlers are in
place (the node's ``on_start``), so a signal that came early stops the recorder cleanly
(exit 0, an empty complete bag).  This module therefore imports only the standard library at
its top; the node and rclpy are imported by the functions that need them.  The options and
the node (:mod:`~viscobeam_ros.ros.recorder_node`): docs/recording.md.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from typing import TYPE_CHECKING, Callable, Sequence

if TYPE_CHECKING:  # (not at run time: see the module docstring)
    from rclpy.parameter import Parameter

    from .dds_memory import ProfileChoice
    from .recorder_node import RecorderNode

#: The signals that stop a node cleanly.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: Choices of ``--dds-history`` (the first is the default): docs/recording.md, "Memory".
DDS_HISTORIES = ("dynamic", "preallocated")
#: Poll period of the spin loop: the latency of a signal, s.
SPIN_POLL = 0.05


def hold_stop_signals() -> None:
    """Block :data:`STOP_SIGNALS` in this thread (they stay pending until released)."""
    signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)


def release_stop_signals() -> None:
    """Unblock :data:`STOP_SIGNALS`: a pending one is handled now (a no-op if not held)."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the ``recorder`` console script (and of ``python -m`` this module);
    ``args`` is the whole command line (default ``sys.argv``)."""
    hold_stop_signals()
    return run(args, on_start=release_stop_signals, own_process=True)


# -- command line ---------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr (status 2), naming the option."""

    def error(self, message: str):
        from .process import EXIT_BAD_PARAMETER
        print(f"{self.prog}: error: {message} (see '{self.prog} --help')", file=sys.stderr)
        raise SystemExit(EXIT_BAD_PARAMETER)


def _option(name: str):
    """argparse type of the option setting parameter ``name``: its spec and limits."""
    from ..model.parameters import ParameterError
    from .recorder_node import PARAMETER_SPECS, check_value
    spec = PARAMETER_SPECS[name]

    def parse(text: str):
        try:
            value = spec.kind(text)
        except ValueError:
            kind = "an integer" if spec.kind is int else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        try:
            return check_value(name, value)
        except ParameterError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.__name__ = spec.kind.__name__
    return parse


def make_parser() -> argparse.ArgumentParser:
    """The recorder's option parser (the launch files' recorder uses it too)."""
    from ..io import topics
    from ..io.rosbag2 import writer as bags
    from .recorder_node import MAX_QOS_DEPTH, NODE_NAME
    parser = _Parser(
        prog=NODE_NAME, allow_abbrev=False,
        description="Record topics into a rosbag2 bag (MCAP by default). Stop with Ctrl-C "
                    "or SIGTERM: the bag is completed; a kill loses at most the last "
                    "--flush-interval seconds. ROS arguments follow --ros-args.")
    parser.add_argument("topics", nargs="*", metavar="TOPIC",
                        help="topics to record (default: " + ", ".join(topics.RECORDED)
                             + ")")
    parser.add_argument("-o", "--output", metavar="BAG",
                        help="bag directory to create; it must not exist (default "
                             "viscobeam_<date>-<time>)")
    parser.add_argument("-s", "--storage", choices=tuple(bags.STORAGES),
                        help="storage plugin (default mcap)")
    parser.add_argument("--type", metavar="TOPIC=TYPE", action="append", dest="types",
                        help="record TOPIC as pkg/msg/Type from the start instead of waiting "
                             "for the graph to show it (repeatable; the topic is added to "
                             "the list)")
    parser.add_argument("--max-bag-size", metavar="BYTES", type=_option("max_bag_size"),
                        help=f"split: a new file before one exceeds BYTES of messages (0: no "
                             f"limit, else >= {bags.MIN_SPLIT_SIZE})")
    parser.add_argument("--max-bag-duration", metavar="SECONDS",
                        type=_option("max_bag_duration"),
                        help=f"split: a new file after SECONDS of messages (0: no limit, else "
                             f">= {bags.MIN_SPLIT_DURATION:g})")
    parser.add_argument("--qos-depth", metavar="N", type=_option("qos_depth"),
                        help=f"history of the subscriptions: 0 keeps all messages until "
                             f"they are written (the default: lossless), N the last N (at "
                             f"most {MAX_QOS_DEPTH})")
    parser.add_argument("--flush-interval", metavar="SECONDS", type=_option("flush_interval"),
                        help=f"commit period of the bag, the most a kill loses (default "
                             f"{bags.DEFAULT_FLUSH_INTERVAL:g}, {bags.MIN_FLUSH_INTERVAL:g} to "
                             f"{bags.MAX_FLUSH_INTERVAL:g})")
    parser.add_argument("--dds-history", choices=DDS_HISTORIES, default=DDS_HISTORIES[0],
                        help="memory of the subscriptions' DDS histories: 'dynamic' (the "
                             "default) frees a message's memory once it is taken, so a burst "
                             "leaves no high-water mark; 'preallocated' keeps rmw_fastrtps's "
                             "(Fast DDS only; docs/recording.md, Memory)")
    return parser


def parameter_overrides(args: argparse.Namespace) -> list[Parameter]:
    """Parameters set by the command-line options that were given."""
    from rclpy.parameter import Parameter
    params = []
    if args.topics:
        params.append(Parameter("topics", Parameter.Type.STRING_ARRAY, list(args.topics)))
    if args.types:
        params.append(Parameter("types", Parameter.Type.STRING_ARRAY, list(args.types)))
    for name, kind in (("output", Parameter.Type.STRING), ("storage", Parameter.Type.STRING),
                       ("max_bag_size", Parameter.Type.INTEGER),
                       ("max_bag_duration", Parameter.Type.DOUBLE),
                       ("qos_depth", Parameter.Type.INTEGER),
                       ("flush_interval", Parameter.Type.DOUBLE)):
        value = getattr(args, name)
        if value is not None:
            params.append(Parameter(name, kind, value))
    return params


def run(args: Sequence[str] | None = None, on_start: Callable[[], None] | None = None,
        own_process: bool = False) -> int:
    """Run the recorder (``ros2 run viscobeam_ros recorder``); returns the exit status.

    0 after SIGINT/SIGTERM (bag complete), 2 after one line on stderr
    for a bad option, parameter or an existing output path, 1 if recording failed (a full
    disk: the bag is left readable, its metadata counting what it holds); anything
    unexpected is one line and status 1 (run_node's and
    :func:`~viscobeam_ros.ros.process.guarded`'s guards).

    Parameters
    ----------
    args : sequence of str, optional
        Command line (default ``sys.argv``).
    on_start : callable, optional
        Called once the stop signals are handled, before the node is built (:func:`main`
        releases the signals it held).
    own_process : bool, optional
        The process is the recorder's alone (the executable): ``--dds-history dynamic``
        then sets the middleware's environment (:mod:`~viscobeam_ros.ros.dds_memory`) before
        rclpy starts.  In a shared process the option has no effect.
    """
    from .process import guarded  # slow: rclpy (after main() held the signals)
    from .recorder_node import NODE_NAME
    return guarded(NODE_NAME)(_run)(args, on_start, own_process)


def _run(args: Sequence[str] | None, on_start: Callable[[], None] | None,
         own_process: bool) -> int:
    from .dds_memory import dynamic_history_environment
    from .process import EXIT_BAD_PARAMETER, EXIT_OK, StartupError, plain_arguments, run_node
    from .recorder_node import NODE_NAME, RecorderError, RecorderNode
    argv = list(sys.argv if args is None else args)
    try:
        options = make_parser().parse_args(plain_arguments(argv))
    except StartupError as exc:  # e.g. a params file that does not parse
        print(f"{NODE_NAME}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    except SystemExit as exc:  # --help, or a bad option (the parser said which)
        return EXIT_OK if exc.code in (0, None) else EXIT_BAD_PARAMETER

    profile = None
    if own_process and options.dds_history == "dynamic":
        profile = dynamic_history_environment()
        os.environ.update(profile.updates)

    def build() -> RecorderNode:
        if on_start is not None:
            on_start()  # run_node's handlers are in place: a held signal stops us now
        node = RecorderNode(parameter_overrides=parameter_overrides(options))
        if profile is not None:  # the participant exists: it has read the profile
            _remove_profile(profile)
            node.get_logger().info(profile.reason)
        return node

    def spin_step(executor, node, stop):
        taken = node.message_count
        executor.spin_once(timeout_sec=SPIN_POLL)
        if node.check_bag():
            stop.set()  # the bag failed: stop, finish() reports it
        elif node.batch_period and node.message_count != taken:
            stop.wait(node.batch_period)  # let messages gather; the next take drains them

    try:
        return run_node(argv, NODE_NAME, build, errors=(RecorderError, ValueError),
                        spin_step=spin_step, finish=finish, catch_failures=True)
    finally:
        if profile is not None:
            _remove_profile(profile)


def _remove_profile(profile: ProfileChoice) -> None:
    """Remove the profile file :func:`dynamic_history_environment` wrote (if any)."""
    if profile.path is not None:
        profile.path.unlink(missing_ok=True)


def finish(node: RecorderNode) -> int:
    """Take the last messages and close the bag, whatever happened before; exit status
    (:data:`~viscobeam_ros.ros.process.EXIT_FAILURE` whenever the bag failed)."""
    from .process import EXIT_FAILURE, EXIT_OK
    from .recorder_node import NODE_NAME
    status = EXIT_OK
    for what, step in (("taking the last messages", node.drain),
                       ("closing the bag", node.close_bag)):
        try:
            step()
        except Exception as exc:  # noqa: BLE001 - the bag must still be closed
            print(f"{NODE_NAME}: error: {what} failed: {type(exc).__name__}: {exc}",
                  file=sys.stderr)
            status = EXIT_FAILURE
    if node.failure is not None:
        print(f"{NODE_NAME}: error: {node.failure}", file=sys.stderr)
        status = EXIT_FAILURE
    return status


if __name__ == "__main__":
    sys.exit(main())
