"""The process around a node: rclpy start, clean stop on SIGINT/SIGTERM, exit statuses.

Every executable of this package (``simulator``, ``pd_controller``, ``lqg_controller``,
``recorder``) runs its node through :func:`run_node`:

* SIGINT and SIGTERM set a flag (rclpy's own handlers are off), the spin loop sees it within
  one poll period, the node is destroyed and the process exits with :data:`EXIT_OK`;
* a bad parameter at start (the node constructor raises one of ``errors``) prints one line
  ``<name>: error: <message>`` on stderr and exits with :data:`EXIT_BAD_PARAMETER`, no
  traceback;
* ``finish(node)`` (e.g. closing a bag) runs on every exit path once the node was built.
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

#: Exit status after a clean stop.
EXIT_OK = 0
#: Exit status when the node failed while running.
EXIT_FAILURE = 1
#: Exit status for a bad parameter or option at start.
EXIT_BAD_PARAMETER = 2
#: Default executor poll period, s: the latency of noticing a stop signal.
SPIN_POLL = 0.05

SpinStep = Callable[[SingleThreadedExecutor, Node, threading.Event], None]


class StartupError(Exception):
    """The command line of a node cannot be used (one line, said before rclpy starts)."""


def plain_arguments(argv: Sequence[str]) -> list[str]:
    """The words of ``argv`` after the program name that are not ROS arguments.

    Raises
    ------
    StartupError
        If a ROS argument is malformed (e.g. a params file that does not parse): rcl's
        first line without its C source locations.
    """
    try:
        return remove_ros_args(list(argv))[1:]
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError is a RuntimeError
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise StartupError(text.split(", at /")[0]) from None


def run_node(argv: Sequence[str], name: str, build: Callable[[], Node], *,
             errors: tuple[type[BaseException], ...],
             poll: float = SPIN_POLL,
             spin_step: SpinStep | None = None,
             finish: Callable[[Node], int] | None = None,
             catch_failures: bool = False) -> int:
    """Initialise rclpy with ``argv``, build the node, spin it until a signal; the exit status.

    Parameters
    ----------
    argv : sequence of str
        Full command line (``--ros-args`` included), passed to ``rclpy.init``.
    name : str
        Prefix of error lines (the node or executable name).
    build : callable
        ``build() -> Node``; raises one of ``errors`` for a bad parameter.
    errors : tuple of exception types
        Start-up errors reported as one line with :data:`EXIT_BAD_PARAMETER`.
    poll : float, optional
        Executor poll period, s.
    spin_step : callable, optional
        ``spin_step(executor, node, stop)`` replaces one ``executor.spin_once(poll)``.
    finish : callable, optional
        ``finish(node) -> status`` before the node is destroyed, on every exit path; a
        non-zero status is returned.
    catch_failures : bool, optional
        Report an unexpected exception while spinning as one line and exit with
        :data:`EXIT_FAILURE` (``finish`` still runs) instead of raising it.
    """
    stop = threading.Event()

    def _handler(signum, frame):  # runs in the main thread between bytecodes
        stop.set()

    previous = {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
    node = None
    status = EXIT_OK
    executor = SingleThreadedExecutor()
    try:
        try:
            node = build()
        except errors as exc:
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_BAD_PARAMETER
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            if spin_step is None:
                executor.spin_once(timeout_sec=poll)
            else:
                spin_step(executor, node, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - only with catch_failures, see below
        if not catch_failures:
            raise
        print(f"{name}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        status = EXIT_FAILURE
    finally:
        if node is not None:
            if finish is not None:
                status = finish(node) or status
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return status
