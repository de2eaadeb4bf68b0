"""The ik node's pure maths (report section 3, the linkage; no ROS import).

The checked inverse kinematics of one point and the joint rows of reference/preview.

Positions in m, angles in rad, times in s (``preview_times_ns`` in ns).
:mod:`pantograph_kinematics.ik_node` is the wiring around it.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .kinematics import inverse_kinematics_nan


@functools.lru_cache(maxsize=8)
def preview_times_ns(n: int, period: float) -> tuple[int, ...]:
    """``time_from_start`` of reference/preview's ``n`` points [ns]: (i + 1) periods [s], i < n."""
    return tuple(round(period * (i + 1) * 1e9) for i in range(n))


def solve_xy(workspace, linkage, x: float,
             y: float) -> tuple[tuple[float, float] | None, str, str]:
    """Return ((theta_a, theta_b) in rad as floats, constraint, message); None when refused.

    The point (x, y) m is refused when ``workspace`` refuses it (the first violated constraint)
    or when the ``linkage`` cannot reach it.
    """
    violations = workspace.check_point(x, y)
    if violations:
        first = violations[0]
        return None, first.constraint, "; ".join(v.message for v in violations)
    ta, tb = inverse_kinematics_nan(x, y, linkage)
    ta, tb = float(ta), float(tb)
    if not (math.isfinite(ta) and math.isfinite(tb)):
        return None, "unreachable", f"({x}, {y}) m is out of reach"
    return (ta, tb), "", ""


def preview_rows(t: float, times, n: int, period: float, q, x: float, y: float, path_t, path_xy,
                 timed_path, linkage) -> list:
    """Return the ``n`` joint rows [rad] of a preview at ``times`` [s] from the reference at ``t``.

    The path's (``path_t`` [s], ``path_xy`` [m], sampled by interpolation and solved) while the
    reference (x, y) m stamped ``t`` is on it (``timed_path.follows``), else the reference ``q``
    held.
    """
    future = None
    if (path_t is not None and len(path_t) > 1
            and path_t[0] <= t <= path_t[-1] + period * n
            and timed_path is not None and timed_path.follows(t, x, y)):
        xs = np.interp(times, path_t, path_xy[:, 0])
        ys = np.interp(times, path_t, path_xy[:, 1])
        ta, tb = inverse_kinematics_nan(xs, ys, linkage)
        future = np.column_stack([ta, tb])
        if not np.all(np.isfinite(future)):
            future = None
    return [[q[0], q[1]]] * n if future is None else future.tolist()
