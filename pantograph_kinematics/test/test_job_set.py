"""The shipped test set of jobs (pantograph_kinematics/jobs, issue 17 item 5).

Each parsed, placed and checked against hand-computed geometry (end points, arc centres and sweeps,
lengths).
"""

import math
from pathlib import Path

import numpy as np
import pytest

from pantograph_kinematics.job import Arc, Line, ToolEvent
from pantograph_kinematics.job_input import load_job, load_placed_job
from pantograph_kinematics.placement import largest_safe_square
from pantograph_kinematics.workspace import Workspace

JOBS = Path(__file__).resolve().parents[1] / "jobs"
MM = 1e-3
IN = 0.0254
WS = Workspace()
REL = 1e-6  # svgelements' mm constant (0.5 ppm)


def mapped(placed, p):
    """Return a job-frame point (m) in the workspace frame of a placed job."""
    c, s = math.cos(placed.rotation), math.sin(placed.rotation)
    return (placed.scale * (c * p[0] - s * p[1]) + placed.translation[0],
            placed.scale * (s * p[0] + c * p[1]) + placed.translation[1])


def drawn(job):
    return [m for m in job.motions if m.tool_down]


@pytest.mark.parametrize("name", ["star.ngc", "star_f6000.ngc", "arcs.ngc", "text.ngc", "logo.svg",
                                  "part.dxf"])
def test_every_job_parses_places_and_fits(name):
    job = load_job(str(JOBS / name))
    placed = load_placed_job(str(JOBS / name), workspace=WS)
    sq = largest_safe_square(WS)
    x0, y0, x1, y1 = placed.job.bounds()
    assert max(x1 - x0, y1 - y0) == pytest.approx(sq.side, rel=1e-9)
    assert WS.check_path(placed.job.sample(2e-4).xy) == []
    assert placed.job.length == pytest.approx(placed.scale * job.length, rel=1e-12)
    assert len(placed.job.items) == len(job.items)
    # every drawn figure is bracketed by pen events
    pen = [it.on for it in job.items if isinstance(it, ToolEvent) and it.output == "pen"]
    assert pen[0] is True and pen[-1] is False and all(a != b for a, b in zip(pen, pen[1:]))


def test_star_f6000_is_the_star_at_a_hundred_millimetres_a_second():
    slow, fast = (drawn(load_job(str(JOBS / name))) for name in ("star.ngc", "star_f6000.ngc"))
    assert [(m.start, m.end) for m in fast] == [(m.start, m.end) for m in slow]
    assert [m.feed for m in slow] == pytest.approx([0.025] * len(slow))  # m/s
    assert [m.feed for m in fast] == pytest.approx([0.1] * len(fast))


def test_star():
    job = load_job(str(JOBS / "star.ngc"))
    verts = [((40 if k % 2 == 0 else 16) * math.cos(math.radians(90 + 36 * k)),
              (40 if k % 2 == 0 else 16) * math.sin(math.radians(90 + 36 * k))) for k in range(10)]
    lines = drawn(job)
    assert len(lines) == 10 and all(isinstance(m, Line) for m in lines)
    assert job.start == pytest.approx((0.0, 0.040))
    for i, m in enumerate(lines):
        assert m.end == pytest.approx(
            (verts[(i + 1) % 10][0] * MM, verts[(i + 1) % 10][1] * MM), abs=1e-7
        )
        assert m.feed == pytest.approx(0.025)  # F1500
        assert m.blend.mode == "blend" and m.blend.p == pytest.approx(0.05 * MM)
    edge = math.sqrt(40 ** 2 + 16 ** 2 - 2 * 40 * 16 * math.cos(math.radians(36))) * MM
    assert job.drawn_length == pytest.approx(10 * edge, abs=1e-6)
    spindle = [it.on for it in job.items if isinstance(it, ToolEvent) and it.output == "spindle"]
    assert spindle == [True, False]
    placed = load_placed_job(str(JOBS / "star.ngc"))
    assert drawn(placed.job)[3].end == pytest.approx(mapped(placed, lines[3].end), abs=1e-12)


def test_arcs_both_forms():
    job = load_job(str(JOBS / "arcs.ngc"))
    arcs = [m for m in job.motions if isinstance(m, Arc)]
    expected = [  # (N, centre mm, radius mm, sweep rad)
        (20, (15, 15), 15, math.pi),
        (40, (-15, 15), 15, math.pi),
        (50, (0, 15), 10, -2 * math.pi),
        (60, (50, 15), 10, math.pi / 2),
        (70, (50, 15), 10, -1.5 * math.pi),
    ]
    assert len(arcs) == len(expected)
    for a, (n, c, r, sweep) in zip(arcs, expected):
        assert a.source.n == n
        assert a.center == pytest.approx((c[0] * MM, c[1] * MM), abs=1e-12)
        assert a.radius == pytest.approx(r * MM)
        assert a.sweep == pytest.approx(sweep)
        assert a.blend.mode == "exact_stop"  # G61
        assert a.feed == pytest.approx(0.020)  # F1200
    assert job.drawn_length == pytest.approx((60 + 70 * math.pi) * MM, abs=1e-9)
    travels = [m for m in job.motions if not m.tool_down]
    assert [(t.start, t.end) for t in travels] == [
        (pytest.approx((-0.015, 0.0), abs=1e-12), pytest.approx((0.010, 0.015))),
        (pytest.approx((0.010, 0.015)), pytest.approx((0.040, 0.015))),
    ]
    assert all(t.rapid for t in travels)


def test_text_in_inches_and_mm():
    job = load_job(str(JOBS / "text.ngc"))
    c1, n1, n2, n3, c2 = drawn(job)
    # 5-decimal end points
    assert isinstance(c1, Arc) and c1.center == pytest.approx((0.4 * IN, 0.4 * IN), abs=1e-6)
    assert c1.radius == pytest.approx(0.4 * IN, rel=1e-5) and c1.sweep == pytest.approx(
        -1.5 * math.pi, abs=1e-4
    )
    assert c1.feed == pytest.approx(60 * IN / 60)
    assert c1.blend.p == pytest.approx(0.004 * IN)
    assert (n1.start, n1.end) == (pytest.approx((0.025, 0.0)), pytest.approx((0.025, 0.020)))
    assert n2.length == pytest.approx(0.025) and n3.end == pytest.approx((0.040, 0.020))
    assert isinstance(c2, Arc) and c2.center == pytest.approx((0.055, 0.010))
    assert c2.radius == pytest.approx(math.sqrt(125) * MM)
    assert c2.sweep == pytest.approx(-(2 * math.pi - 2 * math.atan2(5, 10)))
    assert n1.feed == pytest.approx(0.025)


def test_svg_logo():
    job = load_job(str(JOBS / "logo.svg"))
    k = 0.5 * MM  # 60 mm / 120 user units
    by = {}
    for m in job.motions:
        by.setdefault(m.source.element, []).append(m)
    ring = [m for m in by["'ring'"] if m.tool_down]
    assert all(isinstance(a, Arc) for a in ring) and sum(a.sweep for a in ring) == pytest.approx(
        -2 * math.pi
    )
    assert ring[0].center == pytest.approx((30 * k, -40 * k), rel=REL)
    assert ring[0].radius == pytest.approx(20 * k, rel=REL)
    frame = [m for m in by["'frame'"] if m.tool_down]
    assert sum(isinstance(m, Arc) for m in frame) == 4
    assert sum(m.length for m in frame) == pytest.approx(
        (2 * 96 + 2 * 56 + 2 * math.pi * 8) * k, rel=REL
    )
    wave_arc = next(m for m in by["'wave'"] if isinstance(m, Arc))
    assert wave_arc.center == pytest.approx((60 * k, -70 * k), rel=REL) and abs(
        wave_arc.sweep
    ) == pytest.approx(math.pi)
    # the heart's vertices lie on its Beziers (translate(80 40) scale(1.5)), within the 0.01 mm
    # tolerance
    heart = np.array([m.end for m in by["'heart'"] if m.tool_down])

    def cubic(p, t):
        p = [np.array(q, float) for q in p]
        t = t[:, None]
        return (
            (1 - t) ** 3 * p[0]
            + 3 * (1 - t) ** 2 * t * p[1]
            + 3 * (1 - t) * t**2 * p[2]
            + t**3 * p[3]
        )

    t = np.linspace(0, 1, 20001)
    curve = np.concatenate([cubic([(0, 10), (-20, -5), (-10, -20), (0, -8)], t),
                            cubic([(0, -8), (10, -20), (20, -5), (0, 10)], t)])
    curve = np.stack([(80 + 1.5 * curve[:, 0]) * k, -(40 + 1.5 * curve[:, 1]) * k], -1)
    a, b = curve[:-1], curve[1:]  # distance of each vertex to the curve as a fine polyline
    u = np.clip(
        np.einsum("nmk,mk->nm", heart[:, None] - a[None], b - a)
        / np.maximum(np.sum((b - a) ** 2, axis=1), 1e-300),
        0,
        1,
    )
    d = np.min(
        np.linalg.norm(heart[:, None] - (a[None] + u[..., None] * (b - a)[None]), axis=2), axis=1
    )
    assert d.max() < 1e-7  # the vertices are on the curve (the chords are within 0.01 mm)


def test_dxf_part():
    job = load_job(str(JOBS / "part.dxf"))
    by = {}
    for m in job.motions:
        if m.tool_down:
            by.setdefault(m.source.element.split(" #")[0], []).append(m)
    outline = by["LWPOLYLINE"]
    corners = [m for m in outline if isinstance(m, Arc)]
    assert len(corners) == 4 and all(a.sweep == pytest.approx(math.pi / 2) for a in corners)
    assert [a.center for a in corners] == [pytest.approx((x * MM, y * MM), abs=1e-12)
                                           for x, y in ((45, 5), (45, 25), (5, 25), (5, 5))]
    assert sum(m.length for m in outline) == pytest.approx(
        (2 * 40 + 2 * 20 + 2 * math.pi * 5) * MM
    )
    (hole,) = by["CIRCLE"]
    assert hole.center == pytest.approx((0.012, 0.015)) and hole.radius == pytest.approx(0.004)
    (moon,) = by["ARC"]
    assert moon.center == pytest.approx((0.035, 0.015)) and moon.sweep == pytest.approx(math.pi)
    (bar,) = by["LINE"]
    assert bar.start == pytest.approx(moon.end) and bar.length == pytest.approx(0.012)
    spline = np.array([by["SPLINE"][0].start] + [m.end for m in by["SPLINE"]])
    for p in [(20, 6), (25, 10), (30, 4), (38, 8)]:  # the fit points are on the flattened groove
        assert np.min(np.linalg.norm(spline - np.array(p) * MM, axis=1)) < 0.1 * MM
    assert spline[0] == pytest.approx((0.020, 0.006)) and spline[-1] == pytest.approx(
        (0.038, 0.008)
    )
