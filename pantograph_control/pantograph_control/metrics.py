"""Step-response and tracking metrics, and the total variation of a command (report 5, 6.4, 7.2).

The step metrics: 1 % settling, overshoot, e_ss; the total variation: how much a voltage chatters
(V/s).

Angles in rad (any consistent unit works), times in s.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np

__all__ = ["StepMetrics", "TrackingMetrics", "step_metrics", "tracking_metrics", "total_variation"]


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response.

    rise_time: 10 % -> 90 % of the step (s, nan if not reached); peak_time (s from the step);
    peak: extreme value in the step's direction; overshoot: % of the step size (>= 0);
    settling_time: from the step until |y - r| stays within ``band`` (1 %) of the step size
    (s; inf if it never settles within the record); steady_state_error: r - mean of y over the
    final ``final_window`` s (signed, same unit as y); step: r - y0.
    """

    step: float
    rise_time: float
    peak: float
    peak_time: float
    overshoot: float
    settling_time: float
    steady_state_error: float
    final_value: float

    def as_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else float(v))
                for k, v in asdict(self).items()}


@dataclass(frozen=True)
class TrackingMetrics:
    """RMS and maximum absolute tracking error over the evaluated interval."""

    rms: float
    max: float
    samples: int


def _arrays(t, y) -> tuple[np.ndarray, np.ndarray]:
    ta = np.asarray(t, dtype=float).ravel()
    ya = np.asarray(y, dtype=float).ravel()
    if ta.size != ya.size:
        raise ValueError(f"t and y must have the same length, got {ta.size} and {ya.size}")
    if ta.size < 2:
        raise ValueError("need at least two samples")
    if not (np.isfinite(ta).all() and np.isfinite(ya).all()):
        raise ValueError("t and y must be finite")
    if np.any(np.diff(ta) <= 0):
        raise ValueError("t must be strictly increasing")
    return ta, ya


def step_metrics(t: Sequence[float], y: Sequence[float], reference: float,
                 initial: float | None = None, t_step: float | None = None,
                 band: float = 0.01, final_window: float = 0.1) -> StepMetrics:
    """Metrics of a step of ``y`` from ``initial`` (default y at the step) to ``reference``.

    ``t_step``: time of the step (default t[0]); only samples at t >= t_step are used.
    ``band``: settling band as a fraction of the step size (0.01 = 1 %).
    """
    ta, ya = _arrays(t, y)
    r = float(reference)
    if not math.isfinite(r):
        raise ValueError(f"reference must be finite, got {reference}")
    if not 0 < band < 1:
        raise ValueError(f"band must be in (0, 1), got {band}")
    t0 = ta[0] if t_step is None else float(t_step)
    keep = ta >= t0
    if keep.sum() < 2:
        raise ValueError("fewer than two samples after t_step")
    ta, ya = ta[keep], ya[keep]
    y0 = ya[0] if initial is None else float(initial)
    step = r - y0
    if step == 0:
        raise ValueError("step size is zero (reference equals the initial value)")
    sgn = 1.0 if step > 0 else -1.0
    # normalised response: 0 at the start, 1 at the reference
    n = (ya - y0) / step

    def first_cross(level: float) -> float:
        idx = np.flatnonzero(n >= level)
        if idx.size == 0:
            return math.nan
        i = int(idx[0])
        if i == 0:
            return float(ta[0])
        # linear interpolation between samples i-1 and i
        f = (level - n[i - 1]) / (n[i] - n[i - 1])
        return float(ta[i - 1] + f * (ta[i] - ta[i - 1]))

    t10, t90 = first_cross(0.1), first_cross(0.9)
    rise = t90 - t10 if math.isfinite(t10) and math.isfinite(t90) else math.nan
    ip = int(np.argmax(n))
    peak = float(ya[ip])
    overshoot = max(0.0, float(n[ip] - 1.0) * 100.0)
    outside = np.flatnonzero(np.abs(ya - r) > band * abs(step))
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == ya.size - 1:
        settling = math.inf
    else:
        settling = float(ta[outside[-1] + 1] - t0)
    fw = ta >= ta[-1] - final_window
    final = float(np.mean(ya[fw]))
    return StepMetrics(step=float(step), rise_time=float(rise), peak=peak if sgn > 0 else peak,
                       peak_time=float(ta[ip] - t0), overshoot=overshoot, settling_time=settling,
                       steady_state_error=r - final, final_value=final)


def tracking_metrics(t: Sequence[float], y: Sequence[float], reference: Sequence[float],
                     t_start: float | None = None) -> TrackingMetrics:
    """RMS and max |reference - y| for samples with t >= t_start (default all)."""
    ta, ya = _arrays(t, y)
    ra = np.asarray(reference, dtype=float).ravel()
    if ra.size != ya.size:
        raise ValueError(f"reference and y must have the same length, got {ra.size} and {ya.size}")
    if not np.isfinite(ra).all():
        raise ValueError("reference must be finite")
    keep = np.ones(ta.size, bool) if t_start is None else ta >= float(t_start)
    if not keep.any():
        raise ValueError("no samples after t_start")
    e = ra[keep] - ya[keep]
    return TrackingMetrics(rms=float(np.sqrt(np.mean(e * e))), max=float(np.max(np.abs(e))),
                           samples=int(keep.sum()))


def total_variation(t: Sequence[float], u, t_start: float | None = None) -> np.ndarray:
    """Total variation of the command ``u`` per second [V/s].

    sum |u[k] - u[k-1]| over the samples with t >= t_start (default all) divided by their time
    span, per column.

    ``u``: (N,) or (N, m) voltages [V] sampled at the times ``t`` (N,) [s], e.g. the applied
    voltage of joint_states (``effort``). A constant command gives 0; a command that rises
    smoothly by 1 V in 1 s gives 1 V/s; +/- 1 V alternating at 1 kHz gives 2000 V/s.
    Returns an array of shape (m,) (shape () for 1-D ``u``).
    """
    ta = np.asarray(t, dtype=float).ravel()
    ua = np.asarray(u, dtype=float)
    if ua.shape[:1] != ta.shape:
        raise ValueError(f"t and u must have the same length, got {ta.size} and {ua.shape[:1]}")
    if not (np.isfinite(ta).all() and np.isfinite(ua).all()):
        raise ValueError("t and u must be finite")
    if ta.size > 1 and np.any(np.diff(ta) <= 0):
        raise ValueError("t must be strictly increasing")
    keep = np.ones(ta.size, bool) if t_start is None else ta >= float(t_start)
    ta, ua = ta[keep], ua[keep]
    if ta.size < 2:
        raise ValueError("need at least two samples")
    return np.abs(np.diff(ua, axis=0)).sum(axis=0) / (ta[-1] - ta[0])
