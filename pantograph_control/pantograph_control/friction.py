"""Friction of a servo joint as an equivalent voltage, for feed-forward (report 4.2.5).

The simulator's friction (pantograph_sim.motor) is a dead zone of 0.25 V at rest (report 4.2.5)
falling along a Stribeck branch to the Coulomb level as the joint speeds up. The MPC
(:mod:`pantograph_control.mpc_runtime`) and the state-feedback controllers
(:mod:`pantograph_control.controllers`) add this curve to their command so that their linear
models need not carry it. No ROS import, numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from pantograph_common import report

__all__ = ["FrictionCompensation", "nonneg"]


def nonneg(name: str, value: Any) -> float:
    """``value`` as a finite float >= 0 (ValueError naming ``name`` otherwise)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


@dataclass(frozen=True)
class FrictionCompensation:
    """Friction of one joint as an equivalent voltage [V] versus its velocity [rad/s].

    Report 4.2.5; the simulator's curve, pantograph_sim.motor: ``static_v`` at rest (the dead
    zone, 0.25 V), falling linearly to ``coulomb_v`` at ``stribeck_velocity`` and constant above;
    odd in the velocity, its sign smoothed linearly over |w| < ``smoothing_velocity``.
    ``static_v = 0``: off.
    """

    static_v: float = report.DEAD_ZONE_V
    coulomb_v: float = 0.0
    stribeck_velocity: float = report.STRIBECK_VELOCITY
    smoothing_velocity: float = 0.02

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, nonneg(f.name, getattr(self, f.name)))
        if self.coulomb_v > self.static_v:
            raise ValueError(f"coulomb_v ({self.coulomb_v} V) must not exceed static_v "
                             f"({self.static_v} V)")
        if self.smoothing_velocity <= 0:
            raise ValueError("smoothing_velocity must be > 0 rad/s, "
                             f"got {self.smoothing_velocity}")

    @property
    def enabled(self) -> bool:
        return self.static_v > 0.0

    def voltage(self, velocity: Any) -> np.ndarray:
        """V_f(w) [V] for velocities ``w`` [rad/s] (array), the voltage friction takes away."""
        w = np.asarray(velocity, dtype=float)
        speed = np.abs(w)
        if self.stribeck_velocity > 0:
            fall = ((self.static_v - self.coulomb_v)
                    * np.minimum(speed / self.stribeck_velocity, 1.0))
        else:
            fall = np.full_like(speed, self.static_v - self.coulomb_v)
        return (self.static_v - fall) * np.clip(w / self.smoothing_velocity, -1.0, 1.0)

    def voltage_at(self, w: float) -> float:
        """Return :meth:`voltage` of one velocity ``w`` [rad/s] in Python floats [V].

        A controller's per-tick path: no numpy dispatch.
        """
        return self.toward_at(w, w, self.smoothing_velocity)

    def toward(self, velocity: Any, direction: Any, smoothing: float) -> np.ndarray:
        """:meth:`toward_at` of arrays of velocities and directions [rad/s] (V)."""
        speed = np.abs(np.asarray(velocity, dtype=float))
        if self.stribeck_velocity > 0:
            fall = ((self.static_v - self.coulomb_v)
                    * np.minimum(speed / self.stribeck_velocity, 1.0))
        else:
            fall = np.full_like(speed, self.static_v - self.coulomb_v)
        return ((self.static_v - fall)
                * np.clip(np.asarray(direction, dtype=float) / smoothing, -1.0, 1.0))

    def toward_at(self, w: float, direction: float, smoothing: float) -> float:
        """Return the friction [V] a joint at velocity ``w`` [rad/s] must overcome to move on.

        It moves in the direction of ``direction`` [rad/s] (a reference's velocity): the curve's
        magnitude at ``|w|`` (the full ``static_v`` at rest, the break-away), its sign that of
        ``direction``, smoothed linearly over ``|direction| < smoothing`` [rad/s]. A tracking law's
        compensation: at a velocity reversal of its reference it drives the joint through the
        static friction in the new direction at once, where :meth:`voltage_at` of a joint at rest
        gives 0 V.
        """
        speed = abs(w)
        drop = self.static_v - self.coulomb_v
        if self.stribeck_velocity > 0:
            fall = drop * min(speed / self.stribeck_velocity, 1.0)
        else:
            fall = drop
        s = direction / smoothing
        s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
        return (self.static_v - fall) * s


def without_compensation(applied, sent, current) -> list[float]:
    """Return the voltage ``applied`` to each joint (V) less the friction compensation it carries.

    The friction part of the newest sent command it equals, per joint (``sent``: (command,
    friction, ...) tuples, oldest first), else ``current`` (a slew-limited or clamped voltage
    matches none). What a linear model of the plant is to be fed with (the MPC's estimator, the
    dead-time predictor).
    """
    out = [float(applied[0]) - float(current[0]), float(applied[1]) - float(current[1])]
    for j in range(2):
        a = float(applied[j])
        for command, friction, *_ in reversed(sent):
            if command[j] == a:
                out[j] = a - friction[j]
                break
    return out
