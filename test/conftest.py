"""Shared test setup.

Every rclpy process started by the tests keeps its DDS traffic on the loopback interface
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and runs in a ROS domain of its own, reserved
across processes (:func:`viscobeam_ros.ros.domains.reserve_domain`: ids 1-100, a loopback
port per id), so test runs side by side on one machine cannot hear each other, and with the
Fast DDS profile ``config/fastdds_loopback.xml`` (``FASTRTPS_DEFAULT_PROFILES_FILE``), which
binds every receiving socket to 127.0.0.1 (docs/simulator.md, "Domains").  The
environment is set here, at import, before any test module imports rclpy; the
``ros_domain`` fixture reserves a domain for one test and puts it into ``os.environ``
(inherited by subprocesses); ``reserved_domain`` does the same for a module-scoped fixture.

At the session's start the compiled kernels are built once (or loaded from numba's disk
cache), so that no test -- above all none that starts a node process and waits for it --
pays for the first compilation (docs/model.md, "Compiled core").
"""

import contextlib
import os
from pathlib import Path

import pytest

from viscobeam_ros.ros.domains import reserve_domain

#: The loopback profile of the source tree (the tests check this file, not an installed copy).
LOOPBACK_PROFILE = Path(__file__).resolve().parents[1] / "config" / "fastdds_loopback.xml"

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(LOOPBACK_PROFILE)
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_sessionstart(session):
    """Compile (or load) the recorded loop and the single-step kernel of both drives."""
    from viscobeam_ros.model.parameters import ArmParameters
    from viscobeam_ros.model.system import ArmSystem
    from viscobeam_ros.sim.signals import TorquePulse, VoltageSquare
    from viscobeam_ros.sim.simulator import Simulator, simulate
    for signal in (TorquePulse(0.5, 0.001), VoltageSquare(1.0, 0.001)):
        system = ArmSystem(ArmParameters(), signal.drive)
        simulate(system, signal, 0.002, 0.001)
        Simulator(system, 0.001).warm_up()


#: The end-to-end tier: every test there starts installed executables as processes.
E2E_DIR = Path(__file__).resolve().parent / "e2e"


def pytest_collection_modifyitems(config, items):
    """Every end-to-end test is ``slow`` (``./dev test -m "not slow"`` leaves them out)."""
    for item in items:
        if E2E_DIR in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.slow)


@contextlib.contextmanager
def reserved_domain():
    """A domain id reserved for the block (released at its end)."""
    with reserve_domain() as reservation:
        yield reservation.domain


@pytest.fixture
def ros_domain(monkeypatch):
    """Unique ``ROS_DOMAIN_ID`` for one test (also exported to subprocesses)."""
    with reserved_domain() as domain:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        yield domain


@pytest.fixture
def ros_context(ros_domain):
    """A private ``rclpy.context.Context`` in the test's reserved domain (shut down after)."""
    import rclpy
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    rclpy.try_shutdown(context=context)


def spin_until(executor, predicate, timeout: float = 20.0) -> bool:
    """Spin ``executor`` until ``predicate()`` holds; ``False`` after ``timeout`` s."""
    import time
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        executor.spin_once(timeout_sec=0.01)
    return True
