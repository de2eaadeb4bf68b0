"""Linear, delay-aware, constrained MPC of the two pantograph joints (report 7; DESIGN §5, §7).

Pure core (no ROS). Units: rad, rad/s, V, s. This module holds :class:`MpcController`, which
solves the condensed QP of :mod:`.mpc_problem` every tick with the CasADi ``conic`` backend of
:mod:`.mpc_qp`, and re-exports the MPC's public names (:class:`MpcConfig`, :class:`MpcResult`,
:data:`SOLVERS`, :func:`available_solvers`).

Delay line: the MPC keeps the last M commands (newest first). Each ``solve`` receives the command
actually sent at the previous tick (``u_prev``: the MPC's own, or the LQ fallback's) and shifts it
in, so the prediction knows what is already on its way to the motors.

One problem or two: the model is decoupled per joint (report 4.2.4: coupling within 5 %) and the
soft constraints are per-joint boxes, so the two-joint QP is block diagonal. ``split_joints=True``
(default) solves two QPs of N+1 variables instead of one of 2N+2 (dense active-set work grows
about cubically with the variables). A constraint coupling the joints (the safe workspace
linearised along the path) needs ``split_joints=False``; both forms give the same answer (tested).

Per-solve cost: when the unconstrained minimiser of a joint keeps every bound (|v - d_hat| <=
clamp and the soft box on the influenced steps) it *is* the QP's optimum (KKT: no constraint
active, the slack's bound eps >= 0 active with multiplier rho_1 >= 0), and the QP solver is
called only for the joints whose plan does not (``explicit_unconstrained``; off = the solver
every time). The vector part runs in a compiled kernel (``_cmpc.c``) when built and there is no
soft box; the numpy form is the same products, and ``_solve_reference`` (:mod:`.mpc_reference`:
per-joint products, the solver every call) is kept as the test reference.

Offset-free behaviour and friction: the plant (report 4.2.5) does not move at rest while
|V| < 0.25 V. A state observer whose model has no dead zone believes a sub-break-away command
still moves the joint, so a plain MPC stops short of the target. Offset-free MPC (Pannocchia &
Rawlings 2003) removes that offset: an input-disturbance estimate d_hat
(``mpc_estimator.OffsetFreeEstimator``, a Kalman filter on [theta, omega, d] fed with the measured
angle and the applied command) is passed as ``solve(..., input_disturbance_v=d_hat)`` and the MPC
plans the effective input u + d_hat, which is integral action on the measured angle. While
tracking, a constant d_hat cannot follow the friction (it flips sign with the velocity), so the
runtime (``mpc_runtime.FrictionCompensation``) adds the friction voltage at the velocity this MPC
predicts for the interval its command acts over (``MpcResult.predicted_velocity``) and feeds the
MPC and the estimator the command without it. ``deadzone_compensation_v`` (off by default) raises
a small command towards the target to the break-away voltage while the joint is at rest.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from typing import Any

import casadi as ca
import numpy as np

from .mpc_config import MpcConfig, MpcResult, _check_vec, _preview
from .mpc_problem import _JointQp, _Stacked
from .mpc_qp import SOLVERS, _Qp, available_solvers
from .mpc_reference import solve_reference

__all__ = ["MpcConfig", "MpcResult", "MpcController", "SOLVERS", "available_solvers"]

try:  # the compiled per-solve kernel (_cmpc.c), built by setup.py; the numpy form is the reference
    from . import _cmpc
except ImportError:  # a source tree without the build
    _cmpc = None


def _want_kernel(compiled: bool | None) -> bool:
    """Tell whether to use the compiled kernel.

    ``compiled`` None = when built and not switched off by ``PANTOGRAPH_PURE_PYTHON_CORE=1`` (as
    the observers' and controllers' compiled core).
    """
    if compiled is None:
        return _cmpc is not None and os.environ.get("PANTOGRAPH_PURE_PYTHON_CORE", "") in ("", "0")
    if compiled and _cmpc is None:
        raise RuntimeError("the compiled MPC kernel (pantograph_control._cmpc) is not built")
    return bool(compiled)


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
                (stk.w, self._delay_line, self._dist, self._joints[0].grad, stk.f, stk.k,
                 stk.p_pos, stk.p_vel))

    # ------------------------------------------------------------------ inspection
    @property
    def delay_line(self) -> np.ndarray:
        """Commands still in the delay line, newest first (u_{k-1}, u_{k-2}, ..), (M, 2), V.

        A copy.
        """
        return self._delay_line.copy()

    @property
    def delay_samples(self) -> tuple[int, int]:
        """Whole MPC samples of dead time (computation + plant) per joint."""
        return (self._joints[0].model.delay_samples, self._joints[1].model.delay_samples)

    @property
    def lq_gain(self) -> list[np.ndarray]:
        """Delay-aware LQ gain per joint on z = [theta, omega, u_{k-1}, ..].

        u = -K z about the reference.
        """
        return [jq.k_lq.copy() for jq in self._joints]

    @property
    def terminal_weight(self) -> list[np.ndarray]:
        """Riccati terminal weight P per joint (augmented state)."""
        return [jq.p.copy() for jq in self._joints]

    def augmented_model(self, joint: int) -> tuple[np.ndarray, np.ndarray]:
        """Return (A, B) of the augmented delay-state model of ``joint`` (0 = A, 1 = B)."""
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
        """Set the QPs' input bounds for the current disturbance (the kernel updates it)."""
        if (self._dist[0], self._dist[1]) != self._bounds_dist:
            self._set_input_bounds(self._dist)

    def _parse_reference(self, reference_preview: Any, reference_velocity: Any,
                         pos: np.ndarray | None = None,
                         vel: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Return positions and velocities on the preview grid t_k + (i+1) Ts, each (N, 2).

        They are written into ``pos`` and ``vel`` (N, 2) when given.
        """
        n = self.config.N
        pos = _preview("reference_preview", reference_preview, n, out=pos)
        if reference_velocity is None:
            vel = np.matmul(self._joints[0].grad, pos, out=vel)  # same grid for both joints
        else:
            vel = _preview("reference_velocity", reference_velocity, n, out=vel)
        return pos, vel

    def _check_inputs(self, x0_estimate, u_prev, reference_preview, reference_velocity, u_history,
                      input_disturbance_v, pos=None, vel=None):
        """Check the arguments of a solve (both forms): ValueError before any state changes.

        Return (x0 (2, 2), u_prev (2,) V, the reference positions and velocities (N, 2), written
        into ``pos`` and ``vel`` when given, u_history (M, 2) V or None, the input disturbance
        (2,) V: the last solve's when not given).
        """
        x0 = np.asarray(x0_estimate, dtype=float)
        if x0.shape != (2, 2):
            raise ValueError(
                f"x0_estimate must have shape (2, 2) (joint x [theta, omega]), got {x0.shape}")
        if not np.isfinite(x0).all():
            raise ValueError("x0_estimate must be finite")
        up = _check_vec("u_prev", u_prev, 2)
        pos, vel = self._parse_reference(reference_preview, reference_velocity, pos, vel)
        hist = None if u_history is None else self._check_history(u_history, up)
        dist = self._dist if input_disturbance_v is None else _check_vec(
            "input_disturbance_v", input_disturbance_v, 2)
        return x0, up, pos, vel, hist, dist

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
            flags = self._kernel.solve(
                x0_estimate, u_prev, reference_preview, input_disturbance_v, pp, pv, u_seq
            )
        if flags is None:  # the numpy form (also: the kernel's unusual inputs and their errors)
            x0, free = self._prepare(x0_estimate, u_prev, reference_preview, reference_velocity,
                                     u_history, input_disturbance_v)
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

    def _result(
        self, u_seq, success, status, t_start, x0, pos, pred_pos, pred_vel, slack
    ) -> MpcResult:
        """Return the result of a solve (both forms).

        The command is the first planned one, with the dead-zone compensation when on; never a
        non-finite command; a solve over the time budget is a failure.
        """
        cfg = self.config
        u_out = u_seq[0].copy()
        if success and cfg.deadzone_compensation_v > 0.0:
            u_out = self._deadzone_comp(u_out, x0, pos)
        # cannot happen (inputs checked)
        if not (math.isfinite(u_out[0]) and math.isfinite(u_out[1])):
            u_out[:] = 0.0
            success, status = False, "non-finite command"
        elapsed = time.perf_counter() - t_start
        if success and elapsed > cfg.time_budget_s:
            success = False
            status = (
                f"time budget exceeded ({elapsed * 1e3:.3f} ms > {cfg.time_budget_s * 1e3:.3f} ms)"
            )
        return MpcResult(u=u_out, success=success, status=status, solve_time_s=elapsed,
                         u_sequence=u_seq, predicted_position=pred_pos,
                         predicted_velocity=pred_vel, slack=slack)

    def _prepare(self, x0_estimate, u_prev, reference_preview, reference_velocity, u_history,
                 input_disturbance_v):
        """Do the kernel's part of :meth:`solve` in numpy.

        Check the inputs (ValueError, no state changed), shift the delay line, write the work
        vector and, with ``explicit_unconstrained``, the unconstrained plan. Return (x0, which
        joints' plans keep their bounds).
        """
        cfg = self.config
        clamp = cfg.clamp
        stk = self._stk
        x0, up, _, _, hist, dist = self._check_inputs(
            x0_estimate, u_prev, reference_preview, reference_velocity, u_history,
            input_disturbance_v, stk.pos, stk.vel)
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

    def _finish(
        self, x0: np.ndarray, free: tuple[bool, bool], slack: np.ndarray
    ) -> tuple[bool, str]:
        """Solve the QPs of the joints whose unconstrained plan leaves a bound, on the work vector.

        The plan is clipped, or the LQ law's when a QP fails. Return (success, status); ``slack``
        (2,) is written.
        """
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
            ok, st = self._run_qp(qp, v, slack)
            success &= ok
            statuses.append(st)
        if success:
            np.clip(v, (dist - cfg.clamp)[:, None], (dist + cfg.clamp)[:, None], out=v)
            return True, "ok"
        v[:] = (self._lq(stk.z_views, stk.pos, stk.vel, stk.uff_views) + dist)[:, None]
        slack[:] = 0.0
        return False, "; ".join(s for s in statuses if s != "ok")

    def _keeps_soft_box(self, j: int, theta: np.ndarray) -> bool:
        """Tell whether joint ``j``'s predicted angles ``theta`` keep its soft box.

        ``theta`` on t_k + Ts .. t_k + N Ts, rad; only the steps the decision influences count
        (when they keep it, the optimal slack is 0).
        """
        jq = self._joints[j]
        steps = self._stk.soft_steps[j]
        if not steps.size:
            return True
        th = theta[steps]
        return bool((jq.lower is None or th.min() >= jq.lower)
                    and (jq.upper is None or th.max() <= jq.upper))

    def _check_history(self, u_history: Any, up: np.ndarray) -> np.ndarray:
        """Return ``u_history`` as a finite (M, 2) array whose first row is ``up``.

        ValueError otherwise.
        """
        try:
            hist = np.array(u_history, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"u_history must be a numeric (M, 2) array with M = {self._m_buf}"
            ) from None
        if hist.shape != (self._m_buf, 2) or not np.isfinite(hist).all():
            raise ValueError(
                f"u_history must be a finite (M, 2) array with M = {self._m_buf}, got {hist.shape}"
            )
        if not np.allclose(hist[0], up):
            raise ValueError("u_prev must equal the first row of u_history")
        return hist

    def _run_qp(self, qp: _Qp, plan: np.ndarray, slack: np.ndarray) -> tuple[bool, str]:
        """Solve ``qp`` with the input bounds of the current disturbance (both forms).

        On success, row j of ``plan`` receives joint j's planned effective inputs (V) and
        ``slack[j]`` its slack (rad). Return (success, status).
        """
        self._sync_bounds()
        ok, st = qp.run(self.config.warm_start)
        if ok:
            x = qp.out["x"]
            for (j, _), xs, ei in zip(qp.joints, qp.x_slices, qp.eps_index):
                plan[j] = x[xs]
                slack[j] = max(0.0, float(x[ei])) if ei is not None else 0.0
        return ok, st

    #: the direct form of :meth:`solve`, the test reference (:mod:`.mpc_reference`)
    _solve_reference = solve_reference

    def _deadzone_comp(self, u: np.ndarray, x0: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """Raise a too-small command at rest towards the target to the break-away voltage.

        Only with an error left (report 4.2.5: |V| < 0.25 V does not move a joint at rest).
        """
        cfg = self.config
        out = u.copy()
        for j in range(2):
            err = pos[0, j] - x0[j, 0]
            if (
                abs(x0[j, 1]) < cfg.rest_velocity_rad_s
                and abs(err) > cfg.deadzone_error_threshold_rad
            ):
                if out[j] * err >= 0.0 and abs(out[j]) < cfg.deadzone_compensation_v:
                    out[j] = math.copysign(cfg.deadzone_compensation_v, err)
        return out

    def _lq(
        self, z0s: list[np.ndarray], pos: np.ndarray, vel: np.ndarray, uffs: list[np.ndarray]
    ) -> np.ndarray:
        """Delay-aware LQ law v = uff_0 - K (z0 - z_ref) per joint, clipped (effective input)."""
        v = np.zeros(2)
        ts = self.config.Ts
        for j, jq in enumerate(self._joints):
            nb = jq.nb
            # the state is at t_k, the preview's first row at t_k + Ts: step back along it
            zref = np.concatenate([[pos[0, j] - ts * vel[0, j], vel[0, j]], uffs[j][:nb][::-1]])
            v[j] = uffs[j][nb] - jq.k_lq @ (z0s[j] - zref)
        return np.clip(v, -self.config.clamp, self.config.clamp)

    def lq_tracking_command(self, x0_estimate: Any, reference_preview: Any,
                            reference_velocity: Any = None,
                            input_disturbance_v: Any = None) -> np.ndarray:
        """Return the delay-aware LQ law along a reference preview, clipped to ±clamp (V).

        The same feed-forward as :meth:`solve` (uff from the preview's velocities, the delay
        states' references), with the internal delay line as left by the last :meth:`solve` and an
        optional input disturbance (V) as in :meth:`solve`. The fallback of a tick whose QP failed
        or overran: unlike :meth:`lq_command` it does not lag a moving reference. Does not change
        state.
        """
        x0 = np.asarray(x0_estimate, dtype=float)
        if x0.shape != (2, 2) or not np.isfinite(x0).all():
            raise ValueError("x0_estimate must be a finite (2, 2) array")
        pos, vel = self._parse_reference(reference_preview, reference_velocity)
        dist = np.zeros(2) if input_disturbance_v is None else _check_vec(
            "input_disturbance_v", input_disturbance_v, 2)
        clamp = self.config.clamp
        z0s, uffs = [], []
        for j, jq in enumerate(self._joints):
            z0s.append(np.concatenate([x0[j], self._delay_line[: jq.nb, j] + dist[j]]))
            uffs.append(np.clip(jq.ff @ vel[:, j], -clamp, clamp))
        return np.clip(self._lq(z0s, pos, vel, uffs) - dist, -clamp, clamp)

    def lq_command(
        self, x0_estimate: Any, reference: Any, u_history: Any | None = None
    ) -> np.ndarray:
        """Return the delay-aware LQ law towards a constant ``reference`` (2,) rad.

        The MPC's terminal controller, clipped to ±clamp (V). Uses the internal delay line unless
        ``u_history`` (M, 2, newest first) is given. Does not change state.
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
