"""Pure helpers of the ik node's streams (no ROS).

Feed-forward from a reference stream, and decimation of a stream by its stamps.

- :class:`JointFeedForward`: joint velocity and acceleration (rad/s, rad/s^2) at the stamp of each
  joint reference, from the last three references of the stream (the ik node's
  ``reference/joints`` feed-forward; the controller adds it to its law, report 6.4-6.7).
- :class:`TimedPath`: the feed-forward at a reference's stamp from the timed path the trajectory
  generator follows (its ``path`` topic: poses stamped with the time each is due), by central
  differences, so it does not lag when the reference stream is slower than the loop.
- :class:`StampDecimator`: passes one message per ``period`` of stamps (the ik node's
  ``end_effector`` at ``end_effector_rate`` and its ``reference/preview`` once per
  ``preview_period``). By the stamps, not a clock, so lockstep runs stay deterministic.

Python floats throughout: these run once per message at up to 1 kHz, where numpy's per-call
dispatch on 2-vectors outweighs the arithmetic.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from typing import Optional, Sequence, Tuple, Union

from .kinematics import DEFAULT_LINKAGE, Linkage, inverse_kinematics_nan

Number = Union[int, float]


def _positive_finite(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


#: Joint acceleration above which a reference stream is taken for a set-point jump [rad/s^2]:
#: ~3x what the SRV02 reaches at 10 V from rest (K / tau * 10 V = 1.53 / 0.044 * 10 ~ 350 rad/s^2,
#: report 4.2); the generator's paths stay far below it (1 m/s^2 at the end effector).
MAX_JOINT_ACCELERATION = 1000.0


class JointFeedForward:
    """Velocity and acceleration feed-forward of a stream of joint references (2 joints).

    With three references t0 < t1 < t2 = t (s), the derivatives at t of the quadratic through
    them (Newton form; exact for a reference that is quadratic in time):
    ``a = (v21 - v10) / ((t2 - t0) / 2)`` and ``v = v21 + a (t2 - t1) / 2``, where ``v21`` and
    ``v10`` are the backward differences. ``v21`` alone is the velocity half a step earlier:
    0.5 ms late for a 1 kHz stream, 2.5 ms for a 200 Hz one. With two references: ``v21`` and no
    acceleration; with one: none.

    A reference more than ``max_step_gap`` s after the previous one, or not after it, starts
    afresh (a new set point). One implying a joint speed above ``max_joint_speed`` rad/s, or an
    acceleration above ``MAX_JOINT_ACCELERATION``, is a set-point jump: no feed-forward, and the
    stream starts afresh from it (a new set point a few ms after another stream ended -- the main
    job's next experiment -- would otherwise give tens of rad/s and thousands of rad/s^2).
    """

    def __init__(self, max_step_gap: float = 0.01, max_joint_speed: float = 20.0) -> None:
        # (t, theta_a, theta_b) of the last references
        self._history: list[Tuple[float, float, float]] = []
        self.configure(max_step_gap, max_joint_speed)

    def configure(self, max_step_gap: float, max_joint_speed: float) -> None:
        """Set both limits (s, rad/s); ValueError naming the bad one, nothing changed then."""
        gap = _positive_finite(max_step_gap, "max_step_gap")
        speed = _positive_finite(max_joint_speed, "max_joint_speed")
        self.max_step_gap, self.max_joint_speed = gap, speed

    def reset(self) -> None:
        """Forget the stream (the next reference is a new set point)."""
        self._history.clear()

    @property
    def continuing(self) -> bool:
        """Whether the last reference continued the stream (not a new set point, gap or jump)."""
        return len(self._history) >= 2

    def update(self, t: float, qa: float, qb: float) -> Tuple[float, float, float, float]:
        """Take the reference (qa, qb) rad stamped t s; (va, vb, aa, ab) at t."""
        history = self._history
        if history and (t - history[-1][0] > self.max_step_gap or t <= history[-1][0]):
            history.clear()
        history.append((t, qa, qb))
        if len(history) > 3:
            del history[0]
        if len(history) < 2:
            return 0.0, 0.0, 0.0, 0.0
        t1, qa1, qb1 = history[-2]
        h1 = t - t1
        va, vb = (qa - qa1) / h1, (qb - qb1) / h1
        if abs(va) > self.max_joint_speed or abs(vb) > self.max_joint_speed:
            history[:] = [(t, qa, qb)]  # a set-point jump: no feed-forward
            return 0.0, 0.0, 0.0, 0.0
        if len(history) < 3:
            return va, vb, 0.0, 0.0
        t0, qa0, qb0 = history[0]
        h0 = t1 - t0
        half = 0.5 * (t - t0)
        aa = (va - (qa1 - qa0) / h0) / half
        ab = (vb - (qb1 - qb0) / h0) / half
        if abs(aa) > MAX_JOINT_ACCELERATION or abs(ab) > MAX_JOINT_ACCELERATION:
            history[:] = [(t, qa, qb)]  # a set-point jump: no feed-forward
            return 0.0, 0.0, 0.0, 0.0
        return va + 0.5 * aa * h1, vb + 0.5 * ab * h1, aa, ab


class TimedPath:
    """A timed end-effector path (pose stamps in s, positions in m).

    Linearly interpolated and held at its end points, and the joint feed-forward along it.

    :meth:`feedforward` gives the joint velocity and acceleration at time t by central
    differences of the IK over one pose spacing h on either side:
    ``v = (q(t+h) - q(t-h)) / 2h``, ``a = (q(t+h) - 2 q(t) + q(t-h)) / h^2``. Centred at t, so
    the feed-forward does not lag however slowly the reference stream comes (backward
    differences of a 200 Hz stream put the acceleration 5 ms late, which costs tracking at the
    corners of a square). It is used only while the reference agrees with the path at its stamp
    (within ``tolerance`` m): a reference from elsewhere, or a path stopped early, falls back to
    the stream's own differences (:class:`JointFeedForward`).
    """

    def __init__(
        self, times: Sequence[float], xy: Sequence[Tuple[float, float]],
        linkage: Linkage = DEFAULT_LINKAGE, tolerance: float = 2e-5,
    ) -> None:
        t = [float(v) for v in times]
        if len(t) < 2 or len(xy) != len(t):
            raise ValueError(
                f"a timed path needs >= 2 poses and one stamp each, got {len(t)} stamps, "
                f"{len(xy)} poses"
            )
        if not all(math.isfinite(v) for v in t) or any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError("path stamps must be finite and strictly increasing")
        self.t = t
        self.x = [float(p[0]) for p in xy]
        self.y = [float(p[1]) for p in xy]
        if not all(math.isfinite(v) for v in self.x + self.y):
            raise ValueError("path positions must be finite")
        self.h = t[1] - t[0]  # the generator's path_sample_period
        self.linkage = linkage
        self.tolerance = _positive_finite(tolerance, "tolerance")

    def position(self, t: float) -> Tuple[float, float]:
        """(x, y) m at time t s: linear between the poses, the end points outside them."""
        times = self.t
        if t <= times[0]:
            return self.x[0], self.y[0]
        if t >= times[-1]:
            return self.x[-1], self.y[-1]
        i = bisect_right(times, t) - 1
        f = (t - times[i]) / (times[i + 1] - times[i])
        return self.x[i] + f * (self.x[i + 1] - self.x[i]), self.y[i] + f * (
            self.y[i + 1] - self.y[i]
        )

    def follows(self, t: float, x: float, y: float, tolerance: Optional[float] = None) -> bool:
        """Return whether the reference (x, y) m stamped t s is where the path is at t.

        Within ``tolerance`` m on each axis (None: the path's own): a path whose start came late
        (its stamps ahead of the stream until the generator republishes it) or a reference held
        elsewhere does not.
        """
        px, py = self.position(t)
        tol = self.tolerance if tolerance is None else tolerance
        return abs(px - x) <= tol and abs(py - y) <= tol

    def feedforward(
        self, t: float, x: float, y: float
    ) -> Optional[Tuple[float, float, float, float]]:
        """(va, vb, aa, ab) rad/s, rad/s^2 at time t for the reference (x, y) m.

        None when the reference is not on the path at t (or the IK fails near it).
        """
        if not self.follows(t, x, y):
            return None
        along = self.sample(t)
        return None if along is None else along[2:]

    def sample(self, t: float) -> Optional[Tuple[float, float, float, float, float, float]]:
        """(qa, qb, va, vb, aa, ab) rad, rad/s, rad/s^2: the joint reference on the path at t s.

        The velocity and acceleration by the central differences. None when the IK fails near it.
        """
        h = self.h
        linkage = self.linkage
        qa0, qb0 = inverse_kinematics_nan(*self.position(t), linkage)
        qam, qbm = inverse_kinematics_nan(*self.position(t - h), linkage)
        qap, qbp = inverse_kinematics_nan(*self.position(t + h), linkage)
        values = (qa0, qb0, qam, qbm, qap, qbp)
        if not all(math.isfinite(v) for v in values):
            return None
        inv2h, invh2 = 0.5 / h, 1.0 / (h * h)
        return (qa0, qb0, (qap - qam) * inv2h, (qbp - qbm) * inv2h,
                (qap - 2.0 * qa0 + qam) * invh2, (qbp - 2.0 * qb0 + qbm) * invh2)


class StampDecimator:
    """Lets one message per ``period`` through, judged by the messages' stamps.

    A stamp is due when ``period`` has passed since the last one let through, less half the
    spacing of the incoming stream (capped at ``period``). So a 1 kHz stream with a 10 ms period
    passes exactly every 10th message, and a stream at or below ``1/period`` passes every message
    even when its stamps jitter. The first stamp, and one older than the last let through (a
    restarted clock), are due. ``period`` 0 (or None) lets everything through. Stamps may be
    integers (ns) or floats (s), as long as ``period`` is in the same unit.
    """

    def __init__(self, period: Optional[Number] = 0) -> None:
        self.period: Number = 0
        self.configure(period)
        self._last: Optional[Number] = None  # the last stamp let through
        self._previous: Optional[Number] = None  # the last stamp offered

    def configure(self, period: Optional[Number]) -> None:
        """Set the period (the stamps' unit; 0 or None = every message).

        ValueError if negative or not finite, nothing changed then.
        """
        if period is None:
            period = 0
        if (isinstance(period, bool) or not isinstance(period, (int, float))
                or not math.isfinite(period) or period < 0):
            raise ValueError(f"period must be a finite number >= 0, got {period!r}")
        self.period = period

    def reset(self) -> None:
        self._last = self._previous = None

    def due(self, stamp: Number) -> bool:
        """Whether the message stamped ``stamp`` goes through (then it becomes the last one)."""
        previous, self._previous = self._previous, stamp
        period, last = self.period, self._last
        if period and last is not None and stamp >= last:
            spacing = stamp - previous if previous is not None and stamp >= previous else 0
            if stamp - last < period - 0.5 * min(spacing, period):
                return False
        self._last = stamp
        return True


__all__ = ["JointFeedForward", "StampDecimator", "TimedPath"]
