"""A validated, timed end-effector trajectory (:class:`Trajectory`).

Its assembly from segments with the dense workspace check, and the input checks shared by the
generators. Units: m, s.
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np

from ..differential import joint_references
from ..kinematics import DEFAULT_LINKAGE, Linkage
from ..workspace import Workspace, format_violations, instance_or_default, xy_array
from .time_law import PathLimits, _positive

Point = Tuple[float, float]

_LEN_EPS = 1e-12  # m: shorter segments are treated as zero length (duplicate points)
_VALIDATION_STEP = 2e-4  # m: spacing of the dense workspace check along the path


# ----------------------------------------------------------------------------------------
# Trajectory
# ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TrajectorySample:
    """State of a trajectory at time(s) t (s).

    Cartesian: xy (m), xy_velocity (m/s), xy_acceleration (m/s^2); joint: q (rad), qd (rad/s), qdd
    (rad/s^2). Shape (2,) for one time, (N, 2) for N times (t then has shape (N,)).
    """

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
            k = np.clip(
                np.searchsorted(self._starts, ti, side="right") - 1, 0, len(self._segments) - 1
            )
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
        """Position (x, y) in m at time t (s) as two Python floats.

        The reference stream's hot path (one sample per tick), without numpy temporaries. Equal to
        :meth:`sample_many`'s ``xy`` (the same formulas in the math module; agreement to 1e-12 m is
        tested); before 0 the start point, from ``duration`` on the end point.
        """
        t = float(t)
        if t < 0.0:
            return self._start_xy
        if t >= self._duration:
            return self._end_xy
        starts = self._starts_list
        k = min(max(bisect_right(starts, t) - 1, 0), len(self._segments) - 1)
        return self._segments[k].position_at(t - starts[k])

    def position(self, t: float) -> np.ndarray:
        """Position (m), shape (2,), at time t (s), without the joint references.

        What a stream of reference points needs, at a fraction of :meth:`sample`'s cost (see
        :meth:`position_xy` for the same as two floats).
        """
        return np.array(self.position_xy(t))

    def sample_many(self, times: object) -> TrajectorySample:
        """Exact samples at the given times (s), any shape flattened to (N,)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ValueError("sample times must be finite")
        pos, vel, acc = self._cartesian(t)
        q, qd, qdd = joint_references(pos, vel, acc, self.workspace.linkage)
        return TrajectorySample(
            t=t, xy=pos, xy_velocity=vel, xy_acceleration=acc, q=q, qd=qd, qdd=qdd
        )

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
        t=np.zeros(0), xy=np.zeros((0, 2)), xy_velocity=np.zeros((0, 2)),
        xy_acceleration=np.zeros((0, 2)), q=np.zeros((0, 2)), qd=np.zeros((0, 2)),
        qdd=np.zeros((0, 2)), kind=kind, limits=limits, workspace=workspace,
        sample_period=sample_period, _segments=tuple(segments), _starts=starts[:-1],
        _start_point=np.asarray(start_point, dtype=float).copy(),
        _end_point=np.asarray(end_point, dtype=float).copy(), _duration=duration,
    )
    # dense check: every segment boundary plus a grid fine enough in space
    dt_check = min(sample_period, _VALIDATION_STEP / limits.max_velocity)
    grid = np.arange(0.0, duration, dt_check) if duration > 0 else np.zeros(0)
    t_check = np.unique(np.concatenate([grid, starts, [duration]]))
    pos, _, _ = traj._cartesian(t_check)
    violations = workspace.check_path(pos, times=t_check)
    if violations:
        raise ValueError(
            f"{kind}: path leaves the safe workspace: {format_violations(violations)}"
        )
    t = np.arange(0.0, duration, sample_period) if duration > 0 else np.zeros(0)
    t = np.concatenate([t, [duration]])
    s = traj.sample_many(t)
    traj.t, traj.xy, traj.xy_velocity, traj.xy_acceleration = (
        s.t, s.xy, s.xy_velocity, s.xy_acceleration,
    )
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
    arr = xy_array(value, name)
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: point {i} is not finite ({arr[i].tolist()})")
    return arr


def _setup(limits: Optional[PathLimits], workspace: Optional[Workspace], sample_period: float):
    limits = instance_or_default(limits, PathLimits, "limits")
    workspace = instance_or_default(workspace, Workspace, "workspace")
    sample_period = _positive(sample_period, "sample_period")
    return limits, workspace, sample_period


def default_center(linkage: Linkage = DEFAULT_LINKAGE) -> Point:
    """Return the default centre (m) for shapes: the home pose (L_b, L_b), theta_a = theta_b = 0.

    It is the isotropic point of the linkage (Jacobian L_b [[0, -1], [1, 0]], condition
    number 1, lambda_A = lambda_B = 90 deg, alpha = 45 deg), the most central spot of the
    safe workspace for the default limits, and where the servos are decoupled.
    """
    return linkage.home


def _dedupe(points: np.ndarray) -> np.ndarray:
    keep = [0]
    for i in range(1, points.shape[0]):
        if np.hypot(*(points[i] - points[keep[-1]])) > _LEN_EPS:
            keep.append(i)
    return points[keep]
