"""The MPC's QP solver backend: CasADi ``conic`` on preallocated arrays (report 7).

:data:`SOLVERS` are the qpsol plugins (qpoases, osqp, daqp, proxqp, highs, qrqp) this module has
options for; :class:`_Qp` is one conic instance for the condensed QP of one joint or of both (the
block-diagonal form, ``MpcConfig.split_joints=False``), with the QP convention
1/2 x'Hx + g'x, bounds lbx <= x <= ubx and lba <= A x <= uba, and the shifted warm start. The
decision variables are the effective inputs (V) and the slacks (rad).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from .mpc_config import MpcConfig
    from .mpc_problem import _JointQp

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


def _block_diag(mats: list[np.ndarray]) -> np.ndarray:
    out = np.zeros((sum(m.shape[0] for m in mats), sum(m.shape[1] for m in mats)))
    r = c = 0
    for m in mats:
        out[r : r + m.shape[0], c : c + m.shape[1]] = m
        r, c = r + m.shape[0], c + m.shape[1]
    return out


class _Qp:
    """One CasADi conic instance for one or two joint QPs, built once.

    It is evaluated through a ``FunctionBuffer`` on preallocated numpy arrays (the keyword call
    would convert every argument on every solve).
    """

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
            self.solver = ca.conic(
                "mpc_qp", cfg.solver, {"h": h_dm.sparsity(), "a": a_dm.sparsity()}, opts
            )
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
            "lbx": self.lbx, "ubx": self.ubx, "x0": self.x0, "lam_x0": self.lam_x0,
            "lam_a0": self.lam_a0,
        }  # fmt: skip
        self._keep = []
        for i, name in enumerate(names):
            arr = bound.get(name, np.zeros(self.solver.nnz_in(i)))
            self._keep.append(arr)
            self._buf.set_arg(i, memoryview(arr))
        self.out = {
            name: np.zeros(self.solver.nnz_out(i)) for i, name in enumerate(self.solver.name_out())
        }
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
            self._shift += [
                (self.x0[s : e - 1], x[s + 1 : e]),
                (self.lam_x0[s : e - 1], lam_x[s + 1 : e]),
            ]
            k, s, e = jq.rows_per_step, as_.start, as_.stop
            if k and jq.na > k:
                self._shift += [
                    (self.lam_a0[s : e - k], lam_a[s + k : e]),
                    (self.lam_a0[e - k : e], lam_a[e - k : e]),
                ]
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
