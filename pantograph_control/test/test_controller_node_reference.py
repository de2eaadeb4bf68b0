"""controller node: the reference at each estimate's stamp from the references it holds.

controller node: a reference slower than the loop (the trajectory generator at 200 Hz) is carried
forward to each estimate's stamp with its velocity and acceleration; a stale, future or unstamped
reference is held as it is (controller_loop.reference_at, MAX_EXTRAPOLATION); between two
references (the ik sends them ahead on a timed path) the Hermite between them
(controller_loop.ReferenceTrack); a law with a feed-forward lead gets the reference's velocity and
acceleration at that lead.  Needs rclpy and the message packages (source scripts/env.sh).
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


def reference_msg(q, v, a, ns: int) -> JointReference:
    return stamped(JointReference(position=list(q), velocity=list(v), acceleration=list(a)), ns)


def test_between_a_reference_and_one_sent_ahead_the_reference_is_interpolated(node):
    from pantograph_control.controller_loop import hermite

    later = (Q + 0.01, V + 0.2, A)
    node._on_reference(reference_msg(Q, V, A, T0))
    node._on_reference(reference_msg(*later, T0 + 20 * 10**6))
    expected = hermite((Q, V, A), later, 0.02, 0.25)[0]
    np.testing.assert_allclose(estimate(node, T0 + 5 * 10**6), expected, atol=1e-15)


class Calls:
    """Stands in for a law's compute: records the arguments, commands 0 V."""

    def __init__(self) -> None:
        self.args: list[tuple] = []

    def __call__(self, *args, **kwargs):
        self.args.append(args)
        return np.zeros(2)


def test_a_law_with_a_feed_forward_lead_gets_the_reference_at_that_lead(node):
    """Kalman + LQ (the shipped loop): the reference now, its velocity and acceleration then."""
    from pantograph_control.controller_loop import ReferenceTrack

    lead = node.controller.feedforward_lead
    assert node.controller.feedforward and np.all(lead > 0.0)  # the tick and the model's delay
    refs = [(Q + 0.001 * k, V + 0.3 * k, A - 5.0 * k, T0 + k * 5 * 10**6) for k in range(6)]
    track = ReferenceTrack()
    for q, v, a, ns in refs:
        node._on_reference(reference_msg(q, v, a, ns))
        track.add(ns, (q, v, a))
    node.controller.compute = calls = Calls()
    estimate(node, T0 + 10**6)
    args = calls.args[-1]
    assert len(args) == 7
    np.testing.assert_array_equal(args[0], track.at(T0 + 10**6)[0])
    then = track.at(T0 + 10**6 + round(float(lead[0]) * 1e9))
    np.testing.assert_allclose(args[5], then[1], atol=1e-15)
    np.testing.assert_allclose(args[6], then[2], atol=1e-15)


def test_a_law_without_feed_forward_gets_the_reference_now_only(context):
    node = ControllerNode(context=context, parameter_overrides=[
        Parameter("state_publish_rate", value=0.0), Parameter("feedforward", value=False)])
    try:
        node.state_pub, node.command_pub = Capture(decode_controller_state), Capture()
        node._on_reference(reference_msg(Q, V, A, T0))
        node._on_reference(reference_msg(Q + 0.01, V, A, T0 + 20 * 10**6))
        node.controller.compute = calls = Calls()
        estimate(node, T0 + 10**6)
        assert len(calls.args[-1]) == 5
    finally:
        node.destroy_node()
