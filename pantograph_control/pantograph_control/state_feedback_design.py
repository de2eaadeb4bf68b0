"""State feedback with integral action for one joint (report 6.1-6.3; DESIGN section 5).

Pole placement, LQ (with a prescribed closed-loop bandwidth by a shifted LQ, its alpha kept in a
cache file between processes), the closed-loop bandwidth. Continuous time, on the delay-free model
x = [theta, omega] augmented with xi' = r - y; u = -Kx x - Ki xi, so Ki < 0.
"""
from __future__ import annotations

import json
import math
import os
import pathlib
import tempfile
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np
import scipy.linalg


from . import loop_analysis as analysis
from . import design_numerics as ld
from .loop_analysis import Margins
from .model import ServoModel
from .design_checks import (DesignError, _finite, _model, _poles_json, _require_stable, _sorted,
                            _weight_matrix,
                            check_poles, gain_pair)

# No python-control, scipy.signal or scipy.optimize here (pantograph_control.joint_designs'
# docstring):
# importing this module and designing stay light.

__all__ = ["StateFeedbackDesign", "alpha_cache_file", "closed_loop_bandwidth",
           "design_state_feedback_lq",
           "design_state_feedback_place", "state_feedback_from_gains"]


@dataclass(frozen=True)
class StateFeedbackDesign:
    """u = -Kx x - Ki xi, xi' = r - y (report 6): kx = [V/rad, V s/rad], ki in V/(rad s).

    poles: eig(A_a - B_a [Kx Ki]); margins: loop at the plant input with the full state;
    method 'acker' | 'place' | 'lq'; q, r the LQ weights (None for pole placement).
    """

    kx: np.ndarray
    ki: float
    poles: np.ndarray
    margins: Margins
    method: str
    q: np.ndarray | None = None
    r: float | None = None
    alpha: float = 0.0
    name: str = "state_feedback"

    @property
    def gain(self) -> np.ndarray:
        """[Kx, Ki] (1x3)."""
        return np.array([self.kx[0], self.kx[1], self.ki])

    def as_dict(self) -> dict:
        return {"type": self.name, "method": self.method, "kx": self.kx.tolist(), "ki": self.ki,
                "poles": _poles_json(self.poles), "margins": self.margins.as_dict(),
                "q": None if self.q is None else np.asarray(self.q).tolist(), "r": self.r,
                "alpha": self.alpha}


def state_feedback_from_gains(kx: Sequence[float], ki: float, model: ServoModel | None = None,
                              method: str = "given", q: np.ndarray | None = None,
                              r: float | None = None) -> StateFeedbackDesign:
    """Wrap and check given gains (finite, closed loop stable)."""
    m = _model(model)
    kx_arr = gain_pair("kx", kx, " [V/rad, V s/rad]")
    ki = _finite("ki", ki)
    aa, ba = m.augmented_matrices()
    poles = _sorted(np.linalg.eigvals(aa - ba @ np.array([[kx_arr[0], kx_arr[1], ki]])))
    _require_stable(poles, f"state feedback ({method})")
    loop = analysis.state_feedback_loop_polynomials(m, kx_arr, ki)
    return StateFeedbackDesign(kx=kx_arr, ki=ki, poles=poles, margins=analysis.margins_of(*loop),
                               method=method, q=q, r=r)


def design_state_feedback_place(poles: Sequence[complex] = (-13.0, -15.0, -17.0),
                                model: ServoModel | None = None,
                                method: str = "acker") -> StateFeedbackDesign:
    """Pole placement on the integral-augmented model (report 6.1.1, 6.2.1; MATLAB ``acker``).

    (-13, -15, -17) -> Kx = [19.2529, 0.6376], Ki = -95.1167;
    (-17, -40, -60) -> Kx = [117.6405, 2.7035], Ki = -1170.667 (the identified model of 4.3).
    ``method`` 'acker' (any multiplicities) or 'place' (the eigenvector method of python-control's
    ``place`` / scipy's ``place_poles``, distinct poles); both from :mod:`.design_numerics`.
    """
    m = _model(model)
    p = check_poles(poles, 3, "state feedback poles")
    if method not in ("acker", "place"):
        raise DesignError(f"pole placement method must be 'acker' or 'place', got {method!r}")
    aa, ba = m.augmented_matrices()
    try:
        k = np.asarray(ld.acker(aa, ba, p) if method == "acker" else ld.place(aa, ba, p),
                       dtype=float)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"state feedback pole placement failed: {exc}") from None
    k = k.ravel()
    return state_feedback_from_gains(k[:2], k[2], m, method=method)


def closed_loop_bandwidth(kx: Sequence[float], ki: float,
                          model: ServoModel | None = None) -> float:
    """-3 dB bandwidth (rad/s) of r -> y for u = -Kx x - Ki xi, xi' = r - y (delay-free).

    The report's "cutoff frequency" of a closed loop (6.2.1: 14 rad/s for poles (-17, -40, -60);
    this gives 14.06).  Same definition as python-control's ``bandwidth`` (first frequency where
    |T| falls 3 dB below |T(0)|), evaluated directly (hand-written: it runs inside a root search;
    the bracketed root by :func:`design_numerics.brentq`, scipy's Brent without scipy.optimize).
    """
    m = _model(model)
    aa, ba = m.augmented_matrices()
    acl = aa - ba @ np.array([[float(kx[0]), float(kx[1]), float(ki)]])
    b = np.array([0.0, 0.0, 1.0], dtype=complex)
    eye = np.eye(3)

    def mag(w: float) -> float:
        return abs(np.linalg.solve(1j * w * eye - acl, b)[0])

    if np.any(np.linalg.eigvals(acl).real >= 0):
        raise DesignError("closed loop unstable: no bandwidth")
    level = abs(np.linalg.solve(-acl, b.real)[0]) / math.sqrt(2.0)
    grid = np.logspace(-3, 5, 49)
    vals = np.array([mag(w) for w in grid]) - level
    below = np.flatnonzero(vals < 0)
    if below.size == 0:
        return math.inf
    i = int(below[0])
    if i == 0:
        return float(grid[0])
    return float(ld.brentq(lambda w: mag(w) - level, grid[i - 1], grid[i], xtol=1e-12, rtol=1e-12))


def _lq_gain(aa: np.ndarray, ba: np.ndarray, qm: np.ndarray, r: float, alpha: float) -> np.ndarray:
    """K = R^-1 B' P with P from the CARE of (A + alpha I, B, Q, R).

    Same numbers as python-control's ``lqr`` (checked in the tests), but ~100x faster, which
    matters inside the bandwidth root search; scipy's ``solve_continuous_are`` does the work.
    """
    try:
        p = scipy.linalg.solve_continuous_are(aa + alpha * np.eye(aa.shape[0]), ba, qm,
                                              np.array([[r]]))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"LQ design failed: {exc}") from None
    k = (ba.T @ p / r).ravel()
    if not np.all(np.isfinite(k)):
        raise DesignError("LQ design failed: non-finite gain")
    return k


def design_state_feedback_lq(r: float = 10.0, q: Sequence[Sequence[float]] | None = None,
                             model: ServoModel | None = None, alpha: float = 0.0,
                             bandwidth: float | None = None) -> StateFeedbackDesign:
    """LQ state feedback on the integral-augmented model (report 6.1.2, 6.2.2, 6.3.2; ``lqr``).

    Q = I3 by default; the report uses R = 10 (derivative observer), 1 (Luenberger), 5 (Kalman).
    With these weights alone the closed loop has a slow pair (R = 10: -0.51 +/- 0.41j rad/s,
    1 % settling ~8 s), which cannot be the report's 0.4-0.45 s; the report also "sets the
    cutoff frequency" to 10 rad/s (derivative, Luenberger) and 13 rad/s (Kalman).  ``alpha``
    (rad/s) reads that as a prescribed degree of stability: the LQ problem is solved for
    A_a + alpha I (cost weighted by e^{2 alpha t}), which puts every closed-loop pole left of
    -alpha (Anderson & Moore, *Optimal Control*, 3.5).  alpha = 0 is the plain LQ design.
    ``bandwidth`` (rad/s) instead picks the alpha whose closed loop r -> y has that -3 dB
    bandwidth (the report's "cutoff frequency": 6.2.1 calls 14 rad/s the cutoff of the
    (-17, -40, -60) design, which is this bandwidth), by a 1-D root search.
    """
    m = _model(model)
    r = _finite("LQ weight R", r)
    if r <= 0:
        raise DesignError(f"LQ weight R must be > 0, got {r}")
    if bandwidth is not None:
        if alpha:
            raise DesignError("LQ design: give alpha or bandwidth, not both")
        return _lq_for_bandwidth(r, q, m, _finite("LQ bandwidth", bandwidth))
    alpha = _finite("LQ alpha (degree of stability)", alpha)
    if alpha < 0:
        raise DesignError(f"LQ alpha (degree of stability) must be >= 0 rad/s, got {alpha}")
    qm = _weight_matrix(q, 3, "LQ weight Q")
    aa, ba = m.augmented_matrices()
    k = _lq_gain(aa, ba, qm, r, alpha)
    d = state_feedback_from_gains(k[:2], k[2], m, method="lq", q=qm, r=r)
    if alpha > 0 and np.any(d.poles.real > -alpha + 1e-6 * max(1.0, alpha)):
        raise DesignError(f"LQ design: poles {d.poles.tolist()} not left of -alpha = {-alpha}")
    return replace(d, alpha=alpha)


_ALPHA_CACHE: dict[tuple, float] = {}
#: Bumped when the bandwidth search changes: entries of an older search are not used.
_ALPHA_CACHE_VERSION = 1


def alpha_cache_file() -> pathlib.Path | None:
    """Return the file that keeps the LQ bandwidth searches' results between processes.

    A search takes a noticeable part of a node's start-up. The file is
    ``$PANTOGRAPH_DESIGN_CACHE``, or
    ``${XDG_CACHE_HOME:-~/.cache}/pantograph/lq_bandwidth_alpha.json``; None (no file) when
    ``PANTOGRAPH_DESIGN_CACHE`` is ``0``, ``off`` or empty.
    """
    env = os.environ.get("PANTOGRAPH_DESIGN_CACHE")
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "false",
                                               "no") else pathlib.Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "pantograph" / "lq_bandwidth_alpha.json"


def _alpha_key(r: float, qm: np.ndarray, m: ServoModel, target: float) -> str:
    # repr of floats round-trips exactly: the same inputs give the same key, any change another one
    return repr((_ALPHA_CACHE_VERSION, r, qm.tolist(), m, target))


def _read_alpha_file(path: pathlib.Path) -> dict[str, str]:
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _stored_alpha(key: str) -> float | None:
    path = alpha_cache_file()
    if path is None:
        return None
    value = _read_alpha_file(path).get(key)
    try:
        return float.fromhex(value) if isinstance(value, str) else None
    except ValueError:
        return None


def _store_alpha(key: str, alpha: float) -> None:
    """Add one result to the file (atomically: a temporary file renamed over it).

    Errors are ignored (a read-only home only costs the search next time).
    """
    path = alpha_cache_file()
    if path is None:
        return
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        data = _read_alpha_file(path)
        if len(data) >= 256:
            data = {}
        data[key] = float(alpha).hex()
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=0, sort_keys=True)
        os.replace(tmp, path)
        tmp = None
    except OSError:
        pass
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _lq_for_bandwidth(r: float, q: Any, m: ServoModel, target: float) -> StateFeedbackDesign:
    """Return the LQ design whose closed loop has ``target`` bandwidth.

    The alpha of the root search, kept in this process and in :func:`alpha_cache_file` under a key
    of every input and the search's version (exact: stored as float.hex), so a stored alpha gives
    the search's design to the last bit. It is used only when its design's bandwidth is the target
    within 1e-6 rad/s (a damaged file cannot give another design): otherwise the search runs again.
    """
    if target <= 0:
        raise DesignError(f"LQ bandwidth must be > 0 rad/s, got {target}")
    qm = _weight_matrix(q, 3, "LQ weight Q")
    key = (r, qm.tobytes(), m, target)
    if key in _ALPHA_CACHE:  # the root search costs ~0.2 s; designs are rebuilt on every configure
        return design_state_feedback_lq(r, qm, m, alpha=_ALPHA_CACHE[key])
    file_key = _alpha_key(r, qm, m, target)
    alpha = _stored_alpha(file_key)
    d = None
    if alpha is not None and alpha >= 0.0:
        try:
            d = design_state_feedback_lq(r, qm, m, alpha=alpha)
            if not abs(closed_loop_bandwidth(d.kx, d.ki, m) - target) <= 1e-6:
                d = None
        except DesignError:
            d = None
    if d is None:
        d = _lq_for_bandwidth_search(r, qm, m, target)
        _store_alpha(file_key, d.alpha)
    if len(_ALPHA_CACHE) > 256:
        _ALPHA_CACHE.clear()
    _ALPHA_CACHE[key] = d.alpha
    return d


def _lq_for_bandwidth_search(r: float, qm: np.ndarray, m: ServoModel,
                             target: float) -> StateFeedbackDesign:
    aa, ba = m.augmented_matrices()

    def gap(alpha: float) -> float:
        k = _lq_gain(aa, ba, qm, r, alpha)
        return closed_loop_bandwidth(k[:2], k[2], m) - target

    if gap(0.0) >= 0:  # the plain design is already at least that fast
        return design_state_feedback_lq(r, qm, m, alpha=0.0)
    hi = max(1.0, target)
    while gap(hi) < 0:
        hi *= 2.0
        if hi > 1e4:
            raise DesignError(f"LQ design: bandwidth {target} rad/s not reachable")
    alpha = ld.brentq(gap, 0.0, hi, xtol=1e-9, rtol=1e-10)
    return design_state_feedback_lq(r, qm, m, alpha=alpha)

