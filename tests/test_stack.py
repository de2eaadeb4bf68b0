"""The whole stack in one process over real topics, the simulator in lockstep (deterministic).

Covers: a closed-loop step reaches the report's spec; the follow_path action gives feedback and a
result; a nav_msgs/Path on path_in produces the joint reference stream; ik/compute; switching the
controller mid-run is bumpless, and a refused configure changes nothing.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import JointState

from pantograph_msgs.action import FollowPath
from pantograph_msgs.msg import (ControllerState, DesignParameter, JointReference, PathSpec,
                                 VoltageCommand)
from pantograph_msgs.srv import ComputeIK, ConfigureController
from pantograph_control.bringup import BringupOptions, InProcessStack
from pantograph_kinematics.kinematics import inches_to_m, inverse_kinematics
from pantograph_common.node_support import LOOP_QOS, make_executor
from ros_testing import close_stack, wait_for

RATE = 1000.0


class Harness:
    def __init__(self, node) -> None:
        self.stack = InProcessStack(BringupOptions(mode="lockstep"))
        self.node = node
        self.executor = make_executor("events")
        for n in list(self.stack.nodes.values()) + [node]:
            self.executor.add_node(n)
        self.sim = self.stack.nodes["driver"]
        self.joint_states: list[JointState] = []
        self.commands: list[VoltageCommand] = []
        self.states: list[ControllerState] = []
        node.create_subscription(JointState, "joint_states", self.joint_states.append, LOOP_QOS)
        node.create_subscription(VoltageCommand, "cmd_voltage", self.commands.append, LOOP_QOS)
        node.create_subscription(ControllerState, "controller/state", self.states.append, LOOP_QOS)
        self.reference_pub = node.create_publisher(JointReference, "reference/joints", LOOP_QOS)

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.05)

    def wait(self, condition, timeout: float, what: str) -> None:
        wait_for(condition, timeout, what, spin=self.spin)

    def spin_ticks(self, ticks: int) -> None:
        target = self.sim.tick_count + ticks
        self.wait(lambda: self.sim.tick_count >= target, 60.0, f"{ticks} simulator ticks")

    def call(self, client, request, what: str):
        self.wait(client.service_is_ready, 10.0, f"{what} service")
        future = client.call_async(request)
        self.wait(future.done, 20.0, f"{what} response")
        return future.result()

    def close(self) -> None:
        close_stack(self.executor, self.stack, self.node)


@pytest.fixture
def harness(test_node):
    h = Harness(test_node)
    yield h
    h.close()


def angles(h: Harness, since: int = 0) -> np.ndarray:
    return np.array([m.position for m in h.joint_states[since:]])


def test_closed_loop_step_meets_the_spec(harness):
    h = harness
    h.spin_ticks(20)
    target = [math.radians(25.0), math.radians(-10.0)]
    h.reference_pub.publish(JointReference(position=target))
    h.spin_ticks(int(1.5 * RATE))
    final = angles(h)[-200:].mean(axis=0)
    assert np.all(np.abs(np.degrees(final - target)) <= 0.5), np.degrees(final - target)
    # every tick was answered: the loop ran in lockstep, command stamps equal joint_states stamps
    stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in h.joint_states}
    answered = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in h.commands}
    assert len(stamps - answered) <= 25, "the controller left ticks unanswered after start-up"
    assert h.sim.missed_ticks == 0


def test_controller_switch_is_bumpless_and_a_refusal_changes_nothing(harness):
    h = harness
    client = h.node.create_client(ConfigureController, "controller/configure")
    h.spin_ticks(20)
    h.reference_pub.publish(JointReference(position=[0.3, 0.2]))
    h.spin_ticks(150)  # mid-move
    before = len(h.commands)
    response = h.call(client, ConfigureController.Request(controller="state_feedback_place",
                                                          observer="kalman"), "configure")
    assert response.success, response.message
    assert len(response.gains) == 3 and math.isfinite(response.phase_margin)
    h.spin_ticks(50)
    volts = np.array([m.voltage for m in h.commands[before - 5:]])
    assert np.max(np.abs(np.diff(volts, axis=0))) < 1.5, "the switch made the command jump"
    assert h.states[-1].controller == "state_feedback_place"

    unstable = ConfigureController.Request(controller="state_feedback_place",
                                           parameters=[DesignParameter(name="poles", values=[
                                               5.0, -15.0, -17.0])])
    response = h.call(client, unstable, "configure")
    assert not response.success and "stays in charge" in response.message
    h.spin_ticks(20)
    assert h.states[-1].controller == "state_feedback_place"
    unknown = h.call(client, ConfigureController.Request(controller="pid"), "configure")
    assert not unknown.success and "unknown controller" in unknown.message


def test_ik_compute_accepts_the_report_points_and_names_a_violation(harness):
    h = harness
    client = h.node.create_client(ComputeIK, "ik/compute")
    point = Point(x=inches_to_m(3.0), y=inches_to_m(3.0))
    response = h.call(client, ComputeIK.Request(point=point), "ik/compute")
    assert response.success
    assert np.allclose(response.position, inverse_kinematics(point.x, point.y), atol=1e-12)
    far = h.call(client, ComputeIK.Request(point=Point(x=0.5, y=0.5)), "ik/compute")
    assert not far.success and far.violated_constraint and far.message
    nan = h.call(client, ComputeIK.Request(point=Point(x=math.nan, y=0.1)), "ik/compute")
    assert not nan.success and nan.violated_constraint == "not_finite"


def test_follow_path_gives_feedback_and_a_result(harness):
    from rclpy.action import ActionClient

    h = harness
    h.spin_ticks(20)
    client = ActionClient(h.node, FollowPath, "follow_path")
    h.wait(client.server_is_ready, 10.0, "follow_path server")
    feedback = []
    goal = FollowPath.Goal(spec=PathSpec(shape=PathSpec.SHAPE_SQUARE, size=0.02))
    sent = client.send_goal_async(goal, feedback_callback=lambda f: feedback.append(f.feedback))
    h.wait(sent.done, 10.0, "goal acceptance")
    result_future = sent.result().get_result_async()
    h.wait(result_future.done, 120.0, "follow_path result")
    result = result_future.result().result
    assert result.success, result.message
    assert 0.0 < result.rms_error < 0.002 and result.max_error < 0.005
    assert feedback and feedback[-1].progress > 0.9
    assert all(f.progress <= 1.0 for f in feedback)

    refused = client.send_goal_async(FollowPath.Goal(spec=PathSpec(shape=PathSpec.SHAPE_CIRCLE,
                                                                   size=0.2)))
    h.wait(refused.done, 10.0, "goal acceptance")
    refused_result = refused.result().get_result_async()
    h.wait(refused_result.done, 20.0, "refusal")
    outcome = refused_result.result().result
    assert not outcome.success and "refused" in outcome.message


def test_path_in_produces_the_joint_reference_stream(harness):
    h = harness
    references: list[JointReference] = []
    h.node.create_subscription(JointReference, "reference/joints", references.append, LOOP_QOS)
    path_pub = h.node.create_publisher(Path, "trajectory_generator/path_in", 10)
    h.spin_ticks(20)
    path = Path()
    for k, (x, y) in enumerate([(0.1524, 0.1524), (0.16, 0.155), (0.165, 0.15)]):
        pose = PoseStamped()
        pose.header.stamp.sec = k  # one second apart
        pose.pose.position.x, pose.pose.position.y = x, y
        path.poses.append(pose)
    h.wait(lambda: path_pub.get_subscription_count() > 0, 10.0, "path_in subscriber")
    path_pub.publish(path)
    h.spin_ticks(500)
    stamps = np.array([r.header.stamp.sec + r.header.stamp.nanosec * 1e-9 for r in references])
    generator = h.stack.nodes["trajectory_generator"]
    # the generator's own rate (the YAML: 200 Hz)
    rate = min(generator.get_parameter("rate").value, RATE)
    assert len(stamps) > 0.8 * 500 * rate / RATE, "no reference stream"
    # the mean period (the generator's 5 ms on the loop's 2 ms ticks: 4 and 6 ms in turn), from the
    # second reference: the ik sends the first of a stream at its own stamp, the rest of it on the
    # path reference_lead ahead
    assert (stamps[-1] - stamps[1]) / (len(stamps) - 2) == pytest.approx(1.0 / rate, rel=0.05)
    assert stamps[1] - stamps[0] == pytest.approx(
        1.0 / rate + h.stack.nodes["ik"].get_parameter("reference_lead").value, abs=1.5e-3)
    # a refused path (outside the workspace) publishes nothing new
    refused_before = generator.counters["refused"]
    running = generator.trajectory
    bad = Path()
    pose = PoseStamped()
    pose.pose.position.x, pose.pose.position.y = 0.5, 0.5
    bad.poses.append(pose)
    path_pub.publish(bad)
    h.wait(lambda: generator.counters["refused"] > refused_before, 10.0, "the refusal")
    assert generator.trajectory is running, "a refused path replaced the running one"
    assert any(name in generator.last_refusal for name in ("unreachable", "lambda", "alpha",
                                                           "theta")), \
        generator.last_refusal


def test_every_stack_publisher_offers_the_contract_qos(harness):
    """Each node's publisher on a recorded topic has the QoS bag.contract_qos names.

    Its history is what lets a starved recorder lose nothing: node_support.STREAM_QOS.
    """
    from pantograph_control.bag import STACK_TOPICS, STREAM_DEPTH, contract_qos
    from pantograph_common.node_support import STREAM_QOS

    assert STREAM_DEPTH == STREAM_QOS.depth
    seen: dict[str, list[str]] = {}
    for name, node in harness.stack.nodes.items():
        for pub in node.publishers:
            topic = pub.topic_name
            if topic not in STACK_TOPICS:
                continue
            contract = contract_qos(topic)
            qos = pub.qos_profile
            assert (qos.depth, qos.reliability.name, qos.durability.name) == (
                contract.depth, contract.reliability.name, contract.durability.name), (
                f"{name} on {topic}")
            seen.setdefault(topic, []).append(name)
    # every recorded topic has a publisher in the stack (the main job itself publishes nothing
    # here)
    assert set(seen) == set(
        STACK_TOPICS), f"not published by the stack: {set(STACK_TOPICS) - set(seen)}"
