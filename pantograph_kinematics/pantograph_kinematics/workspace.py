"""Safe workspace of the pantograph (report section 3, with the DESIGN section 6 errata).

Its limits and violations are :mod:`.workspace_limits`' (re-exported here).

Pure Python/numpy, no ROS import. Angles in rad, lengths in m.

Constraints (all evaluated on angles, not on the report's rounded squared forms):

* ``lambda_a_min <= lambda_A <= lambda_a_max`` and the same for lambda_B; default
  [10, 150] deg. lambda_A <= 150 deg is report eq. 14 (``E_x^2 + E_y^2 <= 3.73 L_b^2``),
  lambda_B <= 150 deg is eq. 15 (``E_x^2 + E_y^2 - 4 L_b E_x <= -0.27 L_b^2``, sign as printed),
  lambda_A >= 10 deg is eq. 17 and lambda_B >= 10 deg is eq. 18 corrected
  (``E_x^2 + E_y^2 - 4 L_b E_x >= -3.97 L_b^2``; the report prints ``<= -3.96``).
* ``alpha >= alpha_min`` (default 20 deg): eq. 16 corrected, i.e. ``p^2 <= (2 L_b cos 20deg)^2``
  (the report prints ``>=``, which the home pose itself would violate).
* joint limits ``theta_a_min <= theta_a <= theta_a_max`` and the same for theta_b
  (parameters; default +-90 deg, set yours).

The angles are *signed* (see :class:`~pantograph_kinematics.kinematics.LinkageAngles`), so a
joint configuration in another assembly mode than Figure 7's fails ``lambda_*_min`` or
``alpha_min`` instead of passing silently. Within these constraints alpha stays well below
90 deg (C = D, the other singularity), e.g. <= 75 deg for the defaults.

Violations carry stable constraint names: ``not_finite``, ``unreachable``,
``lambda_a_min``, ``lambda_a_max``, ``lambda_b_min``, ``lambda_b_max``, ``alpha_min``,
``theta_a_min``, ``theta_a_max``, ``theta_b_min``, ``theta_b_max``.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from .kinematics import (
    DEFAULT_LINKAGE,
    HOME_JOINTS,
    Linkage,
    _cd,
    _ik_arrays,
    angles_from_points,
    forward_kinematics,
)
from .workspace_limits import CONSTRAINTS, Violation, WorkspaceLimits, _fmt, format_violations

# constraint -> (quantity key, limit field, is lower bound, printable quantity name)
_ANGLE_RULES: Tuple[Tuple[str, str, str, bool, str], ...] = (
    ("lambda_a_min", "lambda_a", "lambda_a_min", True, "lambda_A"),
    ("lambda_a_max", "lambda_a", "lambda_a_max", False, "lambda_A"),
    ("lambda_b_min", "lambda_b", "lambda_b_min", True, "lambda_B"),
    ("lambda_b_max", "lambda_b", "lambda_b_max", False, "lambda_B"),
    ("alpha_min", "alpha", "alpha_min", True, "alpha"),
    ("theta_a_min", "theta_a", "theta_a_min", True, "theta_a"),
    ("theta_a_max", "theta_a", "theta_a_max", False, "theta_a"),
    ("theta_b_min", "theta_b", "theta_b_min", True, "theta_b"),
    ("theta_b_max", "theta_b", "theta_b_max", False, "theta_b"),
)


def instance_or_default(value: object, cls: type, name: str):
    """Return ``value``, or ``cls()`` for None; ValueError if it is not a ``cls``."""
    if value is None:
        value = cls()
    if not isinstance(value, cls):
        raise ValueError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    return value


def xy_array(
    value: object, name: str, items: str = "points in m", item: str = "point"
) -> np.ndarray:
    """Return ``value`` as a float array of shape (N, 2), N >= 1 (values not checked).

    ValueError names ``name`` and, in its words, the ``items`` of the array and one ``item``.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an (N, 2) array of {items}") from exc
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {arr.shape}")
    if arr.shape[0] < 1:
        raise ValueError(f"{name} must hold at least one {item}")
    return arr


class Workspace:
    """Safe workspace for a linkage and a set of limits.

    ``check_*`` return a list of :class:`Violation` (empty = safe); :meth:`contains` and
    :meth:`contains_joints` return boolean arrays. Nothing here raises on bad *points*
    (NaN, inf, unreachable are reported as violations); malformed *shapes* raise ValueError.
    """

    def __init__(
        self, linkage: Linkage = DEFAULT_LINKAGE, limits: Optional[WorkspaceLimits] = None
    ) -> None:
        if not isinstance(linkage, Linkage):
            raise ValueError(f"linkage must be a Linkage, got {type(linkage).__name__}")
        self._linkage = linkage
        self._limits = instance_or_default(limits, WorkspaceLimits, "limits")

    @property
    def linkage(self) -> Linkage:
        return self._linkage

    @property
    def limits(self) -> WorkspaceLimits:
        return self._limits

    @property
    def home(self) -> Tuple[float, float]:
        """End-effector position (m) at the home pose theta_a = theta_b = 0: (L_b, L_b)."""
        return forward_kinematics(HOME_JOINTS[0], HOME_JOINTS[1], self._linkage)

    def __repr__(self) -> str:
        return f"Workspace(linkage={self._linkage!r}, limits={self._limits!r})"

    # ------------------------------------------------------------------ evaluation core

    def _quantities_from_xy(self, x: np.ndarray, y: np.ndarray) -> Dict[str, np.ndarray]:
        L = self._linkage.bar_length
        finite = np.isfinite(x) & np.isfinite(y)
        xs = np.where(finite, x, L)  # placeholders keep the numerics quiet; masked below
        ys = np.where(finite, y, L)
        ta, tb, _, _, m, n, bad = _ik_arrays(xs, ys, L)
        C, D = _cd(ta, tb, L)
        E = np.stack([xs, ys], axis=-1)
        ang = angles_from_points(C, D, E, self._linkage)
        reach_excess = np.maximum(m, n) - 2.0 * L
        return {
            "finite": finite,
            "reachable": finite & ~bad,
            "reach_value": np.maximum(m, n),
            "reach_excess": reach_excess,
            "theta_a": ta,
            "theta_b": tb,
            "lambda_a": ang.lambda_a,
            "lambda_b": ang.lambda_b,
            "alpha": ang.alpha,
            "x": x,
            "y": y,
        }

    def _quantities_from_joints(self, ta: np.ndarray, tb: np.ndarray) -> Dict[str, np.ndarray]:
        L = self._linkage.bar_length
        finite = np.isfinite(ta) & np.isfinite(tb)
        tas = np.where(finite, ta, 0.0)
        tbs = np.where(finite, tb, 0.0)
        ex, ey = forward_kinematics(tas, tbs, self._linkage, nan_on_invalid=True)
        closes = np.isfinite(ex)
        C, D = _cd(tas, tbs, L)
        E = np.stack([ex, ey], axis=-1)
        ang = angles_from_points(C, D, E, self._linkage)
        p = np.hypot(D[..., 0] - C[..., 0], D[..., 1] - C[..., 1])
        return {
            "finite": finite,
            "reachable": finite & closes,
            "reach_value": p,
            "reach_excess": p - 2.0 * L,
            "theta_a": tas,
            "theta_b": tbs,
            "lambda_a": ang.lambda_a,
            "lambda_b": ang.lambda_b,
            "alpha": ang.alpha,
            "x": ta,
            "y": tb,
        }

    def _masks(
        self, qty: Dict[str, np.ndarray]
    ) -> Dict[str, Tuple[np.ndarray, np.ndarray, float]]:
        """Constraint -> (fail mask, value array, limit)."""
        lim = self._limits
        out: Dict[str, Tuple[np.ndarray, np.ndarray, float]] = {}
        finite = qty["finite"]
        reach = qty["reachable"]
        out["not_finite"] = (~finite, qty["x"], math.nan)
        out["unreachable"] = (finite & ~reach, qty["reach_value"], 2.0 * self._linkage.bar_length)
        with np.errstate(invalid="ignore"):
            for name, key, field_name, lower, _ in _ANGLE_RULES:
                value = qty[key]
                bound = getattr(lim, field_name)
                fail = (value < bound) if lower else (value > bound)
                out[name] = (reach & fail, value, bound)
        return out

    def _describe(
        self, constraint: str, where: str, value: float, limit: float, margin: float, count: int,
        total: int, joint_space: bool,
    ) -> str:
        many = f" ({count} of {total} samples)" if total > 1 else ""
        if constraint == "not_finite":
            return f"not_finite: {where} is not finite{many}"
        if constraint == "unreachable":
            if joint_space:
                what, qty = "the linkage cannot close", "|CD|"
            else:
                what, qty = "out of reach", "max(|AE|, |BE|)"
            return (
                f"unreachable: {what} at {where}: {qty} = {_fmt(value, False)} > 2 L_b = "
                f"{_fmt(limit, False)} by {_fmt(margin, False)}{many}"
            )
        rule = next(r for r in _ANGLE_RULES if r[0] == constraint)
        word = "below" if rule[3] else "above"
        return (
            f"{constraint}: {rule[4]} = {_fmt(value, True)} is {word} the limit "
            f"{_fmt(limit, True)} by {_fmt(margin, True)} at {where}{many}"
        )

    def _violations(
        self,
        qty: Dict[str, np.ndarray],
        where_fn,
        joint_space: bool,
    ) -> List[Violation]:
        masks = self._masks(qty)
        total = int(qty["finite"].size)
        result: List[Violation] = []
        for name in CONSTRAINTS:
            fail, value, limit = masks[name]
            if not np.any(fail):
                continue
            count = int(np.count_nonzero(fail))
            i = int(np.argmax(fail))
            v = float(value.flat[i]) if name != "not_finite" else float("nan")
            if name == "not_finite":
                xv = float(qty["x"].flat[i])
                yv = float(qty["y"].flat[i])
                v = xv if not math.isfinite(xv) else yv
                margin = math.nan
            elif name == "unreachable":
                margin = float(qty["reach_excess"].flat[i])
            else:
                margin = abs(v - limit)
            msg = self._describe(name, where_fn(i), v, limit, margin, count, total, joint_space)
            result.append(Violation(name, i, v, float(limit), margin, msg, count))
        return result

    # ------------------------------------------------------------------ public checks

    @staticmethod
    def _point_args(x: float, y: float, what: str) -> Tuple[float, float]:
        try:
            return float(x), float(y)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{what} must be two real numbers, got {x!r}, {y!r}") from exc

    def _scalar_ok(self, x: float, y: float) -> bool:
        """Fast scalar test (math module only) for the common all-safe case.

        Anything that fails is re-evaluated by the array code, which words the violations.
        """
        if not (math.isfinite(x) and math.isfinite(y)):
            return False
        L = self._linkage.bar_length
        two_l2 = 2.0 * L * L
        bx = 2.0 * L - x
        ca = 1.0 - (x * x + y * y) / two_l2
        cb = 1.0 - (bx * bx + y * y) / two_l2
        if ca < -1.0 or cb < -1.0:
            return False
        lam_a = math.acos(ca)
        lam_b = math.acos(cb)
        ta = math.atan2(y, x) - 0.5 * (math.pi - lam_a)
        tb = math.atan2(bx, y) - 0.5 * (math.pi - lam_b)
        return self._scalar_angles_ok(ta, tb, x, y)

    def check_point(self, x: float, y: float) -> List[Violation]:
        """Violations for one end-effector position (m); empty list = inside the safe workspace."""
        xf, yf = self._point_args(x, y, "check_point: x, y")
        if self._scalar_ok(xf, yf):
            return []
        qty = self._quantities_from_xy(np.array([xf]), np.array([yf]))
        return self._violations(qty, lambda i: f"point (x = {xf:.6g} m, y = {yf:.6g} m)", False)

    def check_joints(self, theta_a: float, theta_b: float) -> List[Violation]:
        """Violations for one pair of servo angles (rad); empty list = safe configuration.

        Also catches angles that cannot close the linkage (``unreachable``) and the other
        assembly modes (negative signed lambda or alpha).
        """
        ta, tb = self._point_args(theta_a, theta_b, "check_joints: theta_a, theta_b")
        if self._scalar_joints_ok(ta, tb):
            return []
        qty = self._quantities_from_joints(np.array([ta]), np.array([tb]))
        return self._violations(
            qty, lambda i: f"joints (theta_a = {ta:.6g} rad, theta_b = {tb:.6g} rad)", True
        )

    def _scalar_joints_ok(self, ta: float, tb: float) -> bool:
        """Return True when the servo angles (rad) satisfy every constraint (math module only).

        The joint-space twin of :meth:`_scalar_ok`, hand-written because the driver's workspace
        guard calls :meth:`check_joints` every tick (at 1 kHz), where numpy's per-call overhead on
        one sample would dominate the tick. False: the array code decides and words the
        violation. Signed angles as in :func:`angles_from_points`.
        """
        if not (math.isfinite(ta) and math.isfinite(tb)):
            return False
        x, y = forward_kinematics(ta, tb, self._linkage, nan_on_invalid=True)
        if not (math.isfinite(x) and math.isfinite(y)):
            return False
        return self._scalar_angles_ok(ta, tb, x, y)

    def _scalar_angles_ok(self, ta: float, tb: float, x: float, y: float) -> bool:
        """Return True when joints (rad) and the pose E = (x, y) (m) they give meet every limit.

        The joint limits, then the signed angles alpha, lambda_A, lambda_B computed exactly as
        :func:`angles_from_points` does, with the math module only (one sample).
        """
        lim = self._limits
        if not (lim.theta_a_min <= ta <= lim.theta_a_max
                and lim.theta_b_min <= tb <= lim.theta_b_max):
            return False
        length = self._linkage.bar_length
        cx, cy = length * math.cos(ta), length * math.sin(ta)
        dx, dy = length * (2.0 - math.sin(tb)), length * math.cos(tb)
        cdx, cdy, cex, cey = dx - cx, dy - cy, x - cx, y - cy
        alpha = math.atan2(cdx * cey - cdy * cex, cdx * cex + cdy * cey)
        lambda_a = math.atan2(cex * (-cy) - cey * (-cx), cex * (-cx) + cey * (-cy))
        dex, dey, dbx, dby = x - dx, y - dy, 2.0 * length - dx, -dy
        lambda_b = math.atan2(dex * dby - dey * dbx, dex * dbx + dey * dby)
        return (lim.lambda_a_min <= lambda_a <= lim.lambda_a_max
                and lim.lambda_b_min <= lambda_b <= lim.lambda_b_max
                and alpha >= lim.alpha_min)

    @staticmethod
    def _path_array(xy: object, name: str) -> np.ndarray:
        return xy_array(xy, name, "numbers", "sample")

    def check_path(self, xy: object, times: Optional[object] = None) -> List[Violation]:
        """Violations along a path of end-effector positions, shape (N, 2) in m (vectorised).

        One :class:`Violation` per failed constraint, for its *first* failing sample, with
        the number of failing samples in ``count``. If ``times`` (N,) in s is given, the
        messages also give the time of that sample.
        """
        arr = self._path_array(xy, "check_path: xy")
        t = None
        if times is not None:
            t = np.asarray(times, dtype=float).reshape(-1)
            if t.shape[0] != arr.shape[0]:
                raise ValueError(
                    f"check_path: times has {t.shape[0]} entries for {arr.shape[0]} samples"
                )
        qty = self._quantities_from_xy(arr[:, 0], arr[:, 1])

        def where(i: int) -> str:
            at = f" (t = {t[i]:.4f} s)" if t is not None else ""
            return f"sample {i}{at} (x = {arr[i, 0]:.6g} m, y = {arr[i, 1]:.6g} m)"

        return self._violations(qty, where, False)

    def check_joint_path(self, q: object) -> List[Violation]:
        """As :meth:`check_path` for servo angles, shape (N, 2) in rad."""
        arr = self._path_array(q, "check_joint_path: q")
        qty = self._quantities_from_joints(arr[:, 0], arr[:, 1])
        return self._violations(
            qty,
            lambda i: f"sample {i} (theta_a = {arr[i, 0]:.6g} rad, theta_b = {arr[i, 1]:.6g} rad)",
            True,
        )

    def _ok(self, qty: Dict[str, np.ndarray]) -> np.ndarray:
        ok = qty["reachable"].copy()
        for fail, _, _ in self._masks(qty).values():
            ok &= ~fail
        return ok

    def contains(self, x: object, y: object) -> np.ndarray:
        """Boolean array (broadcast shape of x, y; m): True where the point is safe."""
        xa, ya = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        return self._ok(self._quantities_from_xy(xa, ya))

    def contains_joints(self, theta_a: object, theta_b: object) -> np.ndarray:
        """Boolean array: True where the servo angles (rad) are a safe configuration."""
        ta, tb = np.broadcast_arrays(
            np.asarray(theta_a, dtype=float), np.asarray(theta_b, dtype=float)
        )
        return self._ok(self._quantities_from_joints(ta, tb))

    def is_safe(self, x: float, y: float) -> bool:
        """Return True if the point (m) is in the safe workspace."""
        return not self.check_point(x, y)

    def margins(self, x: object, y: object) -> Dict[str, np.ndarray]:
        """Signed margin (rad) of every angle constraint at points (m).

        > 0 inside, < 0 violated, NaN where unreachable / not finite. Handy for plots and for
        choosing shapes.
        """
        xa, ya = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        qty = self._quantities_from_xy(xa, ya)
        out: Dict[str, np.ndarray] = {}
        with np.errstate(invalid="ignore"):
            for name, key, field_name, lower, _ in _ANGLE_RULES:
                bound = getattr(self._limits, field_name)
                m = (qty[key] - bound) if lower else (bound - qty[key])
                out[name] = np.where(qty["reachable"], m, np.nan)
        return out

    def min_margin(self, x: object, y: object) -> np.ndarray:
        """Smallest signed margin (rad) over all constraints (NaN where unreachable)."""
        m = self.margins(x, y)
        return np.min(np.stack(list(m.values()), axis=0), axis=0)

    def grid(self, resolution: float = 1e-3) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample a box containing everything reachable with spacing ``resolution`` (m).

        Returns (X, Y, inside) meshgrid arrays. For plots and brute-force checks.
        """
        if not (
            isinstance(resolution, (int, float)) and math.isfinite(resolution) and resolution > 0
        ):
            raise ValueError(f"resolution must be a positive length in m, got {resolution!r}")
        L = self._linkage.bar_length
        xs = np.arange(-2.0 * L, 4.0 * L + resolution, resolution)
        ys = np.arange(-2.0 * L, 2.0 * L + resolution, resolution)
        X, Y = np.meshgrid(xs, ys)
        return X, Y, self.contains(X, Y)


def home_pose(
    linkage: Linkage = DEFAULT_LINKAGE,
) -> Tuple[Tuple[float, float], Tuple[float, float]]:
    """((theta_a, theta_b) rad, (x, y) m) of the home pose of report Figure 5."""
    return HOME_JOINTS, forward_kinematics(HOME_JOINTS[0], HOME_JOINTS[1], linkage)


def report_test_points() -> np.ndarray:
    """Return the three end-effector targets of report 5.4, (5.5, 2), (3, 3), (2, 4) in, in m.

    (3, 2).

    They are given in the report's frame (origin at servo A), independent of L_b.
    """
    return np.array([(5.5, 2.0), (3.0, 3.0), (2.0, 4.0)]) * 0.0254


__all__ = [
    "CONSTRAINTS",
    "WorkspaceLimits",
    "Violation",
    "Workspace",
    "format_violations",
    "home_pose",
    "report_test_points",
]
