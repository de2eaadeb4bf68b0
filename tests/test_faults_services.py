"""Bad values in every field of the services and actions.

Those of ik/compute, trajectory_generator/start, follow_path and controller/configure (and the
observer/controller parameters), unknown names, unstable designs, malformed paths (issue 9;
RELIABILITY.md). The driver's and the simulator's services are in test_faults_driver.py.

Each refusal must be a clear error (success false, a message naming the field or constraint), be
counted on the node's /diagnostics, and change nothing (the running path / design stays).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.action import ActionClient

from pantograph_msgs.action import FollowPath
from pantograph_msgs.msg import DesignParameter, PathSpec
from pantograph_msgs.srv import ComputeIK, ConfigureController, StartTrajectory

from test_faults_common import (CLI, DEFAULT_QOS, Rig, memory_cap, params, refusal_total,
                                stamp_msg, tell_end_effector)

NAN, INF = math.nan, math.inf
C = 0.1524  # the default centre [m]


# ------------------------------------------------------------------------------ ik/compute
def test_ik_compute_refuses_nonfinite_and_huge_points_names_the_constraint_and_counts(
        rclpy_context):
    from pantograph_kinematics.ik_node import IkNode

    rig = Rig()
    try:
        rig.add("ik", IkNode(cli_args=CLI, parameter_overrides=params(marker_rate=0.0)))
        ok = rig.call(ComputeIK, "ik/compute", ComputeIK.Request(point=Point(x=C, y=C)))
        assert ok.success and np.all(np.isfinite(ok.position))
        before = refusal_total(rig.diagnostics("ik")[0])
        bad = [(NAN, C), (C, INF), (-INF, NAN), (1e300, C), (C, -1e300)]
        for x, y in bad:
            reply = rig.call(ComputeIK, "ik/compute", ComputeIK.Request(point=Point(x=x, y=y)))
            assert not reply.success and reply.violated_constraint and reply.message, (x, y)
            assert list(reply.position) == [0.0, 0.0]
        assert refusal_total(rig.diagnostics("ik")[0]) == before + len(bad), (
            "refused ik/compute calls are not counted")
    finally:
        rig.close()


# ------------------------------------------------------------------------------
# trajectory_generator/start
def spec(shape: str = "circle", **fields) -> PathSpec:
    s = PathSpec(shape=shape)
    for name, value in fields.items():
        if name == "waypoints":
            s.waypoints = [Point(x=float(x), y=float(y)) for x, y in value]
        elif name == "center":
            s.center = Point(x=float(value[0]), y=float(value[1]))
        elif name == "poses":
            for t, x, y in value:
                pose = PoseStamped()
                pose.header.stamp = stamp_msg(int(t * 1e9))
                pose.pose.position.x, pose.pose.position.y = float(x), float(y)
                s.path.poses.append(pose)
        else:
            setattr(s, name, value)
    return s


#: case -> (PathSpec, words of which the refusal message must contain one)
BAD_SPECS = {
    "unknown shape": (spec("star"), ("shape",)),
    "point without waypoint": (spec("point"), ("waypoint",)),
    "nan waypoint": (spec("point", waypoints=[(NAN, C)]), ("waypoint", "goal", "finite")),
    "inf waypoint": (spec("polyline", waypoints=[(C, C), (INF, C)]), ("waypoint", "finite")),
    "huge waypoint": (spec("point", waypoints=[(1e300, C)]), ("waypoint", "goal", "workspace",
                                                              "reach")),
    "outside waypoint": (spec("point", waypoints=[(0.0, 0.02)]), ("workspace", "lambda", "alpha",
                                                                  "theta", "reach")),
    "nan center": (spec(center=(NAN, C)), ("center",)),
    "inf center": (spec(center=(C, INF)), ("center",)),
    "huge center": (spec(center=(1e300, C)), ("center", "workspace", "reach")),
    "nan size": (spec(size=NAN), ("size",)),
    "inf size": (spec(size=INF), ("size",)),
    "negative size": (spec(size=-0.01), ("size",)),
    "huge size": (spec(size=1e300), ("size", "radius")),
    "nan angular_rate": (spec(angular_rate=NAN), ("angular_rate",)),
    "negative angular_rate": (spec(angular_rate=-1.0), ("angular_rate",)),
    "huge angular_rate": (spec(angular_rate=1e300), ("angular_rate",)),
    "nan revolutions": (spec(revolutions=NAN), ("revolutions",)),
    "inf revolutions": (spec(revolutions=INF), ("revolutions",)),
    "negative revolutions": (spec(revolutions=-1.0), ("revolutions",)),
    "nan max_velocity": (spec(max_velocity=NAN), ("max_velocity",)),
    "negative max_velocity": (spec(max_velocity=-0.1), ("max_velocity",)),
    "huge max_velocity": (spec(max_velocity=1e300), ("max_velocity",)),
    "inf max_acceleration": (spec(max_acceleration=INF), ("max_acceleration",
                                                          "max_velocity/max_acceleration")),
    "huge max_acceleration": (spec(max_acceleration=1e300), ("max_acceleration",)),
    "empty path": (spec("path"), ("path", "pose")),
    "unordered path": (spec("path", poses=[(1.0, C, C), (3.0, C + 0.01, C), (2.0, C + 0.02, C)]),
                       ("stamp",)),
    "duplicate stamps": (spec("path", poses=[(1.0, C, C), (2.0, C + 0.01, C), (2.0, C + 0.015,
                                                                               C)]), ("stamp",)),
    "path outside": (spec("path", poses=[(1.0, C, C), (30.0, 0.0, 0.02)]),
                     ("workspace", "lambda", "alpha", "theta", "reach")),
    "nan path pose": (spec("path", poses=[(1.0, C, C), (2.0, NAN, C)]), ("finite", "xy")),
}
#: Requests whose trajectory would not fit in memory (the node must refuse them, not die).
ENORMOUS_SPECS = {
    "a million revolutions": spec(revolutions=1e6),
    "angular rate 1e-12 rad/s": spec(angular_rate=1e-12),
    "max_velocity 1e-300 m/s": spec("point", waypoints=[(C + 0.01, C)], max_velocity=1e-300),
}


def add_generator(rig: Rig) -> tuple:
    """Add a generator (250 Hz, no measurement timeout) told the end effector.

    Return the node and the list the probe appends every reference/ee to.
    """
    from pantograph_kinematics.trajectory_generator_node import TrajectoryGeneratorNode

    node = rig.add("generator", TrajectoryGeneratorNode(
        cli_args=CLI, parameter_overrides=params(rate=250.0, measurement_timeout=0.0)))
    tell_end_effector(rig, node)
    refs: list[PointStamped] = []
    rig.probe.create_subscription(PointStamped, "reference/ee", refs.append, DEFAULT_QOS)
    return node, refs


@pytest.fixture
def generator(rclpy_context):
    """Run a generator alone: no driver, so no joint_states.

    Its measurement timeout is off (on a loaded machine the cases took longer than its 0.5 s and
    the running path stopped under them; the timeout is tested in test_cli_behaviour.py).
    """
    rig = Rig()
    node, refs = add_generator(rig)
    reply = rig.call(StartTrajectory, "trajectory_generator/start",
                     StartTrajectory.Request(spec=spec(revolutions=3.0)))
    assert reply.success, reply.message
    rig.spin_until(lambda: len(refs) > 5, 5.0, "the running circle")
    yield rig, node, refs
    rig.close()


def test_start_refuses_every_bad_field_with_a_clear_message_counts_it_and_the_path_goes_on(
        generator):
    rig, node, refs = generator
    running = node.trajectory
    before = refusal_total(rig.diagnostics("generator")[0])
    problems = []
    for case, (bad, words) in BAD_SPECS.items():
        reply = rig.call(StartTrajectory, "trajectory_generator/start",
                         StartTrajectory.Request(spec=bad))
        if reply.success:
            problems.append(f"{case}: accepted ({reply.message})")
        elif not any(w in reply.message for w in words):
            problems.append(f"{case}: unclear message {reply.message!r}")
        if node.trajectory is not running:
            problems.append(f"{case}: the running path was replaced")
    assert not problems, "\n".join(problems)
    n = len(refs)
    rig.spin_for(0.1)
    assert len(refs) > n, "the running path stopped"
    assert refusal_total(rig.diagnostics("generator")[0]) == before + len(BAD_SPECS)


@pytest.mark.parametrize("case", list(ENORMOUS_SPECS))
def test_start_refuses_a_path_too_long_to_sample_and_survives(generator, case):
    rig, node, refs = generator
    running = node.trajectory
    try:
        with memory_cap():
            reply = rig.call(StartTrajectory, "trajectory_generator/start",
                             StartTrajectory.Request(spec=ENORMOUS_SPECS[case]), timeout=30.0)
    except MemoryError as exc:
        pytest.fail(f"{case}: the start service raised out of the generator: {exc!r}")
    assert not reply.success, f"{case}: accepted ({reply.message})"
    assert node.trajectory is running


def follow(rig: Rig, bad: PathSpec):
    client = ActionClient(rig.probe, FollowPath, "follow_path")
    try:
        rig.spin_until(client.server_is_ready, 5.0, "follow_path")
        future = client.send_goal_async(FollowPath.Goal(spec=bad))
        rig.spin_until(future.done, 10.0, "the goal response")
        handle = future.result()
        assert handle.accepted
        result = handle.get_result_async()
        rig.spin_until(result.done, 10.0, "the result")
        return result.result()
    finally:
        client.destroy()


@pytest.mark.parametrize("case", ["nan size", "empty path", "unordered path", "path outside"])
def test_follow_path_with_a_bad_spec_is_aborted_with_the_reason_counted_and_the_path_goes_on(
        generator, case):
    rig, node, refs = generator
    running = node.trajectory
    before = refusal_total(rig.diagnostics("generator")[0])
    bad, words = BAD_SPECS[case]
    answer = follow(rig, bad)
    assert answer.status == GoalStatus.STATUS_ABORTED
    assert not answer.result.success and any(w in answer.result.message
                                             for w in words), answer.result.message
    assert node.trajectory is running
    assert refusal_total(rig.diagnostics("generator")[0]) == before + 1


def test_follow_path_too_long_to_sample_is_aborted_and_the_generator_survives(generator):
    rig, node, refs = generator
    running = node.trajectory
    try:
        with memory_cap():
            answer = follow(rig, ENORMOUS_SPECS["a million revolutions"])
    except MemoryError as exc:
        pytest.fail(f"follow_path raised out of the generator: {exc!r}")
    assert answer.status == GoalStatus.STATUS_ABORTED and not answer.result.success
    assert "revolutions" in answer.result.message or "long" in answer.result.message, (
        answer.result.message)
    assert node.trajectory is running


def test_a_new_path_starts_at_the_point_it_was_planned_from(rclpy_context):
    """Realtime: the first reference/ee of a path is its start point.

    However long building and publishing the path took (a 30-revolution circle: ~30 000 poses on
    ``path``).
    """
    rig = Rig()
    try:
        node, refs = add_generator(rig)
        reply = rig.call(StartTrajectory, "trajectory_generator/start",
                         StartTrajectory.Request(spec=spec(revolutions=30.0)), timeout=60.0)
        assert reply.success, reply.message
        rig.spin_until(lambda: refs, 10.0, "the first reference")
        first = np.array([refs[0].point.x, refs[0].point.y])
        start = node.trajectory.xy[0]
        assert np.hypot(*(first - start)) < 1e-3, (
            f"the first reference is {np.hypot(*(first - start)) * 1e3:.1f} mm past the path's "
            "start")
    finally:
        rig.close()


def test_a_path_requested_before_the_first_clock_message_does_not_jump(rclpy_context):
    """use_sim_time and no /clock yet (ROS time 0).

    A path started then must not be sampled from t0 = 0 once /clock arrives (that is its end):
    refused, or started when the clock runs.
    """
    from rosgraph_msgs.msg import Clock as ClockMsg

    from pantograph_common.node_support import LOOP_QOS
    from pantograph_kinematics.trajectory_generator_node import TrajectoryGeneratorNode

    rig = Rig()
    try:
        node = rig.add("generator", TrajectoryGeneratorNode(
            cli_args=CLI, parameter_overrides=params(rate=250.0, use_sim_time=True)))
        tell_end_effector(rig, node)
        refs: list[PointStamped] = []
        rig.probe.create_subscription(PointStamped, "reference/ee", refs.append, DEFAULT_QOS)
        clock = rig.probe.create_publisher(ClockMsg, "/clock", LOOP_QOS)
        reply = rig.call(StartTrajectory, "trajectory_generator/start",
                         StartTrajectory.Request(spec=spec()))
        t = 20.0
        for _ in range(50):
            clock.publish(ClockMsg(clock=stamp_msg(int(t * 1e9))))
            t += 0.004
            rig.spin_for(0.005)
        if reply.success:
            rig.spin_until(lambda: refs, 5.0, "a reference")
            first = np.array([refs[0].point.x, refs[0].point.y])
            assert np.hypot(*(first - node.trajectory.xy[0])) < 1e-3, (
                f"the reference jumped {np.hypot(*(first - node.trajectory.xy[0])) * 1e3:.1f} mm "
                "into the path")
        else:
            assert not refs and "clock" in reply.message
    finally:
        rig.close()


def test_ros_time_jumping_back_stops_the_path_and_holds_the_last_reference(rclpy_context):
    """A restarted simulator sends /clock from 0 again.

    Sampling the running path at now - t0 would put the reference at the path's start (a jump of
    several cm). The path stops instead, the reference holds where it was, the jump is counted and
    the follow_path goal is aborted with why.
    """
    from rosgraph_msgs.msg import Clock as ClockMsg

    from pantograph_common.node_support import LOOP_QOS
    from pantograph_kinematics.trajectory_generator_node import TrajectoryGeneratorNode

    rig = Rig()
    client = ActionClient(rig.probe, FollowPath, "follow_path")
    try:
        node = rig.add("generator", TrajectoryGeneratorNode(
            cli_args=CLI, parameter_overrides=params(rate=250.0, use_sim_time=True)))
        refs: list[PointStamped] = []
        rig.probe.create_subscription(PointStamped, "reference/ee", refs.append, DEFAULT_QOS)
        clock = rig.probe.create_publisher(ClockMsg, "/clock", LOOP_QOS)
        now = [20.0]

        def ticking(condition):  # /clock advances 4 ms per 4 ms of wall time while waiting
            def check() -> bool:
                clock.publish(ClockMsg(clock=stamp_msg(int(now[0] * 1e9))))
                now[0] += 0.004
                rig.spin_for(0.004)
                return condition()
            return check

        rig.spin_until(ticking(lambda: node.get_clock().now().nanoseconds > 0), 5.0,
                       "/clock to reach the generator")
        tell_end_effector(rig, node)
        rig.spin_until(ticking(client.server_is_ready), 5.0, "follow_path")
        sent = client.send_goal_async(FollowPath.Goal(spec=spec()))
        rig.spin_until(ticking(sent.done), 10.0, "the goal response")
        assert sent.result().accepted
        result = sent.result().get_result_async()
        start = node.trajectory.xy[0]
        rig.spin_until(ticking(lambda: refs and np.hypot(refs[-1].point.x - start[0],
                                                         refs[-1].point.y - start[1]) > 5e-3),
                       20.0, "the path to move 5 mm from its start")
        before = np.array([refs[-1].point.x, refs[-1].point.y])
        n = len(refs)
        now[0] = 0.0  # the restarted simulator's clock
        # the hold is published for hold_time (0.05 s: ~12 references at 250 Hz), then nothing
        rig.spin_until(ticking(lambda: len(refs) > n + 5), 10.0, "references after the jump")
        after = np.array([[r.point.x, r.point.y] for r in refs[n:]])
        moved = np.hypot(*(after - before).T).max()
        assert moved < 1e-3, f"the reference moved {moved * 1e3:.1f} mm after ROS time jumped back"
        assert node.counters["clock_jumps"] == 1
        rig.spin_until(ticking(result.done), 10.0, "the follow_path result")
        answer = result.result()
        assert answer.status == GoalStatus.STATUS_ABORTED, answer.status
        assert not answer.result.success and "jumped back" in answer.result.message, (
            answer.result.message)
    finally:
        client.destroy()
        rig.close()


# ------------------------------------------------------------------------------
# controller/configure
@pytest.fixture
def loop_nodes(rclpy_context):
    from pantograph_control.controller_node import ControllerNode
    from pantograph_control.observer_node import ObserverNode

    rig = Rig()
    observer = rig.add("observer", ObserverNode(cli_args=CLI))  # the YAML's 1 kHz
    controller = rig.add("controller", ControllerNode(cli_args=CLI))
    yield rig, controller, observer
    rig.close()


def design(**values) -> list[DesignParameter]:
    return [DesignParameter(name=k, values=[float(x) for x in v]) for k, v in values.items()]


BAD_CONFIGURATIONS = {
    "unknown controller": ("pid", "", []),
    "unknown observer": ("", "particle_filter", []),
    "unknown parameter": ("state_feedback_lq", "", design(gain=[1.0])),
    "nan lq r": ("state_feedback_lq", "", design(r=[NAN])),
    "inf lq r": ("state_feedback_lq", "", design(r=[INF])),
    "negative lq r": ("state_feedback_lq", "", design(r=[-1.0])),
    "huge lq r": ("state_feedback_lq", "", design(r=[1e300])),
    "unstable poles": ("state_feedback_place", "", design(poles=[13.0, -15.0, -17.0])),
    "two poles": ("state_feedback_place", "", design(poles=[-13.0, -15.0])),
    "no poles": ("state_feedback_place", "", design(poles=[])),
    "huge poles": ("state_feedback_place", "", design(poles=[-1e6, -1.1e6, -1.2e6])),
    "nan pole": ("state_feedback_place", "", design(poles=[NAN, -15.0, -17.0])),
    "negative kp": ("p", "", design(kp=[-5.0])),
    "huge kp": ("p", "", design(kp=[1e300])),
    "pv kp without kv": ("pv", "", design(kp=[15.5])),
    "unstable observer poles": ("state_feedback_lq", "luenberger",
                                design(observer_poles=[400.0, -100.0])),
    "nan observer q": ("state_feedback_lq", "kalman", design(observer_q=[NAN])),
    "negative peak time": ("pv", "", design(peak_time=[-0.3])),
}


def configure(rig: Rig, controller: str, observer: str, parameters):
    request = ConfigureController.Request(controller=controller, observer=observer,
                                          parameters=parameters)
    return rig.call(ConfigureController, "controller/configure", request)


def test_configure_refuses_unknown_names_invalid_and_unstable_designs_and_the_running_one_stays(
        loop_nodes):
    rig, controller, observer = loop_nodes
    running, settings, obs = controller.controller, controller.settings, observer.observer
    before = refusal_total(rig.diagnostics("controller")[0])
    problems = []
    for case, (name, obs_name, parameters) in BAD_CONFIGURATIONS.items():
        reply = configure(rig, name, obs_name, parameters)
        if reply.success:
            problems.append(f"{case}: accepted ({reply.message})")
        elif not reply.message.startswith("refused") or "stays in charge" not in reply.message:
            problems.append(f"{case}: unclear message {reply.message!r}")
        rig.spin_for(0.02)
        if controller._pending is not None or controller.controller is not running:
            problems.append(f"{case}: a refused design was queued")
    assert not problems, "\n".join(problems)
    assert controller.settings is settings and observer.observer is obs
    assert controller.get_parameter("controller").value == settings.controller
    assert observer.get_parameter("observer").value == settings.observer
    assert refusal_total(rig.diagnostics("controller")[0]) == before + len(BAD_CONFIGURATIONS)


def set_parameter(rig: Rig, node: str, name: str, value) -> list:
    pv = ParameterValue()
    if isinstance(value, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, list):
        pv.type, pv.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, value
    else:
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, value
    reply = rig.call(SetParameters, f"{node}/set_parameters",
                     SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)]))
    return reply.results


#: (node, parameter, bad value, parameters to set first so that the bad one is in use)
BAD_PARAMETERS = [
    ("controller", "controller", "pid", {}),
    ("controller", "observer", "particle_filter", {}),
    ("controller", "place.kalman.poles", [13.0, -15.0, -17.0],
     {"controller": "state_feedback_place"}),
    ("controller", "place.kalman.poles", [-13.0, -15.0], {"controller": "state_feedback_place"}),
    ("observer", "observer", "particle_filter", {}),
    ("observer", "luenberger.poles", [400.0, -100.0], {"observer": "luenberger"}),
    ("observer", "luenberger.poles", [-400.0], {"observer": "luenberger"}),
]


@pytest.mark.parametrize("node,name,value,first", BAD_PARAMETERS,
                         ids=[f"{n}-{p}-{v}" for n, p, v, _ in BAD_PARAMETERS])
def test_bad_parameters_in_use_are_refused_counted_and_change_nothing(loop_nodes, node, name,
                                                                      value, first):
    rig, controller, observer = loop_nodes
    target = controller if node == "controller" else observer
    for key, good in first.items():
        assert set_parameter(rig, node, key, good)[0].successful
    old = target.get_parameter(name).value
    before = refusal_total(rig.diagnostics(node)[0])
    result = set_parameter(rig, node, name, value)[0]
    assert not result.successful and result.reason, f"{name} := {value} accepted"
    assert target.get_parameter(name).value == old
    assert refusal_total(rig.diagnostics(node)[0]) == before + 1


@pytest.mark.parametrize("node,name", [("controller", "lq.kalman.r"),
                                       ("controller", "pv.peak_time"), ("controller", "p.kp"),
                                       ("observer", "kalman.q"), ("observer",
                                                                  "derivative.cutoff")])
def test_nonfinite_parameters_are_refused_by_their_range(loop_nodes, node, name):
    """Refused by rclpy's descriptor range before the node sees them (so not counted by it)."""
    rig, controller, observer = loop_nodes
    target = controller if node == "controller" else observer
    old = target.get_parameter(name).value
    for bad in (NAN, INF, -INF, 1e300, -5.0):
        result = set_parameter(rig, node, name, bad)[0]
        assert not result.successful and result.reason, (name, bad)
        assert target.get_parameter(name).value == old
