"""The recorder node as a process.

Lossless at 1 kHz, finalised on SIGINT and SIGTERM, MCAP and sqlite3, bags readable by rosbags and
(MCAP) by the ``mcap`` library, with the type hashes rosidl generated (DESIGN sections 4 and 7;
issue 7).
"""
from __future__ import annotations

import json
import pathlib
import signal
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from ament_index_python.packages import get_package_share_directory
from nav_msgs.msg import Path
from pantograph_msgs.msg import ControllerState, StateEstimate, VoltageCommand
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from pantograph_common.node_support import STREAM_QOS
from ros_testing import executable, wait_for

RECORDER = str(executable("pantograph_control", "recorder"))
#: The stack's stream publishers' QoS: a second of history at 1 kHz, which is what a reliable
#: writer repairs a starved subscriber's gap from (a depth-10 publisher lost samples here).
LOOP = STREAM_QOS
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: topic -> (rclpy class, full type name, message factory for index i)
STREAMS = {
    "/pantograph/joint_states": (JointState, "sensor_msgs/msg/JointState",
                                 lambda i: JointState(name=["servo_a", "servo_b"],
                                                      position=[float(i), -float(i)],
                                                      velocity=[0.0, 0.0], effort=[0.5, -0.5])),
    "/pantograph/cmd_voltage": (VoltageCommand, "pantograph_msgs/msg/VoltageCommand",
                                lambda i: VoltageCommand(voltage=[0.001 * i, 1.0])),
    "/pantograph/state_estimate": (StateEstimate, "pantograph_msgs/msg/StateEstimate",
                                   lambda i: StateEstimate(position=[float(i), 0.0],
                                                           observer="kalman")),
    "/pantograph/controller/state": (ControllerState, "pantograph_msgs/msg/ControllerState",
                                     lambda i: ControllerState(controller="pv", mode="running",
                                                               solve_time=1e-5 * i)),
}


def installed_hash(msgtype: str) -> str:
    """Return the RIHS01 hash rosidl generated for ``msgtype`` (share/<pkg>/msg/<Type>.json)."""
    package, _, name = msgtype.split("/")
    path = pathlib.Path(get_package_share_directory(package)) / "msg" / f"{name}.json"
    hashes = json.loads(path.read_text())["type_hashes"]
    return next(h["hash_string"] for h in hashes if h["type_name"] == msgtype)


def make_publishers(node):
    pubs = {topic: node.create_publisher(cls, topic, LOOP) for topic, (cls, _,
                                                                       _) in STREAMS.items()}
    path_pub = node.create_publisher(Path, "/pantograph/path", LATCHED)
    return pubs, path_pub


def wait_matched(node, publishers, timeout: float = 60.0) -> None:
    """Until the recorder's subscriptions match ``publishers`` on both sides.

    The publishers see the subscription, and the recorder's /diagnostics report each topic's
    publisher matched (only then is the first message certain to reach it).
    """
    wait_for(lambda: all(p.get_subscription_count() >= 1 for p in publishers), timeout,
             "the recorder to subscribe to every published topic")
    seen: dict[str, str] = {}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == "recorder":
                seen.update({kv.key: kv.value for kv in status.values})

    sub = node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    try:
        wait_for(lambda: all(int(seen.get(f"publishers {p.topic_name}", "0")) >= 1
                             for p in publishers),
                 timeout, "the recorder's diagnostics to report every publisher matched",
                 spin=lambda: rclpy.spin_once(node, timeout_sec=0.05))
    finally:
        node.destroy_subscription(sub)


def publish_paced(pubs: dict, n: int, rate: float = 1000.0) -> None:
    """N messages on every topic at ``rate`` (the control rate), then wait until all are acked."""
    period = 1.0 / rate
    start = time.perf_counter()
    for i in range(n):
        for topic, pub in pubs.items():
            pub.publish(STREAMS[topic][2](i))
        delay = start + (i + 1) * period - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    for pub in pubs.values():
        assert pub.wait_for_all_acked(Duration(seconds=10.0)), "recorder did not acknowledge"


def stop(process, sig: int) -> int:
    process.popen.send_signal(sig)
    code = process.popen.wait(timeout=60)
    return code


def rosbags_counts(bag: pathlib.Path) -> tuple[dict, dict, dict]:
    from rosbags.rosbag2 import Reader

    counts, types, hashes = {}, {}, {}
    with Reader(bag) as reader:
        for conn in reader.connections:
            if conn.topic == "/diagnostics":  # the recorder's own status, recorded as well
                continue
            counts[conn.topic] = conn.msgcount
            types[conn.topic] = conn.msgtype
            hashes[conn.topic] = conn.digest
        read = {}
        for conn, _t, _raw in reader.messages():
            if conn.topic != "/diagnostics":
                read[conn.topic] = read.get(conn.topic, 0) + 1
    assert read == {t: c for t, c in counts.items() if c}, "index counts differ from the messages"
    return counts, types, hashes


def check_bag(bag: pathlib.Path, n: int, storage: str, log: str = "", extra: dict
              | None = None) -> None:
    counts, types, hashes = rosbags_counts(bag)
    expected = {topic: n for topic in STREAMS}
    expected["/pantograph/path"] = 1
    expected.update(extra or {})
    assert counts == expected, log
    for topic, msgtype in types.items():
        if topic in STREAMS or topic == "/pantograph/path":
            assert msgtype == (STREAMS[topic][1] if topic in STREAMS else "nav_msgs/msg/Path")
        assert hashes[topic] == installed_hash(msgtype), topic
    from ruamel.yaml import YAML  # rosbags' own YAML library

    meta = YAML(typ="safe").load((bag
                                  / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == storage
    assert meta["message_count"] == sum(e["message_count"]
                                        for e in meta["topics_with_message_count"])
    for entry in meta["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        if topic["name"] == "/diagnostics":
            continue
        assert entry["message_count"] == expected[topic["name"]]
        assert topic["type_description_hash"] == installed_hash(topic["type"])
        offered = topic["offered_qos_profiles"]
        assert offered and offered[0]["reliability"] == "reliable"
        latched = topic["name"] == "/pantograph/path"
        assert offered[0]["durability"] == ("transient_local" if latched else "volatile")

    # the joint_states content and order survive: position[0] = 0, 1, ..., n - 1
    from pantograph_control.bag import read_bag

    data = read_bag(bag, topics=["/pantograph/joint_states", "/pantograph/path"])
    assert data["/pantograph/joint_states"]["position"][:, 0].tolist() == [float(i)
                                                                           for i in range(n)]
    assert data["/pantograph/path"].fields["header.frame_id"].tolist() == ["map"]


def check_with_mcap_library(bag: pathlib.Path, n: int, extra: dict | None = None) -> None:
    from mcap.reader import make_reader

    files = list(bag.glob("*.mcap"))
    assert len(files) == 1
    counts, schemas = {}, {}
    with open(files[0], "rb") as f:
        reader = make_reader(f)
        for schema, channel, _message in reader.iter_messages():
            if channel.topic == "/diagnostics":
                continue
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding,
                                      "offered_qos_profiles" in channel.metadata)
    assert counts == {**{t: n for t in STREAMS}, "/pantograph/path": 1, **(extra or {})}
    for topic, (cls, msgtype, _) in STREAMS.items():
        assert schemas[topic] == (msgtype, "ros2msg", "cdr", True)


def start_recorder(start_process, bag: pathlib.Path, *params: str):
    args = [RECORDER, "--ros-args", "-p", f"path:={bag}"]
    for p in params:
        args += ["-p", p]
    return start_process(*args)


@pytest.mark.parametrize("storage,sig", [("mcap", signal.SIGINT), ("sqlite3", signal.SIGTERM)],
                         ids=["mcap-sigint", "sqlite3-sigterm"])
def test_recorded_counts_equal_published(test_node, start_process, tmp_path, storage, sig):
    bag = tmp_path / "bag"
    pubs, path_pub = make_publishers(test_node)
    path_pub.publish(Path(header=_header("map")))
    process = start_recorder(start_process, bag, f"storage:={storage}")
    # a second recorder on the same (now existing) bag path refuses to start: exit code 1
    duplicate = None
    if storage == "mcap":
        wait_for(bag.exists, 60, "the recorder to create the bag")
        duplicate = start_recorder(start_process, bag)
    wait_matched(test_node, [*pubs.values(), path_pub])
    if duplicate is not None:
        assert duplicate.popen.wait(timeout=60) == 1
        assert "exists already" in duplicate.output()
    n = 1000 if storage == "mcap" else 300
    publish_paced(pubs, n)
    assert process.popen.poll() is None, process.output()
    assert stop(process, sig) == 0, process.output()
    assert "closed" in process.output()
    check_bag(bag, n, storage, process.output())
    if storage == "mcap":
        check_with_mcap_library(bag, n)
    else:
        assert list(bag.glob("*.db3")), "sqlite3 storage writes a .db3 file"


def test_a_recorder_process_stopped_for_0_3_s_loses_nothing(test_node, start_process, tmp_path):
    """A machine that starves the recorder stops its whole process.

    Middleware threads included (SIGSTOP here): the stack's publishers keep 1 s of history
    (STREAM_QOS), so 0.3 s at 1 kHz is repaired after SIGCONT and every message is in the bag (with
    LOOP_QOS's depth 100 as the publishers' history, 80-100 of 1000 per topic were lost:
    bench_recorder.py --stall).
    """
    import os
    import threading

    bag = tmp_path / "bag"
    pubs, path_pub = make_publishers(test_node)
    path_pub.publish(Path(header=_header("map")))
    process = start_recorder(start_process, bag)
    wait_matched(test_node, [*pubs.values(), path_pub])
    pid = process.popen.pid
    stopped = threading.Event()

    def stall() -> None:
        os.kill(pid, signal.SIGSTOP)
        stopped.set()
        time.sleep(0.3)
        os.kill(pid, signal.SIGCONT)

    timer = threading.Timer(0.2, stall)
    timer.start()
    try:
        publish_paced(pubs, 1000)
    finally:
        timer.join()
        os.kill(pid, signal.SIGCONT)
    assert stopped.is_set()
    assert stop(process, signal.SIGINT) == 0, process.output()
    check_bag(bag, 1000, "mcap", process.output())


def test_sigterm_finalises_mcap_and_a_late_topic_is_discovered(test_node, start_process, tmp_path):
    """SIGTERM finalises the bag like SIGINT.

    A topic outside the stack's table (type unknown in advance) is subscribed once its publisher
    appears in the graph.
    """
    from pantograph_control.bag import STACK_TOPICS, read_bag

    bag = tmp_path / "bag"
    pubs, path_pub = make_publishers(test_node)
    path_pub.publish(Path(header=_header("map")))
    topics = ", ".join(f"'{t}'" for t in [*STACK_TOPICS, "extra"])
    process = start_recorder(start_process, bag, f"topics:=[{topics}]", "discovery_period:=0.1")
    wait_matched(test_node, [*pubs.values(), path_pub])
    late = test_node.create_publisher(String, "/pantograph/extra", LOOP)
    wait_matched(test_node, [late])
    for i in range(50):
        late.publish(String(data=f"m{i}"))
    publish_paced(pubs, 200)
    assert late.wait_for_all_acked(Duration(seconds=10.0))
    assert stop(process, signal.SIGTERM) == 0, process.output()
    extra = {"/pantograph/extra": 50}
    check_bag(bag, 200, "mcap", process.output(), extra)
    check_with_mcap_library(bag, 200, extra)
    _, types, hashes = rosbags_counts(bag)
    assert types["/pantograph/extra"] == "std_msgs/msg/String"
    assert hashes["/pantograph/extra"] == installed_hash("std_msgs/msg/String")
    data = read_bag(bag, topics=["/pantograph/extra"])
    assert data["/pantograph/extra"]["data"].tolist() == [f"m{i}" for i in range(50)]


def _header(frame_id: str):
    from std_msgs.msg import Header

    return Header(frame_id=frame_id)
