"""node_support.PolledSubscription.

A subscription no executor dispatches, taken by its node at its own pace (the trajectory
generator's watch on joint_states).
"""
from __future__ import annotations

import time
import uuid

import pytest
from sensor_msgs.msg import JointState

from pantograph_common.node_support import (STREAM_QOS, WATCH_QOS, PolledSubscription,
                                                make_executor)
from ros_testing import wait_for


@pytest.fixture
def watcher(rclpy_context):
    import rclpy

    node = rclpy.create_node(f"polled_{uuid.uuid4().hex[:8]}", namespace="/pantograph")
    topic = f"polled_{uuid.uuid4().hex[:8]}"
    polled = PolledSubscription(node, JointState, topic, WATCH_QOS)
    yield node, polled, topic
    polled.destroy()
    node.destroy_node()


def test_it_counts_what_came_since_the_last_take_and_no_executor_takes_it(watcher, test_node):
    node, polled, topic = watcher
    publisher = test_node.create_publisher(JointState, topic, STREAM_QOS)
    wait_for(lambda: polled.get_publisher_count() == 1, 10.0,
             "the polled reader to match the publisher")
    assert polled.take_all() == 0, "nothing was published yet"
    executor = make_executor("events")
    executor.add_node(node)
    executor.add_node(test_node)
    try:
        assert polled not in node.subscriptions
        for _ in range(5):
            publisher.publish(JointState(name=["servo_a", "servo_b"], position=[0.1, 0.2]))
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:  # an executor spinning the node leaves the sample there
            executor.spin_once(timeout_sec=0.05)
        assert polled.take_all() == 1, "depth 1: the newest sample, once"
        assert polled.take_all() == 0, "taken: nothing until the next message"
        publisher.publish(JointState(name=["servo_a", "servo_b"], position=[0.1, 0.2]))
        wait_for(lambda: polled.take_all() == 1, 5.0, "the next message")
    finally:
        executor.remove_node(node)
        executor.remove_node(test_node)
        executor.shutdown()
        test_node.destroy_publisher(publisher)


def test_its_topic_is_resolved_in_the_nodes_namespace(watcher):
    _node, polled, topic = watcher
    assert polled.topic_name == f"/pantograph/{topic}"
