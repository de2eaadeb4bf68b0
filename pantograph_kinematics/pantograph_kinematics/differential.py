"""Differential kinematics of the pantograph.

Jacobian, velocity and acceleration maps, and the joint references (q, qd, qdd) of a Cartesian
motion (report section 2; SI units).

The maps come from differentiating the loop-closure constraints ``|E - C|^2 = L_b^2`` and
``|E - D|^2 = L_b^2`` (closed form, see :func:`jacobian`), which is cheaper and better
conditioned than differentiating the report's eq. 2-6 symbolically. Frame, names and the
invalid-input policy are those of :mod:`pantograph_kinematics.kinematics`.
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

from .kinematics import (
    DEFAULT_LINKAGE,
    ArrayLike,
    Linkage,
    _check_linkage,
    _first_index,
    forward_kinematics,
    inverse_kinematics,
)


def _split_pair(value: object, name: str) -> Tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2), got {arr.shape}")
    return arr[..., 0], arr[..., 1]


def _loop_terms(
    theta_a: np.ndarray, theta_b: np.ndarray, ex: np.ndarray, ey: np.ndarray, L: float
):
    """Vectors of the loop-closure constraints for given angles and end-effector position.

    u = E - C, w = E - D; n_a = C x u (= u . rot90(C - A)), n_b = (D - B) x w, so that the
    constraints give  [u; w] E_dot = diag(n_a, n_b) q_dot.
    """
    ca = np.cos(theta_a)
    sa = np.sin(theta_a)
    cb = np.cos(theta_b)
    sb = np.sin(theta_b)
    cx, cy = L * ca, L * sa            # C - A
    dbx, dby = -L * sb, L * cb         # D - B
    ux, uy = ex - cx, ey - cy
    wx, wy = ex - (2.0 * L + dbx), ey - dby
    n_a = cx * uy - cy * ux
    n_b = dbx * wy - dby * wx
    return cx, cy, dbx, dby, ux, uy, wx, wy, n_a, n_b


def _raise_singular(mask: np.ndarray, what: str) -> None:
    i = _first_index(mask) if mask.ndim else ()
    raise ValueError(
        f"{what}: singular or invalid configuration at {int(np.sum(mask))} entries (first at "
        f"index {i})"
    )


def jacobian(
    theta_a: ArrayLike, theta_b: ArrayLike, linkage: Linkage = DEFAULT_LINKAGE
) -> np.ndarray:
    """Analytic Jacobian d(x, y)/d(theta_a, theta_b) in m/rad, shape (..., 2, 2).

    From the loop-closure constraints u.(E_dot - C_dot) = 0, w.(E_dot - D_dot) = 0 with
    u = E - C, w = E - D, C_dot = theta_a_dot rot90(C - A), D_dot = theta_b_dot rot90(D - B):
    ``J = [u^T; w^T]^-1 diag(n_a, n_b)``. It is singular when C, E, D are collinear
    (alpha = 0, or C = D) and rank-deficient when lambda_A or lambda_B is 0 or 180 deg
    (report section 3). Raises ValueError where the forward kinematics is undefined.
    """
    L = _check_linkage(linkage)
    ta, tb = np.broadcast_arrays(
        np.asarray(theta_a, dtype=float), np.asarray(theta_b, dtype=float)
    )
    ex, ey = forward_kinematics(ta, tb, linkage)
    _, _, _, _, ux, uy, wx, wy, n_a, n_b = _loop_terms(ta, tb, ex, ey, L)
    det = ux * wy - uy * wx
    with np.errstate(divide="ignore", invalid="ignore"):
        ka = n_a / det
        kb = n_b / det
    J = np.empty(ta.shape + (2, 2))
    J[..., 0, 0] = ka * wy
    J[..., 1, 0] = -ka * wx
    J[..., 0, 1] = -kb * uy
    J[..., 1, 1] = kb * ux
    return J


def condition_number(
    theta_a: ArrayLike, theta_b: ArrayLike, linkage: Linkage = DEFAULT_LINKAGE
) -> ArrayLike:
    """2-norm condition number sigma_max / sigma_min of :func:`jacobian` (inf if singular).

    Closed form for 2x2 matrices (vectorised): sigma^2 = (F +- sqrt(F^2 - 4 det^2)) / 2 with
    F the squared Frobenius norm. Returns a float for scalar input.
    """
    J = jacobian(theta_a, theta_b, linkage)
    f = np.sum(J * J, axis=(-2, -1))
    det = np.abs(J[..., 0, 0] * J[..., 1, 1] - J[..., 0, 1] * J[..., 1, 0])
    root = np.sqrt(np.maximum(f * f - 4.0 * det * det, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        s_max2 = 0.5 * (f + root)
        s_min2 = np.where(s_max2 > 0, det * det / s_max2, 0.0)  # product of sigma^2 = det^2
        cond = np.where(s_min2 > 0, np.sqrt(s_max2 / s_min2), np.inf)
    if np.ndim(cond) == 0:
        return float(cond)
    return cond


def cartesian_velocity(
    theta: object, theta_dot: object, linkage: Linkage = DEFAULT_LINKAGE
) -> np.ndarray:
    """End-effector velocity (m/s), shape (..., 2), from angles (rad) and rates (rad/s).

    Each (..., 2).
    """
    ta, tb = _split_pair(theta, "theta")
    J = jacobian(ta, tb, linkage)
    qd = np.asarray(theta_dot, dtype=float)
    return np.einsum("...ij,...j->...i", J, qd)


def _joint_rates(ta, tb, ex, ey, vx, vy, L, what):
    cx, cy, dbx, dby, ux, uy, wx, wy, n_a, n_b = _loop_terms(ta, tb, ex, ey, L)
    with np.errstate(divide="ignore", invalid="ignore"):
        qda = (ux * vx + uy * vy) / n_a
        qdb = (wx * vx + wy * vy) / n_b
    bad = ~(np.isfinite(qda) & np.isfinite(qdb))
    if np.any(bad):
        _raise_singular(np.asarray(bad), what)
    return qda, qdb, (cx, cy, dbx, dby, ux, uy, wx, wy, n_a, n_b)


def _joint_accels(ta, tb, vx, vy, ax, ay, qda, qdb, terms, what):
    cx, cy, dbx, dby, ux, uy, wx, wy, n_a, n_b = terms
    # Differentiating u.(E_dot - C_dot) = 0 again:
    #   u.E_ddot = n_a qdd_a - qd_a^2 u.(C - A) - |E_dot - C_dot|^2   (same for B with D - B)
    c_dot_x, c_dot_y = -qda * cy, qda * cx
    d_dot_x, d_dot_y = -qdb * dby, qdb * dbx
    rel_a = (vx - c_dot_x) ** 2 + (vy - c_dot_y) ** 2
    rel_b = (vx - d_dot_x) ** 2 + (vy - d_dot_y) ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        qdda = (ux * ax + uy * ay + qda * qda * (ux * cx + uy * cy) + rel_a) / n_a
        qddb = (wx * ax + wy * ay + qdb * qdb * (wx * dbx + wy * dby) + rel_b) / n_b
    bad = ~(np.isfinite(qdda) & np.isfinite(qddb))
    if np.any(bad):
        _raise_singular(np.asarray(bad), what)
    return qdda, qddb


def joint_velocity(
    theta: object, xy_velocity: object, linkage: Linkage = DEFAULT_LINKAGE
) -> np.ndarray:
    """Joint rates (rad/s), shape (..., 2).

    That give the end-effector velocity xy_velocity (m/s, (..., 2)) at angles theta (rad, (...,
    2)): ``q_dot = J^-1 x_dot`` in the closed form ``q_dot = [u.x_dot / n_a, w.x_dot / n_b]``.
    Raises ValueError at a singular configuration.
    """
    L = _check_linkage(linkage)
    ta, tb = _split_pair(theta, "theta")
    vx, vy = _split_pair(xy_velocity, "xy_velocity")
    ex, ey = forward_kinematics(ta, tb, linkage)
    qda, qdb, _ = _joint_rates(ta, tb, ex, ey, vx, vy, L, "joint_velocity")
    return np.stack(np.broadcast_arrays(qda, qdb), axis=-1)


def joint_acceleration(
    theta: object, theta_dot: object, xy_acceleration: object, linkage: Linkage = DEFAULT_LINKAGE
) -> np.ndarray:
    """Joint accelerations (rad/s^2), shape (..., 2), for the feed-forward.

    ``q_ddot = J^-1 (x_ddot - J_dot q_dot)``, with J_dot q_dot in closed form from the second
    derivative of the loop-closure constraints. theta (rad), theta_dot (rad/s) and xy_acceleration
    (m/s^2) have shape (..., 2).
    """
    L = _check_linkage(linkage)
    ta, tb = _split_pair(theta, "theta")
    qda, qdb = _split_pair(theta_dot, "theta_dot")
    ax, ay = _split_pair(xy_acceleration, "xy_acceleration")
    ex, ey = forward_kinematics(ta, tb, linkage)
    terms = _loop_terms(ta, tb, ex, ey, L)
    v = cartesian_velocity(
        np.stack(np.broadcast_arrays(ta, tb), -1), np.stack(np.broadcast_arrays(qda, qdb), -1),
        linkage,
    )
    qdda, qddb = _joint_accels(
        ta, tb, v[..., 0], v[..., 1], ax, ay, qda, qdb, terms, "joint_acceleration"
    )
    return np.stack(np.broadcast_arrays(qdda, qddb), axis=-1)


def cartesian_acceleration(
    theta: object, theta_dot: object, theta_ddot: object, linkage: Linkage = DEFAULT_LINKAGE
) -> np.ndarray:
    """End-effector acceleration (m/s^2), (..., 2).

    ``x_ddot = J q_ddot + J_dot q_dot`` (the inverse of :func:`joint_acceleration`).
    """
    L = _check_linkage(linkage)
    ta, tb = _split_pair(theta, "theta")
    qda, qdb = _split_pair(theta_dot, "theta_dot")
    qdda, qddb = _split_pair(theta_ddot, "theta_ddot")
    ex, ey = forward_kinematics(ta, tb, linkage)
    cx, cy, dbx, dby, ux, uy, wx, wy, n_a, n_b = _loop_terms(ta, tb, ex, ey, L)
    v = cartesian_velocity(
        np.stack(np.broadcast_arrays(ta, tb), -1), np.stack(np.broadcast_arrays(qda, qdb), -1),
        linkage,
    )
    vx, vy = v[..., 0], v[..., 1]
    rel_a = (vx + qda * cy) ** 2 + (vy - qda * cx) ** 2
    rel_b = (vx + qdb * dby) ** 2 + (vy - qdb * dbx) ** 2
    ra = n_a * qdda - qda * qda * (ux * cx + uy * cy) - rel_a
    rb = n_b * qddb - qdb * qdb * (wx * dbx + wy * dby) - rel_b
    det = ux * wy - uy * wx
    with np.errstate(divide="ignore", invalid="ignore"):
        axx = (wy * ra - uy * rb) / det
        ayy = (-wx * ra + ux * rb) / det
    return np.stack(np.broadcast_arrays(axx, ayy), axis=-1)


def joint_references(
    xy: object, xy_velocity: object, xy_acceleration: object, linkage: Linkage = DEFAULT_LINKAGE
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint position, velocity and acceleration references (rad, rad/s, rad/s^2), each (..., 2).

    From Cartesian ones (m, m/s, m/s^2), each (..., 2), in one pass (IK, then J^-1 and the J_dot
    correction). Raises ValueError for unreachable / singular samples.
    """
    L = _check_linkage(linkage)
    ex, ey = _split_pair(xy, "xy")
    vx, vy = _split_pair(xy_velocity, "xy_velocity")
    ax, ay = _split_pair(xy_acceleration, "xy_acceleration")
    ta, tb = inverse_kinematics(ex, ey, linkage)
    ta = np.asarray(ta, dtype=float)
    tb = np.asarray(tb, dtype=float)
    qda, qdb, terms = _joint_rates(ta, tb, ex, ey, vx, vy, L, "joint_references")
    qdda, qddb = _joint_accels(ta, tb, vx, vy, ax, ay, qda, qdb, terms, "joint_references")
    stack = lambda a, b: np.stack(np.broadcast_arrays(a, b), axis=-1)  # noqa: E731
    return stack(ta, tb), stack(qda, qdb), stack(qdda, qddb)


__all__ = [
    "jacobian",
    "condition_number",
    "cartesian_velocity",
    "cartesian_acceleration",
    "joint_velocity",
    "joint_acceleration",
    "joint_references",
]
