"""Linear, delay-aware, constrained MPC for the two pantograph joints (report 7; DESIGN §5, §7).

Pure core (no ROS): numpy / scipy for the model and the condensed QP, CasADi ``conic`` (qpsol
plugins qpoases, osqp, daqp, proxqp, highs, qrqp) for the solve. Units: rad, rad/s, V, s.

Problem solved every tick, per joint j (report 7.1 with the report's 7.2 ingredients)::

    min_{u_0..u_{N-1}, eps}   sum_{i=1}^{N-1} q_th (th_i - r_i)^2 + q_om (om_i - w_i)^2
                            + sum_{i=0}^{N-1} r_u (u_i - uff_i)^2 + r_du (u_i - u_{i-1})^2
                            + (z_N - z_N^ref)' P (z_N - z_N^ref)
                            + rho_1 eps + rho_2 eps^2                      (exact penalty, "ECR")
    s.t.  z_{i+1} = A z_i + B u_i      (ZOH model with computation delay + plant delay d as
                                        delay states, pantograph_common.model)
          -clamp <= u_i <= clamp                       (hard, report 7.2: |u| <= 10 V)
          lo - eps <= th_i <= hi + eps,  eps >= 0      (soft joint range, report 7.2.3)

* Condensed: the states are eliminated (z = S_x z_0 + S_u U), so the decision variables are
  the N inputs plus one slack per joint; H and the constraint matrix are constant and built
  once, only the linear term and the constraint bounds change per tick.
* Terminal cost P: the stabilising solution of the discrete Riccati equation
  (``scipy.linalg.solve_discrete_are``) of the augmented model with the same stage cost
  (including the rate weight as a cross term on the delay state u_{k-1}). Without active
  constraints the MPC's first move therefore equals the infinite-horizon delay-aware LQ law
  (checked by a test), which is also the fallback law (``lq_tracking_command`` along a preview
  with the same feed-forward, ``lq_command`` towards a constant reference).
* Exact penalty: a single slack per joint, as MATLAB's ECR (report 7.2), with a linear weight
  rho_1 (makes the penalty exact: no violation while a feasible trajectory exists and rho_1
  exceeds the constraint's multiplier) and a quadratic one rho_2 (keeps the QP strictly convex).
  Soft rows are only written for steps i >= m+1 that the decision can influence; the steps
  fixed by commands already in the delay line cannot be helped and would only inflate eps.
* Reference preview: row i of ``reference_preview`` is the joint reference at t_k + (i+1) Ts;
  a short preview is held at its last row (one row = constant reference, as the report did).
  Velocities, if not given, come from finite differences of the preview; the feed-forward
  input uff = (w + tau w') / K (evaluated when the input will act, after the dead time)
  keeps r_u from biasing ramps and sets the reference of the delay states in the terminal cost.
* Delay line: the MPC keeps the last M commands (newest first). Each ``solve`` receives the
  command actually sent at the previous tick (``u_prev``: the MPC's own, or the LQ fallback's)
  and shifts it in, so the prediction knows what is already on its way to the motors.

One problem or two
------------------
The model is decoupled per joint (report 4.2.4: coupling within 5 %) and the soft constraints
are per-joint boxes, so the two-joint QP is block diagonal. ``split_joints=True`` (default)
solves two QPs of N+1 variables instead of one of 2N+2 (dense active-set work grows about
cubically with the variables). A constraint coupling the joints (the safe workspace linearised
along the path) needs ``split_joints=False``; both forms give the same answer (tested).

Per-solve cost
--------------
Everything that changes per solve is an affine map of the inputs except the clip of the
feed-forward, so the maps of both joints are stacked once (``_Stacked``: one work vector, a few
matrices) and a solve forms only vectors. H is constant and block diagonal (joints; inputs and
slack), so the unconstrained minimiser of every joint is one product with K = -H_vv^-1 G (slack
0). When it keeps every bound (|v - d_hat| <= clamp and the soft box on the influenced steps) it
*is* the QP's optimum (KKT: no constraint active, the slack's bound eps >= 0 active with
multiplier rho_1 >= 0), and the QP solver is called only for the joints whose plan does not
(``explicit_unconstrained``; off = the solver every time, as the solver benchmark needs). The
vector part runs in a compiled kernel (``_cmpc.c``) when built and there is no soft box; the numpy
form is the same products, and ``_solve_reference`` (per-joint products, the solver every call)
is kept as the test reference (pantograph_control/test/test_mpc_fast.py: within 1e-9).

Input rate
----------
Taken as the angle itself, each encoder count (1.5 mrad) the angle moves would change the state
estimate, and with the stiff position and velocity gains the command, by a few tenths of a volt;
the runtime's estimator therefore takes a reading as a band of one count
(``mpc_estimator.AppliedVoltageEstimator``). The weight ``r_rate`` on the command's changes
filters what is left; only the ratios of ``q_position``, ``q_velocity`` and ``r_rate`` set the
gains, and more ``r_rate`` trades tracking error for a quieter command.

Offset-free behaviour and friction
----------------------------------
The plant (report 4.2.5) does not move at rest while |V| < 0.25 V. A state observer whose model
has no dead zone believes a sub-break-away command still moves the joint, so a plain MPC stops
short of the target. Offset-free MPC (Pannocchia & Rawlings 2003) removes that offset: an
input-disturbance estimate d_hat (``mpc_estimator.OffsetFreeEstimator``, a Kalman filter on
[theta, omega, d] fed with the measured angle and the applied command) is passed as
``solve(..., input_disturbance_v=d_hat)`` and the MPC plans the effective input u + d_hat, which
is integral action on the measured angle. While tracking, a constant d_hat cannot follow the
friction (it flips sign with the velocity), so the runtime (``mpc_runtime.FrictionCompensation``)
adds the friction voltage at the velocity this MPC predicts for the interval its command acts
over (``MpcResult.predicted_velocity``) and feeds the MPC and the estimator the command without
it. ``deadzone_compensation_v`` (off by default) raises a small command towards the target to the
break-away voltage while the joint is at rest.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy.linalg import solve_discrete_are

from pantograph_common import report
from pantograph_common.model import JointModel

try:  # the compiled per-solve kernel (_cmpc.c), built by setup.py; the numpy form is the reference
    from . import _cmpc
except ImportError:  # a source tree without the build
    _cmpc = None


def _want_kernel(compiled: bool | None) -> bool:
    """Whether to use the compiled kernel: ``compiled`` None = when built and not switched off by
    ``PANTOGRAPH_PURE_PYTHON_CORE=1`` (as the observers' and controllers' compiled core)."""
    if compiled is None:
        return _cmpc is not None and os.environ.get("PANTOGRAPH_PURE_PYTHON_CORE", "") in ("", "0")
    if compiled and _cmpc is None:
        raise RuntimeError("the compiled MPC kernel (pantograph_control._cmpc) is not built")
    return bool(compiled)

__all__ = ["MpcConfig", "MpcResult", "MpcController", "SOLVERS", "available_solvers"]

#: CasADi conic plugins this module knows options for (checked to load in casadi 3.8).
SOLVERS: tuple[str, ...] = ("daqp", "qpoases", "osqp", "proxqp", "highs", "qrqp")

def available_solvers() -> list[str]:
    """Solver plugins of :data:`SOLVERS` that CasADi can load here."""
    out = []
    for name in SOLVERS:
        try:
            if ca.has_conic(name):
                out.append(name)
        except RuntimeError:
            pass
    return out


def _default_solver_options(name: str) -> dict[str, Any]:
    """Quiet, tight, warm-startable options per plugin."""
    base: dict[str, Any] = {"error_on_fail": False}
    if name == "qpoases":
        base.update({"printLevel": "none", "sparse": False})
    elif name == "osqp":
        base.update(
            {
                "osqp": {
                    "verbose": False,
                    "eps_abs": 1e-7,
                    "eps_rel": 1e-7,
                    "polish": True,
                    "max_iter": 10000,
                },
                "warm_start_primal": True,
                "warm_start_dual": True,
            }
        )
    elif name == "proxqp":
        base.update(
            {
                "proxqp": {"eps_abs": 1e-8, "max_iter": 1000},
                "warm_start_primal": True,
                "warm_start_dual": True,
            }
        )
    elif name == "highs":
        base.update({"highs": {"output_flag": False}})
    elif name == "qrqp":
        base.update({"print_iter": False, "print_header": False, "print_info": False})
    return base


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


@dataclass(frozen=True)
class MpcConfig:
    """MPC configuration (SI units). Scalars apply to both joints; pairs are (joint A, joint B).

    Defaults: identified model of report 4.3 (pantograph_common.report), |u| <= 10 V, joint box of report 7.2.3, N = 20 at Ts = 5 ms (200 Hz), weights tuned for the
    25 deg step target (DESIGN §5: near the 84.7 ms time-optimal bound, no overshoot).
    """

    N: int = 20  #: prediction (= control) horizon, samples
    Ts: float = 0.005  #: MPC period, s
    gain: Any = report.GAIN  #: K, rad/(V s), per joint
    tau: Any = report.TIME_CONSTANT  #: mechanical time constant, s, per joint
    input_delay_s: Any = report.DELAY  #: plant dead time d, s, per joint (report 4.3)
    computation_delay_s: float | None = None  #: estimate-to-actuation delay, s; None = one sample Ts
    clamp: float = report.VOLTAGE_LIMIT_V  #: hard input bound |u| <= clamp, V (report 7.2)
    #: tracking weight, V^2/rad^2, with r_rate 1 (see "Input rate" in the module docstring)
    q_position: Any = 6.0e4
    q_velocity: Any = 6.0  #: velocity tracking weight, V^2 s^2/rad^2
    r_input: Any = 0.0  #: weight on u - uff, 1 (V^2/V^2)
    r_rate: Any = 1.0  #: input-rate weight on (u_i - u_{i-1}), 1
    position_lower: Any = (-0.1, -0.5)  #: soft lower joint bound, rad (None = none); report 7.2.3
    position_upper: Any = (0.5, 0.1)  #: soft upper joint bound, rad (None = none); report 7.2.3
    slack_linear: float = 2.0e5  #: exact-penalty weight rho_1 on eps, V^2/rad (scales with q_position)
    slack_quadratic: float = 2.0e8  #: quadratic penalty rho_2 on eps^2, V^2/rad^2 (> 0)
    solver: str = "daqp"  #: CasADi conic plugin
    solver_options: Mapping[str, Any] = field(default_factory=dict)  #: merged over the defaults
    split_joints: bool = True  #: two per-joint QPs (True) or one block-diagonal QP
    warm_start: bool = True  #: pass the shifted previous solution (and multipliers)
    #: take the unconstrained minimiser (one product with a gain built once) when it keeps every
    #: bound, and call the QP solver only when it does not (the same optimum: see "Per-solve cost")
    explicit_unconstrained: bool = True
    time_budget_s: float | None = None  #: solve() wall-time limit, s; None = Ts
    #: Heuristic break-away voltage (V, 0 = off): while a joint is at rest (|omega| below
    #: ``rest_velocity_rad_s``) with a position error above ``deadzone_error_threshold_rad`` and a
    #: command towards the target smaller than this, the command is raised to it (report 4.2.5).
    #: Prefer the offset-free estimator (module docstring): this relies on the velocity estimate.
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
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
            set_(name, float(v))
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
        if not isinstance(c, (int, float)) or isinstance(c, bool) or not math.isfinite(c) or c < 0:
            raise ValueError(f"computation_delay_s must be a finite number >= 0, got {c!r}")
        set_("computation_delay_s", float(c))
        for name in ("q_position", "q_velocity", "r_input", "r_rate"):
            vals = _pair(name, getattr(self, name))
            if any(v < 0 for v in vals):
                raise ValueError(f"{name} must be >= 0, got {vals}")
            set_(name, vals)
        if any(q <= 0 for q in self.q_position):
            raise ValueError(f"q_position must be > 0 (the joint must be tracked), got {self.q_position}")
        for j in range(2):
            if self.r_input[j] + self.r_rate[j] <= 0:
                raise ValueError(
                    f"r_input + r_rate must be > 0 for joint {j} (the Riccati equation needs R > 0)"
                )
        lo = _pair("position_lower", self.position_lower, allow_none=True)
        hi = _pair("position_upper", self.position_upper, allow_none=True)
        for j in range(2):
            if lo[j] is not None and hi[j] is not None and lo[j] >= hi[j]:
                raise ValueError(f"position_lower[{j}]={lo[j]} must be < position_upper[{j}]={hi[j]}")
        set_("position_lower", lo)
        set_("position_upper", hi)
        for name in ("slack_linear", "slack_quadratic"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
            set_(name, float(v))
        if self.slack_quadratic <= 0:
            raise ValueError(
                "slack_quadratic must be > 0 (keeps the QP strictly convex for the dense active-set solvers)"
            )
        if not isinstance(self.solver, str) or self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if not isinstance(self.solver_options, Mapping):
            raise ValueError(f"solver_options must be a mapping, got {type(self.solver_options).__name__}")
        tb = self.time_budget_s
        if tb is None:
            tb = self.Ts
        if not isinstance(tb, (int, float)) or isinstance(tb, bool) or not (tb > 0):
            raise ValueError(f"time_budget_s must be > 0 (or None for Ts), got {tb!r}")
        set_("time_budget_s", float(tb))
        for name in ("deadzone_compensation_v", "deadzone_error_threshold_rad", "rest_velocity_rad_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
            set_(name, float(v))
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
                    f"N={self.N} too short for the dead time of joint {j} ({dead:.4f} s = {m} samples);"
                    f" need N >= {m + 2}"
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


def _gradient_matrix(n: int, ts: float) -> np.ndarray:
    """Matrix form of ``np.gradient(y, ts)`` (central inside, one-sided at the ends)."""
    d = np.zeros((n, n))
    if n == 1:
        return d
    d[0, 0], d[0, 1] = -1.0, 1.0
    d[-1, -2], d[-1, -1] = -1.0, 1.0
    for i in range(1, n - 1):
        d[i, i - 1], d[i, i + 1] = -0.5, 0.5
    return d / ts


def _interp_matrix(t_query: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Matrix form of ``np.interp(t_query, t_grid, y)`` (linear, held beyond the ends)."""
    m = np.zeros((t_query.size, t_grid.size))
    for r, t in enumerate(t_query):
        if t <= t_grid[0]:
            m[r, 0] = 1.0
        elif t >= t_grid[-1]:
            m[r, -1] = 1.0
        else:
            i = int(np.searchsorted(t_grid, t) - 1)
            w = (t - t_grid[i]) / (t_grid[i + 1] - t_grid[i])
            m[r, i], m[r, i + 1] = 1.0 - w, w
    return m


class _JointQp:
    """Condensed QP data of one joint; everything per tick is an affine map of
    (z0, reference positions, reference velocities, feed-forward inputs)."""

    def __init__(self, cfg: MpcConfig, j: int):
        n, ts = cfg.N, cfg.Ts
        dead = cfg.computation_delay_s + cfg.input_delay_s[j]
        self.model = mdl = JointModel(cfg.gain[j], cfg.tau[j], 0.0).delayed(ts, dead).delay_states(min_buffer=1)
        a, b, nz, nb = mdl.a, mdl.b, mdl.nz, mdl.n_buffer
        self.n, self.nz, self.nb = n, nz, nb
        # Prediction z_i = A^i z0 + sum_{l<i} A^{i-1-l} B u_l, i = 1..N, stacked.
        apows = [np.eye(nz)]
        for _ in range(n):
            apows.append(a @ apows[-1])
        self.sx = np.vstack(apows[1:])
        self.su = np.zeros((n * nz, n))
        for i in range(n):
            for col in range(i + 1):
                self.su[i * nz : (i + 1) * nz, col] = (apows[i - col] @ b)[:, 0]
        self.sx_th, self.su_th = self.sx[0::nz], self.su[0::nz]
        self.sx_om, self.su_om = self.sx[1::nz], self.su[1::nz]
        # Stage cost and Riccati terminal weight (rate weight = cross term on z[2] = u_{k-1}).
        qth, qom, ru, rdu = cfg.q_position[j], cfg.q_velocity[j], cfg.r_input[j], cfg.r_rate[j]
        q = np.zeros((nz, nz))
        q[0, 0], q[1, 1], q[2, 2] = qth, qom, rdu
        s = np.zeros((nz, 1))
        s[2, 0] = -rdu
        r = np.array([[ru + rdu]])
        self.p = solve_discrete_are(a, b, q, r, s=s)
        self.k_lq = np.linalg.solve(r + b.T @ self.p @ b, b.T @ self.p @ a + s.T)[0]
        qbar = np.zeros((n * nz, n * nz))
        for i in range(n - 1):
            qbar[i * nz, i * nz] = qth
            qbar[i * nz + 1, i * nz + 1] = qom
        qbar[(n - 1) * nz :, (n - 1) * nz :] = self.p
        dmat = np.eye(n) - np.eye(n, k=-1)
        h_u = self.su.T @ qbar @ self.su + rdu * dmat.T @ dmat + ru * np.eye(n)
        self.lower, self.upper = cfg.position_lower[j], cfg.position_upper[j]
        self.has_slack = self.lower is not None or self.upper is not None
        self.nv = n + (1 if self.has_slack else 0)
        h = np.zeros((self.nv, self.nv))
        h[:n, :n] = 2.0 * h_u  # QP convention 1/2 x'Hx + g'x
        if self.has_slack:
            h[n, n] = 2.0 * cfg.slack_quadratic
        self.h = 0.5 * (h + h.T)
        # Linear term g = Gz z0 + Gp pos + Gv vel + Gf uff  (uff over u_{-nb}..u_{N-1}).
        w = 2.0 * self.su.T @ qbar
        zp = np.zeros((n * nz, n))
        zv = np.zeros((n * nz, n))
        zf = np.zeros((n * nz, nb + n))
        for i in range(n):
            zp[i * nz, i] = 1.0
            zv[i * nz + 1, i] = 1.0
        for d in range(nb):  # terminal delay states reference u_{N-1-d}
            zf[(n - 1) * nz + 2 + d, nb + n - 1 - d] = 1.0
        e2 = np.zeros(nz)
        e2[2] = 1.0
        self.gz = w @ self.sx - 2.0 * rdu * np.outer(dmat.T[:, 0], e2)
        self.gp = -w @ zp
        self.gv = -w @ zv
        self.gf = -w @ zf
        self.gf[:, nb:] -= 2.0 * ru * np.eye(n)
        # Feed-forward uff = (w + tau w') / K at the middle of each input's action interval.
        t_ref = ts * np.arange(1, n + 1)
        t_act = ts * np.arange(-nb, n) + dead + 0.5 * ts
        grad = _gradient_matrix(n, ts)
        self.grad = grad
        self.ff = _interp_matrix(t_act, t_ref) @ (np.eye(n) + cfg.tau[j] * grad) / cfg.gain[j]
        # Soft rows: only steps whose theta depends on the decision (not fixed by the delay line).
        rows, tz, lo_mask = [], [], []
        if self.has_slack:
            for i in range(n):
                th_row = self.su_th[i]
                if not np.any(np.abs(th_row) > 1e-14):
                    continue
                for is_low, bound in ((True, self.lower), (False, self.upper)):
                    if bound is None:
                        continue
                    rows.append(np.concatenate([th_row, [1.0 if is_low else -1.0]]))
                    tz.append(self.sx_th[i])
                    lo_mask.append(is_low)
        self.a = np.array(rows) if rows else np.zeros((0, self.nv))
        self.tz = np.array(tz) if tz else np.zeros((0, nz))
        self.lo_mask = np.array(lo_mask, dtype=bool)
        self.lo_rows = np.flatnonzero(self.lo_mask)
        self.hi_rows = np.flatnonzero(~self.lo_mask)
        self.na = self.a.shape[0]
        self.rows_per_step = (self.lower is not None) + (self.upper is not None) if self.has_slack else 0


def _block_diag(mats: list[np.ndarray]) -> np.ndarray:
    out = np.zeros((sum(m.shape[0] for m in mats), sum(m.shape[1] for m in mats)))
    r = c = 0
    for m in mats:
        out[r : r + m.shape[0], c : c + m.shape[1]] = m
        r, c = r + m.shape[0], c + m.shape[1]
    return out


class _Qp:
    """One CasADi conic instance for one or two joint QPs, built once, evaluated through a
    ``FunctionBuffer`` on preallocated numpy arrays (measured: ~0.1 ms less call overhead per
    solve than the keyword call, which converts every argument)."""

    def __init__(self, cfg: MpcConfig, joints: list[tuple[int, _JointQp]]):
        self.joints = joints
        h = _block_diag([jq.h for _, jq in joints])
        a = _block_diag([jq.a for _, jq in joints])
        self.nv, self.na = h.shape[0], a.shape[0]
        opts = _default_solver_options(cfg.solver)
        for k, v in cfg.solver_options.items():
            if isinstance(v, Mapping) and isinstance(opts.get(k), Mapping):
                opts[k] = {**opts[k], **v}
            else:
                opts[k] = v
        opts["error_on_fail"] = True  # failures raise in the buffer call: cheap detection
        h_dm = ca.DM(h)
        a_dm = ca.DM(a) if self.na else ca.DM(0, self.nv)
        try:
            self.solver = ca.conic("mpc_qp", cfg.solver, {"h": h_dm.sparsity(), "a": a_dm.sparsity()}, opts)
        except RuntimeError as exc:  # bad option, or a plugin that does not load
            raise ValueError(f"cannot create CasADi conic solver {cfg.solver!r}: {exc}") from None
        self._buf, self._eval = self.solver.buffer()
        names = self.solver.name_in()
        self.h_nz = np.array(h_dm.nonzeros(), dtype=float)
        self.a_nz = np.array(a_dm.nonzeros(), dtype=float)
        self.g = np.zeros(self.nv)
        self.lba = np.full(self.na, -math.inf)
        self.uba = np.full(self.na, math.inf)
        self.lbx = np.zeros(self.nv)
        self.ubx = np.zeros(self.nv)
        self.x0 = np.zeros(self.nv)
        self.lam_x0 = np.zeros(self.nv)
        self.lam_a0 = np.zeros(self.na)
        bound = {
            "h": self.h_nz, "g": self.g, "a": self.a_nz, "lba": self.lba, "uba": self.uba,
            "lbx": self.lbx, "ubx": self.ubx, "x0": self.x0, "lam_x0": self.lam_x0, "lam_a0": self.lam_a0,
        }  # fmt: skip
        self._keep = []
        for i, name in enumerate(names):
            arr = bound.get(name, np.zeros(self.solver.nnz_in(i)))
            self._keep.append(arr)
            self._buf.set_arg(i, memoryview(arr))
        self.out = {name: np.zeros(self.solver.nnz_out(i)) for i, name in enumerate(self.solver.name_out())}
        for i, name in enumerate(self.solver.name_out()):
            self._buf.set_res(i, memoryview(self.out[name]))
        # Slices of each joint in x and in the constraint rows.
        self.x_slices, self.a_slices, self.eps_index = [], [], []
        xo = ao = 0
        for _, jq in joints:
            self.x_slices.append(slice(xo, xo + jq.n))
            self.eps_index.append(xo + jq.n if jq.has_slack else None)
            self.a_slices.append(slice(ao, ao + jq.na))
            for r, is_low in enumerate(jq.lo_mask):
                if is_low:
                    self.uba[ao + r] = math.inf
                else:
                    self.lba[ao + r] = -math.inf
            if jq.has_slack:
                self.lbx[xo + jq.n] = 0.0
                self.ubx[xo + jq.n] = math.inf
            xo += jq.nv
            ao += jq.na
        self.warm_valid = False
        # The warm start's shift as (destination, source) views, built once: the plan moved one
        # step earlier, its last step repeated; the soft rows' multipliers likewise per step.
        x, lam_x, lam_a = self.out["x"], self.out["lam_x"], self.out["lam_a"]
        self._shift = [(self.x0, x), (self.lam_x0, lam_x)]
        for (_, jq), xs, as_ in zip(self.joints, self.x_slices, self.a_slices):
            s, e = xs.start, xs.stop
            self._shift += [(self.x0[s : e - 1], x[s + 1 : e]), (self.lam_x0[s : e - 1], lam_x[s + 1 : e])]
            k, s, e = jq.rows_per_step, as_.start, as_.stop
            if k and jq.na > k:
                self._shift += [(self.lam_a0[s : e - k], lam_a[s + k : e]), (self.lam_a0[e - k : e], lam_a[e - k : e])]
            elif jq.na:
                self._shift.append((self.lam_a0[s:e], lam_a[s:e]))

    def reset_warm(self) -> None:
        self.x0[:] = 0.0
        self.lam_x0[:] = 0.0
        self.lam_a0[:] = 0.0
        self.warm_valid = False

    def run(self, warm: bool) -> tuple[bool, str]:
        """Evaluate the solver on the bound arrays; returns (success, status)."""
        if not (warm and self.warm_valid):
            self.reset_warm()
        try:
            self._eval()
        except RuntimeError:
            try:
                st = str(self._buf.stats().get("return_status", "solver failed"))
            except RuntimeError:
                st = "solver failed"
            self.reset_warm()
            return False, st
        if not np.isfinite(self.out["x"]).all():
            self.reset_warm()
            return False, "non-finite solution"
        if warm:  # shift the plan one step for the next tick (the last step is repeated)
            for dst, src in self._shift:
                np.copyto(dst, src)
            self.warm_valid = True
        return True, "ok"


class _Stacked:
    """The per-solve maps of :class:`_JointQp` for both joints as a few products on one work
    vector, built once (the affine maps are those of :meth:`MpcController._solve_reference`).

    Work vector ``w``::

        [pos (N, 2) | vel (N, 2) | uff_0 (nb_0 + N) | uff_1 (nb_1 + N) | 1 | z0_0 | z0_1 | v_0 (N) | v_1 (N)]

    with the reference rows (row-major, joints as columns), the feed-forward inputs, a constant 1
    (for the slack's linear weight), the initial augmented states and the planned effective inputs.
    Per solve: ``uff = clip(F vel)``; each QP's linear term ``g = G_q w[:z_end]``; the
    unconstrained plan of every joint ``v = K w[:z_end]`` (K = -H_vv^-1 G: H is block diagonal in
    the joints and in (v, eps)); the predictions ``P w[z_start:]``.
    """

    def __init__(self, cfg: MpcConfig, joints: list[_JointQp], qps: list[_Qp]):
        n = cfg.N
        self.n = n
        o = 4 * n
        self.uff = []
        for jq in joints:
            self.uff.append(slice(o, o + jq.nb + n))
            o += jq.nb + n
        self.one = o
        o += 1
        self.z_start = o
        self.z = []
        for jq in joints:
            self.z.append(slice(o, o + jq.nz))
            o += jq.nz
        self.z_end = o
        self.v = []
        for _ in joints:
            self.v.append(slice(o, o + n))
            o += n
        self.w = w = np.zeros(o)
        w[self.one] = 1.0
        self.pos = w[: 2 * n].reshape(n, 2)
        self.vel = w[2 * n : 4 * n].reshape(n, 2)
        self.vel_flat = w[2 * n : 4 * n]
        self.uff_all = w[self.uff[0].start : self.one]
        self.g_in = w[: self.z_end]
        self.p_in = w[self.z_start :]
        self.v_flat = w[self.v[0].start :]
        self.v_all = self.v_flat.reshape(2, n)  # row j = v_j
        self.dev = np.zeros((2, n))  # scratch: |v - dist|
        self.has_soft = any(jq.has_slack for jq in joints)
        self.z_views = [w[zs] for zs in self.z]
        self.z_delay = [w[zs.start + 2 : zs.stop] for zs in self.z]
        self.uff_views = [w[us] for us in self.uff]
        u0 = self.uff[0].start
        self.f = np.zeros((self.one - u0, 2 * n))
        self.p_pos = np.zeros((2 * n, o - self.z_start))
        self.p_vel = np.zeros((2 * n, o - self.z_start))
        self.k = np.zeros((2 * n, self.z_end))
        for j, jq in enumerate(joints):
            self.f[self.uff[j].start - u0 : self.uff[j].stop - u0, j::2] = jq.ff
            zc = slice(self.z[j].start - self.z_start, self.z[j].stop - self.z_start)
            vc = slice(self.v[j].start - self.z_start, self.v[j].stop - self.z_start)
            self.p_pos[j::2, zc], self.p_pos[j::2, vc] = jq.sx_th, jq.su_th
            self.p_vel[j::2, zc], self.p_vel[j::2, vc] = jq.sx_om, jq.su_om
        # per QP: G (its g rows) and the soft rows' bounds as maps of w[:z_end]
        self.g_mats, self.soft = [], []
        for qp in qps:
            g = np.zeros((qp.nv, self.z_end))
            lo_idx, lo_mat, hi_idx, hi_mat = [], [], [], []
            for (j, jq), xs, as_ in zip(qp.joints, qp.x_slices, qp.a_slices):
                r = g[xs]
                r[:, self.z[j]] = jq.gz
                r[:, j : 2 * n : 2] = jq.gp
                r[:, 2 * n + j : 4 * n : 2] = jq.gv
                r[:, self.uff[j]] = jq.gf
                if jq.has_slack:
                    g[xs.stop, self.one] = cfg.slack_linear
                # unconstrained plan of this joint: eps = 0 (its bound eps >= 0 is then active
                # with multiplier slack_linear >= 0 while no soft row is)
                self.k[j * n : (j + 1) * n] = -np.linalg.solve(jq.h[: jq.n, : jq.n], r)
                for rows, bound, idx, mat in ((jq.lo_rows, jq.lower, lo_idx, lo_mat), (jq.hi_rows, jq.upper, hi_idx, hi_mat)):
                    for row in rows:  # bound - tz z0
                        m = np.zeros(self.z_end)
                        m[self.z[j]] = -jq.tz[row]
                        m[self.one] = bound
                        idx.append(as_.start + row)
                        mat.append(m)
            self.g_mats.append(g)
            self.soft.append(tuple((np.array(i, dtype=int), np.array(m).reshape(-1, self.z_end))
                                   for i, m in ((lo_idx, lo_mat), (hi_idx, hi_mat))))
        # the soft rows of each joint on the predicted angles (steps i = 1..N): rows i - 1 of
        # the plan's predicted positions that a bound applies to
        self.soft_steps = []
        for jq in joints:
            steps = [i for i in range(n) if np.any(np.abs(jq.su_th[i]) > 1e-14)] if jq.has_slack else []
            self.soft_steps.append(np.array(steps, dtype=int))


class MpcController:
    """Delay-aware linear MPC of both joints, built once from :class:`MpcConfig`.

    Call :meth:`solve` once per MPC tick with the observer's estimate (position and velocity of
    each joint), the command actually sent at the previous tick, and the reference preview.
    """

    def __init__(self, config: MpcConfig | None = None, compiled: bool | None = None):
        cfg = MpcConfig() if config is None else config
        if not isinstance(cfg, MpcConfig):
            raise ValueError(f"config must be an MpcConfig, got {type(cfg).__name__}")
        if not ca.has_conic(cfg.solver):
            raise ValueError(f"CasADi conic plugin {cfg.solver!r} does not load here")
        self.config = cfg
        self._joints = [_JointQp(cfg, j) for j in range(2)]
        if cfg.split_joints:
            self._qps = [_Qp(cfg, [(0, self._joints[0])]), _Qp(cfg, [(1, self._joints[1])])]
        else:
            self._qps = [_Qp(cfg, [(0, self._joints[0]), (1, self._joints[1])])]
        self._stk = stk = _Stacked(cfg, self._joints, self._qps)
        self._m_buf = max(jq.nb for jq in self._joints)
        self._delay_line = np.zeros((self._m_buf, 2))  # newest first: u_{k-1}, u_{k-2}, ...
        self._dist = np.zeros(2)  # the input disturbance of the last solve, V (updated in place)
        self._set_input_bounds(self._dist)
        self._kernel = None
        if _want_kernel(compiled) and cfg.explicit_unconstrained and not stk.has_soft:
            self._kernel = _cmpc.MpcKernel(
                cfg.N, (self._joints[0].nb, self._joints[1].nb), self._m_buf, cfg.clamp,
                (stk.w, self._delay_line, self._dist, self._joints[0].grad, stk.f, stk.k, stk.p_pos, stk.p_vel))

    # ------------------------------------------------------------------ inspection
    @property
    def delay_line(self) -> np.ndarray:
        """Commands still in the delay line, newest first (u_{k-1}, u_{k-2}, ..), (M, 2), V; a copy."""
        return self._delay_line.copy()

    @property
    def delay_samples(self) -> tuple[int, int]:
        """Whole MPC samples of dead time (computation + plant) per joint."""
        return (self._joints[0].model.delay_samples, self._joints[1].model.delay_samples)

    @property
    def lq_gain(self) -> list[np.ndarray]:
        """Delay-aware LQ gain per joint on z = [theta, omega, u_{k-1}, ..] (u = -K z about the reference)."""
        return [jq.k_lq.copy() for jq in self._joints]

    @property
    def terminal_weight(self) -> list[np.ndarray]:
        """Riccati terminal weight P per joint (augmented state)."""
        return [jq.p.copy() for jq in self._joints]

    def augmented_model(self, joint: int) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) of the augmented delay-state model of ``joint`` (0 = A, 1 = B)."""
        if joint not in (0, 1):
            raise ValueError(f"joint must be 0 or 1, got {joint!r}")
        m = self._joints[joint].model
        return m.a.copy(), m.b.copy()

    # ------------------------------------------------------------------ state handling
    def reset(self, u_hold: Sequence[float] | np.ndarray = (0.0, 0.0)) -> None:
        """Fill the delay line with ``u_hold`` (V) and drop the warm start."""
        u = _check_vec("u_hold", u_hold, 2)
        self._delay_line[:] = u
        for qp in self._qps:
            qp.reset_warm()

    def _set_input_bounds(self, dist: np.ndarray) -> None:
        clamp = self.config.clamp
        for qp in self._qps:
            for (j, jq), xs in zip(qp.joints, qp.x_slices):
                qp.lbx[xs] = -clamp + dist[j]
                qp.ubx[xs] = clamp + dist[j]
        self._bounds_dist = (float(dist[0]), float(dist[1]))

    def _sync_bounds(self) -> None:
        """The QPs' input bounds for the current disturbance (the kernel updates it in place)."""
        if (self._dist[0], self._dist[1]) != self._bounds_dist:
            self._set_input_bounds(self._dist)

    def _parse_reference(self, reference_preview: Any, reference_velocity: Any) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities on the preview grid t_k + (i+1) Ts, each (N, 2)."""
        n = self.config.N
        pos = _preview("reference_preview", reference_preview, n)
        if reference_velocity is None:
            vel = self._joints[0].grad @ pos  # same grid for both joints
        else:
            vel = _preview("reference_velocity", reference_velocity, n)
        return pos, vel

    # ------------------------------------------------------------------ the solve
    def solve(
        self,
        x0_estimate: Any,
        u_prev: Any,
        reference_preview: Any,
        reference_velocity: Any = None,
        *,
        u_history: Any = None,
        input_disturbance_v: Any = None,
    ) -> MpcResult:
        """Compute the command for this tick (DESIGN §3: applied at the next driver tick).

        Args:
            x0_estimate: (2, 2) array, row j = [theta_j (rad), omega_j (rad/s)] at t_k (observer).
            u_prev: (2,) command sent at the previous tick (V), whoever computed it; it is
                shifted into the delay line.
            reference_preview: (rows, 2) joint positions at t_k + Ts, t_k + 2 Ts, ... (rad);
                (2,) or one row = constant reference. Rows beyond N are ignored, missing rows
                hold the last one.
            reference_velocity: optional (rows, 2) velocities on the same grid (rad/s); default
                finite differences of the preview.
            u_history: optional (M, 2) commands in flight, newest first (u_{k-1} first), which
                replaces the internal delay line; its first row must equal ``u_prev``.
            input_disturbance_v: optional (2,) constant input offset (V) acting on the plant
                (for an external disturbance observer); the commands are corrected for it.

        Returns:
            :class:`MpcResult`. Bad input raises ValueError and changes no state.
        """
        t_start = time.perf_counter()
        cfg = self.config
        n, clamp = cfg.N, cfg.clamp
        stk = self._stk
        flags = None
        if self._kernel is not None and reference_velocity is None and u_history is None:
            pp, pv, u_seq = np.empty(2 * n + 2), np.empty(2 * n + 2), np.empty((n, 2))
            flags = self._kernel.solve(x0_estimate, u_prev, reference_preview, input_disturbance_v, pp, pv, u_seq)
        if flags is None:  # the numpy form (also: the kernel's unusual inputs and their errors)
            x0, free = self._prepare(x0_estimate, u_prev, reference_preview, reference_velocity, u_history,
                                     input_disturbance_v)
        else:
            x0, free = x0_estimate, (bool(flags & 1), bool(flags & 2))
        dist = self._dist
        slack = np.zeros(2)
        if flags == 7:  # the kernel wrote the plan, the predictions and the commands
            success, status = True, "ok"
            for qp in self._qps:
                if qp.warm_valid:
                    qp.reset_warm()
        else:
            success, status = self._finish(x0, free, slack)
            pp, pv = np.empty(2 * n + 2), np.empty(2 * n + 2)
            pp[0], pp[1], pv[0], pv[1] = x0[0, 0], x0[1, 0], x0[0, 1], x0[1, 1]
            np.matmul(stk.p_pos, stk.p_in, out=pp[2:])
            np.matmul(stk.p_vel, stk.p_in, out=pv[2:])
            u_seq = np.empty((n, 2))
            np.subtract(stk.v_all.T, dist, out=u_seq)
            np.clip(u_seq, -clamp, clamp, out=u_seq)
        return self._result(u_seq, success, status, t_start, x0, stk.pos,
                            pp.reshape(n + 1, 2), pv.reshape(n + 1, 2), slack)

    def _result(self, u_seq, success, status, t_start, x0, pos, pred_pos, pred_vel, slack) -> MpcResult:
        """The result of a solve (both forms): the first planned command, with the dead-zone
        compensation when on; never a non-finite command; a solve over the time budget is a
        failure."""
        cfg = self.config
        u_out = u_seq[0].copy()
        if success and cfg.deadzone_compensation_v > 0.0:
            u_out = self._deadzone_comp(u_out, x0, pos)
        if not (math.isfinite(u_out[0]) and math.isfinite(u_out[1])):  # cannot happen (inputs checked)
            u_out[:] = 0.0
            success, status = False, "non-finite command"
        elapsed = time.perf_counter() - t_start
        if success and elapsed > cfg.time_budget_s:
            success = False
            status = f"time budget exceeded ({elapsed * 1e3:.3f} ms > {cfg.time_budget_s * 1e3:.3f} ms)"
        return MpcResult(
            u=u_out,
            success=success,
            status=status,
            solve_time_s=elapsed,
            u_sequence=u_seq,
            predicted_position=pred_pos,
            predicted_velocity=pred_vel,
            slack=slack,
        )

    def _prepare(self, x0_estimate, u_prev, reference_preview, reference_velocity, u_history, input_disturbance_v):
        """The numpy form of the kernel's part of :meth:`solve`: check the inputs (ValueError, no
        state changed), shift the delay line, write the work vector and, with
        ``explicit_unconstrained``, the unconstrained plan. Returns (x0, which joints' plans keep
        their bounds)."""
        cfg = self.config
        n, clamp = cfg.N, cfg.clamp
        stk = self._stk
        x0 = np.asarray(x0_estimate, dtype=float)
        if x0.shape != (2, 2):
            raise ValueError(f"x0_estimate must have shape (2, 2) (joint x [theta, omega]), got {x0.shape}")
        if not np.isfinite(x0).all():
            raise ValueError("x0_estimate must be finite")
        up = _check_vec("u_prev", u_prev, 2)
        _preview("reference_preview", reference_preview, n, out=stk.pos)
        if reference_velocity is None:
            np.matmul(self._joints[0].grad, stk.pos, out=stk.vel)  # same grid for both joints
        else:
            _preview("reference_velocity", reference_velocity, n, out=stk.vel)
        hist = None if u_history is None else self._check_history(u_history, up)
        dist = self._dist if input_disturbance_v is None else _check_vec("input_disturbance_v", input_disturbance_v, 2)
        # ---- all inputs valid: state changes from here on.
        line = self._delay_line
        if hist is not None:
            line[:] = hist
        else:
            line[1:] = line[:-1]
            line[0] = up
        self._dist[:] = dist
        dist = self._dist
        # The decision variables are the effective motor inputs v = u + dist (dist = 0 unless a
        # disturbance estimate is given); the command is u = v - dist.
        for j, jq in enumerate(self._joints):
            z = stk.z_views[j]
            z[0], z[1] = x0[j, 0], x0[j, 1]
            np.add(line[: jq.nb, j], dist[j], out=stk.z_delay[j])
        np.matmul(stk.f, stk.vel_flat, out=stk.uff_all)
        np.clip(stk.uff_all, -clamp, clamp, out=stk.uff_all)
        free = (False, False)
        if cfg.explicit_unconstrained:
            np.matmul(stk.k, stk.g_in, out=stk.v_flat)
            np.subtract(stk.v_all, dist[:, None], out=stk.dev)
            np.abs(stk.dev, out=stk.dev)
            worst = stk.dev.max(axis=1)
            free = (bool(worst[0] <= clamp), bool(worst[1] <= clamp))
            if stk.has_soft and (free[0] or free[1]):
                th = stk.p_pos @ stk.p_in
                free = tuple(free[j] and self._keeps_soft_box(j, th[j::2]) for j in range(2))
        return x0, free

    def _finish(self, x0: np.ndarray, free: tuple[bool, bool], slack: np.ndarray) -> tuple[bool, str]:
        """The QPs of the joints whose unconstrained plan leaves a bound, on the work vector; the
        plan clipped, or the LQ law's when a QP fails. Returns (success, status); ``slack`` (2,) is
        written."""
        cfg = self.config
        stk = self._stk
        dist = self._dist
        v = stk.v_all  # (2, N), row j = joint j's plan
        success = True
        statuses = []
        for qi, qp in enumerate(self._qps):
            if all(free[j] for j, _ in qp.joints):  # the unconstrained plan is the QP's optimum
                if qp.warm_valid:
                    qp.reset_warm()
                continue
            np.matmul(stk.g_mats[qi], stk.g_in, out=qp.g)
            (lo_idx, lo_mat), (hi_idx, hi_mat) = stk.soft[qi]
            if lo_idx.size:
                qp.lba[lo_idx] = lo_mat @ stk.g_in
            if hi_idx.size:
                qp.uba[hi_idx] = hi_mat @ stk.g_in
            self._sync_bounds()
            ok, st = qp.run(cfg.warm_start)
            success &= ok
            statuses.append(st)
            if ok:
                x = qp.out["x"]
                for (j, jq), xs, ei in zip(qp.joints, qp.x_slices, qp.eps_index):
                    v[j] = x[xs]
                    slack[j] = max(0.0, float(x[ei])) if ei is not None else 0.0
        if success:
            np.clip(v, (dist - cfg.clamp)[:, None], (dist + cfg.clamp)[:, None], out=v)
            return True, "ok"
        v[:] = (self._lq(stk.z_views, stk.pos, stk.vel, stk.uff_views) + dist)[:, None]
        slack[:] = 0.0
        return False, "; ".join(s for s in statuses if s != "ok")

    def _keeps_soft_box(self, j: int, theta: np.ndarray) -> bool:
        """Whether joint ``j``'s predicted angles ``theta`` (t_k + Ts .. t_k + N Ts, rad) keep its
        soft box on the steps the decision influences (then the optimal slack is 0)."""
        jq = self._joints[j]
        steps = self._stk.soft_steps[j]
        if not steps.size:
            return True
        th = theta[steps]
        return bool((jq.lower is None or th.min() >= jq.lower) and (jq.upper is None or th.max() <= jq.upper))

    def _check_history(self, u_history: Any, up: np.ndarray) -> np.ndarray:
        """``u_history`` as a finite (M, 2) array whose first row is ``up`` (ValueError otherwise)."""
        try:
            hist = np.array(u_history, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"u_history must be a numeric (M, 2) array with M = {self._m_buf}") from None
        if hist.shape != (self._m_buf, 2) or not np.isfinite(hist).all():
            raise ValueError(f"u_history must be a finite (M, 2) array with M = {self._m_buf}, got {hist.shape}")
        if not np.allclose(hist[0], up):
            raise ValueError("u_prev must equal the first row of u_history")
        return hist

    def _solve_reference(
        self,
        x0_estimate: Any,
        u_prev: Any,
        reference_preview: Any,
        reference_velocity: Any = None,
        *,
        u_history: Any = None,
        input_disturbance_v: Any = None,
    ) -> MpcResult:
        """The direct form of :meth:`solve` (same arguments and result): per-joint products, new
        arrays per call and the QP solver on every call. The test reference of the stacked form;
        both share the state (delay line, warm start, disturbance bounds).
        """
        t_start = time.perf_counter()
        cfg = self.config
        n = cfg.N
        x0 = np.asarray(x0_estimate, dtype=float)
        if x0.shape != (2, 2):
            raise ValueError(f"x0_estimate must have shape (2, 2) (joint x [theta, omega]), got {x0.shape}")
        if not np.isfinite(x0).all():
            raise ValueError("x0_estimate must be finite")
        up = _check_vec("u_prev", u_prev, 2)
        pos, vel = self._parse_reference(reference_preview, reference_velocity)
        if u_history is not None:
            line = self._check_history(u_history, up)
        else:
            line = np.empty_like(self._delay_line)
            line[0] = up
            line[1:] = self._delay_line[:-1]
        dist = self._dist if input_disturbance_v is None else _check_vec("input_disturbance_v", input_disturbance_v, 2)
        # ---- all inputs valid: state changes from here on.
        self._delay_line[:] = line
        if not np.array_equal(dist, self._dist):
            self._dist[:] = dist
            self._set_input_bounds(dist)

        # The decision variables are the effective motor inputs v = u + dist (dist = 0 unless a
        # disturbance estimate is given); the command is u = v - dist.
        z0s, uffs = [], []
        for j, jq in enumerate(self._joints):
            z0 = np.empty(jq.nz)
            z0[:2] = x0[j]
            z0[2:] = line[: jq.nb, j] + dist[j]
            uff = jq.ff @ vel[:, j]
            np.clip(uff, -cfg.clamp, cfg.clamp, out=uff)
            z0s.append(z0)
            uffs.append(uff)
        success = True
        statuses = []
        slack = np.zeros(2)
        v_seq = np.empty((n, 2))
        for qp in self._qps:
            for (j, jq), xs, as_ in zip(qp.joints, qp.x_slices, qp.a_slices):
                z0 = z0s[j]
                qp.g[xs] = jq.gz @ z0 + jq.gp @ pos[:, j] + jq.gv @ vel[:, j] + jq.gf @ uffs[j]
                if jq.has_slack:
                    qp.g[xs.stop] = cfg.slack_linear
                if jq.na:
                    th_free = jq.tz @ z0
                    if jq.lower is not None:
                        qp.lba[jq.lo_rows + as_.start] = jq.lower - th_free[jq.lo_rows]
                    if jq.upper is not None:
                        qp.uba[jq.hi_rows + as_.start] = jq.upper - th_free[jq.hi_rows]
            self._sync_bounds()
            ok, st = qp.run(cfg.warm_start)
            success &= ok
            statuses.append(st)
            if ok:
                x = qp.out["x"]
                for (j, jq), xs, ei in zip(qp.joints, qp.x_slices, qp.eps_index):
                    v_seq[:, j] = x[xs]
                    slack[j] = max(0.0, float(x[ei])) if ei is not None else 0.0
        if success:
            np.clip(v_seq, -cfg.clamp + dist, cfg.clamp + dist, out=v_seq)
            status = "ok"
        else:
            v_seq[:] = self._lq(z0s, pos, vel, uffs) + dist
            slack[:] = 0.0
            status = "; ".join(s for s in statuses if s != "ok")
        pred_pos = np.empty((n + 1, 2))
        pred_vel = np.empty((n + 1, 2))
        pred_pos[0], pred_vel[0] = x0[:, 0], x0[:, 1]
        for j, jq in enumerate(self._joints):
            pred_pos[1:, j] = jq.sx_th @ z0s[j] + jq.su_th @ v_seq[:, j]
            pred_vel[1:, j] = jq.sx_om @ z0s[j] + jq.su_om @ v_seq[:, j]
        u_seq = np.clip(v_seq - dist, -cfg.clamp, cfg.clamp)
        return self._result(u_seq, success, status, t_start, x0, pos, pred_pos, pred_vel, slack)

    def _deadzone_comp(self, u: np.ndarray, x0: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """At rest with an error left, raise a too-small command towards the target to the
        break-away voltage (report 4.2.5: |V| < 0.25 V does not move a joint at rest)."""
        cfg = self.config
        out = u.copy()
        for j in range(2):
            err = pos[0, j] - x0[j, 0]
            if abs(x0[j, 1]) < cfg.rest_velocity_rad_s and abs(err) > cfg.deadzone_error_threshold_rad:
                if out[j] * err >= 0.0 and abs(out[j]) < cfg.deadzone_compensation_v:
                    out[j] = math.copysign(cfg.deadzone_compensation_v, err)
        return out

    def _lq(self, z0s: list[np.ndarray], pos: np.ndarray, vel: np.ndarray, uffs: list[np.ndarray]) -> np.ndarray:
        """Delay-aware LQ law v = uff_0 - K (z0 - z_ref) per joint, clipped (effective input)."""
        v = np.zeros(2)
        ts = self.config.Ts
        for j, jq in enumerate(self._joints):
            nb = jq.nb
            # the state is at t_k, the preview's first row at t_k + Ts: step back along it
            zref = np.concatenate([[pos[0, j] - ts * vel[0, j], vel[0, j]], uffs[j][:nb][::-1]])
            v[j] = uffs[j][nb] - jq.k_lq @ (z0s[j] - zref)
        return np.clip(v, -self.config.clamp, self.config.clamp)

    def lq_tracking_command(self, x0_estimate: Any, reference_preview: Any, reference_velocity: Any = None,
                            input_disturbance_v: Any = None) -> np.ndarray:
        """Delay-aware LQ law along a reference preview (the same feed-forward as :meth:`solve`:
        uff from the preview's velocities, the delay states' references), with the internal delay
        line as left by the last :meth:`solve` and an optional input disturbance (V) as in
        :meth:`solve`; clipped to ±clamp (V). The fallback of a tick whose QP failed or overran:
        unlike :meth:`lq_command` it does not lag a moving reference. Does not change state."""
        x0 = np.asarray(x0_estimate, dtype=float)
        if x0.shape != (2, 2) or not np.isfinite(x0).all():
            raise ValueError("x0_estimate must be a finite (2, 2) array")
        pos, vel = self._parse_reference(reference_preview, reference_velocity)
        dist = np.zeros(2) if input_disturbance_v is None else _check_vec("input_disturbance_v", input_disturbance_v, 2)
        clamp = self.config.clamp
        z0s, uffs = [], []
        for j, jq in enumerate(self._joints):
            z0s.append(np.concatenate([x0[j], self._delay_line[: jq.nb, j] + dist[j]]))
            uffs.append(np.clip(jq.ff @ vel[:, j], -clamp, clamp))
        return np.clip(self._lq(z0s, pos, vel, uffs) - dist, -clamp, clamp)

    def lq_command(self, x0_estimate: Any, reference: Any, u_history: Any | None = None) -> np.ndarray:
        """Delay-aware LQ law (the MPC's terminal controller) towards a constant ``reference``
        (2,) rad, clipped to ±clamp (V). Uses the internal delay line unless ``u_history``
        (M, 2, newest first) is given. Does not change state.
        """
        x0 = np.asarray(x0_estimate, dtype=float)
        if x0.shape != (2, 2) or not np.isfinite(x0).all():
            raise ValueError("x0_estimate must be a finite (2, 2) array")
        ref = _check_vec("reference", reference, 2)
        line = self._delay_line if u_history is None else np.asarray(u_history, dtype=float)
        if line.shape != (self._m_buf, 2) or not np.isfinite(line).all():
            raise ValueError(f"u_history must be a finite (M, 2) array with M = {self._m_buf}")
        z0s = [np.concatenate([x0[j], line[: jq.nb, j]]) for j, jq in enumerate(self._joints)]
        pos = np.tile(ref, (self.config.N, 1))
        uffs = [np.zeros(jq.nb + self.config.N) for jq in self._joints]
        return self._lq(z0s, pos, np.zeros_like(pos), uffs)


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
    """(rows, 2) or (2,) -> (n, 2): truncated, or padded by holding the last row; written into
    ``out`` (n, 2) when given (left as it was when the value is refused)."""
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
