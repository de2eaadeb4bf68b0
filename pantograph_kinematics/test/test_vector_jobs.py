"""SVG and DXF jobs: units, transforms, exact arcs, flattening within tolerance."""

import io
import math

import ezdxf
import numpy as np
import pytest

from pantograph_kinematics.job import Arc, JobError, Line
from pantograph_kinematics.vector_jobs import (
    VectorOptions, ellipse_steps, flatten_cubic, parse_dxf, parse_svg,
)

PX = 0.0254 / 96  # m per CSS px
REL = 1e-6  # svgelements' mm -> px constant is 3.7795296 (96 / 25.4 = 3.7795276): 0.5 ppm


def svg(body, attrs='width="100mm" height="50mm" viewBox="0 0 100 50"'):
    return f'<svg xmlns="http://www.w3.org/2000/svg" {attrs}>{body}</svg>'


def dist_to_polyline(points, poly):
    """Distance (m) of each point (N, 2) to the polyline (M, 2)."""
    a, b = poly[:-1], poly[1:]
    d = b - a
    L2 = np.maximum(np.sum(d * d, axis=1), 1e-300)
    t = np.clip(np.einsum("nmk,mk->nm", points[:, None, :] - a[None], d) / L2, 0.0, 1.0)
    proj = a[None] + t[..., None] * d[None]
    return np.min(np.linalg.norm(points[:, None, :] - proj, axis=2), axis=1)


def polyline_of(job):
    lines = [m for m in job.motions if m.tool_down]
    assert all(isinstance(m, Line) for m in lines)
    return np.array([lines[0].start] + [m.end for m in lines])


# ------------------------------------------------------------------ flattening bounds

def bezier(ctrl, t):
    p0, p1, p2, p3 = (np.asarray(c, float) for c in ctrl)
    t = t[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3


@pytest.mark.parametrize("seed", range(5))
def test_flatten_cubic_stays_within_tolerance(seed):
    rng = np.random.default_rng(seed)
    ctrl = rng.uniform(-0.05, 0.05, size=(4, 2))
    tol = 1e-5
    pts = np.array([ctrl[0]] + flatten_cubic(*ctrl, tol))
    np.testing.assert_allclose(pts[-1], ctrl[3])
    true = bezier(ctrl, np.linspace(0, 1, 4001))
    assert dist_to_polyline(true, pts).max() <= tol
    # and not needlessly fine: within 4x of a uniform grid that just meets the tolerance
    assert len(pts) < 4 * max(
        8,
        int(
            np.ceil(
                np.sum(np.linalg.norm(np.diff(true, axis=0), axis=1)) / math.sqrt(8 * tol * 0.002)
            )
        ),
    )


def test_ellipse_steps_bound():
    a, b, tol = 0.03, 0.01, 1e-5
    n = ellipse_steps(a, b, 2 * math.pi, tol)
    t = np.linspace(0, 2 * math.pi, n + 1)
    poly = np.stack([a * np.cos(t), b * np.sin(t)], -1)
    tt = np.linspace(0, 2 * math.pi, 20001)
    assert dist_to_polyline(np.stack([a * np.cos(tt), b * np.sin(tt)], -1), poly).max() <= tol


# ------------------------------------------------------------------ SVG

def test_svg_physical_units_viewbox_and_y_up():
    job = parse_svg(
        svg(
            '<line id="l" x1="0" y1="0" x2="50" y2="0"/><line x1="0" y1="0" x2="0" y2="10"/>',
            'width="100mm" height="50mm" viewBox="0 0 50 25"',
        )
    )
    lines = [m for m in job.motions if m.tool_down]
    assert lines[0].length == pytest.approx(0.100, rel=REL)  # 50 user units = 100 mm
    # y down in SVG -> up in the job, flipped
    assert lines[1].end[1] == pytest.approx(-0.020, rel=REL)
    assert str(lines[0].source) == "element 'l'"
    assert str(lines[1].source) == "element <line> #2"
    # without width/height a user unit is a CSS px
    job = parse_svg(svg('<line x1="0" y1="0" x2="96" y2="0"/>', 'viewBox="0 0 200 200"'))
    assert job.motions[0].length == pytest.approx(0.0254, rel=1e-12)


def test_svg_circle_is_exact_arcs_under_a_similarity_transform():
    job = parse_svg(
        svg('<g transform="translate(10 5) rotate(30)"><circle id="c" cx="20" cy="0" r="5"/></g>')
    )
    arcs = [m for m in job.motions if isinstance(m, Arc)]
    assert len(arcs) == len(job.motions) == 4
    cx = (10 + 20 * math.cos(math.radians(30))) * 1e-3
    cy = -(5 + 20 * math.sin(math.radians(30))) * 1e-3
    for a in arcs:
        assert a.center == pytest.approx((cx, cy), rel=REL)
        assert a.radius == pytest.approx(0.005, rel=REL)
    # SVG's clockwise stays as seen
    assert sum(a.sweep for a in arcs) == pytest.approx(-2 * math.pi)
    assert job.drawn_length == pytest.approx(2 * math.pi * 0.005, rel=REL)


def test_svg_path_arc_command_exact_and_rect_corners():
    job = parse_svg(svg('<path d="M 10 10 A 5 5 0 0 1 20 10"/>'))
    (a,) = job.motions
    assert isinstance(a, Arc)
    assert a.center == pytest.approx((0.015, -0.010), rel=REL) and abs(a.sweep) == pytest.approx(
        math.pi
    )
    # sweep-flag 1 in y-down runs clockwise on screen: through the top (y = 5 in SVG -> -5 mm)
    mid = a.points(np.array([a.length / 2]))[0]
    assert mid == pytest.approx((0.015, -0.005), rel=REL)
    job = parse_svg(svg('<rect x="0" y="0" width="20" height="10" rx="2"/>'))
    kinds = [type(m) for m in job.motions]
    assert kinds.count(Arc) == 4 and kinds.count(Line) == 4
    assert job.drawn_length == pytest.approx((2 * 16 + 2 * 6 + 2 * math.pi * 2) * 1e-3, rel=REL)


def test_svg_ellipse_and_nonuniform_scale_flattened_within_tolerance():
    tol = 1e-5
    job = parse_svg(
        svg('<g transform="scale(2 1)"><circle cx="20" cy="20" r="10"/></g>'),
        VectorOptions(tolerance=tol),
    )
    poly = polyline_of(job)
    t = np.linspace(0, 2 * math.pi, 20001)
    true = np.stack([0.040 + 0.020 * np.cos(t), -0.020 + 0.010 * np.sin(t)], -1)
    assert dist_to_polyline(true, poly).max() <= tol * (1 + 1e-3)
    job = parse_svg(
        svg('<ellipse cx="50" cy="20" rx="30" ry="10"/>'), VectorOptions(tolerance=tol)
    )
    poly = polyline_of(job)
    true = np.stack([0.050 + 0.030 * np.cos(t), -0.020 + 0.010 * np.sin(t)], -1)
    assert dist_to_polyline(true, poly).max() <= tol * (1 + 1e-3)


def test_svg_beziers_flattened_within_tolerance():
    tol = 1e-5
    job = parse_svg(
        svg('<path d="M 0 0 C 0 20 30 20 30 0 Q 45 -15 60 0"/>'), VectorOptions(tolerance=tol)
    )
    poly = polyline_of(job)
    c = bezier([(0, 0), (0, -20e-3), (30e-3, -20e-3), (30e-3, 0)], np.linspace(0, 1, 4001))
    q0, q1, q2 = np.array([30e-3, 0]), np.array([45e-3, 15e-3]), np.array([60e-3, 0])
    t = np.linspace(0, 1, 4001)[:, None]
    q = (1 - t) ** 2 * q0 + 2 * (1 - t) * t * q1 + t ** 2 * q2
    assert dist_to_polyline(np.concatenate([c, q]), poly).max() <= tol * (1 + 1e-3)
    np.testing.assert_allclose(poly[-1], (0.060, 0.0), rtol=REL, atol=1e-12)


def test_svg_figures_get_travels_and_pen_events():
    job = parse_svg(svg('<line x1="0" y1="0" x2="10" y2="0"/><line x1="10" y1="0" x2="10" '
                        'y2="10"/>'
                        '<line x1="50" y1="0" x2="60" y2="0"/>'), VectorOptions(feed=0.05))
    kinds = [
        (type(i).__name__, getattr(i, "on", None), getattr(i, "tool_down", None))
        for i in job.items
    ]
    # joined, no lift
    assert kinds == [("ToolEvent", True, None), ("Line", None, True), ("Line", None, True),
                     ("ToolEvent", False, None), ("Line", None, False), ("ToolEvent", True, None),
                     ("Line", None, True), ("ToolEvent", False, None)]
    travel = job.items[4]
    assert travel.rapid and travel.feed is None and not travel.tool_down
    assert job.items[1].feed == 0.05
    assert job.start == (0.0, 0.0)


@pytest.mark.parametrize("doc,words", [
    (svg('<text id="t" x="0" y="10">hello</text>'), ("element 't'", "convert text")),
    ('<svg xmlns="http://www.w3.org/2000/svg"><line x1="0"', ("line 1", "not a valid SVG")),
    ('<svg xmlns="http://www.w3.org/2000/svg">\n<g>\n</svg>', ("line 3", "not a valid SVG")),
    (svg(''), ("empty job",)),
    ('<html><body>no svg</body></html>', ("not an SVG document",)),
])
def test_bad_svg_refused(doc, words):
    with pytest.raises(JobError) as exc:
        parse_svg(doc)
    for w in words:
        assert w in str(exc.value)


# ------------------------------------------------------------------ DXF

def dxf_text(build, units=4):
    doc = ezdxf.new("R2010", setup=False)
    doc.header["$INSUNITS"] = units
    build(doc.modelspace())
    s = io.StringIO()
    doc.write(s)
    return s.getvalue()


def test_dxf_line_arc_circle_exact():
    text = dxf_text(
        lambda m: (
            m.add_line((0, 0), (10, 0)), m.add_arc((10, 5), 5, -90, 90), m.add_circle((30, 30), 3),
        )
    )
    job = parse_dxf(text)
    line, arc, travel, circle = job.motions
    assert line.end == pytest.approx((0.010, 0.0))
    assert (
        isinstance(arc, Arc)
        and arc.center == pytest.approx((0.010, 0.005))
        and arc.radius == pytest.approx(0.005)
    )
    assert arc.sweep == pytest.approx(math.pi) and arc.end == pytest.approx((0.010, 0.010))
    assert travel.rapid and not travel.tool_down
    assert circle.sweep == pytest.approx(2 * math.pi) and circle.radius == pytest.approx(0.003)
    assert circle.start == circle.end == pytest.approx((0.033, 0.030))
    assert str(line.source).startswith("element LINE #")


def test_dxf_units_inch():
    job = parse_dxf(dxf_text(lambda m: m.add_line((0, 0), (1, 0)), units=1))
    assert job.motions[0].length == pytest.approx(0.0254)
    job = parse_dxf(dxf_text(lambda m: m.add_line((0, 0), (1, 0)), units=0))  # unitless: mm
    assert job.motions[0].length == pytest.approx(0.001)
    with pytest.raises(JobError, match="INSUNITS"):
        parse_dxf(dxf_text(lambda m: m.add_line((0, 0), (1, 0)), units=13))


def test_dxf_lwpolyline_bulges_are_exact_arcs():
    b = math.tan(math.radians(90) / 4)  # a quarter circle
    job = parse_dxf(
        dxf_text(
            lambda m: m.add_lwpolyline(
                [(0, 0, b), (10, 10, 0), (20, 10, -1.0), (30, 10, 0)], format="xyb"
            )
        )
    )
    q, straight, half = job.motions
    # CCW from (0,0) to (10,10)
    assert isinstance(q, Arc) and q.center == pytest.approx((0.0, 0.010), abs=1e-12)
    assert q.sweep == pytest.approx(math.pi / 2) and q.radius == pytest.approx(0.010)
    assert isinstance(straight, Line) and straight.length == pytest.approx(0.010)
    # negative bulge: clockwise
    assert isinstance(half, Arc) and half.sweep == pytest.approx(-math.pi)
    assert half.center == pytest.approx((0.025, 0.010), abs=1e-12)


def test_dxf_mirrored_ocs_arc_runs_clockwise():
    job = parse_dxf(
        dxf_text(lambda m: m.add_arc((0, 5), 5, 90, 270, dxfattribs={"extrusion": (0, 0, -1)}))
    )
    (a,) = job.motions
    # OCS x is mirrored: centre (0, 5), from (0, 10) clockwise through (5, 5) to (0, 0)
    assert a.center == pytest.approx((0.0, 0.005), abs=1e-12)
    assert a.sweep == pytest.approx(-math.pi)
    assert a.points(np.array([a.length / 2]))[0] == pytest.approx((0.005, 0.005), abs=1e-12)


def test_dxf_spline_flattened_within_tolerance():
    tol = 1e-5
    fit = [(0, 0), (10, 5), (20, -5), (30, 0)]
    text = dxf_text(lambda m: m.add_spline(fit))
    job = parse_dxf(text, VectorOptions(tolerance=tol))
    poly = polyline_of(job)
    bs = ezdxf.read(io.StringIO(text)).modelspace().query("SPLINE")[0].construction_tool()
    true = np.array([(p[0], p[1]) for p in bs.points(np.linspace(0, bs.max_t, 5001))]) * 1e-3
    assert dist_to_polyline(true, poly).max() <= tol * (1 + 1e-3)
    for p in fit:  # a fit-point spline passes through its fit points
        assert dist_to_polyline(np.array([p]) * 1e-3, poly)[0] <= tol


@pytest.mark.parametrize(
    "build,words",
    [
        (
            lambda m: (m.add_line((0, 0), (1, 0)), m.add_text("hi")),
            ("element TEXT #", "unsupported DXF entity"),
        ),
        (lambda m: m.add_ellipse((0, 0), (10, 0, 0), 0.5), ("ELLIPSE",)),
        (
            lambda m: m.add_circle((0, 0), 5, dxfattribs={"extrusion": (1, 0, 0)}),
            ("CIRCLE #", "not in the XY plane"),
        ),
        (lambda m: None, ("empty job",)),
    ],
)
def test_bad_dxf_refused(build, words):
    with pytest.raises(JobError) as exc:
        parse_dxf(dxf_text(build))
    for w in words:
        assert w in str(exc.value)


@pytest.mark.parametrize(
    "text",
    [
        "0\nSECTION\n2\nENTITIES\n0\nLINE\n10\nnot a number\n", "hello world\n",
        "0\nSECTION\n2\nHEADER\n",
    ],
)
def test_malformed_dxf_refused(text):
    with pytest.raises(JobError, match="not a valid DXF|empty job"):
        parse_dxf(text)
