"""Executing a planned CNC job: goal checking, the approach, phases on the plan's time axis, the
stop along the path, tool events and the measured figures (issue 17 items 3 and 4).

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
from dataclasses import dataclass, replace
from typing import List, Optional, Sequence, Tuple

import numpy as np

from pantograph_common.model import PlantModel

from .job import EXACT_STOP, FORMATS, Arc, Job, JobError, Line, ProgramStop, Source, read_job_text, detect_format
from .job_input import parse_job
from .placement import PLACEMENT_MODES, Placement, place_job
from .planner import TANGENT_TOLERANCE, JobPlan, contour_error, joint_voltages, plan_job
from .paths.trajectory import Trajectory, _build
from .workspace import Workspace

#: Path tolerance of a goal that gives none [m] (the planner's default corner tolerance).
DEFAULT_PATH_TOLERANCE = 1e-4
#: Ramp durations tried for a stop or a resume, shortest first [s].
RAMP_TIMES = tuple(0.02 * 2.0 ** k for k in range(9))  # 0.02 ... 5.12 s
#: A stop or resume ramp may exceed the plan's voltage bound by this much [V] (the bound keeps a
#: margin of 2 V for the feedback below the 10 V limit; a ramp takes at most a quarter of it).
RAMP_VOLTAGE_TOLERANCE = 0.5
#: Points at which a ramp's commands are checked.
RAMP_CHECK_POINTS = 200
#: Approaches shorter than this are skipped [m].
APPROACH_MIN_LENGTH = 1e-6
#: Turn (rad) above which a junction of two drawn motions counts as a corner for the corner
#: deviation.
CORNER_TURN = 0.05


# ------------------------------------------------------------------------------ goal
@dataclass(frozen=True)
class JobGoal:
    """A checked job goal: the text (or, empty, ``file`` to read), ``format`` (gcode, svg, dxf or
    auto), ``placement``, ``feed_override`` (a fraction, (0, 1.5]) and ``path_tolerance`` m."""

    text: str
    file: str
    format: str
    placement: Placement
    feed_override: float
    path_tolerance: float


def make_goal(text: str = "", file: str = "", format: str = "", placement: str = "", scale: float = 0.0,
              rotation: float = 0.0, offset: Tuple[float, float] = (0.0, 0.0), margin: float = 0.0,
              feed_override: float = 0.0, path_tolerance: float = 0.0) -> JobGoal:
    """A :class:`JobGoal` from the action's fields (their conventions: empty format = auto, empty
    placement = fit, scale 0 = 1, feed_override in percent with 0 = 100, path_tolerance 0 = the
    default); :class:`JobError` naming the field if one is bad."""
    fmt = (format or "auto").strip().lower()
    if fmt not in FORMATS + ("auto",):
        raise JobError(Source(), f"unknown format {format!r} (known: auto, {', '.join(FORMATS)})")
    if not text and not file:
        raise JobError(Source(), "the goal has neither a job text nor a file")
    mode = (placement or "fit").strip().lower()
    if mode not in PLACEMENT_MODES:
        raise JobError(Source(), f"unknown placement {placement!r} (known: {', '.join(PLACEMENT_MODES)})")
    for name, value in (("scale", scale), ("rotation", rotation), ("margin", margin), ("feed_override", feed_override),
                        ("path_tolerance", path_tolerance), ("offset.x", offset[0]), ("offset.y", offset[1])):
        if not math.isfinite(value):
            raise JobError(Source(), f"{name} must be finite, got {value!r}")
    if not 0.0 <= feed_override <= 150.0:
        raise JobError(Source(), f"feed_override must be in (0, 150] % (0 = 100 %), got {feed_override:g} %")
    if path_tolerance < 0.0:
        raise JobError(Source(), f"path_tolerance must be >= 0 m (0 = {DEFAULT_PATH_TOLERANCE} m), got {path_tolerance!r}")
    if scale < 0.0:
        raise JobError(Source(), f"scale must be > 0 (0 = 1), got {scale!r}")
    try:
        pl = Placement(mode=mode, scale=scale or 1.0, rotation=rotation,
                       translation=(float(offset[0]), float(offset[1])), margin=margin)
    except ValueError as exc:
        raise JobError(Source(), str(exc)) from exc
    return JobGoal(text=text, file=file, format=fmt, placement=pl,
                   feed_override=(feed_override or 100.0) / 100.0,
                   path_tolerance=path_tolerance or DEFAULT_PATH_TOLERANCE)


def limit_blends(job: Job, tolerance: float) -> Job:
    """``job`` with every G64 corner tolerance P at most ``tolerance`` m (None, the planner's
    choice, becomes ``tolerance``)."""
    items = []
    for it in job.items:
        if isinstance(it, (Line, Arc)) and it.blend.mode == "blend":
            p = tolerance if it.blend.p is None else min(it.blend.p, tolerance)
            it = replace(it, blend=replace(it.blend, p=p))
        items.append(it)
    return Job(tuple(items), job.start, job.format, job.name)


@dataclass(frozen=True)
class PreparedJob:
    """A goal's job placed in the workspace (``job``, blends limited to the goal's tolerance),
    its ``plan``, and the placement's ``scale``, ``rotation``, ``translation``."""

    goal: JobGoal
    job: Job
    plan: JobPlan
    scale: float
    rotation: float
    translation: Tuple[float, float]


def prepare_job(goal: JobGoal, workspace: Optional[Workspace] = None, model: Optional[PlantModel] = None,
                sample_period: float = 0.005, voltage_margin: float = 2.0) -> PreparedJob:
    """Read, parse, place and plan ``goal``'s job; :class:`JobError` (where, and what) if any step
    refuses it."""
    ws = workspace or Workspace()
    if goal.text:
        fmt = "gcode" if goal.format == "auto" else goal.format
        job = parse_job(goal.text, fmt, name="goal text")
    else:
        fmt = detect_format(goal.file) if goal.format == "auto" else goal.format
        job = parse_job(read_job_text(goal.file), fmt, name=goal.file)
    if not job.motions:
        raise JobError(Source(), "the job has no motion")
    placed = place_job(job, ws, goal.placement)
    limited = limit_blends(placed.job, goal.path_tolerance)
    try:
        plan = plan_job(limited, model, voltage_margin=voltage_margin, feed_override=goal.feed_override,
                        default_blend_tolerance=goal.path_tolerance, workspace=ws, sample_period=sample_period)
    except JobError:
        raise
    except ValueError as exc:  # the planned trajectory's own workspace check
        raise JobError(Source(), f"planning failed: {exc}") from exc
    return PreparedJob(goal, limited, plan, placed.scale, placed.rotation, placed.translation)


def approach_plan(start: Sequence[float], target: Sequence[float], workspace: Optional[Workspace] = None,
                  model: Optional[PlantModel] = None, sample_period: float = 0.005,
                  voltage_margin: float = 2.0) -> Optional[JobPlan]:
    """The plan of the tool-up rapid from ``start`` to ``target`` (m); None when they coincide;
    :class:`JobError` (element "approach") if the straight line leaves the safe workspace."""
    a = (float(start[0]), float(start[1]))
    b = (float(target[0]), float(target[1]))
    if math.hypot(b[0] - a[0], b[1] - a[1]) < APPROACH_MIN_LENGTH:
        return None
    where = Source(element="approach")
    line = Line(a, b, tool_down=False, rapid=True, feed=None, blend=EXACT_STOP, source=where)
    ws = workspace or Workspace()
    violations = ws.check_path(Job((line,), a).sample(2e-4).xy)
    if violations:
        v = violations[0]
        raise JobError(where, f"the straight approach from ({a[0]:.4f}, {a[1]:.4f}) m to the job's start "
                              f"({b[0]:.4f}, {b[1]:.4f}) m leaves the safe workspace ({v.constraint}); move the end "
                              "effector nearer first", constraint=v.constraint)
    return plan_job(Job((line,), a, name="approach"), model, voltage_margin=voltage_margin, workspace=ws,
                    sample_period=sample_period)


# ------------------------------------------------------------------------------ phases
class TimeMap:
    """tau(t) on [0, duration]: piece k from ``t[k]`` with tau ``tau[k]``, rate ``r[k]`` and rate
    change ``a[k]`` (1/s): tau = tau_k + r_k dt + a_k dt^2 / 2, tau' = r_k + a_k dt. tau is held
    in [tau_min, tau_max] (the phase's part of the plan)."""

    def __init__(self, t, tau, r, a, duration: float, tau_min: float, tau_max: float) -> None:
        self.t = [float(v) for v in t]
        self.rows = list(zip([float(v) for v in tau], [float(v) for v in r], [float(v) for v in a]))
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
    """What the generator runs: ``trajectory`` along ``plan`` under ``tmap`` (``kind``: approach,
    run, stop, resume); ``is_job``: on the job's plan (False: the approach's)."""

    kind: str
    plan: JobPlan
    tmap: TimeMap
    trajectory: Trajectory
    is_job: bool

    def tau(self, t: float) -> float:
        return self.tmap.tau(t)


def _phase(kind: str, plan: JobPlan, tmap: TimeMap, is_job: bool, sample_period: float) -> Phase:
    base = plan.trajectory
    if (tmap.duration == base.duration and len(tmap.rows) == 1 and tmap.rows[0] == (0.0, 1.0, 0.0)):
        traj = base  # the plan itself
    else:
        start = np.array(base.position_xy(tmap.tau(0.0)))
        traj = _build([_MappedSegment(base, tmap)], start, f"job {kind}", base.limits, base.workspace, sample_period)
    return Phase(kind, plan, tmap, traj, is_job)


def run_phase(plan: JobPlan, tau0: float, tau1: float, is_job: bool = True, sample_period: float = 0.005) -> Phase:
    """The plan from tau0 to tau1 (s, the plan at rest at both) at its own timing."""
    tmap = TimeMap([0.0], [tau0], [1.0], [0.0], tau1 - tau0, tau0, tau1)
    return _phase("run" if is_job else "approach", plan, tmap, is_job, sample_period)


def _ramp_ok(phase: Phase, model, bound: float) -> bool:
    n = RAMP_CHECK_POINTS
    times = np.linspace(0.0, phase.trajectory.duration, n)
    joints = (model or PlantModel()).joints
    f = [j.dead_zone for j in joints]
    u = max(float(np.max(np.abs(joint_voltages(phase.trajectory, times, model, friction_level=lv))))
            for lv in (f, [0.0, 0.0]))
    return u <= bound + RAMP_VOLTAGE_TOLERANCE


def stop_phase(plan: JobPlan, tau: float, rate: float, tau_max: float, is_job: bool, model=None,
               sample_period: float = 0.005) -> Phase:
    """Decelerate along ``plan`` from plan time ``tau`` (s) at rate ``rate`` (tau', 1 at the plan's
    own timing) to rest: tau' falls linearly to 0 over the shortest feasible ramp of
    :data:`RAMP_TIMES` (held at ``tau_max``, a planned rest, if it comes first)."""
    rate = max(float(rate), 0.0)
    phase = None
    for T in RAMP_TIMES:
        tmap = TimeMap([0.0], [tau], [rate], [-rate / T], T, tau, tau_max)
        phase = _phase("stop", plan, tmap, is_job, sample_period)
        if rate == 0.0 or _ramp_ok(phase, model, plan.voltage_bound):
            break
    return phase


def resume_phase(plan: JobPlan, tau: float, tau_max: float, model=None, sample_period: float = 0.005) -> Phase:
    """From rest at plan time ``tau`` (s) back onto the plan and on to ``tau_max`` (a planned
    rest): tau' rises linearly from 0 to 1 over the shortest feasible ramp of :data:`RAMP_TIMES`,
    then the plan at its own timing."""
    phase = None
    for T in RAMP_TIMES:
        ramp_end = tau + 0.5 * T
        if ramp_end >= tau_max:  # the ramp alone reaches the rest: tau'' = 2 (tau_max - tau) / T^2 ...
            T_end = math.sqrt(2.0 * (tau_max - tau) * T)
            tmap = TimeMap([0.0], [tau], [0.0], [1.0 / T], T_end, tau, tau_max)
        else:
            tmap = TimeMap([0.0, T], [tau, ramp_end], [0.0, 1.0], [1.0 / T, 0.0], T + (tau_max - ramp_end), tau,
                           tau_max)
        phase = _phase("resume", plan, tmap, True, sample_period)
        if _ramp_ok(phase, model, plan.voltage_bound):
            break
    return phase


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
    """The state of one job's run (module docstring). The caller (the node) asks for the
    phases in order (:meth:`first_phase`, :meth:`next_phase`, :meth:`stop`, :meth:`resume`), tells
    it the plan time reached (:meth:`due_events`), and feeds it the measurements
    (:meth:`add_samples`, :meth:`add_saturation`)."""

    def __init__(self, prepared: PreparedJob, approach: Optional[JobPlan], model=None,
                 sample_period: float = 0.005) -> None:
        self.prepared = prepared
        self.plan = prepared.plan
        self.job = prepared.job
        self.approach = approach
        self.model = model
        self.sample_period = sample_period
        stops = sorted({e.t for e in self.plan.events if e.kind == "stop" and isinstance(e.event, ProgramStop)
                        and 0.0 < e.t < self.plan.cycle_time})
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
        """The approach (if the end effector is not at the job's start), else the first run phase."""
        if self.approach is not None:
            return run_phase(self.approach, 0.0, self.approach.cycle_time, is_job=False, sample_period=self.sample_period)
        return self._run_chunk()

    def _run_chunk(self) -> Phase:
        return run_phase(self.plan, self.breaks[self.chunk], self.breaks[self.chunk + 1], True, self.sample_period)

    def next_phase(self, ended: Phase) -> Tuple[Optional[Phase], str]:
        """After ``ended`` came to its end: (the next phase, "") to go on, (None, "paused") at a
        program stop M0/M1 or after a pause's stop, (None, "settle") before a tool-down event
        (the caller waits until the end effector is in position at :meth:`rest_point`, then
        calls :meth:`resume`), (None, "done") at the job's end."""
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
        """The stop along the path from phase time t (s) of the running ``phase``."""
        tau, rate, _ = phase.tmap.state(t)
        return stop_phase(phase.plan, tau, rate, phase.tmap.tau_max, phase.is_job, self.model, self.sample_period)

    def resume(self, at_tau: float) -> Phase:
        """From rest at plan time ``at_tau`` (s: where the pause's stop ended, or a program stop)
        on to the next planned program stop or the end."""
        while self.chunk + 1 < len(self.breaks) - 1 and at_tau >= self.breaks[self.chunk + 1] - 1e-12:
            self.chunk += 1
        self._released.add(self.breaks[self.chunk])
        end = self.breaks[self.chunk + 1]
        if at_tau <= self.breaks[self.chunk] + 1e-12:
            return self._run_chunk()
        return resume_phase(self.plan, at_tau, end, self.model, self.sample_period)

    # plan time
    def due_events(self, tau: float) -> list:
        """The tool events planned at or before plan time ``tau`` (s) not yet returned, in order
        (those at an in-position wait only once :meth:`resume` has gone on from it)."""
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
        """The source (line/element) of what is drawn at plan time ``tau``."""
        k = bisect_right(self._iv_starts, tau) - 1
        if 0 <= k < len(self.plan.intervals):
            return self.plan.intervals[k].source
        return None

    def _tool_down(self, tau: np.ndarray) -> np.ndarray:
        k = np.clip(np.searchsorted(self._iv_starts, tau, side="right") - 1, 0, len(self._iv_starts) - 1)
        items = np.array([iv.item for iv in self.plan.intervals])[k]
        return np.array([bool(getattr(self.job.items[i], "tool_down", False)) for i in items.tolist()])

    # measurements
    def add_samples(self, xy: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """End-effector samples (N, 2) m measured at plan times ``tau`` (N,) s: their contour
        errors (N,) m, kept for the figures."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if xy.shape[0] == 0:
            return np.zeros(0)
        err = contour_error(xy, self.job)
        self._xy.append(xy)
        self._err.append(err)
        self._down.append(self._tool_down(np.asarray(tau, dtype=float)))
        self.last_error = float(err[-1])
        return err

    def add_saturation(self, stamp: float, saturated: bool) -> None:
        """One controller/state sample (stamp s, whether any joint was saturated): the interval
        since the previous sample counts as saturated when this one is."""
        if self._sat_last is not None and saturated and stamp > self._sat_last:
            self._sat_time += stamp - self._sat_last
        self._sat_last = stamp
        self._sat_samples += 1

    def measured_path(self) -> np.ndarray:
        return np.concatenate(self._xy) if self._xy else np.zeros((0, 2))

    def corners(self, tau_max: float) -> np.ndarray:
        """Programmed corners (K, 2) m between consecutive drawn motions reached by plan time
        ``tau_max`` (s) whose tangent turns by more than :data:`CORNER_TURN`."""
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


__all__ = ["DEFAULT_PATH_TOLERANCE", "JobExecution", "JobFigures", "JobGoal", "Phase", "PreparedJob", "RAMP_TIMES",
           "TimeMap", "approach_plan", "limit_blends", "make_goal", "prepare_job", "resume_phase", "run_phase",
           "stop_phase"]
