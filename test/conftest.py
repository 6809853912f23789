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
