"""End-to-end: the simulator executable with the loopback profile keeps its DDS on 127.0.0.1.

The process is started as the tests, CI and the demo start it: ``ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST``, ``FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_loopback.xml`` (test/conftest.py
sets both), in a reserved domain.  Once it is publishing (so discovery has run), its sockets
are read from ``/proc/<pid>/net/{udp,udp6,tcp,tcp6}`` and mapped to the process through the
socket inodes of ``/proc/<pid>/fd``.  What is asserted is what docs/simulator.md ("Domains")
documents: every socket bound to a fixed (non-ephemeral) port is on 127.0.0.1, and at most the
two send-only sockets rmw_fastrtps adds for LOCALHOST remain on other addresses, on ephemeral
ports of ``/proc/sys/net/ipv4/ip_local_port_range``.

Those two sockets do take datagrams from other hosts, so the last two tests put the nodes in
a network namespace joined by a veth pair to a second one, the other host (needs root; skipped
otherwise): datagrams from there to every port of the simulator and the recorder are refused
or land unread in the send-only sockets, and a participant there is never discovered; without
the profile it is (the control).
"""

import contextlib
import ipaddress
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import threading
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


# --- Another host on a network: two network namespaces joined by a veth pair ---------------

#: The helper processes run in the namespaces (listener, talker, datagram sender).
PEER_SCRIPT = Path(__file__).with_name("netns_peer.py")
#: Addresses of the veth pair, from 198.18.0.0/15 (reserved for benchmarking, RFC 2544); they
#: exist only inside the test's namespaces.
NODE_ADDRESS, PEER_ADDRESS, PREFIX_LENGTH = "198.18.0.1", "198.18.0.2", 30
#: Size of each RTPS-looking datagram, bytes, and how many go to each port that takes them.
PAYLOAD, REPEAT = 512, 8
#: Packets of the other host's participant that reach the node's interface before the graphs
#: are read: its announcements go to four participant ports and the multicast group, so 25
#: packets are about five rounds of announcements (a few ARP packets aside).
PEER_PACKETS = 25
#: joint_states messages the listener must receive after a step (the nodes ran meanwhile).
MESSAGES_AFTER = 100
#: The recorder's log line once its subscriptions exist.
RECORDER_READY = "] [recorder]: recording "
#: The node namespace's minimum interval between ICMP errors to one host, ms (set to 0).
ICMP_RATELIMIT = "/proc/sys/net/ipv4/icmp_ratelimit"
#: Period of polling a process's state, s.
POLL = 0.05


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=TIMEOUT)


@contextlib.contextmanager
def veth_namespaces():
    """Two network namespaces joined by a veth pair, deleted at the end.

    Yields ``(node namespace, peer namespace, node-side interface)``; the node side holds
    :data:`NODE_ADDRESS`, the peer side :data:`PEER_ADDRESS` with a default route to the
    node (multicast included).  Skips the test where namespaces cannot be made.
    """
    if shutil.which("ip") is None or os.geteuid() != 0:
        pytest.skip("network namespaces need root and iproute2's ip")
    tag = f"{os.getpid() % 10**6}{secrets.token_hex(2)}"  # interface names: <= 15 characters
    node_ns, peer_ns, node_if, peer_if = (f"vb{tag}{s}" for s in ("n", "p", "a", "b"))
    made = []
    try:
        for ns in (node_ns, peer_ns):
            result = _ip("netns", "add", ns)
            if result.returncode != 0:
                pytest.skip(f"cannot create a network namespace: {result.stderr.strip()}")
            made.append(ns)
        steps = [("link", "add", node_if, "type", "veth", "peer", "name", peer_if),
                 ("link", "set", node_if, "netns", node_ns),
                 ("link", "set", peer_if, "netns", peer_ns)]
        for ns, dev, address in ((node_ns, node_if, NODE_ADDRESS),
                                 (peer_ns, peer_if, PEER_ADDRESS)):
            steps += [("-n", ns, "addr", "add", f"{address}/{PREFIX_LENGTH}", "dev", dev),
                      ("-n", ns, "link", "set", "lo", "up"),
                      ("-n", ns, "link", "set", dev, "up")]
        steps.append(("-n", peer_ns, "route", "add", "default", "dev", peer_if))
        for step in steps:
            result = _ip(*step)
            assert result.returncode == 0, (step, result.stderr)
        # every refused datagram gets its ICMP answer (the namespace's rate limit is off)
        sysctl = _ip("netns", "exec", node_ns, sys.executable, "-c",
                     f"open({ICMP_RATELIMIT!r}, 'w').write('0')")
        assert sysctl.returncode == 0, sysctl.stderr
        yield node_ns, peer_ns, node_if
    finally:
        for ns in made:  # deleting a namespace deletes its end of the veth pair, and the pair
            _ip("netns", "del", ns)
        _ip("link", "del", node_if)  # (the pair, if it never left this namespace; else a no-op)


class NamespaceProcess:
    """A process run in a network namespace (``ip netns exec``, which execs it: the pid is
    the process's); its JSON stdout lines are collected by a thread.  Leaving the ``with``
    block stops it (SIGINT, then SIGKILL after 20 s)."""

    def __init__(self, ns: str, args: list[str], env: dict, err: Path):
        self._err = err.open("w")
        self.process = subprocess.Popen(["ip", "netns", "exec", ns, *args], env=env,
                                        stdout=subprocess.PIPE, stderr=self._err, text=True)
        self.lines: list[dict] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.process.stdout:
            if line.startswith("{"):
                self.lines.append(json.loads(line))

    @property
    def last(self) -> dict:
        return self.lines[-1] if self.lines else {}

    def __enter__(self) -> "NamespaceProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def wait_for(self, predicate, what: str) -> dict:
        """The latest status line once ``predicate`` holds of it (fails after :data:`TIMEOUT`
        or if the process ends)."""
        _poll(lambda: self.process.poll() is not None or bool(self.lines)
              and predicate(self.last), bool, what, lambda: self.last)
        if self.process.poll() is not None:
            pytest.fail(f"never {what}: exit {self.process.returncode}, last {self.last}")
        return self.last

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._reader.join(timeout=5)
        self._err.close()


def _poll(read, done, what: str, context=lambda: ""):
    """``read()`` once ``done`` holds of it, polled every :data:`POLL` s; fails after
    :data:`TIMEOUT` s saying ``what`` never happened (and ``context()``)."""
    deadline = time.monotonic() + TIMEOUT
    while True:
        value = read()
        if done(value):
            return value
        if time.monotonic() > deadline:
            pytest.fail(f"never {what}: {value} {context()}")
        time.sleep(POLL)


def _send_datagrams(peer_ns: str, refused: list[int], queued: list[int]) -> dict:
    """Run the datagram sender of :data:`PEER_SCRIPT` in ``peer_ns``; its report."""
    sender = subprocess.run(
        ["ip", "netns", "exec", peer_ns, sys.executable, str(PEER_SCRIPT), "datagrams",
         NODE_ADDRESS, str(PAYLOAD), str(REPEAT), ",".join(map(str, refused)),
         ",".join(map(str, queued))], capture_output=True, text=True, timeout=TIMEOUT)
    assert sender.returncode == 0, sender.stderr
    return json.loads(sender.stdout)


def _received_packets(pid: int, interface: str) -> int:
    """Packets received on ``interface`` of the namespace of ``pid`` (/proc/<pid>/net/dev)."""
    for line in Path(f"/proc/{pid}/net/dev").read_text().splitlines():
        name, _, counters = line.partition(":")
        if name.strip() == interface:
            return int(counters.split()[1])
    raise AssertionError(f"no interface {interface} in the namespace of {pid}")


def _queues(pid: int, inodes: set[int]) -> dict[int, tuple[int, int]]:
    """``{inode: (bytes queued unread, datagrams dropped)}`` of UDP sockets of ``pid``."""
    out = {}
    for line in Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]:
        parts = line.split()
        if int(parts[9]) in inodes:
            out[int(parts[9])] = (int(parts[4].split(":")[1], 16), int(parts[12]))
    return out


def _environment(profile: bool) -> dict:
    """The environment of the nodes: this one (LOCALHOST, the test's domain), with or without
    the loopback profile."""
    env = dict(os.environ)
    if not profile:
        env.pop(PROFILES_VARIABLE, None)
    return env


def _peer(peer_ns: str, err: Path) -> NamespaceProcess:
    """The other host's participant: normal discovery (``SUBNET``) with the node's address
    as a static peer, no profile, publishing ``intruder``."""
    env = dict(_environment(False), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
               ROS_STATIC_PEERS=NODE_ADDRESS)
    return NamespaceProcess(peer_ns, [sys.executable, str(PEER_SCRIPT), "talk"], env, err)


def test_nothing_from_another_network_namespace_reaches_the_nodes(ros_domain, tmp_path):
    """The simulator, the recorder and a listener with the loopback profile in one namespace,
    a host on the other end of a veth pair: datagrams to every port of the simulator and the
    recorder reach no socket they read, and a participant of the other host is never
    discovered (by counts: the packets that arrived, the messages received meanwhile)."""
    env = _environment(True)
    with veth_namespaces() as (node_ns, peer_ns, node_if), contextlib.ExitStack() as stack:
        nodes = {
            "simulator": [sys.executable, "-m", "viscobeam_ros.ros.simulator_node"],
            "recorder": [sys.executable, "-m", "viscobeam_ros.ros.recorder_main",
                         "joint_states", "intruder", "-o", str(tmp_path / "bag")]}
        for name, args in nodes.items():
            nodes[name] = stack.enter_context(
                NamespaceProcess(node_ns, args, env, tmp_path / f"{name}.err"))
        listener = stack.enter_context(NamespaceProcess(
            node_ns, [sys.executable, str(PEER_SCRIPT), "listen"], env,
            tmp_path / "listener.err"))
        seen = listener.wait_for(lambda s: s["joint_states"] >= 10,
                                 "received joint_states on loopback")
        recorder_log = tmp_path / "recorder.err"
        _poll(recorder_log.read_text, lambda text: RECORDER_READY in text,
              "a recorder with subscriptions")
        loopback, outside = set(), {}
        for name, node in nodes.items():
            # once the participant has opened its output channels
            sockets = _poll(lambda pid=node.process.pid: process_sockets(pid)[0],
                            lambda found: sum(not s.loopback for s in found)
                            >= RMW_SEND_SOCKETS,
                            f"the {name}'s send sockets")
            loopback |= {s.port for s in sockets if s.loopback}
            outside[node.process.pid] = [s for s in sockets if not s.loopback]
            # the two send-only sockets of the rmw's UDPv4 transport, as on the host
            assert sorted(s.address for s in outside[node.process.pid]) == \
                ["0.0.0.0", NODE_ADDRESS], (name, [str(s) for s in sockets])

        # 1. RTPS-looking datagrams from the other host to every port of the nodes
        report = _send_datagrams(peer_ns, sorted(loopback),
                                 [s.port for group in outside.values() for s in group])
        # every port of a loopback socket: the kernel answered "port unreachable"
        assert report["refused"] == sorted(loopback) and report["not_refused"] == {}, report

        def all_queued(queues):
            return len(queues) == RMW_SEND_SOCKETS and all(
                size >= REPEAT * PAYLOAD and drops == 0 for size, drops in queues.values())
        # the send-only sockets took theirs and hold them unread (the queue counts each
        # datagram's buffer, at least its payload), none dropped
        queued = {pid: _poll(lambda pid=pid, group=group: _queues(pid, {s.inode for s in group}),
                             all_queued, "the datagrams queued")
                  for pid, group in outside.items()}
        seen = listener.wait_for(
            lambda s, n=seen["joint_states"]: s["joint_states"] >= n + MESSAGES_AFTER,
            "received joint_states after the datagrams")
        # the simulator published 100 more messages; neither node read a datagram
        assert {pid: _queues(pid, set(q)) for pid, q in queued.items()} == queued

        # 2. A ROS participant on the other host, with the node's address as its peer
        pid = nodes["simulator"].process.pid
        before = _received_packets(pid, node_if)
        talker = stack.enter_context(_peer(peer_ns, tmp_path / "talker.err"))
        talker.wait_for(lambda s: "/intruder" in s["topics"], "started publishing")
        _poll(lambda: _received_packets(pid, node_if) - before,
              lambda n: n >= PEER_PACKETS, "the other host's packets")
        listener.wait_for(
            lambda s, n=seen["joint_states"]: s["joint_states"] >= n + MESSAGES_AFTER,
            "received joint_states after the other host's announcements")
        assert listener.last["intruder_publishers"] == 0 and listener.last["intruder"] == 0
        assert "/joint_states" not in talker.last["topics"], talker.last


def test_without_the_profile_a_node_hears_another_network_namespace(ros_domain, tmp_path):
    """Control of the test above: ``LOCALHOST`` alone binds the receiving sockets on all
    interfaces, and a listener hears the other host's publisher."""
    with veth_namespaces() as (node_ns, peer_ns, _), contextlib.ExitStack() as stack:
        listener = stack.enter_context(NamespaceProcess(
            node_ns, [sys.executable, str(PEER_SCRIPT), "listen"], _environment(False),
            tmp_path / "listener.err"))
        stack.enter_context(_peer(peer_ns, tmp_path / "talker.err"))
        status = listener.wait_for(lambda s: s["intruder"] >= 1,
                                   "heard the other host's publisher")
        assert status["intruder_publishers"] == 1
