"""Cartesian path generation and timing for the pantograph end effector.

Pure Python/numpy, no ROS import. Units: m, m/s, m/s^2, rad, s.

Every trajectory is a sequence of segments, each a geometric curve (line, circular arc,
parametric shape, or a timed cubic spline) driven by an analytic time law, so it can be
sampled exactly at any time and any rate (:meth:`Trajectory.sample`,
:meth:`Trajectory.sample_many`); the :class:`Trajectory` also stores samples at a fixed
``sample_period``. Every trajectory starts and ends at rest, keeps ``|v| <= max_velocity``
and ``|a| <= max_acceleration`` (Euclidean norms of the Cartesian vectors), and is checked
against a :class:`~pantograph_kinematics.workspace.Workspace` on a dense time grid before a
generator returns it; a violation raises ValueError naming the constraint, the sample and
its time. Joint references (q, qd, qdd) come from the inverse kinematics, ``J^-1`` and the
``J_dot q_dot`` correction (:func:`~pantograph_kinematics.kinematics.joint_references`).

Time laws: rest-to-rest moves use the time-optimal trapezoidal velocity profile (closed
form, hand-written because the profile must be evaluated analytically and vectorised at
arbitrary times), or, if ``PathLimits.max_jerk`` is set, the jerk-limited profile computed by
``ruckig`` (its phase polynomials are then evaluated here, again analytically).
Shapes (report 5.5 square, 6.7 circle at 1.25 rad/s, Figure 53-like Lissajous figure
eight) ramp their parameter in and out so they start and end at rest.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from .kinematics import DEFAULT_LINKAGE, Linkage, joint_references
from .workspace import Workspace, format_violations

Point = Tuple[float, float]

_LEN_EPS = 1e-12  # m: shorter segments are treated as zero length (duplicate points)
_VALIDATION_STEP = 2e-4  # m: spacing of the dense workspace check along the path


# ----------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------

def _positive(value: object, name: str, allow_none: bool = False) -> Optional[float]:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a positive real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


@dataclass(frozen=True)
class PathLimits:
    """Cartesian limits of the time law.

    Attributes:
        max_velocity: bound on the end-effector speed |v|, m/s.
        max_acceleration: bound on |a|, m/s^2.
        max_jerk: optional bound on the jerk of rest-to-rest segments (m/s^3; for shapes, the
            jerk of the path parameter scaled by the shape's largest tangent, an approximate
            Cartesian bound). None = trapezoidal profiles (acceleration steps). Blended
            polyline corners always use acceleration-limited (trapezoidal) segments.
    """

    max_velocity: float = 0.1
    max_acceleration: float = 1.0
    max_jerk: Optional[float] = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_velocity", _positive(self.max_velocity, "PathLimits.max_velocity"))
        object.__setattr__(self, "max_acceleration", _positive(self.max_acceleration, "PathLimits.max_acceleration"))
        object.__setattr__(self, "max_jerk", _positive(self.max_jerk, "PathLimits.max_jerk", allow_none=True))


# ----------------------------------------------------------------------------------------
# 1-D time laws: piecewise cubic s(t)
# ----------------------------------------------------------------------------------------

class _Law:
    """Piecewise-polynomial path parameter s(tau) on [0, duration]; phase k starts at T[k]
    with state (p, v, a) and constant jerk j: s = p + v dt + a dt^2/2 + j dt^3/6."""

    def __init__(self, durations: Sequence[float], p: Sequence[float], v: Sequence[float], a: Sequence[float], j: Sequence[float], distance: float) -> None:
        d = np.asarray(durations, dtype=float)
        keep = d > 0.0
        self.T = np.concatenate([[0.0], np.cumsum(d[keep])])
        self.p = np.asarray(p, dtype=float)[keep]
        self.v = np.asarray(v, dtype=float)[keep]
        self.a = np.asarray(a, dtype=float)[keep]
        self.j = np.asarray(j, dtype=float)[keep]
        self.distance = float(distance)
        if self.p.size == 0:  # zero-length move
            self.p = np.zeros(1)
            self.v = np.zeros(1)
            self.a = np.zeros(1)
            self.j = np.zeros(1)
            self.T = np.array([0.0, 0.0])
        # Python-float copies for :meth:`position_at` (one sample: no numpy temporaries)
        self._T_list = self.T.tolist()
        self._phases_list = list(zip(self.p.tolist(), self.v.tolist(), self.a.tolist(), self.j.tolist()))

    @property
    def duration(self) -> float:
        return float(self.T[-1])

    def position_at(self, tau: float) -> float:
        """s(tau) at one time (s), in Python floats: the same arithmetic as :meth:`__call__`."""
        T = self._T_list
        tau = min(max(tau, 0.0), T[-1])
        k = min(max(bisect_right(T, tau) - 1, 0), len(self._phases_list) - 1)
        dt = tau - T[k]
        p, v, a, j = self._phases_list[k]
        s = p + dt * (v + dt * (0.5 * a + dt * j / 6.0))
        return min(max(s, 0.0), self.distance)

    def __call__(self, tau: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = np.clip(tau, 0.0, self.T[-1])
        k = np.clip(np.searchsorted(self.T, tau, side="right") - 1, 0, self.p.size - 1)
        dt = tau - self.T[k]
        p, v, a, j = self.p[k], self.v[k], self.a[k], self.j[k]
        s = p + dt * (v + dt * (0.5 * a + dt * j / 6.0))
        sd = v + dt * (a + 0.5 * j * dt)
        sdd = a + j * dt
        return np.clip(s, 0.0, self.distance), sd, sdd


def _phases(v0: float, spec: Sequence[Tuple[float, float]], distance: float) -> _Law:
    """Law from (duration, acceleration) phases starting at s = 0, velocity v0."""
    durs, ps, vs, acs = [], [], [], []
    p, v = 0.0, v0
    for dur, acc in spec:
        durs.append(dur)
        ps.append(p)
        vs.append(v)
        acs.append(acc)
        p += v * dur + 0.5 * acc * dur * dur
        v += acc * dur
    return _Law(durs, ps, vs, acs, [0.0] * len(durs), distance)


def _law_trapezoid(distance: float, v_start: float, v_end: float, vmax: float, amax: float) -> _Law:
    """Time-optimal acceleration-limited law over ``distance`` from speed v_start to v_end
    (both <= vmax and compatible: |v_end^2 - v_start^2| <= 2 amax distance)."""
    if distance <= 0.0:
        return _Law([], [], [], [], [], 0.0)
    vp = min(vmax, math.sqrt(amax * distance + 0.5 * (v_start * v_start + v_end * v_end)))
    vp = max(vp, v_start, v_end)
    d1 = (vp * vp - v_start * v_start) / (2.0 * amax)
    d3 = (vp * vp - v_end * v_end) / (2.0 * amax)
    dc = max(distance - d1 - d3, 0.0)
    spec = [((vp - v_start) / amax, amax), (dc / vp if vp > 0 else 0.0, 0.0), ((vp - v_end) / amax, -amax)]
    return _phases(v_start, spec, distance)


def _law_cruise(distance: float, speed: float) -> _Law:
    return _phases(speed, [(distance / speed, 0.0)], distance)


def _law_rest_to_rest(distance: float, vmax: float, amax: float, jmax: Optional[float]) -> _Law:
    """Rest-to-rest law: trapezoid, or ruckig's jerk-limited profile if jmax is given."""
    if distance <= 0.0:
        return _Law([], [], [], [], [], 0.0)
    if jmax is None:
        return _law_trapezoid(distance, 0.0, 0.0, vmax, amax)
    from ruckig import InputParameter, Result, Ruckig, Trajectory as RuckigTrajectory

    inp = InputParameter(1)
    inp.current_position = [0.0]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [distance]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [vmax]
    inp.max_acceleration = [amax]
    inp.max_jerk = [jmax]
    traj = RuckigTrajectory(1)
    result = Ruckig(1).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise ValueError(f"ruckig could not time a move of {distance:.6g} (result {result})")
    prof = traj.profiles[0][0]
    return _Law(prof.t, prof.p[:7], prof.v[:7], prof.a[:7], prof.j, distance)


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
        return self.p0 + s * self.u, np.broadcast_to(self.u, s.shape[:1] + (2,)), np.zeros(s.shape[:1] + (2,))

    def point(self, s: float) -> Tuple[float, float]:
        """Position (m) at arc length s (m), in Python floats."""
        return self._p0x + s * self._ux, self._p0y + s * self._uy


class _Arc:
    """Circular arc parametrised by arc length s: angle phi0 + sign s / radius."""

    def __init__(self, center: np.ndarray, radius: float, phi0: float, sign: float, sweep: float) -> None:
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
    math module), for :meth:`Trajectory.position_xy`; without it, f is called on a 1-element array."""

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
        """Position (m) at time tau (s), in Python floats: Horner on the spline's piece (scipy
        sums the powers instead, so the two agree to rounding)."""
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


# ----------------------------------------------------------------------------------------
# Trajectory
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TrajectorySample:
    """State of a trajectory at time(s) t (s). Cartesian: xy (m), xy_velocity (m/s),
    xy_acceleration (m/s^2); joint: q (rad), qd (rad/s), qdd (rad/s^2). Shape (2,) for one
    time, (N, 2) for N times (t then has shape (N,))."""

    t: object
    xy: np.ndarray
    xy_velocity: np.ndarray
    xy_acceleration: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


@dataclass(eq=False)
class Trajectory:
    """A validated, timed end-effector trajectory.

    Stored samples (every ``sample_period`` s, plus the final instant): ``t`` (N,), ``xy``,
    ``xy_velocity``, ``xy_acceleration`` (N, 2) in m, m/s, m/s^2 and the joint references
    ``q``, ``qd``, ``qdd`` (N, 2) in rad, rad/s, rad/s^2. :meth:`sample` evaluates the exact
    time law at any time (right-continuous; before 0 and from ``duration`` on, the trajectory
    holds its end points at rest). Build one with the generators of this module.
    """

    t: np.ndarray
    xy: np.ndarray
    xy_velocity: np.ndarray
    xy_acceleration: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    kind: str
    limits: PathLimits
    workspace: Workspace = field(repr=False)
    sample_period: float = 0.01
    _segments: tuple = field(default=(), repr=False)
    _starts: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    _start_point: np.ndarray = field(default_factory=lambda: np.zeros(2), repr=False)
    _end_point: np.ndarray = field(default_factory=lambda: np.zeros(2), repr=False)
    _duration: float = field(default=0.0, repr=False)

    def __post_init__(self) -> None:
        # Python-float copies for position_xy (one sample per reference tick: no numpy temporaries)
        self._starts_list = np.asarray(self._starts, dtype=float).tolist()
        sx, sy = np.asarray(self._start_point, dtype=float).tolist()
        ex, ey = np.asarray(self._end_point, dtype=float).tolist()
        self._start_xy, self._end_xy = (sx, sy), (ex, ey)

    @property
    def duration(self) -> float:
        """Total time, s."""
        return self._duration

    @property
    def start(self) -> np.ndarray:
        """First position (m), shape (2,)."""
        return self._start_point.copy()

    @property
    def end(self) -> np.ndarray:
        """Last position (m), shape (2,)."""
        return self._end_point.copy()

    @property
    def linkage(self) -> Linkage:
        return self.workspace.linkage

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def _cartesian(self, times: np.ndarray):
        n = times.shape[0]
        pos = np.empty((n, 2))
        vel = np.zeros((n, 2))
        acc = np.zeros((n, 2))
        before = times < 0.0
        after = times >= self._duration
        pos[before] = self._start_point
        pos[after] = self._end_point
        inside = ~(before | after)
        if np.any(inside):
            ti = times[inside]
            k = np.clip(np.searchsorted(self._starts, ti, side="right") - 1, 0, len(self._segments) - 1)
            pi = np.empty((ti.shape[0], 2))
            vi = np.empty_like(pi)
            ai = np.empty_like(pi)
            for seg_index in np.unique(k):
                sel = k == seg_index
                p_, v_, a_ = self._segments[seg_index].eval(ti[sel] - self._starts[seg_index])
                pi[sel], vi[sel], ai[sel] = p_, v_, a_
            pos[inside], vel[inside], acc[inside] = pi, vi, ai
        return pos, vel, acc

    def position_xy(self, t: float) -> Tuple[float, float]:
        """Position (x, y) in m at time t (s) as two Python floats: the reference stream's hot path
        (one sample per tick), without numpy temporaries. Equal to :meth:`sample_many`'s ``xy``
        (the same formulas in the math module; agreement to 1e-12 m is tested); before 0 the start
        point, from ``duration`` on the end point."""
        t = float(t)
        if t < 0.0:
            return self._start_xy
        if t >= self._duration:
            return self._end_xy
        starts = self._starts_list
        k = min(max(bisect_right(starts, t) - 1, 0), len(self._segments) - 1)
        return self._segments[k].position_at(t - starts[k])

    def position(self, t: float) -> np.ndarray:
        """Position (m), shape (2,), at time t (s), without the joint references: what a stream
        of reference points needs, at a fraction of :meth:`sample`'s cost (see
        :meth:`position_xy` for the same as two floats)."""
        return np.array(self.position_xy(t))

    def sample_many(self, times: object) -> TrajectorySample:
        """Exact samples at the given times (s), any shape flattened to (N,)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ValueError("sample times must be finite")
        pos, vel, acc = self._cartesian(t)
        q, qd, qdd = joint_references(pos, vel, acc, self.workspace.linkage)
        return TrajectorySample(t=t, xy=pos, xy_velocity=vel, xy_acceleration=acc, q=q, qd=qd, qdd=qdd)

    def sample(self, t: float) -> TrajectorySample:
        """Exact sample at time t (s); times beyond the end are clamped (end point at rest)."""
        try:
            tf = float(t)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"sample time must be a number, got {t!r}") from exc
        s = self.sample_many(np.array([tf]))
        return TrajectorySample(
            t=tf, xy=s.xy[0], xy_velocity=s.xy_velocity[0], xy_acceleration=s.xy_acceleration[0],
            q=s.q[0], qd=s.qd[0], qdd=s.qdd[0],
        )

    def progress(self, t: float) -> float:
        """Fraction of the duration elapsed at time t, clamped to [0, 1]."""
        if self._duration <= 0.0:
            return 1.0
        return float(min(max(t / self._duration, 0.0), 1.0))


def _build(
    segments: List,
    start_point: np.ndarray,
    kind: str,
    limits: PathLimits,
    workspace: Workspace,
    sample_period: float,
) -> Trajectory:
    """Assemble segments into a Trajectory, check the workspace densely, store samples."""
    segments = [s for s in segments if s.duration > 0.0]
    durations = np.array([s.duration for s in segments], dtype=float)
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    duration = float(starts[-1])
    if segments:
        end_point = segments[-1].eval(np.array([segments[-1].duration]))[0][0]
    else:
        end_point = np.asarray(start_point, dtype=float)
    traj = Trajectory(
        t=np.zeros(0), xy=np.zeros((0, 2)), xy_velocity=np.zeros((0, 2)), xy_acceleration=np.zeros((0, 2)),
        q=np.zeros((0, 2)), qd=np.zeros((0, 2)), qdd=np.zeros((0, 2)),
        kind=kind, limits=limits, workspace=workspace, sample_period=sample_period,
        _segments=tuple(segments), _starts=starts[:-1], _start_point=np.asarray(start_point, dtype=float).copy(),
        _end_point=np.asarray(end_point, dtype=float).copy(), _duration=duration,
    )
    # dense check: every segment boundary plus a grid fine enough in space
    dt_check = min(sample_period, _VALIDATION_STEP / limits.max_velocity)
    grid = np.arange(0.0, duration, dt_check) if duration > 0 else np.zeros(0)
    t_check = np.unique(np.concatenate([grid, starts, [duration]]))
    pos, _, _ = traj._cartesian(t_check)
    violations = workspace.check_path(pos, times=t_check)
    if violations:
        raise ValueError(f"{kind}: path leaves the safe workspace: {format_violations(violations)}")
    t = np.arange(0.0, duration, sample_period) if duration > 0 else np.zeros(0)
    t = np.concatenate([t, [duration]])
    s = traj.sample_many(t)
    traj.t, traj.xy, traj.xy_velocity, traj.xy_acceleration = s.t, s.xy, s.xy_velocity, s.xy_acceleration
    traj.q, traj.qd, traj.qdd = s.q, s.qd, s.qdd
    return traj


# ----------------------------------------------------------------------------------------
# Input helpers
# ----------------------------------------------------------------------------------------

def _point(value: object, name: str) -> np.ndarray:
    try:
        p = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a point (x, y) in m, got {value!r}") from exc
    if p.shape != (2,):
        raise ValueError(f"{name} must be a point (x, y) in m, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite, got {p.tolist()}")
    return p


def _points(value: object, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, 2) array of points in m") from exc
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    if arr.shape[0] < 1:
        raise ValueError(f"{name} must hold at least one point")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: point {i} is not finite ({arr[i].tolist()})")
    return arr


def _setup(limits: Optional[PathLimits], workspace: Optional[Workspace], sample_period: float):
    if limits is None:
        limits = PathLimits()
    if not isinstance(limits, PathLimits):
        raise ValueError(f"limits must be a PathLimits, got {type(limits).__name__}")
    if workspace is None:
        workspace = Workspace()
    if not isinstance(workspace, Workspace):
        raise ValueError(f"workspace must be a Workspace, got {type(workspace).__name__}")
    sample_period = _positive(sample_period, "sample_period")
    return limits, workspace, sample_period


def default_center(linkage: Linkage = DEFAULT_LINKAGE) -> Point:
    """Default centre (m) for shapes: the home pose (L_b, L_b), theta_a = theta_b = 0.

    It is the isotropic point of the linkage (Jacobian L_b [[0, -1], [1, 0]], condition
    number 1, lambda_A = lambda_B = 90 deg, alpha = 45 deg), the most central spot of the
    safe workspace for the default limits, and where the servos are decoupled."""
    return linkage.home


def _dedupe(points: np.ndarray) -> np.ndarray:
    keep = [0]
    for i in range(1, points.shape[0]):
        if np.hypot(*(points[i] - points[keep[-1]])) > _LEN_EPS:
            keep.append(i)
    return points[keep]


# ----------------------------------------------------------------------------------------
# Generators
# ----------------------------------------------------------------------------------------

def hold(point: object, *, limits: Optional[PathLimits] = None, workspace: Optional[Workspace] = None, sample_period: float = 0.01) -> Trajectory:
    """A zero-duration trajectory that stays at ``point`` (m), validated."""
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
    """Straight line from ``start`` to ``goal`` (m), rest to rest, time-optimal for the limits
    (trapezoidal speed, or jerk-limited via ruckig when ``limits.max_jerk`` is set)."""
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    a = _point(start, "start")
    b = _point(goal, "goal")
    line = _Line(a, b)
    segs = []
    if line.length > _LEN_EPS:
        law = _law_rest_to_rest(line.length, limits.max_velocity, limits.max_acceleration, limits.max_jerk)
        segs.append(_CurveSegment(line, law))
    return _build(segs, a, "point_to_point", limits, workspace, sample_period)


def _stop_segments(points: np.ndarray, limits: PathLimits) -> List:
    segs = []
    for i in range(points.shape[0] - 1):
        line = _Line(points[i], points[i + 1])
        law = _law_rest_to_rest(line.length, limits.max_velocity, limits.max_acceleration, limits.max_jerk)
        segs.append(_CurveSegment(line, law))
    return segs


def _blended_segments(points: np.ndarray, limits: PathLimits, blend_radius: float) -> List:
    """Lines joined by tangent circular arcs of radius <= blend_radius at the corners.

    Each arc's tangent points stay within half of each adjacent segment (the radius shrinks
    if needed); a full reversal (cusp) is a stop. Speeds: arcs are run at constant speed
    <= min(v_max, sqrt(a_max R)) (centripetal bound), lines with trapezoids between their
    end speeds; the end speeds come from the usual forward/backward pass."""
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
    acceleration allows; reversals still stop. Consecutive duplicate waypoints are ignored."""
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    pts = _dedupe(_points(waypoints, "waypoints"))
    if not isinstance(stop_at_corners, (bool, np.bool_)):
        raise ValueError(f"stop_at_corners must be a bool, got {stop_at_corners!r}")
    if isinstance(blend_radius, bool) or not isinstance(blend_radius, (int, float)) or not math.isfinite(blend_radius) or blend_radius < 0:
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
    """Axis-aligned square of side ``side`` (m; report 5.5 uses 2.5 cm) around ``center``
    (m; default :func:`default_center`), run counter-clockwise ``laps`` times. It starts and
    ends at the middle of the bottom side, so with ``stop_at_corners=False`` every corner is
    rounded (radius ``blend_radius``) and passed without stopping."""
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


def _shape_law(total: float, rate: float, accel: float, k1: float, limits: PathLimits) -> _Law:
    jmax = None if limits.max_jerk is None else limits.max_jerk / k1
    return _law_rest_to_rest(total, rate, accel, jmax)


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
    """Circle of ``radius`` (m; 2 cm default, experiments.md) around ``center`` (m), run at
    ``angular_rate`` rad/s (report 6.7: 1.25 rad/s) for ``revolutions`` turns, starting at
    angle ``start_angle`` (rad). The angle ramps up from rest and down to rest within the
    revolutions, with the largest angular acceleration the limits allow:
    ``r phi_dd <= sqrt(a_max^2 - (r w^2)^2)``. ``angular_rate=None``: as fast as the limits
    allow (half the acceleration budget for the centripetal part). Raises ValueError if the
    rate needs more than ``max_velocity`` (r w) or ``max_acceleration`` (r w^2)."""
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
    if r * w > vmax * (1 + 1e-12):
        raise ValueError(
            f"circle: angular_rate {w:.6g} rad/s at radius {r:.6g} m needs speed {r * w:.6g} m/s "
            f"> max_velocity {vmax:.6g} m/s"
        )
    if r * w * w >= amax:
        raise ValueError(
            f"circle: angular_rate {w:.6g} rad/s at radius {r:.6g} m needs centripetal acceleration "
            f"{r * w * w:.6g} m/s^2 >= max_acceleration {amax:.6g} m/s^2"
        )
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
    return _build([_CurveSegment(_Parametric(f, f1, f2, point), law)], start, "circle", limits, workspace, sample_period)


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
    """Lissajous curve ``x = c_x + A_x sin(a phi + phase)``, ``y = c_y + A_y sin(b phi)``
    with ``(a, b) = frequency_ratio`` (positive integers; (1, 2) is the figure eight, like
    report Figure 53), phi from 0 to ``2 pi periods``. phi runs at ``angular_rate`` rad/s,
    ramped from and to rest. Bounds used: |f'| <= K1 = hypot(a A_x, b A_y),
    |f''| <= K2 = hypot(a^2 A_x, b^2 A_y); K1 w <= v_max and K2 w^2 < a_max are required, and
    the ramp uses phi_dd = (a_max - K2 w^2) / K1. ``angular_rate=None``: as fast as allowed."""
    limits, workspace, sample_period = _setup(limits, workspace, sample_period)
    c = _point(default_center(workspace.linkage) if center is None else center, "center")
    ax_ = _positive(amplitude_x, "amplitude_x")
    ay_ = _positive(amplitude_y, "amplitude_y")
    try:
        fa, fb = frequency_ratio
    except (TypeError, ValueError) as exc:
        raise ValueError(f"frequency_ratio must be a pair of positive integers, got {frequency_ratio!r}") from exc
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
    w = min(vmax / k1, math.sqrt(0.5 * amax / k2)) if angular_rate is None else _positive(angular_rate, "angular_rate")
    if k1 * w > vmax * (1 + 1e-12):
        raise ValueError(f"lissajous: angular_rate {w:.6g} rad/s needs speed up to {k1 * w:.6g} m/s > max_velocity {vmax:.6g} m/s")
    if k2 * w * w >= amax:
        raise ValueError(
            f"lissajous: angular_rate {w:.6g} rad/s needs acceleration up to {k2 * w * w:.6g} m/s^2 "
            f">= max_acceleration {amax:.6g} m/s^2"
        )
    accel = (amax - k2 * w * w) / k1

    def f(s):
        return c + np.stack([ax_ * np.sin(fa * s + ph), ay_ * np.sin(fb * s)], axis=-1)

    def f1(s):
        return np.stack([ax_ * fa * np.cos(fa * s + ph), ay_ * fb * np.cos(fb * s)], axis=-1)

    def f2(s):
        return np.stack([-ax_ * fa * fa * np.sin(fa * s + ph), -ay_ * fb * fb * np.sin(fb * s)], axis=-1)

    cx, cy = c.tolist()

    def point(s: float) -> Tuple[float, float]:
        return cx + ax_ * math.sin(fa * s + ph), cy + ay_ * math.sin(fb * s)

    law = _shape_law(2.0 * math.pi * n_periods, w, accel, k1, limits)
    start = c + np.array([ax_ * math.sin(ph), 0.0])
    return _build([_CurveSegment(_Parametric(f, f1, f2, point), law)], start, "lissajous", limits, workspace, sample_period)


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
    """Trajectory through user-given poses, e.g. a nav_msgs/Path (``times`` = the pose header
    stamps in s, (N,); ``xy`` = positions in m, (N, 2)).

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
        return polyline(pts, limits, stop_at_corners, blend_radius=blend_radius, workspace=workspace,
                        sample_period=sample_period, kind="path")
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        i = int(np.argmax(dt <= 0.0))
        what = "duplicate stamp" if dt[i] == 0.0 else "stamps go backwards"
        raise ValueError(f"times: {what} at poses {i} and {i + 1} (t = {t[i]:.9g} s, {t[i + 1]:.9g} s); "
                         "stamps must strictly increase (or all be zero for an untimed path)")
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
                f"{name}: the timed path needs {values[k]:.6g} {unit} > {name} {bound:.6g} {unit} at "
                f"t = {dense[k]:.4f} s (between poses {seg} and {seg + 1}); stretch the stamps or raise the limit"
            )
    return _build([_SplineSegment(spline, float(rel[-1]))], pts[0], "path", limits, workspace, sample_period)


def concatenate(trajectories: Sequence[Trajectory], *, tolerance: float = 1e-9) -> Trajectory:
    """Join trajectories end to start (each ends and starts at rest, so the result is
    continuous); their end and start points must agree within ``tolerance`` m. The result
    uses the first one's limits, workspace and sample period, and is validated again."""
    trajs = list(trajectories)
    if not trajs:
        raise ValueError("concatenate needs at least one trajectory")
    for i, tr in enumerate(trajs):
        if not isinstance(tr, Trajectory):
            raise ValueError(f"concatenate: item {i} is a {type(tr).__name__}, not a Trajectory")
    for i in range(len(trajs) - 1):
        gap = float(np.hypot(*(trajs[i + 1].start - trajs[i].end)))
        if gap > tolerance:
            raise ValueError(f"concatenate: trajectory {i + 1} starts {gap:.6g} m away from the end of trajectory {i}")
    first = trajs[0]
    segs: List = []
    for tr in trajs:
        segs.extend(tr._segments)
    kind = "+".join(tr.kind for tr in trajs)
    return _build(segs, first.start, kind, first.limits, first.workspace, first.sample_period)


def with_approach(start: object, trajectory: Trajectory, limits: Optional[PathLimits] = None) -> Trajectory:
    """Prepend a straight rest-to-rest move from ``start`` (m, e.g. the current end-effector
    position) to the trajectory's first point (nothing is added if they coincide)."""
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a Trajectory, got {type(trajectory).__name__}")
    p = _point(start, "start")
    if float(np.hypot(*(trajectory.start - p))) <= 1e-9:
        return trajectory
    lim = trajectory.limits if limits is None else limits
    approach = point_to_point(p, trajectory.start, lim, workspace=trajectory.workspace,
                              sample_period=trajectory.sample_period)
    return concatenate([approach, trajectory])


__all__ = [
    "PathLimits",
    "Trajectory",
    "TrajectorySample",
    "default_center",
    "hold",
    "point_to_point",
    "polyline",
    "square",
    "circle",
    "lissajous",
    "from_timed_points",
    "concatenate",
    "with_approach",
]
