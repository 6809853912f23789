"""The process around a node: rclpy start, clean stop on SIGINT/SIGTERM, exit statuses.

Every executable of this package (``simulator``, ``pd_controller``, ``lqg_controller``,
``recorder``) runs its node through :func:`run_node`:

* SIGINT and SIGTERM set a flag (rclpy's own handlers are off), the spin loop sees it within
  one poll period, the node is destroyed and the process exits with :data:`EXIT_OK`; while
  the node is still being built (a big model, a kernel compiling) the signal interrupts the
  build at once, with the same status;
* a node whose ``fatal_error`` attribute becomes set (the simulator's loop thread died) ends
  the spin loop: one line ``<name>: error: <fatal_error>`` and :data:`EXIT_FAILURE`;
* a node that finds another node of its fully qualified name on the graph in its first
  :data:`NAME_CHECK_WINDOW` seconds (:func:`name_clash`) refuses to run: one line naming it
  and :data:`EXIT_FAILURE` (two simulators of one name would interleave their streams);
* a bad parameter at start (the node constructor raises one of ``errors``) prints one line
  ``<name>: error: <message>`` on stderr and exits with :data:`EXIT_BAD_PARAMETER`, no
  traceback;
* ``finish(node)`` (e.g. closing a bag) runs on every exit path once the node was built;
* any other exception, at start or while spinning, prints one line (what failed, and that
  ``VISCOBEAM_DEBUG=1`` shows the traceback) and exits with :data:`EXIT_FAILURE`: nobody
  sees a bare traceback.  :func:`guarded` gives a node's ``main`` the same guard.
"""

from __future__ import annotations

import functools
import os
import signal
import sys
import threading
import time
import traceback
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from ..io.files import error_text

#: Exit status after a clean stop.
EXIT_OK = 0
#: Exit status when the node failed while running.
EXIT_FAILURE = 1
#: Exit status for a bad parameter or option at start.
EXIT_BAD_PARAMETER = 2
#: Default executor poll period, s: the latency of noticing a stop signal.
SPIN_POLL = 0.05
#: Environment variable that makes an unexpected error print its traceback (``=1``); the
#: same as the ``viscobeam`` command's.
DEBUG_VARIABLE = "VISCOBEAM_DEBUG"
#: How long after its start a node looks for another node of its fully qualified name, s
#: (wall clock): a new process saw the nodes already on a loopback graph after 0.06-0.1 s,
#: once after 2.8 s, at a load of 6 on 2 cores.  A node that appears later is that node's
#: own check to make; two started within this window both refuse.
NAME_CHECK_WINDOW = 5.0
#: Period of that look at the graph, s.
NAME_CHECK_PERIOD = 0.1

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


def name_clash(node: Node) -> str | None:
    """One line if the graph shows another node with the fully qualified name of ``node``,
    else ``None``.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its own entry on the graph is not a clash).
    """
    me = (node.get_name(), node.get_namespace())
    if sum(1 for entry in node.get_node_names_and_namespaces() if tuple(entry) == me) < 2:
        return None
    return (f"another node named {node.get_fully_qualified_name()} is on the graph (ROS "
            f"domain {node.context.get_domain_id()}): two nodes of one name would mix their "
            f"topics, services and parameters; stop it, or start this one with another name "
            f"or namespace (--ros-args -r __node:=NAME or -r __ns:=/NAMESPACE)")


def report_unexpected(name: str, what: str, exc: BaseException) -> int:
    """One line on stderr for an exception nobody expected (the traceback before it when
    ``VISCOBEAM_DEBUG=1``); returns :data:`EXIT_FAILURE`.

    Parameters
    ----------
    name : str
        Prefix of the line (the node or executable name).
    what : str
        What was going on (``"starting the node"``).
    exc : BaseException
        The exception.
    """
    debug = os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    hint = "" if debug else f" (run with {DEBUG_VARIABLE}=1 for the traceback)"
    print(f"{name}: error: {what} failed: unexpected {type(exc).__name__}: "
          f"{error_text(exc)}{hint}", file=sys.stderr)
    return EXIT_FAILURE


def guarded(name: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """Decorator for a node executable's ``main``: an exception escaping it (after
    :func:`run_node`'s own guard, e.g. while parsing the command line) is one line and
    :data:`EXIT_FAILURE`; Ctrl-C before rclpy starts exits quietly with :data:`EXIT_OK`."""
    def wrap(main: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(main)
        def run(*args, **kwargs) -> int:
            try:
                return main(*args, **kwargs)
            except KeyboardInterrupt:
                return EXIT_OK
            except Exception as exc:  # noqa: BLE001 - the entry-point guard
                return report_unexpected(name, "the executable", exc)
        return run
    return wrap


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
        Accepted for the callers written before every run was guarded; an unexpected
        exception at start or while spinning is always one line and :data:`EXIT_FAILURE`
        (``finish`` still runs).
    """
    stop = threading.Event()

    starting = threading.Event()

    def _handler(signum, frame):  # runs in the main thread between bytecodes
        stop.set()
        if starting.is_set():  # abort a long start-up (model build, kernel compile) now
            starting.clear()
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, _handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    status = EXIT_OK
    executor = None
    stage = "starting rclpy"
    try:
        rclpy.init(args=list(argv), signal_handler_options=SignalHandlerOptions.NO)
        executor = SingleThreadedExecutor()
        stage = "starting the node"
        starting.set()
        try:
            node = build()
        except errors as exc:
            print(f"{name}: error: {exc}", file=sys.stderr)
            return EXIT_BAD_PARAMETER
        finally:
            starting.clear()
        if stop.is_set():  # a signal in the last instructions of the build
            raise KeyboardInterrupt
        executor.add_node(node)
        stage = "running the node"
        name_check = _NameCheck(node)
        while not stop.is_set() and rclpy.ok():
            clash = name_check.poll()
            if clash:
                print(f"{name}: error: {clash}", file=sys.stderr)
                status = EXIT_FAILURE
                break
            if spin_step is None:
                executor.spin_once(timeout_sec=poll)
            else:
                spin_step(executor, node, stop)
            fatal = getattr(node, "fatal_error", None)
            if fatal:
                print(f"{name}: error: {fatal}", file=sys.stderr)
                status = EXIT_FAILURE
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - the entry-point guard: one line, status 1
        status = report_unexpected(name, stage, exc)
    finally:
        status = _shut_down(name, node, executor, finish, status)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return status


class _NameCheck:
    """:func:`name_clash` every :data:`NAME_CHECK_PERIOD` s for :data:`NAME_CHECK_WINDOW` s
    from its creation (monotonic clock)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._next = time.monotonic()
        self._end = self._next + NAME_CHECK_WINDOW

    def poll(self) -> str | None:
        """The clash text when a check is due and finds one, else ``None``."""
        now = time.monotonic()
        if now < self._next or now > self._end:
            return None
        self._next = now + NAME_CHECK_PERIOD
        return name_clash(self._node)


def _shut_down(name: str, node: Node | None, executor: SingleThreadedExecutor | None,
               finish: Callable[[Node], int] | None, status: int) -> int:
    """``finish``, then destroy the node and stop rclpy, each step whatever the one before
    did; the exit status (a step that raises is reported like any other failure and makes
    it :data:`EXIT_FAILURE`)."""
    steps = []
    if node is not None:
        if finish is not None:
            steps.append(("finishing the node", lambda: finish(node)))
        if executor is not None:
            steps.append(("removing the node", lambda: executor.remove_node(node)))
        steps.append(("destroying the node", node.destroy_node))
    if executor is not None:
        steps.append(("stopping the executor", executor.shutdown))
    steps.append(("shutting down rclpy", rclpy.try_shutdown))
    for what, step in steps:
        try:
            result = step()
        except Exception as exc:  # noqa: BLE001 - the entry-point guard covers shutdown too
            status = report_unexpected(name, what, exc)
            continue
        if what == "finishing the node" and result:
            status = result
    return status
