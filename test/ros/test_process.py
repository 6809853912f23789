"""The entry-point guard of the node executables (:mod:`viscobeam_ros.ros.process`).

:func:`~viscobeam_ros.ros.process.run_node` with real rclpy in this process (its own
domain): a node whose constructor, spin step or finish raises something unexpected ends
with status 1 and one line on stderr naming what failed and ``VISCOBEAM_DEBUG=1``; the
traceback only when that is set; an expected start-up error is status 2.  And the
executables themselves: a console script whose ``main`` raises.
"""

import os
import signal
import time

import pytest
from rclpy.node import Node

from viscobeam_ros.model.parameters import ParameterError
from viscobeam_ros.ros.process import (DEBUG_VARIABLE, EXIT_BAD_PARAMETER, EXIT_FAILURE,
                                       EXIT_OK, guarded, name_clash, run_node)


def _one_error_line(err: str, *needles: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture(autouse=True)
def no_debug(monkeypatch):
    monkeypatch.delenv(DEBUG_VARIABLE, raising=False)


def _fails_to_build():
    raise ZeroDivisionError("float division by zero")


def test_a_constructor_raising_something_unexpected(ros_domain, capsys):
    status = run_node(["node"], "test_node", _fails_to_build, errors=(ParameterError,))
    assert status == EXIT_FAILURE
    _one_error_line(capsys.readouterr().err, "test_node: error: starting the node failed",
                    "ZeroDivisionError", "float division by zero", "VISCOBEAM_DEBUG=1")


def test_an_expected_start_error_is_status_2(ros_domain, capsys):
    def bad():
        raise ParameterError("rate_hz: must be >= 1, got 0")

    assert run_node(["node"], "test_node", bad, errors=(ParameterError,)) == EXIT_BAD_PARAMETER
    _one_error_line(capsys.readouterr().err, "test_node: error: rate_hz")


def test_a_failure_while_spinning_still_finishes_the_node(ros_domain, capsys):
    finished = []

    def step(executor, node, stop):
        raise RuntimeError("callback state broken")

    status = run_node(["node"], "test_node", lambda: Node("guard_test"), errors=(),
                      spin_step=step, finish=lambda node: finished.append(node) or 0)
    assert status == EXIT_FAILURE and len(finished) == 1
    _one_error_line(capsys.readouterr().err, "running the node failed", "RuntimeError")


def test_a_failure_while_shutting_down(ros_domain, capsys):
    calls = []

    def step(executor, node, stop):
        calls.append(1)
        stop.set()

    def finish(node):
        raise OSError(28, "No space left on device")

    status = run_node(["node"], "test_node", lambda: Node("guard_test"), errors=(),
                      spin_step=step, finish=finish)
    assert status == EXIT_FAILURE and calls == [1]
    _one_error_line(capsys.readouterr().err, "finishing the node failed", "No space left")


def test_the_traceback_only_with_debug(ros_domain, capsys, monkeypatch):
    monkeypatch.setenv(DEBUG_VARIABLE, "1")
    assert run_node(["node"], "test_node", _fails_to_build, errors=()) == EXIT_FAILURE
    err = capsys.readouterr().err
    assert "Traceback" in err and "_fails_to_build" in err
    assert err.splitlines()[-1].startswith("test_node: error: starting the node failed")


def test_bad_ros_arguments_at_init_are_one_line(ros_domain, capsys):
    status = run_node(["node", "--ros-args", "-r"], "test_node", _fails_to_build, errors=())
    assert status == EXIT_FAILURE
    _one_error_line(capsys.readouterr().err, "starting rclpy failed")


def test_a_guarded_main(capsys):
    @guarded("some_node")
    def main(args=None):
        raise MemoryError()

    assert main() == EXIT_FAILURE
    _one_error_line(capsys.readouterr().err, "some_node: error: the executable failed",
                    "unexpected MemoryError")


@pytest.mark.parametrize("module,entry", [("simulator_node", "main"),
                                          ("controller_nodes", "main_pd"),
                                          ("controller_nodes", "main_lqg")])
def test_every_node_executable_is_guarded(capsys, monkeypatch, module, entry):
    import importlib
    mod = importlib.import_module(f"viscobeam_ros.ros.{module}")

    def broken(argv):
        raise IndexError("list index out of range")

    monkeypatch.setattr(mod, "plain_arguments", broken)
    assert getattr(mod, entry)(["exe"]) == EXIT_FAILURE
    _one_error_line(capsys.readouterr().err, "the executable failed", "IndexError")


def test_a_node_reporting_a_fatal_error_ends_the_process_with_status_1(ros_domain, capsys):
    """The simulator sets ``fatal_error`` when its loop thread dies: the spin loop ends,
    the node is destroyed, one line, status 1."""
    destroyed = []

    def build():
        node = Node("fatal_test")
        node.fatal_error = "loop thread failed: RuntimeError: injected"
        original = node.destroy_node
        node.destroy_node = lambda: destroyed.append(1) or original()
        return node

    assert run_node(["node"], "test_node", build, errors=()) == EXIT_FAILURE
    assert destroyed == [1]
    _one_error_line(capsys.readouterr().err, "test_node: error: loop thread failed",
                    "injected")


def test_a_signal_during_a_long_start_up_interrupts_it(ros_domain, capsys):
    """SIGINT while the node is still being built (a big model, a kernel compiling): the
    build is interrupted where it is, status 0, nothing printed.  The build below would
    take 30 s and then make a node; the signal arrives once it has started."""
    built = []
    before = signal.getsignal(signal.SIGINT)

    def slow_build():
        os.kill(os.getpid(), signal.SIGINT)
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            pass
        built.append(Node("too_late"))
        return built[-1]

    assert run_node(["node"], "test_node", slow_build, errors=()) == EXIT_OK
    assert built == [] and capsys.readouterr().err == ""
    assert signal.getsignal(signal.SIGINT) is before  # restored


def _stop_after(seconds: float):
    """A spin step that ends the spin loop after ``seconds`` (a bound on a failing test,
    never what it asserts)."""
    end = time.monotonic() + seconds

    def step(executor, node, stop):
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > end:
            stop.set()
    return step


def test_a_node_whose_name_is_taken_refuses_to_run(ros_context, capsys):
    """Issue 22.8: a node of the same fully qualified name already on the graph (in a context
    of its own: another DDS participant, as another process is): the new node ends with
    status 1 and one line naming the name and how to choose another."""
    other = Node("twin_test", namespace="/arm", context=ros_context)
    try:
        status = run_node(["node"], "test_node", lambda: Node("twin_test", namespace="/arm"),
                          errors=(), spin_step=_stop_after(60.0))
    finally:
        other.destroy_node()
    assert status == EXIT_FAILURE
    _one_error_line(capsys.readouterr().err,
                    "test_node: error: another node named /arm/twin_test is on the graph",
                    "__node:=NAME")


def test_name_clash_is_the_same_name_in_the_same_namespace(ros_context):
    """Two nodes of one name in one context clash; the same name in another namespace does
    not (checked while all three are on the graph: the local graph lists them at once)."""
    first = Node("twin_test", context=ros_context)
    second = Node("twin_test", context=ros_context)
    elsewhere = Node("twin_test", namespace="/other", context=ros_context)
    try:
        names = first.get_node_names_and_namespaces()
        assert names.count(("twin_test", "/")) == 2 and ("twin_test", "/other") in names
        for node in (first, second):
            assert "another node named /twin_test " in name_clash(node)
        assert name_clash(elsewhere) is None
    finally:
        for node in (first, second, elsewhere):
            node.destroy_node()
