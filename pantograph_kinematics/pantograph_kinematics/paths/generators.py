"""Trajectory generators.

Hold, point-to-point, polyline, the report's square (5.5), timed points, concatenation and
approach moves (the circle and the Lissajous figure are in :mod:`.shapes`). Units: m, m/s, rad, s.
"""

from __future__ import annotations

import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from ..workspace import Workspace
from .curves import _Arc, _CurveSegment, _Line, _SplineSegment
from .time_law import (
    PathLimits,
    _law_cruise,
    _law_rest_to_rest,
    _law_trapezoid,
    _positive,
)
from .trajectory import (
    _LEN_EPS,
    Trajectory,
    _build,
    _dedupe,
    _point,
    _points,
    _setup,
    default_center,
)

# ----------------------------------------------------------------------------------------
# Generators
# ----------------------------------------------------------------------------------------

def hold(
    point: object, *, limits: Optional[PathLimits] = None, workspace: Optional[Workspace] = None,
    sample_period: float = 0.01,
) -> Trajectory:
    """Return a zero-duration trajectory that stays at ``point`` (m), validated."""
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    p = _point(point, "point")
    return _build([], p, "hold", limits, workspace, sample_period)


def point_to_point(
    start: object,
    goal: object,
    limits: Optional[PathLimits] = None,
    *,
    workspace: Optional[Workspace] = None,
    sample_period: float = 0.01,
) -> Trajectory:
    """Straight line from ``start`` to ``goal`` (m), rest to rest.

    Time-optimal for the limits (trapezoidal speed, or jerk-limited via ruckig when
    ``limits.max_jerk`` is set).
    """
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    a = _point(start, "start")
    b = _point(goal, "goal")
    line = _Line(a, b)
    segs = []
    if line.length > _LEN_EPS:
        law = _law_rest_to_rest(
            line.length, limits.max_velocity, limits.max_acceleration, limits.max_jerk
        )
        segs.append(_CurveSegment(line, law))
    return _build(segs, a, "point_to_point", limits, workspace, sample_period)


def _stop_segments(points: np.ndarray, limits: PathLimits) -> List:
    segs = []
    for i in range(points.shape[0] - 1):
        line = _Line(points[i], points[i + 1])
        law = _law_rest_to_rest(
            line.length, limits.max_velocity, limits.max_acceleration, limits.max_jerk
        )
        segs.append(_CurveSegment(line, law))
    return segs


def _blended_segments(points: np.ndarray, limits: PathLimits, blend_radius: float) -> List:
    """Lines joined by tangent circular arcs of radius <= blend_radius at the corners.

    Each arc's tangent points stay within half of each adjacent segment (the radius shrinks
    if needed); a full reversal (cusp) is a stop. Speeds: arcs are run at constant speed
    <= min(v_max, sqrt(a_max R)) (centripetal bound), lines with trapezoids between their
    end speeds; the end speeds come from the usual forward/backward pass.
    """
    vmax, amax = limits.max_velocity, limits.max_acceleration
    # drop interior points where the direction does not change
    pts = [points[0]]
    for i in range(1, points.shape[0] - 1):
        d0 = points[i] - pts[-1]
        d1 = points[i + 1] - points[i]
        cross = d0[0] * d1[1] - d0[1] * d1[0]
        dot = d0 @ d1
        if abs(math.atan2(cross, dot)) > 1e-9:
            pts.append(points[i])
    pts.append(points[-1])
    pts = np.array(pts)
    n = pts.shape[0]
    seg_vec = np.diff(pts, axis=0)
    seg_len = np.hypot(seg_vec[:, 0], seg_vec[:, 1])
    dirs = seg_vec / seg_len[:, None]
    # corner geometry
    corners = []  # per interior point: None (stop) or (t_d, arc)
    for i in range(1, n - 1):
        d0, d1 = dirs[i - 1], dirs[i]
        gamma = math.atan2(d0[0] * d1[1] - d0[1] * d1[0], float(d0 @ d1))
        half = 0.5 * abs(gamma)
        if blend_radius <= 0.0 or math.pi - abs(gamma) < 1e-6:
            corners.append(None)
            continue
        t_max = 0.5 * min(seg_len[i - 1], seg_len[i])
        radius = min(blend_radius, t_max / math.tan(half))
        t_d = radius * math.tan(half)
        sign = 1.0 if gamma > 0 else -1.0
        t_in = pts[i] - d0 * t_d
        normal = sign * np.array([-d0[1], d0[0]])
        center = t_in + radius * normal
        phi0 = math.atan2(t_in[1] - center[1], t_in[0] - center[0])
        corners.append((t_d, _Arc(center, radius, phi0, sign, abs(gamma))))
    # elements: (curve, kind, cap) ; node caps between them
    elements: List[Tuple[object, str, float]] = []
    node_caps: List[float] = [0.0]
    cursor = pts[0]
    for i in range(1, n):
        corner = corners[i - 1] if i < n - 1 else None
        end = pts[i] if corner is None else pts[i] - dirs[i - 1] * corner[0]
        line = _Line(cursor, end)
        if line.length > _LEN_EPS:
            elements.append((line, "line", vmax))
            node_caps.append(vmax)
        if i == n - 1:
            node_caps[-1] = 0.0
            break
        if corner is None:  # stop at this corner
            node_caps[-1] = 0.0
            cursor = pts[i]
        else:
            arc = corner[1]
            cap = min(vmax, math.sqrt(amax * arc.radius))
            node_caps[-1] = min(node_caps[-1], cap)
            elements.append((arc, "arc", cap))
            node_caps.append(cap)
            cursor = pts[i] + dirs[i] * corner[0]
    # forward / backward pass on node speeds
    v = list(node_caps)
    acc = [amax if kind == "line" else 0.0 for _, kind, _ in elements]
    length = [el[0].length for el in elements]
    v[0] = 0.0
    for k in range(len(elements)):
        v[k + 1] = min(v[k + 1], math.sqrt(v[k] ** 2 + 2.0 * acc[k] * length[k]))
    for k in range(len(elements) - 1, -1, -1):
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2.0 * acc[k] * length[k]))
    segs = []
    for k, (curve, kind, _) in enumerate(elements):
        if kind == "line":
            law = _law_trapezoid(length[k], v[k], v[k + 1], vmax, amax)
        else:
            law = _law_cruise(length[k], min(v[k], v[k + 1]))
        segs.append(_CurveSegment(curve, law))
    return segs


def polyline(
    waypoints: object,
    limits: Optional[PathLimits] = None,
    stop_at_corners: bool = True,
    *,
    blend_radius: float = 0.005,
    workspace: Optional[Workspace] = None,
    sample_period: float = 0.01,
    kind: str = "polyline",
) -> Trajectory:
    """Path through waypoints (N, 2) in m, starting and ending at rest.

    ``stop_at_corners=True``: straight segments, each rest to rest (the path is exactly the
    polyline). ``False``: corners are rounded by tangent arcs of radius ``blend_radius`` (m,
    reduced where segments are short) and passed without stopping, at a speed the centripetal
    acceleration allows; reversals still stop. Consecutive duplicate waypoints are ignored.
    """
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    pts = _dedupe(_points(waypoints, "waypoints"))
    if not isinstance(stop_at_corners, (bool, np.bool_)):
        raise ValueError(f"stop_at_corners must be a bool, got {stop_at_corners!r}")
    if (isinstance(blend_radius, bool) or not isinstance(blend_radius, (int, float))
            or not math.isfinite(blend_radius) or blend_radius < 0):
        raise ValueError(f"blend_radius must be a finite length >= 0 m, got {blend_radius!r}")
    if pts.shape[0] == 1:
        segs: List = []
    elif stop_at_corners:
        segs = _stop_segments(pts, limits)
    else:
        segs = _blended_segments(pts, limits, float(blend_radius))
    return _build(segs, pts[0], kind, limits, workspace, sample_period)


def square(
    center: Optional[object] = None,
    side: float = 0.025,
    limits: Optional[PathLimits] = None,
    *,
    stop_at_corners: bool = True,
    blend_radius: float = 0.005,
    laps: int = 1,
    workspace: Optional[Workspace] = None,
    sample_period: float = 0.01,
) -> Trajectory:
    """Return an axis-aligned square of side ``side`` around ``center``.

    ``side`` in m (report 5.5 uses 2.5 cm); ``center`` in m (default :func:`default_center`); run
    counter-clockwise ``laps`` times. It starts and ends at the middle of the bottom side, so with
    ``stop_at_corners=False`` every corner is rounded (radius ``blend_radius``) and passed without
    stopping.
    """
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    c = _point(default_center(workspace.linkage) if center is None else center, "center")
    h = 0.5 * _positive(side, "side")
    if isinstance(laps, bool) or not isinstance(laps, (int, np.integer)) or laps < 1:
        raise ValueError(f"laps must be an integer >= 1, got {laps!r}")
    lap = [(0.0, -h), (h, -h), (h, h), (-h, h), (-h, -h)]
    pts = [c + np.array((0.0, -h))]
    for _ in range(int(laps)):
        pts += [c + np.array(p) for p in lap[1:]] + [c + np.array((0.0, -h))]
    return polyline(np.array(pts), limits, stop_at_corners, blend_radius=blend_radius,
                    workspace=workspace, sample_period=sample_period, kind="square")


def from_timed_points(
    times: object,
    xy: object,
    limits: Optional[PathLimits] = None,
    *,
    stop_at_corners: bool = False,
    blend_radius: float = 0.005,
    workspace: Optional[Workspace] = None,
    sample_period: float = 0.01,
) -> Trajectory:
    """Trajectory through user-given poses.

    E.g. a nav_msgs/Path (``times`` = the pose header stamps in s, (N,); ``xy`` = positions in m,
    (N, 2)).

    * N >= 1; all values finite; stamps strictly increasing (no duplicates), measured from
      the first stamp (an absolute ROS time is fine).
    * If all stamps are zero the path is untimed: it is timed by the limits as a
      :func:`polyline` (``stop_at_corners``, ``blend_radius``).
    * Otherwise the positions are interpolated by a C2 cubic spline through the poses at
      their stamps with zero velocity at both ends (``scipy.interpolate.CubicSpline``,
      clamped), and refused (ValueError naming ``max_velocity`` / ``max_acceleration``, the
      time and the poses) if that timing breaks the limits. The spline may bulge between
      poses; the workspace check covers it.
    """
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    try:
        t = np.asarray(times, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError("times must be a sequence of stamps in s") from exc
    pts = _points(xy, "xy")
    if t.shape[0] != pts.shape[0]:
        raise ValueError(f"times has {t.shape[0]} stamps for {pts.shape[0]} points")
    bad = ~np.isfinite(t)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"times: stamp {i} is not finite ({t[i]!r})")
    if pts.shape[0] == 1:
        return _build([], pts[0], "path", limits, workspace, sample_period)
    if np.all(t == 0.0):
        return polyline(
            pts, limits, stop_at_corners, blend_radius=blend_radius, workspace=workspace,
            sample_period=sample_period, kind="path",
        )
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        i = int(np.argmax(dt <= 0.0))
        what = "duplicate stamp" if dt[i] == 0.0 else "stamps go backwards"
        raise ValueError(f"times: {what} at poses {i} and {i + 1} (t = {t[i]:.9g} s, "
                         f"{t[i + 1]:.9g} s); stamps must strictly increase (or all be zero "
                         "for an untimed path)")
    from scipy.interpolate import CubicSpline

    rel = t - t[0]
    spline = CubicSpline(rel, pts, axis=0, bc_type="clamped")
    # limits: |a| is linear per piece (max at the knots); |v| is checked on a dense grid
    per_piece = 64
    frac = np.linspace(0.0, 1.0, per_piece + 1)
    dense = (rel[:-1, None] + dt[:, None] * frac[None, :]).reshape(-1)
    speed = np.hypot(*spline(dense, 1).T)
    accel = np.hypot(*spline(dense, 2).T)
    for name, values, bound, unit in (
        ("max_velocity", speed, limits.max_velocity, "m/s"),
        ("max_acceleration", accel, limits.max_acceleration, "m/s^2"),
    ):
        over = values > bound * (1.0 + 1e-9)
        if np.any(over):
            k = int(np.argmax(over))
            seg = min(k // (per_piece + 1), pts.shape[0] - 2)
            raise ValueError(
                f"{name}: the timed path needs {values[k]:.6g} {unit} > {name} {bound:.6g} {unit} "
                f"at t = {dense[k]:.4f} s (between poses {seg} and {seg + 1}); stretch the stamps "
                "or raise the limit"
            )
    return _build(
        [_SplineSegment(spline, float(rel[-1]))], pts[0], "path", limits, workspace, sample_period
    )


def concatenate(trajectories: Sequence[Trajectory], *, tolerance: float = 1e-9) -> Trajectory:
    """Join trajectories end to start (each ends and starts at rest, so the result is continuous).

    Their end and start points must agree within ``tolerance`` m. The result uses the first one's
    limits, workspace and sample period, and is validated again.
    """
    trajs = list(trajectories)
    if not trajs:
        raise ValueError("concatenate needs at least one trajectory")
    for i, tr in enumerate(trajs):
        if not isinstance(tr, Trajectory):
            raise ValueError(f"concatenate: item {i} is a {type(tr).__name__}, not a Trajectory")
    for i in range(len(trajs) - 1):
        gap = float(np.hypot(*(trajs[i + 1].start - trajs[i].end)))
        if gap > tolerance:
            raise ValueError(
                f"concatenate: trajectory {i + 1} starts {gap:.6g} m away from the end of "
                f"trajectory {i}"
            )
    first = trajs[0]
    segs: List = []
    for tr in trajs:
        segs.extend(tr._segments)
    kind = "+".join(tr.kind for tr in trajs)
    return _build(segs, first.start, kind, first.limits, first.workspace, first.sample_period)


def with_approach(
    start: object, trajectory: Trajectory, limits: Optional[PathLimits] = None
) -> Trajectory:
    """Prepend a straight rest-to-rest move from ``start`` to the trajectory's first point.

    ``start`` in m, e.g. the current end-effector position; nothing is added if they coincide.
    """
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a Trajectory, got {type(trajectory).__name__}")
    p = _point(start, "start")
    if float(np.hypot(*(trajectory.start - p))) <= 1e-9:
        return trajectory
    lim = trajectory.limits if limits is None else limits
    approach = point_to_point(p, trajectory.start, lim, workspace=trajectory.workspace,
                              sample_period=trajectory.sample_period)
    return concatenate([approach, trajectory])

