"""End-to-end: the simulator executable with the loopback profile keeps its DDS on 127.0.0.1.

The process is started as the tests, CI and the demo start it: ``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``, ``FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_loopback.xml`` (test/conftest.py
sets both), in a reserved domain.  Once it is publishing (so discovery has run), its sockets
are read from ``/proc/<pid>/net/{udp,udp6,tcp,tcp6}`` and mapped to the process through the
socket inodes of ``/proc/<pid>/fd``.  What is asserted is what docs/simulator.md ("Domains")
documents: every socket bound to a fixed (non-ephemeral) port is on 127.0.0.1, and at most the
two send-only sockets rmw_fastrtps adds for LOCALHOST remain on other addresses, on ephemeral
ports of ``/proc/sys/net/ipv4/ip_local_port_range``.
"""

import ipaddress
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from viscobeam_ros.ros.launcher import PROFILES_VARIABLE, launch_environment

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "config" / "fastdds_loopback.xml"
#: Longest wait for the first joint_states message (a cold start on a loaded machine), s.
TIMEOUT = 60.0
#: Send-only sockets rmw_fastrtps_cpp 8.4 adds for LOCALHOST on top of the profile's
#: transport (0.0.0.0:<ephemeral> and <external address>:<ephemeral>), documented in
#: docs/simulator.md.
RMW_SEND_SOCKETS = 2
#: /proc/net tables of inet sockets: file name and protocol.
TABLES = (("udp", "udp"), ("udp6", "udp"), ("tcp", "tcp"), ("tcp6", "tcp"))
#: Other socket tables and the column of their inode.
OTHER_TABLES = (("unix", 6), ("netlink", 9), ("packet", 8))

pytestmark = pytest.mark.skipif(not Path("/proc/self/net/udp").exists(),
                                reason="needs Linux /proc/net")


@dataclass(frozen=True)
class Socket:
    proto: str
    address: str
    port: int
    inode: int

    @property
    def loopback(self) -> bool:
        ip = ipaddress.ip_address(self.address)
        if ip.version == 6 and ip.ipv4_mapped is not None:
            ip = ip.ipv4_mapped
        return ip.is_loopback

    def __str__(self) -> str:
        return f"{self.proto} {self.address}:{self.port}"


def _address(hexaddr: str) -> str:
    """A /proc/net address: 32-bit words in host byte order."""
    raw = bytes.fromhex(hexaddr)
    if sys.byteorder == "little":
        raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    return str(ipaddress.ip_address(raw))


def socket_inodes(pid: int) -> dict[int, str]:
    """``{inode: /proc/<pid>/fd/<n>}`` of every socket the process holds."""
    out = {}
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            out[int(target[8:-1])] = str(fd)
    return out


def process_sockets(pid: int) -> tuple[list[Socket], list[str]]:
    """The bound inet sockets of ``pid``, and the protocols of its sockets in no table.

    /proc/net/udp* lists every bound UDP socket; /proc/net/tcp* only listening and connected
    TCP sockets.  A socket of the process in none of the tables is an unbound UDP socket
    (harmless: it receives nothing) or an unlisted TCP socket, whose address /proc cannot
    show (reported, so the test fails closed).
    """
    mine = socket_inodes(pid)
    found, listed = [], set()
    for name, proto in TABLES:
        path = Path(f"/proc/{pid}/net/{name}")
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            parts = line.split()
            inode = int(parts[9])
            listed.add(inode)
            if inode in mine:
                address, port = parts[1].split(":")
                found.append(Socket(proto, _address(address), int(port, 16), inode))
    other = set()
    for name, column in OTHER_TABLES:
        path = Path(f"/proc/{pid}/net/{name}")
        if path.exists():
            rows = (line.split() for line in path.read_text().splitlines()[1:])
            other |= {int(row[column]) for row in rows
                      if len(row) > column and row[column].isdigit()}
    unlisted = []
    for inode, fd in mine.items():
        if inode in listed or inode in other:
            continue
        try:
            unlisted.append(os.getxattr(fd, "system.sockprotoname").rstrip(b"\0").decode())
        except OSError:
            continue  # closed meanwhile
    return found, unlisted


def ephemeral_range() -> tuple[int, int]:
    low, high = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
    return int(low), int(high)


def test_simulator_sockets_are_on_loopback_but_the_documented_send_sockets(ros_domain,
                                                                           tmp_path):
    assert os.environ[PROFILES_VARIABLE] == str(PROFILE)  # set by conftest.py
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    err = (tmp_path / "simulator.err").open("w")
    proc = subprocess.Popen([sys.executable, "-m", "viscobeam_ros.ros.simulator_node"],
                            stdout=subprocess.DEVNULL, stderr=err, env=dict(os.environ))
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = rclpy.create_node("dds_loopback_probe", context=ctx)
    received = []
    node.create_subscription(JointState, "joint_states", received.append, 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + TIMEOUT
        while len(received) < 10 and proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert len(received) >= 10, (tmp_path / "simulator.err").read_text()
        sockets, unlisted = process_sockets(proc.pid)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        err.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

    low, high = ephemeral_range()
    assert sockets, "the simulator holds no inet socket: /proc was not read"
    fixed = [s for s in sockets if not low <= s.port <= high]
    # the well-known discovery and user-traffic ports of the domain (7410 + 250 d + 2 p, ...)
    assert any(s.port == 7410 + 250 * ros_domain + 2 * k for s in fixed for k in range(32))
    assert [str(s) for s in fixed if not s.loopback] == []
    outside = [s for s in sockets if not s.loopback]
    assert len(outside) <= RMW_SEND_SOCKETS, [str(s) for s in outside]
    assert all(s.proto == "udp" and low <= s.port <= high for s in outside)
    assert all(proto.startswith("UDP") for proto in unlisted), unlisted  # no hidden TCP


def test_the_demo_processes_get_the_profile_unless_the_user_has_one(monkeypatch, tmp_path):
    monkeypatch.delenv(PROFILES_VARIABLE, raising=False)
    env = launch_environment(7)
    assert Path(env[PROFILES_VARIABLE]).name == PROFILE.name
    assert Path(env[PROFILES_VARIABLE]).is_file()
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and env["ROS_DOMAIN_ID"] == "7"
    own = tmp_path / "mine.xml"
    monkeypatch.setenv(PROFILES_VARIABLE, str(own))
    assert launch_environment(7)[PROFILES_VARIABLE] == str(own)
