"""Geometric curves of a path and the timed segments built from them.

Curves: line, circular arc, parametric shape; segments: a curve and a time law, or a cubic spline.
Units: m, s.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import Callable, Optional, Tuple

import numpy as np

from .time_law import _Law

# ----------------------------------------------------------------------------------------
# Curves and segments
# ----------------------------------------------------------------------------------------

class _Line:
    def __init__(self, p0: np.ndarray, p1: np.ndarray) -> None:
        self.p0 = np.asarray(p0, dtype=float)
        delta = np.asarray(p1, dtype=float) - self.p0
        self.length = float(np.hypot(delta[0], delta[1]))
        self.u = delta / self.length if self.length > 0 else np.zeros(2)
        self._p0x, self._p0y = self.p0.tolist()
        self._ux, self._uy = self.u.tolist()

    def eval(self, s: np.ndarray):
        s = s[:, None]
        return (
            self.p0 + s * self.u, np.broadcast_to(self.u, s.shape[:1] + (2,)),
            np.zeros(s.shape[:1] + (2,)),
        )

    def point(self, s: float) -> Tuple[float, float]:
        """Position (m) at arc length s (m), in Python floats."""
        return self._p0x + s * self._ux, self._p0y + s * self._uy


class _Arc:
    """Circular arc parametrised by arc length s: angle phi0 + sign s / radius."""

    def __init__(
        self, center: np.ndarray, radius: float, phi0: float, sign: float, sweep: float
    ) -> None:
        self.center = np.asarray(center, dtype=float)
        self.radius = float(radius)
        self.phi0 = float(phi0)
        self.sign = float(sign)
        self.length = self.radius * abs(sweep)
        self._cx, self._cy = self.center.tolist()

    def point(self, s: float) -> Tuple[float, float]:
        """Position (m) at arc length s (m), in Python floats."""
        phi = self.phi0 + self.sign * s / self.radius
        return self._cx + self.radius * math.cos(phi), self._cy + self.radius * math.sin(phi)

    def eval(self, s: np.ndarray):
        phi = self.phi0 + self.sign * s / self.radius
        c, sn = np.cos(phi), np.sin(phi)
        pos = self.center + self.radius * np.stack([c, sn], axis=-1)
        d1 = self.sign * np.stack([-sn, c], axis=-1)
        d2 = -np.stack([c, sn], axis=-1) / self.radius
        return pos, d1, d2


class _Parametric:
    """Curve f(phi) with analytic first and second derivatives (phi is the law's s).

    ``point`` (optional): f at one float phi as a pair of Python floats (the same formula in the
    math module), for :meth:`Trajectory.position_xy`; without it, f is called on a 1-element array.
    """

    def __init__(self, f: Callable, f1: Callable, f2: Callable,
                 point: Optional[Callable[[float], Tuple[float, float]]] = None) -> None:
        self.f, self.f1, self.f2 = f, f1, f2
        self._point = point

    def eval(self, s: np.ndarray):
        return self.f(s), self.f1(s), self.f2(s)

    def point(self, s: float) -> Tuple[float, float]:
        if self._point is not None:
            return self._point(s)
        x, y = self.f(np.array([s]))[0].tolist()
        return x, y


class _CurveSegment:
    def __init__(self, curve, law: _Law) -> None:
        self.curve = curve
        self.law = law
        self.duration = law.duration

    def position_at(self, tau: float) -> Tuple[float, float]:
        """Position (m) at time tau (s) into the segment, in Python floats."""
        return self.curve.point(self.law.position_at(tau))

    def eval(self, tau: np.ndarray):
        s, sd, sdd = self.law(tau)
        pos, d1, d2 = self.curve.eval(s)
        sd = sd[:, None]
        vel = d1 * sd
        acc = d2 * sd * sd + d1 * sdd[:, None]
        return pos, vel, acc


class _SplineSegment:
    def __init__(self, spline, duration: float) -> None:
        self.spline = spline
        self.duration = float(duration)
        # the piecewise cubic's breakpoints and coefficients (scipy PPoly layout: c[k, i, axis]
        # multiplies (tau - x[i])^(3 - k)) as Python floats, for position_at
        self._x = spline.x.tolist()
        c = spline.c
        self._cx = [tuple(col) for col in c[:, :, 0].T.tolist()]
        self._cy = [tuple(col) for col in c[:, :, 1].T.tolist()]

    def position_at(self, tau: float) -> Tuple[float, float]:
        """Position (m) at time tau (s), in Python floats.

        Horner on the spline's piece (scipy sums the powers instead, so the two agree to rounding).
        """
        tau = min(max(tau, 0.0), self.duration)
        x = self._x
        i = min(max(bisect_right(x, tau) - 1, 0), len(self._cx) - 1)
        dt = tau - x[i]
        a0, a1, a2, a3 = self._cx[i]
        b0, b1, b2, b3 = self._cy[i]
        return ((a0 * dt + a1) * dt + a2) * dt + a3, ((b0 * dt + b1) * dt + b2) * dt + b3

    def eval(self, tau: np.ndarray):
        tau = np.clip(tau, 0.0, self.duration)
        return self.spline(tau), self.spline(tau, 1), self.spline(tau, 2)
