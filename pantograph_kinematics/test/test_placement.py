"""Placing jobs in the safe workspace (issue 17 item 1).

Largest safe square, fit / center / explicit, the check along the sampled path, refusals naming the
constraint and the line.
"""

import math

import numpy as np
import pytest

from pantograph_kinematics.gcode import parse_gcode
from pantograph_kinematics.job import Arc, JobError
from pantograph_kinematics.placement import (
    Placement, Square, check_job, largest_safe_square, place_job,
)
from pantograph_kinematics.workspace import Workspace, WorkspaceLimits

WS = Workspace()
SQUARE_JOB = "G0 X0 Y0\nG1 Z-1 F1500\nG1 X50\nY50\nX0\nY0\nG0 Z1\n"


def test_largest_safe_square_is_safe_and_cannot_grow():
    sq = largest_safe_square(WS)
    assert 0.05 < sq.side < 0.3
    x0, y0, x1, y1 = sq.bounds
    X, Y = np.meshgrid(np.linspace(x0, x1, 301), np.linspace(y0, y1, 301))
    assert WS.contains(X, Y).all()
    assert WS.check_path(sq.border(1e-4)) == []
    # 2 % larger fails at its centre and at every centre of a 4 mm grid around it
    for dx in np.arange(-0.02, 0.0201, 0.004):
        for dy in np.arange(-0.02, 0.0201, 0.004):
            big = Square((sq.center[0] + dx, sq.center[1] + dy), 1.02 * sq.side)
            assert WS.check_path(big.border(5e-4)), (dx, dy)


def test_largest_safe_square_follows_the_limits():
    tight = Workspace(limits=WorkspaceLimits.from_degrees(alpha_min=35))
    assert largest_safe_square(tight).side < largest_safe_square(WS).side


def test_fit_fills_the_square_and_keeps_the_shape():
    job = parse_gcode(SQUARE_JOB)
    placed = place_job(job, WS, Placement("fit"))
    sq = largest_safe_square(WS)
    x0, y0, x1, y1 = placed.job.bounds()
    assert max(x1 - x0, y1 - y0) == pytest.approx(sq.side, rel=1e-12)
    assert (0.5 * (x0 + x1), 0.5 * (y0 + y1)) == pytest.approx(sq.center, abs=1e-12)
    assert placed.scale == pytest.approx(sq.side / 0.050)
    assert placed.job.drawn_length == pytest.approx(4 * sq.side, rel=1e-12)
    # with a margin
    placed = place_job(job, WS, Placement("fit", margin=0.01))
    x0, y0, x1, y1 = placed.job.bounds()
    assert x1 - x0 == pytest.approx(sq.side - 0.02, rel=1e-12)


def test_rotation_keeps_arcs_exact():
    job = parse_gcode("G0 X10 Y0\nG1 Z-1 F600\nG3 X0 Y10 I-10 J0\nG1 X0 Y0\n")
    placed = place_job(job, WS, Placement("center", scale=2.0, rotation=math.radians(30)))
    arc = next(m for m in placed.job.motions if isinstance(m, Arc))
    assert arc.radius == pytest.approx(0.020)
    assert arc.sweep == pytest.approx(math.pi / 2)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    expect_start = (2 * 0.010 * c + placed.translation[0], 2 * 0.010 * s + placed.translation[1])
    assert arc.start == pytest.approx(expect_start, abs=1e-12)
    p = arc.points(np.array([0.0, arc.length]))
    np.testing.assert_allclose(p, [arc.start, arc.end], atol=1e-12)


def test_explicit_placement_checks_the_path_not_the_bounding_box():
    sq = largest_safe_square(WS)
    r = 0.070  # a circle of 70 mm radius fits; the corners of its bounding box do not
    job = parse_gcode(f"G0 X{r * 1e3} Y0\nG1 Z-1 F1500\nG2 X{r * 1e3} Y0 I{-r * 1e3} J0\n")
    assert not all(
        WS.is_safe(sq.center[0] + sx * r, sq.center[1] + sy * r)
        for sx in (-1, 1)
        for sy in (-1, 1)
    )
    placed = place_job(job, WS, Placement("explicit", translation=sq.center))
    assert placed.job.motions[0].center == pytest.approx(sq.center)
    # 10 mm more radius leaves the workspace: refused, naming the constraint and the line
    job = parse_gcode("G0 X80 Y0\nG1 Z-1 F1500\nG2 X80 Y0 I-80 J0\n")
    with pytest.raises(JobError) as exc:
        place_job(job, WS, Placement("explicit", translation=sq.center))
    assert exc.value.constraint in (
        "lambda_a_min", "lambda_a_max", "lambda_b_min", "lambda_b_max", "alpha_min", "theta_a_min",
        "theta_a_max", "theta_b_min", "theta_b_max", "unreachable",
    )
    assert exc.value.source.line == 3
    assert exc.value.constraint in str(exc.value) and "leaves the safe workspace" in str(exc.value)


def test_refusal_names_the_first_line_outside():
    sq = largest_safe_square(WS)
    cx, cy = (v * 1e3 for v in sq.center)
    text = (f"G0 X{cx} Y{cy}\nG1 Z-1 F1500\nG1 X{cx + 10}\nG1 Y{cy + 10}\n"
            f"G1 X{cx + 200}\nG1 X{cx}\n")  # line 5 runs far outside
    with pytest.raises(JobError) as exc:
        place_job(parse_gcode(text), WS, Placement("explicit"), spacing=2e-4)
    assert exc.value.source.line == 5
    # the travels are checked too
    text = f"G0 X{cx} Y{cy}\nG1 Z-1 F1500\nG1 X{cx + 10}\nG0 Z1\nG0 X{cx + 300}\n"
    with pytest.raises(JobError) as exc:
        place_job(parse_gcode(text), WS, Placement("explicit"))
    assert exc.value.source.line == 5


def test_center_with_a_scale_too_large_is_refused():
    with pytest.raises(JobError) as exc:
        place_job(parse_gcode(SQUARE_JOB), WS, Placement("center", scale=4.0))
    assert exc.value.constraint is not None


def test_margin_too_large_and_bad_placement_values():
    with pytest.raises(JobError, match="no room"):
        place_job(parse_gcode(SQUARE_JOB), WS, Placement("fit", margin=1.0))
    for kw in (
        dict(mode="stretch"), dict(scale=0.0), dict(scale=float("nan")),
        dict(rotation=float("inf")), dict(translation=(0.0, float("nan"))), dict(margin=-1e-3),
    ):
        with pytest.raises(ValueError):
            Placement(**kw)


def test_check_job_accepts_a_placed_job_and_sample_spacing():
    placed = place_job(parse_gcode(SQUARE_JOB), WS)
    check_job(placed.job, WS)
    s = placed.job.sample(1e-3)
    steps = np.linalg.norm(np.diff(s.xy, axis=0), axis=1)
    assert steps.max() <= 1e-3 + 1e-12
    assert s.s[-1] == pytest.approx(placed.job.length)
    assert s.tool_down.any()
