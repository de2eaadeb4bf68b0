"""The configuration of the servo driver's safety layer (:mod:`pantograph_driver.safety`).

Voltage limit, slew rate, command watchdog, command age, joint limits and the workspace guard; its
states; the check of a pose against the limits. SI units (V, V/s, s, rad). Pure Python, no ROS
import.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence, Tuple

import numpy as np

__all__ = ["HARD_VOLTAGE_LIMIT", "SAFETY_PARAMETERS", "SafetyConfig", "SafetyState",
           "WorkspaceGuard", "pose_violations",
           "workspace_guard"]

#: The motors' rated range (report §4.3, |V| <= 10 V); no configuration may exceed it.
HARD_VOLTAGE_LIMIT = 10.0

#: The driver's parameters of a SafetyConfig, which may change at run time.
SAFETY_PARAMETERS = ("voltage_limit", "slew_rate", "watchdog_periods", "max_command_age",
                     "joint_min", "joint_max")

#: ``guard(theta_a, theta_b) -> list of violation messages`` (empty = inside), angles in rad.
WorkspaceGuard = Callable[[float, float], Sequence[str]]


def _pose_pair(caller: str, positions: Any) -> Tuple[float, float]:
    """Two joint angles [rad] as floats; ValueError naming ``caller`` otherwise."""
    try:
        if len(positions) != 2:
            raise ValueError
        return float(positions[0]), float(positions[1])
    except (TypeError, ValueError, IndexError):
        raise ValueError(f"{caller}: positions must be 2 joint angles in rad, "
                         f"got {positions!r}") from None


class SafetyState(enum.Enum):
    """Driver output state. Only ENABLED ever produces a non-zero voltage."""

    DISABLED = "DISABLED"
    ENABLED = "ENABLED"
    ESTOPPED = "ESTOPPED"
    FAULT = "FAULT"


def _finite_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"SafetyConfig.{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"SafetyConfig.{name} must be finite, got {value!r}")
    return value


def _pair(name: str, value: Any) -> Tuple[float, float]:
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"SafetyConfig.{name} must be two numbers (servo_a, servo_b) in rad, got "
                         f"{value!r}") from None
    if len(items) != 2:
        raise ValueError(f"SafetyConfig.{name} must be two numbers (servo_a, servo_b) in rad, got "
                         f"{value!r}")
    return (_finite_number(name, items[0]), _finite_number(name, items[1]))


@dataclass(frozen=True)
class SafetyConfig:
    """Safety parameters (SI units). Invalid values raise ``ValueError`` naming the field.

    Attributes
    ----------
    voltage_limit:
        Output clamp in V, 0 < limit <= 10 (:data:`HARD_VOLTAGE_LIMIT`).
    slew_rate:
        Maximum rate of change of the output in V/s (> 0; ``math.inf`` = no limit).
    watchdog_periods:
        Integer N >= 1: the N-th consecutive tick without a new valid command
        outputs 0 V.
    max_command_age:
        Stale/future command rejection window in s (>= ``period``).
    period:
        Nominal tick period of the driver in s (the slew limit's largest ``dt``,
        and the unit of the watchdog time ``watchdog_periods * period``).
    joint_min, joint_max:
        Joint limits (servo_a, servo_b) in rad. The defaults (+/- pi/2) are a
        sanity bound only: set the bench's real limits.
    workspace_guard:
        Optional ``guard(theta_a, theta_b) -> list[str]`` of violated constraints
        (e.g. pantograph_kinematics' workspace check); called every tick.
    """

    voltage_limit: float = HARD_VOLTAGE_LIMIT
    slew_rate: float = 2000.0
    watchdog_periods: int = 10
    max_command_age: float = 0.05
    period: float = 0.001
    joint_min: Tuple[float, float] = (-math.pi / 2, -math.pi / 2)
    joint_max: Tuple[float, float] = (math.pi / 2, math.pi / 2)
    workspace_guard: Optional[WorkspaceGuard] = field(default=None, compare=False)

    def __post_init__(self) -> None:
        limit = _finite_number("voltage_limit", self.voltage_limit)
        if not 0.0 < limit <= HARD_VOLTAGE_LIMIT:
            raise ValueError(
                f"SafetyConfig.voltage_limit must be in (0, {HARD_VOLTAGE_LIMIT}] V, got "
                f"{self.voltage_limit!r}"
            )
        if isinstance(self.slew_rate, bool) or not isinstance(
                self.slew_rate, (int, float, np.integer, np.floating)):
            raise ValueError("SafetyConfig.slew_rate must be a number in V/s, got "
                             f"{self.slew_rate!r}")
        slew = float(self.slew_rate)
        if math.isnan(slew) or slew <= 0.0:
            raise ValueError("SafetyConfig.slew_rate must be > 0 V/s (inf = unlimited), got "
                             f"{self.slew_rate!r}")
        n = self.watchdog_periods
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"SafetyConfig.watchdog_periods must be an integer >= 1, got {n!r}")
        period = _finite_number("period", self.period)
        if period <= 0.0:
            raise ValueError(f"SafetyConfig.period must be > 0 s, got {self.period!r}")
        age = _finite_number("max_command_age", self.max_command_age)
        if age < period:
            raise ValueError(
                f"SafetyConfig.max_command_age must be >= period ({period} s): a command answers "
                "the "
                f"previous tick, got {self.max_command_age!r}"
            )
        jmin = _pair("joint_min", self.joint_min)
        jmax = _pair("joint_max", self.joint_max)
        for i, joint in enumerate(("servo_a", "servo_b")):
            if not jmin[i] < jmax[i]:
                raise ValueError(
                    f"SafetyConfig.joint_min must be below joint_max for {joint}: {jmin[i]} >= "
                    f"{jmax[i]} rad"
                )
        if self.workspace_guard is not None and not callable(self.workspace_guard):
            raise ValueError("SafetyConfig.workspace_guard must be callable or None, got "
                             f"{self.workspace_guard!r}")
        for name, value in (
            ("voltage_limit", limit),
            ("slew_rate", slew),
            ("watchdog_periods", int(n)),
            ("period", period),
            ("max_command_age", age),
            ("joint_min", jmin),
            ("joint_max", jmax),
        ):
            object.__setattr__(self, name, value)

    @classmethod
    def from_parameters(cls, values: dict[str, Any], period: float,
                        guard: Optional[WorkspaceGuard] = None) -> "SafetyConfig":
        """Build the configuration from the driver's parameters by name.

        ``voltage_limit``, ``slew_rate``, ``watchdog_periods``, ``max_command_age``, ``joint_min``,
        ``joint_max``; its ``period`` [s] and the workspace ``guard``.
        """
        return cls(voltage_limit=float(values["voltage_limit"]),
                   slew_rate=float(values["slew_rate"]),
                   watchdog_periods=int(values["watchdog_periods"]),
                   max_command_age=float(values["max_command_age"]), period=period,
                   joint_min=tuple(values["joint_min"]), joint_max=tuple(values["joint_max"]),
                   workspace_guard=guard)

    @property
    def watchdog_time(self) -> float:
        """Nominal command-watchdog time in s (``watchdog_periods * period``)."""
        return self.watchdog_periods * self.period



def workspace_guard(bar_length: float) -> WorkspaceGuard:
    """Return the safe-workspace check of pantograph_kinematics as a guard.

    For the linkage of bars ``bar_length`` [m], as a safety-layer guard (angles -> reasons).
    """
    from pantograph_kinematics.kinematics import Linkage
    from pantograph_kinematics.workspace import Workspace

    workspace = Workspace(Linkage(bar_length=bar_length))

    def guard(theta_a: float, theta_b: float) -> list[str]:
        return [v.message for v in workspace.check_joints(theta_a, theta_b)]

    return guard


def pose_violations(cfg: SafetyConfig, p0: float,
                    p1: float) -> Tuple[Tuple[str, ...], Optional[Exception]]:
    """Return the constraints the pose (p0, p1) [rad] violates.

    Joint limits, then the workspace guard's messages; and the exception the guard raised (None if
    it did not: then its message is a violation too).
    """
    jmin = cfg.joint_min
    jmax = cfg.joint_max
    found = None
    error = None
    if p0 < jmin[0] or p0 > jmax[0]:
        found = [f"joint limit: servo_a at {p0:.4f} rad outside [{jmin[0]:.4f}, {jmax[0]:.4f}]"]
    if p1 < jmin[1] or p1 > jmax[1]:
        msg = f"joint limit: servo_b at {p1:.4f} rad outside [{jmin[1]:.4f}, {jmax[1]:.4f}]"
        found = [msg] if found is None else found + [msg]
    guard = cfg.workspace_guard
    if guard is not None:
        try:
            msgs = guard(p0, p1)
        except Exception as exc:  # a broken guard must stop the motors, not the driver
            error = exc
            msgs = [f"workspace guard failed: {exc}"]
        if msgs:
            extra = [f"workspace: {m}" for m in msgs]
            found = extra if found is None else found + extra
    return (tuple(found) if found else ()), error
