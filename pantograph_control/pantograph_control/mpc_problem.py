"""The MPC's condensed QP, built once from :class:`~pantograph_control.mpc_config.MpcConfig`.

Pure numpy / scipy (report 7; DESIGN §5, §7). Units: rad, rad/s, V, s.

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
  once, only the linear term and the constraint bounds change per tick (:class:`_JointQp`).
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

Per-solve cost: everything that changes per solve is an affine map of the inputs except the clip
of the feed-forward, so the maps of both joints are stacked once (:class:`_Stacked`: one work
vector, a few matrices) and a solve forms only vectors. H is constant and block diagonal
(joints; inputs and slack), so the unconstrained minimiser of every joint is one product with
K = -H_vv^-1 G (slack 0).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import solve_discrete_are

from pantograph_common.model import JointModel

if TYPE_CHECKING:
    from .mpc_config import MpcConfig
    from .mpc_qp import _Qp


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
    """Condensed QP data of one joint.

    Everything per tick is an affine map of (z0, reference positions, reference velocities,
    feed-forward inputs).
    """

    def __init__(self, cfg: MpcConfig, j: int):
        n, ts = cfg.N, cfg.Ts
        dead = cfg.computation_delay_s + cfg.input_delay_s[j]
        self.model = mdl = (
            JointModel(cfg.gain[j], cfg.tau[j], 0.0).delayed(ts, dead).delay_states(min_buffer=1)
        )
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
        self.rows_per_step = (
            (self.lower is not None) + (self.upper is not None) if self.has_slack else 0
        )


class _Stacked:
    """The per-solve maps of :class:`_JointQp` for both joints as a few products on one vector.

    Built once; the affine maps are those of :func:`~pantograph_control.mpc_reference.
    solve_reference`. Work vector ``w``::

        [pos (N, 2) | vel (N, 2) | uff_0 (nb_0 + N) | uff_1 (nb_1 + N) | 1 | z0_0 | z0_1
         | v_0 (N) | v_1 (N)]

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
                for rows, bound, idx, mat in (
                    (jq.lo_rows, jq.lower, lo_idx, lo_mat),
                    (jq.hi_rows, jq.upper, hi_idx, hi_mat),
                ):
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
            steps = (
                [i for i in range(n) if np.any(np.abs(jq.su_th[i]) > 1e-14)]
                if jq.has_slack
                else []
            )
            self.soft_steps.append(np.array(steps, dtype=int))
