"""The recorder's Fast DDS profile (dynamic reader histories): when it is applied, what it
keeps of the user's profile, and that Fast DDS itself loads it (a process of its own, since
Fast DDS reads its profiles once per process)."""

import os
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from viscobeam_ros.ros import dds_memory as dm

ROOT = Path(__file__).resolve().parents[2]
LOOPBACK = ROOT / "config" / "fastdds_loopback.xml"
#: Longest wait of the backlog probe below for discovery and acknowledgements, s.
PROBE_TIMEOUT = 60.0


def _find(root: ET.Element, path: str) -> list[ET.Element]:
    """Elements at a slash-separated path of local names (any namespace)."""
    nodes = [root]
    for name in path.split("/"):
        nodes = [c for n in nodes for c in n if c.tag.rsplit("}", 1)[-1] == name]
    return nodes


def _choose(tmp_path, **environ) -> dm.ProfileChoice:
    return dm.dynamic_history_environment(environ, cwd=tmp_path, directory=str(tmp_path))


def _endpoint(root: ET.Element, tag: str) -> ET.Element:
    (element,) = [e for e in _find(root, f"profiles/{tag}")
                  if e.get("is_default_profile") == "true"]
    return element


def test_without_a_user_profile_the_recorder_profile_sets_rmw_fastrtps_choices(tmp_path):
    choice = _choose(tmp_path)
    assert choice.updates == {dm.PROFILES_ENV: str(choice.path), dm.USE_XML_ENV: "1"}
    root = ET.parse(choice.path).getroot()
    reader, writer = _endpoint(root, "data_reader"), _endpoint(root, "data_writer")
    assert _find(reader, "historyMemoryPolicy")[0].text == "DYNAMIC"
    # what rmw_fastrtps sets when it is not told to take endpoints from XML
    assert _find(writer, "historyMemoryPolicy")[0].text == "PREALLOCATED_WITH_REALLOC"
    assert _find(writer, "qos/publishMode/kind")[0].text == "SYNCHRONOUS"
    for endpoint in (reader, writer):
        assert _find(endpoint, "qos/data_sharing/kind")[0].text == "OFF"
    (participant,) = _find(root, "profiles/participant")
    for side in ("reader", "writer"):
        (policy,) = _find(participant, f"rtps/builtin/{side}HistoryMemoryPolicy")
        assert policy.text == "PREALLOCATED_WITH_REALLOC"
    assert root.tag == f"{{{dm.NAMESPACE}}}dds"
    assert choice.path.read_text().count("ns0:") == 0  # the default namespace, unprefixed


def test_the_publication_mode_variable_is_carried_into_the_profile(tmp_path):
    choice = _choose(tmp_path, RMW_FASTRTPS_PUBLICATION_MODE="ASYNCHRONOUS")
    writer = _endpoint(ET.parse(choice.path).getroot(), "data_writer")
    assert _find(writer, "qos/publishMode/kind")[0].text == "ASYNCHRONOUS"


def _texts(root: ET.Element) -> list[tuple]:
    return [(e.tag, (e.text or "").strip(), tuple(sorted(e.attrib.items()))) for e in root.iter()]


def test_the_users_transport_profile_is_kept_and_extended(tmp_path):
    choice = _choose(tmp_path, FASTRTPS_DEFAULT_PROFILES_FILE=str(LOOPBACK))
    assert str(LOOPBACK) in choice.reason
    merged = ET.parse(choice.path).getroot()
    original = ET.parse(LOOPBACK).getroot()
    # every element of the user's file is still there, with its text
    assert set(_texts(original)) <= set(_texts(merged))
    (participant,) = _find(merged, "profiles/participant")
    assert participant.get("profile_name") == "viscobeam_loopback"  # no second default
    assert _find(participant, "rtps/builtin/readerHistoryMemoryPolicy")
    assert _find(participant, "rtps/builtin/metatrafficUnicastLocatorList")


def test_a_profile_in_the_working_directory_counts_as_the_users(tmp_path):
    (tmp_path / dm.WORKING_DIRECTORY_PROFILES).write_text(LOOPBACK.read_text())
    choice = _choose(tmp_path)
    assert dm.WORKING_DIRECTORY_PROFILES in choice.reason
    assert _find(ET.parse(choice.path).getroot(), "profiles/transport_descriptors")


def test_an_unwritable_directory_applies_nothing(tmp_path):
    choice = dm.dynamic_history_environment({}, cwd=tmp_path,
                                            directory=str(tmp_path / "missing"))
    assert choice.updates == {} and "could not be written" in choice.reason


def test_a_users_builtin_memory_setting_is_not_overwritten(tmp_path):
    own = tmp_path / "own.xml"
    own.write_text(textwrap.dedent("""\
        <dds><profiles><participant profile_name="p" is_default_profile="true"><rtps>
        <builtin><readerHistoryMemoryPolicy>DYNAMIC</readerHistoryMemoryPolicy></builtin>
        </rtps></participant></profiles></dds>"""))
    root = ET.parse(_choose(tmp_path, FASTRTPS_DEFAULT_PROFILES_FILE=str(own)).path).getroot()
    (policy,) = _find(root, "profiles/participant/rtps/builtin/readerHistoryMemoryPolicy")
    assert policy.text == "DYNAMIC"


@pytest.mark.parametrize("environ, contents, expected", [
    ({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, None, "RMW_IMPLEMENTATION"),
    ({dm.USE_XML_ENV: "0"}, None, dm.USE_XML_ENV),
    ({}, "<dds><profiles><data_writer profile_name='w'/></profiles></dds>", "data_writer"),
    ({}, "<profiles><subscriber profile_name='s'/></profiles>", "subscriber"),
    ({}, "<dds><profiles>", "does not parse"),
    ({}, b"\xff\xfe<dds/>", "does not parse"),
    ({dm.PROFILES_ENV: "/nonexistent/profile.xml"}, None, "names no readable file"),
])
def test_nothing_is_applied_where_it_could_change_a_users_setting(tmp_path, environ,
                                                                  contents, expected):
    if contents is not None:
        own = tmp_path / "own.xml"
        if isinstance(contents, bytes):
            own.write_bytes(contents)
        else:
            own.write_text(contents)
        environ = {**environ, dm.PROFILES_ENV: str(own)}
    choice = _choose(tmp_path, **environ)
    assert choice.updates == {} and choice.path is None
    assert expected in choice.reason and "preallocated" in choice.reason
    assert list(tmp_path.glob(f"{dm.FILE_PREFIX}*")) == []


#: A process of its own: a keep-all reader gets ``argv[1]`` messages of ~16 kB queued (not
#: taken), the writer is destroyed (its history freed), then everything is taken; prints the
#: bytes the resident set shrank by from before the take to after (glibc ``malloc_trim``
#: after each, as the recorder does) and each message's serialised size.
BACKLOG_PROBE = textwrap.dedent("""\
    import ctypes, sys, time
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    def rss():
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * 4096
    count, timeout = int(sys.argv[1]), float(sys.argv[2])
    trim = ctypes.CDLL("libc.so.6").malloc_trim
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("dds_memory_probe", context=ctx)
    taken = []
    qos = QoSProfile(depth=1, history=HistoryPolicy.KEEP_ALL,
                     reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(JointState, "probe", lambda m: taken.append(1), qos)
    pub = node.create_publisher(JointState, "probe", qos)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    deadline = time.monotonic() + timeout
    while not pub.get_subscription_count() and time.monotonic() < deadline:
        time.sleep(0.01)
    msg = JointState(name=["j"] * 2000)
    for _ in range(count):
        pub.publish(msg)
    acked = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=timeout))
    node.destroy_publisher(pub)
    trim(0)
    before = rss()
    while len(taken) < count and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    trim(0)
    print(acked, len(taken), before - rss(), len(serialize_message(msg)))
    """)
#: Messages of the backlog (~32 MB of payload, well inside Fast DDS's 5000-sample limit).
BACKLOG = 2000


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("dynamic", [True, False])
def test_a_taken_backlog_is_freed_with_the_profile_and_kept_without(tmp_path, ros_domain,
                                                                    dynamic):
    """The profile takes effect (Fast DDS loads it: no XML error) and does what it is for:
    the reader history's memory goes back to the system once the messages are taken.
    Without it rmw_fastrtps's preallocated pool keeps the backlog's high-water mark, which
    is what makes this a check of the profile and not of the allocator (measured: 38.5 MB
    freed against -0.1 MB)."""
    env = dict(os.environ)
    if dynamic:
        choice = dm.dynamic_history_environment(
            {dm.PROFILES_ENV: str(LOOPBACK)}, cwd=tmp_path, directory=str(tmp_path))
        env.update(choice.updates)
    done = subprocess.run([sys.executable, "-c", BACKLOG_PROBE, str(BACKLOG),
                           str(PROBE_TIMEOUT)], env=env, capture_output=True, text=True,
                          timeout=2 * PROBE_TIMEOUT + 60)
    output = done.stdout + done.stderr
    assert done.returncode == 0 and "XMLPARSER" not in output, output
    acked, taken, freed, size = done.stdout.split()
    assert acked == "True" and int(taken) == BACKLOG, output
    payload = BACKLOG * int(size)
    if dynamic:
        assert int(freed) > payload / 2, output
    else:
        assert int(freed) < payload / 4, output
