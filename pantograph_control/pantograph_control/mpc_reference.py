"""The direct form of the MPC's solve: the reference its stacked and compiled forms are tested on.

:func:`solve_reference` is the method ``MpcController._solve_reference`` (it reads and updates the
controller's state as :meth:`~pantograph_control.mpc.MpcController.solve` does): the affine maps
of :class:`~pantograph_control.mpc_problem._JointQp` applied joint by joint, new arrays per call
and the QP solver on every call (report 7). Units: rad, rad/s, V, s.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from .mpc_config import MpcResult

if TYPE_CHECKING:
    from .mpc import MpcController


def solve_reference(self: MpcController, x0_estimate: Any, u_prev: Any, reference_preview: Any,
                    reference_velocity: Any = None, *, u_history: Any = None,
                    input_disturbance_v: Any = None) -> MpcResult:
    """Solve as :meth:`MpcController.solve` does (same arguments and result), the direct way.

    Per-joint products, new arrays per call and the QP solver on every call: the test reference
    of the stacked form; both share the state (delay line, warm start, disturbance bounds).
    """
    t_start = time.perf_counter()
    cfg = self.config
    n = cfg.N
    x0, up, pos, vel, line, dist = self._check_inputs(
        x0_estimate, u_prev, reference_preview, reference_velocity, u_history, input_disturbance_v)
    if line is None:
        line = np.empty_like(self._delay_line)
        line[0] = up
        line[1:] = self._delay_line[:-1]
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
        ok, st = self._run_qp(qp, v_seq.T, slack)
        success &= ok
        statuses.append(st)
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
