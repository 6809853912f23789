"""Processes the network-namespace test of test/e2e/test_dds_loopback.py runs in its namespaces.

``python netns_peer.py listen``: an rclpy node (configured by the environment, as every process
of the project is) that subscribes to ``joint_states`` and ``intruder`` and prints a JSON line
whenever what it saw changes: messages received per topic (``joint_states`` in steps of ten),
the topics it has discovered and the number of ``intruder`` publishers it has discovered.

``python netns_peer.py talk``: an rclpy node that publishes ``intruder`` messages and prints a
JSON line whenever the set of topics it has discovered changes.

``python netns_peer.py datagrams ADDRESS PAYLOAD REPEAT REFUSED QUEUED``: sends RTPS-looking
datagrams of PAYLOAD bytes to ADDRESS: one to each port of the comma-separated REFUSED, from a
connected socket, waiting for the ICMP port-unreachable answer; REPEAT to each port of QUEUED.
Prints one JSON line: the ports that refused, those of REFUSED that did not (with what
happened instead: a timeout, a datagram back, another error), and the datagrams sent.

docs/simulator.md, "Domains".
"""

import json
import socket
import sys

#: RTPS message header: protocol, version 2.3, vendor id of eProsima, a GUID prefix no
#: participant of the test has (12 bytes).
RTPS_HEADER = b"RTPS" + bytes((2, 3, 0x01, 0x0F)) + bytes.fromhex("0f0e0d0c0b0a090807060504")
#: A DATA submessage (id 0x15, flags: little endian, data present, up to the datagram's end)
#: from the SPDP participant writer (entity id 0x000100c2), sequence number 1, with an empty
#: parameter list (PL_CDR_LE encapsulation, PID_SENTINEL).
DATA_SUBMESSAGE = (bytes((0x15, 0x05)) + bytes(4) + (16).to_bytes(2, "little") + bytes(4)
                   + bytes.fromhex("000100c2") + bytes(4) + (1).to_bytes(4, "little")
                   + bytes.fromhex("00030000") + bytes.fromhex("01000000"))
#: Longest wait for one ICMP answer (a guard against a hang; an answer comes in microseconds), s.
ANSWER_TIMEOUT = 20.0
#: Publication period of ``talk`` and the status period of ``listen``, s.
PERIOD = 0.05


def rtps_datagram(payload: int) -> bytes:
    """An RTPS-looking datagram of ``payload`` bytes (header, DATA submessage, padding)."""
    head = RTPS_HEADER + DATA_SUBMESSAGE
    return head + bytes(max(0, payload - len(head)))


def send_datagrams(address: str, payload: int, repeat: int, refused: list[int],
                   queued: list[int]) -> dict:
    """Send the datagrams (see the module docstring) and say what came back."""
    data = rtps_datagram(payload)
    report = {"refused": [], "not_refused": {}, "sent": 0}
    for port in refused:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.settimeout(ANSWER_TIMEOUT)
            sock.connect((address, port))
            sock.send(data)
            report["sent"] += 1
            try:
                sock.recv(len(data))
                report["not_refused"][port] = "a datagram came back"
            except ConnectionRefusedError:
                report["refused"].append(port)
            except OSError as exc:
                report["not_refused"][port] = str(exc)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for port in queued:
            for _ in range(repeat):
                sock.sendto(data, (address, port))
                report["sent"] += 1
    return report


def _spin(role: str) -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    rclpy.init()
    node = rclpy.create_node(f"netns_{role}")
    counts = {"joint_states": 0, "intruder": 0}
    if role == "listen":
        def counter(topic):
            def count(_msg):
                counts[topic] += 1
            return count
        for topic, kind in (("joint_states", JointState), ("intruder", String)):
            node.create_subscription(kind, topic, counter(topic), 10)
    else:
        publisher = node.create_publisher(String, "intruder", 10)
        node.create_timer(PERIOD, lambda: publisher.publish(String(data="from another host")))
    last = None
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=PERIOD)
            topics = sorted(name for name, _ in node.get_topic_names_and_types())
            # joint_states in steps of ten: a line per ten messages, not per message
            status = {"joint_states": counts["joint_states"] // 10 * 10,
                      "intruder": counts["intruder"], "topics": topics,
                      "intruder_publishers": node.count_publishers("/intruder")}
            if status != last:
                print(json.dumps(status), flush=True)
                last = status
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str]) -> int:
    if argv[:1] == ["datagrams"] and len(argv) == 6:
        address, payload, repeat = argv[1], int(argv[2]), int(argv[3])
        ports = [[int(p) for p in arg.split(",") if p] for arg in argv[4:6]]
        print(json.dumps(send_datagrams(address, payload, repeat, *ports)), flush=True)
        return 0
    if argv in (["listen"], ["talk"]):
        _spin(argv[0])
        return 0
    print("usage: netns_peer.py listen | talk | datagrams ADDRESS PAYLOAD REPEAT REFUSED QUEUED",
          file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
