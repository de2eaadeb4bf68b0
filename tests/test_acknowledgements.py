"""bringup.wait_for_acknowledgements.

At the stop, the stack's writers wait for their reliable readers (the recorder process) to
acknowledge what they sent, and the topics whose readers had not by then are named (bringup and the
main job say so: the bag may lack their last messages).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import uuid

import pytest
from std_msgs.msg import Float64

from pantograph_control.bringup import report_unacknowledged, wait_for_acknowledgements
from pantograph_common.node_support import STREAM_QOS
from ros_testing import wait_for

READER = """
import rclpy, sys
from std_msgs.msg import Float64
from pantograph_common.node_support import STREAM_QOS, make_executor
rclpy.init()
node = rclpy.create_node("ack_reader_" + sys.argv[2])
node.create_subscription(Float64, sys.argv[1], lambda msg: None, STREAM_QOS)
executor = make_executor("events")
executor.add_node(node)
while rclpy.ok():
    executor.spin_once(timeout_sec=0.05)
"""


@pytest.fixture
def reader_process():
    topic = f"/pantograph/ack_{uuid.uuid4().hex[:8]}"
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(READER), topic,
                             uuid.uuid4().hex[:8]])
    yield topic, proc
    # a clean exit: a killed participant can leave Fast DDS's shared memory half-made
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGCONT)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def test_a_reader_that_stops_acknowledging_is_named_and_one_that_keeps_up_is_not(
        test_node, reader_process, capsys):
    topic, proc = reader_process
    publisher = test_node.create_publisher(Float64, topic, STREAM_QOS)
    try:
        wait_for(lambda: publisher.get_subscription_count() == 1, 30.0,
                 "the reader process to subscribe")
        for k in range(5):
            publisher.publish(Float64(data=float(k)))
        assert topic not in wait_for_acknowledgements([test_node], timeout=10.0)
        os.kill(proc.pid, signal.SIGSTOP)  # a recorder stopped by a busy machine, or hung
        for k in range(5):
            publisher.publish(Float64(data=float(k)))
        missing = report_unacknowledged("bringup", [test_node], timeout=0.5)
        assert topic in missing
        err = capsys.readouterr().err
        assert "bringup: WARN: the recorder had not acknowledged" in err and topic in err
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)  # before the writer goes: it has a reader to tell
        test_node.destroy_publisher(publisher)


def test_nothing_is_said_when_every_reader_acknowledged(capsys):
    assert report_unacknowledged("bringup", []) == []
    assert capsys.readouterr().err == ""
