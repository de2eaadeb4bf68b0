"""Bad values and stamps on the input topics of the nodes.

Those of the observer (joint_states), the controller (state_estimate, reference/joints), the ik
(reference/ee, joint_states) and the trajectory generator (path_in) (issue 9; RELIABILITY.md).
cmd_voltage, the driver's input, is in test_faults_driver.py.

Each node runs alone in this process. "Changes nothing" is checked against a twin: the same node,
freshly made, fed only the valid messages of the same sequence; its outputs for them must be
identical, so a refused message left no trace in the node's state. Every refusal must be counted
on the node's /diagnostics (a counter whose name says refused/dropped/rejected).
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import Path
from sensor_msgs.msg import JointState

from pantograph_msgs.msg import JointReference, StateEstimate, VoltageCommand

from test_faults_common import (CLI, DEFAULT_QOS, LOOP_QOS, Rig, memory_cap, params, refusal_total,
                                stamp_msg,
                               tell_end_effector)

RATE = 250.0
PERIOD_NS = int(1e9 / RATE)
T0_NS = time.time_ns() // 10 ** 9 * 10 ** 9  # stamps near the nodes' clock (system time)
NAN, INF = math.nan, math.inf
HOUR_TICKS = int(3600 * RATE)


def ns_of(stamp) -> int:
    return stamp.sec * 10 ** 9 + stamp.nanosec


def joint_states(k: int, position=None, effort=None) -> JointState:
    msg = JointState(name=["servo_a", "servo_b"])
    msg.header.stamp = stamp_msg(T0_NS + k * PERIOD_NS)
    msg.position = position if position is not None else [0.3 + 0.01 * math.sin(0.3 * k), 0.2
                                                          - 0.001 * k]
    msg.velocity = [0.0, 0.0]
    msg.effort = effort if effort is not None else [math.cos(0.3 * k), -0.5]
    return msg


def estimate(k: int, position=None, velocity=None) -> StateEstimate:
    msg = StateEstimate(observer="kalman")
    msg.header.stamp = stamp_msg(T0_NS + k * PERIOD_NS)
    msg.position = position if position is not None else [0.3 + 0.01 * math.sin(0.3 * k), 0.2]
    msg.velocity = velocity if velocity is not None else [0.5 * math.cos(0.3 * k), 0.0]
    return msg


def reference(position=(0.35, 0.15), velocity=(0.0, 0.0), acceleration=(0.0,
                                                                        0.0)) -> JointReference:
    msg = JointReference()
    msg.header.stamp = stamp_msg(T0_NS)
    msg.position, msg.velocity = list(position), list(velocity)
    msg.acceleration = list(acceleration)
    return msg


class Harness:
    """One node in a rig; feeds it messages one at a time and collects its outputs by stamp."""

    def __init__(self, key: str, node, out_type, out_topic: str, out_qos=LOOP_QOS) -> None:
        self.rig = Rig()
        self.node = self.rig.add(key, node)
        self.key = key
        self.outputs: dict[int, object] = {}
        self.rig.probe.create_subscription(out_type, out_topic, self._on_output, out_qos)
        self.pubs: dict[str, object] = {}

    def _on_output(self, msg) -> None:
        self.outputs[ns_of(msg.header.stamp)] = msg

    def publish(self, topic: str, msg, qos=LOOP_QOS) -> None:
        if topic not in self.pubs:
            pub = self.pubs[topic] = self.rig.probe.create_publisher(type(msg), topic, qos)
            self.rig.spin_until(lambda: pub.get_subscription_count() >= 1, 5.0, f"{topic} matched")
        self.pubs[topic].publish(msg)

    def handled(self) -> int:
        """Messages the node has dealt with so far (the sum of its counters)."""
        return sum(v for k, v in self.node.counters.items() if isinstance(v, int))

    def feed(self, topic: str, messages: list, qos=LOOP_QOS, until=None) -> None:
        """Publish ``messages`` one by one, each once the node dealt with the previous one."""
        for msg in messages:
            n = self.handled()
            self.publish(topic, msg, qos)
            done = until or (lambda: self.handled() > n)
            self.rig.spin_until(done, 5.0, f"the {self.key} to take a {topic} message")

    def drain(self) -> None:
        """Let the outputs already published reach the probe."""
        self.rig.spin_for(0.2)

    def refusals(self) -> int:
        return refusal_total(self.rig.diagnostics(self.key)[0])

    def close(self) -> None:
        self.rig.close()


def survives(h: Harness, topic: str, msg, what: str) -> None:
    h.publish(topic, msg)
    try:
        h.rig.spin_for(0.2)
    except Exception as exc:  # noqa: BLE001 - the failure under test
        pytest.fail(f"a {what} raised out of the {h.key}'s callback: {exc!r}")


# ------------------------------------------------------------------------------ observer
def make_observer():
    from pantograph_control.observer_node import ObserverNode

    return Harness("observer", ObserverNode(cli_args=CLI, parameter_overrides=params(rate=RATE)),
                   StateEstimate, "state_estimate")


def observer_run(messages: list) -> tuple[dict, int]:
    h = make_observer()
    try:
        h.feed("joint_states", messages)
        h.drain()
        return dict(h.outputs), h.refusals()
    finally:
        h.close()


def same_estimates(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        list(a[k].position) == list(b[k].position) and list(a[k].velocity) == list(b[k].velocity)
        for k in a)


OBSERVER_BAD = {
    "nan position": dict(position=[NAN, 0.2]),
    "inf position": dict(position=[0.3, INF]),
    "nan effort": dict(effort=[NAN, 0.0]),
    "-inf effort": dict(effort=[0.0, -INF]),
    "1 position": dict(position=[0.3]),
    "3 positions": dict(position=[0.3, 0.2, 0.1]),
    "no effort": dict(effort=[]),
    "old stamp": "old",
}


def bad_joint_states(k: int, case) -> JointState:
    return joint_states(k - 3) if case == "old" else joint_states(k, **case)


def test_observer_refuses_nonfinite_wrongly_sized_and_old_joint_states_counts_them_and_changes_nothing(  # noqa: E501
        rclpy_context):
    valid = [joint_states(k) for k in range(len(OBSERVER_BAD) + 4)]
    twin, _ = observer_run(valid)
    sequence = []
    for k, msg in enumerate(valid):
        sequence.append(msg)
        if 1 <= k <= len(OBSERVER_BAD):  # a bad message with the next tick's stamp, then that tick
            sequence.append(bad_joint_states(k + 1, list(OBSERVER_BAD.values())[k - 1]))
    outputs, refusals = observer_run(sequence)
    assert same_estimates(outputs, twin), "a refused joint_states changed the observer's estimates"
    assert refusals == len(OBSERVER_BAD)


def test_observer_refuses_a_huge_position(rclpy_context):
    valid = [joint_states(k) for k in range(8)]
    sequence = valid[:4] + [joint_states(4, position=[1e300, 0.2])] + valid[5:]
    outputs, refusals = observer_run(sequence)
    assert T0_NS + 4 * PERIOD_NS not in outputs, (
        "an estimate was published for an angle of 1e300 rad")
    assert all(np.all(np.abs(v.position) < 10.0) and np.all(np.isfinite(v.velocity))
               for v in outputs.values())
    assert refusals == 1


# ------------------------------------------------------------------------------ controller
def make_controller():
    from pantograph_control.controller_node import ControllerNode

    return Harness("controller", ControllerNode(cli_args=CLI,
                                                parameter_overrides=params(rate=RATE)),
                   VoltageCommand, "cmd_voltage")


def controller_run(sequence: list) -> tuple[dict, int]:
    """``sequence``: StateEstimate and JointReference messages, fed in this order."""
    h = make_controller()
    try:
        for msg in sequence:
            if isinstance(msg, JointReference):
                dropped = h.node.counters["dropped_references"]
                # a valid reference is only stored (no counter): wait until the node holds it
                h.feed("reference/joints", [msg],
                       until=lambda: h.node.counters["dropped_references"] > dropped
                       or (h.node._reference is not None and list(h.node._reference[0])
                           == list(msg.position)))
            else:
                h.feed("state_estimate", [msg])
        h.drain()
        return dict(h.outputs), h.refusals()
    finally:
        h.close()


def same_commands(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(list(a[k].voltage) == list(b[k].voltage) for k in a)


CONTROLLER_BAD = {
    "nan position": estimate(0, position=[NAN, 0.2]),
    "inf velocity": estimate(0, velocity=[0.0, INF]),
    "-inf position": estimate(0, position=[-INF, 0.2]),
    "nan reference": reference(position=(NAN, 0.1)),
    "inf reference velocity": reference(velocity=(INF, 0.0)),
    "nan reference acceleration": reference(acceleration=(0.0, NAN)),
}


def test_controller_refuses_nonfinite_estimates_and_references_counts_them_and_changes_nothing(
        rclpy_context):
    valid = [reference()] + [estimate(k) for k in range(len(CONTROLLER_BAD) + 3)]
    twin, _ = controller_run(valid)
    sequence = [valid[0]]
    for k, msg in enumerate(valid[1:]):
        sequence.append(msg)
        if k < len(CONTROLLER_BAD):
            bad = list(CONTROLLER_BAD.values())[k]
            if isinstance(bad, StateEstimate):
                bad.header.stamp = stamp_msg(T0_NS + (k + 1) * PERIOD_NS)
            sequence.append(bad)
    outputs, refusals = controller_run(sequence)
    assert same_commands(outputs, twin), "a refused message changed the controller's commands"
    assert refusals == len(CONTROLLER_BAD)


def test_controller_refuses_old_estimate_stamps(rclpy_context):
    valid = [reference()] + [estimate(k) for k in range(6)]
    twin, _ = controller_run(valid)
    outputs, refusals = controller_run(valid[:4] + [estimate(1, position=[0.6, 0.6])] + valid[4:])
    assert same_commands(outputs, twin)
    assert refusals == 1


@pytest.mark.parametrize("bad", ["huge estimate", "huge reference"])
def test_controller_refuses_huge_values(rclpy_context, bad):
    valid = [reference()] + [estimate(k) for k in range(6)]
    sequence = list(valid)
    if bad == "huge estimate":
        # the huge estimate takes the place of tick 2's: the twin is fed the valid ones without it
        del valid[3]
        sequence[3] = estimate(2, position=[1e300, 0.2])
    else:
        sequence.insert(3, reference(position=(1e300, 0.1)))
    twin, _ = controller_run(valid)
    outputs, refusals = controller_run(sequence)
    assert same_commands(outputs, twin), f"the {bad} changed the controller's commands"
    assert refusals == 1


@pytest.mark.parametrize("gap", [0.5, 3.0], ids=["0.5s", "3s-counted-as-a-restart"])
def test_after_an_estimate_gap_the_controller_holds_where_the_joints_are(rclpy_context, gap):
    """A gap in the estimates longer than ESTIMATE_GAP: the reference from before is stale.

    The network to the driver down; beyond 1 s the stamps' jump also counts as a restart. The
    reference from before is stale, the controller
    holds the joints where the first estimate after the gap has them and starts from 0 V, instead
    of driving the plant back to a set point it had before the gap.
    """
    from pantograph_control.controller_node import ESTIMATE_GAP

    assert gap > ESTIMATE_GAP
    h = make_controller()
    try:
        h.feed("reference/joints", [reference(position=(0.35, 0.15))],
               until=lambda: h.node._reference is not None)
        rest = [0.30, 0.25]
        before = [estimate(k, position=rest, velocity=[0.0, 0.0]) for k in range(5)]
        after_k = 5 + round(gap / (PERIOD_NS * 1e-9))
        after = [estimate(k, position=rest, velocity=[0.0, 0.0]) for k in range(after_k, after_k
                                                                                + 5)]
        h.feed("state_estimate", before + after)
        h.drain()
        ticks = sorted(h.outputs)
        pushing = np.abs(h.outputs[ticks[4]].voltage).max()
        held = [np.abs(h.outputs[t].voltage).max() for t in ticks[5:]]
        assert pushing > 0.5, "the set point before the gap should drive the joints"
        assert list(h.node._reference[0]) == rest, (
            "the reference from before the gap is still in force")
        assert h.node.counters["stale_references"] == 1
        assert max(held) < 0.2, f"after the gap the controller still drives the joints: {held} V"
    finally:
        h.close()


# The loop nodes' input of each tick: the observer's joint_states, the controller's estimates.
LOOP_INPUTS = {
    "observer": (lambda: make_observer(), "joint_states", lambda k: joint_states(k)),
    "controller": (lambda: make_controller(), "state_estimate", lambda k: estimate(k)),
}


@pytest.mark.parametrize("node", sorted(LOOP_INPUTS))
def test_loop_node_survives_a_negative_stamp(rclpy_context, node):
    make, topic, message = LOOP_INPUTS[node]
    h = make()
    try:
        h.feed(topic, [message(0), message(1)])
        msg = message(2)
        msg.header.stamp.sec = -1
        survives(h, topic, msg, f"{topic} stamped sec=-1")
        h.feed(topic, [message(2)])
        assert h.refusals() == 1
    finally:
        h.close()


@pytest.mark.parametrize("node", sorted(LOOP_INPUTS))
def test_loop_node_is_not_stalled_by_one_stamp_from_the_far_future(rclpy_context, node):
    """One input stamped an hour ahead (a stray publisher) must not make the later ones "old".

    Every genuine one after it "old": the loop would stop for an hour.
    """
    make, topic, message = LOOP_INPUTS[node]
    h = make()
    try:
        h.feed(topic, [message(k) for k in range(3)] + [message(3 + HOUR_TICKS)])
        h.feed(topic, [message(k) for k in range(3, 8)])
        h.drain()
        assert all(T0_NS + k * PERIOD_NS in h.outputs for k in range(3, 8)), (
            f"the genuine {topic} after a far-future stamp are dropped as old")
    finally:
        h.close()


# ------------------------------------------------------------------------------ ik
def make_ik():
    from pantograph_kinematics.ik_node import IkNode

    return Harness("ik", IkNode(cli_args=CLI, parameter_overrides=params(marker_rate=0.0)),
                   JointReference, "reference/joints")


def point(k: int, x: float, y: float) -> PointStamped:
    msg = PointStamped()
    msg.header.stamp = stamp_msg(T0_NS + k * PERIOD_NS)
    msg.point.x, msg.point.y = x, y
    return msg


def test_ik_refuses_nonfinite_huge_and_outside_references_counts_them_and_keeps_the_last(
        rclpy_context):
    h = make_ik()
    try:
        good = [point(k, 0.1524 + 0.0002 * k, 0.1524) for k in range(4)]
        h.feed("reference/ee", good[:2], qos=DEFAULT_QOS)
        before = h.refusals()
        bad = [point(2, NAN, 0.15), point(2, 0.15, INF), point(2, -INF, NAN), point(2, 1e300,
                                                                                    0.15),
               point(2, 0.0, 0.0), point(2, 0.6, 0.6)]
        h.feed("reference/ee", bad, qos=DEFAULT_QOS)
        h.drain()
        assert h.refusals() == before + len(bad)
        assert sorted(h.outputs) == [T0_NS, T0_NS + PERIOD_NS], "a refused reference was published"
        h.feed("reference/ee", good[2:], qos=DEFAULT_QOS)
        h.drain()
        assert len(h.outputs) == 4
        ref = h.outputs[T0_NS + 2 * PERIOD_NS]
        # the refused left no gap
        assert np.all(np.isfinite(ref.velocity)) and np.abs(ref.velocity).max() < 1.0
    finally:
        h.close()


def test_ik_counts_the_joint_states_it_cannot_use(rclpy_context):
    """joint_states -> end_effector.

    NaN/inf angles, a wrong size and angles where the linkage cannot close give no end_effector,
    and each is counted on /diagnostics.
    """
    from pantograph_kinematics.ik_node import IkNode

    h = Harness("ik", IkNode(cli_args=CLI, parameter_overrides=params(marker_rate=0.0)),
                PointStamped, "end_effector", DEFAULT_QOS)
    try:
        h.feed("joint_states", [joint_states(0)])
        before = h.refusals()
        bad = [joint_states(1, position=[NAN, 0.0]), joint_states(2, position=[0.0, INF]),
               joint_states(3, position=[0.1]), joint_states(4, position=[0.1, 0.2, 0.3]),
               joint_states(5, position=[1e300, 0.0]), joint_states(6, position=[1.5, -1.5])]
        for msg in bad:
            h.publish("joint_states", msg)
        h.feed("joint_states", [joint_states(7)])
        h.drain()
        assert sorted(h.outputs) == [T0_NS, T0_NS + 7 * PERIOD_NS]
        assert h.refusals() == before + len(bad), "joint_states the ik cannot use are not counted"
    finally:
        h.close()


def test_ik_survives_a_negative_reference_stamp(rclpy_context):
    h = make_ik()
    try:
        msg = point(0, 0.1524, 0.1524)
        msg.header.stamp.sec = -1
        h.pubs["reference/ee"] = h.rig.probe.create_publisher(PointStamped, "reference/ee",
                                                              DEFAULT_QOS)
        survives(h, "reference/ee", msg, "reference/ee stamped sec=-1")
        h.feed("reference/ee", [point(1, 0.1524, 0.1524)], qos=DEFAULT_QOS)
        h.drain()
        assert T0_NS + PERIOD_NS in h.outputs
    finally:
        h.close()


# ------------------------------------------------------------------------------
# trajectory_generator/path_in
def make_generator():
    from pantograph_kinematics.trajectory_generator_node import TrajectoryGeneratorNode

    # alone, no joint_states: the measurement timeout off (tested in test_cli_behaviour.py)
    return Harness("generator", TrajectoryGeneratorNode(cli_args=CLI,
                                                        parameter_overrides=params(
                                                            rate=RATE, measurement_timeout=0.0)),
                   PointStamped, "reference/ee", DEFAULT_QOS)


def nav_path(points: list[tuple[float, float, float]]) -> Path:
    """(t [s], x, y) -> nav_msgs/Path whose pose stamps are T0 + t."""
    msg = Path()
    msg.header.frame_id = "pantograph_base"
    for t, x, y in points:
        pose = PoseStamped()
        pose.header.stamp = stamp_msg(T0_NS + int(t * 1e9)) if t >= 0 else stamp_msg(0)
        if t < 0:
            pose.header.stamp.sec = -5
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


C = 0.1524  # the default centre [m]
BAD_PATHS = {
    "empty": [],
    "unordered stamps": [(0.0, C, C), (2.0, C + 0.01, C), (1.0, C + 0.02, C)],
    "duplicate stamps": [(0.0, C, C), (1.0, C + 0.01, C), (1.0, C + 0.015, C), (2.0, C + 0.02, C)],
    "outside the workspace": [(0.0, C, C), (20.0, 0.0, 0.02)],
    "nan pose": [(0.0, C, C), (1.0, NAN, C)],
    "inf pose": [(0.0, C, C), (1.0, C, INF)],
    "huge pose": [(0.0, C, C), (1.0, 1e300, C)],
    "too fast": [(0.0, C, C), (0.01, C + 0.05, C)],
}


@pytest.fixture
def generator(rclpy_context):
    from pantograph_msgs.srv import StartTrajectory

    h = make_generator()
    tell_end_effector(h.rig, h.node)
    request = StartTrajectory.Request()
    request.spec.shape = "circle"
    request.spec.revolutions = 2.0
    reply = h.rig.call(StartTrajectory, "trajectory_generator/start", request)
    assert reply.success, reply.message
    yield h
    h.close()


def refused_path(h: Harness, poses) -> None:
    running = h.node.trajectory
    before = h.node.counters["refused"]
    h.publish("trajectory_generator/path_in", nav_path(poses), qos=DEFAULT_QOS)
    h.rig.spin_until(lambda: h.node.counters["refused"] > before
                     or h.node.trajectory is not running, 5.0,
                     "the generator to decide")
    assert h.node.trajectory is running, f"the path was accepted: {h.node.trajectory.kind}"
    assert "refused" not in h.node.last_refusal or h.node.last_refusal, "no reason given"


@pytest.mark.parametrize("case", list(BAD_PATHS))
def test_path_in_malformed_paths_are_refused_counted_and_the_running_path_goes_on(generator, case):
    h = generator
    before = h.refusals()
    refused_path(h, BAD_PATHS[case])
    n = len(h.outputs)
    h.rig.spin_for(0.1)
    assert len(h.outputs) > n, "the running path stopped streaming"
    assert h.refusals() == before + 1


def test_unreadable_end_effector_and_controller_state_bytes_are_dropped_and_the_path_goes_on(
        generator):
    """Bytes that are not the message (a truncated CDR): logged and dropped, nothing changes."""
    from types import SimpleNamespace

    h = generator
    measured = None if h.node.measured is None else tuple(h.node.measured)
    job = h.node._job = SimpleNamespace(wants_saturation=lambda: True, saturation=[])
    try:
        h.node._on_end_effector(b"\x00\x01\x00\x00\x05")
        h.node._on_controller_state(b"\x00\x01\x00\x00\x05")
    finally:
        h.node._job = None
    assert (None if h.node.measured is None else tuple(h.node.measured)) == measured
    assert job.saturation == []
    n = len(h.outputs)
    h.rig.spin_for(0.1)
    assert len(h.outputs) > n, "the running path stopped streaming"


def test_path_in_with_negative_stamps_is_refused_and_the_generator_survives(generator):
    h = generator
    h.publish("trajectory_generator/path_in", nav_path([(0.0, C, C), (-1.0, C + 0.01, C)]),
              qos=DEFAULT_QOS)
    try:
        h.rig.spin_for(0.3)
    except Exception as exc:  # noqa: BLE001 - the failure under test
        pytest.fail("a path_in with a pose stamped sec=-5 raised out of the generator's "
                    f"callback: {exc!r}")
    assert h.node.counters["refused"] == 1


def test_path_in_spanning_years_is_refused_and_the_generator_survives(generator):
    """Pose stamps 10 years apart: a trajectory of 3e8 s sampled at 5 ms does not fit in memory."""
    h = generator
    h.publish("trajectory_generator/path_in", nav_path([(0.0, C, C), (3e8, C + 0.01, C)]),
              qos=DEFAULT_QOS)
    try:
        with memory_cap():
            h.rig.spin_for(0.5)
    except Exception as exc:  # noqa: BLE001 - the failure under test
        pytest.fail(f"a path_in spanning 3e8 s raised out of the generator's callback: {exc!r}")
    assert h.node.counters["refused"] == 1
