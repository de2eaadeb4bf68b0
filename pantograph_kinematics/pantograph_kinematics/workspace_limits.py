"""The limits of the pantograph's safe workspace and what a violation of them says.

Report section 3, with the DESIGN section 6 errata;
:class:`~pantograph_kinematics.workspace.Workspace` checks them. Pure Python/numpy, no ROS import.
Angles in rad, lengths in m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import List, Tuple

import numpy as np

__all__ = ["CONSTRAINTS", "Violation", "WorkspaceLimits", "format_violations"]

_DEG = math.pi / 180.0

CONSTRAINTS: Tuple[str, ...] = (
    "not_finite",
    "unreachable",
    "lambda_a_min",
    "lambda_a_max",
    "lambda_b_min",
    "lambda_b_max",
    "alpha_min",
    "theta_a_min",
    "theta_a_max",
    "theta_b_min",
    "theta_b_max",
)
"""Every constraint name a :class:`Violation` can carry, in reporting order."""


@dataclass(frozen=True)
class WorkspaceLimits:
    """Limits of the safe workspace, all in rad (report section 3, DESIGN section 6).

    Defaults: lambda_A, lambda_B in [10, 150] deg, alpha >= 20 deg, theta_a and theta_b in
    [-90, 90] deg (the joint limits are not in the report: set the ones of your machine).
    """

    lambda_a_min: float = 10.0 * _DEG
    lambda_a_max: float = 150.0 * _DEG
    lambda_b_min: float = 10.0 * _DEG
    lambda_b_max: float = 150.0 * _DEG
    alpha_min: float = 20.0 * _DEG
    theta_a_min: float = -90.0 * _DEG
    theta_a_max: float = 90.0 * _DEG
    theta_b_min: float = -90.0 * _DEG
    theta_b_max: float = 90.0 * _DEG

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.floating, np.integer)
            ):
                raise ValueError(
                    f"WorkspaceLimits.{f.name} must be a real number in rad, got {value!r}"
                )
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f"WorkspaceLimits.{f.name} must be finite, got {value!r}")
            object.__setattr__(self, f.name, value)
        for side in ("a", "b"):
            lo = getattr(self, f"lambda_{side}_min")
            hi = getattr(self, f"lambda_{side}_max")
            if not (0.0 <= lo < hi <= math.pi):
                raise ValueError(
                    f"WorkspaceLimits: need 0 <= lambda_{side}_min < lambda_{side}_max <= pi rad, "
                    f"got [{lo!r}, {hi!r}]"
                )
            lo = getattr(self, f"theta_{side}_min")
            hi = getattr(self, f"theta_{side}_max")
            if not (-math.pi <= lo < hi <= math.pi):
                raise ValueError(
                    f"WorkspaceLimits: need -pi <= theta_{side}_min < theta_{side}_max <= pi rad, "
                    f"got [{lo!r}, {hi!r}]"
                )
        if not (0.0 < self.alpha_min < 0.5 * math.pi):
            raise ValueError(
                f"WorkspaceLimits.alpha_min must be in (0, pi/2) rad, got {self.alpha_min!r}"
            )

    @classmethod
    def from_degrees(cls, **kwargs: float) -> "WorkspaceLimits":
        """Build from the same fields, given in degrees (e.g. ``from_degrees(alpha_min=25)``)."""
        return cls(**{k: float(v) * _DEG for k, v in kwargs.items()})


@dataclass
class Violation:
    """One failed constraint.

    Attributes:
        constraint: stable name, one of :data:`CONSTRAINTS`.
        index: sample index in the checked path (0 for a single point / joint pair); for a
            path, the first failing sample.
        value: the quantity at that sample (rad for angles, m for ``unreachable``; the
            offending coordinate for ``not_finite``).
        limit: the bound it broke (same unit; NaN for ``not_finite``).
        margin: by how much it broke it, >= 0 (rad or m; NaN for ``not_finite``).
        message: human-readable, naming the constraint, the sample and the values.
        count: number of failing samples (1 for a point).
    """

    constraint: str
    index: int
    value: float
    limit: float
    margin: float
    message: str
    count: int = 1

    def __str__(self) -> str:
        return self.message


def format_violations(violations: List[Violation]) -> str:
    """One line joining the messages (for exceptions and service responses)."""
    return "; ".join(v.message for v in violations)


def _fmt(value: float, is_angle: bool) -> str:
    if is_angle:
        return f"{math.degrees(value):.3f} deg"
    return f"{value * 1000.0:.3f} mm"

