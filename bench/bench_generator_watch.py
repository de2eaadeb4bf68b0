#!/usr/bin/env python3
"""CPU cost of the trajectory generator's joint_states watch (issue 18).

One more raw subscription that only counts, on an EventsExecutor that already takes joint_states at
1 kHz (as in the one-process stack). CPU time of the spinning thread (time.thread_time) over 5 s
without and with it, per message. Run: .venv/bin/python bench/bench_generator_watch.py (its own
ROS_DOMAIN_ID, 71, LOCALHOST).
"""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "71")
import time
import threading
import rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
from pantograph_common.node_support import CONTROL_QOS, STREAM_QOS
from pantograph_common.loop_codec import JointStateWriter

rclpy.init()
pub_node = rclpy.create_node("cost_pub")
pub = pub_node.create_publisher(JointState, "/pantograph/joint_states", STREAM_QOS)
writer = JointStateWriter(["servo_a", "servo_b"])


def publisher():
    ex = EventsExecutor()
    ex.add_node(pub_node)
    t = time.monotonic()
    k = 0
    while time.monotonic() - t < 14:
        pub.publish(writer.pack(k, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
        k += 1
        time.sleep(0.001)


th = threading.Thread(target=publisher, daemon=True)
count = [0]
sub_node = rclpy.create_node("cost_sub")
ex = EventsExecutor()
ex.add_node(sub_node)
sub_node.create_subscription(
    JointState, "/pantograph/joint_states", lambda m: None, CONTROL_QOS, raw=True
)
th.start()
time.sleep(2)


def measure(seconds):
    c0 = count[0]
    t0 = time.thread_time()
    w = time.monotonic()
    while time.monotonic() - w < seconds:
        ex.spin_once(timeout_sec=0.01)
    return (time.thread_time() - t0), count[0] - c0


base, _ = measure(5)


def cb(msg):
    count[0] += 1


sub_node.create_subscription(JointState, "/pantograph/joint_states", cb, CONTROL_QOS, raw=True)
time.sleep(0.5)
with_sub, n = measure(5)
print(
    f"spinning thread CPU over 5 s: with one raw subscription already {base:.3f} s, with "
    f"{with_sub:.3f} s, {n} messages: {(with_sub - base) / max(n,1) * 1e6:.1f} us per message"
)
