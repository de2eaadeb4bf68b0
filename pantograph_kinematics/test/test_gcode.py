"""G-code interpreter (issue 17 item 1): the subset, its modal semantics, arcs, refusals."""

import math

import numpy as np
import pytest

from pantograph_kinematics.gcode import GcodeOptions, parse_gcode
from pantograph_kinematics.job import Arc, Dwell, JobError, Line, ProgramStop, ToolEvent

MM = 1e-3
INCH = 0.0254


def motions(text, **kw):
    return parse_gcode(text, **kw).motions


def refused(text, line, column, *words):
    with pytest.raises(JobError) as exc:
        parse_gcode(text)
    err = exc.value
    assert (err.source.line, err.source.column) == (line, column), str(err)
    assert str(err).startswith(f"line {line}, column {column}: ")
    for w in words:
        assert w in str(err), str(err)
    return err


def assert_arc_consistent(a: Arc):
    """Start and end points lie on the circle at the stated angles; length = r |sweep|."""
    p = a.points(np.array([0.0, a.length]))
    np.testing.assert_allclose(p[0], a.start, atol=1e-12)
    np.testing.assert_allclose(p[1], a.end, atol=1e-12)
    assert a.length == pytest.approx(a.radius * abs(a.sweep))
    assert math.hypot(a.start[0] - a.center[0], a.start[1] - a.center[1]) == pytest.approx(
        a.radius, abs=1e-12
    )
    assert math.hypot(a.end[0] - a.center[0], a.end[1] - a.center[1]) == pytest.approx(
        a.radius, abs=1e-12
    )


# ------------------------------------------------------------------ lines, modal words, units

def test_lines_modal_words_feed_and_units():
    job = parse_gcode("G21 G90\nG1 X10 Y0 F600\nX10 Y5\nY20\nG0 X0 Y0\n")
    m = job.motions
    assert [type(x) for x in m] == [Line, Line, Line, Line]
    assert job.start == (0.0, 0.0)
    np.testing.assert_allclose([m[0].end, m[1].end, m[2].end, m[3].end],
                               [(0.010, 0), (0.010, 0.005), (0.010, 0.020), (0, 0)], atol=1e-15)
    # 600 mm/min = 10 mm/s
    assert m[1].feed == pytest.approx(0.010) and m[2].feed == pytest.approx(0.010)
    assert not m[2].rapid and m[3].rapid and m[3].feed is None
    assert [x.source.line for x in m] == [2, 3, 4, 5]  # the modal lines are not dropped


def test_inches_incremental_and_line_numbers():
    job = parse_gcode("N5 G20 G91 G1 X1 Y2 F60\nN6 X1 Y-1\n")
    m = job.motions
    np.testing.assert_allclose(m[0].end, (1 * INCH, 2 * INCH), atol=1e-15)
    np.testing.assert_allclose(m[1].end, (2 * INCH, 1 * INCH), atol=1e-15)
    assert m[0].feed == pytest.approx(60 * INCH / 60)
    assert (m[0].source.n, m[1].source.n) == (5, 6)
    # units switch within the program; G90 back to absolute
    m = motions("G21 G1 X10 F100\nG20 X1\nG91 X1\nG90 G21 X0\n")
    np.testing.assert_allclose([p.end[0] for p in m], [0.01, INCH, 2 * INCH, 0.0], atol=1e-15)
    # F on a G20 line is read in inches
    assert motions("G21\nG20 G1 X1 F10\n")[0].feed == pytest.approx(10 * INCH / 60)


def test_comments_spaces_case_and_percent():
    job = parse_gcode(
        "%\n(header) g1 x 1.5 y-.5 f +120 ; trailing\n( only a comment )\n;full line\n\n%\n"
    )
    (m,) = job.motions
    np.testing.assert_allclose(m.end, (1.5e-3, -0.5e-3), atol=1e-15)
    assert m.feed == pytest.approx(2e-3)
    assert m.source.column == 10  # the first word after the comment


def test_leading_rapids_position_the_start():
    job = parse_gcode("G0 X5 Y5\nG0 X10 Y10\nG1 X20 F60\n")
    assert job.start == pytest.approx((0.010, 0.010))
    assert len(job.motions) == 1
    np.testing.assert_allclose(job.motions[0].start, (0.010, 0.010))


def test_z_maps_to_tool_up_down_and_spindle_events():
    job = parse_gcode("G0 X1 Y1 Z5\nM3\nG1 Z-1 F60\nG1 X2\nG0 Z2\nG0 X3\nG1 X4 Z0\nM5\n")
    kinds = [
        (type(i).__name__, getattr(i, "output", None), getattr(i, "on", None)) for i in job.items
    ]
    assert kinds == [
        ("ToolEvent", "spindle", True), ("ToolEvent", "pen", True), ("Line", None, None),
        ("ToolEvent", "pen", False), ("Line", None, None), ("ToolEvent", "pen", True),
        ("Line", None, None), ("ToolEvent", "spindle", False),
    ]
    lines = job.motions
    assert [x.tool_down for x in lines] == [True, False, True]  # Z <= 0 down (Z0 too), Z > 0 up
    # a threshold parameter
    job = parse_gcode("G1 Z0.5 F60\nG1 X1\n", GcodeOptions(z_down=0.001))
    assert job.motions[0].tool_down


def test_dwell_stops_and_program_end():
    job = parse_gcode("G1 X1 F60\nG4 P0.5\nM0\nM1\nX2\nM2\nG1 X100\nthis is never read\n")
    types = [type(i) for i in job.items]
    assert types == [Line, Dwell, ProgramStop, ProgramStop, Line]
    assert job.items[1].seconds == 0.5
    assert (job.items[2].optional, job.items[3].optional) == (False, True)
    assert job.end == pytest.approx((0.002, 0.0))
    assert parse_gcode("G1 X1 F60\nM30\nX5\n").end == pytest.approx((0.001, 0.0))


def test_blending_modes():
    m = motions("G1 X1 F60\nG61 X2\nG61.1 X3\nG64 P0.05 Q0.01 X4\nG64 X5\nG20 G64 P0.001 X6\n")
    assert m[0].blend.mode == "blend" and m[0].blend.p is None  # LinuxCNC's default G64
    assert m[1].blend.mode == "exact_stop"
    assert m[2].blend.mode == "exact_path"
    assert (m[3].blend.mode, m[3].blend.p, m[3].blend.q) == (
        "blend", pytest.approx(5e-5), pytest.approx(1e-5),
    )
    assert m[4].blend.p is None
    assert m[5].blend.p == pytest.approx(0.001 * INCH)


def test_order_within_a_line_m3_before_motion_m0_after():
    job = parse_gcode("G1 X1 F60 M3\nG1 X2 M0\n")
    assert [type(i) for i in job.items] == [ToolEvent, Line, Line, ProgramStop]


# ------------------------------------------------------------------ arcs

def test_arc_centre_form_ccw_quarter():
    (a,) = motions("G0 X10 Y0\nG3 X0 Y10 I-10 J0 F600\n")
    assert isinstance(a, Arc) and a.ccw
    assert a.center == pytest.approx((0.0, 0.0), abs=1e-15)
    assert a.radius == pytest.approx(0.010)
    assert a.sweep == pytest.approx(math.pi / 2)
    assert a.length == pytest.approx(0.010 * math.pi / 2)
    assert_arc_consistent(a)
    mid = a.points(np.array([a.length / 2]))[0]
    np.testing.assert_allclose(mid, (0.010 / math.sqrt(2), 0.010 / math.sqrt(2)), atol=1e-12)


def test_arc_cw_and_full_circle():
    (a,) = motions("G0 X10 Y0\nG2 X0 Y-10 I-10 F600\n")
    assert a.sweep == pytest.approx(-math.pi / 2) and not a.ccw
    assert_arc_consistent(a)
    (c,) = motions("G0 X10 Y0\nG2 X10 Y0 I-10 J0 F600\n")
    assert c.sweep == pytest.approx(-2 * math.pi)
    assert c.length == pytest.approx(2 * math.pi * 0.010)
    assert c.start == c.end
    (c,) = motions("G0 X10 Y0\nG3 X10 I-10 F600\n")
    assert c.sweep == pytest.approx(2 * math.pi)


def test_arc_radius_form_short_and_long():
    # from (0,10) to (10,0): R > 0 the 90 deg arc, R < 0 the 270 deg arc
    (s,) = motions("G0 X0 Y10\nG2 X10 Y0 R10 F600\n")
    assert s.center == pytest.approx((0.0, 0.0), abs=1e-12) and s.sweep == pytest.approx(
        -math.pi / 2
    )
    (big,) = motions("G0 X0 Y10\nG2 X10 Y0 R-10 F600\n")
    assert big.center == pytest.approx((0.010, 0.010), abs=1e-12) and big.sweep == pytest.approx(
        -1.5 * math.pi
    )
    (s3,) = motions("G0 X0 Y10\nG3 X10 Y0 R10 F600\n")
    assert s3.center == pytest.approx((0.010, 0.010), abs=1e-12) and s3.sweep == pytest.approx(
        math.pi / 2
    )
    (l3,) = motions("G0 X0 Y10\nG3 X10 Y0 R-10 F600\n")
    assert l3.center == pytest.approx((0.0, 0.0), abs=1e-12) and l3.sweep == pytest.approx(
        1.5 * math.pi
    )
    for a in (s, big, s3, l3):
        assert_arc_consistent(a)
    # a half circle: chord = 2 R
    (h,) = motions("G0 X-15 Y30\nG3 X-15 Y0 R15 F600\n")
    assert h.center == pytest.approx((-0.015, 0.015), abs=1e-12) and h.sweep == pytest.approx(
        math.pi
    )


def test_arc_distance_modes():
    # G91.1 (default): I J from the start, even in G90; G90.1: absolute centre, even in G91
    (a,) = motions("G0 X40 Y15\nG90.1 G3 X50 Y5 I50 J15 F60\n")
    assert a.center == pytest.approx((0.050, 0.015), abs=1e-12) and a.sweep == pytest.approx(
        math.pi / 2
    )
    (b,) = motions("G0 X40 Y15\nG91 G90.1 G3 X10 Y-10 I50 J15 F60\n")
    assert b.end == pytest.approx((0.050, 0.005), abs=1e-12) and b.center == pytest.approx(
        (0.050, 0.015)
    )
    (c,) = motions("G0 X40 Y15\nG90.1\nG91.1 G3 X50 Y5 I10 J0 F60\n")
    assert c.center == pytest.approx((0.050, 0.015), abs=1e-12)


def test_arc_end_within_tolerance_is_made_exact():
    # end point 1 um off the circle (G21 tolerance 2 um + 1e-4 r): accepted, centre on the bisector
    (a,) = motions("G0 X10 Y0\nG3 X0 Y10.001 I-10 J0 F600\n")
    assert_arc_consistent(a)
    assert a.end == pytest.approx((0.0, 0.010001), abs=1e-15)
    assert math.hypot(a.center[0], a.center[1]) < 1e-6  # moved by about half the mismatch
    # inches: 0.0002 in absolute
    (b,) = motions("G20 G0 X1 Y0\nG3 X0 Y1.00015 I-1 J0 F6\n")
    assert_arc_consistent(b)


# ------------------------------------------------------------------ refusals (bad arcs first)

@pytest.mark.parametrize("text,line,column,words", [
    ("G0 X10 Y0\nG3 X0 Y10.01 I-10 J0 F600\n", 2, 14, ("not on the arc's circle",)),
    ("G0 X10 Y0\nG3 X0 Y0 I-4 J0 F600\n", 2, 10, ("not on the arc's circle",)),
    ("G20 G0 X1 Y0\nG3 X0 Y1.001 I-1 J0 F6\n", 2, 14, ("not on the arc's circle",)),
    ("G0 X0 Y0\nG2 X30 Y0 R10 F600\n", 2, 11, ("smaller than half the distance",)),
    ("G0 X0 Y0\nG2 X0 Y0 R10 F600\n", 2, 10, ("full circle needs I/J",)),
    ("G0 X0 Y0\nG2 X10 Y0 R0 F600\n", 2, 11, ("radius R is 0",)),
    ("G0 X0 Y0\nG2 X10 Y0 F600\n", 2, 1, ("needs I/J",)),
    ("G0 X0 Y0\nG2 X10 Y0 I5 R5 F600\n", 2, 14, ("either R or I/J",)),
    ("G0 X0 Y0\nG2 X10 Y0 I0 J0 F600\n", 2, 11, ("radius 0",)),
    ("G0 X0 Y0\nG90.1 G2 X10 Y0 I5 F600\n", 2, 17, ("both I and J",)),
    ("G0 X0 Y0\nG2 I5 F600\n", 2, 1, ("needs X and/or Y",)),
    ("G0 X0 Y0\nG2 X0 Y0 I5 P2 F600\n", 2, 13, ("turns",)),
    # ------------------------------------------------------------------ other refusals
    ("G1 X1 F60\nG38.2 X5\n", 2, 1, ("unsupported code G38.2",)),
    ("G1 X1 F60\nG81 X5\n", 2, 1, ("unsupported code G81",)),
    ("G1 X1 F60\nG1 X2 M6\n", 2, 7, ("unsupported code M6",)),
    ("G1 X1 F60\nM3 S1000\n", 2, 4, ("unsupported word 'S'",)),
    ("G1 X1 F60 T1\n", 1, 11, ("unsupported word 'T'",)),
    ("G1 X1 A5 F60\n", 1, 7, ("unsupported word 'A'",)),
    ("G18\n", 1, 1, ("only the XY plane",)),
    ("G1 X1 F60\n  G19 G1 X1\n", 2, 3, ("only the XY plane",)),
    ("G93 G1 X1 F60\n", 1, 1, ("unsupported code G93",)),
    ("G0 G1 X1 F60\n", 1, 4, ("same modal group",)),
    ("G20 G21\n", 1, 5, ("same modal group",)),
    ("M3 M5\n", 1, 4, ("same modal group",)),
    ("G1 X1 X2 F60\n", 1, 7, ("appears twice",)),
    ("G1 X1\n", 1, 1, ("no feed rate",)),
    ("X1 Y1\n", 1, 1, ("no motion mode",)),
    ("G1 X1 F0\n", 1, 7, ("must be > 0",)),
    ("G1 X1 F-5\n", 1, 7, ("must be > 0",)),
    ("G1 X1 (open comment F60\n", 1, 7, ("not closed",)),
    ("G1 X1 (a (nested) comment) F60\n", 1, 10, ("nested",)),
    ("G1 X1 F60 )\n", 1, 11, ("without an opening",)),
    ("G1 X F60\n", 1, 4, ("not followed by a number",)),
    ("G1 X1 F60 #1=2\n", 1, 11, ("unexpected character",)),
    ("G1 X1 F60\n/G1 X2\n", 2, 1, ("unexpected character",)),
    ("G1 X1 F60\nG1 X2 N10\n", 2, 7, ("first word",)),
    ("N1.5 G1 X1 F60\n", 1, 1, ("whole number",)),
    ("G1 X1 F60\nG4\n", 2, 1, ("needs P",)),
    ("G1 X1 F60\nG4 P-1\n", 2, 4, ("must be >= 0",)),
    ("G1 X1 F60\nG4 P1 X5\n", 2, 7, ("axis words on a G4",)),
    ("G1 X1 F60\nG4 G64 P1\n", 2, 4, ("share P",)),
    ("G1 X1 F60 P5\n", 1, 11, ("P is only used",)),
    ("G1 X1 F60 Q5\n", 1, 11, ("Q is only used",)),
    ("G64 Q0.1\n", 1, 5, ("needs P",)),
    ("G64 P-1\n", 1, 5, ("must be >= 0",)),
    ("G1 X1 I5 F60\n", 1, 7, ("only used with G2/G3",)),
    ("G1 X1 F60 % \n", 1, 11, ("alone on a line",)),
    ("G1.5 X1 F60\n", 1, 1, ("unsupported code G1.5",)),
    ("M2.5\n", 1, 1, ("unsupported code M2.5",)),
])
def test_refused_with_line_and_column(text, line, column, words):
    refused(text, line, column, *words)


@pytest.mark.parametrize("text", ["", "   \n\n", "(only comments)\n; and more\n", "G21 G90\nM2\n",
                                  "G0 X5 Y5\nG1 Z-1 F60\n"])
def test_no_motion_is_an_empty_job(text):
    with pytest.raises(JobError, match="empty job"):
        parse_gcode(text)


def test_bytes_input_and_binary_refused():
    assert len(parse_gcode(b"G1 X1 F60\n").motions) == 1
    with pytest.raises(JobError) as exc:
        parse_gcode(b"G1 X1 F60\nG1 X\x00\x01\x02\n")
    assert (exc.value.source.line, exc.value.source.column) == (2, 5)
    with pytest.raises(JobError, match="binary"):
        parse_gcode(b"G1 X1 F60\n\xff\xfe\x89PNG")
