"""Cartesian path limits and the analytic time laws along a path.

Laws: rest-to-rest trapezoid, jerk-limited profile by ruckig, cruise.
Units: m, m/s, m/s^2, m/s^3, s.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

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
        object.__setattr__(
            self, "max_velocity", _positive(self.max_velocity, "PathLimits.max_velocity")
        )
        object.__setattr__(
            self, "max_acceleration",
            _positive(self.max_acceleration, "PathLimits.max_acceleration"),
        )
        object.__setattr__(
            self, "max_jerk", _positive(self.max_jerk, "PathLimits.max_jerk", allow_none=True)
        )


# ----------------------------------------------------------------------------------------
# 1-D time laws: piecewise cubic s(t)
# ----------------------------------------------------------------------------------------

class _Law:
    """Piecewise-polynomial path parameter s(tau) on [0, duration].

    Phase k starts at T[k] with state (p, v, a) and constant jerk j: s = p + v dt + a dt^2/2 + j
    dt^3/6.
    """

    def __init__(
        self, durations: Sequence[float], p: Sequence[float], v: Sequence[float],
        a: Sequence[float], j: Sequence[float], distance: float,
    ) -> None:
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
        self._phases_list = list(
            zip(self.p.tolist(), self.v.tolist(), self.a.tolist(), self.j.tolist())
        )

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


def _law_trapezoid(
    distance: float, v_start: float, v_end: float, vmax: float, amax: float
) -> _Law:
    """Return the time-optimal acceleration-limited law over ``distance``.

    From speed v_start to v_end, both <= vmax and compatible: |v_end^2 - v_start^2| <= 2 amax
    distance.
    """
    if distance <= 0.0:
        return _Law([], [], [], [], [], 0.0)
    vp = min(vmax, math.sqrt(amax * distance + 0.5 * (v_start * v_start + v_end * v_end)))
    vp = max(vp, v_start, v_end)
    d1 = (vp * vp - v_start * v_start) / (2.0 * amax)
    d3 = (vp * vp - v_end * v_end) / (2.0 * amax)
    dc = max(distance - d1 - d3, 0.0)
    spec = [
        ((vp - v_start) / amax, amax), (dc / vp if vp > 0 else 0.0, 0.0),
        ((vp - v_end) / amax, -amax),
    ]
    return _phases(v_start, spec, distance)


def _law_cruise(distance: float, speed: float) -> _Law:
    return _phases(speed, [(distance / speed, 0.0)], distance)


def _law_rest_to_rest(distance: float, vmax: float, amax: float, jmax: Optional[float]) -> _Law:
    """Rest-to-rest law: trapezoid, or ruckig's jerk-limited profile if jmax is given."""
    if distance <= 0.0:
        return _Law([], [], [], [], [], 0.0)
    if jmax is None:
        return _law_trapezoid(distance, 0.0, 0.0, vmax, amax)
    from ruckig import InputParameter, Result, Ruckig
    from ruckig import Trajectory as RuckigTrajectory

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
