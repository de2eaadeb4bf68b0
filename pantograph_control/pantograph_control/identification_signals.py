"""The signals of the SRV02 identification (report 4.2 and 4.4.2).

The open-loop excitations (voltage square waves and sines), the check of recorded (t, voltage,
angle) signals and the report's approximated derivative of the angle. Units: rad, rad/s, V, s.

Voltage convention (DESIGN 3): sample k of the voltage is the one held from t_k to t_{k+1}
(``joint_states.effort`` at stamp t_k, or row k of
:func:`pantograph_sim.plant.simulate_open_loop`), and sample k of the angle was measured at t_k,
before that voltage acted.
"""
from __future__ import annotations

import math

import numpy as np

from pantograph_common.report import GAIN, TIME_CONSTANT, VOLTAGE_LIMIT_V

from .law_common import positive_number

__all__ = ["DERIVATIVE_SAMPLES", "sine", "sine_amplitude", "square_wave", "window_derivative"]

#: Samples of the approximated derivative of the speed (report 4.2.2: "the last 10 samples").
DERIVATIVE_SAMPLES = 10


def _positive(name: str, value: float) -> float:
    return positive_number(name, value, bound="finite and > 0")


def _time_axis(duration: float, rate: float) -> np.ndarray:
    duration = _positive("duration", duration)
    rate = _positive("rate", rate)
    n = int(round(duration * rate))
    if n < 1:
        raise ValueError(f"duration {duration} s at {rate} Hz gives no sample")
    return np.arange(n) / rate


def square_wave(amplitude: float, period: float, duration: float, rate: float = 1000.0,
                offset: float = 0.0, centered: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop voltage square wave (report 4.2.2).

    ``offset + amplitude`` for the first half period, ``offset - amplitude`` for the second, and
    so on.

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
    """Voltage amplitude [V] giving the angle amplitude ``angle_amplitude`` [rad] at ``omega``.

    ``omega`` in rad/s, by the model |G(jw)| = K / (w sqrt(1 + (w tau)^2)), clamped to
    [min_voltage, max_voltage] (well above the 0.25 V dead zone, within the 10 V amplifier).
    """
    omega = _positive("omega", omega)
    angle_amplitude = _positive("angle_amplitude", angle_amplitude)
    mag = _positive("gain", gain) / (omega * math.hypot(1.0, omega * _positive("time_constant",
                                                                                time_constant)))
    return float(min(max(angle_amplitude / mag, min_voltage), max_voltage))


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
    """Speed [rad/s] as the derivative over the last ``samples`` samples (report 4.2.2).

    ``(angle[k] - angle[k - n]) / (t[k] - t[k - n])``; NaN for the first n samples.
    """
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

