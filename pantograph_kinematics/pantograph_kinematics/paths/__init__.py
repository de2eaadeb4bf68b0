"""Cartesian path generation and timing for the pantograph end effector.

Modules: :mod:`.time_law` (limits and time laws), :mod:`.curves` (curves and timed segments),
:mod:`.trajectory` (the validated :class:`Trajectory`), :mod:`.generators` (the generators),
:mod:`.shapes` (circle and Lissajous figure).

Pure Python/numpy, no ROS import. Units: m, m/s, m/s^2, rad, s.

Every trajectory is a sequence of segments, each a geometric curve (line, circular arc,
parametric shape, or a timed cubic spline) driven by an analytic time law, so it can be
sampled exactly at any time and any rate (:meth:`Trajectory.sample`,
:meth:`Trajectory.sample_many`); the :class:`Trajectory` also stores samples at a fixed
``sample_period``. Every trajectory starts and ends at rest, keeps ``|v| <= max_velocity``
and ``|a| <= max_acceleration`` (Euclidean norms of the Cartesian vectors), and is checked
against a :class:`~pantograph_kinematics.workspace.Workspace` on a dense time grid before a
generator returns it; a violation raises ValueError naming the constraint, the sample and
its time. Joint references (q, qd, qdd) come from the inverse kinematics, ``J^-1`` and the
``J_dot q_dot`` correction (:func:`~pantograph_kinematics.differential.joint_references`).

Time laws: rest-to-rest moves use the time-optimal trapezoidal velocity profile (closed
form, hand-written because the profile must be evaluated analytically and vectorised at
arbitrary times), or, if ``PathLimits.max_jerk`` is set, the jerk-limited profile computed by
``ruckig`` (its phase polynomials are then evaluated here, again analytically).
Shapes (report 5.5 square, 6.7 circle at 1.25 rad/s, Figure 53-like Lissajous figure
eight) ramp their parameter in and out so they start and end at rest.
"""

from .curves import _Parametric  # noqa: F401  (tests check its scalar fast path)
from .generators import (
    concatenate,
    from_timed_points,
    hold,
    point_to_point,
    polyline,
    square,
    with_approach,
)
from .shapes import circle, lissajous
from .time_law import PathLimits
from .trajectory import Point, Trajectory, TrajectorySample, default_center

__all__ = [
    "PathLimits",
    "Point",
    "Trajectory",
    "TrajectorySample",
    "default_center",
    "hold",
    "point_to_point",
    "polyline",
    "square",
    "circle",
    "lissajous",
    "from_timed_points",
    "concatenate",
    "with_approach",
]
