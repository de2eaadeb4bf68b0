"""The phases of a CNC job's run (issue 17 item 3).

A :class:`Phase` is a :class:`~pantograph_kinematics.paths.Trajectory` that runs along a plan under
a time map tau(t) (:class:`TimeMap`, piecewise quadratic: tau' = r, the rate, changes linearly): a
run phase (the plan itself), the stop (r falls linearly to 0 over T, re-planned from the state
where the cancel found it) and the resume (r rises linearly from 0 over T, then 1). T is the
shortest of :data:`RAMP_TIMES` whose commands stay within the plan's voltage bound plus
:data:`RAMP_VOLTAGE_TOLERANCE` under the planner's voltage model.

Pure Python/numpy, no ROS import. Units: m, s, V.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from pantograph_common.model import PlantModel

from .planner import JobPlan, joint_voltages
from .paths.trajectory import Trajectory, _build

__all__ = [
    "Phase", "RAMP_TIMES", "RAMP_VOLTAGE_TOLERANCE", "TimeMap", "resume_phase", "run_phase",
    "stop_phase",
]

#: Ramp durations tried for a stop or a resume, shortest first [s].
RAMP_TIMES = tuple(0.02 * 2.0 ** k for k in range(9))  # 0.02 ... 5.12 s
#: A stop or resume ramp may exceed the plan's voltage bound by this much [V] (the bound keeps a
#: margin of 2 V for the feedback below the 10 V limit; a ramp takes at most a quarter of it).
RAMP_VOLTAGE_TOLERANCE = 0.5
#: Points at which a ramp's commands are checked.
RAMP_CHECK_POINTS = 200


class TimeMap:
    """tau(t) on [0, duration].

    Piece k from ``t[k]`` with tau ``tau[k]``, rate ``r[k]`` and rate change ``a[k]`` (1/s): tau =
    tau_k + r_k dt + a_k dt^2 / 2, tau' = r_k + a_k dt. tau is held in [tau_min, tau_max] (the
    phase's part of the plan).
    """

    def __init__(self, t, tau, r, a, duration: float, tau_min: float, tau_max: float) -> None:
        self.t = [float(v) for v in t]
        self.rows = list(
            zip([float(v) for v in tau], [float(v) for v in r], [float(v) for v in a])
        )
        self.duration = float(duration)
        self.tau_min, self.tau_max = float(tau_min), float(tau_max)
        self._t = np.asarray(self.t)
        self._tau, self._r, self._a = (np.asarray(c, dtype=float) for c in zip(*self.rows))

    def state(self, t: float) -> Tuple[float, float, float]:
        """(tau, tau', tau'') at phase time t (s), clamped to the phase."""
        t = min(max(float(t), 0.0), self.duration)
        k = max(bisect_right(self.t, t) - 1, 0)
        tau0, r0, a = self.rows[k]
        dt = t - self.t[k]
        tau = tau0 + dt * (r0 + 0.5 * a * dt)
        r = r0 + a * dt
        if tau >= self.tau_max:
            return self.tau_max, 0.0, 0.0
        return max(tau, self.tau_min), max(r, 0.0), a

    def tau(self, t: float) -> float:
        return self.state(t)[0]

    def eval(self, t: np.ndarray):
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        k = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, self._t.size - 1)
        dt = t - self._t[k]
        tau = self._tau[k] + dt * (self._r[k] + 0.5 * self._a[k] * dt)
        r = np.maximum(self._r[k] + self._a[k] * dt, 0.0)
        a = self._a[k].copy()
        held = tau >= self.tau_max
        r[held], a[held] = 0.0, 0.0
        return np.clip(tau, self.tau_min, self.tau_max), r, a


class _MappedSegment:
    """A trajectory segment that runs along ``plan_trajectory`` under a :class:`TimeMap`."""

    def __init__(self, plan_trajectory: Trajectory, tmap: TimeMap) -> None:
        self.base = plan_trajectory
        self.tmap = tmap
        self.duration = tmap.duration

    def position_at(self, t: float) -> Tuple[float, float]:
        return self.base.position_xy(self.tmap.tau(t))

    def eval(self, t: np.ndarray):
        tau, r, a = self.tmap.eval(t)
        pos, vel, acc = self.base._cartesian(tau)
        return pos, vel * r[:, None], acc * (r * r)[:, None] + vel * a[:, None]


@dataclass(eq=False)
class Phase:
    """What the generator runs.

    ``trajectory`` along ``plan`` under ``tmap`` (``kind``: approach, run, stop, resume);
    ``is_job``: on the job's plan (False: the approach's).
    """

    kind: str
    plan: JobPlan
    tmap: TimeMap
    trajectory: Trajectory
    is_job: bool

    def tau(self, t: float) -> float:
        return self.tmap.tau(t)


def _phase(kind: str, plan: JobPlan, tmap: TimeMap, is_job: bool, sample_period: float) -> Phase:
    base = plan.trajectory
    if tmap.duration == base.duration and len(tmap.rows) == 1 and tmap.rows[0] == (0.0, 1.0, 0.0):
        traj = base  # the plan itself
    else:
        start = np.array(base.position_xy(tmap.tau(0.0)))
        traj = _build(
            [_MappedSegment(base, tmap)], start, f"job {kind}", base.limits, base.workspace,
            sample_period,
        )
    return Phase(kind, plan, tmap, traj, is_job)


def run_phase(
    plan: JobPlan, tau0: float, tau1: float, is_job: bool = True, sample_period: float = 0.005
) -> Phase:
    """Return the plan from tau0 to tau1 (s, the plan at rest at both) at its own timing."""
    tmap = TimeMap([0.0], [tau0], [1.0], [0.0], tau1 - tau0, tau0, tau1)
    return _phase("run" if is_job else "approach", plan, tmap, is_job, sample_period)


def _ramp_ok(phase: Phase, model, bound: float) -> bool:
    n = RAMP_CHECK_POINTS
    times = np.linspace(0.0, phase.trajectory.duration, n)
    joints = (model or PlantModel()).joints
    f = [j.dead_zone for j in joints]
    u = max(
        float(np.max(np.abs(joint_voltages(phase.trajectory, times, model, friction_level=lv))))
        for lv in (f, [0.0, 0.0])
    )
    return u <= bound + RAMP_VOLTAGE_TOLERANCE


def stop_phase(plan: JobPlan, tau: float, rate: float, tau_max: float, is_job: bool, model=None,
               sample_period: float = 0.005) -> Phase:
    """Decelerate along ``plan`` from plan time ``tau`` (s) to rest.

    The rate ``rate`` is tau' (1 at the plan's own timing): tau' falls linearly to 0 over the
    shortest feasible ramp of :data:`RAMP_TIMES` (held at ``tau_max``, a planned rest, if it comes
    first).
    """
    rate = max(float(rate), 0.0)
    phase = None
    for T in RAMP_TIMES:
        tmap = TimeMap([0.0], [tau], [rate], [-rate / T], T, tau, tau_max)
        phase = _phase("stop", plan, tmap, is_job, sample_period)
        if rate == 0.0 or _ramp_ok(phase, model, plan.voltage_bound):
            break
    return phase


def resume_phase(
    plan: JobPlan, tau: float, tau_max: float, model=None, sample_period: float = 0.005
) -> Phase:
    """Return the phase from rest at plan time ``tau`` (s) back onto the plan.

    On to ``tau_max`` (a planned rest): tau' rises linearly from 0 to 1 over the shortest feasible
    ramp of :data:`RAMP_TIMES`, then the plan at its own timing.
    """
    phase = None
    for T in RAMP_TIMES:
        ramp_end = tau + 0.5 * T
        # the ramp alone reaches the rest: tau'' = 2 (tau_max - tau) / T^2 ...
        if ramp_end >= tau_max:
            T_end = math.sqrt(2.0 * (tau_max - tau) * T)
            tmap = TimeMap([0.0], [tau], [0.0], [1.0 / T], T_end, tau, tau_max)
        else:
            tmap = TimeMap(
                [0.0, T], [tau, ramp_end], [0.0, 1.0], [1.0 / T, 0.0], T + (tau_max - ramp_end),
                tau, tau_max,
            )
        phase = _phase("resume", plan, tmap, True, sample_period)
        if _ramp_ok(phase, model, plan.voltage_bound):
            break
    return phase

