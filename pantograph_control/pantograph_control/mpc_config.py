"""The MPC's configuration, its result and the checks of its inputs (report 7.2; DESIGN §5).

Pure (no ROS). :class:`MpcConfig` (validated on construction), :class:`MpcResult` (one solve's
outcome), and the checks the solve applies to its arguments (ValueError on bad input). Units:
rad, rad/s, V, s; weights as in the cost of :mod:`pantograph_control.mpc_problem`.

Input rate: taken as the angle itself, each encoder count (1.5 mrad) the angle moves would change
the state estimate, and with the stiff position and velocity gains the command, by a few tenths
of a volt; the runtime's estimator therefore takes a reading as a band of one count
(``mpc_estimator.AppliedVoltageEstimator``). The weight ``r_rate`` on the command's changes
filters what is left; only the ratios of ``q_position``, ``q_velocity`` and ``r_rate`` set the
gains, and more ``r_rate`` trades tracking error for a quieter command.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pantograph_common import report

from .mpc_qp import SOLVERS


def _pair(name: str, value: Any, *, allow_none: bool = False) -> tuple:
    """Normalise a scalar or a 2-sequence to a 2-tuple (one value per joint)."""
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be a number or a pair of numbers, got {value!r}")
    if isinstance(value, Sequence) or isinstance(value, np.ndarray):
        vals = tuple(value)
        if len(vals) != 2:
            raise ValueError(f"{name} must have one value per joint (2), got {len(vals)}")
    else:
        vals = (value, value)
    out = []
    for v in vals:
        if v is None:
            if not allow_none:
                raise ValueError(f"{name} must not be None")
            out.append(None)
            continue
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be numeric, got {v!r}") from None
        if not math.isfinite(f):
            raise ValueError(f"{name} must be finite, got {v!r}")
        out.append(f)
    return tuple(out)


def _finite(name: str, v: Any, *, positive: bool) -> float:
    """Return ``v`` as a float if it is a finite number > 0 (``positive``) or >= 0.

    ValueError otherwise.
    """
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or (
            v <= 0 if positive else v < 0):
        bound = ">" if positive else ">="
        raise ValueError(f"{name} must be a finite number {bound} 0, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class MpcConfig:
    """MPC configuration (SI units). Scalars apply to both joints; pairs are (joint A, joint B).

    Defaults: identified model of report 4.3 (pantograph_common.report), |u| <= 10 V, joint box
    of report 7.2.3, N = 20 at Ts = 5 ms (200 Hz), weights tuned for the 25 deg step target
    (DESIGN §5: near the 84.7 ms time-optimal bound, no overshoot).
    """

    N: int = 20  #: prediction (= control) horizon, samples
    Ts: float = 0.005  #: MPC period, s
    gain: Any = report.GAIN  #: K, rad/(V s), per joint
    tau: Any = report.TIME_CONSTANT  #: mechanical time constant, s, per joint
    input_delay_s: Any = report.DELAY  #: plant dead time d, s, per joint (report 4.3)
    #: estimate-to-actuation delay, s; None = one sample Ts
    computation_delay_s: float | None = None
    clamp: float = report.VOLTAGE_LIMIT_V  #: hard input bound |u| <= clamp, V (report 7.2)
    #: tracking weight, V^2/rad^2, with r_rate 1 (see "Input rate" in the module docstring)
    q_position: Any = 6.0e4
    q_velocity: Any = 6.0  #: velocity tracking weight, V^2 s^2/rad^2
    r_input: Any = 0.0  #: weight on u - uff, 1 (V^2/V^2)
    r_rate: Any = 1.0  #: input-rate weight on (u_i - u_{i-1}), 1
    position_lower: Any = (-0.1, -0.5)  #: soft lower joint bound, rad (None = none); report 7.2.3
    position_upper: Any = (0.5, 0.1)  #: soft upper joint bound, rad (None = none); report 7.2.3
    #: exact-penalty weight rho_1 on eps, V^2/rad (scales with q_position)
    slack_linear: float = 2.0e5
    slack_quadratic: float = 2.0e8  #: quadratic penalty rho_2 on eps^2, V^2/rad^2 (> 0)
    solver: str = "daqp"  #: CasADi conic plugin
    solver_options: Mapping[str, Any] = field(default_factory=dict)  #: merged over the defaults
    split_joints: bool = True  #: two per-joint QPs (True) or one block-diagonal QP
    warm_start: bool = True  #: pass the shifted previous solution (and multipliers)
    #: take the unconstrained minimiser (one product with a gain built once) when it keeps every
    #: bound, and call the QP solver only when it does not (the same optimum: see "Per-solve
    #: cost" in :mod:`pantograph_control.mpc`)
    explicit_unconstrained: bool = True
    time_budget_s: float | None = None  #: solve() wall-time limit, s; None = Ts
    #: Heuristic break-away voltage (V, 0 = off): while a joint is at rest (|omega| below
    #: ``rest_velocity_rad_s``) with a position error above ``deadzone_error_threshold_rad`` and a
    #: command towards the target smaller than this, the command is raised to it (report 4.2.5).
    #: Prefer the offset-free estimator (:mod:`pantograph_control.mpc`): this relies on the
    #: velocity estimate.
    deadzone_compensation_v: float = 0.0
    deadzone_error_threshold_rad: float = 0.0012  #: rad (about 0.07 deg)
    rest_velocity_rad_s: float = 0.02  #: rad/s

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        if isinstance(self.N, bool) or not isinstance(self.N, (int, np.integer)):
            raise ValueError(f"N must be an integer, got {self.N!r}")
        if self.N < 2:
            raise ValueError(f"N must be >= 2, got {self.N}")
        set_("N", int(self.N))
        for name in ("Ts", "clamp"):
            set_(name, _finite(name, getattr(self, name), positive=True))
        for name in ("gain", "tau"):
            vals = _pair(name, getattr(self, name))
            if any(v <= 0 for v in vals):
                raise ValueError(f"{name} must be > 0, got {vals}")
            set_(name, vals)
        vals = _pair("input_delay_s", self.input_delay_s)
        if any(v < 0 for v in vals):
            raise ValueError(f"input_delay_s must be >= 0, got {vals}")
        set_("input_delay_s", vals)
        c = self.computation_delay_s
        if c is None:
            c = self.Ts
        set_("computation_delay_s", _finite("computation_delay_s", c, positive=False))
        for name in ("q_position", "q_velocity", "r_input", "r_rate"):
            vals = _pair(name, getattr(self, name))
            if any(v < 0 for v in vals):
                raise ValueError(f"{name} must be >= 0, got {vals}")
            set_(name, vals)
        if any(q <= 0 for q in self.q_position):
            raise ValueError(
                f"q_position must be > 0 (the joint must be tracked), got {self.q_position}"
            )
        for j in range(2):
            if self.r_input[j] + self.r_rate[j] <= 0:
                raise ValueError(f"r_input + r_rate must be > 0 for joint {j}"
                                 " (the Riccati equation needs R > 0)")
        lo = _pair("position_lower", self.position_lower, allow_none=True)
        hi = _pair("position_upper", self.position_upper, allow_none=True)
        for j in range(2):
            if lo[j] is not None and hi[j] is not None and lo[j] >= hi[j]:
                raise ValueError(
                    f"position_lower[{j}]={lo[j]} must be < position_upper[{j}]={hi[j]}"
                )
        set_("position_lower", lo)
        set_("position_upper", hi)
        for name in ("slack_linear", "slack_quadratic"):
            set_(name, _finite(name, getattr(self, name), positive=False))
        if self.slack_quadratic <= 0:
            raise ValueError("slack_quadratic must be > 0 (keeps the QP strictly convex for the"
                             " dense active-set solvers)")
        if not isinstance(self.solver, str) or self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if not isinstance(self.solver_options, Mapping):
            raise ValueError(
                f"solver_options must be a mapping, got {type(self.solver_options).__name__}"
            )
        tb = self.time_budget_s
        if tb is None:
            tb = self.Ts
        if not isinstance(tb, (int, float)) or isinstance(tb, bool) or not (tb > 0):
            raise ValueError(f"time_budget_s must be > 0 (or None for Ts), got {tb!r}")
        set_("time_budget_s", float(tb))
        for name in ("deadzone_compensation_v", "deadzone_error_threshold_rad",
                     "rest_velocity_rad_s"):
            set_(name, _finite(name, getattr(self, name), positive=False))
        if self.deadzone_compensation_v >= self.clamp:
            raise ValueError(f"deadzone_compensation_v must be < clamp ({self.clamp} V)")
        for name in ("split_joints", "warm_start", "explicit_unconstrained"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool")
        for j in range(2):
            dead = self.computation_delay_s + self.input_delay_s[j]
            m = int(math.floor(dead / self.Ts + 1e-9))
            if self.N < m + 2:
                raise ValueError(
                    f"N={self.N} too short for the dead time of joint {j}"
                    f" ({dead:.4f} s = {m} samples); need N >= {m + 2}"
                )


@dataclass
class MpcResult:
    """Outcome of one :meth:`MpcController.solve` (arrays per joint, columns = joints A, B).

    ``u`` is always finite and within ±clamp. When ``success`` is False (solver failure,
    non-finite solution or time-budget overrun) ``u`` holds the clipped delay-aware LQ law and
    the caller should use its own fallback controller (DESIGN: the node falls back to LQ).
    """

    u: np.ndarray  #: (2,) command to send now, V
    success: bool
    status: str  #: "ok", or what went wrong (solver message, "non-finite", "time budget ...")
    solve_time_s: float  #: wall time of the whole solve() call, s
    u_sequence: np.ndarray  #: (N, 2) planned commands u_0..u_{N-1}, V
    predicted_position: np.ndarray  #: (N+1, 2) theta at t_k, t_k + Ts, .., t_k + N Ts, rad
    predicted_velocity: np.ndarray  #: (N+1, 2) omega on the same grid, rad/s
    slack: np.ndarray  #: (2,) soft-constraint violation eps used, rad




def _check_vec(name: str, value: Any, size: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {value!r}") from None
    if arr.size != size:
        raise ValueError(f"{name} must have {size} values, got shape {np.shape(value)}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def _preview(name: str, value: Any, n: int, out: np.ndarray | None = None) -> np.ndarray:
    """Return a preview (rows, 2) or (2,) as (n, 2): truncated, or padded with its last row.

    Written into ``out`` (n, 2) when given (left as it was when the value is refused).
    """
    try:
        ref = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric") from None
    if ref.ndim == 1:
        ref = ref.reshape(1, -1)
    if ref.ndim != 2 or ref.shape[1] != 2 or ref.shape[0] < 1:
        raise ValueError(f"{name} must have shape (rows, 2) or (2,), got {np.shape(value)}")
    if not np.isfinite(ref).all():
        raise ValueError(f"{name} must be finite")
    rows = ref.shape[0]
    if rows >= n:
        if out is None:
            return ref[:n].copy()
        out[:] = ref[:n]
        return out
    if out is None:
        out = np.empty((n, 2))
    out[:rows] = ref
    out[rows:] = ref[-1]
    return out
