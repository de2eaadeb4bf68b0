"""ik node: ``end_effector_rate`` (end_effector at a monitoring rate by the joint_states stamps,
every message still checked) and the cached hot-path parameters (changed at run time with
validation; a refused change keeps the old values). Callbacks are called directly."""
from __future__ import annotations

import math

import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from test_faults_common import CLI


class Capture:
    def __init__(self) -> None:
        self.messages = []

    def publish(self, msg) -> None:
        self.messages.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)


@pytest.fixture
def ik(rclpy_context):
    from pantograph_kinematics.ik_node import IkNode

    node = IkNode(cli_args=CLI)
    node.ee_pub = Capture()
    yield node
    node.destroy_node()


def joint_states(node, ticks: int, period_ns: int = 1_000_000, position=(0.05, -0.05)) -> None:
    for k in range(ticks):
        msg = JointState(position=list(position))
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10**9 + k * period_ns, 10**9)
        node._on_joint_states(msg)


def test_end_effector_at_100_hz_by_default_and_on_every_joint_states_at_rate_0(ik):
    assert ik.get_parameter("end_effector_rate").value == 100.0  # the YAML's and the declared default
    joint_states(ik, 100)  # 1 kHz stamps: every 10th
    gaps = {b - a for a, b in zip(ik.ee_pub.messages, ik.ee_pub.messages[1:])}
    assert len(ik.ee_pub.messages) == 10 and gaps == {10_000_000}
    assert ik.set_parameters([Parameter("end_effector_rate", value=0.0)])[0].successful
    ik.ee_pub.messages.clear()
    joint_states(ik, 50)
    assert len(ik.ee_pub.messages) == 50


def test_unusable_joint_states_are_counted_whatever_the_rate(ik):
    assert ik.set_parameters([Parameter("end_effector_rate", value=100.0)])[0].successful
    before = ik.counters["dropped_joint_states"]
    joint_states(ik, 7, position=(math.nan, 0.0))
    assert ik.counters["dropped_joint_states"] == before + 7 and not ik.ee_pub.messages


@pytest.mark.parametrize("name, value", [("end_effector_rate", -1.0), ("max_step_gap", 0.0),
                                         ("max_joint_speed", math.nan), ("preview_period", 0.0)])
def test_a_bad_hot_path_parameter_is_refused_and_the_cached_value_stays(ik, name, value):
    before = ik.get_parameter(name).value
    result = ik.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful and result.reason
    assert ik.get_parameter(name).value == before
    joint_states(ik, 100)  # the node still runs with the old values (100 Hz: every 10th at 1 kHz)
    assert len(ik.ee_pub.messages) == 10


def test_the_preview_is_computed_only_while_someone_subscribes(ik, test_node):
    """reference/preview (20 IK solutions and a 20-point message per reference) is skipped while
    no one subscribes (the MPC controller and a recorder do); a subscriber gets it at once."""
    from geometry_msgs.msg import PointStamped
    from trajectory_msgs.msg import JointTrajectory

    from ros_testing import wait_for

    def reference(k: int) -> None:
        msg = PointStamped()
        msg.point.x, msg.point.y = 0.1524, 0.1524 + 1e-4 * k
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10**9 + k * 5_000_000, 10**9)  # 200 Hz
        ik._on_reference(msg)

    for k in range(5):
        reference(k)
    assert ik.counters["references"] == 5 and ik.counters["previews"] == 0
    received = []
    test_node.create_subscription(JointTrajectory, "reference/preview", received.append, 10)
    wait_for(lambda: ik.preview_pub.get_subscription_count() > 0, 10.0, "the preview subscription to match")
    for k in range(5, 10):
        reference(k)
    assert ik.counters["previews"] == 5
    import rclpy

    wait_for(lambda: len(received) == 5, 10.0, "5 previews", spin=lambda: rclpy.spin_once(test_node, timeout_sec=0.05))
    assert all(len(m.points) == ik.get_parameter("preview_horizon").value for m in received)
