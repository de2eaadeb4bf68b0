"""Identification of K, tau and d of one SRV02 servo from an open-loop voltage square wave.

Report 4.2.2-4.2.3. Model (report 4.2): G(s) = K e^{-d s} / (s (tau s + 1)). Units: rad, rad/s,
V, s.

The experiment is an open-loop voltage square wave
(:func:`~pantograph_control.identification_signals.square_wave`), one motor at a time, the other at
rest.  Every edge of the wave is a voltage step, and the speed answers it as a first-order step
response delayed by d.  As in the report the speed is the approximated derivative over the last 10
samples, ``w[k] = (theta[k] - theta[k-10]) / (t[k] - t[k-10])``.  :func:`fit_square_wave` then

1. takes the report's graphical estimates at each edge as the starting point: K from the settled
   speed divided by the voltage, tau from the 63 % crossing of the speed change, d by a coarse
   search;
2. refines (K, tau, d) by least squares (``scipy.optimize.least_squares``) over the whole record:
   the model's 10-sample derivative is computed in closed form for the recorded zero-order-held
   voltage (each edge contributes K dV H(t - t_edge - d) to the angle, with
   H(s) = s - tau (1 - e^{-s/tau}) for s > 0) and compared sample by sample with the measured one.
   The closed form applies to the model exactly the same 10-sample filter as to the measurement,
   so its lag and smoothing do not bias tau or d, and the encoder quantisation averages out over
   all edges.  An initial speed (decaying with tau) is estimated as a nuisance parameter.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import least_squares

from pantograph_control.identification_signals import (DERIVATIVE_SAMPLES, _signals,
                                                        window_derivative)

__all__ = ["SquareWaveFit", "fit_square_wave", "identify_square_wave"]


@dataclass(frozen=True)
class SquareWaveFit:
    """Result of :func:`fit_square_wave`.

    gain K [rad/(V s)], time_constant tau [s], delay d [s]: the least-squares fit; ``classical``:
    the report's graphical estimates (K, tau, d) averaged over the edges; rms_residual: RMS of
    the speed residual [rad/s]; edges: voltage edges used; initial_speed [rad/s] (nuisance).
    """

    gain: float
    time_constant: float
    delay: float
    classical: tuple[float, float, float]
    rms_residual: float
    edges: int
    initial_speed: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


def _edges(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (indices, steps) of the voltage changes.

    The first sample counts as a change from 0 V.
    """
    du = np.diff(u, prepend=0.0)
    scale = max(1.0, float(np.max(np.abs(u))))
    idx = np.flatnonzero(np.abs(du) > 1e-9 * scale)
    return idx, du[idx]


def _h_integral(s: np.ndarray, tau: float) -> np.ndarray:
    """Return H(s), the integral of the unit first-order step response.

    H(s) = s - tau (1 - e^{-s/tau}), 0 for s<0.
    """
    sp = np.maximum(s, 0.0)
    return sp + tau * np.expm1(-sp / tau)


def _model_angle(t: np.ndarray, t_edges: np.ndarray, du: np.ndarray, gain: float, tau: float,
                 delay: float, w0: float) -> np.ndarray:
    """Angle of the model minus its initial value for ZOH steps du at t_edges [rad]."""
    rel = t - t[0]
    theta = w0 * tau * -np.expm1(-rel / tau)
    for te, step in zip(t_edges, du):
        theta = theta + gain * step * _h_integral(t - te - delay, tau)
    return theta


def _classical(t: np.ndarray, u: np.ndarray, y: np.ndarray, w: np.ndarray, idx: np.ndarray,
               n: int) -> tuple[float, float, float]:
    """Return the report's graphical estimates (4.2.2), (K, t63, d).

    K = settled speed / voltage, t63 = time from the edge to 63 % of the speed change (less the
    half-window lag of the 10-sample derivative), d = time from the first edge from rest to the
    first encoder change. Medians over the edges; NaN where an estimate is not possible.
    """
    bounds = list(idx) + [t.size]
    gains, t63s = [], []
    for j, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        if b - a < 4 * n:
            continue
        level = u[a]
        seg = w[a:b]
        tail = seg[int(0.8 * seg.size):]
        tail = tail[np.isfinite(tail)]
        if abs(level) < 1e-9 or tail.size == 0:
            continue
        w_end = float(np.mean(tail))
        gains.append(w_end / level)
        before = w[a - 1] if a >= 1 and np.isfinite(w[a - 1]) else 0.0
        target = before + 0.632 * (w_end - before)
        sign = 1.0 if w_end >= before else -1.0
        cross = np.flatnonzero(sign * (seg - target) >= 0)
        if cross.size:
            k63 = a + int(cross[0])
            t63s.append(t[k63] - t[a] - 0.5 * (t[k63] - t[max(k63 - n, 0)]))
    delay = math.nan
    steps = np.abs(np.diff(y))
    count = float(np.min(steps[steps > 0])) if np.any(steps > 0) else 0.0
    for a in idx:
        if a >= 1 and abs(u[a - 1]) < 1e-9 and abs(u[a]) > 0:
            moved = np.flatnonzero(np.abs(y[a:] - y[a]) > 0.5 * count)
            if moved.size:
                delay = float(t[a + int(moved[0])] - t[a])
            break
    k = float(np.median(gains)) if gains else math.nan
    t63 = float(np.median(t63s)) if t63s else math.nan
    return k, t63, delay


def fit_square_wave(t, voltage, angle, derivative_samples: int = DERIVATIVE_SAMPLES,
                    max_delay: float = 0.1) -> SquareWaveFit:
    """Identify K, tau, d from an open-loop voltage square-wave experiment.

    Report 4.2; the method is in the module docstring.

    t [s] strictly increasing, voltage [V] (sample k held over [t_k, t_{k+1})), angle [rad]
    measured at t_k. The record should start at rest. ``max_delay`` bounds d [s]. Raises
    ValueError on bad input or when the voltage has no edge.
    """
    ta, u, y = _signals(t, voltage, angle, min_samples=4 * max(derivative_samples, 5))
    n = int(derivative_samples)
    w = window_derivative(ta, y, n)
    idx, du = _edges(u)
    if idx.size == 0 or not np.any(np.abs(u) > 0):
        raise ValueError("the voltage never changes: not a square-wave experiment")
    dt = float(np.median(np.diff(ta)))
    k_cl, t63, d_cl = _classical(ta, u, y, w, idx, n)
    k0 = k_cl if math.isfinite(k_cl) and k_cl > 0 else 1.0
    tau0 = t63 if math.isfinite(t63) and t63 > dt else 0.05
    t_edges = ta[idx]
    valid = np.isfinite(w)
    wv = w[valid]
    lo = np.arange(ta.size)[valid] - n  # index of the sample n back
    hi = np.arange(ta.size)[valid]
    span = ta[hi] - ta[lo]

    def residual(p: np.ndarray) -> np.ndarray:
        gain, tau, delay, w0 = p
        theta = _model_angle(ta, t_edges, du, gain, tau, delay, w0)
        return (theta[hi] - theta[lo]) / span - wv

    # the delay by a coarse search at the classical K, tau (the 63 % crossing contains it)
    delays = np.arange(0.0, max_delay + 0.5 * dt, max(dt, max_delay / 50))
    costs = []
    for d in delays:
        tau_d = max(tau0 - d, dt)
        costs.append(float(np.sum(residual(np.array([k0, tau_d, d, 0.0])) ** 2)))
    d0 = float(delays[int(np.argmin(costs))])
    p0 = np.array([abs(k0) if k0 else 1.0, max(tau0 - d0, dt), d0, 0.0])
    bounds = ([1e-6, dt / 20.0, 0.0, -np.inf], [np.inf, 10.0, max_delay, np.inf])
    p0 = np.clip(p0, np.array(bounds[0]) + 1e-12, np.array(bounds[1]) - 1e-12)
    sol = least_squares(residual, p0, bounds=bounds, x_scale=[1.0, 0.01, 0.01, 1.0],
                        method="trf")
    gain, tau, delay, w0 = (float(v) for v in sol.x)
    classical = (k_cl, t63 - d_cl if math.isfinite(d_cl) else t63, d_cl)
    return SquareWaveFit(gain=gain, time_constant=tau, delay=delay, classical=classical,
                         rms_residual=float(np.sqrt(np.mean(sol.fun ** 2))), edges=int(idx.size),
                         initial_speed=w0)


def identify_square_wave(t, voltage, angle) -> tuple[float, float, float]:
    """Return (K [rad/(V s)], tau [s], d [s]) from a square-wave experiment.

    See :func:`fit_square_wave`.
    """
    fit = fit_square_wave(t, voltage, angle)
    return fit.gain, fit.time_constant, fit.delay

