"""One CNC job's run as the execute_job action drives it (job_run, no ROS).

The in-position wait before the tool goes down, program stops, a pause, a cancel, and the result's
figures.
"""
import math

import pytest

from pantograph_kinematics.job_execution import JobExecution, make_goal, prepare_job
from pantograph_kinematics.job_run import JobRun, in_position

SMALL = dict(placement="center", scale=0.5)
TOL, TIMEOUT = 3e-4, 1.0
SETTLE = (
    "G21 G90\nG0 X0 Y0\nG1 Z-1 F600\nG1 X10 F1200\nG0 Z1\nG0 X0 Y10\nG1 Z-1\nG1 X10\nG0 Z1\nM2\n"
)
STOP = "G21 G90\nG0 X0 Y0\nM3\nG1 Z-1 F600\nG1 X10 F1200\nM0\nG1 Y10\nG0 Z1\nM5\nM2\n"


def started(text):
    run = JobRun(JobExecution(prepare_job(make_goal(text=text, **SMALL)), None))
    first = run.execution.first_phase()
    run.state = "running"
    run.began(first, 100.0)
    return run


def at_end(run):
    return run.t0 + run.phase.trajectory.duration


def test_in_position_is_near_enough_or_waited_long_enough():
    assert in_position((0.1, 0.1), (0.1, 0.1002), 0.0, TOL, TIMEOUT)
    assert not in_position((0.1, 0.1), (0.1, 0.101), 0.5, TOL, TIMEOUT)
    assert in_position(None, (0.1, 0.1), 1.0, TOL, TIMEOUT)  # not measured: only the timeout
    assert not in_position(None, (0.1, 0.1), 0.9, TOL, TIMEOUT)


def test_the_tool_goes_down_after_the_in_position_wait_and_the_job_ends_done():
    run = started(SETTLE)
    assert run.job_start == 100.0
    assert run.advance(100.01, None, TOL, TIMEOUT).kind == "feedback"
    end = at_end(run)
    assert (
        run.advance(end + 0.01, None, TOL, TIMEOUT).kind == "feedback" and run.state == "settling"
    )
    rest = run.execution.rest_point(run.stop_tau)
    far = (rest[0] + 1e-3, rest[1])
    assert run.advance(end + 0.5, far, TOL, TIMEOUT).kind == "feedback"  # not in position yet
    step = run.advance(end + 0.6, tuple(rest), TOL, TIMEOUT)
    assert step.kind == "start" and step.phase.kind == "run" and run.state == "running"
    run.began(step.phase, end + 0.6)
    step = run.advance(at_end(run) + 0.01, None, TOL, TIMEOUT)
    assert (
        step.kind == "done"
        and step.end == pytest.approx(at_end(run))
        and "job done in" in step.message
    )
    # every event not yet due by the stream's ticks (none ran here) comes with the end, in order
    assert [(e.output, e.on) for e in step.events] == [("pen", True), ("pen", False)] * 2


def test_a_program_stop_pauses_with_a_line_to_log_and_the_pause_time_is_not_cycle_time():
    run = started(STOP)
    end = at_end(run)
    step = run.advance(end + 0.01, None, TOL, TIMEOUT)
    assert step.kind == "feedback" and run.state == "paused" and "program stop at" in step.log
    assert run.paused_at == pytest.approx(end)
    run.began(run.resume(), end + 2.0)
    assert run.paused_total == pytest.approx(2.0) and run.state == "running"
    step = run.advance(at_end(run) + 0.01, None, TOL, TIMEOUT)
    assert step.kind == "done"
    cycle = float(step.message.split()[3])
    assert cycle == pytest.approx(at_end(run) - 100.0 - 2.0, abs=1e-3)


def test_a_cancel_decelerates_and_ends_cancelled_with_the_figures():
    run = started(SETTLE)
    stop = run.stop(100.05, "stopping")
    assert stop.kind == "stop" and run.state == "stopping"
    run.began(stop, 100.05)
    run.cancelling = True
    x, y = stop.trajectory.position_xy(0.0)
    run.add_sample(stop.trajectory, 0.01, x, y)
    assert run.samples  # a drawn phase's sample
    run.add_sample(object(), 0.01, x, y)  # another path's: not kept
    assert len(run.samples) == 1
    step = run.advance(at_end(run) + 0.01, None, TOL, TIMEOUT)
    assert step.kind == "canceled" and "stopped on it at" in step.message
    out = run.outcome(step.end)
    assert out["cycle_time"] == pytest.approx(step.end - 100.0) and out["samples"] <= 1
    assert out["planned_cycle_time"] == run.execution.plan.cycle_time and len(out["offset"]) == 2
    fb = run.feedback(step.end)
    assert (
        fb["phase"] == "stopping" and not math.isnan(fb["progress"]) and len(fb["reference"]) == 2
    )
