"""Metrics of a recorded run of the stack (report sections 5, 6, 7).

The reference's steps and each joint's step response, voltage use, end-effector tracking, and the
zero-order hold that aligns the signals. Units: rad, m, V, s.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .metrics import StepMetrics, TrackingMetrics, step_metrics, tracking_metrics

__all__ = ["Step", "StepResult", "VoltageUsage", "ee_tracking", "find_steps", "joint_steps",
           "voltage_usage",
           "zoh"]


def zoh(t_src, v_src, t_query) -> np.ndarray:
    """Return the zero-order hold of ``v_src`` at each ``t_query``.

    The last value at or before each ``t_query`` (NaN before the first sample). ``v_src`` (N,) or
    (N, k); ``t_src`` increasing.
    """
    ts = np.asarray(t_src, dtype=float).ravel()
    vs = np.asarray(v_src, dtype=float)
    tq = np.asarray(t_query, dtype=float).ravel()
    if vs.shape[0] != ts.size:
        raise ValueError(f"t_src and v_src must have the same length, got {ts.size} and "
                         f"{vs.shape[0]}")
    idx = np.searchsorted(ts, tq, side="right") - 1
    out = np.full((tq.size,) + vs.shape[1:], np.nan)
    ok = idx >= 0
    if ts.size:
        out[ok] = vs[idx[ok]]
    return out


@dataclass(frozen=True)
class Step:
    """One step of a reference: from ``r_from`` to ``r_to`` [rad], starting at ``t_step`` [s].

    ``t_step``: when the reference left r_from; the step is analysed until ``t_end`` (the end of
    the hold at r_to) [s];
    ``t_reached``: when the reference arrived at r_to (= t_step for an instantaneous step).
    """

    t_step: float
    t_reached: float
    t_end: float
    r_from: float
    r_to: float


def find_steps(t, r, min_step: float = 0.005, min_hold: float = 0.2, max_transition: float = 2.0,
               tol: float = 1e-7, y=None) -> list[Step]:
    """Return the steps of the reference ``r`` sampled at ``t`` (see the module docstring).

    min_step [rad]: smallest change counted as a step; min_hold [s]: how long each level must be
    held; max_transition [s]: longest ramp between the holds still counted as a step; tol [rad]:
    sample-to-sample change below which the reference counts as held. NaN samples (no reference
    yet) are skipped; the first hold, if the reference starts there, counts as a step from the
    measured ``y`` at its start when ``y`` is given and differs by ``min_step``.
    """
    ta = np.asarray(t, dtype=float).ravel()
    ra = np.asarray(r, dtype=float).ravel()
    if ta.size != ra.size:
        raise ValueError(f"t and r must have the same length, got {ta.size} and {ra.size}")
    for name, v in (("min_step", min_step), ("min_hold", min_hold),
                    ("max_transition", max_transition)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be > 0, got {v!r}")
    finite = np.isfinite(ra)
    if not finite.any():
        return []
    first = int(np.argmax(finite))
    # runs of a held reference: [start, stop) index ranges
    n = ra.size
    d = np.abs(np.diff(ra))
    same = np.concatenate([[False], d <= tol]) & finite & np.concatenate([[False], finite[:-1]])
    starts = np.flatnonzero(finite & ~same)
    breaks = np.append(np.flatnonzero(~same), n)
    stops = breaks[np.searchsorted(breaks, starts, side="right")]
    runs = list(zip(starts.tolist(), stops.tolist()))
    holds = [(a, b) for a, b in runs if ta[b - 1] - ta[a] >= min_hold]
    steps: list[Step] = []
    prev: tuple[int, int] | None = None
    for a, b in holds:
        if prev is None:
            if a == first and y is not None:
                y0 = float(np.asarray(y, dtype=float).ravel()[a])
                if math.isfinite(y0) and abs(ra[a] - y0) >= min_step:
                    steps.append(Step(float(ta[a]), float(ta[a]), float(ta[b - 1]), y0,
                                      float(ra[a])))
        else:
            pa, pb = prev
            leave = pb  # first sample after the previous hold
            if abs(ra[a] - ra[pa]) >= min_step and ta[a] - ta[pb - 1] <= max_transition + 1e-12:
                steps.append(Step(float(ta[leave]) if leave < n else float(ta[-1]), float(ta[a]),
                                  float(ta[b - 1]), float(ra[pa]), float(ra[a])))
        prev = (a, b)
    return steps


@dataclass(frozen=True)
class StepResult:
    """A step of one joint (index, name) and its metrics (angles in rad, times in s)."""

    joint: int
    name: str
    step: Step
    metrics: StepMetrics

    def as_dict(self) -> dict:
        return {"joint": self.name, **_clean(asdict(self.step)), **self.metrics.as_dict()}


def joint_steps(t, y, r, joint: int = 0, name: str = "", band: float = 0.01,
                **find_kwargs: Any) -> list[StepResult]:
    """Step metrics (1 % band by default) of every step of reference ``r`` answered by ``y``."""
    ta = np.asarray(t, dtype=float).ravel()
    ya = np.asarray(y, dtype=float).ravel()
    out = []
    for s in find_steps(ta, r, y=ya, **find_kwargs):
        sel = (ta >= s.t_step) & (ta <= s.t_end)
        if sel.sum() < 3:
            continue
        duration = s.t_end - s.t_step
        m = step_metrics(ta[sel], ya[sel], s.r_to, t_step=s.t_step, band=band,
                         final_window=min(0.1, 0.25 * duration))
        out.append(StepResult(joint, name or f"joint{joint}", s, m))
    return out


@dataclass(frozen=True)
class VoltageUsage:
    """Voltage use of one joint [V].

    max |V|, RMS, mean |V|, share of samples at the limit (0..1).
    """

    max_abs: float
    rms: float
    mean_abs: float
    at_limit: float
    samples: int


def voltage_usage(v, limit: float = 10.0) -> VoltageUsage:
    """Voltage statistics of a (N,) voltage record; ``limit`` [V] is the amplifier bound."""
    va = np.asarray(v, dtype=float).ravel()
    va = va[np.isfinite(va)]
    if va.size == 0:
        raise ValueError("no voltage sample")
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f"limit must be > 0 V, got {limit!r}")
    a = np.abs(va)
    return VoltageUsage(float(a.max()), float(np.sqrt(np.mean(va * va))), float(a.mean()),
                        float(np.mean(a >= limit * (1 - 1e-6))), int(va.size))


def ee_tracking(theta, ref_xy, bar_length: float = 0.1524) -> tuple[np.ndarray, np.ndarray]:
    """(xy (N, 2) [m], error norm (N,) [m]) of the end effector.

    FK of the angles ``theta`` (N, 2) [rad] against ``ref_xy`` (N, 2) [m] (NaN where either is
    missing).
    """
    from pantograph_kinematics.kinematics import Linkage, forward_kinematics

    th = np.asarray(theta, dtype=float)
    ref = np.asarray(ref_xy, dtype=float)
    if th.ndim != 2 or th.shape[1] != 2 or ref.shape != th.shape:
        raise ValueError(f"theta and ref_xy must both have shape (N, 2), got {th.shape} and "
                         f"{ref.shape}")
    ok = np.all(np.isfinite(th), axis=1)
    xy = np.full(th.shape, np.nan)
    if ok.any():
        x, y = forward_kinematics(th[ok, 0], th[ok, 1], Linkage(bar_length=bar_length),
                                  nan_on_invalid=True)
        xy[ok, 0], xy[ok, 1] = x, y
    return xy, np.hypot(ref[:, 0] - xy[:, 0], ref[:, 1] - xy[:, 1])


def _tracking(t: np.ndarray, y: np.ndarray, r: np.ndarray) -> TrackingMetrics | None:
    ok = np.isfinite(r) & np.isfinite(y)
    if ok.sum() < 2:
        return None
    return tracking_metrics(t[ok], y[ok], r[ok])


def _clean(obj):
    """JSON-safe: non-finite floats -> None, numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
