"""controller node: the command latency it measures and the stops of the motors it detects.

controller node: the command latency it measures from the applied voltage, the WARN when that
latency eats the design's delay margin, and the rule that tells a stop of the motors (0 V applied
for STOP_DETECTION_TIME while commanding) from a command that is only late. The node's callbacks
are called directly with estimates whose applied voltage is the node's own commands delayed by a
chosen number of ticks, as a driver with that latency would report them.
"""

import pytest
from rclpy.parameter import Parameter

from pantograph_control.controller_node import STOP_DETECTION_TIME, ControllerNode
from pantograph_common.loop_codec import decode_voltage_command
from pantograph_msgs.msg import JointReference, StateEstimate

TICK_NS = 1_000_000  # 1 kHz


class Capture:
    def __init__(self):
        self.messages = []

    def publish(self, msg):
        self.messages.append(msg)


def make_node(context, controller="state_feedback_place", observer="luenberger",
              delay_compensation=True):
    n = ControllerNode(context=context, parameter_overrides=[
        Parameter("controller", value=controller), Parameter("observer", value=observer),
        Parameter("delay_compensation", value=delay_compensation)])
    n.state_pub, n.command_pub, n.diagnostics_pub = Capture(), Capture(), Capture()
    return n


def stamped(msg, ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
    return msg


def run(node, ticks: int, latency: int, start: int = 0, zero_from: int | None = None,
        zero_ticks: int = 0):
    """Run ``ticks`` estimates through ``node``, the applied voltages from its own commands.

    ``ticks`` estimates at rest at 0 rad with a 0.01 rad reference (the command ramps without
    saturating); the applied voltage of tick k is the command answering tick k - 1 - latency (0 V
    before), or 0 V on ticks [zero_from, zero_from + zero_ticks) (a driver that stopped the
    motors).
    """
    if node._reference is None:
        node._on_reference(stamped(JointReference(position=[0.01, -0.01], velocity=[0.0, 0.0],
                                                  acceleration=[0.0, 0.0]), 0))
    commands = getattr(node, "_test_commands", {})
    node._test_commands = commands
    for k in range(start, start + ticks):
        applied = commands.get(k - 1 - latency, [0.0, 0.0])
        if zero_from is not None and zero_from <= k < zero_from + zero_ticks:
            applied = [0.0, 0.0]
        msg = StateEstimate(position=[0.0, 0.0], velocity=[0.0, 0.0], measured_position=[0.0, 0.0],
                            applied_voltage=applied, has_measurement=True)
        node._on_estimate(stamped(msg, (k + 1) * TICK_NS))
        # CDR bytes
        commands[k] = list(decode_voltage_command(node.command_pub.messages[-1]).voltage)


@pytest.fixture
def node(context):
    n = make_node(context)
    yield n
    n.destroy_node()


def test_commands_applied_on_time_measure_no_extra_latency_and_no_warning(node):
    run(node, 300, latency=0)
    warning, figures = node.loop_health()
    assert figures["latency_samples"] > 100
    assert figures["latency_extra_p99_ms"] == pytest.approx(0.0)
    assert warning == ""
    assert node.counters["restarts_from_0V"] == 0


def test_latency_beyond_half_the_delay_margin_warns_with_both_figures(context):
    # pole placement (-17, -40, -60) with the Luenberger observer (-400, -100) on the current
    # estimate: PM 19.1 deg at 54 rad/s with the loop's own 11 ms, a delay margin of 6.2 ms (issue
    # 14)
    node = make_node(context, delay_compensation=False)
    assert node.margin.delay_margin == pytest.approx(0.0062, abs=0.0003)
    run(node, 300, latency=4)
    node._publish_diagnostics()
    status = node.diagnostics_pub.messages[-1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == status.WARN
    assert float(values["latency_extra_p99_ms"]) == pytest.approx(4.0)
    assert float(values["delay_margin_ms"]) == pytest.approx(6.2, abs=0.3)
    assert ("4.0 ms" in status.message and "delay margin 6.2 ms" in status.message
            and "19.1 deg" in status.message)
    # a late command is not a stop: the loop was never restarted
    assert node.counters["restarts_from_0V"] == 0
    # the next period without latency is healthy again
    run(node, 300, latency=0, start=300)
    assert node.loop_health()[0] == ""
    node.destroy_node()


def test_the_dead_time_predictor_widens_the_margin_the_same_latency_fits(node):
    # the same design acting on the state predicted over the 11 ms: only the tick of computation is
    # left in the loop, and the delay margin grows to 16 ms
    assert node.margin.delay_margin == pytest.approx(0.0162, abs=0.0005)
    run(node, 300, latency=4)
    warning, figures = node.loop_health()
    assert figures["latency_extra_p99_ms"] == pytest.approx(4.0) and warning == ""


def test_the_same_latency_within_a_wider_margin_does_not_warn(context):
    node = make_node(context, "state_feedback_lq", "kalman")  # delay margin 34 ms
    try:
        run(node, 300, latency=4)
        warning, figures = node.loop_health()
        assert figures["latency_extra_p99_ms"] == pytest.approx(4.0) and warning == ""
    finally:
        node.destroy_node()


def test_a_short_zero_is_a_late_command_a_long_one_a_stop_counted_once(node):
    ticks = round(STOP_DETECTION_TIME * 1e9 / TICK_NS)
    node.loop_health(now=0.0)  # the start of the diagnostics period judged below
    run(node, 100, latency=0)
    run(node, 50, latency=0, start=100, zero_from=100, zero_ticks=ticks // 2)
    assert node.counters["restarts_from_0V"] == 0
    run(node, 200, latency=0, start=150, zero_from=150, zero_ticks=5 * ticks)
    assert node.counters["restarts_from_0V"] == 1
    warning, _ = node.loop_health(now=1.0)
    assert "the driver stopped the motors while commanding 1 time" in warning
