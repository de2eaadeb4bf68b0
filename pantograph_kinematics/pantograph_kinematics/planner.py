"""Time-optimal feed planning of a CNC job under the motors' voltage limits (issue 17 item 2).

Pure Python/numpy, no ROS import. Units: m, m/s, m/s^2, rad, V, s.

Model (report 4.3, :class:`pantograph_common.model.JointModel`): each joint follows
tau q_ddot + q_dot = K u, so along a path q(s) driven by s(t) the command of joint j is::

    u_j = [tau (q'_j s'' + q''_j s'^2) + q'_j s'] / K  +  sign(q'_j s') f_j

with q' = dq/ds, q'' = d^2q/ds^2 (rad/m, rad/m^2; from the inverse kinematics,
:func:`~pantograph_kinematics.differential.joint_references` with unit path speed), f_j the
friction offset while moving. The planner keeps |u_j| <= U = voltage_limit - voltage_margin for
every friction level in [0, dead_zone] (the model's friction curve falls from the dead zone at
rest to the Coulomb level at speed, so this holds whatever the speed), and the path speed
s' <= F x feed_override on feed moves (G0 rapids: the voltage limit only).

Method: an own phase-plane look-ahead in the TOPP-RA form (Pham & Pham 2018: a backward pass
of controllable sets, then a greedy forward pass) on a grid in s with piecewise-constant s''.
Hand-written rather than the ``toppra`` package because the back-EMF term q' s' is not linear
in (s'', s'^2), which toppra needs; here it is exact: with z_j = tau_j s'' + s' joint j's
constraint is linear in (z_j, x = s'^2), so at each (s, x) the admissible s'' interval, the
maximum velocity curve (closed form: a quadratic in s', linear in x when both tau are equal)
and the controllable sets (roots of a quadratic in s') are computed exactly, without
linearising. s'' is constant over each grid interval and the bound is checked at both of its
ends, a quarter and the middle.

Corners (job.Blend): a corner that is not tangent-continuous between two lines of G64 P is
rounded by a tangent circular arc whose distance from the corner is <= P (P None: the
``default_blend_tolerance``); the arc's tangent points stay within half of each line. G64 Q
merges runs of lines whose intermediate vertices lie within Q of the chord. Every other
tangent discontinuity (G61, G61.1, a corner at an arc, P = 0), every tool event, dwell and
program stop is an exact stop.

:func:`plan_job` returns a :class:`JobPlan`: the :class:`~pantograph_kinematics.paths.Trajectory`
(one curve segment per planned line/arc, its time law the planned s(t), exact between grid
points), the timed tool events, dwells and stops, the source line per time interval, the cycle
time and the plan's own lower bound on it. :func:`contour_error` is the distance from points to
the programmed path (issue 17 item 4).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import List, Optional, Sequence, Tuple

import numpy as np

from pantograph_common.model import JointModel, PlantModel, check_real

from .differential import joint_references
from .job import Arc, Dwell, Job, JobError, Line, Source, ToolEvent
from .paths.curves import _Arc, _Line
from .paths.time_law import PathLimits
from .paths.trajectory import Trajectory, _build
from .workspace import Workspace

#: Turn angle (rad) below which a junction counts as tangent-continuous.
TANGENT_TOLERANCE = 1e-6
_X_TINY = 1e-18  # (m/s)^2


@dataclass(frozen=True)
class TimedEvent:
    """Something that happens at time ``t`` (s) of the plan: a tool event, a dwell (``duration``
    s at rest from ``t``) or a program stop (the trajectory is at rest at ``t``; the executor
    pauses there). ``item``: the index in :attr:`Job.items`."""

    t: float
    item: int
    kind: str  # "tool", "dwell", "stop"
    event: object
    duration: float = 0.0


@dataclass(frozen=True)
class SourceInterval:
    """The job item (``item``, its ``source``) that is drawn from ``t_start`` to ``t_end`` (s)."""

    t_start: float
    t_end: float
    item: int
    source: Source


@dataclass(eq=False)
class JobPlan:
    """A planned job. ``trajectory``: what the trajectory generator runs (dwells are held in it);
    ``events``: tool events, dwells and stops at their times; ``intervals``: source line per time
    interval; ``cycle_time`` s (= trajectory.duration); ``lower_bound`` s: no profile within the
    same voltage, friction and feed limits on the same path can be faster (the time along a
    pointwise upper bound of every feasible s': the maximum velocity curve, the feed, and the
    reach from and to every stop under the extreme s'' the voltage allows in each interval).
    Grid arrays (N,): ``s`` m, ``sd`` m/s (s'), ``sdd`` (N-1,) m/s^2 per interval, ``t`` s
    (motion time: the trajectory's time less the dwells before the node).
    ``voltage_bound`` V: the planned |u| limit; ``segments``: the planned lines/arcs."""

    trajectory: Trajectory
    events: Tuple[TimedEvent, ...]
    intervals: Tuple[SourceInterval, ...]
    cycle_time: float
    lower_bound: float
    voltage_bound: float
    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray
    t: np.ndarray
    segments: Tuple[object, ...] = field(repr=False, default=())
    corner_deviation: float = 0.0

    def source_at(self, t: float) -> Optional[SourceInterval]:
        """The interval drawn at time t (s), None outside any motion."""
        starts = [iv.t_start for iv in self.intervals]
        k = int(np.searchsorted(starts, t, side="right")) - 1
        if 0 <= k < len(self.intervals) and t <= self.intervals[k].t_end:
            return self.intervals[k]
        return None


# ------------------------------------------------------------------------------ geometry
@dataclass
class _Piece:
    """One planned curve: a line or arc (paths.curves), the job item it comes from, its feed
    bound (m/s, inf for rapids), and whether the plan must stop at its end."""

    curve: object
    item: int
    source: Source
    vmax: float
    stop_after: bool
    kind: str  # "line", "arc", "blend"
    p0: np.ndarray = None
    p1: np.ndarray = None


def _unit(v):
    n = math.hypot(v[0], v[1])
    return (v[0] / n, v[1] / n)


def _tangent_end(m) -> Tuple[float, float]:
    return m.tangent(m.length)


def _turn(t0, t1) -> float:
    c = max(-1.0, min(1.0, t0[0] * t1[0] + t0[1] * t1[1]))
    return math.acos(c)


def _merge_collinear(run: List[Tuple[int, Line]], q: float) -> List[Tuple[int, Line]]:
    """G64 Q: greedily merge consecutive lines whose intermediate vertices lie within q of the chord."""
    out: List[Tuple[int, Line]] = []
    k = 0
    while k < len(run):
        m = k
        p0 = np.array(run[k][1].start)
        while m + 1 < len(run):
            cand_end = np.array(run[m + 1][1].end)
            d = cand_end - p0
            L = math.hypot(d[0], d[1])
            if L <= 0:
                break
            verts = np.array([run[i][1].end for i in range(k, m + 1)])
            dist = np.abs((verts[:, 0] - p0[0]) * d[1] - (verts[:, 1] - p0[1]) * d[0]) / L
            proj = ((verts - p0) @ d) / L
            if np.all(dist <= q) and np.all(proj > 0) and np.all(proj < L):
                m += 1
            else:
                break
        i0, first = run[k]
        if m > k:
            first = replace(first, end=run[m][1].end, blend=run[m][1].blend)
        out.append((i0, first))
        k = m + 1
    return out


def _pieces(job: Job, feed_override: float, default_blend: float) -> Tuple[List[_Piece], List[Tuple[int, object]], float]:
    """The planned curves in order and, per non-motion item, the piece index it follows."""
    # group motions into runs between non-motion items; Q-merge lines inside a run
    runs: List[List[Tuple[int, object]]] = [[]]
    after: List[Tuple[int, int, object]] = []  # (run index, item index, item)
    for i, it in enumerate(job.items):
        if isinstance(it, (Line, Arc)):
            runs[-1].append((i, it))
        else:
            after.append((len(runs) - 1, i, it))
            runs.append([])
    merged_runs = []
    for run in runs:
        out: List[Tuple[int, object]] = []
        k = 0
        while k < len(run):
            it = run[k][1]
            if isinstance(it, Line) and it.blend.mode == "blend" and it.blend.q:
                m = k
                while (m + 1 < len(run) and isinstance(run[m + 1][1], Line) and run[m + 1][1].blend.mode == "blend"
                       and run[m + 1][1].feed == it.feed and run[m + 1][1].rapid == it.rapid
                       and run[m + 1][1].tool_down == it.tool_down):
                    m += 1
                out += _merge_collinear(run[k:m + 1], it.blend.q)
                k = m + 1
            else:
                out.append(run[k])
                k += 1
        merged_runs.append(out)

    pieces: List[_Piece] = []
    events: List[Tuple[int, object]] = []
    max_dev = 0.0
    ev_k = 0
    for r, run in enumerate(merged_runs):
        # shrunken copies: lines may be shortened at their ends by blends
        starts = [np.array(m.start, dtype=float) for _, m in run]
        ends = [np.array(m.end, dtype=float) for _, m in run]
        blends: List[Optional[_Piece]] = [None] * len(run)
        stop: List[bool] = [True] * len(run)
        for k in range(len(run) - 1):
            (_ia, ma), (ib, mb) = run[k], run[k + 1]
            ta, tb = _tangent_end(ma), mb.tangent(0.0)
            theta = _turn(ta, tb)
            feed_a = math.inf if ma.rapid else ma.feed * feed_override
            if theta <= TANGENT_TOLERANCE:
                stop[k] = ma.blend.mode == "exact_stop"
                continue
            if ma.blend.mode != "blend" or not (isinstance(ma, Line) and isinstance(mb, Line)):
                continue  # exact stop at a corner
            p = ma.blend.p if ma.blend.p is not None else default_blend
            if p <= 0.0 or theta >= math.pi - 1e-6:
                continue
            half = 0.5 * theta
            # radius whose arc midpoint is p from the corner; tangent points within half of each line
            R = p / (1.0 / math.cos(half) - 1.0)
            d = R * math.tan(half)
            la = float(np.hypot(*(ends[k] - starts[k])))
            lb = float(np.hypot(*(ends[k + 1] - starts[k + 1])))
            dmax = 0.5 * min(ma.length, mb.length)
            dmax = min(dmax, la, lb)
            if d > dmax:
                d = dmax
                R = d / math.tan(half)
            if d <= 1e-9:
                continue
            corner = ends[k].copy()
            pa = corner - d * np.array(ta)
            pb = corner + d * np.array(tb)
            cross = ta[0] * tb[1] - ta[1] * tb[0]
            sign = 1.0 if cross > 0 else -1.0
            normal = np.array([-ta[1], ta[0]]) * sign
            center = pa + R * normal
            phi0 = math.atan2(pa[1] - center[1], pa[0] - center[0])
            arc = _Arc(center, R, phi0, sign, theta)
            max_dev = max(max_dev, R * (1.0 / math.cos(half) - 1.0))
            ends[k] = pa
            starts[k + 1] = pb
            vmax = min(feed_a, math.inf if mb.rapid else mb.feed * feed_override)
            blends[k] = _Piece(arc, ib, mb.source, vmax, False, "blend", pa, pb)
            stop[k] = False
        for k, (i, m) in enumerate(run):
            vmax = math.inf if m.rapid else m.feed * feed_override
            if isinstance(m, Line):
                curve = _Line(starts[k], ends[k])
                kind = "line"
            else:
                curve = _Arc(m.center, m.radius, m.start_angle, math.copysign(1.0, m.sweep), m.sweep)
                kind = "arc"
            last = k == len(run) - 1
            if curve.length > 1e-12:
                pieces.append(_Piece(curve, i, m.source, vmax, stop[k] or last, kind, starts[k], ends[k]))
            elif pieces and (stop[k] or last):
                pieces[-1].stop_after = True
            if blends[k] is not None:
                pieces.append(blends[k])
        while ev_k < len(after) and after[ev_k][0] == r:
            events.append((len(pieces), after[ev_k][1], after[ev_k][2]))
            ev_k += 1
    return pieces, events, max_dev



class _PlannedSegment:
    """The whole planned motion as one trajectory segment: constant-s'' phases over the job's
    exact lines and arcs (and dwells at rest). Phase k starts at ``t0[k]`` (s) on piece
    ``piece[k]`` at arc length ``s0[k]`` (m) with speed ``v0[k]`` (m/s) and s'' ``a[k]``
    (m/s^2). Pieces: ``kind`` 0 line (``p0`` + s ``u``) or 1 arc (``center``, ``radius``, angle
    ``phi0`` + ``sign`` s / radius). Vectorised over times; :meth:`position_at` in Python floats."""

    def __init__(self, curves, t0, piece, s0, v0, a, lengths, duration):
        self.duration = float(duration)
        self.t0 = np.asarray(t0, dtype=float)
        self.piece = np.asarray(piece, dtype=int)
        self.s0 = np.asarray(s0, dtype=float)
        self.v0 = np.asarray(v0, dtype=float)
        self.a = np.asarray(a, dtype=float)
        self.smax = np.asarray(lengths, dtype=float)[self.piece]
        n = len(curves)
        self.kind = np.zeros(n, dtype=int)
        self.p0 = np.zeros((n, 2))
        self.u = np.zeros((n, 2))
        self.center = np.zeros((n, 2))
        self.radius = np.ones(n)
        self.phi0 = np.zeros(n)
        self.sign = np.ones(n)
        for i, c in enumerate(curves):
            if isinstance(c, _Arc):
                self.kind[i] = 1
                self.center[i], self.radius[i], self.phi0[i], self.sign[i] = c.center, c.radius, c.phi0, c.sign
            else:
                self.p0[i], self.u[i] = c.p0, c.u
        self._curves = list(curves)
        self._t0_list = self.t0.tolist()
        self._rows = list(zip(self.piece.tolist(), self.s0.tolist(), self.v0.tolist(), self.a.tolist(),
                              self.smax.tolist()))

    def position_at(self, tau: float) -> Tuple[float, float]:
        from bisect import bisect_right
        tau = min(max(tau, 0.0), self.duration)
        k = min(max(bisect_right(self._t0_list, tau) - 1, 0), len(self._rows) - 1)
        pc, s0, v0, a, smax = self._rows[k]
        dt = tau - self._t0_list[k]
        s = min(max(s0 + dt * (v0 + 0.5 * a * dt), 0.0), smax)
        return self._curves[pc].point(s)

    def eval(self, tau: np.ndarray):
        tau = np.clip(np.asarray(tau, dtype=float), 0.0, self.duration)
        k = np.clip(np.searchsorted(self.t0, tau, side="right") - 1, 0, self.t0.size - 1)
        dt = tau - self.t0[k]
        v0, a = self.v0[k], self.a[k]
        s = np.clip(self.s0[k] + dt * (v0 + 0.5 * a * dt), 0.0, self.smax[k])
        sd = v0 + a * dt
        pc = self.piece[k]
        arc = self.kind[pc] == 1
        # lines
        pos = self.p0[pc] + s[:, None] * self.u[pc]
        d1 = self.u[pc].copy()
        d2 = np.zeros_like(pos)
        if np.any(arc):
            R = self.radius[pc[arc]]
            sg = self.sign[pc[arc]]
            phi = self.phi0[pc[arc]] + sg * s[arc] / R
            c, sn = np.cos(phi), np.sin(phi)
            pos[arc] = self.center[pc[arc]] + R[:, None] * np.stack([c, sn], -1)
            d1[arc] = sg[:, None] * np.stack([-sn, c], -1)
            d2[arc] = -np.stack([c, sn], -1) / R[:, None]
        vel = d1 * sd[:, None]
        acc = d2 * (sd * sd)[:, None] + d1 * a[:, None]
        return pos, vel, acc


# ------------------------------------------------------------------------------ the plan
def _check_model(model) -> Tuple[JointModel, JointModel]:
    if isinstance(model, PlantModel):
        return model.joints
    if isinstance(model, JointModel):
        return (model, model)
    raise ValueError(f"model must be a PlantModel or JointModel, got {type(model).__name__}")


#: Largest turn of the tangent (rad) within one grid interval on an arc: the joint derivatives
#: change with the direction, so a small blend arc needs many intervals although it is short.
ARC_ANGLE_STEP = 0.02


def _intervals(curve, ds: float) -> int:
    n = max(2, int(math.ceil(curve.length / ds)))
    if isinstance(curve, _Arc):
        n = max(n, int(math.ceil(curve.length / curve.radius / ARC_ANGLE_STEP)))
    return n


def _grid(pieces: Sequence[_Piece], ds: float):
    """Grid points per piece: (piece index per interval, s within piece at both ends, global s)."""
    seg_idx, s_loc0, s_loc1 = [], [], []
    for k, pc in enumerate(pieces):
        L = pc.curve.length
        n = _intervals(pc.curve, ds)
        e = np.linspace(0.0, L, n + 1)
        seg_idx.append(np.full(n, k))
        s_loc0.append(e[:-1])
        s_loc1.append(e[1:])
    return np.concatenate(seg_idx), np.concatenate(s_loc0), np.concatenate(s_loc1)


def _eval_curves(pieces, seg_idx, s_loc):
    pos = np.empty((s_loc.size, 2))
    d1 = np.empty_like(pos)
    d2 = np.empty_like(pos)
    # seg_idx is sorted (pieces in order): one slice per piece
    ks = np.arange(len(pieces))
    lo_i = np.searchsorted(seg_idx, ks, side="left")
    hi_i = np.searchsorted(seg_idx, ks, side="right")
    for k, a0, a1 in zip(ks.tolist(), lo_i.tolist(), hi_i.tolist()):
        if a1 > a0:
            p_, a_, b_ = pieces[k].curve.eval(s_loc[a0:a1])
            pos[a0:a1], d1[a0:a1], d2[a0:a1] = p_, a_, b_
    return pos, d1, d2


def _bounds(p: np.ndarray, pp: np.ndarray, joints, U: float, ds: float):
    """Per point and joint: tau (s) and the bounds [lo, hi] (V times K) on
    tau (p s'' + pp s'^2) + p s' that keep |u| <= U for every friction level in [0, dead_zone]
    (the friction's sign is the joint velocity's where it cannot change within ``ds``)."""
    K = np.array([j.gain for j in joints])
    tau = np.array([j.time_constant for j in joints])
    f = np.array([j.dead_zone for j in joints])
    if np.any(f >= U):
        raise ValueError(f"friction level {f.max()} V leaves no voltage below the bound {U} V")
    # sign of the joint velocity known where it cannot change within one grid step
    definite = np.abs(p) > 2.0 * np.abs(pp) * ds + 1e-12
    sg = np.where(definite, np.sign(p), 0.0)
    lo = np.where(sg > 0, -U, np.where(sg < 0, -U + f, -U + f)) * K
    hi = np.where(sg > 0, U - f, np.where(sg < 0, U, U - f)) * K
    return tau, lo, hi


def plan_job(job: Job, model=None, *, voltage_margin: float = 2.0, feed_override: float = 1.0,
             grid_spacing: float = 5e-4, default_blend_tolerance: float = 1e-4,
             workspace: Optional[Workspace] = None, sample_period: float = 0.01,
             max_refinements: int = 30, refine_factor: float = 0.9) -> JobPlan:
    """The time-optimal plan of ``job`` (module docstring) for the plant ``model``
    (:class:`PlantModel`, or one :class:`JointModel` for both joints; default the identified
    model). ``voltage_margin`` V kept free below each joint's voltage limit for the feedback;
    ``feed_override`` in [0, 1.5] scales every programmed F (not the rapids); ``grid_spacing`` m
    of the phase-plane grid (at least two intervals per curve); ``default_blend_tolerance`` m:
    the corner tolerance of G64 without P; ``workspace`` (default the safe workspace) and
    ``sample_period`` s go to the :class:`Trajectory`. Where the bound fails at an interval's
    end after the passes, the faster node's bound is multiplied by ``refine_factor`` and the
    passes rerun, at most ``max_refinements`` times. Raises ValueError / JobError for bad
    arguments, an empty job, a path through a singular configuration, or a bound not kept."""
    if model is None:
        model = PlantModel()
    joints = _check_model(model)
    voltage_margin = check_real("voltage_margin", voltage_margin, low=0.0)
    feed_override = check_real("feed_override", feed_override, low=0.0, high=1.5, low_open=True)
    grid_spacing = check_real("grid_spacing", grid_spacing, low=0.0, low_open=True)
    default_blend_tolerance = check_real("default_blend_tolerance", default_blend_tolerance, low=0.0)
    if isinstance(max_refinements, bool) or not isinstance(max_refinements, int) or max_refinements < 1:
        raise ValueError(f"max_refinements must be an integer >= 1, got {max_refinements!r}")
    refine_factor = check_real("refine_factor", refine_factor, low=0.0, high=1.0, low_open=True, high_open=True)
    if not isinstance(job, Job):
        raise ValueError(f"job must be a Job, got {type(job).__name__}")
    U = min(j.voltage_limit for j in joints) - voltage_margin
    if U <= 0:
        raise ValueError(f"voltage_margin {voltage_margin} V leaves no voltage (limit {min(j.voltage_limit for j in joints)} V)")
    ws = workspace or Workspace()
    if not job.motions:
        raise JobError(Source(), "job has no motion to plan")

    pieces, ev_after, corner_dev = _pieces(job, feed_override, default_blend_tolerance)
    seg, s0l, s1l = _grid(pieces, grid_spacing)
    n_int = seg.size
    # node k (0..n_int) sits at the left end of interval k; node n_int is the end of the last one.
    # Constraints of interval k are evaluated at its left node with its own curve.
    lengths = s1l - s0l
    s_nodes = np.concatenate([[0.0], np.cumsum(lengths)])
    pos, d1, d2 = _eval_curves(pieces, seg, s0l)
    try:
        _, p, pp = joint_references(pos, d1, d2, ws.linkage)
    except ValueError as exc:
        raise JobError(Source(), f"path passes a singular configuration: {exc}") from exc
    # right end of each interval (same curve): for the maximum velocity curve at the nodes
    pos_r, d1_r, d2_r = _eval_curves(pieces, seg, s1l)
    _, p_r, pp_r = joint_references(pos_r, d1_r, d2_r, ws.linkage)

    tau, lo, hi = _bounds(p, pp, joints, U, grid_spacing)
    _, lo_r, hi_r = _bounds(p_r, pp_r, joints, U, grid_spacing)
    vfeed = np.array([pieces[k].vmax for k in seg])

    def mvc(p, pp, lo, hi):
        # two joints: w_j = p_j z + tau_j pp_j x, z = tau s'' + s' (same tau) -> exact pair test.
        # general: intervals in a from each joint, intersection non-empty; linear in x.
        c1, c2 = tau[0] * p[:, 0], tau[1] * p[:, 1]
        g1, g2 = tau[0] * pp[:, 0], tau[1] * pp[:, 1]
        m1, m2 = 0.5 * (lo[:, 0] + hi[:, 0]), 0.5 * (lo[:, 1] + hi[:, 1])
        h1, h2 = 0.5 * (hi[:, 0] - lo[:, 0]), 0.5 * (hi[:, 1] - lo[:, 1])
        # a-interval of joint j: c_j a in [lo_j - g_j x - p_j r, hi_j - ...]; with equal tau the
        # r terms cancel in the pair test; for unequal tau, bound by the sqrt term below.
        # D(x) = (m1 - g1 x) c2 - (m2 - g2 x) c1 + r (p2 c1 - p1 c2)
        d0 = m1 * c2 - m2 * c1
        dx = -g1 * c2 + g2 * c1
        dr = p[:, 1] * c1 - p[:, 0] * c2
        W = h1 * np.abs(c2) + h2 * np.abs(c1)
        # largest x >= 0 with |d0 + dx x + dr sqrt(x)| <= W: solve in r = sqrt(x)
        r_max = np.full(p.shape[0], np.inf)
        for sgn in (1.0, -1.0):  # sgn (d0 + dr r + dx r^2) <= W
            a, b, c = sgn * dx, sgn * dr, sgn * d0 - W
            r_max = np.minimum(r_max, _first_root(a, b, c))
        return r_max * r_max

    x_mvc = np.minimum(mvc(p, pp, lo, hi), vfeed ** 2)
    x_mvc_r = np.minimum(mvc(p_r, pp_r, lo_r, hi_r), vfeed ** 2)
    # node bounds: node k is the left of interval k and the right of interval k-1
    node_max = np.empty(n_int + 1)
    node_max[:-1] = x_mvc
    node_max[-1] = x_mvc_r[-1]
    node_max[1:-1] = np.minimum(node_max[1:-1], x_mvc_r[:-1])
    # stops
    ends_at = np.cumsum([_intervals(pc.curve, grid_spacing) for pc in pieces])
    node_max[0] = 0.0
    node_max[-1] = 0.0
    for k, pc in enumerate(pieces):
        if pc.stop_after:
            node_max[ends_at[k]] = 0.0
    for k_piece, _, _ in ev_after:  # events are at rest
        if k_piece > 0:
            node_max[ends_at[k_piece - 1]] = 0.0
    node_max = np.maximum(node_max, 0.0)

    # per interval and joint j: lo_j <= p_j z_j + g_j x <= hi_j with z_j = tau_j s'' + s',
    # x = s'^2, g_j = tau_j q''_j: z_j in [zlo_j + zx_j x, zhi_j + zx_j x]
    g = pp * tau
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / p
    # for p_j > 0: z >= (lo - g x)/p, z <= (hi - g x)/p ; p_j < 0 swapped
    pos_p = p > 0
    zlo_c = np.where(pos_p, lo * inv, hi * inv)
    zhi_c = np.where(pos_p, hi * inv, lo * inv)
    zx = -g * inv  # slope in x of both
    zlo_c, zhi_c, zx = zlo_c.tolist(), zhi_c.tolist(), zx.tolist()
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_r = 1.0 / p_r
        zlo_r = np.where(p_r > 0, lo_r * inv_r, hi_r * inv_r).tolist()
        zhi_r = np.where(p_r > 0, hi_r * inv_r, lo_r * inv_r).tolist()
        zx_r = (-(pp_r * tau) * inv_r).tolist()
    tau_l = [float(tau[0]), float(tau[1])]
    ds_list = lengths.tolist()

    def _a_bounds(zlo_k, zhi_k, zx_k, x: float) -> Tuple[float, float]:
        # joint j: tau_j s'' + s' in [zlo_j + zx_j x, zhi_j + zx_j x] (x = s'^2)
        r = math.sqrt(x) if x > 0 else 0.0
        al, ah = -math.inf, math.inf
        for j in (0, 1):
            a, b, sl = zlo_k[j], zhi_k[j], zx_k[j]
            if math.isfinite(sl) and math.isfinite(a):
                al = max(al, (a + sl * x - r) / tau_l[j])
                ah = min(ah, (b + sl * x - r) / tau_l[j])
        return al, ah

    def a_range(k: int, x: float) -> Tuple[float, float]:
        """Admissible s'' at the left node of interval k for s'^2 = x."""
        return _a_bounds(zlo_c[k], zhi_c[k], zx[k], x)

    def a_right(k: int, y: float) -> Tuple[float, float]:
        """Admissible s'' at the right node of interval k (its own curve) for s'^2 = y."""
        return _a_bounds(zlo_r[k], zhi_r[k], zx_r[k], y)

    # inside an interval (s'' constant, s'^2 linear in s) s' = sqrt(s'^2) is concave: the
    # back-EMF term bulges above the chord between the two ends (at most a quarter of its end
    # value from rest), so the bound is also checked at 1/4 and 1/2 of the interval with the
    # joint derivatives interpolated linearly between its ends and the tighter friction band
    kw_l = [(pl_, gl_) for pl_, gl_ in zip(p.tolist(), (pp * tau).tolist())]
    kw_r = [(pr_, gr_) for pr_, gr_ in zip(p_r.tolist(), (pp_r * tau).tolist())]
    band = list(zip(np.maximum(lo, lo_r).tolist(), np.minimum(hi, hi_r).tolist()))

    def right_ok(k: int, a: float, y: float) -> bool:
        al, ah = a_right(k, y)
        if not (al - 1e-9 * abs(al) - 1e-12 <= a <= ah + 1e-9 * abs(ah) + 1e-12):
            return False
        (p0_, g0_), (p1_, g1_) = kw_l[k], kw_r[k]
        lo_b, hi_b = band[k]
        x0 = y - 2.0 * ds_list[k] * a
        for frac in (0.25, 0.5):
            pj = [p0_[j] + frac * (p1_[j] - p0_[j]) for j in (0, 1)]
            gj = [g0_[j] + frac * (g1_[j] - g0_[j]) for j in (0, 1)]
            xm = max(x0 + frac * (y - x0), 0.0)
            rm = math.sqrt(xm)
            for j in (0, 1):
                kw = pj[j] * (tau_l[j] * a + rm) + gj[j] * xm
                tol = 1e-9 * (hi_b[j] - lo_b[j])
                if kw > hi_b[j] + tol or kw < lo_b[j] - tol:
                    return False
        return True

    def passes(nm):
        # backward pass: controllable sets K_k (largest x at node k from which the end is reachable)
        Kc = [0.0] * (n_int + 1)
        Kc[n_int] = nm[n_int]
        for k in range(n_int - 1, -1, -1):
            target = Kc[k + 1]
            two_ds = 2.0 * ds_list[k]
            # largest x <= nm[k] with x + 2 ds a_lo(x) <= target
            xb = nm[k]
            if xb > 0.0:
                lo_x, _ = a_range(k, xb)
                if xb + two_ds * lo_x > target:
                    xb = _largest_controllable(target, two_ds, tau_l, zlo_c[k], zx[k], xb)
                # the deceleration must also be admissible at the right node (arriving at target)
                a_lo_r, _ = a_right(k, target)
                if math.isfinite(a_lo_r):
                    xb = min(xb, target - two_ds * a_lo_r)
            Kc[k] = max(xb, 0.0)
        # forward pass: the largest admissible s'' that stays controllable
        x = [0.0] * (n_int + 1)
        acc = [0.0] * n_int
        for k in range(n_int):
            two_ds = 2.0 * ds_list[k]
            a_lo, a_hi = a_range(k, x[k])
            a = min(a_hi, (Kc[k + 1] - x[k]) / two_ds)
            xn = x[k] + two_ds * a
            if xn > 0.0 and not right_ok(k, a, xn):
                # not admissible at the right node: the largest admissible a below (a scan of
                # [a_floor, a], then bisection between the first admissible value and the one above)
                a_floor = max(a_lo, -x[k] / two_ds)
                prev = a
                found = None
                for i in range(1, 33):
                    cand = a - (a - a_floor) * i / 32.0
                    if right_ok(k, cand, x[k] + two_ds * cand):
                        found = cand
                        break
                    prev = cand
                if found is not None:
                    good, bad_a = found, prev
                    for _ in range(30):
                        mid = 0.5 * (good + bad_a)
                        if right_ok(k, mid, x[k] + two_ds * mid):
                            good = mid
                        else:
                            bad_a = mid
                    a = good
                    xn = x[k] + two_ds * a
            if xn < 0.0:
                xn = 0.0
                a = -x[k] / two_ds
            x[k + 1] = xn
            acc[k] = a
        return np.array(x), np.array(acc)

    def envelope_time(nm) -> float:
        """The plan's lower bound on the cycle time: the time along E(s), an upper bound of every
        feasible s'^2 -- the maximum velocity curve with the feed bound (nm, zero at the stops),
        and the reach forward from each stop (backward to each stop) under the largest (smallest)
        s'' the voltage allows at either end of each interval, for s'^2 at both ends of the step
        (the comparison principle: a profile that touched E would have to grow faster than E)."""
        fwd = list(nm)
        for k in range(n_int):
            e = fwd[k]
            two_ds = 2.0 * ds_list[k]
            a = max(a_range(k, e)[1], a_right(k, min(e, nm[k + 1]))[1])
            e1 = min(e + two_ds * max(a, 0.0), nm[k + 1])
            a = max(a, a_range(k, min(e1, nm[k]))[1], a_right(k, e1)[1])
            fwd[k + 1] = min(fwd[k + 1], e + two_ds * max(a, 0.0))
        bwd = list(nm)
        for k in range(n_int - 1, -1, -1):
            e = bwd[k + 1]
            two_ds = 2.0 * ds_list[k]
            a = min(a_right(k, e)[0], a_range(k, min(e, nm[k]))[0])
            e0 = min(e - two_ds * min(a, 0.0), nm[k])
            a = min(a, a_range(k, e0)[0], a_right(k, min(e0, nm[k + 1]))[0])
            bwd[k] = min(bwd[k], e - two_ds * min(a, 0.0))
        # within an interval s'' <= the bound used for the step, so s'^2 stays below the chord
        # of E: at least the constant-s'' time 2 ds / (sqrt(E_k) + sqrt(E_k+1))
        env = np.sqrt(np.maximum(np.minimum(np.array(fwd), np.array(bwd)), 0.0))
        return float(np.sum(2.0 * lengths / np.maximum(env[:-1] + env[1:], 1e-300)))

    # The constraints hold at each interval's left node by construction; with s'' constant over
    # the interval they are checked again at its right node (where s' has changed: back-EMF),
    # and where one is violated the faster node's bound is lowered and the passes rerun.
    nm_work = node_max.copy()
    for _ in range(max_refinements):
        xs, sdd = passes(nm_work.tolist())
        kw = p_r * (tau[None, :] * sdd[:, None] + np.sqrt(np.maximum(xs[1:], 0.0))[:, None]) + (tau * pp_r) * xs[1:, None]
        tol = 1e-6 * (hi_r - lo_r)
        bad = np.any((kw > hi_r + tol) | (kw < lo_r - tol), axis=1)
        if not np.any(bad):
            break
        k_bad = np.nonzero(bad)[0]
        node = np.where(xs[k_bad] >= xs[k_bad + 1], k_bad, k_bad + 1)
        nm_work[node] = np.minimum(nm_work[node], refine_factor * xs[node])
    else:
        k = int(np.nonzero(bad)[0][0])
        raise JobError(pieces[int(seg[k])].source, f"planner could not keep |u| <= {U:g} V at the end of grid "
                       f"interval {k} after {max_refinements} refinements (try a finer grid_spacing)")
    sd = np.sqrt(np.maximum(xs, 0.0))
    denom = sd[:-1] + sd[1:]
    if np.any(denom <= 0):
        raise JobError(Source(), "planner could not start an interval from rest (grid too coarse)")
    dt = 2.0 * lengths / denom
    # lower bound: envelope of mvc and the reach from each stop with the largest acceleration
    lower = envelope_time(node_max.tolist())

    # the timeline: motion phases of the grid, dwells inserted (at rest) where the job has them
    t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
    curves = [pc.curve for pc in pieces]
    ph_t, ph_piece, ph_s0, ph_v0, ph_a = [], [], [], [], []
    intervals: List[SourceInterval] = []
    timed: List[TimedEvent] = []
    t_shift = 0.0
    ev_iter = 0
    first = 0
    lengths_pc = [pc.curve.length for pc in pieces]

    def events_before(kp, t_here, t_shift, ev_iter):
        while ev_iter < len(ev_after) and ev_after[ev_iter][0] == kp:
            _, ii, it = ev_after[ev_iter]
            if isinstance(it, Dwell):
                at = max(kp - 1, 0)
                s_at = lengths_pc[at] if kp > 0 else 0.0
                ph_t.append(np.array([t_here]))
                ph_piece.append(np.array([at]))
                ph_s0.append(np.array([s_at]))
                ph_v0.append(np.zeros(1))
                ph_a.append(np.zeros(1))
                timed.append(TimedEvent(t_here, ii, "dwell", it, float(it.seconds)))
                t_here += float(it.seconds)
                t_shift += float(it.seconds)
            else:
                timed.append(TimedEvent(t_here, ii, "tool" if isinstance(it, ToolEvent) else "stop", it))
            ev_iter += 1
        return t_shift, ev_iter

    for kp, pc in enumerate(pieces):
        t_shift, ev_iter = events_before(kp, float(t_nodes[first] + t_shift), t_shift, ev_iter)
        last = int(ends_at[kp])
        ph_t.append(t_nodes[first:last] + t_shift)
        ph_piece.append(np.full(last - first, kp))
        ph_s0.append(s0l[first:last])
        ph_v0.append(sd[first:last])
        ph_a.append(sdd[first:last])
        ta, tb = float(t_nodes[first] + t_shift), float(t_nodes[last] + t_shift)
        if intervals and intervals[-1].item == pc.item:
            iv = intervals[-1]
            intervals[-1] = SourceInterval(iv.t_start, tb, iv.item, iv.source)
        else:
            intervals.append(SourceInterval(ta, tb, pc.item, pc.source))
        first = last
    t_shift, ev_iter = events_before(len(pieces), float(t_nodes[-1] + t_shift), t_shift, ev_iter)
    total = float(t_nodes[-1] + t_shift)
    segment = _PlannedSegment(curves, np.concatenate(ph_t), np.concatenate(ph_piece), np.concatenate(ph_s0),
                              np.concatenate(ph_v0), np.concatenate(ph_a), lengths_pc, total)
    segments = [segment]
    vmax = float(np.max(sd)) if sd.size else 0.0
    a_cart = _peak_cartesian_acceleration(pieces, seg, s0l, sd, sdd)
    limits = PathLimits(max_velocity=max(vmax, 1e-6), max_acceleration=max(a_cart, 1e-6))
    start = np.asarray(pieces[0].curve.eval(np.zeros(1))[0][0], dtype=float)
    traj = _build(segments, start, "job", limits, ws, sample_period)
    dwell_total = sum(e.duration for e in timed if e.kind == "dwell")
    return JobPlan(trajectory=traj, events=tuple(timed), intervals=tuple(intervals),
                   cycle_time=float(traj.duration), lower_bound=float(lower + dwell_total),
                   voltage_bound=float(U), s=s_nodes, sd=sd, sdd=sdd, t=t_nodes,
                   segments=tuple(pc.curve for pc in pieces), corner_deviation=float(corner_dev))


def _first_root(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest r >= 0 at which a r^2 + b r + c turns positive, given c <= 0 (feasible at
    r = 0); inf where it stays <= 0 for all r >= 0 (vectorised, cancellation-free forms)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4.0 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        # a > 0: roots r- <= 0 <= r+ ; r+ = -2c / (b + sq) (b >= 0) or (-b + sq) / (2a) (b < 0)
        r_pos = np.where(b >= 0, -2.0 * c / (b + sq), (-b + sq) / (2.0 * a))
        # a < 0: positive only between two positive roots (b > 0, disc > 0): the smaller one,
        # -2c / (b + sq) (the cancellation-free form of (-b + sq) / (2a))
        r_neg = np.where((disc > 0) & (b > 0), -2.0 * c / (b + sq), np.inf)
        # a == 0: b r + c
        r_lin = np.where(b > 0, -c / b, np.inf)
    out = np.where(a > 0, r_pos, np.where(a < 0, r_neg, r_lin))
    out = np.where(np.isnan(out), np.inf, out)
    out = np.where(c > 0, 0.0, out)
    return np.maximum(out, 0.0)


def _largest_controllable(target, two_ds, tau, zlo, zx, xmax) -> float:
    """Largest x in [0, xmax] with x + two_ds a_lo(x) <= target, where
    a_lo = max_j (zlo_j + zx_j x - sqrt x) / tau_j.

    Each h_j(x) = x + (two_ds/tau_j)(zlo_j + zx_j x - sqrt x) is convex with h_j(0) <= target,
    so the answer is the smallest of the upper roots of h_j = target (a quadratic in sqrt x)."""
    best = xmax
    for j in (0, 1):
        c_ = two_ds / tau[j]
        a0, sl = zlo[j], zx[j]
        if not (math.isfinite(a0) and math.isfinite(sl)):
            continue
        A = 1.0 + c_ * sl
        B = -c_
        C = c_ * a0 - target
        if C > 0:
            return 0.0
        if A <= 0:
            continue
        disc = B * B - 4 * A * C
        r = (-B + math.sqrt(max(disc, 0.0))) / (2 * A)
        best = min(best, r * r)
    return best


def _peak_cartesian_acceleration(pieces, seg, s0l, sd, sdd) -> float:
    pos, d1, d2 = _eval_curves(pieces, seg, s0l)
    v2 = sd[:-1] ** 2
    acc = d1 * sdd[:, None] + d2 * v2[:, None]
    return float(np.max(np.hypot(acc[:, 0], acc[:, 1]))) if acc.size else 0.0


# ------------------------------------------------------------------------------ evaluation
def joint_voltages(plan_or_traj, times, model=None, friction_level: Optional[Sequence[float]] = None) -> np.ndarray:
    """The commands u (N, 2) V that the model needs to follow the plan's trajectory at ``times``
    (s): u_j = (tau qdd_j + qd_j) / K + sign(qd_j) f_j with f_j = ``friction_level`` (V per joint;
    default each joint's dead zone, the friction curve's largest value)."""
    traj = plan_or_traj.trajectory if isinstance(plan_or_traj, JobPlan) else plan_or_traj
    joints = _check_model(model if model is not None else PlantModel())
    smp = traj.sample_many(times)
    K = np.array([j.gain for j in joints])
    tau = np.array([j.time_constant for j in joints])
    f = np.array(friction_level if friction_level is not None else [j.dead_zone for j in joints], dtype=float)
    return (tau * smp.qdd + smp.qd) / K + np.sign(smp.qd) * f


def contour_error(points, job: Job, *, tool_down_only: bool = False, chunk: int = 4096) -> np.ndarray:
    """Distance (m), shape (N,), from each point (N, 2) m to the programmed path of ``job``: the
    nearest point on any of its lines and exact arcs (``tool_down_only``: the drawn motions
    only). Vectorised over points; memory O(chunk)."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {pts.shape}")
    motions = [m for m in job.motions if (m.tool_down or not tool_down_only)]
    if not motions:
        raise ValueError("job has no motion to measure against")
    lines = [m for m in motions if isinstance(m, Line)]
    arcs = [m for m in motions if isinstance(m, Arc)]
    out = np.empty(pts.shape[0])
    if lines:
        A = np.array([m.start for m in lines])
        B = np.array([m.end for m in lines])
        AB = B - A
        L2 = np.maximum(np.sum(AB * AB, axis=1), 1e-300)
    if arcs:
        C = np.array([m.center for m in arcs])
        R = np.array([m.radius for m in arcs])
        a0 = np.array([m.start_angle for m in arcs])
        sw = np.array([m.sweep for m in arcs])
        sgn = np.sign(sw)
        E0 = np.array([m.start for m in arcs])
        E1 = np.array([m.end for m in arcs])
    step = max(1, int(chunk // max(1, len(motions)) or 1))
    for i in range(0, pts.shape[0], step):
        P = pts[i:i + step]
        best = np.full(P.shape[0], np.inf)
        if lines:
            t = np.clip(((P[:, None, 0] - A[None, :, 0]) * AB[None, :, 0]
                         + (P[:, None, 1] - A[None, :, 1]) * AB[None, :, 1]) / L2[None, :], 0.0, 1.0)
            dx = P[:, None, 0] - (A[None, :, 0] + t * AB[None, :, 0])
            dy = P[:, None, 1] - (A[None, :, 1] + t * AB[None, :, 1])
            best = np.minimum(best, np.min(np.hypot(dx, dy), axis=1))
        if arcs:
            rx = P[:, None, 0] - C[None, :, 0]
            ry = P[:, None, 1] - C[None, :, 1]
            rho = np.hypot(rx, ry)
            phi = np.arctan2(ry, rx)
            rel = np.mod((phi - a0[None, :]) * sgn[None, :], 2.0 * math.pi)
            inside = (rel <= np.abs(sw)[None, :]) | (np.abs(sw)[None, :] >= 2.0 * math.pi - 1e-12)
            d_in = np.abs(rho - R[None, :])
            d0 = np.hypot(P[:, None, 0] - E0[None, :, 0], P[:, None, 1] - E0[None, :, 1])
            d1 = np.hypot(P[:, None, 0] - E1[None, :, 0], P[:, None, 1] - E1[None, :, 1])
            d = np.where(inside, d_in, np.minimum(d0, d1))
            best = np.minimum(best, np.min(d, axis=1))
        out[i:i + step] = best
    return out


__all__ = ["JobPlan", "SourceInterval", "TimedEvent", "TANGENT_TOLERANCE", "contour_error", "joint_voltages",
           "plan_job"]
