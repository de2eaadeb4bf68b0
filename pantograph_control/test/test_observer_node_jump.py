"""observer node: a jump of the measured angles that no motor can make (the simulated plant moved
by sim/reset, the encoders re-zeroed by driver/zero_encoders) starts the observer again at the new
angles, at rest, instead of reading the jump as a velocity; real motion never does."""
import math

import pytest
from rclpy.parameter import Parameter

from pantograph_control.observer_node import ObserverNode
from pantograph_kinematics.loop_codec import JointStateWriter, decode_state_estimate

TICK_NS = 1_000_000  # 1 kHz
WRITER = JointStateWriter(("servo_a", "servo_b"))


class Capture:
    def __init__(self):
        self.estimates = []

    def publish(self, raw):
        self.estimates.append(decode_state_estimate(raw))


def feed(node, angles, first_tick=1):
    for k, (a, b) in enumerate(angles, first_tick):
        node._on_joint_states(WRITER.pack(k * TICK_NS, (a, b), (0.0, 0.0), (0.0, 0.0)))


@pytest.mark.parametrize("observer", ["derivative", "luenberger", "kalman"])
def test_a_jump_no_motor_can_make_restarts_the_observer_at_rest(context, observer):
    node = ObserverNode(context=context, parameter_overrides=[Parameter("observer", value=observer)])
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
    node = ObserverNode(context=context, parameter_overrides=[Parameter("observer", value="kalman")])
    try:
        node.publisher = Capture()
        # 0.4 sin(50 t): up to 20 rad/s, above the no-load speed at 10 V (15.3 rad/s), within twice it
        angle = [0.4 * math.sin(50.0 * k * 1e-3) for k in range(1, 401)]
        feed(node, [(a, 0.0) for a in angle])
        # then 30 ticks lost (a stalled process): 0.5 rad over 31 ms is 16 rad/s
        node._on_joint_states(WRITER.pack(431 * TICK_NS, (angle[-1] + 0.5, 0.0), (0.0, 0.0), (0.0, 0.0)))
        assert node.counters["updates"] == 401
        assert node.counters["reinitialised"] == 0
    finally:
        node.destroy_node()
