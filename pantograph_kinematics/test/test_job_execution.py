"""The pure core of the execute_job action (issue 17 items 3, 4).

Goal checks, the stop along the path and the resume (on the programmed path, continuous, within the
voltage bound), program stops, tool events, and the measured figures. No ROS.
"""

import math
import pathlib

import numpy as np
import pytest

from pantograph_kinematics.job import JobError
from pantograph_kinematics.job_execution import (
    RAMP_VOLTAGE_TOLERANCE, JobExecution, approach_plan, limit_blends, make_goal, prepare_job,
    resume_phase, run_phase, stop_phase,
)
from pantograph_kinematics.planner import contour_error, joint_voltages

JOBS = pathlib.Path(__file__).resolve().parents[1] / "jobs"
SMALL = dict(placement="center", scale=0.5)


@pytest.fixture(scope="module")
def star():
    return prepare_job(make_goal(file=str(JOBS / "star.ngc"), **SMALL))


@pytest.mark.parametrize("fields, words", [
    (dict(text="G1 X1", format="ps"), "unknown format"),
    (dict(), "neither a job text nor a file"),
    (dict(text="G1 X1", feed_override=151.0), "feed_override"),
    (dict(text="G1 X1", feed_override=-1.0), "feed_override"),
    (dict(text="G1 X1", path_tolerance=-1e-4), "path_tolerance"),
    (dict(text="G1 X1", placement="stretch"), "unknown placement"),
    (dict(text="G1 X1", scale=math.nan), "scale must be finite"),
    (dict(text="G1 X1", placement="fit", margin=-1.0), "margin"),
])
def test_bad_goal_fields_are_refused_naming_the_field(fields, words):
    with pytest.raises(JobError, match=words):
        make_goal(**fields)


def test_goal_defaults():
    g = make_goal(text="G1 X1")
    assert (
        g.format == "auto"
        and g.placement.mode == "fit"
        and g.feed_override == 1.0
        and g.path_tolerance == 1e-4
    )
    assert make_goal(text="G1 X1", feed_override=150.0).feed_override == 1.5


def test_a_bad_job_is_refused_with_line_and_column():
    with pytest.raises(JobError) as info:
        prepare_job(make_goal(text="G21\nG1 X10 Y0 F600\nG2 X20 Y0 R3\n"))
    assert info.value.source.line == 3 and info.value.source.column is not None
    with pytest.raises(JobError, match="safe workspace"):
        prepare_job(make_goal(file=str(JOBS / "star.ngc"), placement="explicit", scale=5.0))


def test_path_tolerance_bounds_every_blend(star):
    loose = make_goal(file=str(JOBS / "star.ngc"), path_tolerance=1e-5, **SMALL)
    job = prepare_job(loose).job
    assert all(m.blend.p <= 1e-5 + 1e-15 for m in job.motions if m.blend.mode == "blend")
    assert prepare_job(loose).plan.corner_deviation <= 1e-5 + 1e-12
    assert limit_blends(star.job, 1.0).motions[1].blend.p == star.job.motions[1].blend.p


@pytest.mark.parametrize("t_cancel", [0.3, 1.7, 3.1])
def test_stop_decelerates_on_the_path_from_where_it_is(star, t_cancel):
    plan = star.plan
    stop = stop_phase(plan, t_cancel, 1.0, plan.cycle_time, True)
    tr = stop.trajectory
    a, b = plan.trajectory.sample(t_cancel), tr.sample(0.0)
    np.testing.assert_allclose(b.xy, a.xy, atol=1e-12)  # no jump in position
    np.testing.assert_allclose(b.xy_velocity, a.xy_velocity, atol=1e-9)  # nor in velocity
    assert np.hypot(*tr.sample(tr.duration).xy_velocity) < 1e-9  # at rest at the end
    t = np.linspace(0.0, tr.duration, 400)
    s = tr.sample_many(t)
    # on the programmed path
    assert np.max(contour_error(s.xy, star.job)) <= plan.corner_deviation + 1e-9
    speed = np.hypot(*s.xy_velocity.T)
    # slows down, never up (straight edges)
    assert np.all(np.diff(speed) <= 1e-9 + 1e-3 * speed[:-1])
    u = joint_voltages(tr, t)
    assert np.max(np.abs(u)) <= plan.voltage_bound + RAMP_VOLTAGE_TOLERANCE
    assert tr.duration <= 0.1  # the plan runs at F, far below the voltage limit: a short ramp
    # it stops ahead, where the plan would be, not back at an earlier point
    assert stop.tau(tr.duration) > t_cancel


def test_resume_starts_at_rest_and_rejoins_the_plan(star):
    plan = star.plan
    stop = stop_phase(plan, 1.7, 1.0, plan.cycle_time, True)
    tau = stop.tau(stop.trajectory.duration)
    res = resume_phase(plan, tau, plan.cycle_time)
    tr = res.trajectory
    np.testing.assert_allclose(tr.start, stop.trajectory.end, atol=1e-12)
    assert np.hypot(*tr.sample(0.0).xy_velocity) < 1e-9
    np.testing.assert_allclose(tr.end, star.job.end, atol=1e-9)
    t_back = tr.duration - (plan.cycle_time - 2.5)  # a time well after the ramp
    np.testing.assert_allclose(tr.sample(t_back).xy, plan.trajectory.sample(2.5).xy, atol=1e-9)
    s = tr.sample_many(np.linspace(0.0, tr.duration, 4000))
    assert np.max(contour_error(s.xy, star.job)) <= plan.corner_deviation + 1e-9


def test_program_stops_split_the_run_and_tool_events_come_in_order():
    text = "G21 G90\nG0 X0 Y0\nM3\nG1 Z-1 F600\nG1 X10 F1200\nM0\nG1 Y10\nG0 Z1\nM5\nM2\n"
    prep = prepare_job(make_goal(text=text, **SMALL))
    ex = JobExecution(prep, None)
    assert len(ex.breaks) == 3
    first = ex.first_phase()
    assert first.kind == "run" and first.tmap.tau_max == pytest.approx(ex.breaks[1])
    nxt, why = ex.next_phase(first)
    assert nxt is None and why == "paused"
    second = ex.resume(ex.breaks[1])
    assert second.kind == "run" and second.tmap.tau_max == pytest.approx(prep.plan.cycle_time)
    assert ex.next_phase(second) == (None, "done")
    events = ex.due_events(math.inf)
    assert [(e.output, e.on) for e in events] == [
        ("spindle", True), ("pen", True), ("pen", False), ("spindle", False),
    ]
    assert ex.due_events(math.inf) == []


def test_approach_is_a_tool_up_rapid_or_nothing(star):
    plan = approach_plan((0.1524, 0.1524), star.job.start)
    assert plan is not None and plan.cycle_time > 0
    np.testing.assert_allclose(plan.trajectory.end, star.job.start, atol=1e-9)
    assert approach_plan(star.job.start, star.job.start) is None
    with pytest.raises(JobError, match="approach"):
        approach_plan((0.1524, 0.33), star.job.start)


def test_figures_measure_the_distance_to_the_programmed_path(star):
    ex = JobExecution(star, None)
    plan = star.plan
    t = np.linspace(0.0, plan.cycle_time, 3000)
    smp = plan.trajectory.sample_many(t)
    v = smp.xy_velocity
    speed = np.hypot(*v.T)
    normal = np.stack([-v[:, 1], v[:, 0]], -1) / np.maximum(speed, 1e-12)[:, None]
    moving = speed > 1e-3
    offset = 1e-4
    measured = smp.xy[moving] + offset * normal[moving]  # 0.1 mm beside the planned path
    ex.add_samples(measured, t[moving])
    for k, stamp in enumerate(np.arange(0.0, 1.0, 0.01)):
        ex.add_saturation(stamp, k % 4 == 0)
    ex.due_events(plan.cycle_time)
    fig = ex.figures(plan.cycle_time)
    # on straight edges the distance is the offset; near the blends (inside the corner) less
    assert fig.contour_error_p95 == pytest.approx(offset, rel=0.02)
    assert fig.contour_error_max <= offset + plan.corner_deviation + 1e-9
    assert fig.samples == int(np.sum(moving & ex._tool_down(t)))
    assert fig.saturation_time == pytest.approx(0.24, abs=1e-9)  # 24 of the 99 intervals
    assert 0.0 < fig.corner_deviation < 1e-3
    empty = JobExecution(star, None).figures(0.0)
    assert math.isnan(empty.contour_error_rms) and math.isnan(empty.saturation_time)


def test_run_phase_is_the_plan_itself(star):
    phase = run_phase(star.plan, 0.0, star.plan.cycle_time)
    assert phase.trajectory is star.plan.trajectory and phase.tau(1.0) == 1.0


def test_the_tool_goes_down_only_after_an_in_position_wait():
    text = ("G21 G90\nG0 X0 Y0\nG1 Z-1 F600\nG1 X10 F1200\nG0 Z1\n"
            "G0 X0 Y10\nG1 Z-1\nG1 X10\nG0 Z1\nM2\n")
    prep = prepare_job(make_goal(text=text, **SMALL))
    ex = JobExecution(prep, None)
    down = [e.t for e in prep.plan.events if e.kind == "tool" and e.event.on]
    assert len(down) == 2 and down[0] == 0.0 and ex.breaks == [0.0, down[1], prep.plan.cycle_time]
    first = ex.first_phase()
    assert [(e.output, e.on) for e in ex.due_events(first.tmap.tau_max)] == [
        ("pen", True),
        ("pen", False),
    ]
    assert ex.next_phase(first) == (None, "settle")
    # after the travel
    np.testing.assert_allclose(ex.rest_point(down[1]), prep.job.motions[1].end, atol=1e-9)
    assert ex.due_events(down[1]) == []  # held until the wait is over
    second = ex.resume(down[1])
    assert second.kind == "run" and second.tmap.tau_min == down[1]
    assert [(e.output, e.on) for e in ex.due_events(down[1])] == [("pen", True)]
    assert ex.next_phase(second) == (None, "done")


def _same_phase(a, b):
    return (a.kind == b.kind and a.tmap.tau_min == b.tmap.tau_min
            and a.tmap.tau_max == b.tmap.tau_max
            and np.array_equal(a.trajectory.t, b.trajectory.t)
            and np.array_equal(a.trajectory.xy, b.trajectory.xy))


def test_phases_built_with_the_plan_are_the_ones_built_when_their_part_starts():
    text = ("G21 G90\nG0 X0 Y0\nG1 Z-1 F600\nG1 X10 F1200\nG0 Z1\n"
            "G0 X0 Y10\nG1 Z-1\nG1 X10\nG0 Z1\nM2\n")
    prep = prepare_job(make_goal(text=text, **SMALL))
    ahead, late = JobExecution(prep, None), JobExecution(prep, None)
    ahead.build_phases()
    built = dict(ahead._chunk_phases)
    assert sorted(built) == [0, 1]
    first = ahead.first_phase()
    assert first is built[0] and _same_phase(first, late.first_phase())
    assert ahead.next_phase(first) == late.next_phase(late.first_phase()) == (None, "settle")
    second = ahead.resume(ahead.breaks[1])
    assert second is built[1] and _same_phase(second, late.resume(late.breaks[1]))
    assert ahead._chunk_phases == {}
    again = ahead.resume(ahead.breaks[1])  # a part started again (a pause at its start) anew
    assert again is not second and _same_phase(again, second)
