"""The ik's ``reference_lead``: on the generator's timed path, reference/joints is sent ahead.

While the reference/ee stream is on the timed path, each reference/joints is the path's reference
``reference_lead`` later, stamped then; a stream that is not on the path (a path whose start came
late, a reference from elsewhere) gets its own reference at its own stamp; once on the path the
stream may stray from it by LEAD_TOLERANCE (the generator's exact trajectory against the path's
straight lines between poses at a corner). Callbacks are called directly.
"""
from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Path
from rclpy.parameter import Parameter

from test_faults_common import CLI

T0 = 10.0


class JointsCapture:
    """Stands in for reference/joints' publisher: (stamp [s], position, velocity, acceleration)."""

    def __init__(self) -> None:
        self.messages: list[tuple] = []

    def publish(self, msg) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.messages.append((stamp, np.array(msg.position), np.array(msg.velocity),
                              np.array(msg.acceleration)))


@pytest.fixture
def ik(rclpy_context):
    from pantograph_kinematics.ik_node import IkNode

    node = IkNode(cli_args=CLI)
    node.joints_pub = JointsCapture()
    yield node
    node.destroy_node()


@pytest.fixture
def circle():
    from pantograph_kinematics import paths

    return paths.circle(revolutions=1.0, sample_period=0.005)


def path_message(trajectory) -> Path:
    """Return the trajectory's poses as the generator publishes them on path, stamped from T0."""
    path = Path()
    for t, (x, y) in zip(trajectory.t, trajectory.xy):
        pose = PoseStamped()
        pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(round((T0 + t) * 1e9), 10**9)
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        path.poses.append(pose)
    return path


def publish_path(ik, trajectory) -> None:
    ik._on_path(path_message(trajectory))


def reference(ik, t: float, xy) -> tuple:
    """Send reference/ee (x, y) stamped T0 + t; return the reference/joints it gave."""
    msg = PointStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(round((T0 + t) * 1e9), 10**9)
    msg.point.x, msg.point.y = (float(v) for v in xy)
    ik._on_reference(msg)
    return ik.joints_pub.messages[-1]


def stream(ik, trajectory, times, late: float = 0.0, offset=(0.0, 0.0)) -> list[tuple]:
    return [reference(ik, t, np.asarray(trajectory.position_xy(max(t - late, 0.0))) + offset)
            for t in times]


def test_on_the_path_each_reference_is_the_path_s_a_lead_later(ik, circle):
    lead = ik.get_parameter("reference_lead").value
    assert lead == pytest.approx(0.025)
    publish_path(ik, circle)
    times = np.arange(1.0, 1.1, 0.005)
    before = dict(ik.counters)
    sent = stream(ik, circle, times)
    # counted on /diagnostics: every reference, and those sent ahead
    assert ik.counters["references"] - before["references"] == len(times)
    assert ik.counters["references_ahead"] - before["references_ahead"] == len(times) - 1
    ahead = circle.sample_many(times + lead)
    np.testing.assert_allclose([s[0] for s in sent[1:]], T0 + times[1:] + lead, atol=1e-9)
    np.testing.assert_allclose([s[1] for s in sent[1:]], ahead.q[1:], atol=1e-9)
    # the feed-forward there (central differences along the path)
    np.testing.assert_allclose([s[2] for s in sent[1:]], ahead.qd[1:], atol=2e-4)
    np.testing.assert_allclose([s[3] for s in sent[1:]], ahead.qdd[1:], atol=2e-2)


def test_a_stream_that_is_not_on_the_path_gets_its_own_reference_at_its_stamp(ik, circle):
    """A path whose start came late, or a reference from elsewhere: never sent ahead."""
    from pantograph_kinematics.kinematics import inverse_kinematics

    times = np.arange(1.0, 1.05, 0.005)
    for late, offset in ((0.1, (0.0, 0.0)), (0.0, (1e-4, 0.0))):
        publish_path(ik, circle)  # afresh
        for t, s in zip(times, stream(ik, circle, times, late, offset)):
            assert s[0] == pytest.approx(T0 + t, abs=1e-9)
            expected = inverse_kinematics(*(np.asarray(circle.position_xy(t - late)) + offset))
            np.testing.assert_allclose(s[1], expected, atol=1e-12)


def test_once_on_the_path_a_stream_may_stray_within_the_lead_tolerance(ik, circle):
    from pantograph_kinematics.ik_node import LEAD_TOLERANCE

    publish_path(ik, circle)
    lead = ik.get_parameter("reference_lead").value
    on = stream(ik, circle, [1.0, 1.005])
    assert on[-1][0] == pytest.approx(T0 + 1.005 + lead, abs=1e-9)
    # off by half the tolerance (a corner): still ahead; off by twice: its own, then not again
    near = stream(ik, circle, [1.01], offset=(0.5 * LEAD_TOLERANCE, 0.0))[0]
    assert near[0] == pytest.approx(T0 + 1.01 + lead, abs=1e-9)
    far = stream(ik, circle, [1.015], offset=(2.0 * LEAD_TOLERANCE, 0.0))[0]
    assert far[0] == pytest.approx(T0 + 1.015, abs=1e-9)
    again = stream(ik, circle, [1.02], offset=(0.5 * LEAD_TOLERANCE, 0.0))[0]
    assert again[0] == pytest.approx(T0 + 1.02, abs=1e-9)
    back = stream(ik, circle, [1.025])[0]  # on the path again
    assert back[0] == pytest.approx(T0 + 1.025 + lead, abs=1e-9)


def test_a_lead_of_0_sends_each_reference_at_its_stamp_and_bad_leads_are_refused(ik, circle):
    publish_path(ik, circle)
    assert ik.set_parameters([Parameter("reference_lead", value=0.0)])[0].successful
    sent = stream(ik, circle, [1.0, 1.005, 1.01])
    np.testing.assert_allclose([s[0] for s in sent], T0 + np.array([1.0, 1.005, 1.01]),
                               atol=1e-9)
    for bad in (-0.01, 0.5):
        result = ik.set_parameters([Parameter("reference_lead", value=bad)])[0]
        assert not result.successful
    assert ik.get_parameter("reference_lead").value == 0.0

