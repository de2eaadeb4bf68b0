"""The ik node's ``end_effector_rate`` and its cached hot-path parameters.

``end_effector_rate``: end_effector at a monitoring rate by the joint_states stamps, every message
still checked. The cached hot-path parameters: changed at run time with validation; a refused
change keeps the old values. Callbacks are called directly.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from test_faults_common import CLI

from pantograph_common.monitor_codec import decode_point_stamped


class Capture:
    def __init__(self) -> None:
        self.messages = []

    def publish(self, raw: bytes) -> None:  # end_effector's CDR bytes (monitor_codec)
        self.messages.append(decode_point_stamped(raw).stamp_ns)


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
    # the YAML's and the declared default
    assert ik.get_parameter("end_effector_rate").value == 100.0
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
    """Skip reference/preview while no one subscribes; a subscriber gets it at once.

    The preview is 20 IK solutions and a 20-point message per reference (the MPC controller and a
    recorder subscribe).
    """
    from geometry_msgs.msg import PointStamped
    from trajectory_msgs.msg import JointTrajectory

    from ros_testing import wait_for

    def reference(k: int) -> None:
        msg = PointStamped()
        msg.point.x, msg.point.y = 0.1524, 0.1524 + 1e-4 * k
        # 200 Hz
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10**9 + k * 5_000_000, 10**9)
        ik._on_reference(msg)

    for k in range(5):
        reference(k)
    assert ik.counters["references"] == 5 and ik.counters["previews"] == 0
    received = []
    test_node.create_subscription(JointTrajectory, "reference/preview", received.append, 10)
    wait_for(lambda: ik.preview_pub.get_subscription_count() > 0, 10.0,
             "the preview subscription to match")
    for k in range(5, 10):
        reference(k)
    assert ik.counters["previews"] == 5
    import rclpy

    wait_for(lambda: len(received) == 5, 10.0, "5 previews",
             spin=lambda: rclpy.spin_once(test_node, timeout_sec=0.05))
    assert all(len(m.points) == ik.get_parameter("preview_horizon").value for m in received)


class PreviewCapture:
    """Stands in for reference/preview's publisher: one subscriber, the CDR bytes kept."""

    def __init__(self) -> None:
        self.messages: list[bytes] = []

    def get_subscription_count(self) -> int:
        return 1

    def publish(self, raw: bytes) -> None:
        self.messages.append(raw)


def test_the_preview_follows_the_path_only_while_the_reference_stream_is_on_it(ik):
    """Preview the hold, not the path, of a path whose start came late.

    The generator republishes such a path with its true start right after; it is stamped ahead of
    the reference stream meanwhile: previewing it showed the MPC a reference up
    to the lateness ahead (+/-10 V at a path's start in real time on a starved machine). Off the
    path, the preview holds the reference; on it, it previews the path.
    """
    from geometry_msgs.msg import PointStamped, PoseStamped
    from nav_msgs.msg import Path

    from pantograph_kinematics import paths
    from pantograph_common.loop_codec import decode_joint_trajectory

    ik.preview_pub = PreviewCapture()
    trajectory = paths.circle(revolutions=1.0, sample_period=0.005)
    t0 = 10.0
    path = Path()
    for t, (x, y) in zip(trajectory.t, trajectory.xy):
        pose = PoseStamped()
        pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(round((t0 + t) * 1e9), 10**9)
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        path.poses.append(pose)
    ik._on_path(path)

    def preview_at(t: float, late: float) -> tuple:
        """Return the preview answering the reference stamped t0 + t.

        Of a stream ``late`` s behind the path.
        """
        msg = PointStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(round((t0 + t) * 1e9), 10**9)
        msg.point.x, msg.point.y = (float(v) for v in trajectory.position_xy(max(t - late, 0.0)))
        before = len(ik.preview_pub.messages)
        ik._on_reference(msg)
        assert len(ik.preview_pub.messages) == before + 1
        return decode_joint_trajectory(ik.preview_pub.messages[-1]).positions

    # 0.1 s late on the circle: every row is the reference itself, held
    late = preview_at(1.0, 0.1)
    assert len(set(late)) == 1
    q_now = trajectory.sample_many(np.array([0.9])).q[0]
    np.testing.assert_allclose(late[0], q_now, atol=1e-9)
    # on time: the rows are the path's, moving on
    on_time = np.array(preview_at(1.5, 0.0))
    expected = trajectory.sample_many(1.5 + np.array(ik._preview_steps)).q
    np.testing.assert_allclose(on_time, expected, atol=1e-6)
    assert np.ptp(on_time, axis=0).max() > 1e-3
