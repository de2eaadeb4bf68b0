"""What a ROS user hits at the command line.

The generator's hold, one source of truth for the observer, safety events in the log, plain
numbers; the main job's figures per experiment and independent of what ran before. In-process
nodes over real topics; no timed assertions.
"""
from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import Trigger

from pantograph_msgs.msg import PathSpec
from pantograph_msgs.srv import ResetSimulation, StartTrajectory

from test_faults_common import CLI, DEFAULT_QOS, Rig, params, tell_end_effector

C = 0.1524  # the default centre [m]


# ------------------------------------------------------------------ item 1: the generator falls
# silent
@pytest.fixture
def generator(rclpy_context):
    from pantograph_kinematics.trajectory_generator_node import TrajectoryGeneratorNode

    rig = Rig()
    node = rig.add("generator", TrajectoryGeneratorNode(cli_args=CLI,
                                                        parameter_overrides=params(rate=250.0)))
    tell_end_effector(rig, node, (C, C))
    refs: list[PointStamped] = []
    rig.probe.create_subscription(PointStamped, "reference/ee", refs.append, DEFAULT_QOS)
    yield rig, node, refs
    rig.close()


def silent_after(rig: Rig, node, refs: list) -> list:
    """Wait until the generator says it is idle, then spin as long again: no reference may come."""
    rig.spin_until(lambda: node.follower.quiet, 20.0, "the generator to fall silent")
    n = len(refs)
    rig.spin_for(0.3)  # 75 periods at 250 Hz
    assert len(refs) == n, f"{len(refs) - n} references/ee after the generator went idle"
    return refs


def test_after_a_path_ends_the_generator_publishes_nothing_and_a_hand_published_point_stays(
        generator):
    rig, node, refs = generator
    spec = PathSpec(shape=PathSpec.SHAPE_POINT)
    spec.waypoints.append(type(spec.center)(x=C + 0.005, y=C))
    reply = rig.call(StartTrajectory, "trajectory_generator/start",
                     StartTrajectory.Request(spec=spec))
    assert reply.success, reply.message
    silent_after(rig, node, refs)
    last = refs[-1].point
    assert abs(last.x - (C + 0.005)) < 1e-9 and abs(last.y - C) < 1e-9, (
        "the last reference is not the path's end")
    # the path's end was published at rest for hold_time: several samples of the end point
    end = [r for r in refs if abs(r.point.x - last.x) < 1e-12 and abs(r.point.y - last.y) < 1e-12]
    assert len(end) >= 5, len(end)
    # a point published by hand (ros2 topic pub --once) is the last word on the topic
    hand = rig.probe.create_publisher(PointStamped, "reference/ee", DEFAULT_QOS)
    rig.spin_until(lambda: hand.get_subscription_count() >= 1, 5.0, "the probe's own subscription")
    hand.publish(PointStamped(point=type(last)(x=C - 0.01, y=C)))
    rig.spin_until(lambda: abs(refs[-1].point.x - (C - 0.01)) < 1e-12, 5.0,
                   "the hand-published point")
    n = len(refs)
    rig.spin_for(0.3)
    assert len(refs) == n and abs(refs[-1].point.x - (C - 0.01)) < 1e-12, (
        "the hand-published point was overwritten")


def test_after_stop_the_generator_holds_briefly_then_publishes_nothing(generator):
    rig, node, refs = generator
    reply = rig.call(StartTrajectory, "trajectory_generator/start",
                     StartTrajectory.Request(spec=PathSpec(shape=PathSpec.SHAPE_CIRCLE,
                                                           revolutions=3.0)))
    assert reply.success, reply.message
    rig.spin_until(lambda: len(refs) > 10, 5.0, "the running circle")
    stopped = rig.call(Trigger, "trajectory_generator/stop", Trigger.Request())
    assert stopped.success and "holding" in stopped.message and "np." not in stopped.message
    silent_after(rig, node, refs)
    # a new path still starts (from the measured end effector) and streams again
    n = len(refs)
    reply = rig.call(StartTrajectory, "trajectory_generator/start",
                     StartTrajectory.Request(spec=PathSpec(shape=PathSpec.SHAPE_CIRCLE)))
    assert reply.success, reply.message
    rig.spin_until(lambda: len(refs) > n + 5, 5.0, "the new path's references")


# ------------------------------------------------------------------ issue 18: the measurements
# stop
def test_a_path_stops_when_joint_states_stop_and_holds_where_the_end_effector_is_when_they_are_back(  # noqa: E501
        generator):
    """No joint_states for measurement_timeout (0.5 s) while a path runs: the path stops.

    The driver or the network to it is down. The reference holds at the last
    measured end effector and the generator falls silent; the first end_effector after the
    measurements come back sets the reference there (once), and nothing more is published until a
    new path.
    """
    from geometry_msgs.msg import Point
    from sensor_msgs.msg import JointState

    from pantograph_common.node_support import CONTROL_QOS

    rig, node, refs = generator
    joint_pub = rig.probe.create_publisher(JointState, "joint_states", CONTROL_QOS)
    ee_pub = rig.probe.create_publisher(PointStamped, "end_effector", DEFAULT_QOS)
    measuring = [True]

    def measure() -> None:
        if measuring[0]:
            joint_pub.publish(JointState(name=["servo_a", "servo_b"], position=[0.0, 0.0],
                                         effort=[0.0, 0.0]))

    rig.probe.create_timer(0.004, measure)
    rig.spin_until(lambda: node.follower.joint_states > 5, 10.0,
                   "the generator to count joint_states")
    spec = PathSpec(shape=PathSpec.SHAPE_CIRCLE, revolutions=5.0)
    reply = rig.call(StartTrajectory, "trajectory_generator/start",
                     StartTrajectory.Request(spec=spec))
    assert reply.success, reply.message
    rig.spin_for(1.0)  # measurements come: the path goes on
    assert node.counters["measurement_losses"] == 0 and not node.follower.finished.is_set()
    measuring[0] = False
    rig.spin_until(lambda: node.counters["measurement_losses"] == 1, 5.0,
                   "the generator to notice the loss")
    assert "no joint_states" in node.follower.interrupted[1]
    silent_after(rig, node, refs)
    assert (refs[-1].point.x, refs[-1].point.y) == (C, C), (
        "not held at the last measured end effector")
    # the measurements come back elsewhere (the plant went on for the watchdog time)
    here = PointStamped(point=Point(x=C + 0.004, y=C - 0.003))
    n = len(refs)
    measuring[0] = True
    rig.spin_until(lambda: ee_pub.publish(here) or len(refs) > n, 5.0,
                   "the hold where the end effector is")
    silent_after(rig, node, refs)
    assert abs(refs[-1].point.x - here.point.x) < 1e-12 and abs(refs[-1].point.y
                                                                - here.point.y) < 1e-12
    assert node.counters["measurement_losses"] == 1


# ------------------------------------------------------------------ item 2: one source of truth
# for the observer
@pytest.fixture
def loop_nodes(rclpy_context):
    from pantograph_control.controller_node import ControllerNode
    from pantograph_control.observer_node import ObserverNode

    rig = Rig()
    observer = rig.add("observer", ObserverNode(cli_args=CLI))
    controller = rig.add("controller", ControllerNode(cli_args=CLI))
    yield rig, controller, observer
    rig.close()


def param_set(rig: Rig, node: str, name: str, value: str):
    """Do what ``ros2 param set /pantograph/<node> <name> <value>`` does."""
    request = SetParameters.Request(parameters=[ParameterMsg(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))])
    return rig.call(SetParameters, f"{node}/set_parameters", request).results[0]


def running(controller) -> str:
    """Return the observer the controller's design is for once a pending design took over."""
    if controller._pending is not None:
        return controller._pending[0].observer
    return controller.settings.observer


@pytest.mark.parametrize("target", ["luenberger", "derivative"])
def test_setting_the_controllers_observer_switches_the_observer_node(loop_nodes, target):
    rig, controller, observer = loop_nodes
    assert observer.get_parameter("observer").value == "kalman" == running(controller)
    result = param_set(rig, "controller", "observer", target)
    assert result.successful, result.reason
    rig.spin_until(lambda: observer.get_parameter("observer").value == target, 10.0,
                   f"the observer node to run {target}")
    assert running(controller) == target and controller.get_parameter("observer").value == target


def test_setting_the_observer_nodes_observer_redesigns_the_controller(loop_nodes):
    rig, controller, observer = loop_nodes
    result = param_set(rig, "observer", "observer", "luenberger")
    assert result.successful, result.reason
    rig.spin_until(lambda: controller.get_parameter("observer").value == "luenberger", 10.0,
                   "the controller to follow the observer node")
    assert running(controller) == "luenberger"
    assert observer.get_parameter(
        "observer").value == "luenberger", "the follow-up must not switch it back"


# ------------------------------------------------------------------ items 3 and 4: safety events
# logged once, plain numbers
def test_estop_refused_enable_and_acknowledgement_are_logged_once_each(rclpy_context, capfd):
    from std_srvs.srv import SetBool

    from pantograph_sim.simulator_node import SimulatorNode

    rig = Rig()
    try:
        rig.add("sim", SimulatorNode(cli_args=CLI, parameter_overrides=params(rate=200.0,
                                                                              auto_enable=True)))
        reply = rig.call(ResetSimulation, "sim/reset",
                         ResetSimulation.Request(position=[0.1, 0.1]))
        assert reply.success and "[0.1, 0.1] rad" in reply.message, reply.message
        assert "np." not in reply.message, reply.message
        capfd.readouterr()
        assert rig.call(Trigger, "driver/estop", Trigger.Request()).success
        refused = rig.call(SetBool, "driver/enable", SetBool.Request(data=True))
        assert not refused.success
        assert rig.call(SetBool, "driver/enable", SetBool.Request(data=False)).success
        rig.spin_for(0.2)
        err = capfd.readouterr().err
        assert err.count(
            "ESTOPPED latched") == 1 and "e-stop requested on driver/estop" in err, err
        assert err.count("enable refused: ESTOPPED is latched") == 1, err
        assert err.count("acknowledged ESTOPPED") == 1, err
        assert "[WARN]" in err
    finally:
        rig.close()


# ------------------------------------------------------------------ items 5 and 6: the main job's
# experiments
@pytest.fixture(scope="module")
def main_job_runs(tmp_path_factory):
    """In lockstep on one stack each, as the main job runs them.

    The PV step alone and after the LQ circle (10 s of simulated time); the LQ square then the MPC
    step, and the other way round; a quarter of the MPC circle twice (the second after 1.7 s of the
    first: its generator is a fresh node, its start 1-4 ticks off the first's phase of the
    generator's 200 Hz timer). Each run's rows and data.
    """
    import rclpy

    from pantograph_control import experiments as ex
    from pantograph_control import main_job as mj

    rclpy.try_shutdown()  # MainJob initialises rclpy itself
    runs = {}
    def short_mpc_circle():
        return ex.tracking("circle", controller="mpc", section="7.2.2", report="",
                           revolutions=0.25)

    try:
        for key, names in (("alone", ["PV step"]), ("after", ["circle with kalman + LQ",
                                                              "PV step"]),
                           ("square first", ["square with kalman + LQ", "MPC step"]),
                           ("mpc first", ["MPC step", "square with kalman + LQ"]),
                           ("mpc circle twice", [short_mpc_circle, short_mpc_circle])):
            job = mj.MainJob(pathlib.Path(tmp_path_factory.mktemp(key.replace(" ", "_"))),
                             record=False)
            try:
                chosen = [name() if callable(name) else mj.selected(ex.experiments(), [name],
                                                                    None)[0]
                          for name in names]  # in this order
                runs[key] = []
                for experiment in chosen:
                    rows = job.run(experiment)
                    runs[key].append((experiment.name, {r.metric: r.ours for r in rows}, job._t0,
                                      job._t1,
                                      job.segment, experiment.start_pose))
            finally:
                job.close()
        yield runs
    finally:
        # the session's context again for the tests after these, whatever happened here (a failure
        # that left rclpy shut down failed ~150 later tests with NotInitializedException)
        rclpy.try_shutdown()
        rclpy.init()


def same_figures(alone: dict, after: dict, what: str) -> None:
    assert set(alone) == set(after), what
    for metric in alone:
        # wall time of the MPC's solves: the machine's, not the loop's
        if metric.startswith("solve time"):
            continue
        # equal but for the rounding of t - t0 at another absolute time (stamps are whole ns); the
        # sum of |du| over the MPC circle's ~12000 ticks carries that rounding a little further
        # (the MPC's estimator runs on its model between encoder counts: 2.5e-9 relative measured)
        tol = 1e-7 if metric.startswith("command total variation") else 1e-9
        assert math.isclose(alone[metric], after[metric], rel_tol=tol, abs_tol=1e-12), (
            f"{what}, {metric}: {alone[metric]} first, {after[metric]} after another")


@pytest.mark.parametrize("first, then, index", [("alone", "after", 0), ("mpc first",
                                                                        "square first", 0),
                                                ("square first", "mpc first", 0),
                                                ("mpc circle twice", "mpc circle twice", 0)])
def test_an_experiment_gives_the_same_figures_alone_and_after_another(main_job_runs, first, then,
                                                                      index):
    """Issue 6: in lockstep an experiment's figures do not depend on what ran before it.

    Before the fix the PV step after the LQ circle settled in 0.502 s instead of 0.486 s (19 of its
    ticks advanced without a command) and the MPC step after it in 0.160 s instead of 0.137 s. The
    MPC circle (0.205 mm RMS alone, 0.232 mm in the full main job) depended on the phase of the
    generator's timer against its start, on a fresh generator's reliable end_effector reader
    (nothing for ~1000 ticks: the path started up to 1 s late), on t0 + 0.05 s rounding below the
    tick 50 ms later at some absolute times, and on whether the first reference or the reset's tick
    reached the fresh controller first.
    """
    name, alone, *_ = main_job_runs[first][index]
    after_name, after, *_ = main_job_runs[then][1]
    assert name == after_name
    same_figures(alone, after, name)
    for _, rows, *_ in main_job_runs[then]:
        assert all(not (isinstance(v, float) and math.isnan(v)) for v in rows.values()), rows


def test_each_experiments_data_end_with_it(main_job_runs):
    """Issue 5: an experiment's figure and metrics hold its own messages only.

    The circle's data end where the circle ended, not with the drop to the PV step's start pose
    (the next experiment's sim/reset republishes the last tick's stamp).
    """
    from pantograph_control.main_job import Recorder

    (_, _, t0, t1, segment, _), (_, _, next_t0, _, _, next_start) = main_job_runs["after"]
    assert next_t0 >= t1
    joint = Recorder.window(segment.joint, t0, t1)
    assert len(joint) > 1000 and joint[-1, 0] <= t1
    step = np.abs(np.diff(joint[:, 1:3], axis=0)).max()
    assert step < math.radians(1.0), f"the circle's data jump by {math.degrees(step):.1f} deg"
    assert np.hypot(*(joint[-1, 1:3] - np.asarray(next_start))) > math.radians(1.0), (
        "the circle's last sample is the next experiment's start pose")

