"""The report's shapes with a smooth time law: circle (report 6.7) and Lissajous figure eight.

Each angle ramps up from rest and down to rest within the shape, timed by the path limits; the
curve is evaluated analytically (numpy) and per point with the math module. Units: m, m/s, rad, s.
"""

from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np

from ..workspace import Workspace
from .curves import _CurveSegment, _Parametric
from .time_law import PathLimits, _Law, _law_rest_to_rest, _positive
from .trajectory import Trajectory, _build, _point, _setup, default_center


def _shape_law(total: float, rate: float, accel: float, k1: float, limits: PathLimits) -> _Law:
    jmax = None if limits.max_jerk is None else limits.max_jerk / k1
    return _law_rest_to_rest(total, rate, accel, jmax)


def _check_rate(what: str, speed: Tuple[str, float], acceleration: Tuple[str, float],
                limits: PathLimits) -> None:
    """Raise ValueError if a shape's rate needs more speed (m/s) or acceleration (m/s^2).

    ``speed`` and ``acceleration`` are (words for the message, value); the speed may exceed
    ``max_velocity`` by a relative 1e-12, the acceleration must stay below ``max_acceleration``.
    """
    vmax, amax = limits.max_velocity, limits.max_acceleration
    if speed[1] > vmax * (1 + 1e-12):
        raise ValueError(f"{what} needs {speed[0]} {speed[1]:.6g} m/s > "
                         f"max_velocity {vmax:.6g} m/s")
    if acceleration[1] >= amax:
        raise ValueError(f"{what} needs {acceleration[0]} {acceleration[1]:.6g} m/s^2 >= "
                         f"max_acceleration {amax:.6g} m/s^2")


def circle(
    center: Optional[object] = None,
    radius: float = 0.02,
    angular_rate: Optional[float] = 1.25,
    revolutions: float = 1.0,
    limits: Optional[PathLimits] = None,
    *,
    start_angle: float = 0.0,
    clockwise: bool = False,
    workspace: Optional[Workspace] = None,
    sample_period: float = 0.01,
) -> Trajectory:
    """Circle of ``radius`` (m; 2 cm default, experiments.md) around ``center`` (m).

    Run at ``angular_rate`` rad/s (report 6.7: 1.25 rad/s) for ``revolutions`` turns, starting at
    angle ``start_angle`` (rad). The angle ramps up from rest and down to rest within the
    revolutions, with the largest angular acceleration the limits allow: ``r phi_dd <= sqrt(a_max^2
    - (r w^2)^2)``. ``angular_rate=None``: as fast as the limits allow (half the acceleration
    budget for the centripetal part). Raises ValueError if the rate needs more than
    ``max_velocity`` (r w) or ``max_acceleration`` (r w^2).
    """
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    c = _point(default_center(workspace.linkage) if center is None else center, "center")
    r = _positive(radius, "radius")
    turns = _positive(revolutions, "revolutions")
    if not (isinstance(start_angle, (int, float)) and math.isfinite(start_angle)):
        raise ValueError(f"start_angle must be a finite angle in rad, got {start_angle!r}")
    vmax, amax = limits.max_velocity, limits.max_acceleration
    if angular_rate is None:
        w = min(vmax / r, math.sqrt(0.5 * amax / r))
    else:
        w = _positive(angular_rate, "angular_rate")
    _check_rate(f"circle: angular_rate {w:.6g} rad/s at radius {r:.6g} m", ("speed", r * w),
                ("centripetal acceleration", r * w * w), limits)
    accel = math.sqrt(amax * amax - (r * w * w) ** 2) / r
    sgn = -1.0 if clockwise else 1.0
    phi0 = float(start_angle)

    def f(s):
        ph = phi0 + sgn * s
        return c + r * np.stack([np.cos(ph), np.sin(ph)], axis=-1)

    def f1(s):
        ph = phi0 + sgn * s
        return sgn * r * np.stack([-np.sin(ph), np.cos(ph)], axis=-1)

    def f2(s):
        ph = phi0 + sgn * s
        return -r * np.stack([np.cos(ph), np.sin(ph)], axis=-1)

    cx, cy = c.tolist()

    def point(s: float) -> Tuple[float, float]:
        ph = phi0 + sgn * s
        return cx + r * math.cos(ph), cy + r * math.sin(ph)

    law = _shape_law(2.0 * math.pi * turns, w, accel, r, limits)
    start = c + r * np.array([math.cos(phi0), math.sin(phi0)])
    return _build(
        [_CurveSegment(_Parametric(f, f1, f2, point), law)], start, "circle", limits, workspace,
        sample_period,
    )


def lissajous(
    center: Optional[object] = None,
    amplitude_x: float = 0.03,
    amplitude_y: float = 0.015,
    frequency_ratio: Tuple[int, int] = (1, 2),
    phase: float = 0.0,
    angular_rate: Optional[float] = 1.25,
    periods: float = 1.0,
    limits: Optional[PathLimits] = None,
    *,
    workspace: Optional[Workspace] = None,
    sample_period: float = 0.01,
) -> Trajectory:
    """Lissajous curve ``x = c_x + A_x sin(a phi + phase)``.

    ``y = c_y + A_y sin(b phi)`` with ``(a, b) = frequency_ratio`` (positive integers; (1, 2) is
    the figure eight, like report Figure 53), phi from 0 to ``2 pi periods``. phi runs at
    ``angular_rate`` rad/s, ramped from and to rest. Bounds used: |f'| <= K1 = hypot(a A_x, b A_y),
    |f''| <= K2 = hypot(a^2 A_x, b^2 A_y); K1 w <= v_max and K2 w^2 < a_max are required, and the
    ramp uses phi_dd = (a_max - K2 w^2) / K1. ``angular_rate=None``: as fast as allowed.
    """
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    c = _point(default_center(workspace.linkage) if center is None else center, "center")
    ax_ = _positive(amplitude_x, "amplitude_x")
    ay_ = _positive(amplitude_y, "amplitude_y")
    try:
        fa, fb = frequency_ratio
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"frequency_ratio must be a pair of positive integers, got {frequency_ratio!r}"
        ) from exc
    for name, val in (("a", fa), ("b", fb)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
            raise ValueError(f"frequency_ratio {name} must be a positive integer, got {val!r}")
    if not (isinstance(phase, (int, float)) and math.isfinite(phase)):
        raise ValueError(f"phase must be a finite angle in rad, got {phase!r}")
    n_periods = _positive(periods, "periods")
    fa, fb, ph = float(fa), float(fb), float(phase)
    k1 = math.hypot(fa * ax_, fb * ay_)
    k2 = math.hypot(fa * fa * ax_, fb * fb * ay_)
    vmax, amax = limits.max_velocity, limits.max_acceleration
    w = (
        min(vmax / k1, math.sqrt(0.5 * amax / k2))
        if angular_rate is None
        else _positive(angular_rate, "angular_rate")
    )
    _check_rate(f"lissajous: angular_rate {w:.6g} rad/s", ("speed up to", k1 * w),
                ("acceleration up to", k2 * w * w), limits)
    accel = (amax - k2 * w * w) / k1

    def f(s):
        return c + np.stack([ax_ * np.sin(fa * s + ph), ay_ * np.sin(fb * s)], axis=-1)

    def f1(s):
        return np.stack([ax_ * fa * np.cos(fa * s + ph), ay_ * fb * np.cos(fb * s)], axis=-1)

    def f2(s):
        return np.stack(
            [-ax_ * fa * fa * np.sin(fa * s + ph), -ay_ * fb * fb * np.sin(fb * s)], axis=-1
        )

    cx, cy = c.tolist()

    def point(s: float) -> Tuple[float, float]:
        return cx + ax_ * math.sin(fa * s + ph), cy + ay_ * math.sin(fb * s)

    law = _shape_law(2.0 * math.pi * n_periods, w, accel, k1, limits)
    start = c + np.array([ax_ * math.sin(ph), 0.0])
    return _build(
        [_CurveSegment(_Parametric(f, f1, f2, point), law)], start, "lissajous", limits, workspace,
        sample_period,
    )
