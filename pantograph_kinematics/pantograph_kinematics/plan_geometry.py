"""The curves a CNC job is planned along (issue 17 item 2).

The job's lines and exact arcs in order, with corner blends and G64 Q merging, and the planned
motion as one trajectory segment.

Corners (job.Blend): a corner that is not tangent-continuous between two lines of G64 P is
rounded by a tangent circular arc whose distance from the corner is <= P (P None: the
``default_blend_tolerance``); the arc's tangent points stay within half of each line. G64 Q
merges runs of lines whose intermediate vertices lie within Q of the chord. Every other
tangent discontinuity (G61, G61.1, a corner at an arc, P = 0), every tool event, dwell and
program stop is an exact stop.

Pure Python/numpy, no ROS import. Units: m, m/s, m/s^2, rad, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import List, Optional, Tuple

import numpy as np

from .job import Arc, Job, Line, Source
from .paths.curves import _Arc, _Line

#: Turn angle (rad) below which a junction counts as tangent-continuous.
TANGENT_TOLERANCE = 1e-6


@dataclass
class _Piece:
    """One planned curve: a line or arc (paths.curves), the job item it comes from.

    Its feed bound (m/s, inf for rapids), and whether the plan must stop at its end.
    """

    curve: object
    item: int
    source: Source
    vmax: float
    stop_after: bool
    kind: str  # "line", "arc", "blend"
    p0: np.ndarray = None
    p1: np.ndarray = None



def _tangent_end(m) -> Tuple[float, float]:
    return m.tangent(m.length)


def _turn(t0, t1) -> float:
    c = max(-1.0, min(1.0, t0[0] * t1[0] + t0[1] * t1[1]))
    return math.acos(c)


def _merge_collinear(run: List[Tuple[int, Line]], q: float) -> List[Tuple[int, Line]]:
    """Merge consecutive lines (G64 Q) whose inner vertices lie within q of the chord.

    Greedy: each merged run is as long as it can be.
    """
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


def _pieces(
    job: Job, feed_override: float, default_blend: float
) -> Tuple[List[_Piece], List[Tuple[int, object]], float]:
    """Return the planned curves in order and, per non-motion item, the piece index it follows."""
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
                while (
                    m + 1 < len(run)
                    and isinstance(run[m + 1][1], Line)
                    and run[m + 1][1].blend.mode == "blend"
                    and run[m + 1][1].feed == it.feed
                    and run[m + 1][1].rapid == it.rapid
                    and run[m + 1][1].tool_down == it.tool_down
                ):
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
            # radius whose arc midpoint is p from the corner; tangent points within half of each
            # line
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
                curve = _Arc(
                    m.center, m.radius, m.start_angle, math.copysign(1.0, m.sweep), m.sweep
                )
                kind = "arc"
            last = k == len(run) - 1
            if curve.length > 1e-12:
                pieces.append(
                    _Piece(curve, i, m.source, vmax, stop[k] or last, kind, starts[k], ends[k])
                )
            elif pieces and (stop[k] or last):
                pieces[-1].stop_after = True
            if blends[k] is not None:
                pieces.append(blends[k])
        while ev_k < len(after) and after[ev_k][0] == r:
            events.append((len(pieces), after[ev_k][1], after[ev_k][2]))
            ev_k += 1
    return pieces, events, max_dev


class _PlannedSegment:
    """The whole planned motion as one trajectory segment.

    Constant-s'' phases over the job's exact lines and arcs (and dwells at rest). Phase k starts at
    ``t0[k]`` (s) on piece ``piece[k]`` at arc length ``s0[k]`` (m) with speed ``v0[k]`` (m/s) and
    s'' ``a[k]`` (m/s^2). Pieces: ``kind`` 0 line (``p0`` + s ``u``) or 1 arc (``center``,
    ``radius``, angle ``phi0`` + ``sign`` s / radius). Vectorised over times; :meth:`position_at`
    in Python floats.
    """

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
                self.center[i], self.radius[i], self.phi0[i], self.sign[i] = (
                    c.center, c.radius, c.phi0, c.sign,
                )
            else:
                self.p0[i], self.u[i] = c.p0, c.u
        self._curves = list(curves)
        self._t0_list = self.t0.tolist()
        self._rows = list(
            zip(
                self.piece.tolist(), self.s0.tolist(), self.v0.tolist(), self.a.tolist(),
                self.smax.tolist(),
            )
        )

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
