"""observer node: a jump of the measured angles that no motor can make restarts the observer.

observer node: a jump of the measured angles that no motor can make (the simulated plant moved by
sim/reset, the encoders re-zeroed by driver/zero_encoders) starts the observer again at the new
angles, at rest, instead of reading the jump as a velocity; real motion never does.
"""
import math

import pytest
from rclpy.parameter import Parameter

from pantograph_control.observer_node import ObserverNode
from pantograph_common.loop_codec import JointStateWriter, decode_state_estimate

TICK_NS = 1_000_000  # 1 kHz
WRITER = JointStateWriter(("servo_a", "servo_b"))


class Capture:
    def __init__(self):
        self.estimates = []

    def publish(self, raw):
        self.estimates.append(decode_state_estimate(raw))


def make_node(context, observer: str) -> ObserverNode:
    return ObserverNode(context=context,
                        parameter_overrides=[Parameter("observer", value=observer)])


def feed(node, angles, first_tick=1):
    for k, (a, b) in enumerate(angles, first_tick):
        node._on_joint_states(WRITER.pack(k * TICK_NS, (a, b), (0.0, 0.0), (0.0, 0.0)))


@pytest.mark.parametrize("observer", ["derivative", "luenberger", "kalman"])
def test_a_jump_no_motor_can_make_restarts_the_observer_at_rest(context, observer):
    node = make_node(context, observer)
    try:
        node.publisher = Capture()
        feed(node, [(0.1, -0.1)] * 200)
        feed(node, [(0.4, -0.1)] * 50, first_tick=201)  # 0.3 rad in 1 ms: 300 rad/s
        assert node.counters["reinitialised"] == 1
        after = node.publisher.estimates[200:]
        assert max(abs(e.velocity[0]) for e in after) < 1e-6  # no spike: at rest at the new angle
        assert after[-1].position[0] == pytest.approx(0.4, abs=1e-3)
    finally:
        node.destroy_node()


def test_fast_real_motion_and_a_gap_in_the_stamps_are_not_a_jump(context):
    node = make_node(context, "kalman")
    try:
        node.publisher = Capture()
        # 0.4 sin(50 t): up to 20 rad/s, above the no-load speed at 10 V (15.3 rad/s),
        # within twice it
        angle = [0.4 * math.sin(50.0 * k * 1e-3) for k in range(1, 401)]
        feed(node, [(a, 0.0) for a in angle])
        # then 30 ticks lost (a stalled process): 0.5 rad over 31 ms is 16 rad/s
        node._on_joint_states(WRITER.pack(431 * TICK_NS, (angle[-1] + 0.5, 0.0), (0.0, 0.0),
                                          (0.0, 0.0)))
        assert node.counters["updates"] == 401
        assert node.counters["reinitialised"] == 0
    finally:
        node.destroy_node()


@pytest.mark.parametrize("observer", ["derivative", "luenberger", "kalman"])
def test_a_plant_moved_while_samples_were_missed_restarts_the_observer(context, observer):
    """A plant moved by sim/reset while joint_states were missed is not read as motion.

    At rest, 0.13 rad in 11 ms (10 joint_states missed by a starved observer) is within twice the
    no-load speed's reach (0.34 rad) but not within what the motor reaches from rest (0.04 rad): a
    plant moved by sim/reset, not motion (real time under a CPU quota, the main job's circle: the
    Kalman estimate ran at -2.5 rad/s towards the new pose and the MPC answered with +/-10 V).
    """
    node = make_node(context, observer)
    try:
        node.publisher = Capture()
        feed(node, [(0.0, 0.0)] * 200)
        node._on_joint_states(WRITER.pack(211 * TICK_NS, (0.0087, -0.1316), (0.0, 0.0),
                                          (0.0, 0.0)))
        assert node.counters["reinitialised"] == 1
        assert node.publisher.estimates[-1].velocity == pytest.approx((0.0, 0.0), abs=1e-9)
        assert node.publisher.estimates[-1].position[1] == pytest.approx(-0.1316, abs=1e-3)
    finally:
        node.destroy_node()


def test_the_same_tick_read_again_with_other_angles_restarts_the_observer_there(context):
    """The driver's refresh with new angles at the same stamp restarts the observer there.

    The driver's refresh after sim/reset or driver/zero_encoders publishes the last tick's
    joint_states again with the new angles: the observer starts there at once (a lockstep repeat,
    the same angles, is answered with the last estimate).
    """
    node = make_node(context, "kalman")
    try:
        node.publisher = Capture()
        feed(node, [(0.0, 0.0)] * 200)
        node._on_joint_states(WRITER.pack(200 * TICK_NS, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
        assert node.counters["repeated_stamps"] == 1 and node.counters["reinitialised"] == 0
        node._on_joint_states(WRITER.pack(200 * TICK_NS, (0.05, -0.05), (0.0, 0.0), (0.0, 0.0)))
        assert node.counters["reinitialised"] == 1
        last = node.publisher.estimates[-1]
        assert last.stamp_ns == 200 * TICK_NS
        assert last.position == pytest.approx((0.05, -0.05), abs=1e-9)
        feed(node, [(0.05, -0.05)] * 5, first_tick=201)  # and goes on from there, at rest
        assert max(abs(v) for e in node.publisher.estimates[-5:] for v in e.velocity) < 1e-6
    finally:
        node.destroy_node()
