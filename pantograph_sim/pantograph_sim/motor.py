"""One SRV02 servo: friction-aware exact propagation (the simulator's motor).

Pure Python, no ROS. Units: rad, rad/s, V, s. The parameters are the plant model's joint
(:class:`pantograph_common.model.JointModel`, here ``MotorParameters``).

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
  with a residual voltage below the dead zone (5.1, 5.3, 5.4.1): the low-speed branch produces
  that.
* when the speed reaches zero inside a step the motor sticks (velocity exactly 0) if |V| <=
  ``dead_zone``; otherwise it reverses. No chattering: the stop time is computed exactly.

Each friction branch is linear, so the motion is integrated exactly (closed form of the matrix
exponential) between events (speed crossing 0 or +/- stribeck_velocity), the event times being
found in closed form as well.
"""

from __future__ import annotations

import math
from typing import Any

from pantograph_common import report
from pantograph_common.model import JointModel

__all__ = [
    "MotorParameters",
    "nominal_motor_parameters",
    "identified_motor_parameters",
    "phi12",
]

#: The parameters of one servo are the plant model's joint (pantograph_common.model.JointModel).
MotorParameters = JointModel

# Mode of a motor's friction state machine.
STUCK = 0   # omega == 0 exactly, held by static friction
BAND = 1    # 0 < |omega| < stribeck_velocity: friction on the falling (Stribeck) branch
FAST = 2    # |omega| >= stribeck_velocity: friction = coulomb_voltage

_MAX_EVENTS = 12  # friction events handled inside one sub-step (a handful at most in practice)


def nominal_motor_parameters(datasheet: report.SRV02Datasheet | None = None,
                             **overrides: Any) -> JointModel:
    """Nominal model of report 4.1 from the SRV02 datasheet values.

    A_m = K_g eta_g k_t eta_m / R_m = 0.1284, B_tot = B_eq + K_g^2 eta_g k_t eta_m k_m / R_m
    = 0.084, K = A_m / B_tot = 1.53 rad/s/V, tau = J_eq / B_tot = 0.043 s. The nominal model is the
    linear K/(s(tau s + 1)): no delay ("the nominal model doesn't include the delay") and no
    friction; pass ``overrides`` (any JointModel field) to add them.
    """
    return JointModel.from_datasheet(datasheet, **overrides)


def identified_motor_parameters(motor: str = "final", **overrides: Any) -> JointModel:
    """Return the identified parameters of report 4.2-4.3.

    ``motor``: ``'a'`` (Table 1 averages), ``'b'`` (Table 2 averages) or ``'final'`` (4.3, the
    default); see :mod:`pantograph_common.report`. Dead zone and saturation as on the bench;
    ``overrides`` change any field.
    """
    if not isinstance(motor, str):
        raise ValueError(f"motor must be 'a', 'b' or 'final', got {motor!r}")
    key = motor.strip().lower().removeprefix("servo_").removeprefix("motor_")
    table = {"a": report.IDENTIFIED_A, "b": report.IDENTIFIED_B, "final": report.FINAL_MODEL}
    if key not in table:
        raise ValueError(f"motor must be 'a', 'b' or 'final', got {motor!r}")
    k, tau, d = table[key]
    kw: dict[str, Any] = dict(gain=k, time_constant=tau, delay=d)
    kw.update(overrides)
    return JointModel(**kw)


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

    def __init__(self, p: JointModel) -> None:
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

