"""Disturbance and noise descriptions for the plant (report 5.4.2, 6.6). Pure Python, no ROS.

Three injection points, per motor ``(servo_a, servo_b)``:

* ``input``: a voltage [V] added at the motor terminals (after the amplifier's delay and
  saturation; a torque disturbance expressed in volts). Steps and sinusoids.
* ``output``: an angle [rad] added to the plant output y = theta + d_out (what the encoder sees
  and what the sensitivity function S = 1/(1+L) acts on in 5.4.2); the motor itself does not move.
* ``measurement``: an angle [rad] added to the measurement only (sensor noise; the complementary
  sensitivity T acts on it), plus Gaussian white noise of ``noise_std`` [rad].

The 5.4.2 experiment: ``Disturbance.report_5_4_2(0.005)`` or ``(0.02)``: a 0.5 rad/s sinusoid at
the plant output and a 50 rad/s sinusoid on the measurement, both of that amplitude in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

__all__ = ["Sinusoid", "Disturbance"]


def _pair(name: str, value: Any) -> tuple[float, float]:
    """Return a per-motor pair of finite floats from a scalar or a 2-sequence."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        items = [value, value]
    else:
        items = None if isinstance(value, (str, bytes, dict)) or not isinstance(value, Iterable) \
            else list(value)
        if items is None or len(items) != 2:
            raise ValueError(f"{name} must be a number or a pair (servo_a, servo_b), "
                             f"got {value!r}")
    out = []
    for it in items:
        if isinstance(it, bool) or not isinstance(it, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name} must contain real numbers, got {value!r}")
        f = float(it)
        if not math.isfinite(f):
            raise ValueError(f"{name} must be finite, got {value!r}")
        out.append(f)
    return out[0], out[1]


def _real(name: str, value: Any, low: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    f = float(value)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if low is not None and f < low:
        raise ValueError(f"{name} must be >= {low}, got {f!r}")
    return f


@dataclass(frozen=True)
class Sinusoid:
    """amplitude * sin(frequency * (t - t0) + phase), per motor.

    Attributes:
        amplitude: [V] or [rad] depending on where it is injected; a scalar applies to both motors,
            a pair is (servo_a, servo_b).
        frequency: [rad/s], >= 0 (report 5.4.2 uses 0.5 and 50 rad/s).
        phase: [rad]; scalar or pair.
    """

    amplitude: Any = 0.0
    frequency: float = 0.0
    phase: Any = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", _pair("Sinusoid.amplitude", self.amplitude))
        object.__setattr__(self, "frequency", _real("Sinusoid.frequency", self.frequency, 0.0))
        object.__setattr__(self, "phase", _pair("Sinusoid.phase", self.phase))

    def value(self, t: float) -> tuple[float, float]:
        """Value at time t [s] measured from the disturbance start."""
        w = self.frequency * t
        (aa, ab), (pa, pb) = self.amplitude, self.phase
        return aa * math.sin(w + pa), ab * math.sin(w + pb)


def _sines(name: str, value: Any) -> tuple[Sinusoid, ...]:
    if value is None:
        return ()
    if isinstance(value, Sinusoid):
        return (value,)
    if isinstance(value, dict):
        return (Sinusoid(**value),)
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise ValueError(f"{name} must be a Sinusoid or a sequence of Sinusoid, got {value!r}")
    out = []
    for s in value:
        if isinstance(s, dict):
            s = Sinusoid(**s)
        if not isinstance(s, Sinusoid):
            raise ValueError(f"{name} must contain Sinusoid objects, got {s!r}")
        out.append(s)
    return tuple(out)


@dataclass(frozen=True)
class Disturbance:
    """Disturbances and noise injected into the plant (all optional; the default is none).

    Attributes:
        input_step: voltage step [V] per motor added at the motor from ``input_step_time`` on.
        input_step_time: [s] after the disturbance start when the step begins (>= 0).
        input_sines: sinusoids [V] added at the motor.
        output_sines: sinusoids [rad] added to the plant output (encoder sees them; 5.4.2's
            "disturbance at the plant output").
        measurement_sines: sinusoids [rad] added to the measurement only (5.4.2's "noise").
        noise_std: Gaussian white measurement noise [rad] per sample (added to the plant
            config's own ``measurement_noise_std`` in quadrature).
        start_time: plant time [s] at which all components start (they are zero before);
            None = the plant time when the disturbance is set.
    """

    input_step: Any = (0.0, 0.0)
    input_step_time: float = 0.0
    input_sines: Any = ()
    output_sines: Any = ()
    measurement_sines: Any = ()
    noise_std: float = 0.0
    start_time: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "input_step", _pair("Disturbance.input_step", self.input_step))
        object.__setattr__(self, "input_step_time",
                           _real("Disturbance.input_step_time", self.input_step_time, 0.0))
        for name in ("input_sines", "output_sines", "measurement_sines"):
            object.__setattr__(self, name, _sines(f"Disturbance.{name}", getattr(self, name)))
        object.__setattr__(self, "noise_std", _real("Disturbance.noise_std", self.noise_std, 0.0))
        if self.start_time is not None:
            object.__setattr__(self, "start_time",
                               _real("Disturbance.start_time", self.start_time, 0.0))

    @property
    def has_input(self) -> bool:
        """True if anything is injected at the motor input."""
        return self.input_step != (0.0, 0.0) or bool(self.input_sines)

    @property
    def is_empty(self) -> bool:
        """True if the disturbance injects nothing."""
        return not (self.has_input or self.output_sines or self.measurement_sines
                    or self.noise_std > 0.0)

    @classmethod
    def report_5_4_2(cls, amplitude: float = 0.005, disturbance_frequency: float = 0.5,
                     noise_frequency: float = 50.0, **kwargs: Any) -> "Disturbance":
        """Return the experiment of report 5.4.2 / 6.6 on both motors.

        A sinusoidal disturbance of ``disturbance_frequency`` [rad/s] at the plant output and a
        sinusoidal "noise" of ``noise_frequency`` [rad/s] on the measurement, both of
        ``amplitude`` [rad] (the report used 0.005 and 0.02; units unstated, taken as rad).
        """
        return cls(output_sines=(Sinusoid(amplitude, disturbance_frequency),),
                   measurement_sines=(Sinusoid(amplitude, noise_frequency),), **kwargs)


def sum_sines(sines: tuple[Sinusoid, ...], t: float) -> tuple[float, float]:
    """Sum of sinusoids at time t [s] from the start (internal helper)."""
    a = b = 0.0
    for s in sines:
        va, vb = s.value(t)
        a += va
        b += vb
    return a, b
