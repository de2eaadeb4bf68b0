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

Corners are blended or exact stops as :mod:`.plan_geometry` says; the grid and the voltage
bounds are :mod:`.phase_plane`'s.

:func:`plan_job` returns a :class:`JobPlan`: the :class:`~pantograph_kinematics.paths.Trajectory`
(one curve segment per planned line/arc, its time law the planned s(t), exact between grid
points), the timed tool events, dwells and stops, the source line per time interval, the cycle
time and the plan's own lower bound on it (:mod:`.job_plan`). :func:`contour_error` (the
distance from points to the programmed path, issue 17 item 4) and :func:`joint_voltages` are
:mod:`.plan_evaluation`'s, re-exported here.
"""
from __future__ import annotations

import math
from typing import List, Optional, Tuple

import numpy as np

from pantograph_common.model import PlantModel, check_real

from .differential import joint_references
from .job import Dwell, Job, JobError, Source, ToolEvent
from .job_plan import JobPlan, SourceInterval, TimedEvent
from .paths.time_law import PathLimits
from .paths.trajectory import _build
from .phase_plane import (_bounds, _check_model, _eval_curves, _first_root, _grid, _intervals,
                          _largest_controllable, _peak_cartesian_acceleration)
from .plan_evaluation import contour_error, joint_voltages
from .plan_geometry import TANGENT_TOLERANCE, _PlannedSegment, _pieces
from .workspace import Workspace


def plan_job(job: Job, model=None, *, voltage_margin: float = 2.0, feed_override: float = 1.0,
             grid_spacing: float = 5e-4, default_blend_tolerance: float = 1e-4,
             workspace: Optional[Workspace] = None, sample_period: float = 0.01,
             max_refinements: int = 30, refine_factor: float = 0.9) -> JobPlan:
    """Return the time-optimal plan of ``job`` (module docstring) for the plant ``model``.

    ``model`` is a :class:`PlantModel`, or one :class:`JointModel` for both joints; default the
    identified model. ``voltage_margin`` V kept free below each joint's voltage limit for the
    feedback; ``feed_override`` in [0, 1.5] scales every programmed F (not the rapids);
    ``grid_spacing`` m of the phase-plane grid (at least two intervals per curve);
    ``default_blend_tolerance`` m: the corner tolerance of G64 without P; ``workspace`` (default
    the safe workspace) and ``sample_period`` s go to the :class:`Trajectory`. Where the bound
    fails at an interval's end after the passes, the faster node's bound is multiplied by
    ``refine_factor`` and the passes rerun, at most ``max_refinements`` times. Raises ValueError /
    JobError for bad arguments, an empty job, a path through a singular configuration, or a bound
    not kept.
    """
    if model is None:
        model = PlantModel()
    joints = _check_model(model)
    voltage_margin = check_real("voltage_margin", voltage_margin, low=0.0)
    feed_override = check_real("feed_override", feed_override, low=0.0, high=1.5, low_open=True)
    grid_spacing = check_real("grid_spacing", grid_spacing, low=0.0, low_open=True)
    default_blend_tolerance = check_real(
        "default_blend_tolerance", default_blend_tolerance, low=0.0
    )
    if (
        isinstance(max_refinements, bool)
        or not isinstance(max_refinements, int)
        or max_refinements < 1
    ):
        raise ValueError(f"max_refinements must be an integer >= 1, got {max_refinements!r}")
    refine_factor = check_real(
        "refine_factor", refine_factor, low=0.0, high=1.0, low_open=True, high_open=True
    )
    if not isinstance(job, Job):
        raise ValueError(f"job must be a Job, got {type(job).__name__}")
    U = min(j.voltage_limit for j in joints) - voltage_margin
    if U <= 0:
        raise ValueError(
            f"voltage_margin {voltage_margin} V leaves no voltage (limit "
            f"{min(j.voltage_limit for j in joints)} V)"
        )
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
        # backward pass: controllable sets K_k (largest x at node k from which the end is
        # reachable)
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
                # [a_floor, a], then bisection between the first admissible value and the one
                # above)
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
        """Return the plan's lower bound on the cycle time.

        The time along E(s), an upper bound of every feasible s'^2 -- the maximum velocity curve
        with the feed bound (nm, zero at the stops), and the reach forward from each stop (backward
        to each stop) under the largest (smallest) s'' the voltage allows at either end of each
        interval, for s'^2 at both ends of the step (the comparison principle: a profile that
        touched E would have to grow faster than E).
        """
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
        kw = (
            p_r * (tau[None, :] * sdd[:, None] + np.sqrt(np.maximum(xs[1:], 0.0))[:, None])
            + (tau * pp_r) * xs[1:, None]
        )
        tol = 1e-6 * (hi_r - lo_r)
        bad = np.any((kw > hi_r + tol) | (kw < lo_r - tol), axis=1)
        if not np.any(bad):
            break
        k_bad = np.nonzero(bad)[0]
        node = np.where(xs[k_bad] >= xs[k_bad + 1], k_bad, k_bad + 1)
        nm_work[node] = np.minimum(nm_work[node], refine_factor * xs[node])
    else:
        k = int(np.nonzero(bad)[0][0])
        raise JobError(pieces[int(seg[k])].source,
                       f"planner could not keep |u| <= {U:g} V at the end of grid interval {k} "
                       f"after {max_refinements} refinements (try a finer grid_spacing)")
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
                timed.append(
                    TimedEvent(t_here, ii, "tool" if isinstance(it, ToolEvent) else "stop", it)
                )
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
    segment = _PlannedSegment(
        curves, np.concatenate(ph_t), np.concatenate(ph_piece), np.concatenate(ph_s0),
        np.concatenate(ph_v0), np.concatenate(ph_a), lengths_pc, total,
    )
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



__all__ = [
    "JobPlan", "SourceInterval", "TimedEvent", "TANGENT_TOLERANCE", "contour_error",
    "joint_voltages", "plan_job",
]
