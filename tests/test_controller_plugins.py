"""Controllers as plugins (issue 16, item 3).

A controller of another package, found through its entry point, selected at run time on a running
controller node with a parameter change.

The other package is ``tests/example_controller`` (``pantograph_example_controller``, built into
install/ by scripts/bootstrap like every package of the tree): plugin ``example_p``, the law
u = kp (r - theta) + voltage_offset, with its own parameters ``example_p.kp`` and
``example_p.voltage_offset``. The test talks to the node only as ``ros2 param set`` and
``ros2 service call`` do (its set_parameters and controller/configure services) and reads
cmd_voltage.
"""
from __future__ import annotations

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from pantograph_msgs.msg import DesignParameter, JointReference, StateEstimate, VoltageCommand
from pantograph_msgs.srv import ConfigureController
from pantograph_common.node_support import LOOP_QOS, STREAM_QOS

from test_faults_common import CLI, Rig

REFERENCE = (0.1, -0.1)  # [rad]
POSITION = (0.02, 0.03)  # [rad]


def set_parameter(rig: Rig, name: str, value):
    pv = ParameterValue()
    if isinstance(value, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, value
    else:
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
    reply = rig.call(SetParameters, "controller/set_parameters",
                     SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)]))
    return reply.results[0]


@pytest.fixture
def loop(rclpy_context):
    from pantograph_control.controller_node import ControllerNode

    rig = Rig()
    node = rig.add("controller", ControllerNode(cli_args=CLI))
    commands: list[VoltageCommand] = []
    rig.probe.create_subscription(VoltageCommand, "cmd_voltage", commands.append, LOOP_QOS)
    estimates = rig.probe.create_publisher(StateEstimate, "state_estimate", STREAM_QOS)
    references = rig.probe.create_publisher(JointReference, "reference/joints", LOOP_QOS)
    rig.spin_until(lambda: estimates.get_subscription_count() >= 1
                   and references.get_subscription_count() >= 1
                   and rig.probe.count_publishers("/pantograph/cmd_voltage") >= 1, 20.0,
                   "the controller's endpoints")
    references.publish(JointReference(position=list(REFERENCE), velocity=[0.0, 0.0],
                                      acceleration=[0.0, 0.0]))
    rig.spin_until(lambda: node.has_reference, 10.0, "the reference")
    ticks = [0]

    def tick() -> list[float]:
        """One estimate at the next 1 ms stamp; the command that answers it [V]."""
        ticks[0] += 1
        stamp = 1_000_000_000 + ticks[0] * 1_000_000
        est = StateEstimate(position=list(POSITION), velocity=[0.0, 0.0], innovation=[0.0, 0.0],
                            observer="kalman",
                            has_measurement=True, measured_position=list(POSITION),
                            applied_voltage=list(commands[-1].voltage) if commands else [0.0, 0.0])
        est.header.stamp.sec, est.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        estimates.publish(est)
        rig.spin_until(lambda: commands and commands[-1].header.stamp.nanosec == stamp
                       % 1_000_000_000,
                       10.0, f"the command answering stamp {stamp}")
        return list(commands[-1].voltage)

    yield rig, node, tick
    rig.close()


def example_law(kp: float, offset: float = 0.0) -> list[float]:
    return [kp * (r - p) + offset for r, p in zip(REFERENCE, POSITION)]


def test_a_controller_of_another_package_is_selected_by_a_parameter_change(loop):
    from pantograph_control import plugins

    rig, node, tick = loop
    assert "example_p" in plugins.available(plugins.CONTROLLER_GROUP)
    # its own parameters, declared from its schema under its prefix
    assert node.get_parameter("example_p.kp").value == 5.0
    lq = tick()
    assert lq != pytest.approx(example_law(5.0))

    result = set_parameter(rig, "controller", "example_p")
    assert result.successful, result.reason
    assert tick() == pytest.approx(example_law(5.0))
    assert node.settings.controller == "example_p"

    # its parameters change the running law, validated by its schema
    assert set_parameter(rig, "example_p.kp", 2.0).successful
    assert tick() == pytest.approx(example_law(2.0))
    refused = set_parameter(rig, "example_p.kp", 500.0)
    assert not refused.successful and "example_p.kp" in refused.reason
    assert node.get_parameter("example_p.kp").value == 2.0
    assert tick() == pytest.approx(example_law(2.0))

    # controller/configure takes its design keys too
    reply = rig.call(ConfigureController, "controller/configure", ConfigureController.Request(
        controller="example_p", parameters=[DesignParameter(name="voltage_offset",
                                                            values=[0.25])]))
    assert reply.success, reply.message
    assert tick() == pytest.approx(example_law(5.0, 0.25))


def test_an_unknown_controller_is_refused_with_the_installed_ones_and_the_law_keeps_running(loop):
    rig, node, tick = loop
    assert set_parameter(rig, "controller", "example_p").successful
    before = tick()
    for bad in ("my_controller", "", "example_P"):
        result = set_parameter(rig, "controller", bad)
        assert not result.successful
        assert f"unknown controller {bad!r}" in result.reason
        for name in ("example_p", "mpc", "p", "pv", "state_feedback_lq", "state_feedback_place"):
            assert name in result.reason
        assert node.get_parameter("controller").value == "example_p"
        assert tick() == pytest.approx(before)
