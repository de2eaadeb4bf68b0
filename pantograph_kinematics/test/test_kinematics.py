"""Forward / inverse / differential kinematics (report sections 2.1-2.2)."""

import math

import numpy as np
import pytest

from pantograph_kinematics.differential import (
    cartesian_acceleration,
    cartesian_velocity,
    condition_number,
    jacobian,
    joint_acceleration,
    joint_references,
    joint_velocity,
)
from pantograph_kinematics.kinematics import (
    DEFAULT_LINKAGE,
    Linkage,
    forward_kinematics,
    inches_to_m,
    inverse_kinematics,
    inverse_kinematics_nan,
    linkage_angles,
    linkage_points,
    m_to_inches,
)
from pantograph_kinematics.workspace import Workspace

L = DEFAULT_LINKAGE.bar_length


@pytest.fixture(scope="module")
def safe_points():
    X, Y, inside = Workspace().grid(resolution=1e-3)
    pts = np.stack([X[inside], Y[inside]], axis=-1)
    assert pts.shape[0] > 20000  # a dense grid of the safe workspace
    return pts


@pytest.fixture(scope="module")
def safe_joints():
    ta = np.radians(np.arange(-90.0, 90.0, 0.5))
    TA, TB = np.meshgrid(ta, ta)
    ok = Workspace().contains_joints(TA, TB)
    q = np.stack([TA[ok], TB[ok]], axis=-1)
    assert q.shape[0] > 20000
    return q


def test_home_pose_geometry():
    x, y = forward_kinematics(0.0, 0.0)
    assert (x, y) == pytest.approx((L, L), abs=1e-15)
    pts = linkage_points(0.0, 0.0)
    np.testing.assert_allclose(pts.C, [L, 0.0], atol=1e-15)
    np.testing.assert_allclose(pts.D, [2 * L, L], atol=1e-15)
    ang = linkage_angles(0.0, 0.0)
    assert math.degrees(ang.alpha) == pytest.approx(45.0)
    assert math.degrees(ang.beta) == pytest.approx(45.0)
    assert math.degrees(ang.lambda_a) == pytest.approx(90.0)
    assert math.degrees(ang.lambda_b) == pytest.approx(90.0)
    np.testing.assert_allclose(
        jacobian(0.0, 0.0), L * np.array([[0.0, -1.0], [1.0, 0.0]]), atol=1e-15
    )
    assert condition_number(0.0, 0.0) == pytest.approx(1.0)


def test_fk_of_ik_on_dense_safe_grid(safe_points):
    ta, tb = inverse_kinematics(safe_points[:, 0], safe_points[:, 1])
    x, y = forward_kinematics(ta, tb)
    err = np.hypot(x - safe_points[:, 0], y - safe_points[:, 1])
    assert err.max() < 1e-9


def test_ik_of_fk_on_safe_joint_set(safe_joints):
    x, y = forward_kinematics(safe_joints[:, 0], safe_joints[:, 1])
    ta, tb = inverse_kinematics(x, y)
    assert np.max(np.abs(ta - safe_joints[:, 0])) < 1e-9
    assert np.max(np.abs(tb - safe_joints[:, 1])) < 1e-9


def test_bars_keep_their_length(safe_joints):
    pts = linkage_points(safe_joints[:, 0], safe_joints[:, 1])
    for a, b in ((pts.A, pts.C), (pts.C, pts.E), (pts.E, pts.D), (pts.D, pts.B)):
        np.testing.assert_allclose(np.hypot(*(b - a).T), L, rtol=1e-12)


def test_scalar_and_vector_paths_agree(safe_points):
    rng = np.random.default_rng(0)
    for p in safe_points[rng.choice(len(safe_points), 50, replace=False)]:
        qs = inverse_kinematics(float(p[0]), float(p[1]))
        assert isinstance(qs[0], float)
        qv = inverse_kinematics(p[0:1], p[1:2])
        assert qs == pytest.approx((qv[0][0], qv[1][0]), abs=1e-14)
        xs = forward_kinematics(*qs)
        xv = forward_kinematics(np.array([qs[0]]), np.array([qs[1]]))
        assert xs == pytest.approx((xv[0][0], xv[1][0]), abs=1e-15)


def test_other_bar_length_roundtrip():
    lk = Linkage(0.2)
    q = (0.3, -0.2)
    assert inverse_kinematics(*forward_kinematics(*q, lk), lk) == pytest.approx(q, abs=1e-12)
    assert lk.home == (0.2, 0.2)


def test_unreachable_and_non_finite_points_raise():
    with pytest.raises(ValueError, match="out of reach"):
        inverse_kinematics(0.4, 0.1)
    with pytest.raises(ValueError, match="finite"):
        inverse_kinematics(float("nan"), 0.1)
    with pytest.raises(ValueError, match="finite"):
        inverse_kinematics(0.1, float("inf"))
    with pytest.raises(ValueError, match="index"):
        inverse_kinematics(np.array([0.1, 0.4]), np.array([0.1, 0.1]))
    with pytest.raises(ValueError):
        forward_kinematics(float("nan"), 0.0)
    with pytest.raises(ValueError, match="cannot close"):
        forward_kinematics(-1.7, 0.0)  # |CD| > 2 L_b


def test_nan_variant_marks_only_bad_entries():
    x = np.array([0.1, 0.4, np.nan, L])
    y = np.array([0.1, 0.1, 0.1, L])
    ta, tb = inverse_kinematics_nan(x, y)
    assert np.isnan(ta[1:3]).all() and np.isnan(tb[1:3]).all()
    assert np.isfinite(ta[[0, 3]]).all()
    assert ta[3] == pytest.approx(0.0, abs=1e-15) and tb[3] == pytest.approx(0.0, abs=1e-15)
    assert all(math.isnan(v) for v in inverse_kinematics(0.4, 0.0, nan_on_invalid=True))
    fx, _ = forward_kinematics(np.array([0.0, -1.7]), np.array([0.0, 0.0]), nan_on_invalid=True)
    assert np.isfinite(fx[0]) and np.isnan(fx[1])


def test_linkage_validation():
    for bad in (0.0, -0.1, float("nan"), float("inf"), "0.1", True):
        with pytest.raises(ValueError, match="bar_length"):
            Linkage(bad)
    assert Linkage.from_inches(6.0).bar_length == pytest.approx(0.1524)
    with pytest.raises(ValueError, match="linkage"):
        forward_kinematics(0.0, 0.0, 0.15)


def test_inch_helpers():
    assert inches_to_m(6.0) == pytest.approx(0.1524)
    np.testing.assert_allclose(m_to_inches(inches_to_m(np.array([5.5, 2.0]))), [5.5, 2.0])


def _fd_jacobian(q, h=1e-6):
    cols = []
    for e in np.eye(2):
        xp = np.stack(forward_kinematics(q[:, 0] + h * e[0], q[:, 1] + h * e[1]), -1)
        xm = np.stack(forward_kinematics(q[:, 0] - h * e[0], q[:, 1] - h * e[1]), -1)
        cols.append((xp - xm) / (2 * h))
    return np.stack(cols, axis=-1)


def test_jacobian_matches_finite_differences(safe_joints):
    q = safe_joints[::7]
    J = jacobian(q[:, 0], q[:, 1])
    assert J.shape == (len(q), 2, 2)
    np.testing.assert_allclose(J, _fd_jacobian(q), atol=1e-8)


def test_condition_number_matches_numpy(safe_joints):
    q = safe_joints[::53]
    c = condition_number(q[:, 0], q[:, 1])
    ref = np.linalg.cond(jacobian(q[:, 0], q[:, 1]))
    np.testing.assert_allclose(c, ref, rtol=1e-9)
    assert np.all(c >= 1.0)


def test_velocity_maps_are_inverse(safe_joints):
    rng = np.random.default_rng(1)
    q = safe_joints[::11]
    qd = rng.normal(size=q.shape)
    v = cartesian_velocity(q, qd)
    np.testing.assert_allclose(
        v, np.einsum("nij,nj->ni", jacobian(q[:, 0], q[:, 1]), qd), atol=1e-15
    )
    np.testing.assert_allclose(joint_velocity(q, v), qd, rtol=1e-8, atol=1e-10)


def test_joint_acceleration_matches_second_derivative_of_ik():
    # a smooth Cartesian curve inside the workspace; IK applied, then differentiated numerically
    t = np.linspace(0.0, 2.0, 4001)
    h = t[1] - t[0]
    cx, cy = L, L
    xy = np.stack([cx + 0.03 * np.sin(2.1 * t), cy + 0.02 * np.cos(1.3 * t) - 0.02], -1)
    v = np.stack([0.03 * 2.1 * np.cos(2.1 * t), -0.02 * 1.3 * np.sin(1.3 * t)], -1)
    a = np.stack([-0.03 * 2.1**2 * np.sin(2.1 * t), -0.02 * 1.3**2 * np.cos(1.3 * t)], -1)
    q = np.stack(inverse_kinematics(xy[:, 0], xy[:, 1]), -1)
    qd_num = (q[2:] - q[:-2]) / (2 * h)
    qdd_num = (q[2:] - 2 * q[1:-1] + q[:-2]) / h**2
    qd = joint_velocity(q, v)
    qdd = joint_acceleration(q, qd, a)
    np.testing.assert_allclose(qd[1:-1], qd_num, atol=1e-6)
    np.testing.assert_allclose(qdd[1:-1], qdd_num, atol=1e-4)
    # one-pass helper agrees, and the forward acceleration map inverts it
    q2, qd2, qdd2 = joint_references(xy, v, a)
    np.testing.assert_allclose(q2, q, atol=1e-15)
    np.testing.assert_allclose(qd2, qd, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(qdd2, qdd, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(cartesian_acceleration(q, qd, qdd), a, atol=1e-12)


def test_singular_configuration_refused():
    # lambda_A = 180 deg: arm A stretched, E at distance 2 L_b from A on the working branch
    theta = np.array([[0.3, 0.0]])
    with pytest.raises(ValueError, match="singular"):
        x, y = 2 * L * math.cos(0.7), 2 * L * math.sin(0.7)
        joint_references(np.array([[x, y]]), np.array([[0.01, 0.0]]), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="shape"):
        joint_velocity(theta[0, 0], np.zeros(2))
