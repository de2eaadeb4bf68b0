"""One SRV02 servo: parameters, exact ZOH discretisation and friction-aware propagation.

Pure Python/numpy, no ROS. Units: rad, rad/s, V, s.

Model (report 4.1-4.3): voltage-to-angle transfer function G(s) = K e^{-d s} / (s (tau s + 1)),
i.e. with state x = [theta, omega]::

    theta' = omega
    tau omega' = -omega + K_e (V - V_f(omega))

where K_e is the gain (``gain (1 + asymmetry)`` for a positive drive voltage,
``gain (1 - asymmetry)`` for a negative one; 4.4.2 saw an asymmetric response that drifts) and
V_f is the friction expressed as an equivalent voltage (4.2.5, 5.4.1):

* at rest the motor sticks while |V| <= ``dead_zone`` (static friction, 0.25 V on the bench);
* while moving, friction falls linearly from ``dead_zone`` at zero speed to ``coulomb_voltage`` at
  ``stribeck_velocity`` and stays at ``coulomb_voltage`` above it (a piecewise-linear Stribeck
  curve). Tables 1-2 found the same K at 0.6, 1 and 1.5 V, so the friction at speed is negligible
  (``coulomb_voltage`` = 0 by default), while closed loops on the bench stop short of the target
  with a residual voltage below the dead zone (5.1, 5.3, 5.4.1): the low-speed branch produces that.
* when the speed reaches zero inside a step the motor sticks (velocity exactly 0) if |V| <=
  ``dead_zone``; otherwise it reverses. No chattering: the stop time is computed exactly.

Each friction branch is linear, so the motion is integrated exactly (closed form of the matrix
exponential) between events (speed crossing 0 or +/- stribeck_velocity), the event times being
found in closed form as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from . import report_data

__all__ = [
    "MotorParameters",
    "nominal_motor_parameters",
    "identified_motor_parameters",
    "zoh_matrices",
    "continuous_model",
    "phi12",
]

# Mode of a motor's friction state machine.
STUCK = 0   # omega == 0 exactly, held by static friction
BAND = 1    # 0 < |omega| < stribeck_velocity: friction on the falling (Stribeck) branch
FAST = 2    # |omega| >= stribeck_velocity: friction = coulomb_voltage

_MAX_EVENTS = 12  # friction events handled inside one sub-step (a handful at most in practice)


def _check_real(name: str, value: Any, *, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as a float, or raise ValueError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    if low is not None and (v < low or (low_open and v == low)):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {v!r}")
    if high is not None and (v > high or (high_open and v == high)):
        raise ValueError(f"{name} must be {'<' if high_open else '<='} {high}, got {v!r}")
    return v


@dataclass(frozen=True)
class MotorParameters:
    """Parameters of one servo (voltage at the motor terminals -> load-shaft angle).

    Defaults are the final identified model of report 4.3 with the bench's non-linearities.

    Attributes:
        gain: K [rad/s/V] (4.3: 1.53).
        time_constant: tau [s] (4.3: 0.0439, motor A's value).
        delay: input delay d [s] (4.2.2-4.2.3: 0.01).
        dead_zone: static friction at rest as a voltage [V]: from rest the motor starts only if
            |V| > dead_zone (4.2.5: 0.25). 0 disables all friction.
        voltage_limit: amplifier saturation |V| <= voltage_limit [V] (4.3: 10).
        asymmetry: gain asymmetry [-]: K (1 + asymmetry) for V > 0, K (1 - asymmetry) for V < 0
            (4.4.2 saw drift under a symmetric sine). Must be in (-1, 1).
        coulomb_voltage: kinetic friction at speed as a voltage [V], 0 <= it <= dead_zone.
            Default 0: Tables 1-2 give the same K from 0.6 V to 1.5 V.
        stribeck_velocity: speed [rad/s] at which friction has fallen from ``dead_zone`` to
            ``coulomb_voltage``. 0 gives classic Coulomb friction (static dead_zone, kinetic
            coulomb_voltage). Default 0.1 rad/s, chosen (not reported) so that closed loops stick
            short of the target like the bench: the PV loop of 5.2-5.3 (Kp 15.5, Kv 0.535, 50 rad/s
            derivative filter, 1 kHz, one sample of computation delay) ends a 25 deg step at
            24.68 deg (bench 24.69 / 24.52 deg), P control with Kp 3 / 10 on a 0.2 rad step keeps
            a 0.67 / 0.24 deg error (5.1: "a steady error"), while a 1 V open-loop step stays within
            one encoder count of G(s) and 0.4-1.5 V steps still identify K = 1.53.
    """

    gain: float = report_data.FINAL_MODEL[0]
    time_constant: float = report_data.FINAL_MODEL[1]
    delay: float = report_data.FINAL_MODEL[2]
    dead_zone: float = report_data.DEAD_ZONE_V
    voltage_limit: float = report_data.VOLTAGE_LIMIT_V
    asymmetry: float = 0.0
    coulomb_voltage: float = 0.0
    stribeck_velocity: float = 0.1

    def __post_init__(self) -> None:
        _check_real("gain", self.gain, low=0.0, low_open=True)
        _check_real("time_constant", self.time_constant, low=0.0, low_open=True)
        _check_real("delay", self.delay, low=0.0, high=10.0)
        _check_real("dead_zone", self.dead_zone, low=0.0)
        _check_real("voltage_limit", self.voltage_limit, low=0.0, low_open=True)
        _check_real("asymmetry", self.asymmetry, low=-1.0, high=1.0, low_open=True, high_open=True)
        _check_real("coulomb_voltage", self.coulomb_voltage, low=0.0)
        if self.coulomb_voltage > self.dead_zone:
            raise ValueError(f"coulomb_voltage ({self.coulomb_voltage}) must not exceed dead_zone "
                             f"({self.dead_zone}): kinetic friction <= static friction")
        _check_real("stribeck_velocity", self.stribeck_velocity, low=0.0)
        for f in fields(self):  # store plain floats (hashable, fast)
            object.__setattr__(self, f.name, float(getattr(self, f.name)))

    @property
    def friction_enabled(self) -> bool:
        """True when the dead zone (static friction) is on."""
        return self.dead_zone > 0.0

    def without_friction(self) -> "MotorParameters":
        """The same motor with dead zone and Coulomb friction switched off."""
        return replace(self, dead_zone=0.0, coulomb_voltage=0.0)

    def transfer_function(self, with_delay: bool = False, pade_order: int = 1):
        """G(s) = K / (s (tau s + 1)) as a python-control TransferFunction (V -> rad).

        ``with_delay`` multiplies by a Pade approximation of e^{-d s} of ``pade_order`` (4.5.2).
        """
        import control  # local import: only needed for analysis

        g = control.tf([self.gain], [self.time_constant, 1.0, 0.0])
        if with_delay and self.delay > 0:
            num, den = control.pade(self.delay, pade_order)
            g = g * control.tf(num, den)
        return g


def nominal_motor_parameters(datasheet: report_data.SRV02Datasheet | None = None,
                             **overrides: Any) -> MotorParameters:
    """Nominal model of report 4.1 from the SRV02 datasheet values.

    A_m = K_g eta_g k_t eta_m / R_m = 0.1284, B_tot = B_eq + K_g^2 eta_g k_t eta_m k_m / R_m
    = 0.084, K = A_m / B_tot = 1.53 rad/s/V, tau = J_eq / B_tot = 0.043 s. The nominal model is the
    linear K/(s(tau s + 1)): no delay ("the nominal model doesn't include the delay") and no
    friction; pass ``overrides`` (any MotorParameters field) to add them.
    """
    ds = datasheet if datasheet is not None else report_data.SRV02Datasheet()
    kw: dict[str, Any] = dict(gain=ds.gain, time_constant=ds.time_constant, delay=0.0,
                              dead_zone=0.0, coulomb_voltage=0.0)
    kw.update(overrides)
    return MotorParameters(**kw)


def identified_motor_parameters(motor: str = "final", **overrides: Any) -> MotorParameters:
    """Identified parameters of report 4.2-4.3.

    ``motor``: ``'a'`` (Table 1: K_A 1.534, tau_A 0.0439, d_A 0.01), ``'b'`` (Table 2: K_B 1.535,
    tau_B 0.0437, d_B 0.01) or ``'final'`` (4.3: K 1.53, tau 0.0439, d 0.01, the default).
    Dead zone (0.25 V) and saturation (10 V) as on the bench; ``overrides`` change any field.
    """
    if not isinstance(motor, str):
        raise ValueError(f"motor must be 'a', 'b' or 'final', got {motor!r}")
    key = motor.strip().lower().removeprefix("servo_").removeprefix("motor_")
    table = {"a": report_data.IDENTIFIED_A, "b": report_data.IDENTIFIED_B,
             "final": report_data.FINAL_MODEL}
    if key not in table:
        raise ValueError(f"motor must be 'a', 'b' or 'final', got {motor!r}")
    k, tau, d = table[key]
    kw: dict[str, Any] = dict(gain=k, time_constant=tau, delay=d)
    kw.update(overrides)
    return MotorParameters(**kw)


def continuous_model(gain: float, time_constant: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of x' = A x + B u for x = [theta, omega], G(s) = K/(s(tau s + 1)) (report 4.1)."""
    a = np.array([[0.0, 1.0], [0.0, -1.0 / time_constant]])
    b = np.array([[0.0], [gain / time_constant]])
    return a, b


def zoh_matrices(gain: float, time_constant: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (Phi, Gamma) of K/(s(tau s + 1)) over ``dt`` [s].

    Computed with the matrix exponential of the augmented matrix [[A, B], [0, 0]] (Van Loan):
    x[k+1] = Phi x[k] + Gamma u[k].
    """
    _check_real("dt", dt, low=0.0, low_open=True)
    a, b = continuous_model(gain, time_constant)
    m = np.zeros((3, 3))
    m[:2, :2] = a
    m[:2, 2:] = b
    import scipy.linalg  # lazy: importing it costs ~0.3 s and ~15 MB; only the fixed-tau plant and analysis need it

    e = scipy.linalg.expm(m * dt)
    return e[:2, :2].copy(), e[:2, 2].copy()


# ----------------------------------------------------------------------------------------------
# Closed-form propagation. Hand-written (instead of calling scipy/python-control every step)
# because (1) the friction events need the trajectory in closed form to find the stop time, and
# (2) a step must cost microseconds; scipy.linalg.expm alone costs ~20 us. Each branch is
# omega' = a omega + b, whose exact solution over t is
#     omega(t) = omega0 + (a omega0 + b) phi1(a, t)
#     theta(t) = theta0 + omega0 t + (a omega0 + b) phi2(a, t)
# with phi1 = (e^{at} - 1)/a and phi2 = (e^{at} - 1 - a t)/a^2 (the entries of the ZOH matrices).
# ----------------------------------------------------------------------------------------------

def phi12(a: float, t: float) -> tuple[float, float]:
    """phi1 = (e^{at}-1)/a, phi2 = (e^{at}-1-at)/a^2, accurate also for a t -> 0."""
    x = a * t
    if -1e-3 < x < 1e-3:
        # Series (truncation error < 1e-15 relative); avoids cancellation in expm1(x) - x.
        p1 = t * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x / 24.0)))
        p2 = t * t * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x / 120.0)))
        return p1, p2
    em1 = math.expm1(x)
    return em1 / a, (em1 - x) / (a * a)


def _time_to(a: float, z: float) -> float:
    """Time t >= 0 with phi1(a, t) = z (z >= 0); inf if never reached."""
    az = a * z
    if -1e-12 < az < 1e-12:
        return z
    if az <= -1.0:
        return math.inf
    return math.log1p(az) / a


class MotorConstants:
    """Per-step constants of one motor, precomputed from MotorParameters (internal)."""

    __slots__ = ("k_pos", "k_neg", "v_static", "v_kinetic", "w_s", "slope", "tau0")

    def __init__(self, p: MotorParameters) -> None:
        self.k_pos = p.gain * (1.0 + p.asymmetry)
        self.k_neg = p.gain * (1.0 - p.asymmetry)
        self.v_static = p.dead_zone
        self.v_kinetic = p.coulomb_voltage
        # Without static friction there is no band: the motor is linear (plus Coulomb 0).
        self.w_s = p.stribeck_velocity if p.dead_zone > 0.0 else 0.0
        # Friction slope on the Stribeck branch [V s/rad].
        self.slope = (p.dead_zone - p.coulomb_voltage) / self.w_s if self.w_s > 0 else 0.0
        self.tau0 = p.time_constant


def advance(theta: float, omega: float, mode: int, sgn: int, v: float, h: float,
            c: MotorConstants, tau: float,
            fast_coeffs: tuple[float, float] | None) -> tuple[float, float, int, int]:
    """Advance one motor over ``h`` seconds with constant net drive voltage ``v``.

    ``mode``/``sgn`` are the friction state (STUCK/BAND/FAST, direction +/-1). ``fast_coeffs`` =
    (phi1, phi2) of a = -1/tau over the full ``h`` when precomputed (fixed tau), else None.
    Returns the new (theta, omega, mode, sgn). Exact for piecewise-linear friction.
    """
    ke = c.k_pos if v >= 0.0 else c.k_neg
    ws = c.w_s
    vs = c.v_static
    t_left = h
    for _ in range(_MAX_EVENTS):
        if mode == STUCK:
            if -vs <= v <= vs:
                return theta, 0.0, STUCK, 0
            sgn = 1 if v > 0.0 else -1
            omega = 0.0
            mode = BAND if ws > 0.0 else FAST
            continue
        if mode == FAST:
            a = -1.0 / tau
            d0 = (ke * (v - sgn * c.v_kinetic) - omega) / tau      # omega' at the start
            if fast_coeffs is not None and t_left == h:
                p1, p2 = fast_coeffs
            else:
                p1, p2 = phi12(a, t_left)
            w1 = omega + d0 * p1
            if sgn * w1 >= ws or d0 == 0.0:
                return theta + omega * t_left + d0 * p2, w1, FAST, sgn
            target = sgn * ws            # leaves the fast branch inside this step
        else:  # BAND
            a = (ke * c.slope - 1.0) / tau
            d0 = (ke * (v - sgn * vs) + ke * c.slope * omega - omega) / tau
            if d0 == 0.0:                # fixed point of the branch
                return theta + omega * t_left, omega, BAND, sgn
            target = sgn * ws if sgn * d0 > 0.0 else 0.0
        t_ev = _time_to(a, (target - omega) / d0)
        if t_ev >= t_left:
            p1, p2 = phi12(a, t_left)
            return theta + omega * t_left + d0 * p2, omega + d0 * p1, mode, sgn
        p1, p2 = phi12(a, t_ev)
        theta += omega * t_ev + d0 * p2
        omega = target
        t_left -= t_ev
        if target != 0.0:               # crossed |omega| = ws
            mode = FAST if mode == BAND else BAND
            continue
        # Speed reached zero: stick (static friction holds) or reverse.
        if -vs <= v <= vs:
            return theta, 0.0, STUCK, 0
        sgn = 1 if v > 0.0 else -1
        mode = BAND if ws > 0.0 else FAST
    # Pathological ping-pong at a branch boundary (round-off): keep the state as is.
    return theta + omega * t_left, omega, mode, sgn


def initial_mode(omega: float, c: MotorConstants) -> tuple[int, int]:
    """Friction mode for a state set by reset()."""
    if omega == 0.0:
        return STUCK, 0
    sgn = 1 if omega > 0 else -1
    return (BAND if abs(omega) < c.w_s else FAST), sgn

