"""The phase-plane grid of the feed planner (issue 17 item 2).

Grid points in s per planned curve, the curves' derivatives on it, and the bounds the joints'
voltage model puts on (s'', s'^2) at each point, with the exact root helpers of the backward and
forward passes.

Model (report 4.3, :class:`pantograph_common.model.JointModel`): tau q_ddot + q_dot = K u per
joint. Pure Python/numpy, no ROS import. Units: m, m/s, m/s^2, rad, V, s.
"""
from __future__ import annotations

import math
from typing import Sequence, Tuple

import numpy as np

from pantograph_common.model import JointModel, PlantModel

from .paths.curves import _Arc
from .plan_geometry import _Piece

def _check_model(model) -> Tuple[JointModel, JointModel]:
    if isinstance(model, PlantModel):
        return model.joints
    if isinstance(model, JointModel):
        return (model, model)
    raise ValueError(f"model must be a PlantModel or JointModel, got {type(model).__name__}")


#: Largest turn of the tangent (rad) within one grid interval on an arc: the joint derivatives
#: change with the direction, so a small blend arc needs many intervals although it is short.
ARC_ANGLE_STEP = 0.02


def _intervals(curve, ds: float) -> int:
    n = max(2, int(math.ceil(curve.length / ds)))
    if isinstance(curve, _Arc):
        n = max(n, int(math.ceil(curve.length / curve.radius / ARC_ANGLE_STEP)))
    return n


def _grid(pieces: Sequence[_Piece], ds: float):
    """Grid points per piece: (piece index per interval, s within piece at both ends, global s)."""
    seg_idx, s_loc0, s_loc1 = [], [], []
    for k, pc in enumerate(pieces):
        L = pc.curve.length
        n = _intervals(pc.curve, ds)
        e = np.linspace(0.0, L, n + 1)
        seg_idx.append(np.full(n, k))
        s_loc0.append(e[:-1])
        s_loc1.append(e[1:])
    return np.concatenate(seg_idx), np.concatenate(s_loc0), np.concatenate(s_loc1)


def _eval_curves(pieces, seg_idx, s_loc):
    pos = np.empty((s_loc.size, 2))
    d1 = np.empty_like(pos)
    d2 = np.empty_like(pos)
    # seg_idx is sorted (pieces in order): one slice per piece
    ks = np.arange(len(pieces))
    lo_i = np.searchsorted(seg_idx, ks, side="left")
    hi_i = np.searchsorted(seg_idx, ks, side="right")
    for k, a0, a1 in zip(ks.tolist(), lo_i.tolist(), hi_i.tolist()):
        if a1 > a0:
            p_, a_, b_ = pieces[k].curve.eval(s_loc[a0:a1])
            pos[a0:a1], d1[a0:a1], d2[a0:a1] = p_, a_, b_
    return pos, d1, d2


def _bounds(p: np.ndarray, pp: np.ndarray, joints, U: float, ds: float):
    """Return, per point and joint, tau (s) and the voltage bounds [lo, hi].

    The bounds (V times K) are on tau (p s'' + pp s'^2) + p s' and keep |u| <= U for every friction
    level in [0, dead_zone] (the friction's sign is the joint velocity's where it cannot change
    within ``ds``).
    """
    K = np.array([j.gain for j in joints])
    tau = np.array([j.time_constant for j in joints])
    f = np.array([j.dead_zone for j in joints])
    if np.any(f >= U):
        raise ValueError(f"friction level {f.max()} V leaves no voltage below the bound {U} V")
    # sign of the joint velocity known where it cannot change within one grid step
    definite = np.abs(p) > 2.0 * np.abs(pp) * ds + 1e-12
    sg = np.where(definite, np.sign(p), 0.0)
    lo = np.where(sg > 0, -U, np.where(sg < 0, -U + f, -U + f)) * K
    hi = np.where(sg > 0, U - f, np.where(sg < 0, U, U - f)) * K
    return tau, lo, hi


def _first_root(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest r >= 0 at which a r^2 + b r + c turns positive, given c <= 0 (feasible at r = 0).

    Inf where it stays <= 0 for all r >= 0 (vectorised, cancellation-free forms).
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4.0 * a * c
        sq = np.sqrt(np.maximum(disc, 0.0))
        # a > 0: roots r- <= 0 <= r+ ; r+ = -2c / (b + sq) (b >= 0) or (-b + sq) / (2a) (b < 0)
        r_pos = np.where(b >= 0, -2.0 * c / (b + sq), (-b + sq) / (2.0 * a))
        # a < 0: positive only between two positive roots (b > 0, disc > 0): the smaller one,
        # -2c / (b + sq) (the cancellation-free form of (-b + sq) / (2a))
        r_neg = np.where((disc > 0) & (b > 0), -2.0 * c / (b + sq), np.inf)
        # a == 0: b r + c
        r_lin = np.where(b > 0, -c / b, np.inf)
    out = np.where(a > 0, r_pos, np.where(a < 0, r_neg, r_lin))
    out = np.where(np.isnan(out), np.inf, out)
    out = np.where(c > 0, 0.0, out)
    return np.maximum(out, 0.0)


def _largest_controllable(target, two_ds, tau, zlo, zx, xmax) -> float:
    """Largest x in [0, xmax] with x + two_ds a_lo(x) <= target.

    Where a_lo = max_j (zlo_j + zx_j x - sqrt x) / tau_j.

    Each h_j(x) = x + (two_ds/tau_j)(zlo_j + zx_j x - sqrt x) is convex with h_j(0) <= target,
    so the answer is the smallest of the upper roots of h_j = target (a quadratic in sqrt x).
    """
    best = xmax
    for j in (0, 1):
        c_ = two_ds / tau[j]
        a0, sl = zlo[j], zx[j]
        if not (math.isfinite(a0) and math.isfinite(sl)):
            continue
        A = 1.0 + c_ * sl
        B = -c_
        C = c_ * a0 - target
        if C > 0:
            return 0.0
        if A <= 0:
            continue
        disc = B * B - 4 * A * C
        r = (-B + math.sqrt(max(disc, 0.0))) / (2 * A)
        best = min(best, r * r)
    return best


def _peak_cartesian_acceleration(pieces, seg, s0l, sd, sdd) -> float:
    pos, d1, d2 = _eval_curves(pieces, seg, s0l)
    v2 = sd[:-1] ** 2
    acc = d1 * sdd[:, None] + d2 * v2[:, None]
    return float(np.max(np.hypot(acc[:, 0], acc[:, 1]))) if acc.size else 0.0
