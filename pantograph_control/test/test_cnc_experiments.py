"""The main job's CNC section (cnc_experiments).

Its catalogue entries and how a job's ExecuteJob result becomes judged rows. The section itself
runs on the stack in the main job.
"""
import math
from types import SimpleNamespace

import numpy as np
import pytest

from pantograph_control.cnc_experiments import (F1500, F6000, cnc_experiments, job_rows,
                                                jobs_dir)
from pantograph_control.experiments import experiments
from pantograph_kinematics.job_execution import make_goal, prepare_job
from pantograph_kinematics.kinematics import forward_kinematics


def result(**changes):
    good = dict(success=True, message="done", contour_error_rms=0.05e-3, contour_error_max=0.2e-3,
                cycle_time=10.5,
                lower_bound=10.0, corner_deviation=0.12e-3, planned_corner_deviation=0.05e-3,
                saturation_time=0.0)
    good.update(changes)
    return SimpleNamespace(**good)


def by_metric(rows):
    return {r.metric: r for r in rows}


def test_the_catalogue_ends_with_gcode_jobs_at_two_feeds_and_an_svg_starting_where_each_starts():
    runs = experiments()
    cnc = [e for e in runs if e.section == "CNC"]
    assert [e.name for e in cnc] == ["CNC job star.ngc", "CNC job star_f6000.ngc",
                                     "CNC job logo.svg"]
    assert [e.name for e in runs[-3:]] == [e.name for e in cnc]
    for e in cnc:
        prepared = prepare_job(make_goal(file=str(jobs_dir() / e.name.split()[-1])))
        assert e.duration > prepared.plan.cycle_time  # room for the planning and the settling
        assert e.uses_generator and e.done is not None
        assert np.allclose(forward_kinematics(*e.start_pose), prepared.job.start, atol=1e-9)


def test_a_job_within_every_target_passes_every_row():
    rows = by_metric(job_rows("j", result()))
    assert rows["contour error RMS"].ours == pytest.approx(0.05)
    assert rows["cycle time / planner's lower bound"].ours == pytest.approx(1.05)
    assert all(r.passed for r in rows.values() if r.passed is not None)


@pytest.mark.parametrize("field, value, metric", [
    ("contour_error_rms", F1500.rms * 1.01, "contour error RMS"),
    ("contour_error_max", F1500.max * 1.01, "contour error max"),
    ("cycle_time", 11.01, "cycle time / planner's lower bound"),
    ("corner_deviation", 0.151e-3, "corner deviation"),
    ("lower_bound", 0.0, "cycle time / planner's lower bound"),
])
def test_a_job_beyond_one_target_fails_that_row_only(field, value, metric):
    rows = by_metric(job_rows("j", result(**{field: value})))
    assert rows[metric].passed is False
    assert all(r.passed for m, r in rows.items() if m != metric and r.passed is not None)


def test_at_f6000_the_rms_is_judged_against_its_own_target_and_the_max_is_not_judged():
    rows = by_metric(job_rows("j", result(contour_error_rms=0.2e-3, contour_error_max=0.9e-3),
                              F6000))
    assert rows["contour error RMS"].passed is True and "F6000" in rows["contour error RMS"].report
    assert rows["contour error max"].passed is None and rows["contour error max"].report == ""
    assert by_metric(job_rows("j", result(contour_error_rms=0.26e-3), F6000))[
        "contour error RMS"].passed is False
    (row,) = job_rows("j", None, F6000)
    assert row.passed is False and "0.25" in row.report


@pytest.mark.parametrize("r, why", [(None, "no result within the experiment"),
                                    (result(success=False, message="refused: line 3"),
                                     "refused: line 3")])
def test_no_result_or_a_refused_job_is_one_failed_row_saying_why(r, why):
    (row,) = job_rows("j", r)
    assert why in row.metric and row.passed is False and math.isnan(row.ours)


def test_the_section_follows_the_bar_length():
    short = {e.name: e for e in cnc_experiments(bar_length=0.127)}
    assert all(e.bar_length == 0.127 for e in short.values())
