"""Controller and observer designs for one joint (report 5.1, 5.2, 6.1-6.3; DESIGN section 5).

All designs are continuous-time, on the delay-free model x = [theta, omega] (as in the report);
the discrete runtime cores (``observers``, ``controllers``) discretise them at the control rate.

Numerics: these designs run in the controller node at start-up and on every run-time
``configure``, so they use :mod:`.linear_design` (numpy + scipy.linalg: Ackermann / the
eigenvector ``place``, the Riccati ``lqr`` / ``lqe``, the polynomial margins, Brent's root
search) and never import python-control (it loads matplotlib and scipy.signal, +80 MB) or
scipy.optimize (~20 MB).  python-control stays the
reference: the python-control loops and ``stability_margins`` of :mod:`.analysis`, and
test_linear_design.py checks these designs against ``acker`` / ``place`` / ``lqr`` / ``lqe`` /
``stability_margins`` (gains 1e-9 relative).

Sign conventions (report 6): the state feedback is u = -Kx x - Ki xi with xi' = r - y, so Ki < 0
(the report prints Ki = -95.1167 for poles (-13, -15, -17)).  Observer gains L act as
x_hat' = A x_hat + B u + L (y - C x_hat).

Every design returns a frozen dataclass; a design that would be unstable or whose specification
is invalid raises :class:`DesignError` (a ``ValueError``) naming the problem.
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

from pantograph_kinematics.text import plain
import scipy.linalg

# No python-control, scipy.signal or scipy.optimize here (module docstring): importing this
# module (every node of the package does, via ``configuration``) and designing stay light.

from . import analysis
from . import linear_design as ld
from .analysis import Margins
from .model import ServoModel

__all__ = [
    "DesignError",
    "PDesign",
    "PVDesign",
    "StateFeedbackDesign",
    "ObserverDesign",
    "REPORT",
    "second_order_from_spec",
    "design_p",
    "design_pv",
    "pv_from_gains",
    "design_state_feedback_place",
    "design_state_feedback_lq",
    "closed_loop_bandwidth",
    "state_feedback_from_gains",
    "design_luenberger_place",
    "design_luenberger_lq",
    "design_kalman",
    "observer_from_gain",
    "check_poles",
]


class DesignError(ValueError):
    """A design specification is invalid, or the resulting design is unusable (unstable, non-finite)."""


#: Values printed in the report, for side-by-side tables (DESIGN section 5).
REPORT: dict[str, dict[str, Any]] = {
    "model": {"pole": -22.77, "pm": 86.166, "w_pm": 1.53, "gm": math.inf},
    "pade1": {"pm": 85.292, "gm": 68.88, "w_pm": 1.53},
    "sweep": {"pm": 82.67, "gm": 44.08},
    "pv": {"kp": 15.5, "kv": 0.535, "poles": (complex(-20.7, 10.5), complex(-20.7, -10.5)),
           "pm": 73.2, "gm": math.inf, "zeta": None, "wn": None},
    "pv_sensitivity": {"S(0.5)": 0.04, "T(50)": 0.18},
    "sf_place_derivative": {"kx": (19.2522, 0.6374), "ki": -95.1167, "poles": (-13.0, -15.0, -17.0)},
    "sf_place_luenberger": {"kx": (117.6362, 2.7032), "ki": -1170.7, "poles": (-17.0, -40.0, -60.0)},
    "luenberger_place": {"gain": (477.21, 29127.0), "poles": (-400.0, -100.0)},
    "luenberger_lq": {"gain": (854.9463, 10.7643)},
}


def _finite(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DesignError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v):
        raise DesignError(f"{name} must be finite, got {v}")
    return v


def check_poles(poles: Sequence[complex] | np.ndarray, n: int, what: str) -> np.ndarray:
    """Validate a set of desired continuous-time poles: n finite values, Re < 0, conjugate pairs."""
    try:
        p = np.asarray(poles, dtype=complex).ravel()
    except (TypeError, ValueError):
        raise DesignError(f"{what}: poles must be numbers, got {poles!r}") from None
    if p.size != n:
        raise DesignError(f"{what}: expected {n} poles, got {p.size} ({plain(poles)})")
    if not np.all(np.isfinite(p)):
        raise DesignError(f"{what}: poles must be finite, got {p.tolist()}")
    if np.any(p.real >= 0):
        raise DesignError(f"{what}: poles must have negative real part (stable), got {p.tolist()}")
    if not np.allclose(np.sort_complex(p), np.sort_complex(p.conj()), rtol=1e-9, atol=1e-9):
        raise DesignError(f"{what}: complex poles must come in conjugate pairs, got {p.tolist()}")
    return p


def _sorted(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, p.real))]


def _require_stable(poles: np.ndarray, what: str) -> None:
    if not np.all(np.isfinite(poles)):
        raise DesignError(f"{what}: closed-loop poles are not finite ({poles.tolist()})")
    if np.any(poles.real >= 0):
        raise DesignError(f"{what}: closed loop is unstable, poles {np.round(poles, 4).tolist()}")


def _model(model: ServoModel | None) -> ServoModel:
    if model is None:
        return ServoModel()
    if not isinstance(model, ServoModel):
        raise DesignError(f"model must be a ServoModel, got {type(model).__name__}")
    return model


# ============================================================================ P and PV (report 5)
@dataclass(frozen=True)
class PDesign:
    """P control V = Kp (r - y) (report 5.1): kp in V/rad."""

    kp: float
    poles: np.ndarray
    margins: Margins
    name: str = "p"

    def as_dict(self) -> dict:
        return {"type": self.name, "kp": self.kp, "poles": _poles_json(self.poles),
                "margins": self.margins.as_dict()}


@dataclass(frozen=True)
class PVDesign:
    """PV control V = Kp (r - y) - Kv s y (report 5.2, eq. 22-24).

    kp V/rad, kv V s/rad; zeta, wn (rad/s) of the target second-order closed loop (eq. 19);
    poles of eq. 24; margins of eq. 23 (ideal derivative, no delay, as the report);
    margins_filtered: with the filtered derivative and the delay's 1st-order Pade form.
    """

    kp: float
    kv: float
    zeta: float
    wn: float
    poles: np.ndarray
    margins: Margins
    margins_filtered: Margins | None = None
    peak_time: float | None = None
    overshoot: float | None = None
    name: str = "pv"

    def as_dict(self) -> dict:
        return {"type": self.name, "kp": self.kp, "kv": self.kv, "zeta": self.zeta, "wn": self.wn,
                "peak_time": self.peak_time, "overshoot_percent": self.overshoot,
                "poles": _poles_json(self.poles), "margins": self.margins.as_dict(),
                "margins_filtered_delayed": None if self.margins_filtered is None
                else self.margins_filtered.as_dict()}


def second_order_from_spec(peak_time: float, overshoot_percent: float) -> tuple[float, float]:
    """(zeta, wn) from PO = 100 exp(-pi zeta / sqrt(1 - zeta^2)), t_p = pi / (wn sqrt(1 - zeta^2)) (eq. 20)."""
    tp = _finite("peak_time t_p", peak_time)
    po = _finite("overshoot PO", overshoot_percent)
    if tp <= 0:
        raise DesignError(f"peak_time t_p must be > 0 s, got {tp}")
    if not 0 < po < 100:
        raise DesignError(f"overshoot PO must be in (0, 100) percent, got {po}")
    ln = math.log(po / 100.0)
    zeta = -ln / math.sqrt(math.pi ** 2 + ln ** 2)
    wn = math.pi / (tp * math.sqrt(1.0 - zeta ** 2))
    return zeta, wn


def design_p(kp: float, model: ServoModel | None = None) -> PDesign:
    """P controller (report 5.1; the report tried Kp = 3, 10, 15 V/rad)."""
    m = _model(model)
    kp = _finite("kp", kp)
    if kp <= 0:
        raise DesignError(f"kp must be > 0 V/rad, got {kp}")
    num, den = analysis.p_loop_polynomials(m, kp)
    poles = ld.roots_sorted(np.polyadd(den, num))  # feedback(L, 1): tau s^2 + s + K Kp
    _require_stable(poles, "P design")
    return PDesign(kp=kp, poles=poles, margins=analysis.margins_of(num, den))


def pv_from_gains(kp: float, kv: float, model: ServoModel | None = None, *,
                  filter_cutoff: float = 50.0, filter_damping: float = 0.9,
                  zeta: float | None = None, wn: float | None = None,
                  peak_time: float | None = None, overshoot: float | None = None) -> PVDesign:
    """A PV design from given gains (checked for closed-loop stability, eq. 24)."""
    m = _model(model)
    kp = _finite("kp", kp)
    kv = _finite("kv", kv)
    if kp <= 0:
        raise DesignError(f"kp must be > 0 V/rad, got {kp}")
    loop = analysis.pv_loop_polynomials(m, kp, kv)
    # eq. 24: tau s^2 + (1 + K Kv) s + K Kp
    poles = _sorted(np.roots([m.time_constant, 1.0 + m.gain * kv, m.gain * kp]))
    _require_stable(poles, "PV design")
    if zeta is None:
        wn = math.sqrt(m.gain * kp / m.time_constant)
        zeta = (1.0 + m.gain * kv) / (2.0 * m.time_constant * wn)
    try:
        lf = analysis.pv_loop_polynomials(m, kp, kv, filter_cutoff=filter_cutoff,
                                          filter_damping=filter_damping, pade_order=1 if m.delay > 0 else None)
        mf = analysis.margins_of(*lf)
    except ValueError as exc:
        raise DesignError(f"PV design: bad derivative filter: {exc}") from None
    return PVDesign(kp=kp, kv=kv, zeta=float(zeta), wn=float(wn), poles=poles,
                    margins=analysis.margins_of(*loop), margins_filtered=mf,
                    peak_time=peak_time, overshoot=overshoot)


def design_pv(peak_time: float = 0.3, overshoot_percent: float = 0.2,
              model: ServoModel | None = None, *, filter_cutoff: float = 50.0,
              filter_damping: float = 0.9) -> PVDesign:
    """PV gains from (t_p, PO) (report 5.2): match eq. 24 to eq. 19.

    K Kp / tau = wn^2 and (1 + K Kv) / tau = 2 zeta wn, so Kp = wn^2 tau / K,
    Kv = (2 zeta wn tau - 1) / K.  t_p = 0.3 s, PO = 0.2 % give zeta 0.8924, wn 23.21 rad/s,
    Kp 15.459 V/rad, Kv 0.5352 V s/rad, poles -20.72 +/- 10.47j, PM 73.27 deg (report: 15.5,
    0.535, -20.7 +/- 10.5j, 73.2 deg).
    """
    m = _model(model)
    zeta, wn = second_order_from_spec(peak_time, overshoot_percent)
    kp = wn ** 2 * m.time_constant / m.gain
    kv = (2.0 * zeta * wn * m.time_constant - 1.0) / m.gain
    return pv_from_gains(kp, kv, m, filter_cutoff=filter_cutoff, filter_damping=filter_damping,
                         zeta=zeta, wn=wn, peak_time=float(peak_time), overshoot=float(overshoot_percent))


# ============================================================================ state feedback (report 6)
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
    try:
        kx_arr = np.asarray(kx, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise DesignError(f"kx must be 2 numbers [V/rad, V s/rad], got {kx!r}") from None
    if not np.all(np.isfinite(kx_arr)):
        raise DesignError(f"kx must be finite, got {kx_arr.tolist()}")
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
    ``place`` / scipy's ``place_poles``, distinct poles); both from :mod:`.linear_design`.
    """
    m = _model(model)
    p = check_poles(poles, 3, "state feedback poles")
    if method not in ("acker", "place"):
        raise DesignError(f"pole placement method must be 'acker' or 'place', got {method!r}")
    aa, ba = m.augmented_matrices()
    try:
        k = np.asarray(ld.acker(aa, ba, p) if method == "acker" else ld.place(aa, ba, p), dtype=float)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"state feedback pole placement failed: {exc}") from None
    k = k.ravel()
    return state_feedback_from_gains(k[:2], k[2], m, method=method)


def closed_loop_bandwidth(kx: Sequence[float], ki: float, model: ServoModel | None = None) -> float:
    """-3 dB bandwidth (rad/s) of r -> y for u = -Kx x - Ki xi, xi' = r - y (delay-free).

    The report's "cutoff frequency" of a closed loop (6.2.1: 14 rad/s for poles (-17, -40, -60);
    this gives 14.06).  Same definition as python-control's ``bandwidth`` (first frequency where
    |T| falls 3 dB below |T(0)|), evaluated directly (hand-written: it runs inside a root search;
    the bracketed root by :func:`linear_design.brentq`, scipy's Brent without scipy.optimize).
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
        p = scipy.linalg.solve_continuous_are(aa + alpha * np.eye(aa.shape[0]), ba, qm, np.array([[r]]))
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
    """The file that keeps the LQ bandwidth searches' results between processes (a search takes
    a noticeable part of a node's start-up): ``$PANTOGRAPH_DESIGN_CACHE``, or
    ``${XDG_CACHE_HOME:-~/.cache}/pantograph/lq_bandwidth_alpha.json``; None (no file) when
    ``PANTOGRAPH_DESIGN_CACHE`` is ``0``, ``off`` or empty."""
    env = os.environ.get("PANTOGRAPH_DESIGN_CACHE")
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "false", "no") else pathlib.Path(env)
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
    """Add one result to the file (atomically: a temporary file renamed over it); errors are ignored
    (a read-only home only costs the search next time)."""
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
    """The LQ design whose closed loop has ``target`` bandwidth: the alpha of the root search, kept
    in this process and in :func:`alpha_cache_file` under a key of every input and the search's
    version (exact: stored as float.hex), so a stored alpha gives the search's design to the last
    bit. It is used only when its design's bandwidth is the target within 1e-6 rad/s (a damaged
    file cannot give another design): otherwise the search runs again."""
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


def _lq_for_bandwidth_search(r: float, qm: np.ndarray, m: ServoModel, target: float) -> StateFeedbackDesign:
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


def _weight_matrix(q: Any, n: int, what: str) -> np.ndarray:
    if q is None:
        return np.eye(n)
    try:
        qa = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise DesignError(f"{what} must be numeric, got {q!r}") from None
    if qa.ndim == 0:
        qa = qa * np.eye(n)
    elif qa.ndim == 1 and qa.size == n:
        qa = np.diag(qa)
    if qa.shape != (n, n):
        raise DesignError(f"{what} must be a scalar, {n} diagonal entries or {n}x{n}, got shape {qa.shape}")
    if not np.all(np.isfinite(qa)):
        raise DesignError(f"{what} must be finite")
    if not np.allclose(qa, qa.T):
        raise DesignError(f"{what} must be symmetric")
    if np.min(np.linalg.eigvalsh(qa)) < -1e-12:
        raise DesignError(f"{what} must be positive semi-definite")
    return qa


# ============================================================================ observers (report 6.2, 6.3)
@dataclass(frozen=True)
class ObserverDesign:
    """Continuous observer gain L (2,) for x_hat' = A x_hat + B u + L (y - C x_hat).

    poles: eig(A - L C); method 'acker' | 'place' | 'lq' | 'kalman' | 'given';
    q, r: the LQ / noise weights (None for pole placement).
    """

    gain: np.ndarray
    poles: np.ndarray
    method: str
    q: np.ndarray | None = None
    r: float | None = None
    name: str = "observer"

    def as_dict(self) -> dict:
        return {"type": self.name, "method": self.method, "gain": self.gain.tolist(),
                "poles": _poles_json(self.poles),
                "q": None if self.q is None else np.asarray(self.q).tolist(), "r": self.r}


def observer_from_gain(gain: Sequence[float], model: ServoModel | None = None, method: str = "given",
                       q: np.ndarray | None = None, r: float | None = None,
                       name: str = "luenberger") -> ObserverDesign:
    m = _model(model)
    try:
        lg = np.asarray(gain, dtype=float).reshape(2)
    except (TypeError, ValueError):
        raise DesignError(f"observer gain must be 2 numbers, got {gain!r}") from None
    if not np.all(np.isfinite(lg)):
        raise DesignError(f"observer gain must be finite, got {lg.tolist()}")
    a, _b, c, _d = m.matrices()
    poles = _sorted(np.linalg.eigvals(a - lg.reshape(2, 1) @ c))
    _require_stable(poles, f"{name} observer ({method})")
    return ObserverDesign(gain=lg, poles=poles, method=method, q=q, r=r, name=name)


def design_luenberger_place(poles: Sequence[complex] = (-400.0, -100.0),
                            model: ServoModel | None = None, method: str = "acker") -> ObserverDesign:
    """Luenberger observer by pole placement on (A', C') (report 6.2.1).

    (-400, -100) -> L = [477.22, 29129.4] with the identified tau of 4.3 (report: [477.21, 29127]).
    """
    m = _model(model)
    p = check_poles(poles, 2, "Luenberger observer poles")
    if method not in ("acker", "place"):
        raise DesignError(f"pole placement method must be 'acker' or 'place', got {method!r}")
    a, _b, c, _d = m.matrices()
    try:
        k = ld.acker(a.T, c.T, p) if method == "acker" else ld.place(a.T, c.T, p)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"Luenberger pole placement failed: {exc}") from None
    return observer_from_gain(np.asarray(k, dtype=float).ravel(), m, method=method)


def design_luenberger_lq(q: Any = 50.0, r: float = 1.0, model: ServoModel | None = None) -> ObserverDesign:
    """Luenberger gain by LQ duality: L' = lqr(A', C', Q, R) (report 6.2.2: Q = 50 I, R = 1).

    Note: with the report's stated weights this gives L = [7.076, 0.0368] (observer poles -7.08,
    -22.78); the report prints L = [854.9463, 10.7643], which no Q = 50 I / R = 1 combination on
    this model reproduces, so the runtime default Luenberger observer is the pole-placement one.
    """
    m = _model(model)
    r = _finite("observer LQ weight R", r)
    if r <= 0:
        raise DesignError(f"observer LQ weight R must be > 0, got {r}")
    qm = _weight_matrix(q, 2, "observer LQ weight Q")
    a, _b, c, _d = m.matrices()
    try:
        k = ld.lqr(a.T, c.T, qm, np.array([[r]]))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"Luenberger LQ design failed: {exc}") from None
    return observer_from_gain(np.asarray(k, dtype=float).ravel(), m, method="lq", q=qm, r=r)


def design_kalman(q: Any = 50.0, r: float = 0.1, model: ServoModel | None = None) -> ObserverDesign:
    """Continuous (Kalman-Bucy) gain with process noise Q (on both states) and sensor noise R (report 6.3).

    Q = 50 I2, R = 0.1 give L = [22.37, 0.2430] (poles -22.58 +/- 0.45j).  The runtime
    :class:`~pantograph_control.observers.KalmanObserver` uses the discrete filter (filterpy).
    """
    m = _model(model)
    r = _finite("Kalman R", r)
    if r <= 0:
        raise DesignError(f"Kalman measurement noise R must be > 0 rad^2, got {r}")
    qm = _weight_matrix(q, 2, "Kalman Q")
    a, _b, c, _d = m.matrices()
    try:
        lg = ld.lqe(a, np.eye(2), c, qm, np.array([[r]]))
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise DesignError(f"Kalman design failed: {exc}") from None
    return observer_from_gain(np.asarray(lg, dtype=float).ravel(), m, method="kalman", q=qm, r=r,
                              name="kalman")


def _poles_json(p: np.ndarray) -> list:
    return [[float(np.real(v)), float(np.imag(v))] for v in np.asarray(p, dtype=complex)]
