"""What a planned CNC job asks of the plant and how far points lie from its path.

The joint voltages along a plan, the contour error (distance to the programmed path; issue 17 items
2 and 4).

Model (report 4.3): u_j = (tau qdd_j + qd_j) / K + sign(qd_j) f_j. Pure Python/numpy, no ROS
import. Units: m, rad, V, s.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np

from pantograph_common.model import PlantModel

from .job import Arc, Job, Line
from .job_plan import JobPlan
from .phase_plane import _check_model

def joint_voltages(
    plan_or_traj, times, model=None, friction_level: Optional[Sequence[float]] = None
) -> np.ndarray:
    """Return the commands u (N, 2) V the model needs to follow the plan at ``times`` (s).

    u_j = (tau qdd_j + qd_j) / K + sign(qd_j) f_j with f_j = ``friction_level`` (V per joint;
    default each joint's dead zone, the friction curve's largest value).
    """
    traj = plan_or_traj.trajectory if isinstance(plan_or_traj, JobPlan) else plan_or_traj
    joints = _check_model(model if model is not None else PlantModel())
    smp = traj.sample_many(times)
    K = np.array([j.gain for j in joints])
    tau = np.array([j.time_constant for j in joints])
    f = np.array(
        friction_level if friction_level is not None else [j.dead_zone for j in joints],
        dtype=float,
    )
    return (tau * smp.qdd + smp.qd) / K + np.sign(smp.qd) * f


def _as_points(points) -> np.ndarray:
    """Return ``points`` as a float array (N, 2) [m]; ValueError naming any other shape."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2), got {pts.shape}")
    return pts


class ContourMeasure:
    """The distance (m) from points to the programmed path of one job, its arrays built once.

    ``measure(points)`` is :func:`contour_error` of that job; a running job measures its samples
    every feedback period (JobExecution.add_samples), so the job's lines and arcs are turned into
    arrays once here instead of on every call (for the 205 motions of the logo, the arrays took
    most of each call's time).
    """

    def __init__(self, job: Job, *, tool_down_only: bool = False) -> None:
        motions = [m for m in job.motions if (m.tool_down or not tool_down_only)]
        if not motions:
            raise ValueError("job has no motion to measure against")
        self.size = len(motions)
        lines = [m for m in motions if isinstance(m, Line)]
        arcs = [m for m in motions if isinstance(m, Arc)]
        self.lines = None
        if lines:
            A = np.array([m.start for m in lines])
            B = np.array([m.end for m in lines])
            AB = B - A
            self.lines = (A, AB, np.maximum(np.sum(AB * AB, axis=1), 1e-300))
        self.arcs = None
        if arcs:
            sw = np.array([m.sweep for m in arcs])
            self.arcs = (np.array([m.center for m in arcs]), np.array([m.radius for m in arcs]),
                         np.array([m.start_angle for m in arcs]), sw, np.sign(sw),
                         np.array([m.start for m in arcs]), np.array([m.end for m in arcs]))

    def __call__(self, points, chunk: int = 4096) -> np.ndarray:
        """Distance (m), shape (N,), from each point (N, 2) m; memory O(chunk)."""
        return self._distances(_as_points(points), chunk)

    def _distances(self, pts: np.ndarray, chunk: int) -> np.ndarray:
        out = np.empty(pts.shape[0])
        step = max(1, int(chunk // max(1, self.size) or 1))
        for i in range(0, pts.shape[0], step):
            P = pts[i:i + step]
            best = np.full(P.shape[0], np.inf)
            if self.lines is not None:
                A, AB, L2 = self.lines
                t = np.clip(
                    (
                        (P[:, None, 0] - A[None, :, 0]) * AB[None, :, 0]
                        + (P[:, None, 1] - A[None, :, 1]) * AB[None, :, 1]
                    )
                    / L2[None, :],
                    0.0,
                    1.0,
                )
                dx = P[:, None, 0] - (A[None, :, 0] + t * AB[None, :, 0])
                dy = P[:, None, 1] - (A[None, :, 1] + t * AB[None, :, 1])
                best = np.minimum(best, np.min(np.hypot(dx, dy), axis=1))
            if self.arcs is not None:
                C, R, a0, sw, sgn, E0, E1 = self.arcs
                rx = P[:, None, 0] - C[None, :, 0]
                ry = P[:, None, 1] - C[None, :, 1]
                rho = np.hypot(rx, ry)
                phi = np.arctan2(ry, rx)
                rel = np.mod((phi - a0[None, :]) * sgn[None, :], 2.0 * math.pi)
                inside = ((rel <= np.abs(sw)[None, :])
                          | (np.abs(sw)[None, :] >= 2.0 * math.pi - 1e-12))
                d_in = np.abs(rho - R[None, :])
                d0 = np.hypot(P[:, None, 0] - E0[None, :, 0], P[:, None, 1] - E0[None, :, 1])
                d1 = np.hypot(P[:, None, 0] - E1[None, :, 0], P[:, None, 1] - E1[None, :, 1])
                d = np.where(inside, d_in, np.minimum(d0, d1))
                best = np.minimum(best, np.min(d, axis=1))
            out[i:i + step] = best
        return out


def contour_error(
    points, job: Job, *, tool_down_only: bool = False, chunk: int = 4096
) -> np.ndarray:
    """Distance (m), shape (N,), from each point (N, 2) m to the programmed path of ``job``.

    The nearest point on any of its lines and exact arcs (``tool_down_only``: the drawn motions
    only). Vectorised over points; memory O(chunk). (:class:`ContourMeasure` for many calls.)
    """
    pts = _as_points(points)  # before the job's check: a bad shape is named first
    return ContourMeasure(job, tool_down_only=tool_down_only)._distances(pts, chunk)


__all__ = ["ContourMeasure", "contour_error", "joint_voltages"]
