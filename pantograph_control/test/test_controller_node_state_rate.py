"""controller node: ``state_publish_rate``, controller/state at a monitoring rate.

controller node: ``state_publish_rate`` (controller/state at a monitoring rate: one message less
per tick on the hot path).

Default 100 Hz, 0 = every tick (the main job sets it: its solve-time statistics need every tick); >
0 Hz publishes by the state_estimate stamps and on mode changes, cmd_voltage still every tick; a
change is applied without rebuilding the controller, and a bad value is refused with the reason.
Needs rclpy and the message packages (source scripts/env.sh).
"""
import math

import pytest
from rclpy.parameter import Parameter

from pantograph_control.controller_node import ControllerNode, state_period_ns
from pantograph_common.loop_codec import decode_voltage_command
from pantograph_common.monitor_codec import decode_controller_state
from pantograph_msgs.msg import ControllerState, JointReference, StateEstimate



class Capture:
    def __init__(self, state: bool = False):
        self.messages = []
        self.state = state  # controller/state (else cmd_voltage); both go out as CDR bytes

    def publish(self, msg):
        if not self.state:
            self.messages.append((decode_voltage_command(msg).stamp_ns, ""))
            return
        sample = decode_controller_state(msg)
        self.messages.append((sample.stamp_ns, sample.mode))



def make_node(context, **overrides):
    node = ControllerNode(context=context,
                          parameter_overrides=[Parameter(k, value=v) for k,
                                               v in overrides.items()])
    node.state_pub, node.command_pub = Capture(state=True), Capture()
    return node


def tick(node, k: int, period_ns: int = 1_000_000) -> None:
    msg = StateEstimate()
    ns = 1_000_000_000 + k * period_ns
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
    msg.position = [0.001 * math.sin(k * 1e-3), 0.0]
    msg.velocity = [0.0, 0.0]
    node._on_estimate(msg)


def reference(node) -> None:
    node._on_reference(JointReference(position=[0.01, 0.0], velocity=[0.0, 0.0],
                                      acceleration=[0.0, 0.0]))


def test_default_is_100_hz_and_rate_0_publishes_controller_state_every_tick(context):
    node = make_node(context)
    try:
        assert node.get_parameter("state_publish_rate").value == 100.0
    finally:
        node.destroy_node()
    node = make_node(context, state_publish_rate=0.0)
    try:
        for k in range(50):
            tick(node, k)
        assert len(node.state_pub.messages) == len(node.command_pub.messages) == 50
    finally:
        node.destroy_node()


def test_rate_by_stamps_and_mode_changes_commands_every_tick(context):
    node = make_node(context, state_publish_rate=100.0)
    try:
        for k in range(20):  # idle (no reference yet): 0, 10
            tick(node, k)
        reference(node)
        # running from 20 on: published at once (mode change), then every 10th
        for k in range(20, 120):
            tick(node, k)
        stamps = [(s - 1_000_000_000) // 1_000_000 for s, _mode in node.state_pub.messages]
        modes = [m for _s, m in node.state_pub.messages]
        assert stamps == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110]
        assert modes[:2] == [ControllerState.MODE_IDLE] * 2
        assert set(modes[2:]) == {ControllerState.MODE_RUNNING}
        assert len(node.command_pub.messages) == 120
        # at 500 Hz ticks (2 ms) and 100 Hz: every 5th tick
        node.state_pub.messages.clear()
        for k in range(1000, 1020):
            tick(node, 2 * k - 1000, period_ns=1_000_000)
        published = [(s - 1_000_000_000) // 1_000_000 for s, _m in node.state_pub.messages]
        assert published == [1000, 1010, 1020, 1030]
    finally:
        node.destroy_node()


def test_runtime_change_applies_without_rebuilding_and_bad_values_are_refused(context):
    node = make_node(context)
    try:
        controller, switches = node.controller, node.counters["switches"]
        assert node.set_parameters([Parameter("state_publish_rate", value=50.0)])[0].successful
        assert node._pending is None and node.controller is controller
        reference(node)
        for k in range(100):
            tick(node, k)
        assert node.counters["switches"] == switches
        # first tick (idle -> running happens at once: the reference came before it), then every 20
        # ms
        assert len(node.state_pub.messages) == 5
        for bad in (-1.0, 5000.0, math.nan, math.inf):
            result = node.set_parameters([Parameter("state_publish_rate", value=bad)])[0]
            assert not result.successful
        # (rclpy checks the descriptor's range first; the callback checks the schema and names the
        # rule)
        result = node._on_set_parameters([Parameter("state_publish_rate", value=math.nan)])
        assert not result.successful and "state_publish_rate must be finite" in result.reason
        result = node._on_set_parameters([Parameter("state_publish_rate", value=5000.0)])
        assert not result.successful and "state_publish_rate must be in [0, 2000]" in result.reason
        assert node._state_period_ns == 20_000_000
        assert node.get_parameter("state_publish_rate").value == 50.0
        assert node.set_parameters([Parameter("state_publish_rate", value=0.0)])[0].successful
        node.state_pub.messages.clear()
        for k in range(100, 110):
            tick(node, k)
        assert len(node.state_pub.messages) == 10
        # together with a design change: both applied
        result = node.set_parameters_atomically([Parameter("state_publish_rate", value=100.0),
                                                 Parameter("controller", value="pv")])
        assert result.successful and node._pending is not None
        assert node._state_period_ns == 10_000_000
    finally:
        node.destroy_node()


def test_state_period_ns():
    assert state_period_ns(0.0) == 0
    assert state_period_ns(100.0) == 10_000_000
    assert state_period_ns(3.0) == 333_333_333
    for bad in (-0.1, math.nan, 2001.0, "fast"):
        with pytest.raises(ValueError, match="state_publish_rate"):
            state_period_ns(bad)
