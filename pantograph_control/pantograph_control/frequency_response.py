"""Frequency-response points of one SRV02 servo from open-loop sine experiments (report 4.4.2).

Also the model's response to compare them with. Model (report 4.2):
G(s) = K e^{-d s} / (s (tau s + 1)). Units: rad, V, s, rad/s.

:func:`frequency_point` takes a sine experiment
(:func:`~pantograph_control.identification_signals.sine`), skips the start-up transient, *cuts
bilaterally* to a whole number of periods (from the first to the last upward zero crossing of the
input that enclose whole periods, so the FFT sees no jump at the ends), *detrends* the angle (the
dead zone and asymmetric friction make it drift), and takes the FFT bin of the input frequency of
angle and voltage: gain |Y/U| and phase arg(Y/U).  The trend is fitted together with the sine
(least squares on 1, t, cos wt, sin wt) and only the trend removed: a plain linear detrend of a
window of M periods would also remove up to 0.61/M^2 of the sine's own amplitude (its correlation
with t; 15 % for two periods).  The half-sample delay of the zero-order hold is taken out so the
point compares with G(jw) directly.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from pantograph_common.report import DELAY, GAIN, TIME_CONSTANT
from pantograph_control.identification_signals import _positive, _signals

__all__ = ["FrequencyPoint", "frequency_point", "frequency_point_detail", "model_phase",
           "model_response"]


@dataclass(frozen=True)
class FrequencyPoint:
    """One validation point (report 4.4.2).

    omega [rad/s], gain [rad/V], phase [rad] in (-2 pi, 0], periods used, and the window [t_start,
    t_end) [s].
    """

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
    """Return (gain [rad/V], phase [rad]) of the voltage-to-angle response at ``omega`` [rad/s].

    From a sine experiment (report 4.4.2: detrend, bilateral cut to whole periods, FFT; see the
    module docstring). The phase is in (-2 pi, 0].
    """
    point = frequency_point_detail(t, voltage, angle, omega)
    return point.gain, point.phase


def model_response(omega, gain: float = GAIN, time_constant: float = TIME_CONSTANT,
                   delay: float = DELAY) -> np.ndarray:
    """G(jw) = K e^{-j w d} / (j w (j w tau + 1)) at ``omega`` [rad/s] (complex array).

    Evaluated directly (exact delay) rather than with python-control's rational Pade form.
    """
    w = np.asarray(omega, dtype=float)
    s = 1j * w
    return gain * np.exp(-s * delay) / (s * (time_constant * s + 1.0))


def model_phase(omega, time_constant: float = TIME_CONSTANT, delay: float = DELAY) -> np.ndarray:
    """Unwrapped phase of G(jw) [rad]: -pi/2 - atan(w tau) - w d."""
    w = np.asarray(omega, dtype=float)
    return -0.5 * np.pi - np.arctan(w * time_constant) - w * delay

