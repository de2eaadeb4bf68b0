"""Cartesian path generation and timing (report 5.5, 6.7, Figure 53)."""

import math

import numpy as np
import pytest

from pantograph_kinematics.differential import joint_velocity
from pantograph_kinematics.kinematics import Linkage, forward_kinematics, inverse_kinematics
from pantograph_kinematics.paths import (
    PathLimits, Trajectory, circle, concatenate, default_center, from_timed_points, hold,
    lissajous, point_to_point, polyline, square, with_approach,
)
from pantograph_kinematics.workspace import CONSTRAINTS, Workspace

LIM = PathLimits(max_velocity=0.1, max_acceleration=1.0)
C = np.array(default_center())
TOL = 1e-9


def dense(tr: Trajectory, n: int = 6001):
    return tr.sample_many(np.linspace(0.0, tr.duration, n))


def assert_common(tr: Trajectory, limits: PathLimits = LIM, near_limit: bool = True):
    """Limits respected, at rest at both ends, joint references consistent with IK / J^-1."""
    s = dense(tr)
    speed = np.hypot(*s.xy_velocity.T)
    acc = np.hypot(*s.xy_acceleration.T)
    assert speed.max() <= limits.max_velocity * (1 + 1e-9)
    assert acc.max() <= limits.max_acceleration * (1 + 1e-9)
    if near_limit:  # the time law actually uses the limits (not trivially slow)
        assert max(speed.max() / limits.max_velocity, acc.max() / limits.max_acceleration) > 0.5
    # start and end at rest, stored and sampled
    for v in (
        tr.xy_velocity[0], tr.xy_velocity[-1], tr.sample(0.0).xy_velocity,
        tr.sample(tr.duration).xy_velocity, tr.qd[0], tr.qd[-1],
    ):
        np.testing.assert_allclose(v, 0.0, atol=1e-12)
    after = tr.sample(tr.duration + 3.0)
    np.testing.assert_allclose(after.xy, tr.end, atol=1e-15)
    np.testing.assert_allclose(after.xy_acceleration, 0.0, atol=0)
    before = tr.sample(-1.0)
    np.testing.assert_allclose(before.xy, tr.start, atol=1e-15)
    # joint references: IK of the Cartesian samples, J^-1 of the velocity, FK goes back
    qa, qb = inverse_kinematics(s.xy[:, 0], s.xy[:, 1])
    np.testing.assert_allclose(s.q, np.stack([qa, qb], -1), atol=1e-12)
    np.testing.assert_allclose(s.qd, joint_velocity(s.q, s.xy_velocity), atol=1e-12)
    fx, fy = forward_kinematics(s.q[:, 0], s.q[:, 1])
    assert np.max(np.hypot(fx - s.xy[:, 0], fy - s.xy[:, 1])) < TOL
    # stored samples are the exact law at the stored times
    assert tr.t[0] == 0.0 and tr.t[-1] == pytest.approx(tr.duration)
    assert np.all(np.diff(tr.t) > 0) and np.max(np.diff(tr.t)) <= tr.sample_period + 1e-12
    again = tr.sample_many(tr.t)
    np.testing.assert_allclose(again.xy, tr.xy, atol=1e-15)
    np.testing.assert_allclose(again.qdd, tr.qdd, atol=1e-12)
    # whole path inside the safe workspace
    assert Workspace().check_path(s.xy) == []
    return s


def assert_derivatives_consistent(tr: Trajectory, n: int = 20001):
    """Velocity is the derivative of position, acceleration of velocity.

    Qdd of qd (central differences; the few samples straddling an acceleration step are excluded).
    """
    t = np.linspace(0.0, tr.duration, n)
    h = t[1] - t[0]
    s = tr.sample_many(t)
    a_max = tr.limits.max_acceleration
    v_num = (s.xy[2:] - s.xy[:-2]) / (2 * h)
    err = np.max(np.abs(v_num - s.xy_velocity[1:-1]), axis=1)
    assert np.mean(err < 1e-6) > 0.99
    assert err.max() < 2 * a_max * h  # only where the acceleration steps
    a_num = (s.xy_velocity[2:] - s.xy_velocity[:-2]) / (2 * h)
    err = np.max(np.abs(a_num - s.xy_acceleration[1:-1]), axis=1)
    assert np.mean(err < 1e-3) > 0.99
    qdd_num = (s.qd[2:] - s.qd[:-2]) / (2 * h)
    err = np.max(np.abs(qdd_num - s.qdd[1:-1]), axis=1)
    assert np.mean(err < 1e-2) > 0.99
    qd_num = (s.q[2:] - s.q[:-2]) / (2 * h)
    err = np.max(np.abs(qd_num - s.qd[1:-1]), axis=1)
    assert np.mean(err < 1e-5) > 0.99
    assert err.max() < 1e-3


def seg_distance(p, a, b):
    ab = b - a
    u = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.hypot(*(p - (a + u[:, None] * ab)).T)


def polyline_distance(p, pts):
    segs = [(pts[i], pts[i + 1]) for i in range(len(pts) - 1) if np.any(pts[i] != pts[i + 1])]
    return np.min(np.stack([seg_distance(p, a, b) for a, b in segs]), axis=0)


# ------------------------------------------------------------------------ shapes

def test_default_center_is_home_and_safe():
    assert default_center() == pytest.approx((0.1524, 0.1524))
    assert Workspace().check_point(*default_center()) == []
    assert default_center(Linkage(0.2)) == pytest.approx((0.2, 0.2))


def test_point_to_point_line_and_time_optimal_profile():
    goal = np.array([0.10, 0.12])
    tr = point_to_point(C, goal, LIM)
    s = assert_common(tr)
    assert_derivatives_consistent(tr)
    assert seg_distance(s.xy, C, goal).max() < TOL
    np.testing.assert_allclose(tr.end, goal, atol=1e-15)
    d = np.hypot(*(goal - C))
    v, a = LIM.max_velocity, LIM.max_acceleration
    expected = d / v + v / a if d > v * v / a else 2 * math.sqrt(d / a)
    assert tr.duration == pytest.approx(expected, rel=1e-12)
    assert tr.kind == "point_to_point"


def test_point_to_point_short_move_is_triangular():
    goal = C + np.array([0.002, 0.0])
    tr = point_to_point(C, goal, LIM)
    assert_common(tr, near_limit=False)
    assert tr.duration == pytest.approx(2 * math.sqrt(0.002 / LIM.max_acceleration))


def test_jerk_limited_point_to_point_uses_ruckig_profile():
    lim = PathLimits(0.1, 1.0, max_jerk=20.0)
    goal = np.array([0.10, 0.12])
    tr = point_to_point(C, goal, lim)
    s = assert_common(tr, lim)
    assert seg_distance(s.xy, C, goal).max() < TOL
    np.testing.assert_allclose(tr.end, goal, atol=1e-12)
    np.testing.assert_allclose(tr.sample(tr.duration * (1 - 1e-9)).xy, goal, atol=1e-9)
    assert tr.duration > point_to_point(C, goal, LIM).duration
    # acceleration is continuous: its finite-difference rate stays near the jerk limit
    t = np.linspace(0, tr.duration, 40001)
    acc = tr.sample_many(t).xy_acceleration
    jerk = np.hypot(*(np.diff(acc, axis=0) / (t[1] - t[0])).T)
    assert jerk.max() <= 20.0 * 1.001
    np.testing.assert_allclose(tr.sample(0.0).xy_acceleration, 0.0, atol=1e-12)


def test_zero_length_move_and_hold():
    tr = point_to_point(C, C, LIM)
    assert tr.duration == 0.0 and len(tr) == 1
    np.testing.assert_allclose(tr.sample(5.0).xy, C)
    h = hold(C)
    assert h.duration == 0.0 and np.allclose(h.q[0], 0.0, atol=1e-15)


def test_polyline_stop_at_corners_exact_and_stops():
    pts = np.array([C, C + (0.03, 0.0), C + (0.03, 0.02), C + (-0.01, 0.03)])
    tr = polyline(pts, LIM, stop_at_corners=True)
    s = assert_common(tr)
    assert_derivatives_consistent(tr)
    assert polyline_distance(s.xy, pts).max() < TOL
    for corner in pts[1:-1]:  # it passes every corner at rest
        k = np.argmin(np.hypot(*(s.xy - corner).T))
        assert np.hypot(*(s.xy[k] - corner)) < 1e-3
    speeds_at_corners = [np.hypot(*tr.sample(t).xy_velocity) for t in tr._starts[1:]]
    np.testing.assert_allclose(speeds_at_corners, 0.0, atol=1e-12)


def test_polyline_blended_is_lines_plus_tangent_arcs_and_faster():
    pts = np.array([C + (-0.03, -0.02), C + (0.03, -0.02), C + (0.03, 0.02), C + (-0.01, 0.03)])
    stop = polyline(pts, LIM, stop_at_corners=True)
    smooth = polyline(pts, LIM, stop_at_corners=False, blend_radius=0.004)
    s = assert_common(smooth)
    assert_derivatives_consistent(smooth)
    assert smooth.duration < stop.duration
    # samples on the polyline except near corners, where they are within the blend deviation
    d = polyline_distance(s.xy, pts)
    near_corner = np.min(np.stack([np.hypot(*(s.xy - c).T) for c in pts[1:-1]]), axis=0) < 0.0075
    assert d[~near_corner].max() < TOL
    assert 1e-4 < d.max() <= 0.004  # corners are cut, by less than the blend radius
    # it does not stop at the corners: minimum speed away from the ends is > 0
    speed = np.hypot(*s.xy_velocity.T)
    inner = (s.t > 0.1 * smooth.duration) & (s.t < 0.9 * smooth.duration)
    assert speed[inner].min() > 0.01


def test_polyline_reversal_stops_and_duplicates_ignored():
    pts = np.array([C, C + (0.02, 0.0), C + (0.02, 0.0), C])
    tr = polyline(pts, LIM, stop_at_corners=False)
    s = assert_common(tr)
    assert polyline_distance(s.xy, pts).max() < TOL
    k = np.argmax(s.xy[:, 0])
    assert np.hypot(*s.xy_velocity[k]) < 1e-2  # stops at the reversal


@pytest.mark.parametrize("stop", [True, False])
def test_square_matches_analytic_shape(stop):
    side, radius = 0.025, 0.004
    tr = square(C, side, LIM, stop_at_corners=stop, blend_radius=radius)
    s = assert_common(tr)
    assert_derivatives_consistent(tr)
    h = side / 2
    q = np.abs(s.xy - C)
    if stop:  # exact square: Chebyshev distance h from the centre
        assert np.max(np.abs(np.max(q, axis=1) - h)) < TOL
        # it visits all four corners
        for sx, sy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            assert np.min(np.hypot(*(s.xy - (C + (sx * h, sy * h))).T)) < 1e-3
    else:  # rounded square (signed distance of a box with rounded corners) = 0
        qq = q - (h - radius)
        sdf = np.hypot(*np.maximum(qq, 0).T) + np.minimum(np.max(qq, axis=1), 0) - radius
        assert np.max(np.abs(sdf)) < TOL
    np.testing.assert_allclose(tr.start, C + (0, -h), atol=1e-15)
    np.testing.assert_allclose(tr.end, tr.start, atol=1e-12)
    assert tr.kind == "square"


def test_square_laps_and_default_report_size():
    one = square(limits=LIM)
    two = square(limits=LIM, laps=2)
    assert two.duration == pytest.approx(2 * one.duration)
    assert np.ptp(one.xy[:, 0]) == pytest.approx(0.025)


def test_circle_matches_analytic_shape_and_rate():
    tr = circle(C, 0.02, 1.25, 1.0, LIM)
    s = assert_common(tr, near_limit=True)
    assert_derivatives_consistent(tr)
    assert np.max(np.abs(np.hypot(*(s.xy - C).T) - 0.02)) < TOL
    # cruise at 1.25 rad/s (report 6.7): speed r w = 0.025 m/s in the middle of the run
    mid = tr.sample(tr.duration / 2)
    assert np.hypot(*mid.xy_velocity) == pytest.approx(0.02 * 1.25, rel=1e-12)
    # full revolution: back at the start, having gone around
    np.testing.assert_allclose(tr.end, tr.start, atol=1e-12)
    ang = np.unwrap(np.arctan2(s.xy[:, 1] - C[1], s.xy[:, 0] - C[0]))
    assert ang[-1] - ang[0] == pytest.approx(2 * math.pi, abs=1e-9)
    assert np.all(np.diff(ang) >= -1e-12)
    assert tr.duration == pytest.approx(2 * math.pi / 1.25, rel=0.01)


def test_circle_options():
    tr = circle(C, 0.015, None, 0.5, LIM, start_angle=math.pi / 2, clockwise=True)
    s = assert_common(tr)
    np.testing.assert_allclose(tr.start, C + (0.0, 0.015), atol=1e-15)
    np.testing.assert_allclose(tr.end, C + (0.0, -0.015), atol=1e-12)
    assert np.all(s.xy[1:-1, 0] >= C[0] - 1e-12)  # clockwise from the top: the right half
    with pytest.raises(ValueError, match="max_velocity"):
        circle(C, 0.02, 10.0, 1.0, LIM)
    with pytest.raises(ValueError, match="max_acceleration"):
        circle(C, 0.02, 2.0, 1.0, PathLimits(1.0, 0.05))
    with pytest.raises(ValueError, match="radius"):
        circle(C, -0.02)


def test_jerk_limited_circle():
    lim = PathLimits(0.1, 1.0, max_jerk=5.0)
    tr = circle(C, 0.02, 1.25, 1.0, lim)
    s = assert_common(tr, lim, near_limit=False)
    assert np.max(np.abs(np.hypot(*(s.xy - C).T) - 0.02)) < TOL


def _curve_distance(p, f, f1, f2, periods=1.0):
    """Distance of points to a parametric curve: dense search, then Newton on phi."""
    grid = np.linspace(0, 2 * np.pi * periods, 20001)
    cg = f(grid)
    phi = grid[
        np.argmin(np.hypot(cg[None, :, 0] - p[:, None, 0], cg[None, :, 1] - p[:, None, 1]), axis=1)
    ]
    for _ in range(8):
        r = f(phi) - p
        d1, d2 = f1(phi), f2(phi)
        g = np.sum(r * d1, axis=1)
        hh = np.sum(d1 * d1, axis=1) + np.sum(r * d2, axis=1)
        phi = phi - g / hh
    return np.hypot(*(f(phi) - p).T)


def test_lissajous_figure_eight_matches_analytic_shape():
    ax, ay = 0.03, 0.015
    tr = lissajous(C, ax, ay, (1, 2), 0.0, 1.25, 1.0, LIM)
    s = assert_common(tr, near_limit=False)
    assert_derivatives_consistent(tr)

    def f(t):
        return C + np.stack([ax * np.sin(t), ay * np.sin(2 * t)], -1)

    def f1(t):
        return np.stack([ax * np.cos(t), 2 * ay * np.cos(2 * t)], -1)

    def f2(t):
        return np.stack([-ax * np.sin(t), -4 * ay * np.sin(2 * t)], -1)

    pts = s.xy[::10]
    assert _curve_distance(pts, f, f1, f2).max() < TOL
    # figure eight: passes the centre twice (start, middle, end) and spans the amplitudes
    assert np.ptp(s.xy[:, 0]) == pytest.approx(2 * ax, rel=1e-6)
    assert np.ptp(s.xy[:, 1]) == pytest.approx(2 * ay, rel=1e-6)
    np.testing.assert_allclose(tr.start, C, atol=1e-15)
    np.testing.assert_allclose(tr.end, C, atol=1e-12)
    np.testing.assert_allclose(tr.sample(tr.duration / 2).xy, C, atol=1e-9)


def test_lissajous_other_ratio_and_fastest_rate():
    tr = lissajous(C, 0.02, 0.02, (3, 2), math.pi / 2, None, 1.0, LIM)
    assert_common(tr)
    with pytest.raises(ValueError, match="frequency_ratio"):
        lissajous(C, 0.02, 0.02, (1.5, 2))
    with pytest.raises(ValueError, match="max_velocity"):
        lissajous(C, 0.03, 0.015, (1, 2), 0.0, 5.0, 1.0, LIM)


# ------------------------------------------------------------------------ refusals

def test_paths_crossing_the_boundary_are_refused_with_the_constraint():
    with pytest.raises(ValueError) as exc:
        point_to_point(C, (0.40, 0.10), LIM)
    msg = str(exc.value)
    assert "point_to_point" in msg and "sample" in msg and "t = " in msg
    assert any(name in msg for name in CONSTRAINTS)
    with pytest.raises(ValueError, match="alpha_min") as exc:
        circle((0.14, 0.05), 0.02, 1.25, 1.0, LIM)
    assert "sample" in str(exc.value)
    with pytest.raises(ValueError, match="lambda_a_max"):
        square((0.25, 0.13), 0.05, LIM)
    # both ends safe, the straight line between them is not (it cuts the alpha boundary)
    a, b = np.array([0.10, 0.03]), np.array([0.26, 0.10])
    ws = Workspace()
    assert ws.check_point(*a) == [] and ws.check_point(*b) == []
    with pytest.raises(ValueError, match="alpha_min") as exc:
        point_to_point(a, b, LIM)
    assert "safe workspace" in str(exc.value)
    # a blended polyline whose waypoints go out of reach
    with pytest.raises(ValueError, match="safe workspace"):
        polyline([C, (0.30, 0.01), C], LIM, stop_at_corners=False)


def test_refused_bad_inputs():
    with pytest.raises(ValueError, match="goal"):
        point_to_point(C, (np.nan, 0.1))
    with pytest.raises(ValueError, match="start"):
        point_to_point((0.1, np.inf), C)
    with pytest.raises(ValueError, match="waypoints"):
        polyline(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="waypoints"):
        polyline([[0.1, 0.1, 0.1]])
    with pytest.raises(ValueError, match="blend_radius"):
        polyline([C, C + 0.01], blend_radius=-1.0, stop_at_corners=False)
    with pytest.raises(ValueError, match="side"):
        square(C, 0.0)
    with pytest.raises(ValueError, match="laps"):
        square(C, laps=0)
    for kwargs in (
        {"max_velocity": 0.0}, {"max_acceleration": -1.0}, {"max_velocity": np.nan},
        {"max_jerk": 0.0},
    ):
        with pytest.raises(ValueError, match="PathLimits"):
            PathLimits(**kwargs)
    with pytest.raises(ValueError, match="sample_period"):
        point_to_point(C, C + 0.01, sample_period=0.0)


# ------------------------------------------------------------------------ timed paths

def test_timed_points_follow_the_stamps():
    t = np.array([10.0, 11.0, 12.5, 14.0])  # absolute stamps, e.g. ROS time
    pts = np.array([C, C + (0.02, 0.0), C + (0.02, 0.02), C + (0.0, 0.01)])
    tr = from_timed_points(t, pts, LIM)
    assert_common(tr, near_limit=False)
    assert_derivatives_consistent(tr)
    assert tr.duration == pytest.approx(4.0)
    for ti, p in zip(t - t[0], pts):
        np.testing.assert_allclose(tr.sample(ti).xy, p, atol=1e-12)
    assert tr.kind == "path"


def test_timed_points_all_zero_stamps_use_the_limits():
    pts = np.array([C, C + (0.02, 0.0), C + (0.02, 0.02)])
    tr = from_timed_points(np.zeros(3), pts, LIM)
    assert_common(tr)
    ref = polyline(pts, LIM, stop_at_corners=False)  # default: corners blended
    assert tr.duration == pytest.approx(ref.duration)
    np.testing.assert_allclose(tr.xy, ref.xy, atol=1e-15)
    exact = from_timed_points(np.zeros(3), pts, LIM, stop_at_corners=True)
    assert polyline_distance(dense(exact).xy, pts).max() < TOL
    single = from_timed_points([3.0], [C], LIM)
    assert single.duration == 0.0


@pytest.mark.parametrize(
    "times, xy, match",
    [
        ([0.0, 1.0, 1.0], None, "duplicate stamp at poses 1 and 2"),
        ([0.0, 2.0, 1.0], None, "backwards"),
        ([0.0, np.nan, 2.0], None, "stamp 1 is not finite"),
        ([0.0, 1.0], None, "2 stamps for 3 points"),
        ([0.0, 1.0, 2.0], [[0.15, 0.15], [np.nan, 0.15], [0.15, 0.16]], "point 1 is not finite"),
        ([], np.zeros((0, 2)), "at least one"),
        ([0.0, 1.0, 2.0], [[0.15, 0.15, 0.0]] * 3, "shape"),
        ([0.0, 0.01, 0.02], None, "max_velocity"),
    ],
)
def test_malformed_timed_points_refused(times, xy, match):
    if xy is None:
        xy = [C, C + (0.02, 0.0), C + (0.02, 0.02)]
    with pytest.raises(ValueError, match=match):
        from_timed_points(times, xy, LIM)


def test_timed_points_acceleration_limit_and_workspace():
    pts = [C, C + (0.02, 0.0), C]
    with pytest.raises(ValueError, match="max_acceleration"):
        from_timed_points([0.0, 0.4, 0.8], pts, PathLimits(1.0, 0.2))
    with pytest.raises(ValueError, match="unreachable|lambda|alpha"):
        from_timed_points([0.0, 5.0, 10.0], [C, (0.29, 0.05), C], LIM)


# ------------------------------------------------------------------------ composition

def test_with_approach_and_concatenate():
    shape = circle(C, 0.02, 1.25, 1.0, LIM)
    start = np.array([0.12, 0.13])
    tr = with_approach(start, shape)
    s = assert_common(tr)
    np.testing.assert_allclose(tr.start, start)
    assert tr.duration == pytest.approx(
        shape.duration + point_to_point(start, shape.start, LIM).duration
    )
    np.testing.assert_allclose(
        tr.sample(tr.duration - 1.0).xy, shape.sample(shape.duration - 1.0).xy, atol=1e-12
    )
    assert with_approach(shape.start, shape) is shape
    with pytest.raises(ValueError, match="starts"):
        concatenate([shape, point_to_point(C, C + 0.01, LIM)])
    back = concatenate(
        [point_to_point(C, shape.start, LIM), shape, point_to_point(shape.end, C, LIM)]
    )
    assert back.kind == "point_to_point+circle+point_to_point"
    assert np.max(np.hypot(*(s.xy[1:] - s.xy[:-1]).T)) < 1e-3  # continuous


def test_sampling_at_any_rate():
    tr = square(limits=LIM)
    one = tr.sample(0.3)
    many = tr.sample_many([0.3, 0.31])
    np.testing.assert_allclose(many.xy[0], one.xy)
    np.testing.assert_allclose(many.q[0], one.q)
    assert one.xy.shape == (2,) and many.qdd.shape == (2, 2)
    # any rate: a 37 Hz vector of times gives the same as one call per time
    times = np.arange(0.0, tr.duration, 1.0 / 37.0)
    vec = tr.sample_many(times)
    for k, t in enumerate(times):
        one = tr.sample(t)
        np.testing.assert_allclose(vec.xy[k], one.xy, atol=0)
        np.testing.assert_allclose(vec.qd[k], one.qd, atol=0)
    with pytest.raises(ValueError, match="finite"):
        tr.sample_many([0.0, np.nan])
    assert 0.0 <= tr.progress(0.5) <= 1.0 and tr.progress(1e9) == 1.0
