"""From a path request (pantograph_msgs/PathSpec, as plain values) to a validated Trajectory.

No ROS import: the trajectory_generator node copies the message fields into :class:`PathRequest`
and calls :func:`build_trajectory`, which refuses a bad request with a ValueError whose message
names the problem (unknown shape, missing waypoints, a violated workspace constraint and where).
Units: m, m/s, m/s^2, rad/s, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import paths
from .paths import PathLimits, Trajectory
from .workspace import Workspace

SHAPES = ("point", "polyline", "square", "circle", "lissajous", "path")
#: Most samples a trajectory may have (1e6: 5000 s at the default 5 ms, ~16 MB of poses); a longer
#: request is refused before anything is sampled instead of exhausting the memory.
MAX_SAMPLES = 1_000_000
#: Plausibility bounds of the request fields, in bar lengths L_b or SI units: anything beyond is
#: far outside the workspace (which the workspace check would say less clearly) or the motors'
#: reach (the node parameters max_velocity and max_acceleration have the same ranges).
MAX_COORDINATE_BARS = 4.0  # |x|, |y| of waypoints and centre [L_b]
MAX_SIZE_BARS = 2.0  # size [L_b]
MAX_VELOCITY = 2.0  # [m/s]
MAX_ACCELERATION = 50.0  # [m/s^2]


@dataclass
class PathRequest:
    """The fields of a PathSpec; zeros mean "the default" as documented in PathSpec.msg."""

    shape: str
    waypoints: Sequence[Sequence[float]] = ()
    center: Sequence[float] = (0.0, 0.0)
    size: float = 0.0
    angular_rate: float = 0.0
    revolutions: float = 0.0
    max_velocity: float = 0.0
    max_acceleration: float = 0.0
    stop_at_corners: bool = False
    path_times: Sequence[float] = ()
    path_xy: Sequence[Sequence[float]] = ()
    extra: dict = field(default_factory=dict)


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(float(v)):
            raise ValueError(f"{name} must be finite, got {v!r}")


def _at_most(name: str, value: float, bound: float, unit: str) -> None:
    if value > bound:
        raise ValueError(f"{name} must be at most {bound:g} {unit}, got {value:g}")


def _within(name: str, xy: Sequence[float], bound: float) -> None:
    if any(abs(float(v)) > bound for v in xy):
        raise ValueError(
            f"{name} ({xy[0]:g}, {xy[1]:g}) m is far outside the workspace (|x|, |y| <= "
            f"{bound:.3f} m)"
        )


def _check_duration(
    request: PathRequest, start: np.ndarray, limits: PathLimits, sample_period: float
) -> None:
    """Refuse, before sampling.

    A request whose trajectory would have more than MAX_SAMPLES samples (a lower bound of its
    duration: the path length at the speed limit, or the time its revolutions or stamps take),
    naming the field that makes it so long.
    """
    shape = request.shape
    if shape in ("circle", "lissajous"):
        rate = request.angular_rate or 1.25
        if rate > 1e6:
            raise ValueError(f"angular_rate must be at most 1e6 rad/s, got {rate:g}")
        duration = 2.0 * math.pi * (request.revolutions or 1.0) / rate
        field_name = "revolutions / angular_rate"
    elif shape == "path":
        times = [float(t) for t in request.path_times]
        duration = (max(times) - min(times)) if times else 0.0
        field_name = "the pose stamps (their span)"
    else:
        points = [start] + [np.asarray(w, dtype=float) for w in request.waypoints]
        length = sum(float(np.hypot(*(b - a))) for a, b in zip(points, points[1:]))
        if shape == "square":
            length += 4.0 * (request.size or 0.025)
        duration = length / limits.max_velocity
        field_name = "max_velocity (the path length at that speed)"
    if duration / sample_period > MAX_SAMPLES:
        raise ValueError(f"path too long: {duration:.3g} s would take more than {MAX_SAMPLES} "
                         f"samples of {sample_period:g} s; check {field_name}")


def build_trajectory(
    request: PathRequest,
    start: Sequence[float],
    workspace: Workspace,
    default_limits: PathLimits,
    sample_period: float = 0.01,
) -> Trajectory:
    """Return the trajectory of ``request``.

    Starting from ``start`` (m) where the shape needs a start.

    Shapes that do not begin at ``start`` (square, circle, Lissajous, a user path) are preceded
    by a point-to-point approach from ``start`` to their first point, so the reference never
    jumps. Raises ValueError naming what is wrong; nothing is built then.
    """
    shape = request.shape
    if shape not in SHAPES:
        raise ValueError(f"unknown shape {shape!r}; valid: {', '.join(SHAPES)}")
    _finite("size", request.size)
    _finite("angular_rate", request.angular_rate)
    _finite("revolutions", request.revolutions)
    _finite("max_velocity/max_acceleration", request.max_velocity, request.max_acceleration)
    _finite("center", *request.center)
    _finite("start", *start)
    for name, value in (
        ("size", request.size), ("angular_rate", request.angular_rate),
        ("revolutions", request.revolutions), ("max_velocity", request.max_velocity),
        ("max_acceleration", request.max_acceleration),
    ):
        if value < 0:
            raise ValueError(f"{name} must be >= 0 (0 = default), got {value}")
    bar = workspace.linkage.bar_length
    _at_most("size", request.size, MAX_SIZE_BARS * bar, "m (2 bar lengths)")
    _at_most("max_velocity", request.max_velocity, MAX_VELOCITY, "m/s")
    _at_most("max_acceleration", request.max_acceleration, MAX_ACCELERATION, "m/s^2")
    _within("center", request.center, MAX_COORDINATE_BARS * bar)
    for waypoint in request.waypoints:
        _finite("waypoint", *waypoint)
        _within("waypoint", waypoint, MAX_COORDINATE_BARS * bar)
    limits = PathLimits(
        max_velocity=request.max_velocity or default_limits.max_velocity,
        max_acceleration=request.max_acceleration or default_limits.max_acceleration,
        max_jerk=default_limits.max_jerk,
    )
    common = dict(workspace=workspace, sample_period=sample_period)
    center = None if not any(request.center) else tuple(float(c) for c in request.center)
    start_xy = np.asarray(start, dtype=float)
    _check_duration(request, start_xy, limits, sample_period)

    if shape == "point":
        if len(request.waypoints) != 1:
            raise ValueError(
                f"shape 'point' needs exactly one waypoint, got {len(request.waypoints)}"
            )
        return paths.point_to_point(start_xy, request.waypoints[0], limits, **common)
    if shape == "polyline":
        if len(request.waypoints) < 1:
            raise ValueError("shape 'polyline' needs at least one waypoint")
        points = np.vstack([start_xy, np.asarray(request.waypoints, dtype=float)])
        return paths.polyline(points, limits, stop_at_corners=request.stop_at_corners, **common)
    if shape == "square":
        body = paths.square(
            center, request.size or 0.025, limits, stop_at_corners=request.stop_at_corners,
            **common,
        )
    elif shape == "circle":
        body = paths.circle(center, request.size or 0.02, request.angular_rate or 1.25,
                            request.revolutions or 1.0, limits, **common)
    elif shape == "lissajous":
        amplitude = request.size or 0.03
        body = paths.lissajous(
            center, amplitude, amplitude / 2.0, angular_rate=request.angular_rate or 1.25,
            periods=request.revolutions or 1.0, limits=limits, **common,
        )
    else:  # "path"
        if len(request.path_xy) == 0:
            raise ValueError("shape 'path' needs at least one pose in path")
        times = np.asarray(request.path_times, dtype=float)
        xy = np.asarray(request.path_xy, dtype=float)
        if np.all(times == times[0]) and len(times) > 1:
            body = paths.polyline(xy, limits, stop_at_corners=request.stop_at_corners, **common)
        else:
            body = paths.from_timed_points(
                times, xy, limits, stop_at_corners=request.stop_at_corners, **common
            )
    return paths.with_approach(start_xy, body, limits)
