"""Executing a planned CNC job.

Goal checking, the approach, phases on the plan's time axis, the stop along the path, tool events
and the measured figures (issue 17 items 3 and 4). The goal and its preparation are
:mod:`.job_goal`'s, the phases :mod:`.job_phases`', re-exported here.

Pure Python/numpy, no ROS import. Units: m, s, V. The ``execute_job`` action of the
trajectory generator (``trajectory_generator_node``) is a thin wiring of this module; the
parsing, placement and planning are :mod:`job_input`, :mod:`placement` and :mod:`planner`.

* :func:`make_goal` checks the goal's fields (format, placement, feed override in percent,
  path tolerance) and :func:`prepare_job` parses, places and plans the job, or raises
  :class:`~pantograph_kinematics.job.JobError` naming the line and column (or element): nothing
  is returned and nothing moves. The path tolerance bounds every blended corner: a G64 P larger
  than it (or G64 without P) is planned with it.
* :func:`approach_plan` plans the tool-up rapid from where the end effector is to the job's start
  (itself a one-line job, planned by the same planner); it is not part of the programmed path.
* A :class:`Phase` is a :class:`~pantograph_kinematics.paths.Trajectory` that runs along a plan
  under a time map tau(t) (piecewise quadratic: tau' = r, the rate, changes linearly): a run
  phase (tau' = 1, the plan itself, from one planned rest to the next), the stop (r falls
  linearly to 0 over T: the end effector decelerates along the programmed path and comes to rest
  on it, re-planned from the state where the cancel found it, not a jump) and the resume (r
  rises linearly from 0 over T, then 1). Position, velocity and acceleration are the plan's at
  tau, times r and r^2 + tau'' terms, so the geometry is the plan's exactly. T is the shortest
  of :data:`RAMP_TIMES` whose commands stay within the plan's voltage bound plus
  :data:`RAMP_VOLTAGE_TOLERANCE` under the planner's own voltage model
  (:func:`~pantograph_kinematics.planner.joint_voltages`).
* :class:`JobExecution` holds a job's plan and the state of its run: the phases in order (the
  plan is cut at its program stops M0/M1, where the job pauses at rest until resumed, and at its
  tool-down events, where it waits at rest until the end effector is in position), the tool
  events due at a plan time, progress and source line, and the measurements: contour error
  (:func:`~pantograph_kinematics.planner.contour_error`: distance to the programmed lines and
  exact arcs, not to the time-indexed reference), the time in voltage saturation, and the
  largest corner deviation (distance of each programmed corner between drawn motions to the
  polyline of the measured samples).
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np


from .job import Arc, Line, ProgramStop, Source
from .job_goal import (
    APPROACH_MIN_LENGTH, DEFAULT_PATH_TOLERANCE, JobGoal, PreparedJob, approach_plan, limit_blends,
    make_goal, prepare_job,
)
from .job_phases import (
    RAMP_CHECK_POINTS, RAMP_TIMES, RAMP_VOLTAGE_TOLERANCE, Phase, TimeMap, resume_phase, run_phase,
    stop_phase,
)
from .plan_evaluation import ContourMeasure
from .planner import TANGENT_TOLERANCE, JobPlan

#: Turn (rad) above which a junction of two drawn motions counts as a corner for the corner
#: deviation.
CORNER_TURN = 0.05


# ------------------------------------------------------------------------------ a run
@dataclass
class JobFigures:
    """What a finished (or stopped) run measured; see the ExecuteJob action's result."""

    cycle_time: float
    contour_error_rms: float
    contour_error_p95: float
    contour_error_max: float
    samples: int
    saturation_time: float
    corner_deviation: float


def _segment_distance(points: np.ndarray, polyline: np.ndarray, rows: int = 64) -> np.ndarray:
    """Distance (K,) from each point (K, 2) to the polyline (N, 2) m (one point: to it)."""
    if polyline.shape[0] == 1:
        return np.hypot(*(points - polyline[0]).T)
    A, B = polyline[:-1], polyline[1:]
    AB = B - A
    L2 = np.maximum(np.sum(AB * AB, axis=1), 1e-300)
    out = np.empty(points.shape[0])
    for i in range(0, points.shape[0], rows):
        P = points[i:i + rows]
        t = np.clip(((P[:, None, :] - A[None]) * AB[None]).sum(-1) / L2[None], 0.0, 1.0)
        d = P[:, None, :] - (A[None] + t[..., None] * AB[None])
        out[i:i + rows] = np.min(np.hypot(d[..., 0], d[..., 1]), axis=1)
    return out


class JobExecution:
    """The state of one job's run (module docstring).

    The caller (the node) asks for the phases in order (:meth:`first_phase`, :meth:`next_phase`,
    :meth:`stop`, :meth:`resume`), tells it the plan time reached (:meth:`due_events`), and feeds
    it the measurements (:meth:`add_samples`, :meth:`add_saturation`).
    """

    def __init__(self, prepared: PreparedJob, approach: Optional[JobPlan], model=None,
                 sample_period: float = 0.005) -> None:
        self.prepared = prepared
        self.plan = prepared.plan
        self.job = prepared.job
        self.approach = approach  # the tool-up rapid to the start (None: there)
        self.model = model
        self.sample_period = sample_period
        stops = sorted(
            {
                e.t
                for e in self.plan.events
                if e.kind == "stop"
                and isinstance(e.event, ProgramStop)
                and 0.0 < e.t < self.plan.cycle_time
            }
        )
        # the tool goes down (pen down, spindle on) only once the end effector is in position
        settles = sorted({e.t for e in self.plan.events if e.kind == "tool" and e.event.on
                          and 0.0 < e.t < self.plan.cycle_time} - set(stops))
        self.program_stops = set(stops)
        self.settle_points = set(settles)
        self._released = set()  # settle points whose events may go out
        # the run phases, between planned rests: program stops and in-position waits
        self.breaks = [0.0] + sorted(set(stops) | set(settles)) + [self.plan.cycle_time]
        self.chunk = 0
        self.tool_events = [e for e in self.plan.events if e.kind == "tool"]
        self._next_event = 0
        self._iv_starts = [iv.t_start for iv in self.plan.intervals]
        items = self.job.items
        self._iv_tool_down = np.array(  # whether each plan interval draws (tool down)
            [bool(getattr(items[iv.item], "tool_down", False)) for iv in self.plan.intervals],
            dtype=bool)
        self._contour = ContourMeasure(self.job)
        self._chunk_phases: dict = {}  # chunk -> its run phase, built ahead (build_phases)
        self.tau_reached = 0.0
        # measurements
        self._xy: List[np.ndarray] = []
        self._err: List[np.ndarray] = []
        self._down: List[np.ndarray] = []
        self.last_error = math.nan
        self._sat_time = 0.0
        self._sat_last: Optional[float] = None
        self._sat_samples = 0

    # phases
    def first_phase(self) -> Phase:
        """Return the first phase: the approach, or the first run phase.

        The approach when the end effector is not at the job's start, else the first run phase.
        """
        if self.approach is not None:
            return run_phase(
                self.approach, 0.0, self.approach.cycle_time, is_job=False,
                sample_period=self.sample_period,
            )
        return self._run_chunk()

    def _chunk_phase(self, chunk: int) -> Phase:
        return run_phase(
            self.plan, self.breaks[chunk], self.breaks[chunk + 1], True, self.sample_period,
        )

    def build_phases(self) -> None:
        """Build every run phase of the plan now (:meth:`first_phase`, :meth:`resume` take them).

        A run phase samples its part of the plan every ``sample_period`` (tens of ms for a part
        of a few seconds): a node builds them with the plan, in its planner's thread, so that
        starting the next part costs its executor no tick. Without this each is built when its
        part starts, the same phase.
        """
        for chunk in range(len(self.breaks) - 1):
            self._chunk_phases[chunk] = self._chunk_phase(chunk)

    def _run_chunk(self) -> Phase:
        phase = self._chunk_phases.pop(self.chunk, None)  # once: a second run builds anew
        return phase if phase is not None else self._chunk_phase(self.chunk)

    def next_phase(self, ended: Phase) -> Tuple[Optional[Phase], str]:
        """After ``ended`` came to its end.

        (the next phase, "") to go on, (None, "paused") at a program stop M0/M1 or after a pause's
        stop, (None, "settle") before a tool-down event (the caller waits until the end effector is
        in position at :meth:`rest_point`, then calls :meth:`resume`), (None, "done") at the job's
        end.
        """
        if not ended.is_job:
            return self._run_chunk(), ""
        if ended.kind == "stop":
            return None, "paused"
        tau = ended.tmap.tau_max
        if tau >= self.plan.cycle_time:
            return None, "done"
        self.chunk += 1
        if tau in self.settle_points:
            return None, "settle"
        return None, "paused"  # a program stop: resume() starts the next part

    def rest_point(self, tau: float) -> Tuple[float, float]:
        """Where the plan is at plan time ``tau`` (s), m."""
        return self.plan.trajectory.position_xy(tau)

    def stop(self, phase: Phase, t: float) -> Phase:
        """Return the stop along the path from phase time t (s) of the running ``phase``."""
        tau, rate, _ = phase.tmap.state(t)
        return stop_phase(
            phase.plan, tau, rate, phase.tmap.tau_max, phase.is_job, self.model, self.sample_period
        )

    def resume(self, at_tau: float) -> Phase:
        """Return the phase from rest at ``at_tau`` on to the next program stop or the end.

        ``at_tau`` (s) is the plan time where the pause's stop ended, or a program stop.
        """
        while (
            self.chunk + 1 < len(self.breaks) - 1 and at_tau >= self.breaks[self.chunk + 1] - 1e-12
        ):
            self.chunk += 1
        self._released.add(self.breaks[self.chunk])
        end = self.breaks[self.chunk + 1]
        if at_tau <= self.breaks[self.chunk] + 1e-12:
            return self._run_chunk()
        return resume_phase(self.plan, at_tau, end, self.model, self.sample_period)

    # plan time
    def due_events(self, tau: float) -> list:
        """Return the tool events planned at or before plan time ``tau`` (s) not yet returned.

        In order (those at an in-position wait only once :meth:`resume` has gone on from it).
        """
        self.tau_reached = max(self.tau_reached, tau)
        out = []
        while self._next_event < len(self.tool_events):
            t = self.tool_events[self._next_event].t
            if t > tau + 1e-9 or (t in self.settle_points and t not in self._released):
                break
            out.append(self.tool_events[self._next_event].event)
            self._next_event += 1
        return out

    def progress(self, tau: float) -> float:
        return min(max(tau / self.plan.cycle_time, 0.0), 1.0) if self.plan.cycle_time > 0 else 1.0

    def source(self, tau: float) -> Optional[Source]:
        """Return the source (line/element) of what is drawn at plan time ``tau``."""
        k = bisect_right(self._iv_starts, tau) - 1
        if 0 <= k < len(self.plan.intervals):
            return self.plan.intervals[k].source
        return None

    def _tool_down(self, tau: np.ndarray) -> np.ndarray:
        k = np.clip(
            np.searchsorted(self._iv_starts, tau, side="right") - 1, 0, len(self._iv_starts) - 1
        )
        return self._iv_tool_down[k]

    # measurements
    def add_samples(self, xy: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """End-effector samples (N, 2) m measured at plan times ``tau`` (N,) s.

        Their contour errors (N,) m, kept for the figures.
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if xy.shape[0] == 0:
            return np.zeros(0)
        err = self._contour(xy)
        self._xy.append(xy)
        self._err.append(err)
        self._down.append(self._tool_down(np.asarray(tau, dtype=float)))
        self.last_error = float(err[-1])
        return err

    def add_saturation(self, stamp: float, saturated: bool) -> None:
        """One controller/state sample (stamp s, whether any joint was saturated).

        The interval since the previous sample counts as saturated when this one is.
        """
        if self._sat_last is not None and saturated and stamp > self._sat_last:
            self._sat_time += stamp - self._sat_last
        self._sat_last = stamp
        self._sat_samples += 1

    def measured_path(self) -> np.ndarray:
        return np.concatenate(self._xy) if self._xy else np.zeros((0, 2))

    def corners(self, tau_max: float) -> np.ndarray:
        """Return the sharp corners of the drawn path up to plan time ``tau_max``.

        Programmed corners (K, 2) m between consecutive drawn motions reached by plan time
        ``tau_max`` (s) whose tangent turns by more than :data:`CORNER_TURN`.
        """
        ends = {}
        for iv in self.plan.intervals:
            ends[iv.item] = iv.t_end
        out = []
        items = self.job.items
        motions = [(i, it) for i, it in enumerate(items) if isinstance(it, (Line, Arc))]
        for (i, a), (_j, b) in zip(motions, motions[1:]):
            if not (a.tool_down and b.tool_down) or ends.get(i, math.inf) > tau_max:
                continue
            ta = a.tangent(a.length)
            tb = b.tangent(0.0)
            turn = math.acos(max(-1.0, min(1.0, ta[0] * tb[0] + ta[1] * tb[1])))
            if turn > max(CORNER_TURN, TANGENT_TOLERANCE):
                out.append(a.end)
        return np.array(out, dtype=float).reshape(-1, 2)

    def figures(self, cycle_time: float) -> JobFigures:
        err = np.concatenate(self._err) if self._err else np.zeros(0)
        down = np.concatenate(self._down) if self._down else np.zeros(0, dtype=bool)
        drawn = err[down]
        nan = math.nan
        rms = float(np.sqrt(np.mean(drawn ** 2))) if drawn.size else nan
        p95 = float(np.percentile(drawn, 95)) if drawn.size else nan
        mx = float(np.max(drawn)) if drawn.size else nan
        xy = self.measured_path()
        corners = self.corners(self.tau_reached)
        if corners.shape[0] and xy.shape[0]:
            dev = float(np.max(_segment_distance(corners, xy)))
        else:
            dev = 0.0 if xy.shape[0] else nan
        sat = self._sat_time if self._sat_samples else nan
        return JobFigures(float(cycle_time), rms, p95, mx, int(drawn.size), sat, dev)


__all__ = [
    "APPROACH_MIN_LENGTH", "RAMP_CHECK_POINTS", "RAMP_VOLTAGE_TOLERANCE", "DEFAULT_PATH_TOLERANCE",
    "JobExecution", "JobFigures", "JobGoal", "Phase", "PreparedJob", "RAMP_TIMES", "TimeMap",
    "approach_plan", "limit_blends", "make_goal", "prepare_job", "resume_phase", "run_phase",
    "stop_phase",
]
