"""controller node: a reference slower than the loop is carried forward to each stamp.

controller node: a reference slower than the loop (the trajectory generator at 200 Hz) is carried
forward to each estimate's stamp with its velocity and acceleration; a stale, future or unstamped
reference is held as it is (controller_node._reference_at, MAX_EXTRAPOLATION).  Needs rclpy and the
message packages (source scripts/env.sh).
"""

import numpy as np
import pytest
from rclpy.parameter import Parameter

from pantograph_control.controller_node import MAX_EXTRAPOLATION, ControllerNode
from pantograph_common.monitor_codec import decode_controller_state
from pantograph_msgs.msg import JointReference, StateEstimate



class Capture:
    def __init__(self, decode=None):
        self.messages = []
        self.decode = decode  # the publisher's CDR bytes read back (controller/state), or kept

    def publish(self, msg):
        self.messages.append(msg if self.decode is None else self.decode(msg))


@pytest.fixture
def node(context):
    # controller/state on every tick (the default is 100 Hz): each estimate's reference is read
    n = ControllerNode(context=context,
                       parameter_overrides=[Parameter("state_publish_rate", value=0.0)])
    n.state_pub, n.command_pub = Capture(decode_controller_state), Capture()
    yield n
    n.destroy_node()


def stamped(msg, ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
    return msg


def estimate(node, ns: int) -> np.ndarray:
    """Return the reference the controller used for the estimate stamped ``ns``."""
    node._on_estimate(stamped(StateEstimate(position=[0.0, 0.0], velocity=[0.0, 0.0]), ns))
    return np.array(node.state_pub.messages[-1].reference)


T0 = 5 * 10**9
Q, V, A = np.array([0.1, -0.2]), np.array([0.5, -1.0]), np.array([2.0, 4.0])


def test_between_two_references_the_position_goes_on_with_its_velocity_and_acceleration(node):
    node._on_reference(stamped(JointReference(position=Q.tolist(), velocity=V.tolist(),
                                              acceleration=A.tolist()), T0))
    assert np.allclose(estimate(node, T0), Q, atol=1e-15)
    for ms in (1, 2, 3, 4):
        dt = ms * 1e-3
        assert np.allclose(estimate(node, T0 + ms * 10**6), Q + V * dt + 0.5 * A * dt ** 2,
                           atol=1e-12), ms


@pytest.mark.parametrize("case", ["stale", "future", "unstamped"])
def test_a_stale_future_or_unstamped_reference_is_held(node, case):
    ref_ns = {"stale": T0, "future": T0 + 10**6, "unstamped": 0}[case]
    at = {"stale": T0 + int(MAX_EXTRAPOLATION * 1e9) + 10**6, "future": T0, "unstamped": T0}[case]
    node._on_reference(stamped(JointReference(position=Q.tolist(), velocity=V.tolist(),
                                              acceleration=A.tolist()), ref_ns))
    assert np.array_equal(estimate(node, at), Q)
