"""Linkage geometry of the 2-DOF pantograph (five-bar linkage, four bars of length L_b).

Pure Python/numpy, no ROS import. SI units throughout: metres, radians, seconds.
Inches appear only at the report boundary (:func:`inches_to_m`, :func:`m_to_inches`).

Frame and names (report section 2, Figures 5-7): joint A (servo A) at the origin, joint B
(servo B) at ``(2 L_b, 0)``; ``theta_a`` is the angle of bar AC from the X axis, ``theta_b``
the angle of bar BD from the Y axis, both counter-clockwise positive::

    C = L_b (cos theta_a, sin theta_a)
    D = (2 L_b - L_b sin theta_b, L_b cos theta_b)

E is the end effector, joined to C and D by the passive bars CE and DE. The home pose
``theta_a = theta_b = 0`` puts E at ``(L_b, L_b)``; there the Jacobian is
``L_b [[0, -1], [1, 0]]`` (condition number 1).

Working configuration (report Figure 7), which both the forward and the inverse kinematics
assume: E lies counter-clockwise of C->D by alpha (eq. 5-6), C lies clockwise of A->E by
phi_A, D clockwise of B->E by phi_B (eq. 12-13). The quadrant-safe ``atan2`` replaces the
report's ``arctan`` in eq. 4, 12 and 13.

The velocity and acceleration maps are in :mod:`pantograph_kinematics.differential`.

Invalid input policy: every function raises :class:`ValueError` for unreachable points /
joint angles that cannot close the linkage / non-finite values, for scalars and for arrays
alike, unless called with ``nan_on_invalid=True``, in which case the offending entries are
NaN and nothing is raised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Tuple, Union

import numpy as np

ArrayLike = Union[float, np.ndarray]

INCH = 0.0254
"""One inch in metres (exact)."""

_TOL = 1e-12  # relative slack on arccos arguments: round-off at the reach limits, not reach
_HALF_PI = 0.5 * math.pi


def inches_to_m(value: ArrayLike) -> ArrayLike:
    """Convert inches (the report's unit) to metres. Works on scalars and arrays."""
    if isinstance(value, (int, float)):
        return float(value) * INCH
    return np.asarray(value, dtype=float) * INCH


def m_to_inches(value: ArrayLike) -> ArrayLike:
    """Convert metres to inches (for comparison with the report only)."""
    if isinstance(value, (int, float)):
        return float(value) / INCH
    return np.asarray(value, dtype=float) / INCH


@dataclass(frozen=True)
class Linkage:
    """Geometry of the linkage.

    Attributes:
        bar_length: L_b in m, the common length of the four bars; also half the distance
            between the servo axes A and B. The report does not give it; the default 0.1524 m
            (6 in) is the smallest half-inch value for which the three test points of report
            5.4 satisfy the safe-workspace constraints (DESIGN section 6). Measure yours.
    """

    bar_length: float = 0.1524

    def __post_init__(self) -> None:
        value = self.bar_length
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            raise ValueError(f"bar_length must be a real number in m, got {value!r}")
        value = float(value)
        if not math.isfinite(value) or value <= 0.0:
            raise ValueError(f"bar_length must be finite and > 0 m, got {value!r}")
        object.__setattr__(self, "bar_length", value)

    @classmethod
    def from_inches(cls, bar_length_in: float) -> "Linkage":
        """Build from a bar length given in inches."""
        return cls(bar_length=float(bar_length_in) * INCH)

    @property
    def home(self) -> Tuple[float, float]:
        """End-effector position (m) at the home pose theta_a = theta_b = 0: (L_b, L_b)."""
        return (self.bar_length, self.bar_length)

    @property
    def base_b(self) -> Tuple[float, float]:
        """Position of joint B (servo B axis) in m."""
        return (2.0 * self.bar_length, 0.0)


DEFAULT_LINKAGE = Linkage()
HOME_JOINTS: Tuple[float, float] = (0.0, 0.0)
"""Joint angles (rad) of the home pose (report section 2, Figure 5)."""


class LinkagePoints(NamedTuple):
    """Joint positions in m, each an array of shape (..., 2) (x, y)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    E: np.ndarray


class LinkageAngles(NamedTuple):
    """Intermediate angles (rad) and lengths (m) of report sections 2.1-2.2, arrays (...).

    ``alpha`` is the signed angle from C->D to C->E, ``lambda_a`` the signed angle at C
    from C->E to C->A, ``lambda_b`` the signed angle at D from D->E to D->B: all positive in
    the working configuration, so a negative value means the linkage is in another
    assembly mode. ``beta`` is the angle of C->D from the X axis; ``p = |CD|``,
    ``m = |AE|``, ``n = |BE|``.
    """

    alpha: np.ndarray
    beta: np.ndarray
    lambda_a: np.ndarray
    lambda_b: np.ndarray
    p: np.ndarray
    m: np.ndarray
    n: np.ndarray


def _is_scalar(a: object, b: object) -> bool:
    # float covers numpy.float64; bools are ints, harmless here.
    return isinstance(a, (float, int)) and isinstance(b, (float, int))


def _first_index(mask: np.ndarray) -> Tuple[int, ...]:
    idx = np.argwhere(mask)[0]
    return tuple(int(i) for i in idx)


def _scalar_pair(a: float, b: float, what: str, name_a: str, name_b: str,
                 nan_on_invalid: bool) -> Tuple[float, float]:
    """Return ``(float(a), float(b))`` if both are finite.

    Otherwise return ``(nan, nan)`` when ``nan_on_invalid``, else raise ValueError naming
    ``what`` and both values.
    """
    af = float(a)
    bf = float(b)
    if math.isfinite(af) and math.isfinite(bf):
        return af, bf
    if nan_on_invalid:
        return math.nan, math.nan
    raise ValueError(f"{what} must be finite, got {name_a}={af!r}, {name_b}={bf!r}")


def _nan_where_bad(bad: np.ndarray, u: np.ndarray, v: np.ndarray, nan_on_invalid: bool,
                   describe: Callable[[Tuple[int, ...]], str]) -> Tuple[np.ndarray, np.ndarray]:
    """Return ``(u, v)`` with NaN where ``bad`` holds.

    Unless ``nan_on_invalid``, any bad entry raises ValueError with ``describe(first bad
    index)`` instead.
    """
    if not np.any(bad):
        return u, v
    if not nan_on_invalid:
        raise ValueError(describe(_first_index(bad)))
    return np.where(bad, np.nan, u), np.where(bad, np.nan, v)


def _check_linkage(linkage: Linkage) -> float:
    if not isinstance(linkage, Linkage):
        raise ValueError(f"linkage must be a Linkage, got {type(linkage).__name__}")
    return linkage.bar_length


# ----------------------------------------------------------------------------------------
# Forward kinematics (report 2.1)
# ----------------------------------------------------------------------------------------

def forward_kinematics(
    theta_a: ArrayLike,
    theta_b: ArrayLike,
    linkage: Linkage = DEFAULT_LINKAGE,
    *,
    nan_on_invalid: bool = False,
) -> Tuple[ArrayLike, ArrayLike]:
    """End-effector position (x, y) in m from the servo angles (rad). Report 2.1, eq. 1-6.

    ``p = |CD| = 2 L_b cos(alpha)``, ``beta = atan2(D_y - C_y, D_x - C_x)``,
    ``E = C + L_b (cos(alpha + beta), sin(alpha + beta))``.

    Scalars in -> floats out (fast ``math`` path); arrays broadcast and come out as arrays.
    Raises ValueError if an angle is not finite or the linkage cannot close (p > 2 L_b),
    unless ``nan_on_invalid`` (then those entries are NaN).
    """
    L = _check_linkage(linkage)
    if _is_scalar(theta_a, theta_b):
        ta, tb = _scalar_pair(
            theta_a, theta_b, "joint angles", "theta_a", "theta_b", nan_on_invalid
        )
        if math.isnan(ta):
            return math.nan, math.nan
        cx = L * math.cos(ta)
        cy = L * math.sin(ta)
        dx = L * (2.0 - math.sin(tb))
        dy = L * math.cos(tb)
        ex = dx - cx
        ey = dy - cy
        c = math.hypot(ex, ey) / (2.0 * L)
        if c > 1.0 + _TOL:
            if nan_on_invalid:
                return math.nan, math.nan
            raise ValueError(
                f"linkage cannot close at theta_a={ta:.6g} rad, theta_b={tb:.6g} rad: "
                f"|CD| = {2.0 * L * c:.6g} m > 2 L_b = {2.0 * L:.6g} m"
            )
        ang = math.acos(min(c, 1.0)) + math.atan2(ey, ex)
        return cx + L * math.cos(ang), cy + L * math.sin(ang)

    ta, tb = np.broadcast_arrays(
        np.asarray(theta_a, dtype=float), np.asarray(theta_b, dtype=float)
    )
    with np.errstate(invalid="ignore"):
        cx = L * np.cos(ta)
        cy = L * np.sin(ta)
        ex = L * (2.0 - np.sin(tb)) - cx
        ey = L * np.cos(tb) - cy
        c = np.hypot(ex, ey) / (2.0 * L)
        bad = ~np.isfinite(c) | (c > 1.0 + _TOL)
        ang = np.arccos(np.minimum(c, 1.0)) + np.arctan2(ey, ex)
        x = cx + L * np.cos(ang)
        y = cy + L * np.sin(ang)
    return _nan_where_bad(bad, x, y, nan_on_invalid, lambda i: (
        f"forward kinematics undefined at {int(bad.sum())} of {bad.size} entries "
        f"(first at index {i}: theta_a={float(ta[i])!r}, theta_b={float(tb[i])!r}): "
        "angles not finite or linkage cannot close (|CD| > 2 L_b)"
    ))


# ----------------------------------------------------------------------------------------
# Inverse kinematics (report 2.2)
# ----------------------------------------------------------------------------------------

def _ik_arrays(x: np.ndarray, y: np.ndarray, L: float):
    """Vectorised IK core: returns theta_a, theta_b, lambda_a, lambda_b, m, n, bad mask."""
    two_l2 = 2.0 * L * L
    with np.errstate(invalid="ignore"):
        m2 = x * x + y * y
        bx = 2.0 * L - x
        n2 = bx * bx + y * y
        ca = 1.0 - m2 / two_l2
        cb = 1.0 - n2 / two_l2
        bad = ~(np.isfinite(ca) & np.isfinite(cb)) | (ca < -1.0 - _TOL) | (cb < -1.0 - _TOL)
        lam_a = np.arccos(np.clip(ca, -1.0, 1.0))
        lam_b = np.arccos(np.clip(cb, -1.0, 1.0))
        theta_a = np.arctan2(y, x) - 0.5 * (math.pi - lam_a)
        theta_b = np.arctan2(bx, y) - 0.5 * (math.pi - lam_b)
    return theta_a, theta_b, lam_a, lam_b, np.sqrt(m2), np.sqrt(n2), bad


def inverse_kinematics(
    x: ArrayLike,
    y: ArrayLike,
    linkage: Linkage = DEFAULT_LINKAGE,
    *,
    nan_on_invalid: bool = False,
) -> Tuple[ArrayLike, ArrayLike]:
    """Servo angles (theta_a, theta_b) in rad for an end-effector position (m). Report 2.2.

    ``m = |AE|``, ``n = |BE|`` (eq. 7-8); ``lambda = arccos((2 L_b^2 - m^2) / (2 L_b^2))``
    (eq. 9-10); ``phi = (pi - lambda) / 2``; ``theta_a = atan2(E_y, E_x) - phi_A`` and
    ``theta_b = atan2(2 L_b - E_x, E_y) - phi_B`` (eq. 11-13). Working configuration of
    Figure 7. Results are not wrapped (continuous around the home pose).

    Reachability only (m, n <= 2 L_b) is checked here; the *safe* workspace is
    :class:`pantograph_kinematics.workspace.Workspace`.

    Scalars in -> floats out (fast ``math`` path, a few microseconds); arrays broadcast.
    Raises ValueError if a coordinate is not finite or the point is out of reach, for
    scalars and arrays alike, unless ``nan_on_invalid`` (then those entries are NaN).
    """
    L = _check_linkage(linkage)
    if _is_scalar(x, y):
        xf, yf = _scalar_pair(x, y, "end-effector position", "x", "y", nan_on_invalid)
        if math.isnan(xf):
            return math.nan, math.nan
        two_l2 = 2.0 * L * L
        bx = 2.0 * L - xf
        ca = 1.0 - (xf * xf + yf * yf) / two_l2
        cb = 1.0 - (bx * bx + yf * yf) / two_l2
        if ca < -1.0 - _TOL or cb < -1.0 - _TOL:
            if nan_on_invalid:
                return math.nan, math.nan
            raise ValueError(
                f"point (x={xf:.6g}, y={yf:.6g}) m is out of reach: |AE| = "
                f"{math.hypot(xf, yf):.6g} m, |BE| = {math.hypot(bx, yf):.6g} m, "
                f"each must be <= 2 L_b = {2.0 * L:.6g} m"
            )
        lam_a = math.acos(ca if ca > -1.0 else -1.0)
        lam_b = math.acos(cb if cb > -1.0 else -1.0)
        return (
            math.atan2(yf, xf) - 0.5 * (math.pi - lam_a),
            math.atan2(bx, yf) - 0.5 * (math.pi - lam_b),
        )

    xa, ya = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
    ta, tb, _, _, _, _, bad = _ik_arrays(xa, ya, L)
    return _nan_where_bad(bad, ta, tb, nan_on_invalid, lambda i: (
        f"inverse kinematics undefined at {int(bad.sum())} of {bad.size} points "
        f"(first at index {i}: x={float(xa[i])!r}, y={float(ya[i])!r} m): "
        f"not finite or out of reach (|AE| or |BE| > 2 L_b = {2.0 * L:.6g} m)"
    ))


def inverse_kinematics_nan(x: ArrayLike, y: ArrayLike, linkage: Linkage = DEFAULT_LINKAGE):
    """:func:`inverse_kinematics` that never raises: NaN for unreachable / non-finite points."""
    return inverse_kinematics(x, y, linkage, nan_on_invalid=True)


# ----------------------------------------------------------------------------------------
# Joint positions and intermediate angles (report 2.1-2.2, section 3)
# ----------------------------------------------------------------------------------------

def _cd(theta_a: np.ndarray, theta_b: np.ndarray, L: float):
    C = np.stack([L * np.cos(theta_a), L * np.sin(theta_a)], axis=-1)
    D = np.stack([L * (2.0 - np.sin(theta_b)), L * np.cos(theta_b)], axis=-1)
    return C, D


def _signed_angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Signed angle (rad, counter-clockwise positive) from vector u to vector v, (..., 2)."""
    cross = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    dot = u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]
    return np.arctan2(cross, dot)


def angles_from_points(
    C: np.ndarray, D: np.ndarray, E: np.ndarray, linkage: Linkage = DEFAULT_LINKAGE
) -> LinkageAngles:
    """Signed intermediate angles from joint positions C, D, E (arrays (..., 2), m).

    See :class:`LinkageAngles` for the sign conventions. Used by the workspace check so that
    a configuration in the wrong assembly mode shows up as a negative angle.
    """
    L = _check_linkage(linkage)
    A = np.zeros(2)
    B = np.array([2.0 * L, 0.0])
    CD = D - C
    CE = E - C
    DE = E - D
    with np.errstate(invalid="ignore"):
        alpha = _signed_angle(CD, CE)
        lam_a = _signed_angle(CE, A - C)
        lam_b = _signed_angle(DE, B - D)
        beta = np.arctan2(CD[..., 1], CD[..., 0])
    return LinkageAngles(
        alpha=alpha,
        beta=beta,
        lambda_a=lam_a,
        lambda_b=lam_b,
        p=np.hypot(CD[..., 0], CD[..., 1]),
        m=np.hypot(E[..., 0], E[..., 1]),
        n=np.hypot(E[..., 0] - 2.0 * L, E[..., 1]),
    )


def linkage_points(
    theta_a: ArrayLike,
    theta_b: ArrayLike,
    linkage: Linkage = DEFAULT_LINKAGE,
    *,
    nan_on_invalid: bool = False,
) -> LinkagePoints:
    """Positions (m) of joints A, B, C, D and E for given servo angles (rad).

    E.g. for RViz markers. Each field has shape (..., 2). Same error policy as
    :func:`forward_kinematics`.
    """
    L = _check_linkage(linkage)
    ta, tb = np.broadcast_arrays(
        np.asarray(theta_a, dtype=float), np.asarray(theta_b, dtype=float)
    )
    x, y = forward_kinematics(ta, tb, linkage, nan_on_invalid=nan_on_invalid)
    C, D = _cd(ta, tb, L)
    E = np.stack([x, y], axis=-1)
    A = np.broadcast_to(np.zeros(2), E.shape).copy()
    B = np.broadcast_to(np.array([2.0 * L, 0.0]), E.shape).copy()
    return LinkagePoints(A=A, B=B, C=C, D=D, E=E)


def linkage_angles(
    theta_a: ArrayLike,
    theta_b: ArrayLike,
    linkage: Linkage = DEFAULT_LINKAGE,
    *,
    nan_on_invalid: bool = False,
) -> LinkageAngles:
    """alpha, beta, lambda_A, lambda_B (rad) and p, m, n (m) for given servo angles.

    E comes from the forward kinematics (so alpha >= 0); lambda_A, lambda_B are signed
    (negative: elbow C or D folded the other way, not the working configuration).
    """
    pts = linkage_points(theta_a, theta_b, linkage, nan_on_invalid=nan_on_invalid)
    return angles_from_points(pts.C, pts.D, pts.E, linkage)


__all__ = [
    "INCH",
    "Linkage",
    "DEFAULT_LINKAGE",
    "HOME_JOINTS",
    "LinkagePoints",
    "LinkageAngles",
    "inches_to_m",
    "m_to_inches",
    "forward_kinematics",
    "inverse_kinematics",
    "inverse_kinematics_nan",
    "linkage_points",
    "linkage_angles",
    "angles_from_points",
]
