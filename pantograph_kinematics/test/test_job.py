"""The job model (job.py): arcs, bounds, sampling, transforms, continuity."""

import math

import numpy as np
import pytest

from pantograph_kinematics.job import BLEND, Arc, Blend, Job, Line, Source, ToolEvent, make_arc

SRC = Source(line=1)


def arc(start, end, center, ccw, full=False):
    return make_arc(
        start, end, center, ccw, full, tool_down=True, rapid=False, feed=0.01, blend=BLEND,
        source=SRC,
    )


def line(a, b, down=True):
    return Line(a, b, down, False, 0.01, BLEND, SRC)


@pytest.mark.parametrize(
    "ccw,full,sweep",
    [
        (True, False, math.pi / 2), (False, False, -1.5 * math.pi), (True, True, 2 * math.pi),
        (False, True, -2 * math.pi),
    ],
)
def test_make_arc_sweeps(ccw, full, sweep):
    end = (1.0, 0.0) if full else (0.0, 1.0)
    a = arc((1.0, 0.0), end, (0.0, 0.0), ccw, full)
    assert a.sweep == pytest.approx(sweep)
    assert a.length == pytest.approx(abs(sweep))
    np.testing.assert_allclose(a.points(np.array([a.length]))[0], end, atol=1e-12)


def test_arc_tangent_and_midpoint():
    a = arc((1.0, 0.0), (-1.0, 0.0), (0.0, 0.0), False)  # clockwise half circle through (0, -1)
    np.testing.assert_allclose(a.points(np.array([a.length / 2]))[0], (0.0, -1.0), atol=1e-12)
    assert a.tangent(0.0) == pytest.approx((0.0, -1.0))


def test_bounds_include_the_arc_extremes():
    s = (math.cos(math.radians(-45)), math.sin(math.radians(-45)))
    e = (math.cos(math.radians(225)), math.sin(math.radians(225)))
    job = Job((arc(s, e, (0.0, 0.0), True),), s)
    assert job.bounds() == pytest.approx((-1.0, -math.sqrt(0.5), 1.0, 1.0))
    job = Job((arc(s, e, (0.0, 0.0), False),), s)  # the other way: only the bottom
    assert job.bounds() == pytest.approx((-math.sqrt(0.5), -1.0, math.sqrt(0.5), -math.sqrt(0.5)))


def test_sample_spacing_ends_and_items():
    items = (
        ToolEvent("pen", True, SRC), line((0, 0), (0.01, 0)),
        arc((0.01, 0), (0.01, 0.01), (0.01, 0.005), True), ToolEvent("pen", False, SRC),
    )
    job = Job(items, (0.0, 0.0))
    s = job.sample(1e-3)
    assert np.max(np.linalg.norm(np.diff(s.xy, axis=0), axis=1)) <= 1e-3 + 1e-12
    np.testing.assert_allclose(s.xy[0], (0, 0))
    np.testing.assert_allclose(s.xy[-1], (0.01, 0.01), atol=1e-12)
    assert set(s.item.tolist()) == {1, 2}
    assert s.s[-1] == pytest.approx(0.01 + math.pi * 0.005)
    assert job.length == pytest.approx(s.s[-1]) and job.drawn_length == job.length
    assert [i for i, _ in job.tool_events] == [0, 3]
    with pytest.raises(ValueError):
        job.sample(0.0)


def test_transform_is_a_similarity_and_keeps_arcs():
    job = Job(
        (line((0, 0), (0.01, 0)), arc((0.01, 0), (0.01, 0.01), (0.01, 0.005), True)), (0.0, 0.0)
    )
    t = job.transformed(2.0, math.pi / 2, (1.0, 2.0))
    seg, a = t.motions
    assert seg.end == pytest.approx((1.0, 2.02))
    assert (
        isinstance(a, Arc)
        and a.radius == pytest.approx(0.01)
        and a.sweep == pytest.approx(math.pi)
    )
    assert a.center == pytest.approx((0.99, 2.02))
    np.testing.assert_allclose(a.points(np.array([0.0, a.length])), [a.start, a.end], atol=1e-12)
    assert t.length == pytest.approx(2 * job.length)
    with pytest.raises(ValueError):
        job.transformed(-1.0)


def test_discontinuous_job_and_bad_blend_rejected():
    with pytest.raises(ValueError, match="not where the previous one ended"):
        Job((line((0, 0), (1, 0)), line((2, 0), (3, 0))), (0.0, 0.0))
    with pytest.raises(ValueError):
        Blend("round")
    with pytest.raises(ValueError):
        Blend("blend", p=-1.0)
