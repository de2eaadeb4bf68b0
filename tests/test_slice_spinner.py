"""node_support.SliceSpinner.

Every event of a slice in one executor call, and the slice ends on time even when the executor's
queue never empties (lockstep, or real time beyond the CPU), where the EventsExecutor's own timeout
does not end it.
"""
from __future__ import annotations

import time
import uuid

import pytest
from std_msgs.msg import Float64

from pantograph_common.node_support import CONTROL_QOS, SliceSpinner, make_executor


@pytest.fixture
def ping_pong(rclpy_context):
    """Two nodes that answer each other's message at once: the queue is never empty."""
    import rclpy

    topic = f"ping_{uuid.uuid4().hex[:8]}"
    a = rclpy.create_node(f"ping_a_{uuid.uuid4().hex[:8]}")
    b = rclpy.create_node(f"ping_b_{uuid.uuid4().hex[:8]}")
    ping = a.create_publisher(Float64, topic + "_ab", CONTROL_QOS)
    pong = b.create_publisher(Float64, topic + "_ba", CONTROL_QOS)
    count = {"a": 0, "b": 0}

    def on_a(msg: Float64) -> None:
        count["a"] += 1
        ping.publish(msg)

    def on_b(msg: Float64) -> None:
        count["b"] += 1
        pong.publish(msg)

    a.create_subscription(Float64, topic + "_ba", on_a, CONTROL_QOS)
    b.create_subscription(Float64, topic + "_ab", on_b, CONTROL_QOS)
    yield a, b, ping, count
    a.destroy_node()
    b.destroy_node()


@pytest.mark.parametrize("kind", ["events", "single_threaded"])
def test_a_slice_ends_on_time_while_events_keep_coming(ping_pong, kind):
    a, b, ping, count = ping_pong
    executor = make_executor(kind)
    executor.add_node(a)
    executor.add_node(b)
    spinner = SliceSpinner(executor, a, 0.05)
    try:
        deadline = time.monotonic() + 10.0
        while a.count_subscribers(ping.topic_name) < 1 or b.count_publishers(ping.topic_name) < 1:
            assert time.monotonic() < deadline, "the ping-pong did not connect"
            spinner.spin()
        ping.publish(Float64(data=1.0))
        slices = []
        for _ in range(5):
            started = time.monotonic()
            spinner.spin()
            slices.append(time.monotonic() - started)
        assert count["a"] > 50 and count["b"] > 50, f"the events did not run: {count}"
        assert max(
            slices) < 1.0, f"a slice of 0.05 s ran {max(slices):.2f} s while the queue stayed busy"
    finally:
        spinner.destroy()
        executor.remove_node(a)
        executor.remove_node(b)
        executor.shutdown()


def test_an_idle_slice_ends_after_its_period(ping_pong):
    a, b, _ping, _count = ping_pong
    executor = make_executor("events")
    executor.add_node(a)
    spinner = SliceSpinner(executor, a, 0.05)
    try:
        started = time.monotonic()
        for _ in range(4):
            spinner.spin()
        assert time.monotonic() - started < 2.0
    finally:
        spinner.destroy()
        executor.remove_node(a)
        executor.shutdown()
