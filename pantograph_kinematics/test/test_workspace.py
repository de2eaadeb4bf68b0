"""Safe workspace (report section 3 with the DESIGN section 6 errata)."""

import math

import numpy as np
import pytest

from pantograph_kinematics.kinematics import Linkage, forward_kinematics, inches_to_m
from pantograph_kinematics.workspace import (
    CONSTRAINTS,
    Violation,
    Workspace,
    WorkspaceLimits,
    format_violations,
    home_pose,
    report_test_points,
)

L = Linkage().bar_length
D10, D20, D150 = (math.radians(d) for d in (10.0, 20.0, 150.0))


# ---------------------------------------------------------------- brute force from the report

def _report_ik(x, y, Lb):
    """Report eq. 7-13 written out independently (atan2 for the quadrants)."""
    m = np.hypot(x, y)
    n = np.hypot(2 * Lb - x, y)
    with np.errstate(invalid="ignore"):
        lam_a = np.arccos((2 * Lb**2 - m**2) / (2 * Lb**2))
        lam_b = np.arccos((2 * Lb**2 - n**2) / (2 * Lb**2))
    ta = np.arctan2(y, x) - (np.pi - lam_a) / 2
    tb = np.arctan2(2 * Lb - x, y) - (np.pi - lam_b) / 2
    return ta, tb, lam_a, lam_b


def _report_alpha_side(ta, tb, x, y, Lb):
    """Alpha by eq. 2 and the side of E relative to C->D (working configuration: left)."""
    cx, cy = Lb * np.cos(ta), Lb * np.sin(ta)
    dx, dy = 2 * Lb - Lb * np.sin(tb), Lb * np.cos(tb)
    with np.errstate(invalid="ignore"):
        alpha = np.arccos(
            np.sqrt((2 - np.sin(tb) - np.cos(ta)) ** 2 + (np.cos(tb) - np.sin(ta)) ** 2) / 2
        )
    left = (dx - cx) * (y - cy) - (dy - cy) * (x - cx) > 0
    return alpha, left


def _nanmin0(a, axis=0):
    """Min over axis 0 ignoring NaN (NaN only where every entry is NaN), without warnings."""
    return np.min(np.where(np.isnan(a), np.inf, a), axis=axis)


def _brute_force_xy(X, Y, Lb, lim):
    ta, tb, la, lb = _report_ik(X, Y, Lb)
    alpha, left = _report_alpha_side(ta, tb, X, Y, Lb)
    with np.errstate(invalid="ignore"):
        ok = (
            (la >= lim.lambda_a_min) & (la <= lim.lambda_a_max)
            & (lb >= lim.lambda_b_min) & (lb <= lim.lambda_b_max)
            & (alpha >= lim.alpha_min) & left
            & (ta >= lim.theta_a_min) & (ta <= lim.theta_a_max)
            & (tb >= lim.theta_b_min) & (tb <= lim.theta_b_max)
        )
    margin = _nanmin0(
        np.abs(
            np.stack(
                [
                    la - lim.lambda_a_min, la - lim.lambda_a_max, lb - lim.lambda_b_min,
                    lb - lim.lambda_b_max, alpha - lim.alpha_min, ta - lim.theta_a_min,
                    ta - lim.theta_a_max, tb - lim.theta_b_min, tb - lim.theta_b_max,
                ]
            )
        ),
        axis=0,
    )
    return ok, margin


@pytest.mark.parametrize("lb", [0.1524, 0.2])
def test_cartesian_check_agrees_with_brute_force(lb):
    ws = Workspace(Linkage(lb))
    xs = np.linspace(-0.5 * lb, 2.5 * lb, 301)
    ys = np.linspace(-0.5 * lb, 2.0 * lb, 251)
    X, Y = np.meshgrid(xs, ys)
    expected, margin = _brute_force_xy(X, Y, lb, ws.limits)
    got = ws.contains(X, Y)
    decided = ~(margin < 1e-9)  # points exactly on a boundary may go either way
    assert expected.sum() > 5000 and (~expected).sum() > 5000
    np.testing.assert_array_equal(got[decided], expected[decided])


def test_joint_check_agrees_with_brute_force():
    ws = Workspace()
    lim = ws.limits
    t = np.radians(np.arange(-100.0, 100.0, 0.75))
    TA, TB = np.meshgrid(t, t)
    # forward kinematics by report eq. 1-6, then lambda from eq. 9-10, alpha from eq. 2
    cx, cy = L * np.cos(TA), L * np.sin(TA)
    dx, dy = 2 * L - L * np.sin(TB), L * np.cos(TB)
    with np.errstate(invalid="ignore"):
        alpha = np.arccos(np.hypot(dx - cx, dy - cy) / (2 * L))
        beta = np.arctan2(dy - cy, dx - cx)
        ex, ey = cx + L * np.cos(alpha + beta), cy + L * np.sin(alpha + beta)
        ta2, tb2, la, lb = _report_ik(ex, ey, L)
        # the working configuration of Figure 7: the IK of that E gives back the angles
        same_mode = (np.abs(ta2 - TA) < 1e-9) & (np.abs(tb2 - TB) < 1e-9)
        ok = (
            same_mode
            & (la >= D10)
            & (la <= D150)
            & (lb >= D10)
            & (lb <= D150)
            & (alpha >= D20)
            & (TA >= lim.theta_a_min)
            & (TA <= lim.theta_a_max)
            & (TB >= lim.theta_b_min)
            & (TB <= lim.theta_b_max)
        )
        margin = _nanmin0(np.abs(np.stack([la - D10, la - D150, lb - D10, lb - D150, alpha - D20,
                                            TA - lim.theta_a_min, TA - lim.theta_a_max,
                                            TB - lim.theta_b_min, TB - lim.theta_b_max])), axis=0)
    got = ws.contains_joints(TA, TB)
    decided = ~(margin < 1e-9)
    assert ok.sum() > 10000 and (~ok).sum() > 10000
    np.testing.assert_array_equal(got[decided], ok[decided])
    # and joint-space and Cartesian checks agree where the configuration is the working one
    inside_xy = ws.contains(ex, ey)
    np.testing.assert_array_equal(got[decided & same_mode], inside_xy[decided & same_mode])


def test_corrected_report_inequalities_agree():
    """DESIGN section 6: eq. 14, 15, 17 as printed, eq. 16 and 18 with the corrected sense."""
    assert 2 * (1 - math.cos(D150)) == pytest.approx(3.73, abs=0.005)          # eq. 14
    assert 4 - 2 * (1 - math.cos(D150)) == pytest.approx(0.27, abs=0.005)      # eq. 15
    assert (2 * math.cos(D20)) ** 2 == pytest.approx(3.53, abs=0.005)          # eq. 16
    assert 2 * (1 - math.cos(D10)) == pytest.approx(0.03, abs=0.005)           # eq. 17
    assert 2 * (1 - math.cos(D10)) - 4 == pytest.approx(-3.97, abs=0.005)      # eq. 18 (corrected)
    ws = Workspace(limits=WorkspaceLimits(theta_a_min=-math.pi, theta_a_max=math.pi,
                                          theta_b_min=-math.pi, theta_b_max=math.pi))
    X, Y = np.meshgrid(np.linspace(-0.05, 0.35, 241), np.linspace(-0.1, 0.3, 241))
    r2 = (X**2 + Y**2) / L**2
    q2 = (X**2 + Y**2 - 4 * L * X) / L**2
    ta, tb, _, _ = _report_ik(X, Y, L)
    with np.errstate(invalid="ignore"):
        p2 = (2 - np.sin(tb) - np.cos(ta)) ** 2 + (np.cos(tb) - np.sin(ta)) ** 2
    _, left = _report_alpha_side(ta, tb, X, Y, L)
    k1, k4 = 2 * (1 - math.cos(D150)), 2 * (1 - math.cos(D10))
    k3 = (2 * math.cos(D20)) ** 2
    with np.errstate(invalid="ignore"):
        ok = (r2 <= k1) & (q2 <= k1 - 4) & (p2 <= k3) & (r2 >= k4) & (q2 >= k4 - 4) & left
        band = _nanmin0(
            np.abs(np.stack([r2 - k1, q2 - k1 + 4, p2 - k3, r2 - k4, q2 - k4 + 4])), axis=0
        )
    decided = ~(band < 1e-9)
    np.testing.assert_array_equal(ws.contains(X, Y)[decided], ok[decided])
    # the report's printed eq. 16 (>= 3.53) would reject the home pose: p^2 = 2 there
    (ta0, tb0), _ = home_pose()
    p2_home = (2 - math.sin(tb0) - math.cos(ta0)) ** 2 + (math.cos(tb0) - math.sin(ta0)) ** 2
    assert p2_home == pytest.approx(2.0) and not p2_home >= 3.53


def test_report_test_points_accepted_and_six_inches_is_the_smallest_half_inch():
    pts = report_test_points()
    np.testing.assert_allclose(pts[1], inches_to_m(np.array([3.0, 3.0])))
    ws = Workspace()
    for p in pts:
        assert ws.check_point(*p) == []
    # DESIGN section 6: 6 in is the smallest half-inch L_b for which all three pass
    ws55 = Workspace(Linkage.from_inches(5.5))
    failures = [v for p in pts for v in ws55.check_point(*p)]
    assert failures and failures[0].constraint == "alpha_min"


def test_home_pose_inside_with_margin():
    (q, xy) = home_pose()
    assert q == (0.0, 0.0)
    assert xy == pytest.approx((L, L))
    ws = Workspace()
    assert ws.check_point(*xy) == [] and ws.check_joints(*q) == []
    assert ws.home == pytest.approx((L, L))
    assert math.degrees(float(ws.min_margin(*xy))) == pytest.approx(25.0)  # alpha 45 vs 20 deg


@pytest.mark.parametrize(
    "point, constraint",
    [
        ((0.40, 0.10), "unreachable"),
        ((float("nan"), 0.1), "not_finite"),
        ((0.1, float("inf")), "not_finite"),
        ((-float("inf"), 0.1), "not_finite"),
        ((0.01, 0.01), "lambda_a_min"),
        ((0.28, 0.03), "alpha_min"),
        ((0.05, 0.26), "unreachable"),
        ((0.20, 0.23), "lambda_a_max"),
        ((0.27, 0.12), "lambda_a_max"),
        ((0.30, 0.01), "lambda_b_min"),
        ((0.015, 0.06), "lambda_b_max"),
    ],
)
def test_refused_points_name_the_constraint(point, constraint):
    v = Workspace().check_point(*point)
    assert v, f"{point} should be refused"
    names = [x.constraint for x in v]
    assert constraint in names
    first = v[names.index(constraint)]
    assert isinstance(first, Violation) and first.index == 0
    assert first.message.startswith(constraint) and "point" in first.message
    if constraint != "not_finite":
        assert first.margin > 0 and math.isfinite(first.margin)
    assert constraint in format_violations(v)


def test_violation_values_and_margins():
    ws = Workspace()
    v = {x.constraint: x for x in ws.check_point(0.01, 0.01)}["lambda_a_min"]
    m = math.hypot(0.01, 0.01)
    lam = math.acos((2 * L**2 - m**2) / (2 * L**2))
    assert v.value == pytest.approx(lam)
    assert v.limit == pytest.approx(D10)
    assert v.margin == pytest.approx(D10 - lam)
    u = {x.constraint: x for x in ws.check_point(0.4, 0.0)}["unreachable"]
    assert u.margin == pytest.approx(0.4 - 2 * L) and u.limit == pytest.approx(2 * L)


def test_joint_limits_and_assembly_mode():
    lim = WorkspaceLimits.from_degrees(
        theta_a_min=-30, theta_a_max=30, theta_b_min=-30, theta_b_max=30
    )
    ws = Workspace(limits=lim)
    names = [v.constraint for v in ws.check_joints(math.radians(-35), 0.0)]
    assert "theta_a_min" in names
    # the same Cartesian point is refused via its IK angles
    x, y = forward_kinematics(math.radians(-35), 0.0)
    assert "theta_a_min" in [v.constraint for v in ws.check_point(x, y)]
    assert "theta_b_max" in [v.constraint for v in ws.check_joints(0.0, math.radians(31))]
    # elbow D folded the other way: FK is defined but it is not the working configuration
    names = [v.constraint for v in Workspace().check_joints(0.3, 2.0)]
    assert "lambda_a_min" in names or "lambda_b_min" in names
    assert [v.constraint for v in Workspace().check_joints(-1.7, 0.0)] == ["unreachable"]
    assert [v.constraint for v in Workspace().check_joints(float("nan"), 0.0)] == ["not_finite"]


def test_path_check_reports_first_failing_sample_per_constraint():
    ws = Workspace()
    s = np.linspace(0.0, 1.0, 101)
    path = np.stack([L + 0.2 * s, L + 0.0 * s], axis=-1)  # from home to the right, out of reach
    v = ws.check_path(path, times=s * 2.0)
    names = [x.constraint for x in v]
    assert names[0] in CONSTRAINTS
    inside = ws.contains(path[:, 0], path[:, 1])
    first_bad = int(np.argmin(inside))
    assert min(x.index for x in v) == first_bad
    for x in v:
        assert f"sample {x.index}" in x.message and "t = " in x.message
        assert x.count >= 1
    assert "unreachable" in names
    unr = v[names.index("unreachable")]
    reach = np.maximum(np.hypot(path[:, 0], path[:, 1]), np.hypot(path[:, 0] - 2 * L, path[:, 1]))
    assert unr.count == int(np.sum(reach > 2 * L)) and unr.index == int(np.argmax(reach > 2 * L))
    # a path through NaN is refused at that sample
    bad = path[:10].copy()
    bad[4] = (np.nan, 0.1)
    v = ws.check_path(bad)
    assert v[0].constraint == "not_finite" and v[0].index == 4 and v[0].count == 1
    # a safe path gives nothing
    assert ws.check_path(np.array([[L, L], [L + 0.01, L]])) == []
    with pytest.raises(ValueError, match="shape"):
        ws.check_path(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="at least one"):
        ws.check_path(np.zeros((0, 2)))


def test_fast_point_check_agrees_with_array_check():
    ws = Workspace()
    X, Y = np.meshgrid(np.linspace(-0.05, 0.35, 61), np.linspace(-0.1, 0.3, 61))
    inside = ws.contains(X, Y)
    for x, y, ok in zip(X.ravel(), Y.ravel(), inside.ravel()):
        assert (ws.check_point(float(x), float(y)) == []) == bool(ok)


def test_limits_validation():
    with pytest.raises(ValueError, match="lambda_a"):
        WorkspaceLimits(lambda_a_min=1.0, lambda_a_max=0.5)
    with pytest.raises(ValueError, match="alpha_min"):
        WorkspaceLimits(alpha_min=0.0)
    with pytest.raises(ValueError, match="theta_b"):
        WorkspaceLimits(theta_b_min=0.2, theta_b_max=0.1)
    with pytest.raises(ValueError, match="finite"):
        WorkspaceLimits(theta_a_max=float("nan"))
    with pytest.raises(ValueError, match="limits"):
        Workspace(limits="wide")
    with pytest.raises(ValueError, match="check_point"):
        Workspace().check_point("a", 0.1)
    assert WorkspaceLimits.from_degrees(alpha_min=25).alpha_min == pytest.approx(math.radians(25))
