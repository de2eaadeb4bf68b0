"""The execute_job action (issue 17 items 3, 4) on the whole stack in one process.

The simulator in lockstep (deterministic): a G-code job of the test set runs to its end with real
figures (the contour error finite and small, the cycle time not below the planner's lower bound,
M3/M5 and the pen on the tool topics); a bad job is refused with its line and column and nothing
moves; a cancel decelerates along the programmed path and stops on it; pause and resume continue
without a jump; the star at F6000 draws within issue 17's 0.25 mm RMS. Jobs are the shipped ones,
scaled down and at 150 % feed to keep the runs short (the F6000 star as the main job places it).
"""
from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from pantograph_msgs.action import ExecuteJob
from pantograph_control.bringup import BringupOptions, InProcessStack
from pantograph_kinematics.job_execution import make_goal, prepare_job
from pantograph_common.node_support import CONTROL_QOS, LATCHED_QOS, LOOP_QOS, make_executor
from pantograph_kinematics.planner import contour_error
from ros_testing import close_stack, wait_for

JOBS = pathlib.Path(__file__).resolve().parents[1] / "pantograph_kinematics" / "jobs"
SMALL_FAST = dict(placement="center", scale=0.5, feed_override=150.0)


class JobHarness:
    def __init__(self) -> None:
        import rclpy
        from rclpy.action import ActionClient

        self.stack = InProcessStack(BringupOptions(mode="lockstep"))
        self.node = rclpy.create_node("test_execute_job", namespace="/pantograph")
        self.executor = make_executor("events")
        for n in list(self.stack.nodes.values()) + [self.node]:
            self.executor.add_node(n)
        self.sim = self.stack.nodes["driver"]
        self.generator = self.stack.nodes["trajectory_generator"]
        self.joint_states: list[JointState] = []
        self.references: list[PointStamped] = []
        self.end_effector: list[PointStamped] = []
        self.tool: list[bool] = []
        self.tool_at: list[int] = []  # len(end_effector) when each tool message came
        self.pen: list[bool] = []
        self.node.create_subscription(JointState, "joint_states", self.joint_states.append,
                                      LOOP_QOS)
        self.node.create_subscription(PointStamped, "reference/ee", self.references.append,
                                      LOOP_QOS)
        self.node.create_subscription(PointStamped, "end_effector", self.end_effector.append,
                                      CONTROL_QOS)
        self.node.create_subscription(Bool, "tool", self._on_tool, LATCHED_QOS)
        self.node.create_subscription(Bool, "tool/pen", lambda m: self.pen.append(m.data),
                                      LATCHED_QOS)
        self.client = ActionClient(self.node, ExecuteJob, "execute_job")
        wait_for(self.client.server_is_ready, 20.0, "execute_job server", spin=self.spin)
        self.spin_ticks(50)

    def _on_tool(self, msg: Bool) -> None:
        self.tool.append(msg.data)
        self.tool_at.append(len(self.end_effector))

    def spin(self) -> None:
        self.executor.spin_once(timeout_sec=0.05)

    def spin_ticks(self, ticks: int) -> None:
        target = self.sim.tick_count + ticks
        wait_for(lambda: self.sim.tick_count >= target, 120.0, f"{ticks} simulator ticks",
                 spin=self.spin)

    def send(self, goal: ExecuteJob.Goal, feedback: list | None = None):
        on_feedback = (lambda f: feedback.append(f.feedback)) if feedback is not None else None
        sent = self.client.send_goal_async(goal, feedback_callback=on_feedback)
        wait_for(sent.done, 20.0, "goal acceptance", spin=self.spin)
        return sent.result()

    def result(self, handle, timeout: float = 600.0):
        future = handle.get_result_async()
        wait_for(future.done, timeout, "execute_job result", spin=self.spin)
        return future.result()

    def close(self) -> None:
        close_stack(self.executor, self.stack, self.node)
        self.node.destroy_node()


@pytest.fixture(scope="module")
def harness(rclpy_context):
    h = JobHarness()
    yield h
    h.close()


def goal(name: str, **fields) -> ExecuteJob.Goal:
    g = ExecuteJob.Goal(text=(JOBS / name).read_text(), format="gcode")
    for key, value in fields.items():
        setattr(g, key, value)
    return g


def prepared(name: str, **fields):
    """Return the job as the generator places and plans it (same pure core, default workspace)."""
    return prepare_job(make_goal(text=(JOBS / name).read_text(), format="gcode", **fields))


def reference_speeds(msgs) -> np.ndarray:
    """Speeds [m/s] of the reference between consecutive messages, by their stamps."""
    p = xy(msgs)
    t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
    return np.hypot(*np.diff(p, axis=0).T) / np.maximum(np.diff(t), 1e-9)


def xy(msgs) -> np.ndarray:
    return np.array([(m.point.x, m.point.y) for m in msgs]).reshape(-1, 2)


def test_a_bad_job_is_refused_with_line_and_column_and_nothing_moves(harness):
    h = harness
    h.spin_ticks(100)
    refs, paths_accepted = len(h.references), h.generator.counters["accepted"]
    before = np.array(h.joint_states[-1].position)
    # R too small
    bad = ExecuteJob.Goal(text="G21 G90\nG1 X10 Y10 F600\nG2 X20 Y0 R3\n", format="gcode")
    outcome = h.result(h.send(bad), 60.0)
    r = outcome.result
    assert outcome.status == 6  # GoalStatus.STATUS_ABORTED
    assert not r.success and r.message.startswith("refused: line 3"), r.message
    assert r.error_line == 3 and r.error_column >= 1
    unknown = h.result(h.send(ExecuteJob.Goal(text="G21\nG1 X1 Y1 F100\nG5 X2\n")), 60.0).result
    assert not unknown.success and unknown.error_line == 3 and "G5" in unknown.message, (
        unknown.message)
    too_big = h.result(h.send(goal("star.ngc", placement="explicit", scale=5.0)), 60.0).result
    assert not too_big.success and "safe workspace" in too_big.message, too_big.message
    h.spin_ticks(200)
    assert len(h.references) == refs, "a refused job published references"
    assert h.generator.counters["accepted"] == paths_accepted
    assert np.max(np.abs(np.array(h.joint_states[-1].position) - before)) < 2e-3


def test_a_gcode_job_runs_to_its_end_with_real_figures(harness):
    h = harness
    feedback: list = []
    h.tool.clear()
    h.tool_at.clear()
    h.pen.clear()
    outcome = h.result(h.send(goal("star.ngc", **SMALL_FAST), feedback))
    r = outcome.result
    assert r.success, r.message
    assert r.cycle_time >= r.lower_bound * (1 - 1e-9) and r.lower_bound > 0
    assert r.cycle_time == pytest.approx(r.planned_cycle_time, abs=0.05)
    assert r.samples > 100
    # the figures are real: finite, small, and equal to the distance of the measured end effector
    # to the programmed path taken here independently
    for value in (r.contour_error_rms, r.contour_error_p95, r.contour_error_max,
                  r.corner_deviation):
        assert math.isfinite(value)
    assert 0.0 < r.contour_error_rms <= r.contour_error_p95 <= r.contour_error_max
    # small: a few encoder counts (0.23 mm at the tip) at 37.5 mm/s with the shipped controller
    # (issue 17 item 5 sets the targets; this checks the measurement, not the tuning)
    assert r.contour_error_rms < 1.5e-3 and r.contour_error_max < 5e-3, (r.contour_error_rms,
                                                                         r.contour_error_max)
    assert r.corner_deviation < 3e-3
    planned = prepared("star.ngc", **SMALL_FAST)
    job = planned.job
    # the same figure taken here from this node's own end_effector samples while the tool was
    # down (from the first tool-on to the last tool-off message), against the programmed path
    on, off = h.tool.index(True), len(h.tool) - 1 - h.tool[::-1].index(False)
    here = contour_error(xy(h.end_effector[h.tool_at[on]:h.tool_at[off]]), job)
    assert np.sqrt(np.mean(here ** 2)) == pytest.approx(r.contour_error_rms, rel=0.25)
    assert r.contour_error_max <= np.max(here) + 1e-12  # the job's samples are a part of these
    h.spin_ticks(300)  # the end effector comes to rest at the job's end (within the controller's
    # steady-state error against the dead zone: ~1.3 mm here with the LQ controller after 0.3 s)
    assert np.max(np.hypot(*(xy(h.end_effector[-5:]) - np.array(job.end)).T)) < 2e-3
    assert math.isfinite(r.saturation_time) and r.saturation_time >= 0.0
    # feedback at >= 20 Hz of node time, with line numbers and a rising progress
    lines = {f.line for f in feedback if f.phase == "running"}
    assert len(lines) >= 5 and 0 not in lines, lines
    running = [f for f in feedback if f.phase == "running"]
    assert len(running) >= 20 * r.cycle_time * 0.9
    assert all(b.progress >= a.progress for a, b in zip(running, running[1:]))
    assert all(math.isfinite(f.contour_error) and f.contour_error < 5e-3 for f in running[5:])
    # M3 ... M5 on tool, the pen down and up (Z) on tool/pen
    assert h.tool[-2:] == [True, False] and h.pen[-2:] == [True, False], (h.tool, h.pen)


def test_the_star_at_f6000_turns_its_corners_when_the_command_acts(harness):
    """Issue 17's fast job: the star at 100 mm/s where the plan allows it, placed by fit.

    At every corner the plan brakes and turns within a few ms. The controller takes its
    feed-forward from the reference at the time its command acts (the ik sends the references
    ahead on the timed path, the controller interpolates): 0.095 mm RMS in lockstep. Carried
    forward from the reference at hand instead, the command braked a lead late and the tool
    overshot every corner by 1.3-1.9 mm (0.376 mm RMS). The bound is issue 17's target.
    """
    h = harness
    r = h.result(h.send(goal("star_f6000.ngc", placement="fit"))).result
    assert r.success, r.message
    assert r.contour_error_rms <= 0.25e-3, r.contour_error_rms
    assert r.contour_error_max < 1.0e-3, r.contour_error_max


def test_cancel_decelerates_along_the_path_and_stops_on_it(harness):
    h = harness
    feedback: list = []
    fields = dict(SMALL_FAST)
    handle = h.send(goal("arcs.ngc", **fields), feedback)
    wait_for(lambda: any(f.phase == "running" and f.progress > 0.3 for f in feedback), 300.0,
             "30 % of the job",
             spin=h.spin)
    first_ref = len(h.references)
    cancel = handle.cancel_goal_async()
    wait_for(cancel.done, 20.0, "cancel response", spin=h.spin)
    outcome = h.result(handle, 120.0)
    r = outcome.result
    assert outcome.status == 5, r.message  # GoalStatus.STATUS_CANCELED
    assert not r.success and "stopped on it" in r.message, r.message
    planned = prepared("arcs.ngc", **fields)
    job = planned.job
    refs = xy(h.references[first_ref - 5:])
    # the reference stayed on the programmed path (blends within the tolerance) and moved without
    # a jump: no step larger than the job's feed over one reference period
    assert np.max(contour_error(refs, job)) < 2e-4
    speeds = reference_speeds(h.references[first_ref - 5:])
    assert np.max(speeds) < 1.2 * np.max(planned.plan.sd), np.max(speeds)
    # and it came to rest on the path, not at the job's end: the end effector settles there
    h.spin_ticks(300)
    assert np.hypot(*(refs[-1] - np.array(job.end))) > 5e-3
    rest = xy(h.end_effector[-5:])
    assert np.max(np.hypot(*(rest - refs[-1]).T)) < 2e-3
    assert np.max(contour_error(rest, job)) < 2e-3
    assert math.isfinite(r.contour_error_rms) and r.contour_error_max < 5e-3
    assert h.tool[-1] is False and h.pen[-1] is False


def test_pause_and_resume_continue_without_a_jump(harness):
    from std_srvs.srv import SetBool

    h = harness
    pause = h.node.create_client(SetBool, "execute_job/pause")
    feedback: list = []
    handle = h.send(goal("star.ngc", **SMALL_FAST), feedback)
    wait_for(lambda: any(f.phase == "running" and f.progress > 0.4 for f in feedback), 300.0,
             "40 % of the job",
             spin=h.spin)

    def call(data: bool):
        future = pause.call_async(SetBool.Request(data=data))
        wait_for(future.done, 20.0, "execute_job/pause", spin=h.spin)
        return future.result()

    first_ref = len(h.references)
    assert call(True).success
    wait_for(lambda: feedback[-1].phase == "paused", 60.0, "paused", spin=h.spin)
    held = feedback[-1].progress
    h.spin_ticks(200)
    assert feedback[-1].phase == "paused" and feedback[-1].progress == pytest.approx(held)
    assert call(False).success
    r = h.result(handle).result
    assert r.success, r.message
    planned = prepared("star.ngc", **SMALL_FAST)
    refs = xy(h.references[first_ref:])
    assert np.max(contour_error(refs, planned.job)) < 2e-4
    assert np.max(reference_speeds(h.references[first_ref:])) < 1.2 * np.max(planned.plan.sd)
    assert r.contour_error_max < 5e-3
    assert r.cycle_time > r.planned_cycle_time  # the ramps of the stop and the resume take time


def test_in_lockstep_planning_takes_no_simulated_time(harness, monkeypatch):
    """A planner slow in wall time starts the job at the same simulated time as a fast one.

    In lockstep the job's simulated start must not depend on the machine's speed (the planner ran
    in a thread once, polled in simulated time: the ticks it took were as many as the machine
    gave, and the lockstep main job's CNC figures varied with the load).
    """
    import time

    from pantograph_kinematics import trajectory_generator_jobs as jobs

    h = harness
    plan = jobs.prepare_job
    ticks_while_planning = []

    def slow_plan(*args, **kwargs):
        before = h.sim.tick_count
        time.sleep(0.5)  # a slow machine
        prepared = plan(*args, **kwargs)
        ticks_while_planning.append(h.sim.tick_count - before)
        return prepared

    monkeypatch.setattr(jobs, "prepare_job", slow_plan)
    handle = h.send(goal("star.ngc", **SMALL_FAST))
    assert handle.accepted
    cancel = handle.cancel_goal_async()
    wait_for(cancel.done, 20.0, "cancel response", spin=h.spin)
    h.result(handle, 120.0)
    assert ticks_while_planning == [0], ticks_while_planning
