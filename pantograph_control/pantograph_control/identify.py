"""Model identification of the SRV02 servos (report 4.2 and 4.4.2) and its command ``identify``.

Model (report 4.2): G(s) = Theta(s) / V(s) = K e^{-d s} / (s (tau s + 1)), i.e. the speed answers
the voltage through K e^{-d s} / (tau s + 1).  Units: rad, rad/s, V, s.

**Time domain, square waves (4.2.2-4.2.3).**  The experiment is an open-loop voltage square wave
(:func:`square_wave`), one motor at a time, the other at rest.  Every edge of the wave is a voltage
step, and the speed answers it as a first-order step response delayed by d.  As in the report the
speed is the approximated derivative over the last 10 samples,
``w[k] = (theta[k] - theta[k-10]) / (t[k] - t[k-10])``.  :func:`fit_square_wave` then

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

**Frequency domain, sines (4.4.2).**  :func:`frequency_point` takes a sine experiment
(:func:`sine`), skips the start-up transient, *cuts bilaterally* to a whole number of periods
(from the first to the last upward zero crossing of the input that enclose whole periods, so the
FFT sees no jump at the ends), *detrends* the angle (the dead zone and asymmetric friction make it
drift), and takes the FFT bin of the input frequency of angle and voltage: gain |Y/U| and phase
arg(Y/U).  The trend is fitted together with the sine (least squares on 1, t, cos wt, sin wt)
and only the trend removed: a plain linear detrend of a window of M periods would also remove
up to 0.61/M^2 of the sine's own amplitude (its correlation with t; 15 % for two periods).  The half-sample delay of the
zero-order hold is taken out so the point compares with G(jw) directly.

Voltage convention (DESIGN 3): sample k of the voltage is the one held from t_k to t_{k+1}
(``joint_states.effort`` at stamp t_k, or row k of :func:`pantograph_sim.plant.simulate_open_loop`),
and sample k of the angle was measured at t_k, before that voltage acted.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
from dataclasses import asdict, dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares

from pantograph_common.report import DELAY, GAIN, TIME_CONSTANT, VOLTAGE_LIMIT_V

__all__ = [
    "DERIVATIVE_SAMPLES",
    "SquareWaveFit",
    "FrequencyPoint",
    "Experiment",
    "square_wave",
    "sine",
    "sine_amplitude",
    "window_derivative",
    "fit_square_wave",
    "identify_square_wave",
    "frequency_point",
    "frequency_point_detail",
    "model_phase",
    "model_response",
    "find_experiments",
    "identify_bag",
    "plot_bode",
    "main",
]

#: Samples of the approximated derivative of the speed (report 4.2.2: "the last 10 samples").
DERIVATIVE_SAMPLES = 10


# ----------------------------------------------------------------------------- experiments
def _positive(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _time_axis(duration: float, rate: float) -> np.ndarray:
    duration = _positive("duration", duration)
    rate = _positive("rate", rate)
    n = int(round(duration * rate))
    if n < 1:
        raise ValueError(f"duration {duration} s at {rate} Hz gives no sample")
    return np.arange(n) / rate


def square_wave(amplitude: float, period: float, duration: float, rate: float = 1000.0,
                offset: float = 0.0, centered: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop voltage square wave (report 4.2.2): ``offset + amplitude`` for the first half
    period, ``offset - amplitude`` for the second, and so on.

    amplitude [V] (the report used 0.6, 1 and 1.5 V), period [s], duration [s], rate [Hz] (the
    control rate).  ``centered``: the first level lasts a quarter period only, so that the arm
    swings about its starting angle (about +/- K amplitude period / 4) instead of moving away
    from it (0 .. K amplitude period / 2).  Returns (t, v): sample times from 0 [s] and the
    voltage to hold from each sample to the next [V].  A half period should last at least 5 tau
    (0.22 s) for the speed to settle.
    """
    amplitude = _positive("amplitude", amplitude)
    period = _positive("period", period)
    if not math.isfinite(offset):
        raise ValueError(f"offset must be finite, got {offset!r}")
    t = _time_axis(duration, rate)
    if period < 2.0 / float(rate):
        raise ValueError(f"period {period} s is shorter than two samples at {rate} Hz")
    # half-period index by integer sample counting (no float round-off at the edges)
    shifted = t + (0.25 * period if centered else 0.0)
    half = np.floor(shifted / (0.5 * period) + 1e-9).astype(np.int64)
    v = np.where(half % 2 == 0, amplitude, -amplitude) + float(offset)
    return t, v


def sine(amplitude: float, omega: float, duration: float, rate: float = 1000.0,
         phase: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop voltage sine ``amplitude sin(omega t + phase)`` (report 4.4).

    amplitude [V], omega [rad/s], duration [s] (whole periods are not required: the analysis cuts
    them), rate [Hz]. Returns (t, v) as :func:`square_wave`. Starting at phase 0 from rest the
    angle swings between 0 and about twice its amplitude (use :func:`sine_amplitude`).
    """
    amplitude = _positive("amplitude", amplitude)
    omega = _positive("omega", omega)
    if not math.isfinite(phase):
        raise ValueError(f"phase must be finite, got {phase!r}")
    t = _time_axis(duration, rate)
    if omega >= math.pi * float(rate):
        raise ValueError(f"omega {omega} rad/s is above the Nyquist frequency of {rate} Hz")
    return t, amplitude * np.sin(omega * t + phase)


def sine_amplitude(omega: float, angle_amplitude: float = 0.1, gain: float = GAIN,
                   time_constant: float = TIME_CONSTANT, min_voltage: float = 0.5,
                   max_voltage: float = VOLTAGE_LIMIT_V) -> float:
    """Voltage amplitude [V] giving an angle amplitude ``angle_amplitude`` [rad] at ``omega``
    [rad/s] by the model |G(jw)| = K / (w sqrt(1 + (w tau)^2)), clamped to [min_voltage,
    max_voltage] (well above the 0.25 V dead zone, within the 10 V amplifier)."""
    omega = _positive("omega", omega)
    angle_amplitude = _positive("angle_amplitude", angle_amplitude)
    mag = _positive("gain", gain) / (omega * math.hypot(1.0, omega * _positive("time_constant",
                                                                                time_constant)))
    return float(min(max(angle_amplitude / mag, min_voltage), max_voltage))


# ----------------------------------------------------------------------------- input checks
def _signals(t, voltage, angle, min_samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ta = np.asarray(t, dtype=float).ravel()
    va = np.asarray(voltage, dtype=float).ravel()
    ya = np.asarray(angle, dtype=float).ravel()
    if not (ta.size == va.size == ya.size):
        raise ValueError(f"t, voltage and angle must have the same length, got {ta.size}, "
                         f"{va.size} and {ya.size}")
    if ta.size < min_samples:
        raise ValueError(f"need at least {min_samples} samples, got {ta.size}")
    for name, arr in (("t", ta), ("voltage", va), ("angle", ya)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite (NaN/inf found)")
    if np.any(np.diff(ta) <= 0):
        raise ValueError("t must be strictly increasing")
    return ta, va, ya


def window_derivative(t, angle, samples: int = DERIVATIVE_SAMPLES) -> np.ndarray:
    """Speed [rad/s] as the derivative over the last ``samples`` samples (report 4.2.2):
    ``(angle[k] - angle[k - n]) / (t[k] - t[k - n])``; NaN for the first n samples."""
    ta = np.asarray(t, dtype=float).ravel()
    ya = np.asarray(angle, dtype=float).ravel()
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ValueError(f"samples must be an integer >= 1, got {samples!r}")
    if ta.size != ya.size:
        raise ValueError(f"t and angle must have the same length, got {ta.size} and {ya.size}")
    w = np.full(ta.size, np.nan)
    if ta.size > samples:
        w[samples:] = (ya[samples:] - ya[:-samples]) / (ta[samples:] - ta[:-samples])
    return w


# ----------------------------------------------------------------------------- square waves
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
    """(indices, steps) of the voltage changes; the first sample counts as a change from 0 V."""
    du = np.diff(u, prepend=0.0)
    scale = max(1.0, float(np.max(np.abs(u))))
    idx = np.flatnonzero(np.abs(du) > 1e-9 * scale)
    return idx, du[idx]


def _h_integral(s: np.ndarray, tau: float) -> np.ndarray:
    """H(s) = integral of the unit first-order step response: s - tau (1 - e^{-s/tau}), 0 for s<0."""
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
    """The report's graphical estimates (4.2.2), (K, t63, d): K = settled speed / voltage, t63 =
    time from the edge to 63 % of the speed change (less the half-window lag of the 10-sample
    derivative), d = time from the first edge from rest to the first encoder change. Medians over
    the edges; NaN where an estimate is not possible."""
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
    """Identify K, tau, d from an open-loop voltage square-wave experiment (report 4.2; method
    in the module docstring).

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
    """(K [rad/(V s)], tau [s], d [s]) from a square-wave experiment (see :func:`fit_square_wave`)."""
    fit = fit_square_wave(t, voltage, angle)
    return fit.gain, fit.time_constant, fit.delay


# ----------------------------------------------------------------------------- sines
@dataclass(frozen=True)
class FrequencyPoint:
    """One validation point (report 4.4.2): omega [rad/s], gain [rad/V], phase [rad] in
    (-2 pi, 0], periods used, and the window [t_start, t_end) [s]."""

    omega: float
    gain: float
    phase: float
    periods: int
    t_start: float
    t_end: float

    @property
    def gain_db(self) -> float:
        return 20.0 * math.log10(self.gain)

    @property
    def phase_deg(self) -> float:
        return math.degrees(self.phase)

    def as_dict(self) -> dict:
        return {**asdict(self), "gain_db": self.gain_db, "phase_deg": self.phase_deg}


def _uniform(t: np.ndarray, *signals: np.ndarray) -> tuple[np.ndarray, ...]:
    """Signals on a uniform grid (linear interpolation) when the stamps jitter by > 25 %."""
    d = np.diff(t)
    dt = float(np.median(d))
    if np.max(np.abs(d - dt)) <= 0.25 * dt:
        return (t, *signals)
    grid = t[0] + dt * np.arange(int((t[-1] - t[0]) / dt) + 1)
    return (grid, *(np.interp(grid, t, s) for s in signals))


def frequency_point_detail(t, voltage, angle, omega: float, settle: float = 0.25,
                           zoh: bool = True) -> FrequencyPoint:
    """:func:`frequency_point` with the window and the number of periods used."""
    ta, u, y = _signals(t, voltage, angle, min_samples=16)
    omega = _positive("omega", omega)
    if not math.isfinite(settle) or settle < 0:
        raise ValueError(f"settle must be >= 0 s, got {settle!r}")
    ta, u, y = _uniform(ta, u, y)
    dt = float(np.median(np.diff(ta)))
    if omega * dt >= math.pi:
        raise ValueError(f"omega {omega} rad/s is above the Nyquist frequency of the samples")
    period = 2.0 * math.pi / omega
    keep = ta >= ta[0] + settle
    ta, u, y = ta[keep], u[keep], y[keep]
    uc = u - 0.5 * (np.max(u) + np.min(u))  # about the sine's centre line
    up = np.flatnonzero((uc[:-1] < 0.0) & (uc[1:] >= 0.0)) + 1  # upward zero crossings
    if up.size < 2:
        raise ValueError(f"fewer than two whole periods of {omega} rad/s after {settle} s of "
                         "settling")
    i0 = int(up[0])
    periods = int(math.floor((ta[up[-1]] - ta[i0]) / period + 0.5))
    if periods < 1:
        raise ValueError(f"the record holds no whole period of {omega} rad/s after settling")
    # the crossing closest to `periods` whole periods after the first (bilateral cut)
    i1 = int(up[np.argmin(np.abs(ta[up] - (ta[i0] + periods * period)))])
    tw, uw, yw = ta[i0:i1], u[i0:i1], y[i0:i1]
    # detrend: fit 1, t, cos, sin together and remove only the trend (module docstring)
    s = tw - tw[0]
    basis = np.column_stack([np.ones_like(s), s, np.cos(omega * s), np.sin(omega * s)])
    coef_y, *_ = np.linalg.lstsq(basis, yw, rcond=None)
    yd = yw - basis[:, :2] @ coef_y[:2]
    ud = uw - np.mean(uw)
    # FFT of the cut window; whole periods put omega on bin `periods`
    Y = np.fft.rfft(yd)
    U = np.fft.rfft(ud)
    h = Y[periods] / U[periods]
    if zoh:
        # the held input's fundamental is delayed by half a sample and scaled by sinc
        x = 0.5 * omega * dt
        h = h / (np.exp(-1j * x) * (math.sin(x) / x))
    phase = float(np.angle(h))
    if phase > 0.0:
        phase -= 2.0 * math.pi
    return FrequencyPoint(omega=omega, gain=float(abs(h)), phase=phase, periods=periods,
                          t_start=float(tw[0]), t_end=float(ta[i1]))


def frequency_point(t, voltage, angle, omega: float) -> tuple[float, float]:
    """(gain [rad/V], phase [rad]) of the voltage-to-angle response at ``omega`` [rad/s] from a
    sine experiment (report 4.4.2: detrend, bilateral cut to whole periods, FFT; see the module
    docstring). The phase is in (-2 pi, 0]."""
    point = frequency_point_detail(t, voltage, angle, omega)
    return point.gain, point.phase


def model_response(omega, gain: float = GAIN, time_constant: float = TIME_CONSTANT,
                   delay: float = DELAY) -> np.ndarray:
    """G(jw) = K e^{-j w d} / (j w (j w tau + 1)) at ``omega`` [rad/s] (complex array).

    Evaluated directly (exact delay) rather than with python-control's rational Pade form."""
    w = np.asarray(omega, dtype=float)
    s = 1j * w
    return gain * np.exp(-s * delay) / (s * (time_constant * s + 1.0))


def model_phase(omega, time_constant: float = TIME_CONSTANT, delay: float = DELAY) -> np.ndarray:
    """Unwrapped phase of G(jw) [rad]: -pi/2 - atan(w tau) - w d."""
    w = np.asarray(omega, dtype=float)
    return -0.5 * np.pi - np.arctan(w * time_constant) - w * delay


# ----------------------------------------------------------------------------- bags
@dataclass(frozen=True)
class Experiment:
    """An open-loop experiment found in a record: kind ``square`` or ``sine``, motor index
    (0 = servo_a), sample range [start, stop), amplitude [V], omega [rad/s] (sines) or the
    square-wave period [s]."""

    kind: str
    motor: int
    start: int
    stop: int
    amplitude: float
    omega: float = math.nan
    period: float = math.nan


def _active_windows(v: np.ndarray, t: np.ndarray, gap: float, min_length: float) -> list[tuple[int, int]]:
    active = np.abs(v) > 1e-6
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return []
    windows = []
    start = prev = int(idx[0])
    for i in idx[1:]:
        i = int(i)
        if t[i] - t[prev] > gap:
            windows.append((start, prev + 1))
            start = i
        prev = i
    windows.append((start, prev + 1))
    return [(a, b) for a, b in windows if t[b - 1] - t[a] >= min_length]


def _classify(t: np.ndarray, v: np.ndarray) -> tuple[str, float, float, float]:
    amp = float(np.max(np.abs(v)))
    levels = np.abs(np.abs(v) - amp) <= 1e-3 * amp + 1e-9
    # 85 %: ticks at 0 V (a late command, the watchdog) or slew-limited edges are tolerated; the
    # fit uses the voltage as applied
    if levels.mean() >= 0.85 and np.any(v > 0) and np.any(v < 0):
        edges = np.flatnonzero(np.diff(np.sign(v)) != 0)
        period = 2.0 * float(np.median(np.diff(t[edges]))) if edges.size >= 2 else math.nan
        return "square", amp, math.nan, period
    vc = v - v.mean()
    up = np.flatnonzero((vc[:-1] < 0) & (vc[1:] >= 0))
    if up.size >= 3:
        omega = 2.0 * math.pi / float(np.median(np.diff(t[up])))
        s = t - t[0]
        basis = np.column_stack([np.ones_like(s), np.cos(omega * s), np.sin(omega * s)])
        coef, *_ = np.linalg.lstsq(basis, v, rcond=None)
        amp_fit = float(math.hypot(coef[1], coef[2]))
        rms = float(np.sqrt(np.mean((v - basis @ coef) ** 2)))
        if amp_fit > 0 and rms <= 0.02 * amp_fit:
            # refine omega from the phase drift of the fit over the window (zero crossings are
            # sample-quantised)
            def cost(om: float) -> float:
                b = np.column_stack([np.ones_like(s), np.cos(om * s), np.sin(om * s)])
                c, *_ = np.linalg.lstsq(b, v, rcond=None)
                return float(np.sum((v - b @ c) ** 2))
            from scipy.optimize import minimize_scalar

            res = minimize_scalar(cost, bounds=(0.98 * omega, 1.02 * omega), method="bounded",
                                  options={"xatol": 1e-7 * omega})
            return "sine", amp_fit, float(res.x), math.nan
    return "other", amp, math.nan, math.nan


def find_experiments(t, voltages, gap: float = 0.3, min_length: float = 0.5) -> list[Experiment]:
    """Open-loop experiments in a record: windows in which one motor's voltage is non-zero
    (separated by more than ``gap`` s of 0 V, at least ``min_length`` s long) and is a clean
    square wave (two levels +/-A) or a clean sine (RMS deviation from a fitted sine < 2 %).
    Anything else (closed-loop commands) is left out. ``voltages``: (N, 2) [V]."""
    ta = np.asarray(t, dtype=float).ravel()
    va = np.asarray(voltages, dtype=float)
    if va.ndim != 2 or va.shape[0] != ta.size:
        raise ValueError(f"voltages must have shape (N, motors) with N = len(t), got {va.shape}")
    found = []
    for motor in range(va.shape[1]):
        for a, b in _active_windows(va[:, motor], ta, gap, min_length):
            kind, amp, omega, period = _classify(ta[a:b], va[a:b, motor])
            if kind != "other":
                found.append(Experiment(kind, motor, a, b, amp, omega, period))
    return sorted(found, key=lambda e: (e.start, e.motor))


TIME_BASES = ("stamp", "ticks")


def identify_bag(path, lead: float = 0.1, progress=None, time_base: str = "stamp") -> dict:
    """Every square-wave and sine experiment of a bag's ``joint_states`` (effort = applied
    voltage; position = encoder angle), identified. Returns a dict with ``square`` (per
    experiment: motor, amplitude, K, tau, d, classical), ``sine`` (frequency points), ``models``
    (mean K, tau, d per motor) and ``joint_names``.

    ``time_base``: ``stamp`` (the header stamps: the real plant, or the simulator in lockstep) or
    ``ticks`` (sample index times the median period: the simulator in real-time mode, whose plant
    advances one period per tick however late the tick comes)."""
    from .bag import read_bag

    data = read_bag(path, topics=["/pantograph/joint_states", "/pantograph/controller/state"],
                    progress=progress)
    js = data.get("/pantograph/joint_states")
    if js is None or len(js) < 10:
        raise ValueError(f"bag {path} has no /pantograph/joint_states to identify from")
    if time_base not in TIME_BASES:
        raise ValueError(f"time_base must be one of {TIME_BASES}, got {time_base!r}")
    t = js.time
    if time_base == "ticks":
        t = t[0] + float(np.median(np.diff(t))) * np.arange(t.size)
    pos = np.asarray(js["position"], dtype=float)
    volts = np.asarray(js["effort"], dtype=float)
    if pos.ndim != 2 or volts.ndim != 2 or volts.shape != pos.shape:
        raise ValueError("joint_states needs position and effort (applied voltage) for every joint")
    names = list(js["name"][0]) if "name" in js.fields and len(js["name"]) else ["servo_a", "servo_b"]
    running = _closed_loop_mask(data.get("/pantograph/controller/state"), js)
    out: dict = {"square": [], "sine": [], "models": {}, "joint_names": names}
    dt = float(np.median(np.diff(t)))
    n_lead = int(round(lead / dt))
    for exp in find_experiments(t, volts):
        if running is not None and running[exp.start:exp.stop].any():
            continue
        a = max(0, exp.start - n_lead)
        sl = slice(a, exp.stop)
        if exp.kind == "square":
            fit = fit_square_wave(t[sl], volts[sl, exp.motor], pos[sl, exp.motor])
            out["square"].append({"motor": names[exp.motor], "amplitude": exp.amplitude,
                                  "period": exp.period, "t_start": float(t[exp.start]),
                                  "K": fit.gain, "tau": fit.time_constant, "d": fit.delay,
                                  "classical": list(fit.classical),
                                  "rms_residual": fit.rms_residual, "edges": fit.edges})
        else:
            try:
                p = frequency_point_detail(t[sl], volts[sl, exp.motor], pos[sl, exp.motor], exp.omega)
            except ValueError:
                continue
            out["sine"].append({"motor": names[exp.motor], "amplitude": exp.amplitude,
                                **p.as_dict()})
    for name in names:
        rows = [r for r in out["square"] if r["motor"] == name]
        if rows:
            out["models"][name] = {k: float(np.mean([r[k] for r in rows])) for k in ("K", "tau", "d")}
    return out


def _closed_loop_mask(state, js) -> np.ndarray | None:
    """True at joint_states samples while a controller reported mode 'running'."""
    if state is None or len(state) == 0 or "mode" not in state.fields:
        return None
    running = np.asarray([m == "running" for m in state["mode"]])
    if not running.any():
        return None
    # map by receive time: the state in force at each joint_states reception
    idx = np.searchsorted(state.t, js.t, side="right") - 1
    mask = np.zeros(len(js), dtype=bool)
    ok = idx >= 0
    mask[ok] = running[idx[ok]]
    return mask


def plot_bode(points: Sequence[dict], path, gain: float = GAIN, time_constant: float = TIME_CONSTANT,
              delay: float = DELAY, title: str = "") -> pathlib.Path:
    """PNG of the model's Bode diagram (magnitude dB, phase deg) with the measured ``points``
    (dicts with omega, gain, phase [rad]) drawn over it (report Fig. 19)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = pathlib.Path(path)
    oms = [p["omega"] for p in points] or [1.0]
    w = np.logspace(math.log10(min(min(oms) / 3, 0.5)), math.log10(max(max(oms) * 3, 100.0)), 400)
    g = model_response(w, gain, time_constant, delay)
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    ax_m.semilogx(w, 20 * np.log10(np.abs(g)), label=f"model K={gain:.3f}, tau={time_constant:.4f}, d={delay:.3f}")
    ax_p.semilogx(w, np.degrees(model_phase(w, time_constant, delay)))
    if points:
        ax_m.semilogx([p["omega"] for p in points], [20 * math.log10(p["gain"]) for p in points],
                      "o", color="C3", label="measured (sine, detrended, cut)")
        ax_p.semilogx([p["omega"] for p in points], [math.degrees(p["phase"]) for p in points],
                      "o", color="C3")
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [rad/s]")
    ax_m.grid(True, which="both", alpha=0.3)
    ax_p.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize=8)
    ax_m.set_title(title or "frequency validation (report 4.4.2)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _progress_printer(label: str):
    from .analyze import ProgressBar

    return ProgressBar(label)


def main(argv: Sequence[str] | None = None) -> int:
    """``identify <bag> [--out DIR] [--json FILE]``: K, tau, d per motor and Bode points."""
    parser = argparse.ArgumentParser(
        prog="identify",
        description="Identify K, tau, d per motor from open-loop square-wave experiments (report "
                    "4.2) and frequency-response points from sine experiments (4.4.2) in a bag.")
    parser.add_argument("bag", type=pathlib.Path, help="rosbag2 directory (MCAP or sqlite3)")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="folder for the Bode figures (default: <bag>_identify)")
    parser.add_argument("--json", type=pathlib.Path, default=None, help="write the results as JSON")
    parser.add_argument("--time", choices=TIME_BASES, default="stamp",
                        help="time axis: header stamps (default; hardware, lockstep simulator) or "
                             "ticks (the simulator in real-time mode)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    bar = None if args.no_progress else _progress_printer("reading bag")
    try:
        result = identify_bag(args.bag, progress=bar, time_base=args.time)
    except ValueError as exc:
        print(f"identify: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if bar is not None:
            bar.close()
    if not result["square"] and not result["sine"]:
        print("identify: no open-loop square-wave or sine experiment found in the bag", file=sys.stderr)
        return 1
    print(_format(result))
    out = args.out or args.bag.with_name(args.bag.name + "_identify")
    figures = []
    for name in result["joint_names"]:
        pts = [p for p in result["sine"] if p["motor"] == name]
        model = result["models"].get(name, {"K": GAIN, "tau": TIME_CONSTANT, "d": DELAY})
        if pts:
            figures.append(str(plot_bode(pts, out / f"bode_{name}.png", model["K"], model["tau"],
                                         model["d"], title=f"{name}: frequency validation")))
    result["figures"] = figures
    for f in figures:
        print(f"figure: {f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2, default=float))
    return 0


def _format(result: dict) -> str:
    lines = []
    if result["square"]:
        lines.append("square-wave identification (report 4.2; fit of the 10-sample derivative)")
        lines.append(f"{'motor':<10}{'amp [V]':>9}{'K':>9}{'tau [s]':>10}{'d [s]':>9}")
        for r in result["square"]:
            lines.append(f"{r['motor']:<10}{r['amplitude']:>9.3f}{r['K']:>9.4f}{r['tau']:>10.5f}{r['d']:>9.4f}")
        for name, m in result["models"].items():
            lines.append(f"{name + ' mean':<19}{m['K']:>9.4f}{m['tau']:>10.5f}{m['d']:>9.4f}")
    if result["sine"]:
        lines.append("")
        lines.append("frequency points (report 4.4.2; detrended, cut to whole periods, FFT)")
        lines.append(f"{'motor':<10}{'w [rad/s]':>10}{'gain dB':>9}{'model dB':>9}{'phase':>9}{'model':>9}")
        for p in result["sine"]:
            m = result["models"].get(p["motor"], {"K": GAIN, "tau": TIME_CONSTANT, "d": DELAY})
            g = model_response(p["omega"], m["K"], m["tau"], m["d"])
            ph = math.degrees(float(model_phase(p["omega"], m["tau"], m["d"])))
            lines.append(f"{p['motor']:<10}{p['omega']:>10.3f}{p['gain_db']:>9.2f}"
                         f"{20 * math.log10(abs(g)):>9.2f}{p['phase_deg']:>9.1f}{ph:>9.1f}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
